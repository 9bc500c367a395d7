"""The refit's face rules (service/geometry/snap.py): an edge face grows the box by a bounded amount,
and a view whose pose is not fixed along a face's normal gives that face no points."""
from __future__ import annotations

import numpy as np

from labelbot.service.geometry.snap import ObjectView, SnapSettings, final_box, fuse_views, snap_box
from labelbot.wire.spatial import invert_T, make_T, rot_z

RNG = np.random.default_rng(11)
DIMS = np.array([0.40, 0.30, 0.28])


def _faces(lo, hi, faces, step=0.004, noise=0.0015) -> np.ndarray:
    """Points on the named faces of the axis-aligned box [lo, hi] (object frame)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    out = []
    for f in faces:
        if f == "top":
            u, v = np.meshgrid(np.arange(lo[0], hi[0], step), np.arange(lo[1], hi[1], step))
            out.append(np.column_stack([u.ravel(), v.ravel(), np.full(u.size, hi[2])]))
            continue
        axis, sign = "xy".index(f[1]), f[0] == "+"
        other = 1 - axis
        u, z = np.meshgrid(np.arange(lo[other], hi[other], step), np.arange(lo[2] + 0.02, hi[2], step))
        p = np.zeros((u.size, 3))
        p[:, axis], p[:, other], p[:, 2] = (hi if sign else lo)[axis], u.ravel(), z.ravel()
        out.append(p)
    pts = np.vstack(out)
    return pts + RNG.normal(0.0, noise, pts.shape)


def _floor(z, extent=0.5, step=0.008) -> np.ndarray:
    u, v = np.meshgrid(np.arange(-extent, extent, step), np.arange(-extent, extent, step))
    return np.column_stack([u.ravel(), v.ravel(), np.full(u.size, z)])


def test_an_unseen_face_grows_the_box_by_at_most_the_bound():
    h = DIMS / 2
    # the +x face is not seen; the top and the sides run on 4 cm past the taught +x face (a dark
    # face's mixed pixels, or a lid that overhangs): the edge stops 2 cm outside it
    hi = np.array([h[0] + 0.04, h[1], h[2]])
    pts = np.vstack([_faces(-h, hi, ("top", "-x", "+y", "-y")), _floor(-h[2])])
    res = snap_box(pts, DIMS)
    assert res.faces["+x"] == "edge", res.faces
    lo_x = res.T_prior_snapped[0, 3] - res.dimensions_m[0] / 2
    hi_x = res.T_prior_snapped[0, 3] + res.dimensions_m[0] / 2
    assert abs(hi_x - (h[0] + SnapSettings().max_edge_grow_m)) < 0.003, hi_x
    assert abs(lo_x + h[0]) < 0.004, lo_x
    # inward the edge is free (within max_shift_m): the top ending 2 cm inside puts the face there
    hi_in = np.array([h[0] - 0.02, h[1], h[2]])
    res_in = snap_box(np.vstack([_faces(-h, hi_in, ("top", "-x", "+y", "-y")), _floor(-h[2])]), DIMS)
    hi_x_in = res_in.T_prior_snapped[0, 3] + res_in.dimensions_m[0] / 2
    assert res_in.faces["+x"] == "edge" and abs(hi_x_in - (h[0] - 0.02)) < 0.007, hi_x_in


def test_a_face_takes_no_points_from_a_view_loose_along_its_normal():
    h = DIMS / 2
    good = _faces(-h, h, ("top", "-x", "+y", "-y", "+x"))
    # a second view whose pose is off by 2.5 cm along the object's x, and not fixed along it: it
    # sees the +x face 2.5 cm out. Left in, it pulls the face out; left out, the face is the good view's
    bad = _faces(-h, h, ("+x",)) + np.array([0.025, 0.0, 0.0])
    floor = _floor(-h[2])
    T_wo = make_T(rot_z(np.radians(90.0)), [2.0, 1.0, h[2]])       # object x = world y
    T_wc = make_T(np.eye(3), [0.0, 0.0, 1.0])

    def view(p, loose=()):
        T_cw = invert_T(T_wc)
        pc = (T_cw @ T_wo @ np.column_stack([p, np.ones(len(p))]).T).T[:, :3]
        return ObjectView(pc, T_wc, T_wo, loose)
    both = final_box([view(np.vstack([good, floor])), view(bad)], DIMS)
    kept = final_box([view(np.vstack([good, floor])), view(bad, ((0.0, 1.0),))], DIMS)
    across = final_box([view(np.vstack([good, floor])), view(bad, ((1.0, 0.0),))], DIMS)

    def hi_x(fb):
        return fb.snap.T_prior_snapped[0, 3] + fb.dimensions_m[0] / 2
    assert abs(hi_x(kept) - h[0]) < 0.003, hi_x(kept)
    assert hi_x(both) > h[0] + 0.004, hi_x(both)          # the loose view's face moved it out
    assert abs(hi_x(across) - hi_x(both)) < 1e-9           # loose along world x = object y: x faces unaffected
    pts, ok = fuse_views([view(good), view(bad, ((0.0, 1.0),))])
    assert ok.shape == (len(pts), 2) and ok[: len(good)].all()
    assert not ok[len(good):, 0].any() and ok[len(good):, 1].all()
