"""Regenerates landmarks.json beside this file: MediaPipe hand landmarks of each photo here.

Derived data, made once with our tracker (labelbot.drivers.hands.MediaPipeHandTracker, IMAGE mode,
unmirrored input) so gesture and dialog tests can run without the model. Run from the repository root:

    .venv/bin/python tests/data/hand_gestures/make_landmarks.py
"""
from __future__ import annotations

import csv
import json
import os
import pathlib
import tempfile

import cv2

from labelbot.drivers.hands import MediaPipeHandTracker

HERE = pathlib.Path(__file__).resolve().parent

# labels.csv gesture -> our gesture name (labelbot.dialogs.gestures)
GESTURE_NAMES = {"closed_fist": "fist", "open_palm": "open_palm", "thumb_up": "thumb_up", "none": "none"}


def our_gesture(label: str) -> str:
    return "pointing" if label.startswith("index_pointing") else GESTURE_NAMES[label]


def main() -> None:
    rows = list(csv.DictReader((HERE / "labels.csv").open(newline="")))
    out: dict[str, dict] = {}
    with MediaPipeHandTracker(mode="image", num_hands=2) as tracker:
        for row in rows:
            bgr = cv2.imread(str(HERE / row["file"]), cv2.IMREAD_COLOR)
            observation = tracker.detect(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), stamp_ns=0)
            per_hand = [our_gesture(g) for g in row["gesture"].split("+")] if row["gesture"] != "none" else []
            hands = []
            for i, hand in enumerate(observation.hands):
                entry = {"handedness": hand.handedness, "handedness_score": round(hand.score, 4),
                         "landmarks_px": [[round(float(u), 2), round(float(v), 2)] for u, v in hand.landmarks_px]}
                # Photos list hands left to right in the image, as the tracker orders them;
                # with a hand missed, a per-hand gesture is known only if all hands show the same.
                if len(per_hand) == len(observation.hands):
                    entry["expected_gesture"] = per_hand[i]
                elif per_hand and len(set(per_hand)) == 1:
                    entry["expected_gesture"] = per_hand[0]
                hands.append(entry)
            out[row["file"]] = {"expected": "+".join(per_hand) or "none",
                                "expected_num_hands": int(row["num_hands"]),
                                "image_width": observation.image_width,
                                "image_height": observation.image_height,
                                "hands": hands}
    fd, tmp = tempfile.mkstemp(dir=HERE, suffix=".json.tmp")
    with os.fdopen(fd, "w") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    os.replace(tmp, HERE / "landmarks.json")


if __name__ == "__main__":
    main()
