"""Remote control of a running service over the ``control`` queryable (JSON request / reply).

Request ``labelbot/control_request/v1``: ``{"op": "status"|"cancel"|"abort"|"scan"|"label"|"resume"|"shutdown",
"text": "<label text, for op=label>", "objects": ["<known object id>", ...] (op=scan from idle: scan these
known objects; absent = all)}``.
Reply ``labelbot/control_reply/v1``: ``{"op", "ok": bool, "result": {...}, "error": str|null}``.
The service declares the liveliness token ``alive/service``; a client first checks it so "no service"
and "service does not answer" are told apart.

Status is also served apart from the commands, on the ``status`` key: a queryable answering the
``labelbot/status/v1`` JSON and a heartbeat publication of it (every ``status_period_s``). Zenoh's
access control can then let read-only clients (viewers) query and subscribe ``status`` while only
operators may query ``control`` (docs/remote-access.md). ``ControlClient.request("status")`` asks
the ``status`` queryable first and falls back to ``control`` for a service without one.

Which service answered (wire/instances.py): every status and every reply carries ``instance``, the
service's identity (robot, host, pid, start, config, endpoints, id); the service answers its identity
on ``instance/<id>`` and serves ``control`` and ``status`` on ``instance/<id>/`` too. The client
first asks ``instance/*``: two services of one robot name answer → it refuses
(:class:`~labelbot.wire.instances.AmbiguousService`); one → it addresses that one only.
"""
from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Mapping
from typing import Any

from labelbot.wire.bus import Bus, BusError, QueryTimeout, QueryUnanswered
from labelbot.wire.instances import AmbiguousService, Instance
from labelbot.wire.messages import JSON, MessageError, decode_json, encode_json

log = logging.getLogger(__name__)

OPS = ("status", "cancel", "abort", "scan", "label", "resume", "shutdown")


class ControlError(RuntimeError):
    """The service answered with an error (or an unreadable reply)."""


class NoServiceError(ControlError):
    """No running service was found; the message says where we looked."""


class ControlTimeout(ControlError):
    """The service is alive but did not answer in time."""


class ControlRefused(ControlError):
    """The service answered and said no (e.g. the dialog rejected the label); the message says why."""


class Refused(Exception):
    """Raised by a handler: the op was understood and refused; replied ``ok: false`` with
    ``result.refused`` and the message (no traceback in the log)."""


class RemoteControl:
    """Serves control requests on ``bus`` with ``handlers``: op -> callable returning a dict.

    ``label`` is called with the text, the others without arguments. Ops without a handler reply
    ``ok: false`` with "not supported". Declares the ``status`` queryable, publishes the status every
    ``status_period_s`` (None: never) and declares the ``service`` liveliness token; answers the bus's
    identity (``Bus.identity``) on ``instance/<id>`` and serves control and status there too.
    """

    def __init__(self, bus: Bus, handlers: Mapping[str, Callable[..., dict]],
                 status_period_s: float | None = 1.0) -> None:
        unknown = sorted(set(handlers) - set(OPS))
        if unknown:
            raise ValueError(f"unknown control op {unknown[0]!r}; ops are {', '.join(OPS)}")
        if "status" not in handlers:
            raise ValueError("RemoteControl needs a status handler")
        self.bus = bus
        self.handlers = dict(handlers)
        self._stop = threading.Event()
        keys, me = bus.keys, bus.identity().instance
        self._queryables: list[Any] = [
            bus.queryable("control", self._answer),
            bus.queryable("status", lambda _request: self._status_json()),
            bus.queryable_at(keys.instance(me), lambda _request: encode_json("instance", self._instance_json())),
            bus.queryable_at(keys.of_instance("control", me), self._answer),
            bus.queryable_at(keys.of_instance("status", me), lambda _request: self._status_json()),
        ]
        self._heartbeat: threading.Thread | None = None
        if status_period_s is not None:
            if not status_period_s > 0:
                raise ValueError(f"status_period_s must be > 0, got {status_period_s!r}")
            self._heartbeat = threading.Thread(target=self._beat, args=(float(status_period_s),),
                                               name="labelbot-status", daemon=True)
            self._heartbeat.start()
        self._token = bus.declare_alive("service")

    def _instance_json(self) -> dict[str, Any]:
        """Who this service is (the bus's identity: what it is may be said after this was made)."""
        return self.bus.identity().to_json()

    def _status_json(self) -> bytes:
        return encode_json("status", {**self.handlers["status"](), "instance": self._instance_json()})

    def _beat(self, period_s: float) -> None:
        while not self._stop.is_set():
            try:
                self.bus.publish("status", self._status_json(), JSON)
            except Exception as exc:  # noqa: BLE001 - a failed heartbeat must not end the service
                if self._stop.is_set() or not self.bus.is_open:
                    return                  # closed (the bus may close before this object)
                log.warning("could not publish the status: %s: %s", type(exc).__name__, exc)
            self._stop.wait(period_s)

    def _answer(self, request: bytes) -> bytes:
        op = "?"
        try:
            body = decode_json(request, "control_request")
            op = body["op"]
            if op not in OPS:
                raise MessageError(f"unknown op {op!r}; ops are {', '.join(OPS)}")
            handler = self.handlers.get(op)
            if handler is None:
                return _reply(op, False, {}, f"{op} is not supported by this service", self._instance_json())
            if op == "label":
                text = body.get("text")
                if not isinstance(text, str) or not text.strip():
                    raise MessageError("op label needs a non-empty 'text'")
                result = handler(text)
            elif op == "scan" and "objects" in body:
                objects = body["objects"]
                if not isinstance(objects, list) or not all(isinstance(o, str) and o for o in objects):
                    raise MessageError("op scan: 'objects' must be a list of object ids")
                result = handler(tuple(objects))
            else:
                result = handler()
            if result is None:
                result = {}
            if not isinstance(result, dict):
                raise TypeError(f"handler of {op} returned {type(result).__name__}, not a dict")
            return _reply(op, True, result, None, self._instance_json())
        except MessageError as exc:
            return _reply(op, False, {}, f"bad request: {exc}", self._instance_json())
        except Refused as exc:
            return _reply(op, False, {"refused": True}, str(exc), self._instance_json())
        except Exception as exc:  # the handler failed: tell the client, keep serving
            reply = _reply(op, False, {}, f"{type(exc).__name__}: {exc}", self._instance_json())
            log.error("control op %s failed: %s: %s", op, type(exc).__name__, exc, exc_info=exc)
            return reply

    def close(self) -> None:
        self._stop.set()
        if self._heartbeat is not None:
            self._heartbeat.join(timeout=5.0)
        for obj in (*self._queryables, self._token):
            try:
                obj.undeclare()
            except Exception:  # noqa: BLE001 - any error of the SDK/peer is reported here, never raised into its thread
                pass


def _reply(op: str, ok: bool, result: dict, error: str | None, instance: dict | None = None) -> bytes:
    extra = {} if instance is None else {"instance": instance}
    try:
        return encode_json("control_reply", {"op": op, "ok": ok, "result": result, "error": error, **extra})
    except MessageError as exc:
        return encode_json("control_reply", {"op": op, "ok": False, "result": {}, "error": str(exc), **extra})


class ControlClient:
    """The client side used by ``labelbot ctl``. ``where`` describes where the service was looked for;
    ``instance``: the service to talk to (else the one that answers ``instance/*``, which must be one).
    After a request ``answered_by`` is the identity of the service that answered (None: a service
    too old to say)."""

    def __init__(self, bus: Bus, where: str = "", instance: Instance | str | None = None) -> None:
        self.bus = bus
        self.where = where
        self.instance_id = instance.instance if isinstance(instance, Instance) else instance
        self.answered_by: Instance | None = instance if isinstance(instance, Instance) else None
        self._chosen = instance is not None      # else each request asks again who answers (a restart)
        self._settled = False

    def census(self, timeout_s: float = 2.0) -> list[Instance]:
        """The identities of every service of this robot the bus reaches (oldest first)."""
        out: dict[str, Instance] = {}
        for raw in self.bus.query_all(self.bus.keys.instance_pattern(), b"", timeout_s):
            try:
                inst = Instance.from_json(decode_json(raw, "instance"))
            except (MessageError, ValueError) as exc:
                log.warning("an unreadable instance identity: %s", exc)
                continue
            out[inst.instance] = inst
        return sorted(out.values(), key=lambda i: i.started_ns)

    def _choose(self, timeout_s: float) -> None:
        """Which service to address: the one asked for, or the only one answering (several: refused)."""
        if not self._chosen:
            self.instance_id = None
        if not self._settled:      # once: the other peers gossip tells of, connected shortly after joining
            self.bus.settle(max_s=min(timeout_s, 2.0))
            self._settled = True
        found = self.census(min(timeout_s, 2.0))
        if self.instance_id is not None:
            match = [i for i in found if i.instance == self.instance_id]
            if found and not match:
                raise AmbiguousService(f"no service of robot {self.bus.keys.robot!r} with instance "
                                       f"{self.instance_id} answers; these do:", found)
            self.answered_by = match[0] if match else self.answered_by
            return
        if len(found) > 1:
            raise AmbiguousService(f"{len(found)} labelbot services of robot {self.bus.keys.robot!r} answer "
                                   f"(looked at {self.where or 'the configured endpoints'})", found)
        if found:
            self.instance_id, self.answered_by = found[0].instance, found[0]

    def _key(self, role: str) -> str:
        if self.instance_id is None:
            return self.bus.keys.key(role)
        return self.bus.keys.of_instance(role, self.instance_id)

    def request(self, op: str, text: str | None = None, timeout_s: float = 3.0,
                objects: tuple[str, ...] | None = None) -> dict[str, Any]:
        """Sends one op and returns the reply's ``result``; raises ControlError / NoServiceError /
        ControlTimeout, and AmbiguousService when several services of the robot answer.
        ``objects``: for ``scan``, the known objects to scan (ids)."""
        if op not in OPS:
            raise ValueError(f"unknown op {op!r}; ops are {', '.join(OPS)}")
        if not self.bus.wait_alive("service", timeout_s):
            raise NoServiceError(f"no labelbot service for robot {self.bus.keys.robot!r} found "
                                 f"(looked at {self.where or 'the configured endpoints'}; no "
                                 f"{self.bus.keys.alive('service')} token within {timeout_s:g} s)")
        self._choose(timeout_s)
        if op == "status":
            status = self._status(timeout_s)
            if status is not None:
                return status
        body: dict[str, Any] = {"op": op}
        if text is not None:
            body["text"] = text
        if objects:
            body["objects"] = list(objects)
        reply = self._query_control(op, body, timeout_s)
        self._note(reply.get("instance"))
        if not reply["ok"]:
            if isinstance(reply.get("result"), dict) and reply["result"].get("refused"):
                raise ControlRefused(reply["error"] or f"{op} refused")
            raise ControlError(reply["error"] or f"{op} failed")
        return reply["result"]

    def _query_control(self, op: str, body: dict[str, Any], timeout_s: float) -> dict[str, Any]:
        try:
            raw = self.bus.query_at(self._key("control"), encode_json("control_request", body), timeout_s)
        except QueryUnanswered:
            raise ControlError(f"the service took no {op!r} request from this client: the query ended "
                               "without a reply (access control may not allow it from this client)") from None
        except QueryTimeout:
            raise ControlTimeout(f"the service is alive but did not answer {op!r} within {timeout_s:g} s") from None
        except BusError as exc:
            raise ControlError(str(exc)) from None
        try:
            return decode_json(raw, "control_reply")
        except MessageError as exc:
            raise ControlError(f"unreadable reply: {exc}") from None

    def _note(self, identity: Any) -> None:
        if identity is None:
            return
        try:
            self.answered_by = Instance.from_json(identity)
        except ValueError:
            log.warning("the reply's instance identity is unreadable")

    def _status(self, timeout_s: float) -> dict[str, Any] | None:
        """The status from the ``status`` queryable; None when the service has none (ask ``control``).
        A viewer's access control may allow the plain key only: then that is asked, and who answered
        checked against the instance chosen."""
        wanted = self.instance_id
        status = self._ask_status(self._key("status"), timeout_s)
        if status is None and wanted is not None:
            status = self._ask_status(self.bus.keys.key("status"), timeout_s)
        if status is None:
            return None
        self._note(status.get("instance"))
        if wanted is not None and self.answered_by is not None and self.answered_by.instance != wanted:
            raise ControlError(f"instance {self.answered_by.instance} answered, not {wanted}: "
                               f"{self.answered_by.describe()}")
        return status

    def _ask_status(self, key: str, timeout_s: float) -> dict[str, Any] | None:
        try:
            raw = self.bus.query_at(key, b"", timeout_s)
        except QueryUnanswered:
            return None
        except QueryTimeout:
            raise ControlTimeout(f"the service is alive but did not answer 'status' within {timeout_s:g} s") from None
        except BusError as exc:
            raise ControlError(str(exc)) from None
        try:
            status = decode_json(raw, "status")
        except MessageError as exc:
            raise ControlError(f"unreadable status: {exc}") from None
        status.pop("schema", None)
        return status


# the order and labels of the status text; keys not listed here follow, sorted
_STATUS_LINES = (("state", "state"), ("object", "object"), ("owner", "owner"), ("place", "place"),
                 ("points", "points"), ("views_saved", "views saved"), ("session", "session"),
                 ("drivers", "drivers"), ("stale_inputs", "stale inputs"), ("floor_grid", "floor grid"),
                 ("prompt", "prompt"),
                 ("countdown", "countdown"), ("processed_stamp_ns", "last frame"), ("last_error", "last error"))
_HIDDEN = {"schema", "point_names", "view_ids", "instance"}


def _value(key: str, value: Any, status: Mapping[str, Any]) -> str:
    if key == "points":
        names = status.get("point_names") or []
        return f"{value or 0}/6" + (f" ({', '.join(names)})" if names else "")
    if key == "drivers":
        return ", ".join(f"{k} {v}" for k, v in sorted((value or {}).items())) or "-"
    if key == "floor_grid" and isinstance(value, Mapping):      # what the scan plans on, in words
        return str(value.get("text") or value.get("map") or "-")
    if key == "processed_stamp_ns":
        return f"{int(value)} ns" if value else "-"
    if key == "countdown" and isinstance(value, Mapping):
        return f"{value.get('command', '?')} {float(value.get('remaining_s', 0)):.1f} s"
    if value is None or value == "" or value == [] or value == {}:
        return "-"
    if isinstance(value, (list, tuple)):
        return ", ".join(map(str, value))
    if isinstance(value, Mapping):
        return ", ".join(f"{k} {v}" for k, v in sorted(value.items()))
    return str(value)


def format_status(status: Mapping[str, Any]) -> str:
    """A readable multi-line summary of a status dict: one ``label: value`` per line, ``-`` for none."""
    keys = [k for k, _ in _STATUS_LINES]
    rows = [(label, _value(key, status.get(key), status)) for key, label in _STATUS_LINES
            if key in status or key in ("state", "object", "points", "views_saved", "last_error")]
    rows += [(k.replace("_", " "), _value(k, v, status)) for k, v in sorted(status.items())
             if k not in keys and k not in _HIDDEN]
    width = max(len(label) for label, _ in rows) + 2
    return "\n".join(f"{label + ':':<{width}}{value}" for label, value in rows)
