"""Our code per frame beside the hand model, now vs a baseline commit, in the same run.

Run: python benchmarks/frame_post.py [--baseline 5d9d3b1] [--frames 3000] [--repeat 5]

What the service and the dialog do with every hands observation of two hands (the right index
pointing, the left fist): the fingertip's 3D point from depth (``finger_point``, ``[geometry]
contact = "finger"``, the default), the gesture of each hand (``classify``) and the ``HandsSeen``
event with its two ``HandInput`` — exactly as ``LabelingService._hand_input`` and
``Dialog._on_HandsSeen`` call them. The baseline's ``dialogs/gestures.py`` and
``service/geometry/fingertip.py`` are read with ``git show`` and timed alongside (it read the depth
of both hands; now only the right one's, the only one the dialog uses).

Pinned inputs: the real MediaPipe landmarks of tests/data/hand_gestures/landmarks.json
(two_hands_palm_and_fist.jpg's left fist; point_index_03.jpg's right hand), scaled to a 1280x720
frame, depth a plane at 0.9 m, metric landmarks from handmodel's template. Prints the median over
``--repeat`` rounds of ``--frames`` frames, µs per frame, and the ratio.
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from labelbot.dialogs import events as ev
from labelbot.dialogs import gestures
from labelbot.service.geometry import fingertip
from labelbot.wire.types import CameraIntrinsics

ROOT = pathlib.Path(__file__).resolve().parents[1]
W, H = 1280, 720


def load_baseline(commit: str, tmp: pathlib.Path):
    """The baseline's gestures and fingertip modules, imported from ``git show`` under new names."""
    mods = []
    for rel, name in (("dialogs/gestures.py", "baseline_gestures"), ("service/geometry/fingertip.py", "baseline_fingertip")):
        text = subprocess.run(["git", "-C", str(ROOT), "show", f"{commit}:{rel}"], check=True,
                              capture_output=True, text=True).stdout
        path = tmp / f"{name}.py"
        path.write_text(text)
        spec = importlib.util.spec_from_file_location(name, path)
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod             # dataclasses look their module up there
        spec.loader.exec_module(mod)
        mods.append(mod)
    return mods


def inputs():
    data = json.loads((ROOT / "tests" / "data" / "hand_gestures" / "landmarks.json").read_text())
    right = np.array(data["point_index_03.jpg"]["hands"][0]["landmarks_px"]) * (H / 600)
    left = [h for h in data["two_hands_palm_and_fist.jpg"]["hands"] if h["handedness"] == "left"][0]
    left = np.array(left["landmarks_px"]) * (H / 600) + np.array([400.0, 0.0])
    rng = np.random.default_rng(0)
    world = rng.normal(0.0, 0.03, (21, 3))
    intr = CameraIntrinsics.from_pinhole(W, H, 0.9 * W, 0.9 * W, (W - 1) / 2, (H - 1) / 2)
    depth = np.full((H, W), 900, np.uint16)
    return right, left, world, intr, depth


def per_frame(classify, finger_point, right, left, world, intr, depth, both_depths: bool) -> None:
    """One frame's work after the model, as the service and the dialog do it."""
    hands = {}
    for side, lm in (("right", right), ("left", left)):
        tip_m = None
        if side == "right" or both_depths:
            tip_m = finger_point(depth, lm, world, intr, contact="finger").point_m
        hands[side] = ev.HandInput(landmarks=np.asarray(lm, float), score=0.9,
                                   fingertip_px=np.asarray(lm[8], float), fingertip_m=tip_m)
    event = ev.HandsSeen(stamp_s=1.0, **hands)
    classify(event.right.landmarks)
    classify(event.left.landmarks)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", default="5d9d3b1", help="the commit to compare with (default: before this work)")
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    args_in = inputs()
    with tempfile.TemporaryDirectory() as tmp:
        old_gestures, old_fingertip = load_baseline(args.baseline, pathlib.Path(tmp))
        variants = {
            f"baseline {args.baseline}": (old_gestures.classify, old_fingertip.finger_point, True),
            "now": (gestures.classify, fingertip.finger_point, False),
            "now, depth of both hands": (gestures.classify, fingertip.finger_point, True),
        }
        # same answers first
        for name, (cl, _fp, _both) in variants.items():
            assert cl(args_in[0]).name == "pointing" and cl(args_in[1]).name == "fist", name
        p_old = old_fingertip.finger_point(args_in[4], args_in[0], args_in[2], args_in[3], contact="finger").point_m
        p_new = fingertip.finger_point(args_in[4], args_in[0], args_in[2], args_in[3], contact="finger").point_m
        assert np.array_equal(p_old, p_new)
        rounds: dict[str, list[float]] = {k: [] for k in variants}
        for _ in range(args.repeat):               # interleaved, so machine load hits all alike
            for name, (cl, fp, both) in variants.items():
                t0 = time.perf_counter()
                for _ in range(args.frames):
                    per_frame(cl, fp, *args_in, both_depths=both)
                rounds[name].append((time.perf_counter() - t0) / args.frames * 1e6)
        stage = {}
        for label, fn in (("classify (1 hand)", lambda m: m[0].classify(args_in[0])),
                          ("finger_point (1 hand)", lambda m: m[1].finger_point(args_in[4], args_in[0], args_in[2],
                                                                                   args_in[3], contact="finger"))):
            for tag, mods in (("baseline", (old_gestures, old_fingertip)), ("now", (gestures, fingertip))):
                ts = []
                for _ in range(args.repeat):
                    t0 = time.perf_counter()
                    for _ in range(args.frames):
                        fn(mods)
                    ts.append((time.perf_counter() - t0) / args.frames * 1e6)
                stage[(label, tag)] = statistics.median(ts)
    base = statistics.median(rounds[f"baseline {args.baseline}"])
    print(f"per frame, two hands, median of {args.repeat} rounds of {args.frames} frames (µs):")
    print("| variant | µs per frame | / baseline |")
    print("|---|---|---|")
    for name, ts in rounds.items():
        print(f"| {name} | {statistics.median(ts):.0f} | {statistics.median(ts) / base:.2f} |")
    print("\n| stage | baseline µs | now µs | ratio |")
    print("|---|---|---|---|")
    for label in ("classify (1 hand)", "finger_point (1 hand)"):
        b, n = stage[(label, "baseline")], stage[(label, "now")]
        print(f"| {label} | {b:.0f} | {n:.0f} | {n / b:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
