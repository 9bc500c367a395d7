"""The robot's screen fits every robot display: Debian's headless Chromium shows the real page of a
real `labelbot screen` process, fed over loopback zenoh by a scripted service (tests/screen_scene.py)
in every dialog state, at 800x480, 1024x600, 1280x800, 1920x1080 and 600x1024 (portrait). From the
element boxes the page reports: every part and every control is inside the viewport, no two overlap
(the camera image is covered by nothing), every text fits its box, the names drawn in the image and
in the pictogram do not overlap each other, the buttons are at least 9 mm on the smallest display
of each size, and the type scales with the viewport. With LABELBOT_SCREENSHOTS=1 the screenshots of
docs/screen.md are written to docs/figures/screen/."""
from __future__ import annotations

import os
from typing import Any

import pytest
from screen_scene import GRID_WORDS, PLAN_NOTE, ScriptedService, die_box, floor_grid, scan_plan
from screen_util import launch, shot

from labelbot.service.screen.launch import ScreenProcess
from labelbot.wire.bus import free_port

playwright = pytest.importorskip("playwright.sync_api")

# (width, height) -> the diagonal (inches) of the smallest display sold at that size: its pixels per mm
# decide the 9 mm touch target (800x480 is also a 5" panel)
DISPLAYS = {(800, 480): 5.0, (1024, 600): 7.0, (1280, 800): 10.1, (1920, 1080): 13.3, (600, 1024): 7.0}
TOUCH_MM = 9.0
POINT_CD = {"what": "point", "remaining_s": 0.6, "total_s": 1.0, "progress": 0.4, "samples": 12}
CHECK_OK = {"accepted": True, "angle_p1p2_deg": 4.1, "angle_aux_deg": 4.9, "tolerance_deg": 3.0, "reason": None}
CHECK_BAD = {"accepted": False, "angle_p1p2_deg": 4.1, "angle_aux_deg": 9.3, "tolerance_deg": 3.0,
             "reason": "P1→P2 and Aux1→Aux2 differ by 5.2°"}
QUESTION = "Is this the mug? Thumb up to scan, fist to show me its corners."
SESSION = "/var/lib/labelbot/datasets/20261215T101500Z-die"
# state -> what the scripted service says besides it
STATES: dict[str, dict[str, Any]] = {
    "idle": {},
    "name": {},
    "P0": {"countdown": POINT_CD},
    "Aux2": {"countdown": POINT_CD},
    "rejected": {"check": CHECK_BAD, "last_error": "the 3° check failed: P1→P2 and Aux1→Aux2 differ by 5.2°"},
    "ready": {"check": CHECK_OK, "box_camera": "die"},
    "scan": {"check": CHECK_OK, "views_saved": 4, "session": SESSION, "countdown": None,
             "floor_grid": {"map": "missing", "text": GRID_WORDS}},
    "done": {"check": CHECK_OK, "views_saved": 9, "session": SESSION},
    "propose": {"prompt": QUESTION, "proposal": {"name": "mug", "question": QUESTION, "box_camera": "die"}},
}
# for docs/screen.md: P0 at every size, every state's guide at the smallest and the portrait one
SHOTS = {size: {"P0"} | ({"idle", "rejected", "ready", "scan", "done", "propose"} if size in ((800, 480), (600, 1024))
                         else set()) for size in DISPLAYS}

MEASURE = """() => {
  const box = (el) => { const r = el.getBoundingClientRect(); return [r.left, r.top, r.right, r.bottom]; };
  const shown = (el) => el && !el.hidden && getComputedStyle(el).display !== 'none' && el.getBoundingClientRect().width > 0;
  const parts = {};
  for (const id of ['progress', 'prompt', 'notice', 'stage', 'guidecard', 'statecard', 'robotcard', 'buttons'])
    parts[id] = box(document.getElementById(id));
  const inner = {};
  for (const id of ['picto', 'ring', 'guidetext']) { const el = document.getElementById(id); if (shown(el)) inner[id] = box(el); }
  const buttons = [...document.querySelectorAll('#buttons button')].map((b) => ({id: b.id, rect: box(b),
      disabled: b.disabled, fits: b.querySelector('span').scrollWidth <= b.querySelector('span').clientWidth + 0.5}));
  const overflow = [];
  document.querySelectorAll('.fit').forEach((el) => { const s = el.firstElementChild;
      if (s.scrollHeight > el.clientHeight + 1 || s.scrollWidth > el.clientWidth + 1) overflow.push(el.id); });
  document.querySelectorAll('#progress li, #health li, dd, dt').forEach((el) => {
      if (el.scrollWidth > el.clientWidth + 1) overflow.push((el.dataset.step || el.dataset.kind || el.id || el.textContent)); });
  const picto = [...document.querySelectorAll('#picto text')].map((t) => ({name: t.textContent, rect: box(t)}));
  return {parts, inner, buttons, overflow, picto, labels: screenStats.labels, guide: screenStats.guide,
          prompt_px: parseFloat(getComputedStyle(document.querySelector('#prompt span')).fontSize),
          state_px: parseFloat(getComputedStyle(document.querySelector('#state span')).fontSize),
          notice: screenStats.notice, viewport: [innerWidth, innerHeight]};
}"""


def _overlap(a: list[float], b: list[float]) -> bool:
    return min(a[2], b[2]) - max(a[0], b[0]) > 0.5 and min(a[3], b[3]) - max(a[1], b[1]) > 0.5


def _inside(r: list[float], outer: list[float]) -> bool:
    return r[0] >= outer[0] - 0.5 and r[1] >= outer[1] - 0.5 and r[2] <= outer[2] + 0.5 and r[3] <= outer[3] + 0.5


def _pairs_apart(named: dict[str, list[float]], where: str) -> list[str]:
    names = list(named)
    return [f"{where}: {a} overlaps {b}" for i, a in enumerate(names) for b in names[i + 1:] if _overlap(named[a], named[b])]


def layout_problems(m: dict[str, Any], size: tuple[int, int]) -> list[str]:
    """Everything wrong with one measured page at ``size``; empty when it fits."""
    w, h = size
    view = [0.0, 0.0, float(w), float(h)]
    out = [f"{k} is outside the {w}x{h} viewport: {r}" for k, r in m["parts"].items() if not _inside(r, view)]
    out += [f"{b['id']} is outside the viewport" for b in m["buttons"] if not _inside(b["rect"], view)]
    out += _pairs_apart(m["parts"], "page")
    out += _pairs_apart(m["inner"], "guide card")
    out += [f"{k} sticks out of the guide card" for k, r in m["inner"].items() if not _inside(r, m["parts"]["guidecard"])]
    out += _pairs_apart({b["id"]: b["rect"] for b in m["buttons"]}, "buttons")
    out += [f"text does not fit: {x}" for x in m["overflow"]]
    out += [f"{b['id']}: its caption is cut" for b in m["buttons"] if not b["fits"]]
    out += _pairs_apart({f"{t['name']}#{i}": t["rect"] for i, t in enumerate(m["picto"])}, "pictogram names")
    if "picto" in m["inner"]:
        out += [f"pictogram name {t['name']} sticks out" for t in m["picto"] if not _inside(t["rect"], m["inner"]["picto"])]
    out += _pairs_apart({f"{x['name']}#{i}": x["rect"] for i, x in enumerate(m["labels"])}, "names in the image")
    out += [f"image name {x['name']} is outside the image" for x in m["labels"] if not _inside(x["rect"], m["parts"]["stage"])]
    px_per_mm = (w * w + h * h) ** 0.5 / (DISPLAYS[size] * 25.4)
    for b in m["buttons"]:
        r = b["rect"]
        side_mm = min(r[2] - r[0], r[3] - r[1]) / px_per_mm
        if side_mm < TOUCH_MM:
            out.append(f"{b['id']} is {side_mm:.1f} mm, less than {TOUCH_MM} mm on a {DISPLAYS[size]}\" display")
    return out


def _show(svc: ScriptedService, state: str) -> None:
    extra = dict(STATES[state])
    for key in ("box_camera",):
        if extra.get(key) == "die":
            extra[key] = die_box()
    if "proposal" in extra:
        extra["proposal"] = dict(extra["proposal"], box_camera=die_box())
    if state in ("scan", "done"):       # the scan's plan on its floor grid while it lasts, cleared at its end
        svc.publish_plan(scan_plan(active=state == "scan"), floor_grid())
    svc.show(state, **extra)


def _wait(page, condition: str, what: str, timeout_s: float = 15.0) -> None:
    try:
        page.wait_for_function(condition, timeout=timeout_s * 1000)
    except playwright.TimeoutError:
        raise AssertionError(f"{what}: not within {timeout_s:g} s ({condition}); the page has "
                             f"{page.evaluate('JSON.stringify(screenStats)')[:600]}") from None


@pytest.fixture(scope="module")
def screen():
    robot = f"lay{os.getpid()}"
    with ScriptedService(robot) as svc, ScreenProcess(robot, svc.endpoints, free_port()) as scr:
        yield svc, scr


@pytest.mark.slow
@pytest.mark.parametrize("size", list(DISPLAYS), ids=[f"{w}x{h}" for w, h in DISPLAYS])
def test_every_state_fits_the_display(screen, size):
    svc, scr = screen
    w, h = size
    problems: list[str] = []
    with playwright.sync_playwright() as pw:
        browser = launch(pw)
        page = browser.new_page(viewport={"width": w, "height": h}, bypass_csp=True)
        page.goto(scr.url)
        _wait(page, "screenStats.frames > 0 && screenStats.state", "the first image and state", 30)
        for state in STATES:
            _show(svc, state)
            _wait(page, f"screenStats.state === '{state}'", f"state {state}")
            if state == "scan":
                _wait(page, "screenStats.kind === 'preview'", "the last saved view")
            page.wait_for_timeout(400)          # the next heartbeat has drawn it all
            m = page.evaluate(MEASURE)
            problems += [f"{w}x{h} {state}: {p}" for p in layout_problems(m, size)]
            if state == "propose":
                assert m["guide"] == "proposal" and page.inner_text("#guidetext") == QUESTION
            if state in ("P0", "Aux2"):
                assert not page.is_hidden("#ring")                    # the countdown beside the image
            # the type scales with the viewport (a 40 px prompt was small at 1920x1080)
            if state == "P0":
                assert m["prompt_px"] >= 0.045 * min(w, h), m["prompt_px"]
                assert m["state_px"] >= 0.035 * min(w, h), m["state_px"]
            if state in SHOTS[size]:
                shot(page, f"{w}x{h}-{state}", jpeg=True)
        browser.close()
    assert not problems, "\n".join(problems)


@pytest.mark.slow
def test_while_connecting_the_buttons_are_off_and_say_so():
    """The page before the service answers (4 of 8 fresh loads showed "Connecting" for 3 s or more,
    with Start scan drawn enabled): every button disabled and captioned, at every size; once the
    service is there, the state's buttons come on."""
    robot, port = f"con{os.getpid()}", free_port()
    with ScreenProcess(robot, (f"tcp/127.0.0.1:{port}",), free_port()) as scr, playwright.sync_playwright() as pw:
        browser = launch(pw)
        page = browser.new_page(viewport={"width": 800, "height": 480}, bypass_csp=True)
        page.goto(scr.url)
        _wait(page, "screenStats.connected", "the page's WebSocket")
        for size in DISPLAYS:
            page.set_viewport_size({"width": size[0], "height": size[1]})
            page.wait_for_timeout(300)
            m = page.evaluate(MEASURE)
            assert not layout_problems(m, size), layout_problems(m, size)
            assert all(b["disabled"] for b in m["buttons"]), m["buttons"]
            captions = page.eval_on_selector_all("#buttons small", "els => els.map(e => e.textContent)")
            assert captions == ["connecting…"] * 4
            assert "Connecting to the robot" in page.inner_text("#prompt")
            if size == (800, 480):
                shot(page, "800x480-connecting", jpeg=True)
        with ScriptedService(robot, port) as svc:
            svc.show("ready", check=CHECK_OK, box_camera=die_box())
            _wait(page, "screenStats.state === 'ready' && !document.getElementById('b-scan').disabled",
                  "the service's state and its buttons", 30)
            assert page.is_disabled("#b-label") and not page.is_disabled("#b-abort")
            assert page.eval_on_selector_all("#buttons small", "els => els.map(e => e.textContent)") == [""] * 4
        browser.close()


MAP = """() => {
  const q = (sel) => [...document.querySelectorAll('#picto.map ' + sel)];
  const rgb = (el) => getComputedStyle(el).stroke.match(/\\d+/g).slice(0, 3).map(Number);
  return {grid: q('image.grid').map((e) => e.getAttribute('href').slice(0, 22)),
          stops: Object.fromEntries(['visited', 'next', 'ahead', 'refused'].map(
              (k) => [k, q('.stop.' + k).map((e) => e.dataset.stop)])),
          path: q('polyline.path').map((e) => e.getAttribute('points').trim().split(/\\s+/).length),
          footprints: q('polygon.footprint').length,
          sides: Object.fromEntries(q('line.side').map((e) => [e.dataset.face, rgb(e)])),
          text: q('text.sides').map((e) => e.textContent),
          guide: document.getElementById('guidetext').innerText};
}"""


@pytest.mark.slow
def test_the_scan_draws_its_plan_on_the_floor_grid(screen):
    """In the scan the guide card is the plan's top-down map: the grid, the target's footprint with its sides
    coloured by coverage and "2 of 4 sides seen", each stop an arrow in its state's colour, the path ahead,
    and under it the plan's note and the grid's warning (no map published); gone when the plan ends."""
    svc, scr = screen
    with playwright.sync_playwright() as pw:
        browser = launch(pw)
        page = browser.new_page(viewport={"width": 800, "height": 480}, bypass_csp=True)
        page.goto(scr.url)
        _wait(page, "screenStats.state", "the first state", 30)
        _show(svc, "scan")
        _wait(page, "screenStats.state === 'scan' && screenStats.map && screenStats.map.grid", "the scan's map")
        m = page.evaluate(MAP)
        assert m["grid"] == ["data:image/png;base64,"], m
        assert m["stops"] == {"visited": ["1"], "refused": ["2"], "next": ["3"], "ahead": ["4"]}, m["stops"]
        assert m["path"] == [2] and m["footprints"] == 1, m                  # next -> ahead, refused left out
        red, green = (lambda c: c[0] > 150 and c[1] < 100), (lambda c: c[1] > 150 and c[0] < 100)
        assert green(m["sides"]["-x"]) and green(m["sides"]["-y"]), m["sides"]
        assert red(m["sides"]["+y"]) and not green(m["sides"]["+x"]), m["sides"]
        assert m["text"] == ["2 of 4 sides seen"]
        assert PLAN_NOTE in m["guide"] and GRID_WORDS in m["guide"], m["guide"]
        svc.publish_plan(scan_plan(active=False))
        _wait(page, "screenStats.map === null && !document.querySelector('#picto.map')", "the map cleared")
        browser.close()
