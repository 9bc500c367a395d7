"""The robot's screen in a real browser: `labelbot screen` as its own process beside a running
demo (the real service against the simulated world, over zenoh) or `labelbot run`, shown by
Debian's headless Chromium. Screenshots of each phase go to docs/figures/screen/ with LABELBOT_SCREENSHOTS=1."""
from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import threading
import time

import pytest
import service_util as su_run
from screen_util import launch, shot

from labelbot.service.screen.launch import ScreenProcess
from labelbot.wire.bus import free_port

playwright = pytest.importorskip("playwright.sync_api")
BIN = pathlib.Path(sys.executable).with_name("labelbot")
HALF = {"camera": {"resolution_scale": 0.5}, "noise": False}
VIEWPORT = {"width": 1280, "height": 800}


def _state_is(page, state: str, timeout_s: float = 120.0) -> None:
    page.wait_for_function(f"window.screenStats && screenStats.state === {json.dumps(state)}",
                           timeout=timeout_s * 1000)


@pytest.mark.slow
def test_the_page_follows_a_demo_session(tmp_path):
    from labelbot.service.demo.run import run_demo
    robot = f"scr{os.getpid()}"
    box: dict = {}
    screen_up, page_up = threading.Event(), threading.Event()

    def on_ready(endpoints) -> None:
        box["screen"] = ScreenProcess(robot, endpoints, free_port()).start()
        screen_up.set()
        if not page_up.wait(120):
            raise RuntimeError("the browser did not open the screen")

    def demo() -> None:
        try:
            box["result"] = run_demo("tiny", plan="list", seed=1, out_dir=tmp_path, overrides=HALF, progress=None, teach="corners",
                                     max_sim_s=150, robot=robot, on_ready=on_ready)
        except BaseException as exc:  # noqa: BLE001 - handed to the test thread
            box["error"] = exc
            screen_up.set()

    runner = threading.Thread(target=demo, daemon=True)
    runner.start()
    try:
        with playwright.sync_playwright() as pw:
            browser = launch(pw)
            page = browser.new_page(viewport=VIEWPORT, bypass_csp=True)  # the page keeps its CSP; the test evaluates JS
            assert screen_up.wait(180) and "error" not in box, box.get("error")
            page.goto(box["screen"].url)
            _state_is(page, "idle", 60)
            # the state the service reports, and its drivers, all alive
            page.wait_for_function("document.querySelectorAll('#health li.alive').length >= 6", timeout=30000)
            page_up.set()                     # the simulated person starts
            page.wait_for_function("screenStats.frames > 0 && screenStats.kind === 'camera'", timeout=60000)
            shot(page, "1-start")
            _state_is(page, "P0")
            assert "P0" in page.inner_text("#prompt")
            assert page.inner_text("#lname") == "box" and page.inner_text("#lowner") == "lab"
            assert "now" in page.get_attribute("#progress li[data-step='P0']", "class")
            # the simulated person holds the left fist: the countdown ring shows it
            page.wait_for_function("!document.getElementById('ring').hidden", timeout=120000, polling=20)
            assert page.get_attribute("#ring", "data-what") == "point"
            shot(page, "2-countdown")
            _state_is(page, "P2")
            page.wait_for_function("screenStats.points >= 2", timeout=30000)
            # the box, once fitted and checked, is drawn in the image (the initial 2D and 3D label)
            page.wait_for_function("screenStats.state === 'ready' && screenStats.box > 0", timeout=120000)
            assert "Box fits" in page.inner_text("#notice")
            shot(page, "3-box")
            # during the scan: the last saved view with its labels
            page.wait_for_function("screenStats.kind === 'preview'", timeout=120000)
            # the label follows with the next state message (the frame and the state travel apart)
            page.wait_for_function("document.getElementById('viewlabel').textContent.includes('last saved view')",
                                   timeout=10000)
            # ... and the service's own plan (scan_plan) as the guide card's map: its stops around the box
            page.wait_for_function("screenStats.map && screenStats.map.stops >= 1 && screenStats.map.targets === 1",
                                   timeout=30000)
            shot(page, "4-scan")
            runner.join(timeout=240)
            assert "error" not in box, box.get("error")
            assert box["result"].views == 3
            browser.close()
    finally:
        page_up.set()
        runner.join(timeout=60)
        if "screen" in box:
            box["screen"].stop()


@pytest.fixture()
def service(tmp_path, data_dir):
    port = free_port()
    robot = f"scr{os.getpid()}r"
    cfg = su_run.replay_config(tmp_path, data_dir, robot, port, rate_hz=5.0, hands_extra="split = false")
    proc, env = su_run.start(cfg, tmp_path, output=False)
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        out = subprocess.run([str(BIN), "ctl", "status", "--robot", robot, "--timeout", "3"], env=env,
                             capture_output=True, text=True, timeout=60)
        if out.returncode == 0:
            break
        time.sleep(0.5)
    else:
        proc.kill()
        raise AssertionError("the service did not start")
    yield robot, env
    proc.terminate()
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()


@pytest.mark.slow
def test_buttons_change_the_service_state(service):
    robot, env = service
    with ScreenProcess(robot, (), free_port(), env=env) as screen, playwright.sync_playwright() as pw:
        browser = launch(pw)
        page = browser.new_page(viewport=VIEWPORT, bypass_csp=True)  # the page keeps its CSP; the test evaluates JS
        page.goto(screen.url)
        _state_is(page, "idle", 60)
        assert page.is_disabled("#b-scan")            # nothing to scan yet
        page.click("#b-label")
        page.fill("#labeltext", "start multimeter space park space room one zero four end")
        shot(page, "5-type-label")
        page.click("#labelsend")
        _state_is(page, "touch", 30)                # the default teach: one touch
        assert (page.inner_text("#lname"), page.inner_text("#lowner"), page.inner_text("#lplace")) == \
            ("multimeter", "park", "room 104")
        page.click("#b-abort")
        _state_is(page, "idle", 30)
        out = subprocess.run([str(BIN), "ctl", "status", "--json", "--robot", robot], env=env,
                             capture_output=True, text=True, timeout=60)
        assert json.loads(out.stdout)["state"] == "idle"
        browser.close()
