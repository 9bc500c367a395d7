"""The screen's side of the bus: what the service and the drivers publish, turned into what the page draws.

Zenoh callbacks only store the newest sample and wake the consumers; the camera view is decoded,
scaled and JPEG-encoded on one thread of its own, and only while a page is watching (a frame that
arrives while one is being encoded replaces the one waiting). Overlays travel as data (image
coordinates normalised to 0..1) and are drawn by the page, so the screen process never draws.
"""
from __future__ import annotations

import base64
import json
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from labelbot.service.geometry.cuboid import CORNER_SIGNS, SIDE_FACES, box_corners
from labelbot.service.geometry.lens import project_points
from labelbot.service.geometry.projection import project_box
from labelbot.service.screen.guide import ui_model
from labelbot.wire import messages as msg
from labelbot.wire import navigation as nav
from labelbot.wire.bus import Bus, Received
from labelbot.wire.types import CameraIntrinsics

log = logging.getLogger("labelbot.screen")

# states in which the page shows the last saved view (the service's preview) instead of the live camera
SCAN_STATES = ("scan", "save", "done")
DRIVER_KINDS = ("camera", "hands", "speech", "slam", "base")
# the status fields the overlay is drawn from
OVERLAID = ("points_m", "box_camera", "proposal")


@dataclass(frozen=True)
class Frame:
    """One JPEG for the page: ``kind`` camera (live) or preview (the last saved view with its labels)."""

    kind: str
    seq: int
    stamp_ns: int
    width: int
    height: int
    jpeg: bytes

    def packet(self) -> bytes:
        """``[4-byte big-endian header length][JSON header][JPEG]``, one WebSocket message."""
        head = json.dumps({"kind": self.kind, "seq": self.seq, "stamp_ns": self.stamp_ns, "width": self.width,
                           "height": self.height}).encode()
        return len(head).to_bytes(4, "big") + head + self.jpeg


class FrameEncoder:
    """The newest camera image -> a JPEG of ``width`` pixels, at most ``max_fps``, while ``wanted()``."""

    def __init__(self, width: int, quality: int, max_fps: float, wanted: Callable[[], bool],
                 deliver: Callable[[Frame], None]) -> None:
        self.width, self.quality, self.min_dt = int(width), int(quality), 1.0 / float(max_fps)
        self.wanted, self.deliver = wanted, deliver
        self._latest: tuple[bytes, bool] | None = None      # (payload, a CompressedImage JPEG?)
        self._cond = threading.Condition()
        self._stopping = False
        self.seq = 0
        self.encoded = 0
        self.dropped = 0
        self.encode_s = 0.0
        self._thread = threading.Thread(target=self._run, name="labelbot-screen-encoder", daemon=True)
        self._thread.start()

    def push(self, payload: bytes, jpeg: bool = False) -> None:
        """The newest camera image: a sensor_msgs/Image, or (``jpeg``) a camera's own JPEG as a
        CompressedImage, sent as it came when it is no wider than ``width``."""
        with self._cond:
            if self._latest is not None:
                self.dropped += 1
            self._latest = (payload, jpeg)
            self._cond.notify()

    def wake(self) -> None:
        with self._cond:
            self._cond.notify()

    def _run(self) -> None:
        last = 0.0
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._stopping or (self._latest is not None and self.wanted()))
                if self._stopping:
                    return
                payload, self._latest = self._latest, None
            if payload is None:        # (not stopping: wait_for saw a frame)
                continue
            wait = last + self.min_dt - time.monotonic()
            if wait > 0:
                time.sleep(wait)
                with self._cond:     # a newer frame came while we waited: take that one
                    if self._latest is not None:
                        payload, self._latest = self._latest, None
            last = time.monotonic()
            try:
                frame = self._encode(payload)
            except msg.MessageError as exc:
                log.warning("dropped a camera image: %s", exc)
                continue
            except Exception:  # noqa: BLE001 - one bad image must not end the view
                log.exception("encoding a camera image failed")
                continue
            self.encode_s += time.monotonic() - last
            self.encoded += 1
            self.deliver(frame)

    def _encode(self, latest: tuple[bytes, bool]) -> Frame:
        payload, is_jpeg = latest
        if is_jpeg:
            stamp_ns, _frame_id, data = msg.jpeg_from_cdr(payload)
            w, h = msg.jpeg_size(data)          # the size libjpeg (and the browser) will decode
            if w <= self.width and w * h <= msg.MAX_JPEG_PIXELS:
                self.seq += 1
                return Frame("camera", self.seq, int(stamp_ns), w, h, data)
            rgb = msg.jpeg_to_rgb(data)
        else:
            stamp_ns, _frame_id, rgb = msg.color_from_cdr(payload)
        h, w = rgb.shape[:2]
        if w > self.width:
            h2 = max(1, round(h * self.width / w))
            rgb = cv2.resize(rgb, (self.width, h2), interpolation=cv2.INTER_LINEAR)
        ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:
            raise msg.MessageError("JPEG encoding failed")
        self.seq += 1
        return Frame("camera", self.seq, int(stamp_ns), w, h, jpg.tobytes())

    def close(self) -> None:
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        self._thread.join(timeout=5)


def _norm(px: np.ndarray, intr: CameraIntrinsics) -> list:
    return [[round(float(u) / intr.width, 5), round(float(v) / intr.height, 5)] for u, v in px]


def _box_overlay(box: Any, intr: CameraIntrinsics) -> tuple[list, list | None]:
    """A box (``dimensions_m``, ``T_camera_object``) in the image: its edges and its 2D box (0..1)."""
    try:
        proj = project_box(box_corners(np.asarray(box["T_camera_object"], float), box["dimensions_m"]), intr)
    except (ValueError, KeyError, TypeError) as exc:
        log.warning("cannot draw the box: %s", exc)
        return [], None
    edges = [_norm(np.asarray(e, float).reshape(-1, 2), intr) for e in proj.edges_px]
    if proj.box_2d_px is None:
        return edges, None
    x0, y0, x1, y1 = proj.box_2d_px
    return edges, [x0 / intr.width, y0 / intr.height, x1 / intr.width, y1 / intr.height]


def overlay_of(status: dict, intr: CameraIntrinsics | None) -> dict:
    """The feature points, the fitted box and a proposed box of ``status`` in the labeling camera's
    image (0..1)."""
    out: dict[str, Any] = {"points": [], "box_edges": [], "box_2d": None, "proposal_edges": [], "proposal_mask": []}
    if intr is None:
        return out
    points = status.get("points_m") or {}
    if points:
        names = list(points)
        px = project_points(np.asarray([points[n] for n in names], float).reshape(-1, 3), intr)
        for name, (u, v) in zip(names, px):
            if np.isfinite(u) and np.isfinite(v):
                out["points"].append({"name": name, "uv": [round(float(u) / intr.width, 5),
                                                           round(float(v) / intr.height, 5)]})
    box = status.get("box_camera")
    if box:
        out["box_edges"], out["box_2d"] = _box_overlay(box, intr)
    proposal = status.get("proposal")
    if isinstance(proposal, dict) and proposal.get("box_camera"):
        out["proposal_edges"] = _box_overlay(proposal["box_camera"], intr)[0]
        out["proposal_mask"] = proposal_mask(proposal)
    return out


def proposal_mask(proposal: dict[str, Any]) -> list[list[float]]:
    """The outline of a proposed object's mask (``mask_polygon_px`` of service/core/touch_teaching.py, in
    the pixels of ``image_size``) in 0..1 image coordinates, drawn by static/proposal.js; [] without one."""
    size, outline = proposal.get("image_size"), proposal.get("mask_polygon_px")
    if not size or not outline:
        return []
    try:
        w, h = float(size[0]), float(size[1])
        return [[round(float(u) / w, 5), round(float(v) / h, 5)] for u, v in outline]
    except (TypeError, ValueError, ZeroDivisionError, IndexError):
        return []


MAP_MARGIN_M = 0.5       # the scan's map: the stops and the targets' footprints and this much around them
MAP_MIN_M = 2.0          # ... at least this wide and high
MAP_PX = 160             # the grid drawn at most this many cells along its longer side
MAP_MAX_M = 1e5          # a place farther than this from the map's origin is not drawn (no map is that large)
# the grid's cells as the map draws them: occupied dark, free light, unknown left blank (RGBA)
MAP_OCCUPIED, MAP_FREE = (58, 58, 58, 255), (196, 204, 212, 255)
# a target's side faces: (name, the two bottom corners it joins), from the corners' one home
def _side_corners(face: str) -> tuple[str, int, int]:
    a, b = (int(i) for i in np.flatnonzero(CORNER_SIGNS[:4, "xy".index(face[1])] == (1 if face[0] == "+" else -1)))
    return face, a, b


SIDES = tuple(_side_corners(f) for f in SIDE_FACES)


def _footprint(target: dict) -> np.ndarray:
    """A target's footprint: its bottom corners 0-3 on the floor (4, 2), map frame."""
    T = np.asarray(target["T_world_object"], float)
    half = np.asarray(target["dimensions_m"], float)[:2] / 2.0
    return np.asarray((CORNER_SIGNS[:4, :2] * half) @ T[:2, :2].T + T[:2, 3], float)


def _grid_png(grid: nav.OccupancyGrid, lo: np.ndarray, hi: np.ndarray) -> tuple[str, list[float]] | None:
    """The grid cropped to ``lo`` .. ``hi`` (map frame) as a PNG data URL (north up) and the bounds it covers."""
    step = max(grid.resolution_m, float(max(hi - lo)) / MAP_PX)
    cols, rows = max(1, int(math.ceil((hi[0] - lo[0]) / step))), max(1, int(math.ceil((hi[1] - lo[1]) / step)))
    xs = lo[0] + (np.arange(cols) + 0.5) * step
    ys = lo[1] + rows * step - (np.arange(rows) + 0.5) * step         # image row 0 is the top (largest y)
    X, Y = np.meshgrid(xs, ys)
    v = grid.values_at(np.column_stack([X.ravel(), Y.ravel()])).reshape(rows, cols)
    rgba = np.zeros((rows, cols, 4), np.uint8)
    rgba[(v >= 0) & (v < 50)] = MAP_FREE
    rgba[v >= 50] = MAP_OCCUPIED
    if not (v >= 0).any():
        return None
    ok, png = cv2.imencode(".png", cv2.cvtColor(rgba, cv2.COLOR_RGBA2BGRA))
    if not ok:
        return None
    url = "data:image/png;base64," + base64.b64encode(png.tobytes()).decode()
    return url, [float(lo[0]), float(lo[1]), float(lo[0] + cols * step), float(lo[1] + rows * step)]


def stop_state(k: int, next_stop: int, refused: set[int]) -> str:
    """A stop as the map colours it: refused (red), visited (grey), next (yellow) or ahead (cyan)."""
    if k in refused:
        return "refused"
    return "visited" if k < next_stop else "next" if k == next_stop else "ahead"


def scan_map(plan: dict | None, grid: nav.OccupancyGrid | None) -> dict | None:
    """The scan's plan (key scan_plan) over the floor grid (key floor_grid) as the page's top-down map
    (docs/scan-plan.md, "What the screen and Foxglove draw"): its bounds (map frame, metres), the grid as an
    image, each target's footprint and its sides with the share seen, each stop with its state, and the path
    ahead (the next stop through the ones ahead). None while no scan's plan is active."""
    if not plan or not plan.get("active"):
        return None
    try:
        nxt = int(plan.get("next_stop") or 0)
        refused = {int(k) for k in plan.get("refused") or []}
        stops = [{"stop": int(st["stop"]), "x": float(st["x_m"]), "y": float(st["y_m"]), "yaw": float(st["yaw_rad"]),
                  "state": stop_state(int(st["stop"]), nxt, refused)} for st in plan.get("stops") or []]
        coverage = plan.get("coverage") or {}
        target = float(plan.get("coverage_target") or 0.9)
        targets = []
        for t in plan.get("targets") or []:
            corners = _footprint(t)
            faces = (coverage.get(t["id"]) or {}).get("faces") or {}
            sides = [{"face": f, "share": round(float(faces.get(f, 0.0)), 3),
                      "a": corners[a].round(3).tolist(), "b": corners[b].round(3).tolist()} for f, a, b in SIDES]
            seen = sum(sd["share"] >= target - 1e-9 for sd in sides)
            targets.append({"id": str(t["id"]), "corners": corners.round(3).tolist(), "sides": sides,
                            "text": f"{seen} of {len(sides)} sides seen"})
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        log.warning("cannot draw the scan's plan: %s", exc)
        return None
    pts = [np.array([s_["x"], s_["y"]]) for s_ in stops] + [np.asarray(c) for t in targets for c in t["corners"]]
    if not pts:
        return None
    if not np.all(np.isfinite(pts)) or float(np.abs(pts).max()) > MAP_MAX_M:   # a torn or forged plan: one line
        log.warning("cannot draw the scan's plan: a stop or a target is not a finite place within %g m", MAP_MAX_M)
        return None
    lo, hi = np.min(pts, axis=0) - MAP_MARGIN_M, np.max(pts, axis=0) + MAP_MARGIN_M
    grow = np.maximum(MAP_MIN_M - (hi - lo), 0.0) / 2.0
    lo, hi = lo - grow, hi + grow
    image = _grid_png(grid, lo, hi) if grid is not None else None
    bounds = image[1] if image else [float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])]
    path = [[s_["x"], s_["y"]] for s_ in stops if s_["state"] in ("next", "ahead")]
    return {"bounds": bounds, "grid": image[0] if image else None, "stops": stops, "path": path,
            "targets": targets, "coverage_target": target, "note": plan.get("note") or None}


class ScreenBridge:
    """Subscribes on ``bus`` and keeps the page's model; ``changed(kind)`` is called on a zenoh thread."""

    def __init__(self, bus: Bus, changed: Callable[[str], None], encoder: FrameEncoder | None = None) -> None:
        self.bus = bus
        self.changed = changed
        self.encoder = encoder
        self._lock = threading.Lock()
        self.status: dict = {}
        self.status_at = 0.0
        self.prompt = ""
        self.countdown: dict | None = None
        self.countdown_at = 0.0
        self.heard: dict | None = None
        self.hands: dict | None = None
        self.intrinsics: CameraIntrinsics | None = None
        self.overlay: dict = overlay_of({}, None)
        self.preview: Frame | None = None
        self.preview_seq = 0
        self.seen_at: dict[str, float] = {}
        self.plan: dict | None = None
        self.grid: nav.OccupancyGrid | None = None
        self.map: dict | None = None
        self.on_prompt: Callable[[str], None] | None = None
        subs = {
            "dialog_state": self._on_status, "status": self._on_heartbeat, "prompt": self._on_prompt,
            "countdown": self._on_countdown,
            "preview": self._on_preview, "camera_color": self._on_color, "camera_info": self._on_info,
            "camera_color_jpeg": self._on_color_jpeg,
            "hands": self._on_hands, "speech": self._on_speech,
            "scan_plan": self._on_plan, "floor_grid": self._on_grid,
        }
        for role, cb in subs.items():
            bus.subscribe(role, cb)

    # --- callbacks (zenoh threads) ---------------------------------------------------------------
    def _seen(self, what: str) -> None:
        self.seen_at[what] = time.monotonic()

    def _on_status(self, r: Received) -> None:
        self.set_status(msg.decode_json(r.payload, "dialog_state"))

    def _on_heartbeat(self, r: Received) -> None:
        """The service's status, published every second: a page opened while the dialog stands
        still gets it within a second (dialog_state comes only with a change)."""
        if time.monotonic() - self.status_at > 0.5:
            body = msg.decode_json(r.payload, "status")
            body.pop("schema", None)
            self.set_status(body)

    def poll_status(self, ask: Callable[[], dict], stop: threading.Event, every_s: float = 1.0) -> None:
        """Asks the service (control op ``status``) when it published nothing for a while: a screen
        started after the service, or a service whose clock stands (the demo before it starts)."""
        while not stop.wait(every_s):
            if time.monotonic() - self.status_at < 1.5 or "service" not in self.bus.alive():
                continue
            try:
                self.set_status(ask())
            except Exception as exc:  # noqa: BLE001 - the next round asks again
                log.debug("status query failed: %s", exc)

    def set_status(self, body: dict) -> None:
        with self._lock:
            old = self.status
            self.status, self.status_at = body, time.monotonic()
            if old.get("state") != body.get("state"):
                self.countdown = None       # a gesture held in the state before is no longer counted
            if [old.get(k) for k in OVERLAID] != [body.get(k) for k in OVERLAID]:
                self.overlay = overlay_of(body, self.intrinsics)
            if body.get("state") in ("idle",) and self.preview is not None and not body.get("views_saved"):
                self.preview = None
        if self.encoder is not None:
            self.encoder.wake()
        self.changed("state")

    def _on_prompt(self, r: Received) -> None:
        body = msg.decode_json(r.payload, "prompt")
        self.prompt = body["text"]
        if self.on_prompt is not None:
            self.on_prompt(body["text"])
        self.changed("state")

    def _on_countdown(self, r: Received) -> None:
        body = msg.decode_json(r.payload, "countdown")
        self.countdown, self.countdown_at = body, time.monotonic()
        self.changed("state")

    def _on_speech(self, r: Received) -> None:
        u = msg.utterance_from_json(r.payload)
        self._seen("speech")
        self.heard = {"text": u.text, "is_final": bool(u.is_final), "at": time.time()}
        self.changed("state")

    def _on_hands(self, r: Received) -> None:
        obs = msg.hands_from_json(r.payload)
        self._seen("hands")
        w, h = max(obs.image_width, 1), max(obs.image_height, 1)
        self.hands = {"stamp_ns": obs.stamp_ns, "hands": [
            {"side": hand.handedness, "pts": [[round(float(u) / w, 4), round(float(v) / h, 4)]
                                              for u, v in np.asarray(hand.landmarks_px, float)]}
            for hand in obs.hands]}
        self.changed("hands")

    def _on_info(self, r: Received) -> None:
        _stamp, _frame, intr = msg.camera_info_from_cdr(r.payload)
        old = self.intrinsics
        if old is not None and old.width == intr.width and old.height == intr.height \
                and np.array_equal(old.K, intr.K) and np.array_equal(old.distortion, intr.distortion):
            return
        with self._lock:
            self.intrinsics = intr
            self.overlay = overlay_of(self.status, intr)
        self.changed("state")

    def _on_color(self, r: Received) -> None:
        self._seen("camera")
        if self.encoder is not None:
            self.encoder.push(r.payload)

    def _on_color_jpeg(self, r: Received) -> None:
        self._seen("camera")
        if self.encoder is not None:
            self.encoder.push(r.payload, jpeg=True)

    def _on_plan(self, r: Received) -> None:
        plan = msg.decode_json(r.payload, "scan_plan")
        with self._lock:
            self.plan = plan
            self.map = scan_map(plan, self.grid)
        self.changed("state")

    def _on_grid(self, r: Received) -> None:
        grid = nav.grid_from_cdr(r.payload)
        with self._lock:
            self.grid = grid
            if self.plan is None or not self.plan.get("active"):
                return
            self.map = scan_map(self.plan, grid)
        self.changed("state")

    def _on_preview(self, r: Received) -> None:
        stamp_ns, _frame_id, jpeg = msg.jpeg_from_cdr(r.payload)
        w, h = msg.jpeg_size(jpeg)
        if w * h > msg.MAX_JPEG_PIXELS:        # the browser would decode it: refused like any other
            log.warning("a preview declaring %dx%d pixels dropped", w, h)
            return
        self.preview_seq += 1
        self.preview = Frame("preview", self.preview_seq, stamp_ns, w, h, jpeg)
        self.changed("preview")

    # --- the page's model ------------------------------------------------------------------------
    def view(self) -> str:
        """``camera`` (live) or ``preview`` (the last saved view, during and after the scan)."""
        if self.preview is not None and self.status.get("state") in SCAN_STATES:
            return "preview"
        return "camera"

    def health(self) -> dict:
        """kind -> alive | stale | missing, as the service reports it; the service itself by its token."""
        now = time.monotonic()
        alive = self.bus.alive()
        drivers = dict(self.status.get("drivers") or {})
        out = {}
        for kind in DRIVER_KINDS:
            if kind not in drivers:
                continue
            state = drivers[kind]
            out[kind] = "alive" if state in ("alive", "in-process") else state
        if "service" not in alive:
            out["service"] = "missing"
        elif now - self.status_at > 3.0:
            out["service"] = "stale"
        else:
            out["service"] = "alive"
        return out

    def model(self) -> dict:
        now = time.monotonic()
        with self._lock:
            status = dict(self.status)
            overlay = self.overlay
            scan = self.map
        countdown = self.countdown if self.countdown is not None and now - self.countdown_at < 0.5 else None
        st = {k: v for k, v in status.items() if k not in ("points_m", "box_camera", "view_ids", "drivers", "proposal")}
        health = self.health()
        connected = bool(status) and health.get("service") != "missing"
        return {"type": "state", "status": st, "connected": connected, "ui": ui_model(status, connected),
                "prompt": self.prompt or status.get("prompt") or "",
                "countdown": countdown, "heard": self.heard, "health": health, "overlay": overlay,
                "view": self.view(), "robot": self.bus.keys.robot, "scan_map": scan,
                "intrinsics": None if self.intrinsics is None else [self.intrinsics.width, self.intrinsics.height]}


