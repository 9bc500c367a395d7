"""The demo says why the 3° check rejected a round (its console and report.txt showed a "rejected" round
that nothing explained): the check's angles, and which point of the P1→P2 edge was measured and touched
how far off the true edge."""
from __future__ import annotations

import numpy as np

from labelbot.service.demo.explain import check_outcome, outcome_text
from labelbot.service.demo.report import format_report

TRUE = {"P1": [0.0, 0.0, 0.5], "P2": [0.4, 0.0, 0.5]}                 # world frame, the true edge along x
CHECK_BAD = {"accepted": False, "angle_p1p2_deg": 0.2, "angle_aux_deg": 4.2, "tolerance_deg": 3.0}


def test_a_rejection_names_the_point_furthest_off_the_edge():
    touched = {"P1": [0.0, 0.001, 0.5], "Aux1": [0.13, 0.0, 0.5], "Aux2": [0.27, 0.005, 0.5], "P2": [0.4, 0.0, 0.5]}
    T_wc = np.eye(4)
    T_wc[:3, 3] = [0.0, -1.0, 0.0]                                      # the camera 1 m behind, its frame shifted
    measured = {n: (np.asarray(p) - T_wc[:3, 3]).tolist() for n, p in touched.items()}
    measured["Aux2"][2] += 0.01                                        # the fingertip's depth: 1 cm more off
    o = check_outcome(CHECK_BAD, touched, TRUE, None, measured, T_wc)
    assert o["worst_point"] == "Aux2" and not o["accepted"] and abs(o["difference_deg"] - 4.0) < 1e-9
    assert abs(o["touched_off_edge_m"] - 0.005) < 1e-4 and abs(o["measured_off_edge_m"] - np.hypot(0.005, 0.01)) < 1e-4
    text = outcome_text(o)
    assert text.startswith("the 3° check rejected the points: P1→P2 0.2° and Aux1→Aux2 4.2° from the camera's x axis, "
                           "4.0° apart, more than 3.0°: Aux2 measured 1.1 cm off the P1–P2 edge, touched 0.5 cm off")
    assert "pointing error" in text and "asked to point again" in text


def test_the_scenes_deliberate_mistake_is_named_as_such():
    touched = {"P1": [0.0, 0.0, 0.5], "Aux1": [0.13, 0.04, 0.5], "Aux2": [0.27, 0.0, 0.5]}
    o = check_outcome(CHECK_BAD, touched, TRUE, "Aux1")
    assert o["mistake"] and o["worst_point"] == "Aux1" and o["measured_off_edge_m"] is None
    assert "Aux1 touched 4.0 cm off the P1–P2 edge (the scene's deliberate mistake)" in outcome_text(o)


def test_an_accepted_check_and_the_reports_section():
    ok = check_outcome({"accepted": True, "angle_p1p2_deg": 0.5, "angle_aux_deg": 0.2, "tolerance_deg": 3.0}, {}, TRUE)
    assert outcome_text(ok) == ("the 3° check accepted the box: P1→P2 0.5° and Aux1→Aux2 0.2° from the camera's x "
                                "axis, 0.3° apart (at most 3.0°)")
    bad = check_outcome(CHECK_BAD, {"Aux2": [0.27, 0.005, 0.5]}, TRUE)
    text = format_report({"session": "s", "n_views": 0, "objects": [], "checks": [bad, ok]})
    assert "the 3° check (P1→P2 against Aux1→Aux2), 2 round(s)" in text
    assert "  round 1: the 3° check rejected" in text and "  round 2: the 3° check accepted" in text
