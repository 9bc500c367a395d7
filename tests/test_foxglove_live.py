"""`labelbot run --foxglove` serves a live Foxglove WebSocket: a foxglove.websocket.v1 client (aiohttp)
(subprotocol foxglove.sdk.v1, the framing of foxglove.websocket.v1)
sees the channels, subscribes to the dialog state and decodes a message."""
from __future__ import annotations

import asyncio
import json
import os
import pathlib
import struct
import subprocess
import sys
import time

import pytest
import service_util as su_run

from labelbot.wire.bus import free_port

BIN = pathlib.Path(sys.executable).with_name("labelbot")


@pytest.mark.slow
def test_run_serves_foxglove_live(tmp_path, data_dir):
    import aiohttp
    port, ws_port = free_port(), free_port()
    cfg = su_run.replay_config(tmp_path, data_dir, f"f{os.getpid()}", port, rate_hz=5.0,
                               extra=f"[foxglove]\nport = {ws_port}\n")
    proc, env = su_run.start(cfg, tmp_path, "--foxglove")

    async def client():
        deadline = time.monotonic() + 90
        async with aiohttp.ClientSession() as http:
            while True:
                try:
                    ws = await http.ws_connect(f"ws://127.0.0.1:{ws_port}", protocols=("foxglove.sdk.v1", "foxglove.websocket.v1"))
                    break
                except aiohttp.ClientError:
                    if time.monotonic() > deadline or proc.poll() is not None:
                        raise
                    await asyncio.sleep(0.5)
            assert ws.protocol == "foxglove.sdk.v1"     # this server version names foxglove.websocket.v1 so
            channels: dict[str, dict] = {}
            info = None
            while "/labelbot/state" not in channels or "/labelbot/boxes" not in channels:
                m = await asyncio.wait_for(ws.receive(), 20)
                body = json.loads(m.data)
                if body["op"] == "serverInfo":
                    info = body
                elif body["op"] == "advertise":
                    channels.update({c["topic"]: c for c in body["channels"]})
            assert info is not None
            assert {"/labelbot/preview", "/labelbot/pose", "/tf"} <= set(channels)
            assert channels["/labelbot/boxes"]["schemaName"] == "foxglove.SceneUpdate"
            await ws.send_str(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": 7, "channelId": channels["/labelbot/state"]["id"]}]}))
            while True:
                m = await asyncio.wait_for(ws.receive(), 20)
                if m.type == aiohttp.WSMsgType.BINARY and m.data[0] == 1:
                    sub_id, _log_time = struct.unpack_from("<IQ", m.data, 1)
                    assert sub_id == 7
                    state = json.loads(m.data[13:])
                    break
            await ws.close()
            return state

    try:
        state = asyncio.run(asyncio.wait_for(client(), 150))
        assert state["schema"] == "labelbot/dialog_state/v1" and state["state"] == "idle"
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
