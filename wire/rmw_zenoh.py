"""The ROS 2 graph as rmw_zenoh lays it out on zenoh, so labelbot is a ROS 2 node without ROS installed.

What a ROS 2 node running ``rmw_zenoh_cpp`` puts on zenoh (docs/ros2.md has the worked examples):

* data: ``<domain>/<topic without its leading slash>/<DDS type name>/<RIHS01 type hash>``, the payload
  CDR-encoded, the zenoh attachment ``int64 sequence_number, int64 source_timestamp (ns), 16-byte
  source_gid`` (little-endian, the gid prefixed by its length as zenoh's serializer writes a slice);
* graph: one liveliness token per entity, ``@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<NN|MP|MS>/
  <enclave>/<namespace>/<node name>[/<topic>/<DDS type name>/<type hash>/<qos>]`` with every ``/`` of a
  name replaced by ``%`` (an empty namespace is ``%``);
* QoS in the token: ``reliability:durability:history,depth:deadline_s,ns:lifespan_s,ns:liveliness,s,ns``,
  a field equal to rmw_zenoh's default (reliable, volatile, keep last, depth 42, infinite, automatic)
  left empty;
* durability TRANSIENT_LOCAL as rmw_zenoh (≥ 0.2.2, zenoh 1.x) does it: the publisher is a zenoh-ext
  *advanced publisher* with a cache of ``depth`` samples, publisher detection and (reliable) sporadic
  heartbeats every 500 ms; a transient-local subscription is an *advanced subscriber* that detects late
  publishers, asks for ``depth`` samples of history and (reliable) recovers missed samples by heartbeat.

The type hash is REP-2011's RIHS01 (SHA-256 of the type description), computed by rosbags from the
message definitions it ships; types rosbags lacks (vision_msgs) are registered here from their
``.msg`` definitions so their hash is computed the same way.
"""
from __future__ import annotations

import hashlib
import logging
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import zenoh
import zenoh.ext as zext

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

log = logging.getLogger(__name__)

ADMIN_SPACE = "@ros2_lv"
NODE, PUBLISHER, SUBSCRIPTION, SERVICE, CLIENT = "NN", "MP", "MS", "SS", "SC"
ENTITY_KINDS = (NODE, PUBLISHER, SUBSCRIPTION, SERVICE, CLIENT)
GID_SIZE = 16
# rmw_zenoh's SAMPLE_MISS_DETECTION_HEARTBEAT_PERIOD (ms) of a reliable transient-local publisher
HEARTBEAT_PERIOD_S = 0.5

# vision_msgs 4.x (the Humble/Jazzy release); rosbags does not ship it
VISION_MSGS: dict[str, str] = {
    "vision_msgs/msg/ObjectHypothesis": "string class_id\nfloat64 score\n",
    "vision_msgs/msg/ObjectHypothesisWithPose": (
        "vision_msgs/ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n"),
    "vision_msgs/msg/BoundingBox3D": "geometry_msgs/Pose center\ngeometry_msgs/Vector3 size\n",
    "vision_msgs/msg/Detection3D": (
        "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\n"
        "vision_msgs/BoundingBox3D bbox\nstring id\n"),
    "vision_msgs/msg/Detection3DArray": "std_msgs/Header header\nvision_msgs/Detection3D[] detections\n",
}


class Ros2Error(ValueError):
    """A name, type, token or attachment that does not fit rmw_zenoh's layout."""


_store: Typestore | None = None
_store_lock = threading.Lock()


def typestore() -> Typestore:
    """rosbags' ROS 2 Jazzy types plus vision_msgs (hashes and CDR of every type labelbot speaks)."""
    global _store
    with _store_lock:
        if _store is None:
            from rosbags.typesys import (  # lazy: start-up cost (rosbags, only where it is used)
                Stores,
                get_types_from_msg,
                get_typestore,
            )
            store = get_typestore(Stores.ROS2_JAZZY)
            for name, text in VISION_MSGS.items():
                store.register(get_types_from_msg(text, name))
            _store = store
        return _store


def type_hash(msgtype: str) -> str:
    """``RIHS01_<sha256 hex>`` of a ROS type, e.g. ``std_msgs/msg/String``."""
    store = typestore()
    if msgtype not in store.types:
        raise Ros2Error(f"unknown ROS message type {msgtype!r}")
    return str(store.hash_rihs01(msgtype))


def dds_type_name(msgtype: str) -> str:
    """``std_msgs/msg/String`` -> ``std_msgs::msg::dds_::String_`` (the name rmw_zenoh puts in keys)."""
    parts = msgtype.split("/")
    if len(parts) != 3 or not all(parts):
        raise Ros2Error(f"a ROS type is package/msg/Name, got {msgtype!r}")
    pkg, kind, name = parts
    return f"{pkg}::{kind}::dds_::{name}_"


def ros_type_name(dds_name: str) -> str:
    """The inverse of :func:`dds_type_name`."""
    parts = dds_name.split("::")
    if len(parts) != 4 or parts[2] != "dds_" or not parts[3].endswith("_"):
        raise Ros2Error(f"not a DDS type name: {dds_name!r}")
    return f"{parts[0]}/{parts[1]}/{parts[3][:-1]}"


def check_topic(topic: str) -> str:
    """A fully qualified ROS topic name: ``/a/b``; no wildcards, empty chunks or trailing slash."""
    if not isinstance(topic, str) or not topic.startswith("/") or topic == "/" or topic.endswith("/") \
            or "//" in topic or set(topic) & set("*$#?%, \t\n~{}"):
        raise Ros2Error(f"a ROS topic name looks like /camera/color/image_raw, got {topic!r}")
    return topic


def mangle(name: str) -> str:
    """A ROS name as one key chunk: ``/`` -> ``%`` (``/`` alone -> ``%``)."""
    return name.replace("/", "%")


def demangle(chunk: str) -> str:
    return chunk.replace("%", "/")


def topic_key(domain_id: int, topic: str, msgtype: str, hash_: str | None = None) -> str:
    """The data key of a topic: ``0/chatter/std_msgs::msg::dds_::String_/RIHS01_…``."""
    check_topic(topic)
    return f"{int(domain_id)}/{topic.strip('/')}/{dds_type_name(msgtype)}/{hash_ or type_hash(msgtype)}"


# --- QoS ------------------------------------------------------------------------------------------

RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST, KEEP_ALL = 1, 2


# rmw_zenoh's defaults (qos.cpp, since rmw_zenoh PR #521 of March 2025, also in Jazzy and Humble): a
# field equal to its default is left empty in a token, and an empty field reads as the default
DEFAULT_RELIABILITY, DEFAULT_DURABILITY, DEFAULT_HISTORY, DEFAULT_DEPTH = RELIABLE, VOLATILE, KEEP_LAST, 42


@dataclass(frozen=True)
class Qos:
    """The QoS an entity declares, written in its token as rmw_zenoh writes it: only the fields that
    differ from rmw_zenoh's defaults (reliable, volatile, keep last, depth 42); deadline, lifespan and
    liveliness are the defaults (infinite, automatic), so always empty."""

    reliability: int = RELIABLE
    durability: int = VOLATILE
    history: int = KEEP_LAST
    depth: int = 10

    @property
    def transient_local(self) -> bool:
        return self.durability == TRANSIENT_LOCAL

    @property
    def cache_depth(self) -> int:
        """How many samples a transient-local publisher keeps for late joiners (rmw_zenoh: depth; 0 -> 42)."""
        return self.depth if self.depth > 0 else DEFAULT_DEPTH

    def encode(self) -> str:
        def field(value: int, default: int) -> str:
            return "" if value == default else str(value)
        return (f"{field(self.reliability, DEFAULT_RELIABILITY)}:{field(self.durability, DEFAULT_DURABILITY)}:"
                f"{field(self.history, DEFAULT_HISTORY)},{field(self.depth, DEFAULT_DEPTH)}:,:,:,,")

    @staticmethod
    def decode(text: str) -> "Qos":
        """Reads any rmw_zenoh QoS chunk; empty fields are rmw_zenoh's defaults."""
        parts = text.split(":")
        if len(parts) != 6 or len(parts[2].split(",")) != 2:
            raise Ros2Error(f"not an rmw_zenoh QoS string: {text!r}")
        hist, depth = parts[2].split(",")
        try:
            return Qos(int(parts[0]) if parts[0] else DEFAULT_RELIABILITY,
                       int(parts[1]) if parts[1] else DEFAULT_DURABILITY,
                       int(hist) if hist else DEFAULT_HISTORY, int(depth) if depth else DEFAULT_DEPTH)
        except ValueError:
            raise Ros2Error(f"not an rmw_zenoh QoS string: {text!r}") from None


# --- attachment -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Attachment:
    sequence_number: int
    source_timestamp_ns: int
    source_gid: bytes

    def encode(self) -> bytes:
        if len(self.source_gid) != GID_SIZE:
            raise Ros2Error(f"a source gid has {GID_SIZE} bytes, got {len(self.source_gid)}")
        return struct.pack("<qqB", self.sequence_number, self.source_timestamp_ns, GID_SIZE) + self.source_gid

    @staticmethod
    def decode(data: bytes) -> "Attachment":
        if len(data) < 17:
            raise Ros2Error(f"an rmw_zenoh attachment has at least 17 bytes, got {len(data)}")
        seq, stamp, n = struct.unpack_from("<qqB", data)
        if n >= 0x80 or len(data) != 17 + n:
            raise Ros2Error(f"attachment gid length {n} does not match its {len(data)} bytes")
        return Attachment(seq, stamp, bytes(data[17:17 + n]))


# --- liveliness tokens ------------------------------------------------------------------------------

@dataclass(frozen=True)
class Entity:
    """One entity of the ROS 2 graph, as its liveliness token says."""

    domain_id: int
    zid: str
    node_id: int
    entity_id: int
    kind: str
    enclave: str
    namespace: str
    node: str
    topic: str = ""
    msgtype: str = ""
    type_hash: str = ""
    qos: Qos | None = None

    def token(self) -> str:
        head = (f"{ADMIN_SPACE}/{self.domain_id}/{self.zid}/{self.node_id}/{self.entity_id}/{self.kind}/"
                f"{mangle(self.enclave)}/{mangle(self.namespace)}/{mangle(self.node)}")
        if self.kind == NODE:
            return head
        qos = self.qos or Qos()
        return f"{head}/{mangle(self.topic)}/{dds_type_name(self.msgtype)}/{self.type_hash}/{qos.encode()}"

    @property
    def fqn(self) -> str:
        """The node's fully qualified name, ``/ns/name``."""
        return (self.namespace.rstrip("/") + "/" + self.node) if self.namespace != "/" else "/" + self.node

    def gid(self) -> bytes:
        """16 bytes identifying the entity (rmw_zenoh hashes the token, too; any stable hash will do)."""
        return hashlib.sha256(self.token().encode()).digest()[:GID_SIZE]

    @staticmethod
    def parse(key: str) -> "Entity":
        parts = key.split("/")
        if len(parts) < 9 or parts[0] != ADMIN_SPACE or parts[5] not in ENTITY_KINDS or not all(parts):
            raise Ros2Error(f"not an rmw_zenoh liveliness token: {key!r}")
        try:
            domain, nid, eid = int(parts[1]), int(parts[3]), int(parts[4])
        except ValueError:
            raise Ros2Error(f"not an rmw_zenoh liveliness token: {key!r}") from None
        ent = Entity(domain, parts[2], nid, eid, parts[5], demangle(parts[6]), demangle(parts[7]), demangle(parts[8]))
        if parts[5] == NODE:
            return ent
        if len(parts) != 13:
            raise Ros2Error(f"an endpoint token has 13 chunks, {key!r} has {len(parts)}")
        return Entity(ent.domain_id, ent.zid, nid, eid, ent.kind, ent.enclave, ent.namespace, ent.node,
                      demangle(parts[9]), ros_type_name(parts[10]), parts[11], Qos.decode(parts[12]))


# --- a node on a zenoh session ----------------------------------------------------------------------

@dataclass
class Publisher:
    entity: Entity
    key: str
    _pub: Any
    _gid: bytes = b""
    _seq: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def put(self, payload: bytes) -> None:
        """Sends one CDR payload with rmw_zenoh's attachment."""
        with self._lock:
            self._seq += 1
            att = Attachment(self._seq, time.time_ns(), self._gid).encode()
        self._pub.put(payload, encoding=zenoh.Encoding("application/cdr"), attachment=att)


class Graph:
    """The entities seen through ``@ros2_lv/<domain>/**`` (a liveliness subscriber with history)."""

    def __init__(self) -> None:
        self._entities: dict[str, Entity] = {}
        self._changed = threading.Condition()

    def on_sample(self, key: str, deleted: bool) -> None:
        try:
            ent = Entity.parse(key)
        except Ros2Error as exc:
            log.debug("ignored a liveliness token: %s", exc)
            return
        with self._changed:
            if deleted:
                self._entities.pop(key, None)
            else:
                self._entities[key] = ent
            self._changed.notify_all()

    def entities(self) -> list[Entity]:
        with self._changed:
            return list(self._entities.values())

    def wait(self, predicate: Callable[[list[Entity]], bool], timeout_s: float) -> bool:
        with self._changed:
            return self._changed.wait_for(lambda: predicate(list(self._entities.values())), timeout=timeout_s)

    def publishers_of(self, topic: str) -> list[Entity]:
        return [e for e in self.entities() if e.kind == PUBLISHER and e.topic == topic]


class Node:
    """A ROS 2 node on an open zenoh session: its token, publishers, subscriptions and the graph it sees."""

    def __init__(self, session: zenoh.Session, name: str, namespace: str = "/", domain_id: int = 0,
                 enclave: str = "/") -> None:
        if not name or "/" in name or set(name) & set("*$#?%, "):
            raise Ros2Error(f"a ROS node name is one plain word, got {name!r}")
        if not namespace.startswith("/") or (namespace != "/" and (namespace.endswith("/") or "//" in namespace)):
            raise Ros2Error(f"a ROS namespace is / or /a/b, got {namespace!r}")
        self.session, self.domain_id = session, int(domain_id)
        self.zid = str(session.info.zid())
        self._next_id = 0
        self._declared: list[Any] = []
        self.entity = Entity(self.domain_id, self.zid, 0, 0, NODE, enclave, namespace, name)
        self._declared.append(session.liveliness().declare_token(self.entity.token()))
        self.graph = Graph()

        def on_token(sample: zenoh.Sample) -> None:
            self.graph.on_sample(str(sample.key_expr), sample.kind == zenoh.SampleKind.DELETE)

        self._declared.append(session.liveliness().declare_subscriber(
            f"{ADMIN_SPACE}/{self.domain_id}/**", on_token, history=True))

    def _endpoint(self, kind: str, topic: str, msgtype: str, qos: Qos | None) -> Entity:
        check_topic(topic)
        self._next_id += 1
        e = self.entity
        return Entity(e.domain_id, e.zid, e.node_id, self._next_id, kind, e.enclave, e.namespace, e.node,
                      topic, msgtype, type_hash(msgtype), qos or Qos())

    def publisher(self, topic: str, msgtype: str, qos: Qos | None = None) -> Publisher:
        """A publisher; with a transient-local ``qos`` it keeps its last ``depth`` samples for late joiners."""
        ent = self._endpoint(PUBLISHER, topic, msgtype, qos)
        key = topic_key(self.domain_id, topic, msgtype, ent.type_hash)
        q = ent.qos or Qos()
        pub: Any
        if q.transient_local:
            miss = (zext.MissDetectionConfig(heartbeat=None, sporadic_heartbeat=HEARTBEAT_PERIOD_S)
                    if q.reliability == RELIABLE else None)
            try:
                pub = zext.declare_advanced_publisher(self.session, key, cache=zext.CacheConfig(q.cache_depth),
                                                      publisher_detection=True, sample_miss_detection=miss)
            except zenoh.ZError as exc:
                # reliable: sequence numbers (the heartbeat's); best effort: zenoh orders the cache by
                # timestamps, which needs `timestamping` on in the session's config (rmw_zenoh's has it)
                raise Ros2Error(f"cannot declare the transient-local publisher of {topic}: {exc}") from None
        else:
            pub = self.session.declare_publisher(key)
        self._declared.append(pub)
        self._declared.append(self.session.liveliness().declare_token(ent.token()))
        return Publisher(ent, key, pub, ent.gid())

    def subscribe(self, topic: str, msgtype: str, callback: Callable[[bytes, Attachment | None], None],
                  qos: Qos | None = None) -> Entity:
        """Calls ``callback(cdr_payload, attachment)`` per sample (any type hash: a Humble peer sends none).

        With a transient-local ``qos`` the subscription also receives what transient-local publishers
        (already there or joining later) kept: up to ``depth`` samples each. Exceptions in the callback
        are logged, never raised into zenoh's thread."""
        ent = self._endpoint(SUBSCRIPTION, topic, msgtype, qos)
        key = f"{self.domain_id}/{topic.strip('/')}/{dds_type_name(msgtype)}/*"

        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.DELETE:
                return
            att = None
            try:
                if sample.attachment is not None:
                    att = Attachment.decode(sample.attachment.to_bytes())
            except Ros2Error as exc:
                log.debug("%s: %s", topic, exc)
            try:
                callback(sample.payload.to_bytes(), att)
            except Exception:  # noqa: BLE001 - a bad sample must not stop zenoh's thread
                log.exception("ROS 2 subscription %s: the callback failed", topic)

        q = ent.qos or Qos()
        if q.transient_local:
            recovery = zext.RecoveryConfig(periodic_queries=None, heartbeat=True) if q.reliability == RELIABLE else None
            self._declared.append(zext.declare_advanced_subscriber(
                self.session, key, on_sample, subscriber_detection=True, recovery=recovery,
                history=zext.HistoryConfig(detect_late_publishers=True, max_samples=q.cache_depth)))
        else:
            self._declared.append(self.session.declare_subscriber(key, on_sample))
        self._declared.append(self.session.liveliness().declare_token(ent.token()))
        return ent

    def close(self) -> None:
        for obj in reversed(self._declared):
            try:
                obj.undeclare()
            except Exception:  # noqa: BLE001 - already gone with the session
                pass
        self._declared.clear()
