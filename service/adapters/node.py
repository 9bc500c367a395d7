"""Composition: a validated Config + an open Bus -> drivers, the LabelingService, remote control.

``labelbot run`` and ``labelbot demo`` both go through :class:`ServiceNode`, so the demo runs the
very service the robot runs; only the drivers behind the interfaces differ.
"""
from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from labelbot.dialogs import events as ev
from labelbot.dialogs.scanning import scan_refusal
from labelbot.service.adapters.remote import Refused, RemoteControl
from labelbot.service.config.sections import Config
from labelbot.service.core.labeling_service import LabelingService, ServiceSettings
from labelbot.service.core.pacer import Pacer
from labelbot.wire import messages as msg
from labelbot.wire import navigation as nav
from labelbot.wire.bus import Bus

log = logging.getLogger("labelbot.service")


def settings_from_config(cfg: Config, stops: list | None = None) -> ServiceSettings:
    """The service's settings from the config; ``stops`` ([[x, y, yaw_deg]]) overrides ``[scan]`` (plan list)."""
    scan = cfg.scan if stops is None else dataclasses.replace(cfg.scan, plan="list", stops=[list(s) for s in stops])
    return ServiceSettings(geometry=cfg.geometry, scan=scan, map=cfg.map, sync=cfg.sync, slam=cfg.slam, camera=cfg.camera,
                           dataset=cfg.dataset, dialog=cfg.dialog, robot=cfg.robot.name)


class ServiceNode:
    """The service on a bus: publishes state, prompt, countdown and previews; serves remote control.

    Lifecycle: ``start()`` starts the service and declares the ``service`` token; ``stop()`` ends it
    (a view being written completes first); ``wait()`` returns when shutdown was requested.
    """

    def __init__(self, cfg: Config, bus: Bus, drivers: dict[str, Any], settings: ServiceSettings | None = None,
                 clock: Callable[[], int] = time.time_ns, pacer: Pacer | None = None,
                 record_stops: list | None = None):
        self.cfg = cfg
        self.bus = bus
        self.hold_s = cfg.dialog.hold_s
        self._clock = clock
        self._live_inputs: Any = None       # what an in-process camera / hand tracker shows the Foxglove server
        if cfg.foxglove.enabled:
            from labelbot.service.adapters.foxglove_live import (  # lazy: only the adapters the config turns on are loaded
                LiveInputs,
                tap_in_process,
            )
            self._live_inputs = LiveInputs()
            drivers = tap_in_process(drivers, self._live_inputs)
        self.recorder: Any = None    # the session's bag ([record] enabled)
        if cfg.record.enabled:       # it records the bus and what the in-process drivers deliver
            from labelbot.service.adapters.recorder import (  # lazy: only the adapters the config turns on are loaded
                Recorder,
                tap_drivers,
            )
            self.recorder = Recorder(cfg, bus, clock=clock, stops=record_stops)
            drivers = tap_drivers(drivers, self.recorder)
        self.service = LabelingService(settings or settings_from_config(cfg), camera=drivers["camera"],
                                       speech=drivers["speech"], slam=drivers["slam"], base=drivers.get("base"),
                                       hands=drivers.get("hands"), tracker=drivers.get("tracker"),
                                       publish=self._publish, clock=clock, pacer=pacer, alive_drivers=bus.alive,
                                       hands_rate=drivers.get("hands_rate"))
        self._remote: RemoteControl | None = None
        self._publish_lock = threading.Lock()
        self.ros2: Any = None        # the ROS 2 bridge ([ros2] enabled)
        self.foxglove: Any = None    # the live Foxglove server ([foxglove] enabled)
        self.relabel: Any = None     # relabels finished sessions from corrected trajectories ([relabel] live)
        self._map_sub: Any = None    # the map key's subscription ([map] use_published)

    def start(self) -> None:
        if self.cfg.relabel.live:     # subscribed before the service's drivers start
            from labelbot.service.adapters.live_relabel import (  # lazy: only the adapters the config turns on are loaded
                LiveRelabel,
                settings_for,
            )
            self.relabel = LiveRelabel(self.bus, settings_for(self.cfg, self.service.settings)).start()
        if self.recorder is not None:   # first: the bag holds every message the service sees
            self.recorder.start()
        if self.cfg.ros2.enabled:       # before the service: its camera waits for the camera_info it relays
            from labelbot.service.adapters.ros2 import Ros2Bridge  # lazy: only the adapters the config turns on are loaded
            self.ros2 = Ros2Bridge(self.cfg, self.bus, boxes=self._boxes, clock=self._clock).start()
        try:
            self.service.start()
        except BaseException:
            self.stop()                 # what started before it is stopped again
            raise
        s = self.service
        if self.cfg.map.use_published:     # the robot's own map (a map server's /map, Nav2's costmap)
            self._map_sub = self.bus.subscribe("map", s.post_map, self._decode_map)
        self._remote = RemoteControl(self.bus, {
            "status": s.status,
            "cancel": lambda: self._post(ev.RemoteCancel(stamp_s=s.now_s())),
            "abort": lambda: self._post(ev.RemoteAbort(stamp_s=s.now_s())),
            "scan": self._scan,
            "label": self._label,
            "resume": self._resume,
            "shutdown": self._shutdown,
        })
        if self.cfg.foxglove.enabled:
            from labelbot.service.adapters.foxglove_live import (
                FoxgloveLive,  # lazy: only the adapters the config turns on are loaded
            )
            self.foxglove = FoxgloveLive(self.cfg, self.bus, boxes=self._boxes,
                                         T_camerabase_camera=self.service.settings.T_camerabase_camera,
                                         inputs=self._live_inputs).start()

    @staticmethod
    def _decode_map(rec: Any) -> nav.OccupancyGrid:
        return nav.grid_from_cdr(rec.payload)

    def _boxes(self) -> list:
        from labelbot.wire.ros_msgs import Box  # lazy: only the adapters the config turns on are loaded
        return [Box(o.id, o.name, (float(o.dimensions_m[0]), float(o.dimensions_m[1]), float(o.dimensions_m[2])),
                    o.T_world_object)
                for o in self.service.known.map]

    def _post(self, event: ev.Event) -> dict:
        self.service.post_remote(event)
        return {"accepted": type(event).__name__, "state": str(self.service.dialog.state)}

    def _label(self, text: str) -> dict:
        """The dialog's verdict on a typed label (bounded wait): set, or refused with the reason."""
        ok, why = self.service.remote_label(text)
        if ok is None:
            raise TimeoutError(why)
        if not ok:
            raise Refused(why)
        return {"accepted": "RemoteLabel", "label": why, "state": str(self.service.dialog.state),
                "message": f"label set: {why}"}

    def _scan(self, objects: tuple[str, ...] = ()) -> dict:
        """``ctl scan``: in ``ready`` the checked box; in ``idle`` the known objects ``objects`` (all for
        none). Refused with one line for an unknown id, an empty object map or a busy dialog."""
        s = self.service
        refusal = scan_refusal(str(s.dialog.state), [o.id for o in s.known.map], tuple(objects))
        if refusal is not None:
            raise Refused(refusal.text())
        return self._post(ev.RemoteScan(stamp_s=s.now_s(), objects=tuple(objects)))

    def _resume(self) -> dict:
        try:
            return self.service.resume_interrupted()
        except ValueError as exc:
            raise Refused(str(exc)) from None

    def _shutdown(self) -> dict:
        self.service.request_shutdown()
        return {"shutting_down": True}

    def stop(self) -> None:
        if self.ros2 is not None:
            self.ros2.stop()
            self.ros2 = None
        if self.foxglove is not None:
            self.foxglove.stop()
            self.foxglove = None
        if self._remote is not None:
            self._remote.close()
            self._remote = None
        if self._map_sub is not None:
            self._map_sub.undeclare()
            self._map_sub = None
        self.service.stop()
        if self.relabel is not None:
            self.relabel.stop()
            self.relabel = None
        if self.recorder is not None:
            self.recorder.stop()

    def wait(self, timeout_s: float | None = None) -> bool:
        return self.service.wait(timeout_s)

    # --- outputs ------------------------------------------------------------------------------
    def _publish(self, role: str, body: Any) -> None:
        try:
            with self._publish_lock:
                if role == "preview":
                    stamp_ns, rgb = body
                    self.bus.publish("preview", msg.preview_to_cdr(stamp_ns, rgb))
                elif role == "prompt":
                    self.bus.publish("prompt", msg.encode_json("prompt", body), msg.JSON)
                elif role == "countdown":
                    self.bus.publish("countdown", msg.encode_json("countdown", {
                        "stamp_ns": body["stamp_ns"], "what": body["command"],
                        "remaining_s": float(body["remaining_s"]), "total_s": self.hold_s,
                        "progress": float(body["progress"]), "samples": int(body.get("samples", 0))}), msg.JSON)
                elif role == "dialog_state":
                    self.bus.publish("dialog_state", msg.encode_json("dialog_state", dict(
                        body, stamp_ns=int(self._clock()))), msg.JSON)
                elif role == "floor_grid":
                    self.bus.publish("floor_grid", nav.grid_to_cdr(body))
                elif role == "scan_plan":
                    self.bus.publish("scan_plan", msg.encode_json("scan_plan", dict(
                        body, stamp_ns=int(self._clock()))), msg.JSON)
        except Exception:  # noqa: BLE001 - publishing must never stop the dialog
            log.exception("could not publish %s", role)
