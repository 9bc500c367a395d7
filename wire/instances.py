"""Which labelbot services run, and which one answered: instance identities and local discovery files.

Every running service (``labelbot run``, ``labelbot demo``, ``labelbot replay``) has an identity: its
robot name, host, pid, start time, config, endpoints and an instance id (``<host>-<pid>-<4 hex>``,
one key chunk). It writes it to a discovery file of its own, ``<runtime dir>/<instance>.json``
(``$RUNTIME_DIRECTORY`` under systemd, i.e. /run/labelbot; else ``$XDG_RUNTIME_DIR/labelbot``; else
``~/.cache/labelbot/run``), removed when it closes its bus. A file whose process is gone, or whose pid
now belongs to another process (another start time: the service was killed with SIGKILL and the pid
reused), is stale: readers skip it and remove it where they may. Over the bus a service answers
``labelbot/<robot>/instance/<id>`` with the same identity and serves its control and status under
``labelbot/<robot>/instance/<id>/`` too, so a client can address exactly one service.

:func:`find_service` decides where ``labelbot ctl`` (and the screen, a driver) looks; see its doc.
"""
from __future__ import annotations

import json
import logging
import os
import pathlib
import re
import secrets
import socket
import tempfile
import time
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import psutil

log = logging.getLogger(__name__)

SYSTEM_RUNTIME_DIR = pathlib.Path("/run/labelbot")  # RuntimeDirectory=labelbot of deploy/labelbot.service
KINDS = ("run", "demo", "replay", "benchmark", "test")
_START_TOLERANCE_S = 1.0        # a process's start time as read twice (clock ticks, boot time rounding)


def demo_robot_name(pid: int | None = None) -> str:
    """The robot name of a demo (and of the tests' services): ``demo-<pid>``, unique on this machine
    while it runs; ``labelbot run`` refuses names of this form, so the two never meet."""
    return f"demo-{os.getpid() if pid is None else pid}"


def is_demo_robot_name(name: str) -> bool:
    return re.fullmatch(r"demo-\d+", name) is not None


class AmbiguousService(LookupError):
    """Several services could be meant; ``candidates`` lists them (choose with --instance or --connect)."""

    def __init__(self, message: str, candidates: Sequence["Instance"]) -> None:
        super().__init__(message)
        self.candidates = tuple(candidates)

    def listing(self) -> str:
        return "\n".join(f"  {c.describe()}" for c in self.candidates)


class UnknownInstance(LookupError):
    """No running service has the instance id asked for."""


def process_start_s(pid: int) -> float | None:
    """When process ``pid`` started (seconds since the epoch), None when there is no such process."""
    try:
        return float(psutil.Process(pid).create_time())
    except (psutil.NoSuchProcess, psutil.ZombieProcess):
        return None
    except psutil.AccessDenied:       # another user's process on a locked-down /proc: it exists
        return -1.0


def _chunk(text: str) -> str:
    """``text`` as one zenoh key chunk (letters, digits, ``._-``)."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", text).strip("._-") or "host"


@dataclass(frozen=True)
class Instance:
    """One running service. ``process_start_s`` tells a live process from a reused pid."""

    instance: str
    robot: str
    host: str
    pid: int
    started_ns: int
    process_start_s: float
    kind: str = "run"
    config: str | None = None
    endpoints: tuple[str, ...] = ()
    path: str | None = field(default=None, compare=False)      # the discovery file it was read from

    @classmethod
    def new(cls, robot: str, endpoints: Sequence[str], kind: str = "run", config: str | None = None) -> "Instance":
        pid = os.getpid()
        host = socket.gethostname()
        return cls(instance=f"{_chunk(host)}-{pid}-{secrets.token_hex(2)}", robot=robot, host=host, pid=pid,
                   started_ns=time.time_ns(), process_start_s=process_start_s(pid) or 0.0, kind=kind,
                   config=_config_path(config), endpoints=tuple(endpoints))

    def to_json(self) -> dict[str, Any]:
        body = asdict(self)
        body.pop("path")
        body["endpoints"] = list(self.endpoints)
        return body

    @classmethod
    def from_json(cls, body: Any, path: str | None = None) -> "Instance":
        """An identity from a discovery file or a reply; ValueError when it is not one."""
        if not isinstance(body, dict):
            raise ValueError("an instance identity is a JSON object")
        try:
            endpoints = body.get("endpoints") or []
            if not isinstance(endpoints, list):
                raise TypeError("endpoints must be a list")
            return cls(instance=str(body["instance"]), robot=str(body["robot"]), host=str(body.get("host") or "?"),
                       pid=int(body["pid"]), started_ns=int(body.get("started_ns") or 0),
                       process_start_s=float(body.get("process_start_s") or 0.0), kind=str(body.get("kind") or "run"),
                       config=None if body.get("config") is None else str(body["config"]),
                       endpoints=tuple(str(e) for e in endpoints), path=path)
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"not an instance identity: {exc}") from None

    def describe(self) -> str:
        """One line: robot, what it is, pid, host, start, config, endpoints and the id."""
        started = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(self.started_ns / 1e9)) if self.started_ns else "?"
        config = f" --config {self.config}" if self.config else ""
        where = ", ".join(self.endpoints) or "?"
        return (f"robot {self.robot!r}: labelbot {self.kind}{config}, pid {self.pid} on {self.host}, "
                f"started {started}, at {where} (instance {self.instance})")

    def is_live(self) -> bool:
        """The process that wrote it still runs (same pid and the same start time)."""
        now = process_start_s(self.pid)
        if now is None:
            return False
        if now < 0 or not self.process_start_s:     # not readable, or an identity without the start time
            return True
        return abs(now - self.process_start_s) <= _START_TOLERANCE_S


def _config_path(config: str | None) -> str | None:
    """The config file's absolute path; None for none (or a config not read from a file)."""
    if config is None:
        return None
    p = pathlib.Path(config).expanduser()
    return str(p.resolve()) if p.is_file() else None


# --- discovery files ---------------------------------------------------------------------------------

def runtime_dir() -> pathlib.Path:
    """Where this process writes its discovery file (see the module doc)."""
    systemd_dir = os.environ.get("RUNTIME_DIRECTORY", "").split(":")[0]
    if systemd_dir and os.path.isdir(systemd_dir):
        return pathlib.Path(systemd_dir)
    base = os.environ.get("XDG_RUNTIME_DIR")
    if base and os.path.isdir(base):
        return pathlib.Path(base) / "labelbot"
    return pathlib.Path.home() / ".cache" / "labelbot" / "run"


def discovery_dirs() -> list[pathlib.Path]:
    """Where readers look: this user's runtime dir, then the system service's."""
    return list(dict.fromkeys([runtime_dir(), SYSTEM_RUNTIME_DIR]))


def write_discovery(inst: Instance) -> pathlib.Path:
    """Atomically writes ``<runtime dir>/<instance>.json`` (mode 0644: endpoints are no secret, and
    another user's ``labelbot ctl`` reads the system service's)."""
    folder = runtime_dir()
    folder.mkdir(parents=True, exist_ok=True, mode=0o700)
    path = folder / f"{inst.instance}.json"
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{inst.instance}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o644)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(inst.to_json(), f)
        os.replace(tmp, path)
    except BaseException:
        pathlib.Path(tmp).unlink(missing_ok=True)
        raise
    return path


def remove_discovery(inst: Instance) -> None:
    for folder in discovery_dirs():
        path = folder / f"{inst.instance}.json"
        try:
            body = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if isinstance(body, dict) and body.get("pid") == os.getpid():
            path.unlink(missing_ok=True)


def _read(path: pathlib.Path) -> Instance | None:
    try:
        return Instance.from_json(json.loads(path.read_text(encoding="utf-8")), str(path))
    except (OSError, ValueError):
        return None


def local_instances(robot: str | None = None) -> list[Instance]:
    """The live services on this machine (of ``robot``, or all), oldest first. Stale files are removed
    where this user may (else only skipped)."""
    found: dict[str, Instance] = {}
    for folder in discovery_dirs():
        for path in sorted(folder.glob("*.json")) if folder.is_dir() else ():
            inst = _read(path)
            if inst is None or inst.instance in found:
                continue
            if not inst.is_live():
                try:
                    path.unlink()
                    log.info("removed the stale discovery file %s (pid %d is gone)", path, inst.pid)
                except OSError:
                    pass
                continue
            found[inst.instance] = inst
    out = [i for i in found.values() if robot is None or i.robot == robot]
    return sorted(out, key=lambda i: i.started_ns)


def pick_instance(candidates: Iterable[Instance], wanted: str) -> Instance:
    """The one of ``candidates`` that ``wanted`` names: its id, a unique start of it, or its pid."""
    pool = list(candidates)
    exact = [c for c in pool if c.instance == wanted or (wanted.isdigit() and c.pid == int(wanted))]
    matches = exact or [c for c in pool if c.instance.startswith(wanted)]
    if len(matches) == 1:
        return matches[0]
    if matches:
        raise AmbiguousService(f"--instance {wanted} names {len(matches)} services", matches)
    running = "\n".join(f"  {c.describe()}" for c in pool) or "  (none)"
    raise UnknownInstance(f"no running labelbot service has instance {wanted!r}; running here:\n{running}")


# --- where to look ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class Target:
    """Where to reach the service: endpoints, a note of why there, the robot name, and the instance
    when one was chosen (then the client addresses that one only)."""

    endpoints: tuple[str, ...]
    where: str
    robot: str
    instance: Instance | None = None


def find_service(robot: str, robot_given: bool, default_endpoints: Sequence[str], *,
                 connect: Sequence[str] = (), config: str | None = None, instance: str | None = None) -> Target:
    """Where the service meant is.

    * ``connect`` (``--connect``): there, and nowhere else.
    * ``instance`` (``--instance ID|PID``): that service's discovery file (any robot), else, with
      ``connect``, that instance over the connection.
    * ``config`` (``--config FILE``): where that file's service listens (``default_endpoints``, read
      from the file), not where some other service's discovery file points.
    * otherwise the live discovery files: the one of ``robot``; several of it: AmbiguousService. None
      of ``robot`` and no robot named (``--robot``, a config): the only service on this machine, if
      there is exactly one (several: AmbiguousService); else ``default_endpoints``.
    """
    if instance is not None and not connect:
        chosen = pick_instance(local_instances(), instance)
        return Target(chosen.endpoints, f"instance {chosen.instance} ({chosen.path})", chosen.robot, chosen)
    if connect:
        return Target(tuple(connect), f"--connect {', '.join(connect)}", robot)
    if config is not None:
        path = _config_path(config)
        started = [i for i in local_instances(robot) if i.config == path]
        if len(started) == 1:      # the service started with this very file
            return Target(started[0].endpoints, f"--config {config}: the service started with it ({started[0].path})",
                          robot, started[0])
        return Target(tuple(default_endpoints), f"--config {config}: {', '.join(default_endpoints)}", robot)
    mine = local_instances(robot)
    if len(mine) == 1:
        return Target(mine[0].endpoints, f"discovery file {mine[0].path}", robot, mine[0])
    if len(mine) > 1:
        raise AmbiguousService(f"{len(mine)} labelbot services of robot {robot!r} run on this machine", mine)
    if not robot_given:
        every = local_instances()
        if len(every) == 1:
            only = every[0]
            return Target(only.endpoints, f"the only labelbot service on this machine ({only.path})", only.robot, only)
        if len(every) > 1:
            raise AmbiguousService(f"no labelbot service of robot {robot!r} runs here, but {len(every)} others do",
                                   every)
    looked = ", ".join(str(d) for d in discovery_dirs())
    return Target(tuple(default_endpoints), f"default endpoint {', '.join(default_endpoints)} (no discovery file "
                                            f"of robot {robot!r} in {looked})", robot)
