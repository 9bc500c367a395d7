"""`labelbot inspect` run as a real process on the real photos with the real model."""
from __future__ import annotations

import csv
import json
import pathlib
import subprocess
import sys

import cv2
import numpy as np
import pytest

PHOTOS = pathlib.Path(__file__).parent / "data" / "hand_gestures"
ROWS = {row["file"]: row for row in csv.DictReader((PHOTOS / "labels.csv").open(newline=""))}
GESTURES = {"closed_fist": "fist", "open_palm": "open_palm", "thumb_up": "thumb_up"}


def expected_gestures(file: str) -> list[str]:
    """Our gesture names left to right in the photo (labels.csv order)."""
    label = ROWS[file]["gesture"]
    if label == "none":
        return []
    return ["pointing" if g.startswith("index_pointing") else GESTURES[g] for g in label.split("+")]


def expected_hands(file: str) -> list[str]:
    return ["right" if "right hand" in p else "left" for p in ROWS[file]["hands_left_to_right_in_image"].split("|")]


def inspect(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "labelbot.service.cli", "inspect", *args],
                          capture_output=True, text=True, timeout=300)


def json_lines(stdout: str) -> dict[str, dict]:
    reports = [json.loads(line) for line in stdout.splitlines() if line.strip()]
    return {pathlib.Path(r["image"]).name: r for r in reports}


@pytest.fixture(scope="module")
def reports() -> dict[str, dict]:
    done = inspect("--json", *[str(PHOTOS / f) for f in ROWS])
    assert done.returncode == 0, done.stderr
    out = json_lines(done.stdout)
    assert sorted(out) == sorted(ROWS)
    return out


COUNT_MISSES = {
    "two_hands_thumbs_up.jpg": "measured: the two overlapping thumbs-up hands come out as ONE hand "
                               "(handedness 0.70; also at detection confidence 0.1)",
}


@pytest.mark.parametrize("file", [
    pytest.param(f, marks=pytest.mark.xfail(reason=COUNT_MISSES[f], strict=True)) if f in COUNT_MISSES else f
    for f in ROWS])
def test_number_of_hands(reports, file):
    assert len(reports[file]["hands"]) == int(ROWS[file]["num_hands"])


@pytest.mark.parametrize("file", [f for f in ROWS if ROWS[f]["gesture"] != "none"])
def test_gestures(reports, file):
    found = [h["gesture"] for h in reports[file]["hands"]]
    expected = expected_gestures(file)
    if file in COUNT_MISSES:   # fewer hands found: each found hand still shows the photo's gesture
        assert found and set(found) <= set(expected)
    else:
        assert found == expected
    for hand in reports[file]["hands"]:
        assert 0.0 < hand["gesture_score"] <= 1.0


@pytest.mark.parametrize("file", [f for f in ROWS if ROWS[f]["handedness_confidence"] == "medium"])
def test_handedness(reports, file):
    assert [h["handedness"] for h in reports[file]["hands"]] == expected_hands(file)


def test_report_fields(reports):
    report = reports["two_hands_palm_and_fist.jpg"]
    assert (report["width"], report["height"]) == (800, 600)
    for hand in report["hands"]:
        assert set(hand) == {"handedness", "handedness_score", "gesture", "gesture_score", "landmarks_px",
                             "fingertip_px"}
        assert len(hand["landmarks_px"]) == 21 and all(len(p) == 2 for p in hand["landmarks_px"])
        assert hand["fingertip_px"] == hand["landmarks_px"][8]
    # The open palm's index fingertip is high up on the left, inside its upstream box 33,41-257,380.
    u, v = report["hands"][0]["fingertip_px"]
    assert 33 <= u <= 257 and 41 <= v <= 120


def test_unreadable_image_is_named_and_others_still_processed(tmp_path):
    broken = tmp_path / "broken.jpg"
    broken.write_text("this is not a JPEG")
    done = inspect("--json", str(broken), str(PHOTOS / "fist_01.jpg"), str(tmp_path / "missing.png"))
    assert done.returncode == 2
    assert "broken.jpg" in done.stderr and "missing.png" in done.stderr
    out = json_lines(done.stdout)
    assert list(out) == ["fist_01.jpg"] and out["fist_01.jpg"]["hands"][0]["gesture"] == "fist"


def test_mirrored_flag_and_text_output(tmp_path):
    flipped = tmp_path / "fist_02_flipped.png"
    cv2.imwrite(str(flipped), np.ascontiguousarray(cv2.imread(str(PHOTOS / "fist_02.jpg"))[:, ::-1]))
    done = inspect("--mirrored", str(flipped))
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert "1 hand(s)" in lines[0]
    assert lines[1].split()[:2] == ["right", "hand"] and "gesture fist" in lines[1]


def write_intrinsics(path: pathlib.Path, **extra) -> dict:
    spec = {"width": 800, "height": 600, "fx": 600.0, "fy": 610.0, "cx": 399.5, "cy": 299.5, **extra}
    path.write_text(json.dumps(spec))
    return spec


def test_fingertip_3d_from_depth_and_draw(tmp_path):
    # A wall 1.2 m away everywhere except a hole (no reading) at the left half.
    depth_mm = np.full((600, 800), 1200, np.uint16)
    depth_mm[:, :400] = 0
    depth_png = tmp_path / "depth.png"
    assert cv2.imwrite(str(depth_png), depth_mm)
    spec = write_intrinsics(tmp_path / "camera.json")
    draw = tmp_path / "drawn"
    done = inspect("--json", "--depth", str(depth_png), "--intrinsics", str(tmp_path / "camera.json"),
                   "--draw", str(draw), str(PHOTOS / "two_hands_fists.jpg"))
    assert done.returncode == 0, done.stderr
    left_in_image, right_in_image = json_lines(done.stdout)["two_hands_fists.jpg"]["hands"]
    assert left_in_image["fingertip_m"] is None and left_in_image["fingertip_depth_reason"]
    u, v = right_in_image["fingertip_px"]
    expected = [(u - spec["cx"]) / spec["fx"] * 1.2, (v - spec["cy"]) / spec["fy"] * 1.2, 1.2]
    assert right_in_image["fingertip_m"] == pytest.approx(expected, abs=1e-4)
    assert right_in_image["fingertip_depth_reason"] is None

    drawn = cv2.imread(str(draw / "two_hands_fists_hands.png"))
    original = cv2.imread(str(PHOTOS / "two_hands_fists.jpg"))
    assert drawn.shape == original.shape
    assert np.array_equal(drawn[int(round(v)), int(round(u))], [0, 0, 255])  # the fingertip dot
    assert np.abs(drawn.astype(int) - original).sum() > 0


def test_depth_scale_of_tum_style_intrinsics(tmp_path):
    depth_raw = np.full((600, 800), 6000, np.uint16)   # 6000 / 5000 = 1.2 m
    assert cv2.imwrite(str(tmp_path / "depth.png"), depth_raw)
    write_intrinsics(tmp_path / "camera.json", depth_scale=5000.0)
    done = inspect("--json", "--depth", str(tmp_path / "depth.png"), "--intrinsics", str(tmp_path / "camera.json"),
                   str(PHOTOS / "fist_02.jpg"))
    assert done.returncode == 0, done.stderr
    hand, = json_lines(done.stdout)["fist_02.jpg"]["hands"]
    assert hand["fingertip_m"][2] == pytest.approx(1.2, abs=1e-6)


def test_depth_problems_are_named(tmp_path):
    assert cv2.imwrite(str(tmp_path / "small.png"), np.full((10, 10), 1000, np.uint16))
    write_intrinsics(tmp_path / "camera.json")
    done = inspect("--depth", str(tmp_path / "small.png"), "--intrinsics", str(tmp_path / "camera.json"),
                   str(PHOTOS / "fist_02.jpg"))
    assert done.returncode == 2 and "small.png" in done.stderr and "10x10" in done.stderr
    done = inspect("--depth", str(tmp_path / "small.png"), str(PHOTOS / "fist_02.jpg"))
    assert done.returncode == 2 and "--intrinsics" in done.stderr
