"""One touch on real RGB-D frames nobody here made (tests/data, sources and licences in each SOURCE.md):
`labelbot propose` as a real subprocess, its box checked against what the objects are."""
from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

LABELBOT = pathlib.Path(sys.executable).parent / "labelbot"
DATA = pathlib.Path(__file__).parent / "data"
PCL = DATA / "rgbd_pcl_kinect"
PCL_FRAME = "frame_20121214T142255.814212"
MILK = DATA / "rgbd_pcl_kinect_milk"
TUM = DATA / "rgbd_tum_single_frame"
MAX_OBJECT_M = 2.0


def propose(color: pathlib.Path, depth: pathlib.Path, camera: pathlib.Path, u: float, v: float,
            *extra: str) -> tuple[int, dict]:
    r = subprocess.run([str(LABELBOT), "propose", "--color", str(color), "--depth", str(depth),
                        "--intrinsics", str(camera), "--touch", str(u), str(v), "--json", *extra],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode in (0, 1), r.stderr
    assert "Traceback" not in r.stderr
    return r.returncode, json.loads(r.stdout)


def pcl(u: float, v: float, *extra: str) -> tuple[int, dict]:
    return propose(PCL / f"{PCL_FRAME}_rgb.tiff", PCL / f"{PCL_FRAME}_depth.tiff", PCL / "camera.json", u, v, *extra)


def milk(u: float, v: float) -> tuple[int, dict]:
    return propose(MILK / "color.png", MILK / "depth.png", MILK / "camera.json", u, v)


def tum(u: float, v: float) -> tuple[int, dict]:
    return propose(TUM / "TUM_color.png", TUM / "TUM_depth.png", TUM / "camera.json", u, v)


def horizontal(out: dict) -> list[float]:
    """The box's two horizontal dimensions, smaller first (which one is the length is a choice)."""
    return sorted(out["box"]["dimensions_m"][:2])


def test_cardboard_box_on_the_carpet(tmp_path):
    code, out = pcl(440, 230, "--draw", str(tmp_path / "box.png"))
    assert code == 0 and out["ok"], out["reason"]
    # the reference (SOURCE.md): the top face 15.4 x 24.3 cm from hand-picked corners, 8.5 cm above the floor
    np.testing.assert_allclose(horizontal(out), [0.154, 0.243], atol=0.015)
    assert abs(out["box"]["dimensions_m"][2] - 0.085) <= 0.01
    assert out["confidence"] >= 0.7 and out["mask_pixels"] > 5000
    assert (tmp_path / "box.png").stat().st_size > 10_000
    corners = np.array(out["box"]["corners_m"])
    assert corners.shape == (8, 3)
    # the corner order of docs/conventions.md: corner i + 4 above corner i, by the box's height
    np.testing.assert_allclose(np.linalg.norm(corners[4:] - corners[:4], axis=1), out["box"]["dimensions_m"][2], atol=1e-5)


def test_laptop_leaning_beside_the_box_is_not_standing_on_the_box():
    # touched high on the lid, above the box's top: the support is still the floor
    code, out = pcl(250, 230)
    assert code == 0, out["reason"]
    length, depth, height = out["box"]["dimensions_m"]
    # a 15" MacBook Pro leaning back 28.7 deg: 36.4 wide, 14.1 deep, 23.0 tall (SOURCE.md)
    assert abs(length - 0.364) <= 0.015 and abs(height - 0.230) <= 0.015
    # measured: 11.5 cm deep, 2.6 cm short (the lid's foot lies in the fold band at the floor, its back is hidden)
    assert 0.10 <= depth <= 0.16


def test_a_touch_on_the_carpet_is_refused():
    code, out = pcl(300, 400)
    assert code == 1 and not out["ok"]
    assert "floor" in out["reason"]


def test_milk_carton_detergent_and_clorox():
    code, carton = milk(280, 150)
    assert code == 0, carton["reason"]
    # a US half-gallon carton: 9.5 x 9.5 cm base, 24.3 cm to its gable's top in the cloud
    np.testing.assert_allclose(horizontal(carton), [0.095, 0.095], atol=0.012)
    assert abs(carton["box"]["dimensions_m"][2] - 0.243) <= 0.015
    code, clorox = milk(450, 170)
    assert code == 0, clorox["reason"]
    assert abs(clorox["box"]["dimensions_m"][2] - 0.260) <= 0.015
    assert abs(max(horizontal(clorox)) - 0.112) <= 0.015
    code, detergent = milk(140, 230)
    assert code == 0, detergent["reason"]
    assert abs(detergent["box"]["dimensions_m"][2] - 0.208) <= 0.015
    assert abs(max(horizontal(detergent)) - 0.107) <= 0.015
    # three separate boxes, none holding another's centre
    centres = [np.array(o["box"]["center_m"]) for o in (carton, clorox, detergent)]
    assert min(np.linalg.norm(a - b) for i, a in enumerate(centres) for b in centres[i + 1:]) > 0.12


def test_milk_floor_is_refused():
    code, out = milk(300, 350)
    assert code == 1 and "floor" in out["reason"]


def test_office_die_is_a_cube_sized_box():
    code, out = tum(148, 218)
    assert code == 0, out["reason"]
    L, W, H = out["box"]["dimensions_m"]
    assert 0.14 <= max(L, W) <= 0.19 and 0.14 <= H <= 0.19
    # measured: its depth comes out 10 cm, not 16 (the far part of its top is lost in the Kinect v1's noise
    # at 2 m: no depth reading there tells where it ends); the front face is placed by its own points
    assert min(L, W) >= 0.08


@pytest.mark.parametrize("uv", [(300, 238), (275, 225), (420, 80), (600, 120)])
def test_office_desk_or_partition_touch_is_refused_or_desk_sized(uv):
    code, out = tum(*uv)
    if code == 1:
        assert out["reason"]
        return
    assert max(out["box"]["dimensions_m"]) <= MAX_OBJECT_M


def test_bad_input_is_one_line_and_exit_2(tmp_path):
    r = subprocess.run([str(LABELBOT), "propose", "--color", str(tmp_path / "none.png"), "--depth",
                        str(PCL / f"{PCL_FRAME}_depth.tiff"), "--intrinsics", str(PCL / "camera.json"),
                        "--touch", "1", "1"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "none.png" in r.stderr
    r = subprocess.run([str(LABELBOT), "propose", "--color", str(PCL / f"{PCL_FRAME}_rgb.tiff"), "--depth",
                        str(PCL / f"{PCL_FRAME}_depth.tiff"), "--intrinsics", str(PCL / "camera.json"),
                        "--touch", "900", "1"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "outside" in r.stderr


def test_fit_snaps_six_points_to_the_frames_points(tmp_path):
    """`labelbot fit POINTS.json --color --depth --intrinsics`: the six-point box refined against the
    frame's points (the service's snap). Six points 8 mm off the cardboard box's corners (its proposal's)
    give a box that the snap brings to within a centimetre of the measured 15.4 x 24.3 x 8.5 cm."""
    from labelbot.service.core.touch_teaching import box_feature_points

    code, out = pcl(440, 230)
    assert code == 0
    corners = np.array(out["box"]["corners_m"])
    rng = np.random.default_rng(3)
    points = {k: (np.asarray(v) + rng.normal(0.0, 0.008, 3)).tolist() for k, v in box_feature_points(corners).items()}
    path = tmp_path / "points.json"
    path.write_text(json.dumps(points))
    up = out["details"]["up"]
    r = subprocess.run([str(LABELBOT), "fit", str(path), "--json", "--up", *map(str, up),
                        "--color", str(PCL / f"{PCL_FRAME}_rgb.tiff"), "--depth", str(PCL / f"{PCL_FRAME}_depth.tiff"),
                        "--intrinsics", str(PCL / "camera.json")], capture_output=True, text=True, timeout=120)
    assert r.returncode in (0, 1), r.stderr
    result = json.loads(r.stdout)
    snapped = result["snapped"]
    assert snapped["method"] == "snapped" and snapped["shape"] == "box"
    assert len(snapped["corners_m"]) == 8 and set(snapped) >= {"dimensions_m", "center_m", "rotation", "faces"}
    np.testing.assert_allclose(sorted(snapped["dimensions_m"][:2]), [0.154, 0.243], atol=0.015)
    assert abs(snapped["dimensions_m"][2] - 0.085) <= 0.01
    r = subprocess.run([str(LABELBOT), "fit", str(path), "--color", str(PCL / f"{PCL_FRAME}_rgb.tiff")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "go together" in r.stderr
