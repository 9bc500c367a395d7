"""The one driver factory: which driver object each config section names.

``build_driver(kind, cfg)`` makes one in-process driver (``labelbot driver KIND`` runs it as its own
process); ``build_drivers(cfg, bus)`` makes every input of the service, zenoh subscribers for the
drivers that run elsewhere. Driver modules are imported only when chosen (the Kinect SDK, Azure and
PortAudio are optional).
"""
from __future__ import annotations

from typing import Any

from labelbot.service.runtime.config import Config
from labelbot.wire.bus import Bus


def _unsupported(kind: str, driver: str) -> str:
    if driver == "sim":
        return f"[{kind}] driver 'sim' runs inside `labelbot demo` (one simulated world), not as its own process"
    if driver == "zenoh":
        return (f"[{kind}] driver 'zenoh' means the service subscribes to another publisher; "
                "there is nothing to run here")
    return f"[{kind}] driver {driver!r} cannot run as a process"


def build_driver(kind: str, cfg, input_path: str | None = None):
    """The driver object for ``kind`` from the config (imports its module only now)."""
    if kind == "camera":
        c = cfg.camera
        if c.driver == "k4a":
            from labelbot.drivers.camera_k4a import AzureKinectCamera
            return AzureKinectCamera(**c.options)
        if c.driver == "replay":
            from labelbot.drivers.camera_replay import ReplayCamera
            return ReplayCamera(**c.options)
        raise ValueError(_unsupported(kind, c.driver))
    if kind == "hands":
        h = cfg.hands
        if h.driver != "mediapipe":
            raise ValueError(_unsupported(kind, h.driver))
        from labelbot.drivers.hands_split import hand_tracker
        return hand_tracker(h.model_path, split=h.split, mirrored_input=h.mirrored, **h.options)
    if kind == "speech":
        s = cfg.speech
        if s.driver == "typed":
            from labelbot.drivers.speech_typed import TypedSpeech
            if input_path:
                return TypedSpeech(open(input_path, encoding="utf-8"))
            return TypedSpeech.from_stdin()
        from labelbot.drivers.vocabulary import Vocabulary
        vocab = Vocabulary.load(s.vocabulary) if s.vocabulary else Vocabulary.default()
        if s.driver == "pocketsphinx":
            from labelbot.drivers.speech_offline import MicrophoneSource, PocketSphinxSpeech, WavFileSource
            source = WavFileSource(input_path, realtime=True) if input_path else MicrophoneSource()
            return PocketSphinxSpeech(source, vocab, **s.options)
        if s.driver == "azure":
            import os

            from labelbot.drivers.speech_azure import AzureSpeech
            return AzureSpeech(os.environ.get(s.azure_key_env), os.environ.get(s.azure_region_env), s.language,
                               vocab, wav_path=input_path, **s.options)
        raise ValueError(_unsupported(kind, s.driver))
    if kind == "slam":
        raise ValueError(_unsupported(kind, cfg.slam.driver) + "; SLAM poses come from RTAB-Map through "
                         "zenoh-bridge-ros2dds (map [keys] slam_pose to its topic)")
    raise ValueError(_unsupported(kind, cfg.base.driver) + "; odometry and goals come from the robot "
                     "through zenoh-bridge-ros2dds (map [keys] base_odom / base_goal)")


def build_drivers(cfg: Config, bus: Bus) -> dict[str, Any]:
    """Driver objects for every input the config names (their modules are imported only now)."""
    from labelbot.drivers import zenoh_io

    out: dict[str, Any] = {}
    c = cfg.camera.driver
    if c == "zenoh":
        out["camera"] = zenoh_io.ZenohCamera(bus)
    elif c in ("k4a", "replay"):
        out["camera"] = build_driver("camera", cfg)
    else:
        raise ValueError(f"[camera] driver {c!r} runs only inside `labelbot demo`")
    h = cfg.hands.driver
    if h == "zenoh":
        out["hands"] = zenoh_io.ZenohHands(bus)
    elif h == "mediapipe":
        out["tracker"] = build_driver("hands", cfg)
    else:
        raise ValueError(f"[hands] driver {h!r} runs only inside `labelbot demo`")
    s = cfg.speech.driver
    if s == "zenoh":
        out["speech"] = zenoh_io.ZenohSpeech(bus)
    elif s in ("pocketsphinx", "azure", "typed"):
        out["speech"] = build_driver("speech", cfg)
    else:
        raise ValueError(f"[speech] driver {s!r} runs only inside `labelbot demo`")
    if cfg.slam.driver != "zenoh":
        raise ValueError(f"[slam] driver {cfg.slam.driver!r} runs only inside `labelbot demo`")
    out["slam"] = zenoh_io.ZenohSlam(bus, cfg.slam.msgtype)
    if cfg.base.driver == "zenoh":
        from labelbot.drivers.base import HaltDetector
        out["base"] = zenoh_io.ZenohBase(bus, HaltDetector(cfg.base.halt_speed_mps, cfg.base.halt_angular_radps,
                                                           cfg.base.settle_s))
    elif cfg.base.driver == "none":
        out["base"] = None
    else:
        raise ValueError(f"[base] driver {cfg.base.driver!r} runs only inside `labelbot demo`")
    return out
