"""The screen's web server (aiohttp): the page, one WebSocket per browser, and the control buttons.

* ``GET /`` the page (plain HTML/CSS/JS from ``static/``, nothing from the internet);
* ``GET /ws`` a WebSocket: text messages ``{"type": "state", ...}`` (coalesced, at most every 40 ms,
  and a heartbeat every 250 ms) and ``{"type": "hands", ...}``; binary messages are camera or preview
  JPEGs (see :class:`Frame`). The page acknowledges every image (``{"type": "ack"}``) and at most
  two are in flight, so a slow browser gets fewer, never older, images;
* ``POST /api/control`` ``{"op": "cancel"|"abort"|"scan"|"label", "text": ...}``: the same operations
  as ``labelbot ctl``, through the service's control queryable; ``GET /api/state`` the model as JSON.

Access (docs/screen.md, service/screen/access.py): every request must name an allowed host
(loopback names; with ``remote_access`` also IP addresses and ``[screen] server_names``: no DNS
rebinding) and ``POST``s and the WebSocket must come from the page's own origin; with a ``token``
every request needs it (``Authorization: Bearer``, the login form, or ``?token=`` once, which sets a
cookie), every token given is checked by one constant-time rule with one rate limit; ``remote_access``
requires a token, and off loopback HTTPS too (checked by the config).
"""
from __future__ import annotations

import asyncio
import hashlib
import hmac
import json
import logging
import pathlib
import ssl
import time
from collections.abc import Callable
from typing import Any
from urllib.parse import urlsplit

from aiohttp import WSMsgType, web
from aiohttp.typedefs import Handler

from labelbot.service.config.sections import ScreenConfig
from labelbot.service.screen.access import TokenGate, host_allowed
from labelbot.service.screen.bridge import Frame, ScreenBridge

log = logging.getLogger("labelbot.screen")

STATIC = pathlib.Path(__file__).with_name("static")
COOKIE = "labelbot_screen"
SCREEN_OPS = ("cancel", "abort", "scan", "label")
MAX_IN_FLIGHT = 2
# a control operation and its text -> the service's JSON answer (run off the loop)
Control = Callable[[str, "str | None"], dict[str, Any]]


class Client:
    def __init__(self, ws: web.WebSocketResponse) -> None:
        self.ws = ws
        self.wake = asyncio.Event()
        self.frame: Frame | None = None
        self.preview_sent = 0
        self.state_due = True
        self.hands_due = False
        self.in_flight = 0


class ScreenApp:
    """The aiohttp application around a :class:`ScreenBridge`; ``control(op, text)`` runs off the loop."""

    def __init__(self, cfg: ScreenConfig, bridge: ScreenBridge, control: Control,
                 loop: asyncio.AbstractEventLoop) -> None:
        self.cfg = cfg
        self.bridge = bridge
        self.control = control
        self.loop = loop
        self.clients: set[Client] = set()
        self.frames_sent = 0
        self._cookie_value = (hmac.new(cfg.token.encode(), b"labelbot-screen", hashlib.sha256).hexdigest()
                              if cfg.token else None)
        self.gate = TokenGate(cfg.token)      # every token given, by any path: one rule, one rate limit
        self._state_pending = False
        self.app = web.Application(middlewares=[self._guard], client_max_size=64 * 1024)
        self.app.add_routes([
            web.get("/", self._index), web.get("/login", self._login_page), web.post("/login", self._login),
            web.get("/ws", self._ws), web.post("/api/control", self._control), web.get("/api/state", self._state),
            web.get("/healthz", self._healthz), web.static("/static", STATIC, show_index=False),
        ])

    # --- from the bridge (any thread) ---------------------------------------------------------------
    def changed(self, kind: str) -> None:
        self.loop.call_soon_threadsafe(self._changed, kind)

    def deliver(self, frame: Frame) -> None:
        self.loop.call_soon_threadsafe(self._deliver, frame)

    def watching(self) -> bool:
        """The encoder works only while a page shows the live camera."""
        return bool(self.clients) and self.bridge.view() == "camera"

    def _changed(self, kind: str) -> None:
        for c in self.clients:
            if kind == "hands":
                c.hands_due = True
            else:               # a new preview can switch the view (camera -> last saved view) too
                c.state_due = True
            c.wake.set()

    def _deliver(self, frame: Frame) -> None:
        for c in self.clients:
            c.frame = frame
            c.wake.set()

    # --- access ------------------------------------------------------------------------------------
    def _token_given(self, request: web.Request, given: str) -> web.StreamResponse | bool:
        """The one check of a token from any path: a 429 while the client must wait, else whether it is right."""
        peer = request.remote or "?"
        wait_s = self.gate.retry_after_s(peer)
        if wait_s > 0:
            log.warning("screen: a token from %s refused: too many wrong tokens, %.0f s to wait", peer, wait_s)
            return web.Response(status=429, text="too many wrong tokens; try again later\n",
                                headers={"Retry-After": str(max(1, round(wait_s)))})
        ok = self.gate.check(given, peer)
        if not ok:
            log.warning("screen: a wrong token from %s", peer)
        return ok

    def _cookie_ok(self, request: web.Request) -> bool:
        cookie = request.cookies.get(COOKIE, "")
        return self._cookie_value is not None and hmac.compare_digest(
            hashlib.sha256(cookie.encode()).digest(), hashlib.sha256(self._cookie_value.encode()).digest())

    def _same_origin(self, request: web.Request) -> bool:
        origin = request.headers.get("Origin")
        if origin is None:                 # not a browser request made by a page (curl, tests)
            return True
        o = urlsplit(origin)
        return o.netloc == request.host and o.scheme == request.scheme

    def _host_ok(self, request: web.Request) -> bool:
        try:
            host = request.url.host
        except ValueError:                 # a Host header that is no host
            return False
        return host_allowed(host, self.cfg.remote_access, self.cfg.server_names)

    @web.middleware
    async def _guard(self, request: web.Request, handler: Handler) -> web.StreamResponse:
        if not self._host_ok(request):
            return web.Response(status=403, text="this screen does not answer to that host name\n")
        if request.path == "/healthz":
            return await handler(request)
        if request.method != "GET" or request.path == "/ws":
            if not self._same_origin(request):
                return web.Response(status=403, text="cross-origin request refused\n")
        authorized = self._authorized_or_refusal(request)
        if isinstance(authorized, web.StreamResponse):
            return authorized
        token = request.query.get("token")
        if self.cfg.token and token is not None and request.method == "GET" and request.path == "/":
            checked = self._token_given(request, token)
            if isinstance(checked, web.StreamResponse):
                return checked
            return self._with_cookie(web.HTTPFound("/")) if checked else web.Response(status=401, text="wrong token\n")
        if request.path.startswith("/login") or authorized:
            response = await handler(request)
            response.headers.setdefault("Cache-Control", "no-store")
            response.headers["X-Content-Type-Options"] = "nosniff"
            response.headers["X-Frame-Options"] = "DENY"
            response.headers["Referrer-Policy"] = "no-referrer"
            if request.path == "/":
                response.headers["Content-Security-Policy"] = (
                    "default-src 'self'; img-src 'self' blob: data:; connect-src 'self'; "
                    "style-src 'self'; script-src 'self'; frame-ancestors 'none'")
            return response
        if request.method == "GET" and request.path == "/":
            return web.HTTPFound("/login")
        return web.Response(status=401, text="token required\n")

    def _authorized_or_refusal(self, request: web.Request) -> web.StreamResponse | bool:
        """No token configured, the session cookie, or a right ``Authorization: Bearer`` token."""
        if not self.cfg.token or self._cookie_ok(request):
            return True
        auth = request.headers.get("Authorization", "")
        if auth.startswith("Bearer "):
            return self._token_given(request, auth[7:])
        return False

    def _with_cookie(self, response: web.StreamResponse) -> web.StreamResponse:
        assert self._cookie_value is not None
        response.set_cookie(COOKIE, self._cookie_value, httponly=True, samesite="Strict",
                            secure=self.cfg.tls_cert is not None, path="/")
        return response

    # --- handlers ----------------------------------------------------------------------------------
    async def _index(self, request: web.Request) -> web.StreamResponse:
        return web.FileResponse(STATIC / "index.html")

    async def _login_page(self, request: web.Request) -> web.StreamResponse:
        if not self.cfg.token:
            return web.HTTPFound("/")
        return web.FileResponse(STATIC / "login.html")

    async def _login(self, request: web.Request) -> web.StreamResponse:
        if not self.cfg.token:
            return web.HTTPFound("/")
        form = await request.post()
        checked = self._token_given(request, str(form.get("token", "")))
        if isinstance(checked, web.StreamResponse):
            return checked
        return self._with_cookie(web.HTTPFound("/")) if checked else web.HTTPFound("/login?wrong=1")

    async def _healthz(self, request: web.Request) -> web.Response:
        return web.Response(text="ok\n")

    async def _state(self, request: web.Request) -> web.Response:
        model = self.bridge.model()
        model["screen"] = self.stats()
        return web.json_response(model)

    def stats(self) -> dict:
        enc = self.bridge.encoder
        return {"clients": len(self.clients), "frames_sent": self.frames_sent,
                "encoded": 0 if enc is None else enc.encoded, "dropped": 0 if enc is None else enc.dropped,
                "encode_ms_mean": 0.0 if enc is None or not enc.encoded else round(1000 * enc.encode_s / enc.encoded, 2)}

    async def _control(self, request: web.Request) -> web.Response:
        try:
            body = await request.json()
        except (json.JSONDecodeError, UnicodeDecodeError):
            return web.json_response({"ok": False, "error": "the request is not JSON"}, status=400)
        op = body.get("op") if isinstance(body, dict) else None
        if op not in SCREEN_OPS:
            return web.json_response({"ok": False, "error": f"op must be one of {', '.join(SCREEN_OPS)}"}, status=400)
        text = body.get("text")
        if op == "label" and not (isinstance(text, str) and text.strip()):
            return web.json_response({"ok": False, "error": "type a label first"}, status=400)
        try:
            result = await self.loop.run_in_executor(None, self.control, op, text if op == "label" else None)
        except Exception as exc:  # noqa: BLE001 - the page shows why, in words
            return web.json_response({"ok": False, "error": str(exc)}, status=502)
        log.info("control %s from the screen: %s", op, result)
        return web.json_response({"ok": True, "result": result})

    async def _ws(self, request: web.Request) -> web.StreamResponse:
        ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=4096)
        await ws.prepare(request)
        client = Client(ws)
        self.clients.add(client)
        if self.bridge.encoder is not None:
            self.bridge.encoder.wake()
        sender = asyncio.create_task(self._send_loop(client))
        try:
            async for m in ws:
                if m.type != WSMsgType.TEXT:
                    continue
                try:
                    body = json.loads(m.data)
                except json.JSONDecodeError:
                    continue
                if isinstance(body, dict) and body.get("type") == "ack":
                    client.in_flight = max(0, client.in_flight - 1)
                    client.wake.set()
        finally:
            self.clients.discard(client)
            sender.cancel()
        return ws

    async def _send_loop(self, c: Client) -> None:
        last_state = 0.0
        try:
            while not c.ws.closed:
                try:
                    await asyncio.wait_for(c.wake.wait(), timeout=0.25)
                except TimeoutError:
                    c.state_due = True        # heartbeat: countdowns expire, health ages
                c.wake.clear()
                now = time.monotonic()
                if c.state_due and now - last_state >= 0.04:
                    c.state_due, last_state = False, now
                    await c.ws.send_str(json.dumps(self.bridge.model(), separators=(",", ":")))
                elif c.state_due:
                    self.loop.call_later(0.04, c.wake.set)
                if c.hands_due:
                    c.hands_due = False
                    hands = self.bridge.hands
                    if hands is not None:
                        await c.ws.send_str(json.dumps({"type": "hands", **hands}, separators=(",", ":")))
                if c.in_flight >= MAX_IN_FLIGHT:
                    continue
                frame = None
                if self.bridge.view() == "preview":
                    p = self.bridge.preview
                    if p is not None and p.seq != c.preview_sent:
                        frame, c.preview_sent = p, p.seq
                elif c.frame is not None:
                    frame, c.frame = c.frame, None
                if frame is not None:
                    c.in_flight += 1
                    self.frames_sent += 1
                    await c.ws.send_bytes(frame.packet())
        except (ConnectionResetError, asyncio.CancelledError):
            pass
        except Exception:  # noqa: BLE001 - one browser's failure must not reach the others
            log.exception("sending to a page failed")


def ssl_context(cfg: ScreenConfig) -> ssl.SSLContext | None:
    if cfg.tls_cert is None or cfg.tls_key is None:
        return None
    ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    ctx.load_cert_chain(str(pathlib.Path(cfg.tls_cert).expanduser()), str(pathlib.Path(cfg.tls_key).expanduser()))
    return ctx


def url_of(cfg: ScreenConfig, port: int) -> str:
    scheme = "https" if cfg.tls_cert else "http"
    host = f"[{cfg.host}]" if ":" in cfg.host else cfg.host
    return f"{scheme}://{host}:{port}/"


async def serve(cfg: ScreenConfig, make_app: Callable[[asyncio.AbstractEventLoop], ScreenApp],
                ready: Callable[[str, ScreenApp], None], stop: asyncio.Event) -> None:
    """Runs the server until ``stop`` is set; ``ready(url, app)`` once it listens."""
    app_obj = make_app(asyncio.get_running_loop())
    runner = web.AppRunner(app_obj.app, access_log=None, handle_signals=False)
    await runner.setup()
    site = web.TCPSite(runner, cfg.host, cfg.port, ssl_context=ssl_context(cfg), reuse_address=True)
    await site.start()
    port = cfg.port
    server = getattr(site, "_server", None)
    if server is not None and server.sockets:
        port = server.sockets[0].getsockname()[1]
    ready(url_of(cfg, port), app_obj)
    try:
        await stop.wait()
    finally:
        await runner.cleanup()
