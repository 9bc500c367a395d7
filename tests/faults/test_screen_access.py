"""The screen cannot be driven from another web site (issue 27, item 6).

Before: with ``[screen] remote_access = true`` on the default 127.0.0.1 (behind a reverse proxy or an
SSH tunnel) ``--check-config`` passed without a token, and the guard then answered any ``Host``: a page
on a rebinding domain read ``/api/state`` and got its ``POST /api/control`` past the guard. A wrong
``?token=`` answered in 0.02-0.07 s, a wrong ``/login`` in 1.0 s: two rules. Now the Host is always
checked against the configured names (loopback names, IP literals with remote_access, and
``server_names``), ``remote_access`` requires the token wherever it listens, and every token check
(``?token=``, ``/login``, ``Authorization: Bearer``) is one constant-time rule with one rate limit."""
from __future__ import annotations

import asyncio

import pytest
from aiohttp.test_utils import TestClient, TestServer

from labelbot.service.config.loader import ConfigError, parse_config
from labelbot.service.screen.server import ScreenApp

TOKEN = "correct-horse-battery"


class Bridge:
    encoder = None

    def model(self) -> dict:
        return {"type": "state", "state": "idle"}

    def view(self) -> str:
        return "camera"


def _screen(**screen) -> dict:
    return parse_config({"screen": screen}).screen


def test_remote_access_needs_the_token_wherever_it_listens():
    with pytest.raises(ConfigError, match=r"\[screen\] token: remote_access needs a token"):
        _screen(remote_access=True)                         # on 127.0.0.1, behind a proxy: was accepted
    with pytest.raises(ConfigError, match=r"\[screen\] server_names: .*remote_access"):
        _screen(server_names=["robot.example.org"])
    with pytest.raises(ConfigError, match=r"\[screen\] server_names"):
        _screen(remote_access=True, token=TOKEN, server_names=["http://x/"])
    assert _screen(remote_access=True, token=TOKEN, server_names=["Robot.Example.org"]).server_names == (
        "Robot.Example.org",)                                # names compare without case (below)


async def _client(cfg, control=None) -> tuple[TestClient, ScreenApp]:
    calls: list = []
    app = ScreenApp(cfg, Bridge(), control or (lambda op, text: calls.append(op) or {"op": op}),
                    asyncio.get_running_loop())
    client = TestClient(TestServer(app.app))
    await client.start_server()
    return client, app


def _run(coro):
    return asyncio.run(coro)


def test_a_rebinding_host_is_refused_behind_a_proxy():
    async def go():
        cfg = _screen(remote_access=True, token=TOKEN, server_names=["Robot.Example.org"])
        client, _ = await _client(cfg)
        try:
            bearer = {"Authorization": f"Bearer {TOKEN}"}
            for host, code in (("evil.example", 403), ("evil.example:8470", 403), ("robot.example.org", 200),
                               ("ROBOT.example.org.:443", 200), ("localhost:8470", 200), ("10.1.2.3:8470", 200),
                               ("[::1]:8470", 200)):
                r = await client.get("/api/state", headers={**bearer, "Host": host})
                assert r.status == code, (host, r.status)
            r = await client.post("/api/control", json={"op": "abort"},
                                  headers={**bearer, "Host": "evil.example", "Origin": "http://evil.example"})
            assert r.status == 403
            r = await client.get("/api/state", headers={"Host": "robot.example.org"})
            assert r.status == 401                           # the right name without the token
        finally:
            await client.close()
    _run(go())


def test_without_remote_access_only_loopback_names_are_answered():
    async def go():
        client, _ = await _client(_screen())
        try:
            for host, code in (("127.0.0.1:8470", 200), ("localhost", 200), ("evil.example", 403),
                               ("10.1.2.3", 403)):
                r = await client.get("/api/state", headers={"Host": host})
                assert r.status == code, (host, r.status)
        finally:
            await client.close()
    _run(go())


def test_every_token_check_is_one_rule_with_one_rate_limit():
    async def go():
        client, app = await _client(_screen(token=TOKEN))
        now = [1000.0]
        app.gate.clock = lambda: now[0]
        try:
            wrong = [client.get("/?token=wrong-one", allow_redirects=False),
                     client.post("/login", data={"token": "wrong-two"}, allow_redirects=False),
                     client.get("/api/state", headers={"Authorization": "Bearer wrong-three"}),
                     client.get("/?token=x", allow_redirects=False),
                     client.post("/login", data={"token": "y" * 10_000}, allow_redirects=False)]
            codes = [(await w).status for w in wrong]
            assert codes == [401, 302, 401, 401, 302], codes
            # the sixth attempt, right or wrong and by any path, waits out the limit
            for attempt in (client.get(f"/?token={TOKEN}", allow_redirects=False),
                            client.post("/login", data={"token": TOKEN}, allow_redirects=False),
                            client.get("/api/state", headers={"Authorization": f"Bearer {TOKEN}"})):
                r = await attempt
                assert r.status == 429 and int(r.headers["Retry-After"]) > 0, r.status
            now[0] += app.gate.window_s + 1
            r = await client.get(f"/?token={TOKEN}", allow_redirects=False)
            assert r.status == 302 and "HttpOnly" in r.headers["Set-Cookie"]
            r = await client.post("/login", data={"token": TOKEN}, allow_redirects=False)
            assert r.status == 302 and r.headers["Location"] == "/"
        finally:
            await client.close()
    _run(go())


def test_wrong_tokens_answer_alike_and_fast():
    """No 1 s sleep on one path and none on the other: both paths take the same, short time."""
    import time

    async def go():
        client, _ = await _client(_screen(token=TOKEN))
        try:
            t0 = time.monotonic()
            await client.get("/?token=nope", allow_redirects=False)
            t1 = time.monotonic()
            await client.post("/login", data={"token": "nope"}, allow_redirects=False)
            t2 = time.monotonic()
        finally:
            await client.close()
        return t1 - t0, t2 - t1
    query_s, login_s = _run(go())
    assert query_s < 0.5 and login_s < 0.5, (query_s, login_s)
