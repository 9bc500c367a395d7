"""The dataset's completion in the background: every session follows the object map (dataset.complete).

One thread (``labelbot-complete``) per service, on the writer's side: the writer thread asks for a
pass when a session closes (after its final refit: the new object's box is the one its labels use),
and the thread also looks at the object map file every ``POLL_S`` and makes a pass when it changed
(``labelbot objects remove`` / ``rename``, or the service's own teaching). A pass goes through every
finished session of this robot and map (dataset.complete.complete_root); a session a writer has open
(the running scan) is left for the next pass. Nothing here runs at a halt, and a failure is logged
and leaves the labels as they were.

Threads: ``request``, ``wait_idle``, ``status`` from any thread; everything else on its own thread.
"""
from __future__ import annotations

import logging
import pathlib
import threading
import time

from labelbot.service.dataset.complete import Completion, complete_root
from labelbot.service.dataset.objects_map import map_path

log = logging.getLogger("labelbot.service")

POLL_S = 2.0


class DatasetCompletion:
    """Keeps the sessions under ``root`` of ``robot``/``map_id`` in line with their object map."""

    def __init__(self, root: str | pathlib.Path, robot: str, map_id: str, poll_s: float = POLL_S) -> None:
        self.root, self.robot, self.map_id = pathlib.Path(root), robot, map_id
        self.poll_s = poll_s
        self._cond = threading.Condition()
        self._asked = 0          # passes asked for
        self._done = 0           # passes finished (one pass answers every request made before it began)
        self._busy = False
        self._stop = False
        self._stamp: tuple[int, int] | None = None     # the map file's (mtime, size) at the last pass
        self.results: list[Completion] = []             # of every pass so far
        self.left: list[str] = []                       # sessions the last pass left for later
        self._thread = threading.Thread(target=self._run, name="labelbot-complete", daemon=True)

    def start(self) -> DatasetCompletion:
        self._thread.start()
        self.request()           # once at start-up: what changed while the service was down
        return self

    def request(self) -> int:
        """Asks for a pass; returns its number (for :meth:`wait_idle`)."""
        with self._cond:
            self._asked += 1
            self._cond.notify_all()
            return self._asked

    def wait_idle(self, asked: int | None = None, timeout_s: float = 120.0) -> bool:
        """Waits until the passes asked for so far (or up to ``asked``) are done."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            target = self._asked if asked is None else asked
            while self._done < target or self._busy:
                left = deadline - time.monotonic()
                if left <= 0 or not self._thread.is_alive():
                    return False
                self._cond.wait(min(left, 0.1))
            return True

    def stop(self) -> None:
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join()

    def status(self) -> dict:
        with self._cond:
            return {"asked": self._asked, "done": self._done, "busy": self._busy,
                    "revisions": len(self.results), "left": list(self.left)}

    # --- its own thread -----------------------------------------------------------------------
    def _map_stamp(self) -> tuple[int, int] | None:
        try:
            st = map_path(self.root, self.robot, self.map_id).stat()
        except OSError:
            return None
        return st.st_mtime_ns, st.st_size

    def _run(self) -> None:
        while True:
            with self._cond:
                while self._done >= self._asked and not self._stop:
                    self._cond.wait(self.poll_s)
                    if self._done >= self._asked and self._map_stamp() != self._stamp:
                        self._asked += 1      # the map changed: a pass
                if self._stop:
                    return
                target, self._busy = self._asked, True
            self._pass()
            with self._cond:
                self._done, self._busy = target, False
                self._cond.notify_all()

    def _pass(self) -> None:
        self._stamp = self._map_stamp()
        try:
            done, left = complete_root(self.root, self.robot, self.map_id)
        except Exception:  # noqa: BLE001 - the labels stay as they were; the next pass tries again
            log.exception("completing the dataset from the object map failed")
            return
        for c in done:
            added = ", ".join(f"{oid} in {len(v)} views" for oid, v in c.labeled.items())
            log.info("dataset: %s revision %s: %s%s", c.session, c.revision, c.changes,
                     f" (labeled {added})" if added else "")
        with self._cond:
            self.results += done
            self.left = left
