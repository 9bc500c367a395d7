"""The one driver factory: which driver object each config section names.

``build_driver(kind, cfg)`` makes one in-process driver (``labelbot driver KIND`` runs it as its own
process); ``build_drivers(cfg, bus)`` makes every input of the service, zenoh subscribers for the
drivers that run elsewhere. Driver modules are imported only when chosen (the Kinect SDK, Azure and
PortAudio are optional).
"""
from __future__ import annotations

import ast
import importlib
import importlib.util
import inspect
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

from labelbot.service.config.loader import ConfigError
from labelbot.service.config.sections import Config
from labelbot.wire.bus import Bus
from labelbot.wire.types import HandsObservation

if TYPE_CHECKING:
    from labelbot.drivers.hands_rate import HandsRate

# [section.options] of an in-process driver: (module, constructor) whose keyword parameters are the
# options, minus those the factory fills in itself
_OPTION_TARGETS: dict[tuple[str, str], list[tuple[str, str]]] = {
    ("camera", "k4a"): [("labelbot.drivers.camera_k4a", "AzureKinectCamera")],
    ("camera", "k4a_playback"): [("labelbot.drivers.camera_k4a_playback", "KinectPlaybackCamera")],
    ("camera", "replay"): [("labelbot.drivers.camera_replay", "ReplayCamera")],
    ("hands", "mediapipe"): [("labelbot.drivers.hands_split", "SplitHandTracker"),
                             ("labelbot.drivers.hands", "MediaPipeHandTracker")],
    ("speech", "pocketsphinx"): [("labelbot.drivers.speech_offline", "PocketSphinxSpeech")],
    ("speech", "azure"): [("labelbot.drivers.speech_azure", "AzureSpeech")],
    ("speech", "typed"): [],
}
_FILLED_IN = {"self", "loader", "host_ns", "source", "vocabulary", "wav_path", "on_error", "sdk_loader", "key",
              "region", "language", "model_path", "mirrored_input", "lines"}


def driver_options(kind: str, driver: str) -> tuple[dict[str, inspect.Parameter], set[str]]:
    """The options ``[kind.options]`` may hold for ``driver`` (name -> parameter) and the required ones."""
    known: dict[str, inspect.Parameter] = {}
    required: set[str] = set()
    for i, (module, name) in enumerate(_OPTION_TARGETS.get((kind, driver), [])):
        params = inspect.signature(getattr(importlib.import_module(module), name)).parameters
        for p in params.values():
            if p.name in _FILLED_IN or p.kind in (p.VAR_KEYWORD, p.VAR_POSITIONAL):
                continue
            known.setdefault(p.name, p)
            if i == 0 and p.default is p.empty:
                required.add(p.name)
    return known, required


def check_options(kind: str, driver: str, options: Mapping[str, Any]) -> None:
    """Raises ConfigError naming ``[kind.options] key`` for an unknown or missing option."""
    if (kind, driver) not in _OPTION_TARGETS:
        if options:
            raise ConfigError(f"[{kind}.options] {sorted(options)[0]}: driver {driver!r} takes no options here")
        return
    known, required = driver_options(kind, driver)
    for key in sorted(options):
        if key not in known:
            raise ConfigError(f"[{kind}.options] {key}: unknown option of driver {driver!r}; its options are "
                              f"{', '.join(known) or 'none'}")
    for key in sorted(required - set(options)):
        raise ConfigError(f"[{kind}.options] {key}: driver {driver!r} needs this option")
    for key, value in sorted(options.items()):
        ann = _annotation(known[key])
        choices = _choices(ann)
        if choices is not None:
            if not any(type(value) is type(c) and value == c for c in choices):
                raise ConfigError(f"[{kind}.options] {key}: must be one of {', '.join(map(repr, choices))}, "
                                  f"got {value!r}")
            continue
        wanted = _option_type(ann)
        if wanted is not None and not _matches(value, wanted):
            raise ConfigError(f"[{kind}.options] {key}: must be {wanted}, got {value!r}")


def _annotation(p: inspect.Parameter) -> str:
    """An option's annotation as the source spells it (``from __future__ import annotations``), or its
    default's type name."""
    return str(p.annotation) if p.annotation is not p.empty else type(p.default).__name__


def _choices(ann: str) -> tuple | None:
    """The values of a ``Literal[...]`` annotation (as the source spells it), else None."""
    if not ann.startswith("Literal[") or not ann.endswith("]"):
        return None
    try:
        values = ast.literal_eval(f"({ann[len('Literal['):-1]},)")
    except (ValueError, SyntaxError):
        return None
    return tuple(values)


def _option_type(ann: str) -> str | None:
    if "bool" in ann:
        return "true or false"
    if "float" in ann:
        return "a number"
    if "int" in ann and "str" not in ann:
        return "an integer"
    if ann in ("str", "str | pathlib.Path", "str | os.PathLike", "pathlib.Path"):
        return "a string"
    return None


def _matches(value: Any, wanted: str) -> bool:
    if value is None or (wanted != "true or false" and isinstance(value, bool)):
        return False
    return {"true or false": isinstance(value, bool), "a number": isinstance(value, (int, float)),
            "an integer": isinstance(value, int), "a string": isinstance(value, str)}[wanted]


def _build(kind: str, driver: str, factory: Callable[..., Any], *args: Any, **options: Any) -> Any:
    """Calls a driver constructor; a bad option value becomes one ConfigError line."""
    check_options(kind, driver, options)
    try:
        return factory(*args, **options)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"[{kind}.options] of driver {driver!r}: {exc}") from None


# what an in-process driver needs beyond labelbot's own dependencies: module -> how to get it
_PREREQUISITES: dict[tuple[str, str], tuple[str, str]] = {
    ("camera", "k4a"): ("pyk4a", "the Azure Kinect driver needs the kinect extra and the Azure Kinect SDK "
                                 "(pyk4a-bundle has it): run `deploy/setup.sh --kinect` and labelbot from .venv-kinect"),
    ("camera", "k4a_playback"): ("pyk4a", "an Azure Kinect recording plays through the Azure Kinect SDK (pyk4a-bundle "
                                          "has it): run `deploy/setup.sh --kinect` and labelbot from .venv-kinect"),
    ("speech", "azure"): ("azure.cognitiveservices.speech", "Azure speech needs the azure extra: "
                                                            "pip install 'labelbot[azure]'"),
}


def check_config(cfg: Config, kinds: tuple[str, ...] = ("camera", "hands", "speech")) -> None:
    """Everything that can be checked without opening a device: the options of each in-process driver
    and whether what it needs beyond labelbot is installed. Raises ConfigError on the first problem."""
    for kind in kinds:
        section = getattr(cfg, kind)
        check_options(kind, section.driver, section.options)
        need = _PREREQUISITES.get((kind, section.driver))
        if need is not None:
            try:
                found = importlib.util.find_spec(need[0]) is not None
            except ModuleNotFoundError:
                found = False
            if not found:
                raise ConfigError(f"[{kind}] driver: {need[1]}")
    if cfg.hands.driver == "mediapipe" and "hands" in kinds:
        from labelbot.drivers.interfaces import DriverError  # lazy: only the configured driver's module is loaded
        from labelbot.drivers.models import hand_model_path  # lazy: only the configured driver's module is loaded
        try:
            hand_model_path(cfg.hands.model_path)
        except DriverError as exc:
            raise ConfigError(f"[hands] model_path: {exc}") from None
    if cfg.speech.driver == "pocketsphinx" and "speech" in kinds:
        try:
            import sounddevice  # noqa: F401 - needs the PortAudio shared library  # lazy: optional dependency (a microphone)
        except (ImportError, OSError) as exc:
            raise ConfigError(f"[speech] driver: 'pocketsphinx' listens to the microphone, which needs PortAudio "
                              f"(apt install libportaudio2): {exc}") from None


def _unsupported(kind: str, driver: str) -> str:
    if driver == "sim":
        return f"[{kind}] driver 'sim' runs inside `labelbot demo` (one simulated world), not as its own process"
    if driver == "zenoh":
        return (f"[{kind}] driver 'zenoh' means the service subscribes to another publisher; "
                "there is nothing to run here")
    return f"[{kind}] driver {driver!r} cannot run as a process"


def build_driver(kind: str, cfg: Config, input_path: str | None = None) -> Any:
    """The driver object for ``kind`` from the config (imports its module only now)."""
    if kind == "camera":
        c = cfg.camera
        if c.driver == "k4a":
            from labelbot.drivers.camera_k4a import AzureKinectCamera  # lazy: only the configured driver's module is loaded
            return _build(kind, c.driver, AzureKinectCamera, **c.options)
        if c.driver == "k4a_playback":
            from labelbot.drivers.camera_k4a_playback import (
                KinectPlaybackCamera,  # lazy: only the configured driver's module is loaded
            )
            return _build(kind, c.driver, KinectPlaybackCamera, **c.options)
        if c.driver == "replay":
            from labelbot.drivers.camera_replay import ReplayCamera  # lazy: only the configured driver's module is loaded
            return _build(kind, c.driver, ReplayCamera, **c.options)
        raise ValueError(_unsupported(kind, c.driver))
    if kind == "hands":
        h = cfg.hands
        if h.driver != "mediapipe":
            raise ValueError(_unsupported(kind, h.driver))
        from labelbot.drivers.hands_split import hand_tracker  # lazy: only the configured driver's module is loaded
        check_options(kind, h.driver, h.options)
        try:
            return hand_tracker(h.model_path, split=h.split, mirrored_input=h.mirrored, **h.options)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"[hands.options] of driver 'mediapipe': {exc}") from None
    if kind == "speech":
        s = cfg.speech
        if s.driver == "typed":
            check_options(kind, s.driver, s.options)
            from labelbot.drivers.speech_typed import TypedSpeech  # lazy: only the configured driver's module is loaded
            if input_path:
                return TypedSpeech(open(input_path, encoding="utf-8"))
            return TypedSpeech.from_stdin()
        from labelbot.drivers.vocabulary import Vocabulary  # lazy: only the configured driver's module is loaded
        vocab = Vocabulary.load(s.vocabulary) if s.vocabulary else Vocabulary.default()
        if s.driver == "pocketsphinx":
            from labelbot.drivers.speech_offline import (  # lazy: only the configured driver's module is loaded
                MicrophoneSource,
                PocketSphinxSpeech,
                WavFileSource,
            )
            source = WavFileSource(input_path, realtime=True) if input_path else MicrophoneSource()
            return _build(kind, s.driver, PocketSphinxSpeech, source, vocab, **s.options)
        if s.driver == "azure":
            import os  # lazy: only the configured driver's module is loaded

            from labelbot.drivers.speech_azure import AzureSpeech  # lazy: only the configured driver's module is loaded
            return _build(kind, s.driver, AzureSpeech, os.environ.get(s.azure_key_env),
                          os.environ.get(s.azure_region_env), s.language, vocab, wav_path=input_path, **s.options)
        raise ValueError(_unsupported(kind, s.driver))
    if kind == "slam":
        raise ValueError(_unsupported(kind, cfg.slam.driver) + "; SLAM poses come from RTAB-Map through "
                         "zenoh-bridge-ros2dds (map [keys] slam_pose to its topic)")
    raise ValueError(_unsupported(kind, cfg.base.driver) + "; odometry and goals come from the robot "
                     "through zenoh-bridge-ros2dds (map [keys] base_odom / base_goal)")


def hands_rate(cfg: Config) -> HandsRate | None:
    """The hand model's rate per dialog state from ``[hands]`` (None with ``gate = false``)."""
    h = cfg.hands
    if not h.gate:
        return None
    from labelbot.drivers.hands_rate import HandsRate, any_hand  # lazy: only the configured driver's module is loaded
    wakes = any_hand if h.wake_on == "hand" else command_shown(cfg)
    return HandsRate(h.full_rate_states, h.low_rate_hz, h.watch_rate_hz, h.wake_s,
                     awake_rate_hz=h.awake_rate_hz, wakes=wakes)


def command_shown(cfg: Config) -> Callable[[str | None, HandsObservation], bool]:
    """``[hands] wake_on = "command"``: does a frame show the start of a hand command of the state?"""
    from labelbot.dialogs.machine import shows_command  # lazy: only the configured driver's module is loaded
    min_score = cfg.dialog.min_score

    def wakes(state: str | None, obs: HandsObservation) -> bool:
        right, left = obs.hand("right"), obs.hand("left")
        return shows_command(state, None if right is None else right.landmarks_px,
                             None if left is None else left.landmarks_px, min_score)
    return wakes


def build_drivers(cfg: Config, bus: Bus) -> dict[str, Any]:
    """Driver objects for every input the config names (their modules are imported only now)."""
    from labelbot.drivers import zenoh_io  # lazy: only the configured driver's module is loaded

    out: dict[str, Any] = {}
    c = cfg.camera.driver
    if c == "zenoh":
        out["camera"] = zenoh_io.ZenohCamera(bus)
    elif c in ("k4a", "k4a_playback", "replay"):
        out["camera"] = build_driver("camera", cfg)
    else:
        raise ValueError(f"[camera] driver {c!r} runs only inside `labelbot demo`")
    h = cfg.hands.driver
    if h == "zenoh":
        out["hands"] = zenoh_io.ZenohHands(bus)
    elif h == "mediapipe":
        out["tracker"] = build_driver("hands", cfg)
        out["hands_rate"] = hands_rate(cfg)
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
        from labelbot.drivers.mobile_base import HaltDetector  # lazy: only the configured driver's module is loaded
        out["base"] = zenoh_io.ZenohBase(bus, HaltDetector(cfg.base.halt_speed_mps, cfg.base.halt_angular_radps,
                                                           cfg.base.settle_s))
    elif cfg.base.driver == "none":
        out["base"] = None
    else:
        raise ValueError(f"[base] driver {cfg.base.driver!r} runs only inside `labelbot demo`")
    return out
