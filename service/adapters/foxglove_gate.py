"""The door of the live Foxglove server: one WebSocket port for every Foxglove client, old and new.

foxglove-sdk's server speaks only the subprotocol ``foxglove.sdk.v1`` and answers a client offering
``foxglove.websocket.v1`` (older Foxglove apps, Lichtblick, foxglove_bridge clients of before the SDK)
with HTTP 400 and no reason. Both are the same framing (Foxglove says so, and sdk.v1 is the old
protocol renamed), so this gate listens on ``[foxglove] host:port``, accepts either subprotocol, and
relays every message, both ways and unchanged, to the SDK's server on a loopback port of its own. A
request with neither (a browser, curl, a client of another protocol) gets HTTP 400 and one line
saying what the port speaks. A slow client slows only its own relay; the SDK's server drops that
client's oldest messages as it always does.
"""
from __future__ import annotations

import asyncio
import logging
import threading
from typing import Any

import aiohttp
from aiohttp import WSMsgType, web

log = logging.getLogger("labelbot.foxglove")

SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")   # the SDK's first
NOT_FOXGLOVE = ("this is labelbot's live Foxglove server: it speaks the Foxglove WebSocket protocol "
                "(subprotocol foxglove.sdk.v1 or foxglove.websocket.v1); open it in Foxglove with "
                "Open connection -> Foxglove WebSocket\n")


def chosen_subprotocol(header: str) -> str | None:
    """The subprotocol to answer a ``Sec-WebSocket-Protocol`` header with: foxglove.sdk.v1 when offered,
    else foxglove.websocket.v1, else None."""
    offered = {p.strip() for p in header.split(",") if p.strip()}
    return next((p for p in SUBPROTOCOLS if p in offered), None)


class FoxgloveGate:
    """Listens on ``host:port`` and relays to the SDK's server at ``ws://127.0.0.1:<inner_port>``."""

    def __init__(self, host: str, port: int, inner_port: int) -> None:
        self.host, self.port, self.inner = host, port, f"ws://127.0.0.1:{inner_port}"
        self.clients = 0
        self.refused = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Event | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="labelbot-foxglove-gate", daemon=True)

    def start(self, timeout_s: float = 10.0) -> "FoxgloveGate":
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise OSError(f"the Foxglove gate did not start on {self.host}:{self.port}")
        if self._error is not None:
            raise OSError(f"cannot serve Foxglove on {self.host}:{self.port}: {self._error}") from self._error
        return self

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None:
            self._loop.call_soon_threadsafe(self._stop.set)
        self._thread.join(timeout=10.0)

    def _run(self) -> None:
        try:
            asyncio.run(self._serve())
        except BaseException as exc:  # noqa: BLE001 - reported by start()
            self._error = exc
            self._ready.set()

    async def _serve(self) -> None:
        self._loop, self._stop = asyncio.get_running_loop(), asyncio.Event()
        app = web.Application()
        app.add_routes([web.get("/{tail:.*}", self._handle)])
        runner = web.AppRunner(app, access_log=None, handle_signals=False)
        await runner.setup()
        site = web.TCPSite(runner, self.host, self.port, reuse_address=True)
        try:
            await site.start()
            server = getattr(site, "_server", None)
            if server is not None and server.sockets:
                self.port = server.sockets[0].getsockname()[1]
            self._ready.set()
            await self._stop.wait()
        finally:
            await runner.cleanup()

    async def _handle(self, request: web.Request) -> web.StreamResponse:
        protocol = chosen_subprotocol(request.headers.get("Sec-WebSocket-Protocol", ""))
        if protocol is None or request.headers.get("Upgrade", "").lower() != "websocket":
            self.refused += 1
            log.info("Foxglove port: refused %s (offered subprotocols %r)", request.remote,
                     request.headers.get("Sec-WebSocket-Protocol", ""))
            return web.Response(status=400, text=NOT_FOXGLOVE)
        outer = web.WebSocketResponse(protocols=(protocol,), max_msg_size=0, autoping=True)
        await outer.prepare(request)
        self.clients += 1
        try:
            async with aiohttp.ClientSession() as http, \
                    http.ws_connect(self.inner, protocols=(SUBPROTOCOLS[0],), max_msg_size=0) as inner:
                await _relay(outer, inner)
        except aiohttp.ClientError as exc:
            log.warning("Foxglove: the server behind the gate did not take a client: %s", exc)
        finally:
            self.clients -= 1
            await outer.close()
        return outer


async def _pump(src: Any, dst: Any) -> None:
    """Every text and binary message of ``src`` to ``dst``, until either closes."""
    async for m in src:
        if m.type == WSMsgType.TEXT:
            await dst.send_str(m.data)
        elif m.type == WSMsgType.BINARY:
            await dst.send_bytes(m.data)
        elif m.type in (WSMsgType.CLOSE, WSMsgType.CLOSING, WSMsgType.CLOSED, WSMsgType.ERROR):
            break


async def _relay(outer: web.WebSocketResponse, inner: aiohttp.ClientWebSocketResponse) -> None:
    tasks = [asyncio.create_task(_pump(outer, inner)), asyncio.create_task(_pump(inner, outer))]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
