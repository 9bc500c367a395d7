"""What the screen shows per dialog state (service/screen/guide.py) and its pictogram of the box
(service/screen/pictogram.py): the pictogram agrees with the fit's corner order, the buttons follow
the state and are all off before the service answered, a state the page does not know still works."""
from __future__ import annotations

import numpy as np
import pytest

from labelbot.dialogs.flow import STATE_NAMES
from labelbot.service.geometry.cuboid import (
    AUX_ALONG_P1P2,
    CORNER_SIGNS,
    POINT_CORNERS,
    feature_point_signs,
    fit_default,
)
from labelbot.service.screen.guide import PRESENTATION, STEPS, buttons, progress, ui_model
from labelbot.service.screen.pictogram import hidden_corner, pictogram
from labelbot.wire.types import POINT_NAMES


def _pose(yaw: float, t: tuple[float, float, float]) -> np.ndarray:
    """An upright box in the camera frame (x right, y down, z forward): object z = camera −y."""
    c, s = np.cos(yaw), np.sin(yaw)
    R_cam_world = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])      # world x right, y forward, z up
    R = R_cam_world @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


@pytest.mark.parametrize("dims, yaw", [((0.4, 0.3, 0.25), 0.0), ((0.12, 0.5, 0.08), 0.3), ((1.0, 0.6, 0.9), -0.4)])
def test_the_pictogram_points_are_the_corners_the_fit_gives_them(dims, yaw):
    """Points taken where the pictogram shows them give, fitted, a box whose corners P0..P3 are
    CORNER order 0, 4, 5, 6 (docs/conventions.md) and Aux1/Aux2 on its P1→P2 edge."""
    T = _pose(yaw, (0.1, 0.2, 1.5))
    half = np.asarray(dims) / 2.0
    points = {n: T[:3, :3] @ (s * half) + T[:3, 3] for n, s in feature_point_signs().items()}
    box = fit_default(points)
    corners = box.corners()
    for name, i in POINT_CORNERS.items():
        np.testing.assert_allclose(corners[i], points[name], atol=1e-6)
    for name, f in AUX_ALONG_P1P2.items():
        np.testing.assert_allclose(points[name], corners[4] + f * (corners[5] - corners[4]), atol=1e-6)
    np.testing.assert_allclose(np.sort(box.dimensions_m), np.sort(dims), atol=1e-6)


def test_the_pictogram_draws_the_box_as_the_camera_sees_it():
    pic = pictogram()
    c, p = np.asarray(pic["corners"]), {k: np.asarray(v) for k, v in pic["points"].items()}
    assert list(p) == list(POINT_NAMES)
    assert np.all(c >= 0) and np.all(c[:, 0] <= pic["width"]) and np.all(c[:, 1] <= 1)
    assert p["P0"][1] > p["P1"][1] and abs(p["P0"][0] - p["P1"][0]) < 1e-6      # P0 right below P1
    assert p["P2"][0] > p["P1"][0] and abs(p["P2"][1] - p["P1"][1]) < 1e-6      # the front top edge, left to right
    assert p["P3"][0] > p["P2"][0] and p["P3"][1] < p["P2"][1]                  # behind P2: up and to the right
    assert p["P1"][0] < p["Aux1"][0] < p["Aux2"][0] < p["P2"][0]
    for name, i in POINT_CORNERS.items():
        np.testing.assert_allclose(p[name], c[i])
    # the hidden corner is the one at the bottom, back, left; its three edges are drawn dashed
    assert tuple(CORNER_SIGNS[hidden_corner()]) == (-1, 1, -1)
    assert sum(hidden for _, _, hidden in pic["edges"]) == 3
    # the names of the four points on the front top edge go to four different places
    spots = {n: tuple(pic["labels"][n]["at"]) for n in ("P1", "Aux1", "Aux2", "P2")}
    assert len(set(spots.values())) == 4
    assert pic["labels"]["Aux1"]["at"][1] > p["Aux1"][1] > pic["labels"]["Aux2"]["at"][1]   # one under, one above


def test_a_proposed_box_is_drawn_with_its_own_proportions():
    flat = pictogram((0.6, 0.4, 0.05))
    c = np.asarray(flat["corners"])
    height = c[0][1] - c[4][1]
    length = c[1][0] - c[0][0]
    assert length > 2.5 * height                     # a flat box looks flat (within 1:4)
    assert pictogram((0, 1, 1)) == pictogram()       # nonsense dimensions: the default drawing


def _status(state: str, **extra) -> dict:
    return {"state": state, "object": None, "point_names": [], "views_saved": 0, **extra}


def test_every_dialog_state_has_its_presentation():
    assert set(STATE_NAMES) <= set(PRESENTATION)
    assert STEPS == ("name", *POINT_NAMES, "check", "scan", "views")


def test_the_progress_strip_follows_the_dialog():
    strip = {s["step"]: s["cls"] for s in progress(_status("P2", object="mug", point_names=["P0", "P1"]))}
    assert strip["name"] == "done" and strip["P0"] == strip["P1"] == "done" and strip["P2"] == "now"
    assert strip["P3"] == "" and strip["check"] == ""
    rejected = {s["step"]: s["cls"] for s in progress(_status("rejected", object="mug", point_names=list(POINT_NAMES)))}
    assert rejected["check"] == "now failed"
    done = progress(_status("done", object="mug", point_names=list(POINT_NAMES), views_saved=9))
    assert done[-1] == {"step": "views", "text": "9 views", "cls": "now"}


def test_buttons_follow_the_state_and_are_off_while_connecting():
    assert buttons(_status("ready"), connected=False) == {"cancel": False, "abort": False, "scan": False, "label": False}
    assert buttons(_status("ready"), connected=True) == {"cancel": True, "abort": True, "scan": True, "label": False}
    assert buttons(_status("idle"), connected=True) == {"cancel": False, "abort": False, "scan": False, "label": True}
    # from idle, Start scan scans the known objects, when there are any
    assert buttons(_status("idle", known_objects=[{"id": "mug", "name": "mug"}]), connected=True)["scan"]
    assert buttons(_status("scan"), connected=True) == {"cancel": False, "abort": True, "scan": False, "label": False}


def test_a_state_the_page_does_not_know_and_a_proposal():
    """A new dialog state shows its prompt with Cancel and Abort; a status with a proposal shows it."""
    ui = ui_model(_status("confirm_touch"), connected=True)
    assert ui["guide"] == "prompt" and ui["buttons"]["cancel"] and ui["buttons"]["abort"]
    assert not any(s["cls"].startswith("now") for s in ui["steps"])
    box = {"dimensions_m": [0.1, 0.1, 0.12], "T_camera_object": np.eye(4).tolist()}
    ui = ui_model(_status("confirm_touch", proposal={"name": "mug", "box_camera": box}), connected=True)
    assert ui["guide"] == "proposal" and ui["proposal"]["question"] == "Is this the mug?"
    assert ui["proposal"]["pictogram"]["corners"]


def test_done_says_what_was_saved_and_what_next():
    ui = ui_model(_status("done", object="mug", views_saved=9, session="/data/20261215T1015Z-mug"), connected=True)
    assert ui["saved"]["object"] == "mug" and ui["saved"]["views"] == 9 and ui["saved"]["where"].endswith("-mug")
    assert "start" in ui["saved"]["next"]
    assert ui_model(_status("idle"), connected=True)["saved"] is None
