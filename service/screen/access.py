"""Who may use the screen: the Host a request names, and the one rule for a token (docs/screen.md, Access).

* :func:`host_allowed`: a request must name a loopback host (``127.0.0.1``, ``localhost``, ``::1``); with
  ``remote_access`` also an IP address or one of ``[screen] server_names``. Any other name is refused
  whatever else the request carries, so a page on a rebinding domain (its name resolving to this
  machine) never gets an answer: the browser sends that domain as the Host.
* :class:`TokenGate`: every token a client gives (``?token=``, the login form, ``Authorization:
  Bearer``) is checked here, in constant time (HMAC-SHA256 of both sides, compared with
  ``hmac.compare_digest``, so neither the content nor the length of a guess shows in the time), and
  every wrong one counts against one limit: ``max_failures`` within ``window_s`` from one client
  address, or ``4 * max_failures`` from all of them, and every token attempt is refused (429,
  ``Retry-After``) until the window has passed. Behind a reverse proxy every client has the proxy's
  address: the limit is then one for all.
"""
from __future__ import annotations

import collections
import hashlib
import hmac
import ipaddress
import time
from collections.abc import Callable

LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1")


def _ip(host: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
    try:
        return ipaddress.ip_address(host)
    except ValueError:
        return None


def host_allowed(host: str | None, remote_access: bool, server_names: tuple[str, ...]) -> bool:
    """May a request naming ``host`` (the Host header's name, without the port) be answered?"""
    name = (host or "").strip("[]").rstrip(".").lower()
    if not name:
        return False
    ip = _ip(name)
    if name == "localhost" or (ip is not None and ip.is_loopback):
        return True
    if not remote_access:
        return False
    return ip is not None or name in {n.rstrip(".").lower() for n in server_names}


class TokenGate:
    """The one check of a token, with its rate limit (see the module's docstring)."""

    def __init__(self, token: str | None, max_failures: int = 5, window_s: float = 60.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._key = hashlib.sha256(b"labelbot-screen-token").digest()
        self._want = self._mac(token) if token else None
        self.max_failures, self.window_s, self.clock = max_failures, window_s, clock
        self._failures: collections.deque[tuple[float, str]] = collections.deque()

    def _mac(self, given: str) -> bytes:
        return hmac.new(self._key, given.encode("utf-8", "surrogatepass"), hashlib.sha256).digest()

    def _forget_old(self) -> None:
        now = self.clock()
        while self._failures and now - self._failures[0][0] >= self.window_s:
            self._failures.popleft()

    def retry_after_s(self, peer: str) -> float:
        """Seconds until ``peer`` may try a token again (0: now)."""
        self._forget_old()
        mine = [t for t, p in self._failures if p == peer]
        every = [t for t, _ in self._failures]
        waits = [0.0]
        if len(mine) >= self.max_failures:         # until enough of this client's failures are old
            waits.append(mine[-self.max_failures] + self.window_s - self.clock())
        if len(every) >= 4 * self.max_failures:     # ... or of everyone's
            waits.append(every[-4 * self.max_failures] + self.window_s - self.clock())
        return max(waits)

    def check(self, given: str, peer: str) -> bool:
        """Is ``given`` the token? A wrong one counts against ``peer``. Call :meth:`retry_after_s` first."""
        if self._want is None:
            return False
        if hmac.compare_digest(self._mac(given), self._want):
            return True
        self._failures.append((self.clock(), peer))
        return False
