"""The screen without a browser: its config rules, its access rules (a real `labelbot screen`
process over HTTP) and spoken prompts that never talk over each other."""
from __future__ import annotations

import json
import os
import stat
import sys
import time
import urllib.error
import urllib.request

import pytest

from labelbot.service.config.loader import ConfigError, parse_config
from labelbot.service.screen.launch import ScreenProcess
from labelbot.service.screen.tts import Speaker
from labelbot.wire.bus import free_port


def test_the_screen_defaults_to_loopback_without_a_token():
    sc = parse_config({}).screen
    assert (sc.host, sc.port, sc.remote_access, sc.token, sc.mute) == ("127.0.0.1", 8470, False, None, False)


@pytest.mark.parametrize("screen, message", [
    ({"host": "0.0.0.0"}, "[screen] host: '0.0.0.0' is not a loopback address"),
    ({"host": "0.0.0.0", "remote_access": True, "token": "x" * 16}, "[screen] tls_cert: serving the screen beyond"),
    ({"port": 70000}, "[screen] port: must be 1..65535, got 70000"),
    ({"token": "short"}, "[screen] token: must be at least 12 characters"),
    ({"tls_cert": "/nonexistent.pem", "tls_key": "/nonexistent.key"}, "[screen] tls_cert: '/nonexistent.pem' does not exist"),
    ({"tls_cert": "/nonexistent.pem"}, "[screen] tls_key: HTTPS needs both"),
    ({"mute": "yes"}, "[screen] mute: must be true or false"),
    ({"jpeg_quality": 101}, "[screen] jpeg_quality: must be 1..100"),
    ({"colour": 1}, "[screen] colour: unknown key"),
])
def test_bad_screen_settings_name_the_key(screen, message):
    with pytest.raises(ConfigError) as err:
        parse_config({"screen": screen})
    assert message in str(err.value)


def test_serving_the_network_needs_https_and_a_token(tmp_path):
    cert, key = tmp_path / "c.pem", tmp_path / "k.pem"
    cert.write_text("x")
    key.write_text("x")
    with pytest.raises(ConfigError, match=r"\[screen\] token: remote_access needs a token"):
        parse_config({"screen": {"host": "0.0.0.0", "remote_access": True, "tls_cert": str(cert), "tls_key": str(key)}})
    ok = parse_config({"screen": {"host": "0.0.0.0", "remote_access": True, "tls_cert": str(cert), "tls_key": str(key),
                                  "token": "a-long-shared-secret"}})
    assert ok.screen.remote_access


def _req(url, method="GET", body=None, headers=None):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, method=method, headers={"Content-Type": "application/json",
                                                                         **(headers or {})})

    class NoRedirect(urllib.request.HTTPRedirectHandler):
        def redirect_request(self, *a, **k):
            return None
    try:
        with urllib.request.build_opener(NoRedirect).open(req, timeout=10) as r:
            return r.status, r.read().decode(), dict(r.headers)
    except urllib.error.HTTPError as e:
        return e.code, e.read().decode(), dict(e.headers)


@pytest.fixture()
def screen_with_token(tmp_path):
    cfg = tmp_path / "screen.toml"
    cfg.write_text('[screen]\ntoken = "correct-horse-battery"\n')
    env = dict(os.environ, XDG_RUNTIME_DIR=str(tmp_path / "run"))
    with ScreenProcess(f"acc{os.getpid()}", ("tcp/127.0.0.1:1",), free_port(), config=str(cfg), env=env) as s:
        yield s.url.rstrip("/")


def test_access_rules_of_the_page(screen_with_token):
    base = screen_with_token
    assert _req(base + "/healthz")[0] == 200
    status, _, headers = _req(base + "/")
    assert status == 302 and headers["Location"] == "/login"          # no token: the login form
    assert _req(base + "/api/state")[0] == 401
    assert _req(base + "/api/control", "POST", {"op": "abort"})[0] == 401  # no control operation without it
    bearer = {"Authorization": "Bearer correct-horse-battery"}
    status, body, headers = _req(base + "/", headers=bearer)
    assert status == 200 and "<canvas id=\"view\"" in body and "default-src 'self'" in headers["Content-Security-Policy"]
    status, _, headers = _req(base + "/?token=correct-horse-battery")
    assert status == 302 and "HttpOnly" in headers["Set-Cookie"] and "SameSite=Strict" in headers["Set-Cookie"]
    assert _req(base + "/?token=wrong")[0] == 401
    # a page of another origin cannot press the buttons, even with the browser's cookie
    cookie = {"Cookie": headers["Set-Cookie"].split(";")[0]}
    assert _req(base + "/api/control", "POST", {"op": "abort"}, {**cookie, "Origin": "http://evil.example"})[0] == 403
    # a name that is not loopback (DNS rebinding) is refused
    assert _req(base + "/", headers={**bearer, "Host": "evil.example"})[0] == 403
    # with the token, a control request reaches the control client (no service runs here: an error in words)
    status, body, _ = _req(base + "/api/control", "POST", {"op": "abort"}, bearer)
    assert status == 502 and "no labelbot service" in json.loads(body)["error"]
    assert _req(base + "/api/control", "POST", {"op": "shutdown"}, bearer)[0] == 400   # not a screen operation


def test_prompts_are_spoken_one_at_a_time_newest_first(tmp_path):
    log = tmp_path / "spoken.txt"
    fake = tmp_path / "say"
    fake.write_text(f"#!{sys.executable}\nimport sys, time\nt0 = time.monotonic()\ntime.sleep(0.3)\n"
                    f"open({str(log)!r}, 'a').write(f'{{t0}} {{time.monotonic()}} {{sys.argv[-1]}}\\n')\n")
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    speaker = Speaker([str(fake)])
    try:
        speaker.say("Point at P0")
        time.sleep(0.1)
        for text in ("Point at P1", "Point at P2", "Point at P3"):   # while P0 is being spoken
            speaker.say(text)
        deadline = time.monotonic() + 10
        while len(speaker.spoken) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        speaker.close()
    rows = [line.split(" ", 2) for line in log.read_text().splitlines()]
    assert [r[2] for r in rows] == ["Point at P0", "Point at P3"]     # the stale P1, P2 are skipped
    assert float(rows[1][0]) >= float(rows[0][1])                     # never over itself


def test_muted_speaks_nothing(tmp_path):
    speaker = Speaker([sys.executable, "-c", "raise SystemExit(1)"], mute=True)
    speaker.say("Point at P0")
    assert not speaker.enabled and speaker.spoken == []
    speaker.close()


class _FakeAzureSDK:
    """azure.cognitiveservices.speech at its interface (no key, no network here): records what it
    is asked to say; each prompt takes a moment, so overlapping would show."""

    class ResultReason:
        SynthesizingAudioCompleted = "done"

    def __init__(self) -> None:
        import threading
        self.said: list[tuple[float, float, str]] = []
        self.configs: list[dict] = []
        self.lock = threading.Lock()
        sdk = self

        class SpeechConfig:
            def __init__(self, subscription: str, region: str) -> None:
                self.subscription, self.region, self.speech_synthesis_language = subscription, region, None
                sdk.configs.append(self.__dict__)

        class _Future:
            def __init__(self, text: str) -> None:
                self.text = text

            def get(self):
                import time
                t0 = time.monotonic()
                time.sleep(0.2)
                with sdk.lock:
                    sdk.said.append((t0, time.monotonic(), self.text))
                return type("Result", (), {"reason": "done"})()

        class SpeechSynthesizer:
            def __init__(self, speech_config) -> None:
                self.speech_config = speech_config

            def speak_text_async(self, text: str):
                return _Future(text)

            def stop_speaking_async(self) -> None:
                pass

        self.SpeechConfig, self.SpeechSynthesizer = SpeechConfig, SpeechSynthesizer


def test_azure_voice_speaks_prompts_one_at_a_time(monkeypatch):
    import time

    from labelbot.service.screen.tts import azure_voice
    monkeypatch.setenv("LB_TEST_KEY", "k" * 32)
    monkeypatch.setenv("LB_TEST_REGION", "westeurope")
    sdk = _FakeAzureSDK()
    speaker = Speaker((), voice=azure_voice("LB_TEST_KEY", "LB_TEST_REGION", "de-DE", sdk=sdk))
    try:
        for text in ("Point at P0", "Point at P1", "Point at P2"):
            speaker.say(text)
            time.sleep(0.05)
        deadline = time.monotonic() + 5
        while len(sdk.said) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        speaker.close()
    assert sdk.configs == [{"subscription": "k" * 32, "region": "westeurope", "speech_synthesis_language": "de-DE"}]
    texts = [t for _, _, t in sdk.said]
    assert texts[0] == "Point at P0" and texts[-1] == "Point at P2" and "Point at P1" not in texts
    assert all(a[1] <= b[0] for a, b in zip(sdk.said, sdk.said[1:]))     # never over itself


def test_azure_voice_without_its_key_is_one_clear_error(monkeypatch):
    from labelbot.service.screen.tts import azure_voice
    monkeypatch.delenv("LB_TEST_KEY", raising=False)
    with pytest.raises(ValueError, match="LB_TEST_KEY"):
        azure_voice("LB_TEST_KEY", "LB_TEST_REGION", "en-US", sdk=_FakeAzureSDK())


def test_the_scan_map_crops_the_grid_to_the_plan_and_draws_its_cells():
    """bridge.scan_map: the grid around the stops and footprints (0.5 m more), north up, occupied dark, free
    light, unknown transparent; stops by state; each side's share and the sides seen."""
    import base64

    import cv2
    import numpy as np
    from screen_scene import floor_grid, scan_plan

    from labelbot.service.screen.bridge import MAP_FREE, MAP_OCCUPIED, scan_map

    m = scan_map(scan_plan(), floor_grid())
    x0, y0, x1, y1 = m["bounds"]
    assert x0 == pytest.approx(0.5, abs=0.06) and y0 == pytest.approx(-0.05, abs=0.06)     # stop 2 at y 0.45
    assert x1 == pytest.approx(3.5, abs=0.06) and y1 == pytest.approx(2.9, abs=0.06)
    png = np.frombuffer(base64.b64decode(m["grid"].split(",", 1)[1]), np.uint8)
    img = cv2.cvtColor(cv2.imdecode(png, cv2.IMREAD_UNCHANGED), cv2.COLOR_BGRA2RGBA)
    h, w = img.shape[:2]
    step = (x1 - x0) / w

    def px(x: float, y: float) -> tuple[int, ...]:
        return tuple(int(v) for v in img[int((y1 - y) / step), int((x - x0) / step)])
    assert px(1.2, 2.4) == MAP_OCCUPIED          # the table, near the top: the image is north up
    assert px(2.0, 1.0) == MAP_FREE
    assert px(3.0, 0.02) == MAP_OCCUPIED         # the wall at y = 0
    assert px(3.3, 1.0) == (0, 0, 0, 0)          # not seen yet: blank
    assert px(0.6, 0.5) == MAP_FREE
    assert [s["state"] for s in m["stops"]] == ["visited", "refused", "next", "ahead"]
    assert m["path"] == [[3.0, 1.5], [2.6, 2.4]]
    (t,) = m["targets"]
    assert {s["face"]: s["share"] for s in t["sides"]} == {"+x": 0.2, "-x": 1.0, "+y": 0.0, "-y": 0.95}
    assert t["text"] == "2 of 4 sides seen"
    assert scan_map(scan_plan(active=False), floor_grid()) is None
    assert scan_map(scan_plan(), None)["grid"] is None           # no grid yet: the plan alone


@pytest.mark.parametrize("bad", ["nan_stop", "huge_stop", "short_pose", "text_size"])
def test_a_torn_or_forged_plan_is_not_drawn_and_says_so_in_one_line(bad, caplog):
    """scan_map on a plan whose places are not finite, absurdly far, or of the wrong shape: None and one
    warning, never an exception (it runs in a bus callback)."""
    from screen_scene import floor_grid, scan_plan

    from labelbot.service.screen.bridge import scan_map

    plan = scan_plan()
    if bad == "nan_stop":
        plan["stops"][0]["x_m"] = float("nan")
    elif bad == "huge_stop":
        plan["stops"][0]["y_m"] = 1e300
    elif bad == "short_pose":
        plan["targets"][0]["T_world_object"] = [1.0, 2.0]
    else:
        plan["targets"][0]["dimensions_m"] = "large"
    with caplog.at_level("WARNING", logger="labelbot"):
        assert scan_map(plan, floor_grid()) is None
    lines = [r for r in caplog.records if "cannot draw the scan's plan" in r.getMessage()]
    assert len(lines) == 1 and lines[0].exc_info is None
