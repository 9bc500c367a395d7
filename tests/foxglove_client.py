"""A minimal Foxglove WebSocket client for the tests (aiohttp): the framing of foxglove.websocket.v1, the
protobuf messages decoded with the schemas the server advertises (google.protobuf, no foxglove code)."""
from __future__ import annotations

import asyncio
import base64
import json
import struct
import time
from typing import Any

import aiohttp

SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
MESSAGE_DATA = 1          # binary opcode: u8 op, u32 subscription id, u64 log time, payload


def decoder(channel: dict) -> Any:
    """A function payload -> message for one advertised channel (protobuf from its FileDescriptorSet, or JSON)."""
    if channel["encoding"] == "json":
        return lambda data: json.loads(data)
    from google.protobuf import descriptor_pb2, message_factory
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    cls = message_factory.GetMessages(list(fds.file))[channel["schemaName"]]
    return cls.FromString


async def connect(port: int, deadline_s: float, alive=lambda: True) -> tuple[aiohttp.ClientSession,
                                                                              aiohttp.ClientWebSocketResponse]:
    http = aiohttp.ClientSession()
    deadline = time.monotonic() + deadline_s
    while True:
        try:
            ws = await http.ws_connect(f"ws://127.0.0.1:{port}", protocols=SUBPROTOCOLS, max_msg_size=0)
            return http, ws
        except aiohttp.ClientError:
            if time.monotonic() > deadline or not alive():
                await http.close()
                raise
            await asyncio.sleep(0.3)


async def channels_of(ws, topics: set[str], timeout_s: float = 20.0) -> dict[str, dict]:
    """Reads serverInfo / advertise messages until every topic in ``topics`` is advertised."""
    channels: dict[str, dict] = {}
    while not topics <= set(channels):
        m = await asyncio.wait_for(ws.receive(), timeout_s)
        if m.type != aiohttp.WSMsgType.TEXT:
            continue
        body = json.loads(m.data)
        if body["op"] == "advertise":
            channels.update({c["topic"]: c for c in body["channels"]})
    return channels


async def subscribe(ws, channels: dict[str, dict], topics) -> dict[int, str]:
    """Subscribes to ``topics``; returns subscription id -> topic."""
    subs = {i + 1: t for i, t in enumerate(sorted(topics))}
    await ws.send_str(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": i, "channelId": channels[t]["id"]} for i, t in subs.items()]}))
    return subs


def parse_message(data: bytes) -> tuple[int, int, bytes] | None:
    """(subscription id, log time ns, payload) of a binary message-data frame, else None."""
    if not data or data[0] != MESSAGE_DATA:
        return None
    sub_id, log_time = struct.unpack_from("<IQ", data, 1)
    return sub_id, log_time, data[13:]
