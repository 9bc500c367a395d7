"""Why the 3° check rejected a round of pointing in the demo, in words for its console and report.

The check (service/geometry/cuboid.py) compares the directions of P1→P2 and Aux1→Aux2 against the
camera's x axis; more than ``tolerance_deg`` apart, the dialog asks the person to point again. In the
simulation the truth says why: where the simulated person's finger touched each point of the P1→P2
edge, and how far that is from the true edge (its pointing noise, or the scene's deliberate
``[person] mistake``).
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt

EDGE_POINTS = ("P1", "Aux1", "Aux2", "P2")


def _off_edge_m(p: npt.ArrayLike, a: np.ndarray, b: np.ndarray) -> float:
    """Distance of ``p`` from the line through ``a`` and ``b``."""
    d = (b - a) / max(float(np.linalg.norm(b - a)), 1e-12)
    v = np.asarray(p, float) - a
    return float(np.linalg.norm(v - d * (v @ d)))


def check_outcome(check: Mapping[str, Any] | None, touched: Mapping[str, npt.ArrayLike],
                  true_points: Mapping[str, npt.ArrayLike], mistake: str | None = None,
                  measured_camera: Mapping[str, npt.ArrayLike] | None = None,
                  T_world_camera: npt.ArrayLike | None = None) -> dict[str, Any]:
    """The check's angles and, of the points on the P1→P2 edge, the one furthest off the true edge as
    measured (``measured_camera``: the service's points, camera frame; ``T_world_camera``: the true
    camera then), with how far off the simulated person touched it (``touched``, world frame);
    ``mistake``: the point the scene's person placed wrongly on purpose this round."""
    c = dict(check or {})
    a12, aux = c.get("angle_p1p2_deg"), c.get("angle_aux_deg")
    out: dict[str, Any] = {"accepted": bool(c.get("accepted")), "angle_p1p2_deg": a12, "angle_aux_deg": aux,
                           "difference_deg": None if a12 is None or aux is None else abs(float(a12) - float(aux)),
                           "tolerance_deg": c.get("tolerance_deg"), "worst_point": None, "measured_off_edge_m": None,
                           "touched_off_edge_m": None, "mistake": bool(mistake)}
    if "P1" not in true_points or "P2" not in true_points:
        return out
    a, b = np.asarray(true_points["P1"], float), np.asarray(true_points["P2"], float)
    touched_off = {n: _off_edge_m(touched[n], a, b) for n in EDGE_POINTS if n in touched}
    measured_off: dict[str, float] = {}
    if measured_camera and T_world_camera is not None:
        T = np.asarray(T_world_camera, float)
        for n in EDGE_POINTS:
            if n in measured_camera:
                measured_off[n] = _off_edge_m(T[:3, :3] @ np.asarray(measured_camera[n], float) + T[:3, 3], a, b)
    ranked = measured_off or touched_off
    if ranked:
        worst = mistake if mistake in ranked else max(ranked, key=lambda n: ranked[n])
        out["worst_point"] = worst
        out["measured_off_edge_m"] = None if worst not in measured_off else round(measured_off[worst], 4)
        out["touched_off_edge_m"] = None if worst not in touched_off else round(touched_off[worst], 4)
    return out


def _deg(x: Any) -> str:
    return "?" if x is None else f"{float(x):.1f}°"


def _cm(x: Any) -> str:
    return "?" if x is None else f"{float(x) * 100:.1f} cm"


def outcome_text(o: Mapping[str, Any]) -> str:
    """One line: what the check measured and, when it refused, why in the simulation."""
    angles = (f"P1→P2 {_deg(o['angle_p1p2_deg'])} and Aux1→Aux2 {_deg(o['angle_aux_deg'])} from the camera's x "
              f"axis, {_deg(o['difference_deg'])} apart")
    if o["accepted"]:
        return f"the 3° check accepted the box: {angles} (at most {_deg(o['tolerance_deg'])})"
    why = ""
    if o["worst_point"]:
        cause = ("the scene's deliberate mistake" if o.get("mistake")
                 else "the simulated person's pointing error, the rest the fingertip's measurement")
        where = (f"measured {_cm(o['measured_off_edge_m'])} off the P1–P2 edge, touched {_cm(o['touched_off_edge_m'])} off"
                 if o["measured_off_edge_m"] is not None else f"touched {_cm(o['touched_off_edge_m'])} off the P1–P2 edge")
        why = f": {o['worst_point']} {where} ({cause})"
    return (f"the 3° check rejected the points: {angles}, more than {_deg(o['tolerance_deg'])}{why}; "
            "the person is asked to point again")
