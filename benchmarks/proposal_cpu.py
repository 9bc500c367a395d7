"""CPU time of one touch's proposal (service/geometry/proposal.py), on pinned frames.

    python benchmarks/proposal_cpu.py [--repeat 5]

The frames: the real ones in tests/data (the PCL Kinect frame: the cardboard box and the laptop; the milk
carton's frame: the carton, the Clorox bottle; the TUM office: the die) and the simulator's (paper_objects
at the Azure Kinect's 1280x720: the humidifier, the tea pack, the study table; room_objects at 640x360:
the cabinet), each touched where tests/test_proposal_*.py touch them. Each proposal is made ``--repeat``
times after one warm-up (the pixel rays of a camera are computed once per camera: the service does that
at its first frame); the CPU time is the thread's own (time.thread_time), the wall time beside it.
Target: <= 300 ms of CPU per proposal on this machine.
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
TARGET_S = 0.3


def real_cases() -> list[tuple[str, np.ndarray, np.ndarray, object, tuple[float, float]]]:
    from labelbot.service.commands.frames import load_frame
    pcl = DATA / "rgbd_pcl_kinect"
    milk = DATA / "rgbd_pcl_kinect_milk"
    tum = DATA / "rgbd_tum_single_frame"
    f = "frame_20121214T142255.814212"
    frames = {"pcl": load_frame(str(pcl / f"{f}_rgb.tiff"), str(pcl / f"{f}_depth.tiff"), str(pcl / "camera.json")),
              "milk": load_frame(str(milk / "color.png"), str(milk / "depth.png"), str(milk / "camera.json")),
              "tum": load_frame(str(tum / "TUM_color.png"), str(tum / "TUM_depth.png"), str(tum / "camera.json"))}
    touches = [("PCL cardboard box", "pcl", (440, 230)), ("PCL laptop", "pcl", (250, 230)),
               ("milk carton", "milk", (280, 150)), ("Clorox bottle", "milk", (450, 170)),
               ("TUM die", "tum", (148, 218)), ("TUM desk (refused)", "tum", (300, 238))]
    out = []
    for name, key, uv in touches:
        color, depth, intr = frames[key]
        out.append((name, color, depth, intr, uv))
    return out


def sim_cases() -> list[tuple[str, np.ndarray, np.ndarray, object, np.ndarray, np.ndarray]]:
    sys.path.insert(0, str(ROOT / "tests"))
    from test_proposal_sim import T_S, touch_on, up, world
    out = []
    for scene, target, where in (("paper_objects", "humidifier", "front"), ("paper_objects", "tea_pack", "top"),
                                 ("paper_objects", "study_table", "front"), ("room_objects", "cabinet", "front")):
        w, f = world(scene, target) if scene == "paper_objects" else world(scene)
        out.append((f"{scene} {target}", f.color_rgb, f.depth_mm, f.intrinsics, touch_on(w, target, where), up(w)))
    del T_S
    return out


def measure(fn, repeat: int) -> tuple[list[float], list[float], object]:
    res = fn()                                 # the warm-up: the camera's pixel rays
    cpu, wall = [], []
    for _ in range(repeat):
        t0, w0 = time.thread_time(), time.perf_counter()
        res = fn()
        cpu.append(time.thread_time() - t0)
        wall.append(time.perf_counter() - w0)
    return cpu, wall, res


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--json", type=pathlib.Path, help="also write the results here")
    args = p.parse_args(argv)
    from labelbot.service.geometry.proposal import propose_box, touch_from_pixel
    rows = []
    for name, color, depth, intr, uv in real_cases():
        t = touch_from_pixel(depth, uv, intr)
        cpu, wall, res = measure(lambda: propose_box(color, depth, intr, t), args.repeat)
        rows.append((name, f"{intr.width}x{intr.height}", cpu, wall, res))
    for name, color, depth, intr, t, u in sim_cases():
        cpu, wall, res = measure(lambda: propose_box(color, depth, intr, t, up=u), args.repeat)
        rows.append((name, f"{intr.width}x{intr.height}", cpu, wall, res))
    print("| frame | size | CPU median | CPU max | wall median | result |\n|---|---|---|---|---|---|")
    for name, size, cpu, wall, res in rows:
        what = (f"{' x '.join(f'{100 * v:.0f}' for v in res.cuboid.dimensions_m)} cm" if res.ok else
                f"refused: {res.reason[:50]}")
        print(f"| {name} | {size} | {1000 * np.median(cpu):.0f} ms | {1000 * max(cpu):.0f} ms | "
              f"{1000 * np.median(wall):.0f} ms | {what} |")
    worst = max(max(r[2]) for r in rows)
    print(f"\nworst CPU per proposal {1000 * worst:.0f} ms (target <= {1000 * TARGET_S:.0f} ms)")
    if args.json:
        args.json.write_text(json.dumps([{"frame": r[0], "size": r[1], "cpu_s": r[2], "wall_s": r[3]} for r in rows]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
