"""`labelbot driver KIND [--config FILE]` — run one driver as its own process, publishing over zenoh.

KIND is camera, hands, speech, slam or base; which implementation comes from the config section of
that kind. The process listens on a free loopback port (so peers can reach it directly) and connects
to the service (runtime file, else the config's endpoint, or ``--connect``). ``hands`` subscribes to
the camera's color key. SIGTERM / SIGINT end it cleanly (exit 0).
"""
from __future__ import annotations

import argparse
import sys

KINDS = ("camera", "hands", "speech", "slam", "base")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("kind", choices=KINDS, help="which driver to run")
    parser.add_argument("--config", help="a labelbot TOML config (default: built-in defaults)")
    parser.add_argument("--robot", help="robot name (overrides [robot] name)")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT",
                        help="zenoh endpoint to connect to (repeatable; default: the service's)")
    parser.add_argument("--listen", action="append", metavar="ENDPOINT",
                        help="zenoh endpoint to listen on (default tcp/127.0.0.1:0, a free loopback port)")
    parser.add_argument("--input", metavar="FILE", help="speech: WAV file (pocketsphinx/azure) instead of the "
                        "microphone; typed: a text file instead of stdin")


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


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import logging
    import signal
    import threading

    from labelbot.drivers.interfaces import DriverError
    from labelbot.drivers.zenoh_io import publish_driver, publish_hands
    from labelbot.service.bus import Bus, BusError, service_endpoints
    from labelbot.service.config import ConfigError, load_config

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    log = logging.getLogger(f"labelbot.driver.{args.kind}")
    try:
        cfg = load_config(args.config)
        if args.robot:
            cfg = dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot, name=args.robot))
        driver = build_driver(args.kind, cfg, args.input)
    except (ConfigError, ValueError, TypeError, OSError, DriverError) as exc:
        print(f"labelbot driver {args.kind}: {exc}", file=sys.stderr)
        return 2
    connect = tuple(args.connect) if args.connect else service_endpoints(cfg)[0]
    listen = tuple(args.listen) if args.listen else ("tcp/127.0.0.1:0",)

    done = threading.Event()

    def on_signal(signum, _frame) -> None:
        log.info("signal %d: stopping", signum)
        done.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        with Bus(cfg, listen=listen, connect=connect, connect_timeout_s=0.5) as bus:
            if args.kind == "hands":
                pub = publish_hands(bus, driver)
            else:
                pub = publish_driver(bus, driver)
            log.info("publishing %s under %s (listen %s, connect %s)", args.kind, bus.keys.prefix,
                     ", ".join(bus.endpoints), ", ".join(connect))
            print(f"ready: {args.kind} on {', '.join(bus.endpoints)}", flush=True)
            with pub:
                done.wait()
            log.info("published %d messages", pub.published)
    except (BusError, DriverError) as exc:
        print(f"labelbot driver {args.kind}: {exc}", file=sys.stderr)
        return 1
    return 0
