"""sd_notify without a dependency: READY, STATUS, WATCHDOG and STOPPING for Type=notify units.

Does nothing when not started by systemd (no ``NOTIFY_SOCKET``).
"""
from __future__ import annotations

import os
import socket


def notify(*states: str) -> bool:
    """Sends e.g. ``notify("READY=1", "STATUS=waiting for a person")``; True if sent."""
    address = os.environ.get("NOTIFY_SOCKET")
    if not address:
        return False
    if address.startswith("@"):
        address = "\0" + address[1:]  # abstract namespace socket
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sock:
            sock.connect(address)
            sock.sendall("\n".join(states).encode())
        return True
    except OSError:
        return False


def watchdog_interval_s() -> float | None:
    """Half the watchdog period systemd asks for (``WATCHDOG_USEC``), or None when there is none."""
    usec = os.environ.get("WATCHDOG_USEC")
    pid = os.environ.get("WATCHDOG_PID")
    if not usec or (pid and int(pid) != os.getpid()):
        return None
    return int(usec) / 2e6
