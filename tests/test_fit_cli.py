"""`labelbot fit` run as a real subprocess on JSON files."""
from __future__ import annotations

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

LABELBOT = pathlib.Path(sys.executable).parent / "labelbot"

# Level camera, box 0.4 x 0.3 x 0.2 m straight ahead (camera y down).
POINTS = {
    "P0": [-0.2, 0.3, 1.5], "P1": [-0.2, 0.1, 1.5], "P2": [0.2, 0.1, 1.5], "P3": [0.2, 0.1, 1.8],
    "Aux1": [-0.1, 0.1, 1.5], "Aux2": [0.1, 0.1, 1.5],
}


def run_fit(tmp_path, content, *args):
    path = tmp_path / "points.json"
    path.write_text(content if isinstance(content, str) else json.dumps(content))
    return subprocess.run([str(LABELBOT), "fit", str(path), *args], capture_output=True, text=True, timeout=120)


def test_accepted_json_output(tmp_path):
    r = run_fit(tmp_path, POINTS, "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["check"]["accepted"] is True and out["check"]["tolerance_deg"] == 3.0
    assert out["box"]["method"] == "default"
    np.testing.assert_allclose(out["box"]["dimensions_m"], [0.4, 0.3, 0.2], atol=1e-12)
    np.testing.assert_allclose(out["box"]["center_m"], [0.0, 0.2, 1.65], atol=1e-12)
    corners = np.array(out["box"]["corners_m"])
    assert corners.shape == (8, 3)
    np.testing.assert_allclose(corners[4], POINTS["P1"], atol=1e-12)     # top corner above corner 0 is P1
    assert out["points"]["P3"] == {"point_m": [0.2, 0.1, 1.8], "n_samples": 1, "n_inliers": 1, "spread_m": 0.0}


def test_samples_go_through_robust_point_and_paper_method(tmp_path):
    rng = np.random.default_rng(0)
    pts = dict(POINTS)
    samples = np.array(POINTS["P2"]) + rng.normal(scale=0.001, size=(20, 3))
    samples[3] = [0.2, 0.1, 3.0]                                         # a depth spike
    pts["P2"] = samples.tolist()
    r = run_fit(tmp_path, pts, "--json", "--method", "paper", "--tolerance-deg", "5")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["box"]["method"] == "paper" and out["check"]["tolerance_deg"] == 5.0
    p2 = out["points"]["P2"]
    assert p2["n_samples"] == 20 and p2["n_inliers"] == 19 and p2["spread_m"] < 0.005
    assert np.linalg.norm(np.array(p2["point_m"]) - POINTS["P2"]) < 0.002


def test_rejected_by_check_exits_1(tmp_path):
    pts = dict(POINTS, Aux2=[0.1, 0.1, 1.6])                              # Aux line 27 deg off the edge
    r = run_fit(tmp_path, pts)
    assert r.returncode == 1
    assert "REJECTED" in r.stdout and "box (default): length" in r.stdout


def test_tilt_and_up_options(tmp_path):
    r = run_fit(tmp_path, POINTS, "--json", "--up", "0", "-1", "0")
    assert r.returncode == 0, r.stderr
    r2 = run_fit(tmp_path, POINTS, "--json", "--tilt-deg", "0")
    assert json.loads(r.stdout)["box"] == json.loads(r2.stdout)["box"]
    r3 = run_fit(tmp_path, POINTS, "--json", "--tilt-deg", "20")
    rot = np.array(json.loads(r3.stdout)["box"]["rotation"])
    np.testing.assert_allclose(rot[:, 2], [0, -np.cos(np.radians(20)), -np.sin(np.radians(20))], atol=1e-12)


@pytest.mark.parametrize("content, message", [
    ({k: v for k, v in POINTS.items() if k != "Aux1"}, "missing feature point(s): Aux1"),
    (dict(POINTS, P1=[0.0, "NaN", 1.0]), "P1"),
    (json.dumps(POINTS).replace("[-0.2, 0.1, 1.5]", "[-0.2, NaN, 1.5]"), "NaN"),
    (dict(POINTS, P3=[0.6, 0.1, 1.5]), "collinear"),
    ("{not json", "not valid JSON"),
    (dict(POINTS, P2=[[0.2, 0.1, 1.5]] * 3 + [[0.9, 0.1, 1.5]] * 3), "samples rejected"),
])
def test_bad_input_exits_2_with_message(tmp_path, content, message):
    r = run_fit(tmp_path, content)
    assert r.returncode == 2
    assert message in r.stderr and "Traceback" not in r.stderr


def test_unreadable_file_exits_2(tmp_path):
    r = subprocess.run([str(LABELBOT), "fit", str(tmp_path / "nope.json")], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 2 and "cannot read" in r.stderr
