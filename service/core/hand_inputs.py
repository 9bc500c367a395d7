"""A hand tracker's observation as the dialog takes it: the gestures' landmarks and, for the right hand,
the fingertip's 3D point from the depth of the frame nearest in time (only the right index points,
docs/dialog.md)."""
from __future__ import annotations

from typing import Literal

import numpy as np

from labelbot.dialogs import events as ev
from labelbot.service.core.settings import NS
from labelbot.service.geometry import fingertip as cam
from labelbot.wire.types import HandsObservation, RGBDFrame


def hand_input(obs: HandsObservation, side: Literal["left", "right"], frame: RGBDFrame | None,
               contact: str) -> ev.HandInput | None:
    """One hand, or None when it is not seen; ``contact`` is ``[geometry] contact``."""
    hand = obs.hand(side)
    if hand is None:
        return None
    tip_px = np.asarray(hand.landmarks_px[8], dtype=float)
    tip_m = None
    if frame is not None and side == "right":
        depth_point = cam.finger_point(frame.depth_mm, hand.landmarks_px, hand.world_m, frame.intrinsics,
                                       contact=contact)
        tip_m = depth_point.point_m
    return ev.HandInput(landmarks=np.asarray(hand.landmarks_px, float), score=float(hand.score),
                        fingertip_px=tip_px, fingertip_m=tip_m)


def hands_seen(obs: HandsObservation, frame: RGBDFrame | None, contact: str) -> ev.HandsSeen:
    """The dialog's event for one observation (stamped with the observation's frame)."""
    return ev.HandsSeen(stamp_s=obs.stamp_ns / NS, right=hand_input(obs, "right", frame, contact),
                        left=hand_input(obs, "left", frame, contact))
