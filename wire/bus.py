"""One zenoh session per labelbot process, addressed by *role* (see keys.py) instead of raw keys.

Topology (docs/remote-access.md): the service listens on ``tcp/127.0.0.1:7447`` (loopback only unless
``[zenoh] remote_access`` is set); driver processes and ``labelbot ctl`` connect to it. Multicast
scouting is off; gossip lets connected peers find each other. A running service writes its identity
and endpoints to a discovery file of its own (wire/instances.py) so ``ctl`` finds it without flags.

Callbacks run on zenoh's threads: they only decode and hand over; exceptions are logged, never raised.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import os
import pathlib
import resource
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import zenoh

from labelbot.wire.instances import Instance, find_service, remove_discovery, write_discovery
from labelbot.wire.keys import DEFAULT_ROBOT, Keys
from labelbot.wire.messages import CDR, MessageError
from labelbot.wire.setting import setting

log = logging.getLogger(__name__)


DEFAULT_PORT = 7447


@dataclass(frozen=True)
class ZenohConfig:
    """The zenoh session: where this process listens and whom it connects to (docs/remote-access.md)."""

    port: int = setting(DEFAULT_PORT, "listen on tcp/127.0.0.1:<port> when `listen` is empty", low=1, high=65535)
    listen: tuple[str, ...] = setting((), "e.g. [\"tcp/127.0.0.1:7447\"]; non-loopback needs remote_access = true")
    connect: tuple[str, ...] = setting((), "endpoints of other labelbot processes / a zenoh router")
    remote_access: bool = setting(False, "opt-in: allow non-loopback listen endpoints (use TLS, "
                                  "docs/remote-access.md)")
    config_file: str | None = setting(None, "zenoh JSON5 config loaded first (TLS certificates, access control)",
                                      example='"zenoh-tls.json5"')
    shared_memory: str = setting("auto", "zenoh's shared memory for frames between processes here: auto (where this "
                                 "process may lock 256 MiB or has CAP_IPC_LOCK; docs/benchmarks.md) | on | off",
                                 choices=("auto", "on", "off"))

    @property
    def listen_endpoints(self) -> tuple[str, ...]:
        return self.listen or (f"tcp/127.0.0.1:{self.port}",)


class BusSettings(Protocol):
    """What a :class:`Bus` needs of a configuration (the service's ``Config`` has it)."""

    @property
    def zenoh(self) -> ZenohConfig: ...

    def key_map(self) -> Keys: ...


@dataclass(frozen=True)
class DefaultBusSettings:
    """The default session (loopback, port 7447) and keys of ``robot``."""

    zenoh: ZenohConfig = ZenohConfig()
    robot: str = DEFAULT_ROBOT

    def key_map(self) -> Keys:
        return Keys(self.robot, {})


class BusError(RuntimeError):
    """The zenoh session could not be opened or used; the message says why."""


class QueryTimeout(BusError):
    """A query got no reply in time."""


class QueryUnanswered(QueryTimeout):
    """A query ended early without any reply: nothing answers the key, or access control dropped it."""


@dataclass(frozen=True)
class Received:
    """One sample as a subscriber sees it. ``deleted`` is a zenoh DELETE (no payload); ``via_shm``: it
    came through shared memory (copied out of it into ``payload``)."""

    key: str
    payload: bytes
    encoding: str
    attachment: bytes | None
    deleted: bool = False
    via_shm: bool = False


# --- endpoints -------------------------------------------------------------------------------------

def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free right now on ``host`` (for tests and ``:0`` endpoints)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def resolve_endpoints(endpoints: Sequence[str]) -> tuple[str, ...]:
    """Replaces port 0 of ``tcp/<ipv4>:0`` with a concrete free port, so the endpoint can be advertised."""
    out = []
    for ep in endpoints:
        proto, _, rest = ep.partition("/")
        addr, hash_, extra = rest.partition("#")
        host, _, port = addr.rpartition(":")
        if proto == "tcp" and port == "0" and host and ":" not in host:
            ep = f"tcp/{host}:{free_port(host)}{hash_}{extra}"
        out.append(ep)
    return tuple(out)


def service_endpoints(cfg: BusSettings) -> tuple[tuple[str, ...], str]:
    """Endpoints to reach the service of ``cfg``'s robot (its discovery file, else the config's listen
    endpoints) and a note of where they came from; AmbiguousService when several of it run here."""
    target = find_service(cfg.key_map().robot, True, cfg.zenoh.listen_endpoints)
    return target.endpoints, target.where


# --- zenoh config ----------------------------------------------------------------------------------

def zenoh_config(cfg: BusSettings | ZenohConfig, listen: Sequence[str] | None = None,
                 connect: Sequence[str] | None = None, connect_timeout_s: float = 1.0) -> zenoh.Config:
    """A peer-mode ``zenoh.Config``: multicast scouting off, listen/connect from ``cfg`` unless given.

    ``listen=None`` uses the configured listen endpoints (default ``tcp/127.0.0.1:<port>``).
    """

    z = cfg if isinstance(cfg, ZenohConfig) else cfg.zenoh
    conf = zenoh.Config.from_file(os.path.expanduser(z.config_file)) if z.config_file else zenoh.Config()
    listen_eps = list(z.listen_endpoints if listen is None else listen)
    connect_eps = list(z.connect if connect is None else connect)
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps(listen_eps))
    conf.insert_json5("connect/endpoints", json.dumps(connect_eps))
    conf.insert_json5("connect/timeout_ms", str(int(connect_timeout_s * 1000)))
    conf.insert_json5("connect/retry", '{"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 2}')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("transport/shared_memory/enabled", "true" if shared_memory_on(z.shared_memory) else "false")
    return conf


# CAP_IPC_LOCK (linux/capability.h): locking memory beyond RLIMIT_MEMLOCK
CAP_IPC_LOCK = 14
# what a process must be allowed to lock for zenoh's shared memory: it maps and locks the pool of
# every process that sends it large messages (16 MiB each by default, plus 1.25 MiB of metadata)
SHM_MIN_LOCKABLE = 256 * 1024 * 1024
_shm_said: set[str] = set()


def shared_memory_usable(cap_eff: int | None = None, memlock_soft: int | None = None) -> tuple[bool, str]:
    """Can this process receive through zenoh's shared memory? (``cap_eff`` / ``memlock_soft``: its
    effective capabilities and RLIMIT_MEMLOCK soft limit in bytes, read from the process when None.)

    A receiver maps and locks each sender's pool; where it may lock less (the usual 8 MiB limit of a
    user's process or a systemd unit, without CAP_IPC_LOCK) zenoh loses large messages without a word
    (measured with zenoh 1.10.2: 1 of 20 frames of 2.8 MB arrived through the bus, 30-145 of 300 of
    4.6 MB in a bare two-process probe). Returns (usable, why not).
    """
    if cap_eff is None:
        try:
            status = pathlib.Path("/proc/self/status").read_text()
            cap_eff = int(next(line.split()[1] for line in status.splitlines() if line.startswith("CapEff:")), 16)
        except (OSError, StopIteration, ValueError):
            cap_eff = 0
    if memlock_soft is None:
        memlock_soft = resource.getrlimit(resource.RLIMIT_MEMLOCK)[0]
    if cap_eff >> CAP_IPC_LOCK & 1 or memlock_soft == resource.RLIM_INFINITY or memlock_soft >= SHM_MIN_LOCKABLE:
        return True, ""
    return False, (f"this process may lock only {memlock_soft / 2**20:g} MiB of memory (RLIMIT_MEMLOCK) and lacks "
                   f"CAP_IPC_LOCK; zenoh's shared memory needs {SHM_MIN_LOCKABLE >> 20} MiB")


def shared_memory_on(setting: str) -> bool:
    """``[zenoh] shared_memory`` resolved for this process (auto: :func:`shared_memory_usable`)."""
    if setting in ("on", "off"):
        return setting == "on"
    usable, why = shared_memory_usable()
    if not usable and why not in _shm_said:
        _shm_said.add(why)
        log.info("zenoh shared memory off: %s. Large messages go through the socket (raise the limit: "
                 "ulimit -l, or LimitMEMLOCK= in the systemd unit; or set [zenoh] shared_memory)", why)
    return usable


class Declared(Protocol):
    """A zenoh entity the bus declared (publisher, subscriber, queryable, liveliness token)."""

    def undeclare(self) -> None: ...


class Bus:
    """A zenoh session with labelbot's roles. Use as a context manager; ``open`` starts it explicitly.

    ``listen`` / ``connect`` override the config's endpoints (driver nodes listen on
    ``tcp/127.0.0.1:0`` and connect to the service; ``ctl`` listens nowhere).
    """

    def __init__(self, cfg: BusSettings | None = None, listen: Sequence[str] | None = None,
                 connect: Sequence[str] | None = None, connect_timeout_s: float = 1.0, block: bool = False) -> None:
        self.cfg: BusSettings = cfg or DefaultBusSettings()
        # block: a publication waits while the transmission queue is full (zenoh's BLOCK congestion
        # control) instead of being dropped; for a publisher whose every message must arrive (a replay)
        self._block = block
        self.keys: Keys = self.cfg.key_map()
        self.endpoints: tuple[str, ...] = resolve_endpoints(
            self.cfg.zenoh.listen_endpoints if listen is None else listen)
        self._connect = tuple(self.cfg.zenoh.connect if connect is None else connect)
        self._connect_timeout_s = connect_timeout_s
        self._session: zenoh.Session | None = None
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._declared: list[Declared] = []
        self._alive: set[str] = set()
        self._alive_changed = threading.Condition()
        self._lock = threading.Lock()
        self._advertised = False
        self._identity: Instance | None = None

    # lifecycle
    def open(self) -> "Bus":
        if self._session is not None:
            return self
        conf = zenoh_config(self.cfg, self.endpoints, self._connect, self._connect_timeout_s)
        try:
            self._session = zenoh.open(conf)
        except zenoh.ZError as exc:
            raise BusError(f"cannot open the zenoh session (listen {list(self.endpoints)}, connect "
                           f"{list(self._connect)}): {exc}") from None
        sub = self._session.liveliness().declare_subscriber(self.keys.alive_pattern(), self._on_alive, history=True)
        self._declared.append(sub)
        return self

    def close(self) -> None:
        session, self._session = self._session, None
        if session is None:
            return
        if self._advertised and self._identity is not None:
            remove_discovery(self._identity)
        for obj in reversed(self._declared):
            try:
                obj.undeclare()
            except Exception:  # already gone with the session  # noqa: BLE001 - any error of the SDK/peer is reported here, never raised into its thread
                pass
        self._declared.clear()
        self._publishers.clear()
        session.close()

    def __enter__(self) -> "Bus":
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        return self._session is not None

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise BusError("the bus is not open (use `with Bus(cfg) as bus:`)")
        return self._session

    def identity(self, kind: str | None = None) -> Instance:
        """This session's service identity (robot, host, pid, start, config, endpoints), made once;
        ``kind`` (run, demo, replay, ...; default run) says what the process is."""
        if self._identity is None:
            self._identity = Instance.new(self.keys.robot, self.endpoints, kind or "run",
                                          getattr(self.cfg, "source", None))
        elif kind is not None and kind != self._identity.kind:
            self._identity = dataclasses.replace(self._identity, kind=kind)
        return self._identity

    def advertise(self, kind: str = "run") -> pathlib.Path:
        """Writes this session's discovery file (wire/instances.py; removed on close)."""
        path = write_discovery(self.identity(kind))
        self._advertised = True
        return path

    # publish / subscribe
    def _publisher(self, role: str) -> zenoh.Publisher:
        with self._lock:
            pub = self._publishers.get(role)
            if pub is None:
                if self._block:
                    pub = self.session.declare_publisher(self.keys.key(role),
                                                         congestion_control=zenoh.CongestionControl.BLOCK)
                else:
                    pub = self.session.declare_publisher(self.keys.key(role))
                self._publishers[role] = pub
                self._declared.append(pub)
        return pub

    def wait_matched(self, role: str, timeout_s: float) -> bool:
        """Declares the role's publisher and waits until it knows a subscriber (a fresh publisher's
        first messages can go nowhere before that); False after ``timeout_s`` without one."""
        pub = self._publisher(role)
        deadline = time.monotonic() + timeout_s
        # zenoh returns a MatchingStatus (its stubs say bool): both are read here
        while not bool(getattr(pub.matching_status, "matching", pub.matching_status)):
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return True

    def publish(self, role: str, payload: bytes, encoding: str = CDR, attachment: bytes | None = None) -> None:
        pub = self._publisher(role)
        if attachment is None:
            pub.put(payload, encoding=zenoh.Encoding(encoding))
        else:
            pub.put(payload, encoding=zenoh.Encoding(encoding), attachment=attachment)

    def delete(self, role: str) -> None:
        """A zenoh DELETE on the role's key (used as 'cancel' on base_goal)."""
        self.session.delete(self.keys.key(role))

    def subscribe(self, role: str, callback: Callable[[Any], None],
                  decode: Callable[[Received], Any] | None = None) -> zenoh.Subscriber[None]:
        """Calls ``callback(decode(received))`` (or ``callback(received)``) for each sample on the role's key.

        :class:`MessageError` from ``decode`` and any exception from ``callback`` are logged and the
        sample dropped. Returns the zenoh subscriber (``undeclare()`` to stop).
        """
        key = self.keys.key(role)

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                att = sample.attachment
                payload = sample.payload
                rec = Received(key=str(sample.key_expr), payload=payload.to_bytes(),
                               encoding=str(sample.encoding), attachment=None if att is None else att.to_bytes(),
                               deleted=sample.kind == zenoh.SampleKind.DELETE,
                               via_shm=payload.as_shm() is not None)
                value = rec if decode is None else decode(rec)
            except MessageError as exc:
                log.warning("dropped a message on %s: %s", key, exc)
                return
            except Exception:
                log.exception("dropped a message on %s: decoding failed", key)
                return
            try:
                callback(value)
            except MessageError as exc:      # a payload the callback found malformed: one line, no traceback
                log.warning("dropped a message on %s: %s", key, exc)
            except Exception:
                log.exception("subscriber callback of %s failed", key)

        sub = self.session.declare_subscriber(key, on_sample)
        self._declared.append(sub)
        return sub

    def settle(self, quiet_s: float = 0.3, max_s: float = 2.0) -> int:
        """Waits until the peers this session is connected to stayed the same for ``quiet_s`` (gossip
        connects a new session to the other peers of the one it joined shortly after it joined), at
        most ``max_s``; returns how many there are."""
        deadline = time.monotonic() + max_s
        peers = sorted(str(z) for z in self.session.info.peers_zid())
        since = time.monotonic()
        while time.monotonic() < deadline and time.monotonic() - since < quiet_s:
            time.sleep(0.05)
            now = sorted(str(z) for z in self.session.info.peers_zid())
            if now != peers:
                peers, since = now, time.monotonic()
        return len(peers)

    # liveliness
    def declare_alive(self, kind: str) -> zenoh.LivelinessToken:
        """Declares ``labelbot/<robot>/alive/<kind>`` for as long as this session (or the token) lives."""
        token = self.session.liveliness().declare_token(self.keys.alive(kind))
        self._declared.append(token)
        return token

    def _on_alive(self, sample: zenoh.Sample) -> None:
        kind = self.keys.kind_of_alive(str(sample.key_expr))
        if kind is None:
            return
        with self._alive_changed:
            if sample.kind == zenoh.SampleKind.DELETE:
                self._alive.discard(kind)
            else:
                self._alive.add(kind)
            self._alive_changed.notify_all()

    def alive(self) -> set[str]:
        """Kinds whose liveliness token is currently seen (kept current by a liveliness subscriber)."""
        with self._alive_changed:
            return set(self._alive)

    def wait_alive(self, kind: str, timeout_s: float, present: bool = True) -> bool:
        """Waits until ``kind`` is (or, with ``present=False``, is no longer) alive; False on timeout."""
        with self._alive_changed:
            return self._alive_changed.wait_for(lambda: (kind in self._alive) == present, timeout=timeout_s)

    # queries
    def queryable(self, role: str, handler: Callable[[bytes], bytes], encoding: str = "application/json") -> zenoh.Queryable[None]:
        """Answers queries on the role's key with ``handler(request_payload) -> reply payload``.

        An exception in the handler becomes an error reply carrying its message. The query is
        finalised (dropped) right after the reply, so a reference kept elsewhere (e.g. a logged
        traceback) cannot hold the client until its timeout.
        """
        return self.queryable_at(self.keys.key(role), handler, encoding)

    def queryable_at(self, key: str, handler: Callable[[bytes], bytes],
                     encoding: str = "application/json") -> zenoh.Queryable[None]:
        """:meth:`queryable` on a key of its own (e.g. ``Keys.of_instance``)."""

        def on_query(query: zenoh.Query) -> None:
            request = query.payload.to_bytes() if query.payload is not None else b""
            try:
                reply = handler(request)
            except Exception as exc:
                log.exception("query handler of %s failed", key)
                query.reply_err(f"{type(exc).__name__}: {exc}".encode())
                query.drop()
                return
            query.reply(key, reply, encoding=zenoh.Encoding(encoding))
            query.drop()

        q = self.session.declare_queryable(key, on_query)
        self._declared.append(q)
        return q

    def query(self, role: str, payload: bytes = b"", timeout_s: float = 3.0) -> bytes:
        """Sends one query and returns the first reply's payload.

        Raises :class:`QueryTimeout` when nothing answers within ``timeout_s``,
        :class:`QueryUnanswered` (a QueryTimeout) when zenoh ends the query early without a reply
        (no queryable on the key, or access control dropped it), and :class:`BusError` for an error reply.
        """
        return self.query_at(self.keys.key(role), payload, timeout_s)

    def query_at(self, key: str, payload: bytes = b"", timeout_s: float = 3.0) -> bytes:
        """:meth:`query` on a key of its own."""
        started = time.monotonic()
        replies = self.session.get(key, payload=payload, timeout=timeout_s)
        for reply in replies:
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
            err = reply.err
            assert err is not None  # a zenoh reply without ``ok`` carries ``err``
            raise BusError(f"query {key} failed: {err.payload.to_bytes().decode('utf-8', 'replace')}")
        if time.monotonic() - started < 0.8 * timeout_s:
            raise QueryUnanswered(f"no reply on {key}: the query ended without an answer (nothing answers "
                                  "that key, or access control denied it)")
        raise QueryTimeout(f"no reply on {key} within {timeout_s:g} s")

    def query_all(self, key_expr: str, payload: bytes = b"", timeout_s: float = 2.0) -> list[bytes]:
        """Every reply (not consolidated) to one query on ``key_expr`` (wildcards allowed): it ends when
        every queryable that matches has answered, or after ``timeout_s``. Error replies are skipped."""
        replies = self.session.get(key_expr, payload=payload, timeout=timeout_s, target=zenoh.QueryTarget.ALL,
                                   consolidation=zenoh.ConsolidationMode.NONE)
        return [r.ok.payload.to_bytes() for r in replies if r.ok is not None]
