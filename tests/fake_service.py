"""A labelbot service reduced to its remote control, as a process of its own (for the ctl tests):
`python tests/fake_service.py CONFIG NAME [ENDPOINT ...]` opens the bus of CONFIG (connecting to the
ENDPOINTs), writes its discovery file, serves status (its ``session`` is NAME, so a test sees who
answered) and abort, prints "ready <instance id>" and runs until stdin closes or SIGTERM."""
from __future__ import annotations

import signal
import sys
import threading

from labelbot.service.adapters.remote import RemoteControl
from labelbot.service.config.loader import load_config
from labelbot.wire.bus import Bus


def main(argv: list[str]) -> int:
    config, name, *connect = argv
    cfg = load_config(config)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    aborted: list[int] = []
    status = {"state": "idle", "object": None, "points": 0, "views_saved": 0, "drivers": {}, "last_error": None,
              "session": name}
    with Bus(cfg, connect=connect or None) as bus:
        path = bus.advertise("test")
        remote = RemoteControl(bus, {"status": lambda: dict(status, aborts=len(aborted)),
                                     "abort": lambda: aborted.append(1) or {"message": f"{name} aborted"}})
        print(f"ready {bus.identity().instance} {path}", flush=True)
        threading.Thread(target=lambda: (sys.stdin.read(), stop.set()), daemon=True).start()
        stop.wait()
        remote.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
