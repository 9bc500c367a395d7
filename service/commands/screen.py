"""`labelbot screen [--config FILE]` — the robot's screen: a web page for the person in front of the robot.

Shows the live camera with the hands, the fingertip, the registered points and the fitted box, the
prompt, the progress, the countdown of a held gesture, what was heard, the drivers' health and the
last error, and offers cancel / abort / start scan / type a label (the operations of `labelbot ctl`).
Says each prompt aloud (`[screen] tts`, unless `mute`). Serves loopback only unless the config opts
in (then HTTPS and a token): see docs/screen.md. Exit codes: 0 stopped, 1 runtime error, 2 config error.
"""
from __future__ import annotations

import argparse
import asyncio
import dataclasses
import logging
import signal
import sys
import threading
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:   # imported where they are used (start-up cost of `labelbot screen --help`)
    from labelbot.service.config.sections import Config
    from labelbot.service.screen.tts import Speaker
    from labelbot.wire.bus import Bus
    from labelbot.wire.instances import Target


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", help="a labelbot TOML config ([screen], robot name, zenoh settings)")
    parser.add_argument("--robot", help="robot name (default: from the config, else 'robot')")
    parser.add_argument("--connect", action="append", metavar="ENDPOINT",
                        help="zenoh endpoint of the service (default: its discovery file, else the config)")
    parser.add_argument("--instance", metavar="ID",
                        help="the service instance to show, when several of the robot run (`labelbot ctl status` lists them)")
    parser.add_argument("--port", type=int, help="HTTP(S) port (overrides [screen] port)")
    parser.add_argument("--mute", action="store_true", help="do not speak the prompts")
    parser.add_argument("--log-level", default="info", type=str.lower, choices=["debug", "info", "warning", "error"],
                        help="log level")


def run(args: argparse.Namespace) -> int:
    # the command's imports are here, not at the top: `labelbot screen --help` needs none of them (start-up cost)

    from labelbot.service.config.loader import ConfigError  # lazy: start-up cost (the command's parser and --help need none of it)
    from labelbot.service.screen.tts import (  # lazy: start-up cost (the command's parser and --help need none of it)
        Speaker,
        azure_voice,
    )
    from labelbot.wire.bus import Bus, BusError  # lazy: start-up cost (the command's parser and --help need none of it)
    from labelbot.wire.instances import (  # lazy: start-up cost (the command's parser and --help need none of it)
        AmbiguousService,
        UnknownInstance,
    )

    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s")
    log = logging.getLogger("labelbot.screen")
    try:
        cfg = _config(args)
    except ConfigError as exc:
        print(f"labelbot screen: {exc}", file=sys.stderr)
        return 2
    sc = cfg.screen
    try:
        cfg, target = _target(args, cfg)
    except (AmbiguousService, UnknownInstance) as exc:
        listing = f":\n{exc.listing()}" if isinstance(exc, AmbiguousService) else ""
        print(f"labelbot screen: {exc}; choose one with --instance ID or --connect ENDPOINT{listing}", file=sys.stderr)
        return 2
    endpoints, where = target.endpoints, target.where
    try:
        with Bus(cfg, listen=("tcp/127.0.0.1:0",), connect=endpoints, connect_timeout_s=2.0) as bus:
            voice = None
            if tuple(sc.tts) == ("azure",) and not sc.mute:
                voice = azure_voice(cfg.speech.azure_key_env, cfg.speech.azure_region_env, cfg.speech.language)
            speaker = Speaker(() if voice else sc.tts, sc.mute, voice)
            try:
                asyncio.run(_serve(cfg, bus, speaker, where, args.instance))
            finally:
                speaker.close()
    except (BusError, OSError, ValueError) as exc:
        log.debug("screen failed", exc_info=exc)
        print(f"labelbot screen: {exc}", file=sys.stderr)
        return 1
    return 0


def _config(args: argparse.Namespace) -> Config:
    """The config file with the command line's robot, port and mute (checked by the config's rules)."""

    from labelbot.service.config.loader import (  # lazy: start-up cost (the command's parser and --help need none of it)
        load_config,
        parse_config,
    )

    cfg = load_config(args.config)
    if args.robot:
        cfg = dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot, name=args.robot))
    if args.port is not None or args.mute:
        screen = dataclasses.replace(cfg.screen, port=cfg.screen.port if args.port is None else args.port,
                                     mute=cfg.screen.mute or args.mute)
        raw = {"screen": {f.name: (list(v) if isinstance(v := getattr(screen, f.name), tuple) else v)
                          for f in dataclasses.fields(screen) if getattr(screen, f.name) is not None}}
        parse_config(raw)                       # the same rules for the overridden values
        cfg = dataclasses.replace(cfg, screen=screen)
    return cfg


def _target(args: argparse.Namespace, cfg: Config) -> tuple[Config, Target]:
    """Where the service is (labelbot.wire.instances.find_service), and the config with its robot."""

    from labelbot.wire.instances import find_service  # lazy: start-up cost (the command's parser and --help need none of it)
    target = find_service(cfg.robot.name, bool(args.robot or args.config), cfg.zenoh.listen_endpoints,
                          connect=tuple(args.connect or ()), config=args.config, instance=args.instance)
    if target.robot != cfg.robot.name:
        cfg = dataclasses.replace(cfg, robot=dataclasses.replace(cfg.robot, name=target.robot))
    return cfg, target


async def _serve(cfg: Config, bus: Bus, speaker: Speaker, where: str, instance: str | None) -> None:
    """The screen's server on the bus until SIGTERM / SIGINT; ``where`` names the service's endpoints,
    ``instance`` the service chosen (None: whoever answers, asked at every request)."""

    from labelbot.service.adapters import systemd  # lazy: start-up cost (the command's parser and --help need none of it)
    from labelbot.service.adapters.remote import (  # lazy: start-up cost (the command's parser and --help need none of it)
        ControlClient,
    )
    from labelbot.service.screen.bridge import (  # lazy: start-up cost (the command's parser and --help need none of it)
        FrameEncoder,
        ScreenBridge,
    )
    from labelbot.service.screen.server import (  # lazy: start-up cost (the command's parser and --help need none of it)
        ScreenApp,
        serve,
    )

    sc = cfg.screen
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, stop.set)
    holder: dict[str, ScreenApp] = {}
    encoder = FrameEncoder(sc.view_width, sc.jpeg_quality, sc.max_fps,
                           wanted=lambda: "app" in holder and holder["app"].watching(),
                           deliver=lambda f: holder["app"].deliver(f) if "app" in holder else None)
    bridge = ScreenBridge(bus, lambda kind: holder["app"].changed(kind) if "app" in holder else None, encoder)
    bridge.on_prompt = speaker.say
    client = ControlClient(bus, where, instance)

    def control(op: str, text: str | None) -> dict[str, Any]:
        return client.request(op, text, 3.0)

    polling = threading.Event()
    threading.Thread(target=bridge.poll_status, args=(lambda: client.request("status", None, 2.0), polling),
                     name="labelbot-screen-status", daemon=True).start()

    def make_app(loop: asyncio.AbstractEventLoop) -> ScreenApp:
        holder["app"] = ScreenApp(sc, bridge, control, loop)
        return holder["app"]

    def ready(url: str, _app: ScreenApp) -> None:
        print(f"labelbot screen: serving {url} for robot {cfg.robot.name!r} (service at {where})", flush=True)
        systemd.notify("READY=1", f"STATUS=serving {url}")

    try:
        await serve(sc, make_app, ready, stop)
    finally:
        polling.set()
        encoder.close()
