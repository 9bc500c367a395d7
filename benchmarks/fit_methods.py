"""Compare the box fits (paper eq. 1-7 vs default) on simulated pointing noise and camera tilt.

    python benchmarks/fit_methods.py [--trials 500] [--seed 0] [--plot docs/figures/fit_methods.png]

Random upright boxes (0.25-0.8 x 0.15-0.5 x 0.1-0.6 m, yaw +-35 deg, 1.2-2.5 m away) seen by a camera
pitched down by the given tilt; each feature point gets isotropic Gaussian noise. The default fit is
given the true up vector (known from the camera tilt). Prints a Markdown table.
"""
from __future__ import annotations

import argparse

import numpy as np

from labelbot.service.geometry.cuboid import METHODS, Cuboid, fit, up_from_tilt
from labelbot.wire.spatial import make_T, rot_x, rot_z

NOISE_LEVELS_M = (0.0025, 0.005, 0.01, 0.02)
TILTS_DEG = (0.0, 15.0, 30.0)


def random_box(rng, tilt_deg: float) -> Cuboid:
    dims = rng.uniform([0.25, 0.15, 0.1], [0.8, 0.5, 0.6])
    R_level_obj = np.column_stack([[1, 0, 0], [0, 0, 1], [0, -1, 0]]).astype(float) @ rot_z(rng.uniform(-0.6, 0.6))
    centre_level = np.array([rng.uniform(-0.3, 0.3), 0.5, rng.uniform(1.2, 2.5)])
    R_cam_level = rot_x(np.radians(tilt_deg))
    return Cuboid(dims, make_T(R_cam_level @ R_level_obj, R_cam_level @ centre_level), "truth")


def noisy_points(box: Cuboid, rng, noise_m: float) -> dict:
    c = box.corners()
    a1, a2 = rng.uniform(0.15, 0.45), rng.uniform(0.55, 0.85)
    pts = {"P0": c[0], "P1": c[4], "P2": c[5], "P3": c[6],
           "Aux1": (1 - a1) * c[4] + a1 * c[5], "Aux2": (1 - a2) * c[4] + a2 * c[5]}
    return {k: v + rng.normal(scale=noise_m, size=3) for k, v in pts.items()}


def run(trials: int, seed: int) -> list[dict]:
    rng = np.random.default_rng(seed)
    rows = []
    for tilt in TILTS_DEG:
        for noise in NOISE_LEVELS_M:
            err = {m: {"corner": [], "dim": [], "ortho": []} for m in METHODS}
            for _ in range(trials):
                truth = random_box(rng, tilt)
                pts = noisy_points(truth, rng, noise)
                for m in METHODS:
                    b = fit(pts, m, up_camera=up_from_tilt(tilt))
                    R = b.rotation
                    err[m]["corner"].append(np.mean(np.linalg.norm(b.corners() - truth.corners(), axis=1)))
                    err[m]["dim"].append(np.mean(np.abs(b.dimensions_m - truth.dimensions_m)))
                    err[m]["ortho"].append(np.linalg.norm(R.T @ R - np.eye(3)))
            for m in METHODS:
                e = {k: np.asarray(v) for k, v in err[m].items()}
                rows.append({"tilt_deg": tilt, "noise_m": noise, "method": m,
                             "corner_mean_m": e["corner"].mean(), "corner_p95_m": np.percentile(e["corner"], 95),
                             "dim_mean_m": e["dim"].mean(), "dim_p95_m": np.percentile(e["dim"], 95),
                             "ortho_mean": e["ortho"].mean()})
    return rows


def print_table(rows: list[dict]) -> None:
    print("| tilt (deg) | noise (mm) | method | corner mean (mm) | corner p95 (mm) | dim mean (mm) "
          "| dim p95 (mm) | ‖RᵀR−I‖ mean |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['tilt_deg']:.0f} | {r['noise_m'] * 1000:.1f} | {r['method']} | {r['corner_mean_m'] * 1000:.1f} "
              f"| {r['corner_p95_m'] * 1000:.1f} | {r['dim_mean_m'] * 1000:.1f} | {r['dim_p95_m'] * 1000:.1f} "
              f"| {r['ortho_mean']:.3g} |")


def plot(rows: list[dict], path: str) -> None:
    import os
    import tempfile

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    styles = {"default": "-", "paper": "--"}
    for tilt, colour in zip(TILTS_DEG, ("C0", "C1", "C2")):
        for m in METHODS:
            sel = [r for r in rows if r["tilt_deg"] == tilt and r["method"] == m]
            x = [r["noise_m"] * 1000 for r in sel]
            kw = dict(color=colour, linestyle=styles[m], marker="o", label=f"{m}, tilt {tilt:.0f}°")
            axes[0].plot(x, [r["corner_mean_m"] * 1000 for r in sel], **kw)
            axes[1].plot(x, [r["dim_mean_m"] * 1000 for r in sel], **kw)
            axes[2].plot(x, [max(r["ortho_mean"], 1e-17) for r in sel], **kw)
    for ax, title in zip(axes, ("mean corner error (mm)", "mean dimension error (mm)", "‖RᵀR − I‖ (mean)")):
        ax.set_xlabel("pointing noise σ per axis (mm)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[2].set_yscale("log")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(suffix=".png", dir=d)
    os.close(fd)
    fig.savefig(tmp, dpi=110)
    os.replace(tmp, path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--plot", metavar="PATH", help="write a PNG figure")
    args = ap.parse_args()
    rows = run(args.trials, args.seed)
    print_table(rows)
    if args.plot:
        plot(rows, args.plot)


if __name__ == "__main__":
    main()
