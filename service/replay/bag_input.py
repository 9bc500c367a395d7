"""What a replay takes from a bag, checked: a recording from elsewhere may be hostile or damaged.

* :func:`check_memory`: before a message is read, the MCAP's chunk index says how much each chunk
  decompresses to; a chunk over ``MAX_CHUNK_BYTES``, chunks whose time ranges overlap so much that
  the reader would hold more than ``MAX_OPEN_BYTES`` decompressed at once (it decompresses every
  chunk a point in time falls in), or a compressed chunk whose frame does not declare its size (its
  decompression would be unbounded) refuse the bag in one line. A 217 kB bag can hold 555 MB.
* :func:`messages_of`: a topic the bag lacks yields nothing (rosbags reads every topic for an empty
  list: a bag without the config topic gave a SerdeError traceback).
* :func:`recorded_config` and :func:`odometry_attachments`: an unreadable entry is one line (the
  config) or skipped (an attachment).
* :func:`prepare`: each message decoded as the service's zenoh driver will decode it before it is
  published (a message the service would drop would stall the replay for ``--stall-s``); one that does
  not decode is skipped and counted (:class:`BadMessage`), never fatal.
"""
from __future__ import annotations

import json
import pathlib
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from typing import Any

import lz4.frame
import zstandard

from labelbot.service.adapters.recorder import cdr_stamp_ns
from labelbot.wire import messages as msg
from labelbot.wire.ros_msgs import string_from_cdr

MAX_CHUNK_BYTES = 256 * 1024 * 1024     # one chunk decompressed
MAX_OPEN_BYTES = 256 * 1024 * 1024      # every chunk the reader holds at one point in time
MAX_MESSAGE_BYTES = 128 * 1024 * 1024   # one message (a 4096x3072 rgb8 image is 38 MB)


class BagError(RuntimeError):
    """The bag as a whole cannot be replayed; the message says why."""


class BadMessage(ValueError):
    """One message of the bag does not decode; the replay skips it."""


@dataclass
class Prepared:
    """A message as the replay publishes it."""

    role: str
    payload: bytes
    encoding: str = msg.CDR
    attachment: bytes | None = None


def _frame_size(compressed: bytes, compression: str) -> int | None:
    """The decompressed size a compressed chunk's frame declares (None: it declares none)."""
    try:
        if compression == "zstd":
            size = zstandard.frame_content_size(compressed)
            return None if size < 0 else int(size)
        if compression == "lz4":
            size = lz4.frame.get_frame_info(compressed).get("content_size")
            return int(size) if size else None
    except Exception:  # noqa: BLE001 - any failure to read a frame header means: not known
        return None
    return len(compressed)


def check_memory(mcap_path: pathlib.Path) -> None:
    """BagError when replaying the MCAP file would decompress more than the limits (module docstring)."""
    from mcap.exceptions import McapError  # lazy: optional dependency (mcap: a bag that is MCAP)
    from mcap.reader import make_reader  # lazy: optional dependency (mcap: a bag that is MCAP)
    try:
        with open(mcap_path, "rb") as f:
            summary = make_reader(f).get_summary()
            if summary is None:
                raise BagError(f"{mcap_path.name} has no summary (an unfinished recording?): it cannot be "
                               "replayed in bounded memory")
            chunks = list(summary.chunk_indexes)
            for c in chunks:
                if c.uncompressed_size > MAX_CHUNK_BYTES:
                    raise BagError(f"{mcap_path.name}: a chunk decompresses to {c.uncompressed_size / 1e6:.0f} MB "
                                   f"(at most {MAX_CHUNK_BYTES >> 20} MiB)")
                if c.compression:
                    f.seek(c.chunk_start_offset + 9 + 40 + len(c.compression))
                    head = f.read(min(c.compressed_size, 64))
                    if _frame_size(head, c.compression) != c.uncompressed_size:
                        raise BagError(f"{mcap_path.name}: a {c.compression} chunk does not declare the size it "
                                       "decompresses to (its decompression would be unbounded)")
    except (OSError, McapError, ValueError) as exc:
        raise BagError(f"{mcap_path.name} cannot be read: {exc}") from None
    events = sorted([(c.message_start_time, 0, c.uncompressed_size) for c in chunks]
                    + [(c.message_end_time, 1, -c.uncompressed_size) for c in chunks])
    open_bytes = peak = 0
    for _t, _kind, delta in events:        # starts before ends at one time: both are held then
        open_bytes += delta
        peak = max(peak, open_bytes)
    if peak > MAX_OPEN_BYTES:
        raise BagError(f"{mcap_path.name}: its chunks overlap in time so that {peak / 1e6:.0f} MB would be "
                       f"decompressed at once (at most {MAX_OPEN_BYTES >> 20} MiB)")


def messages_of(reader: Any, connections: Collection[Any]) -> Iterator[tuple[Any, int, bytes]]:
    """The messages of ``connections`` only (none for none: rosbags would read every topic)."""
    if not connections:
        return iter(())
    return reader.messages(connections=connections)


def recorded_config(reader: Any, topic: str, where: str) -> dict | None:
    """The config the recorder stored, None without one; BagError when it is unreadable."""
    conns = [c for c in reader.connections if c.topic == topic]
    for _conn, _t, data in messages_of(reader, conns):
        try:
            raw = json.loads(string_from_cdr(bytes(data)))
        except Exception as exc:  # noqa: BLE001 - SerdeError, ValueError, ...: a hostile bag's bytes
            raise BagError(f"{where}: the recorded config is unreadable ({type(exc).__name__}); give --config FILE"
                           ) from None
        if not isinstance(raw, dict):
            raise BagError(f"{where}: the recorded config is not a table; give --config FILE")
        return raw
    return None


def odometry_attachments(reader: Any, topic: str) -> tuple[dict[int, bytes], int]:
    """The odometry attachments by header stamp, and how many entries were unreadable (skipped)."""
    out: dict[int, bytes] = {}
    bad = 0
    for _c, _t, data in messages_of(reader, [c for c in reader.connections if c.topic == topic]):
        try:
            body = json.loads(string_from_cdr(bytes(data)))
            out[int(body["stamp_ns"])] = str(body["attachment"]).encode()
        except Exception:  # noqa: BLE001 - one bad entry is skipped, as one bad message is
            bad += 1
    return out, bad


def _camera(role: str, payload: bytes, compressed_depth: bool) -> Prepared:
    if role == "camera_info":
        msg.camera_info_from_cdr(payload)
        return Prepared(role, payload)
    if role == "camera_depth" and compressed_depth:    # ROS's compressedDepth: published as the Image it holds
        s, frame_id, depth = msg.compressed_depth_from_cdr(payload)
        return Prepared(role, msg.depth_to_cdr(s, depth, frame_id))
    if role == "camera_depth":
        msg.depth_from_cdr(payload)
        return Prepared(role, payload)
    try:                          # a JPEG goes on as it is (its header checked), decoded only where it is read
        _s, _f, jpeg = msg.jpeg_from_cdr(payload)
    except msg.MessageError:
        s, frame_id, rgb = msg.compressed_from_cdr(payload)
        return Prepared("camera_color", msg.color_to_cdr(s, rgb, frame_id))
    msg.jpeg_size(jpeg)
    return Prepared("camera_color_jpeg", payload)


def prepare(role: str, payload: bytes, attachments: dict[int, bytes], slam_msgtype: str,
            compressed_depth: bool = False) -> Prepared:
    """The message of ``role`` as the replay publishes it, decoded first as the service's driver will
    decode it; BadMessage (saying why) when it does not decode."""
    if len(payload) > MAX_MESSAGE_BYTES:
        raise BadMessage(f"{len(payload) / 1e6:.0f} MB (at most {MAX_MESSAGE_BYTES >> 20} MiB)")
    try:
        if role in ("camera_info", "camera_depth", "camera_color"):
            return _camera(role, payload, compressed_depth)
        if role in ("hands", "speech"):
            body = string_from_cdr(payload).encode()
            if role == "hands":
                msg.hands_from_json(body)
            else:
                msg.utterance_from_json(body)
            return Prepared(role, body, msg.JSON)
        if role == "slam_pose":
            msg.slam_pose_from_cdr(payload, slam_msgtype)
            return Prepared(role, payload)
        if role == "base_odom":
            attachment = attachments.get(cdr_stamp_ns(payload) or -1)
            msg.odometry_from_cdr(payload, attachment)
            return Prepared(role, payload, attachment=attachment)
    except Exception as exc:  # noqa: BLE001 - MessageError, SerdeError, ...: a hostile bag's message is skipped
        raise BadMessage(f"{type(exc).__name__}: {str(exc)[:120]}") from None
    raise BadMessage(f"no replay for role {role}")
