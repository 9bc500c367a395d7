"""The TOML configuration of ``labelbot run --config FILE`` / ``labelbot driver KIND --config FILE``.

``load_config(path)`` (or ``parse_config(dict)``) validates every key before anything is built and
returns the frozen dataclasses of :mod:`labelbot.service.config.sections` with the defaults filled in.
Each key is checked against its declaration (type, allowed values, range); a bad value raises
:class:`ConfigError` naming the section and key, e.g. ``[camera] driver: 'kinnect' is not one of k4a,
replay, zenoh, sim``. Unknown sections and keys are rejected. The packaged ``default_config.toml`` lists
every key (it is rendered from the declarations: ``render.py``).
"""
from __future__ import annotations

import dataclasses
import ipaddress
import json
import pathlib
import re
import tomllib
import typing
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import zenoh

from labelbot.dialogs.flow import STATE_NAMES
from labelbot.service.config.sections import SECTIONS, Config, HandsConfig, Ros2Config, ScreenConfig
from labelbot.wire.bus import ZenohConfig
from labelbot.wire.endpoints import Endpoint, EndpointError, is_loopback, parse_endpoint
from labelbot.wire.keys import ROLES, KeyExprError, Keys, check_key
from labelbot.wire.rmw_zenoh import Ros2Error, check_topic
from labelbot.wire.setting import Setting, check_number, declared

DEFAULT_CONFIG_FILE = pathlib.Path(__file__).with_name("default_config.toml")


class ConfigError(ValueError):
    """A configuration value is wrong; the message names ``[section] key`` and what is allowed."""


# --- one key against its declaration -------------------------------------------------------------

def _is_number(v: Any) -> bool:
    try:
        check_number("", v, Setting(doc=""), integer=False)
    except ValueError:
        return False
    return True


def _rigid(rows: list) -> bool:
    """A 4x4 rigid transform: a rotation (orthonormal, det +1) and a translation in metres (within 10 m)."""
    m = np.asarray(rows, float)
    r = m[:3, :3]
    return bool(np.allclose(r @ r.T, np.eye(3), atol=1e-3) and np.linalg.det(r) > 0
                and np.all(np.abs(m[:3, 3]) <= 10.0) and np.allclose(m[3], [0, 0, 0, 1]))


def _matrix_ok(v: list) -> bool:
    return not v or (len(v) == 4 and all(isinstance(r, list) and len(r) == 4 and all(map(_is_number, r))
                                         for r in v) and _rigid(v))


_LIST_RULES: dict[tuple[str, str], Callable[[list], bool]] = {
    ("camera", "T_camerabase_camera"): _matrix_ok,
    ("geometry", "margin_m"): lambda v: len(v) == 3 and all(_is_number(x) and 0 <= x <= 1 for x in v),
    ("scan", "stops"): lambda v: len(v) <= 64 and all(isinstance(s, list) and len(s) == 3 and all(map(_is_number, s))
                                                      and all(abs(x) <= 1e5 for x in s) for s in v),
    ("scan", "area_m"): lambda v: not v or (len(v) == 4 and all(map(_is_number, v)) and v[0] < v[2] and v[1] < v[3]),
}


def _check_list(where: str, rule: tuple[str, str], value: Any, s: Setting) -> list:
    if not isinstance(value, list) or not _LIST_RULES[rule](value):
        raise ConfigError(f"{where}: must be {s.shape}, got {value!r}")
    return [list(map(float, v)) if isinstance(v, list) else float(v) for v in value]


def _check_string(where: str, value: Any, s: Setting) -> str:
    if not isinstance(value, str) or (value == "" and not s.empty_ok):
        raise ConfigError(f"{where}: must be a non-empty string, got {value!r}")
    if s.choices and value not in s.choices:
        raise ConfigError(f"{where}: {value!r} is not one of {', '.join(s.choices)}")
    if any(not c.isprintable() for c in value):
        raise ConfigError(f"{where}: must be printable text, got {value!r}")
    return value


def _check_value(section: str, key: str, value: Any, hint: Any, s: Setting) -> Any:
    where = f"[{section}] {key}"
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, __import__("types").UnionType) and type(None) in args:   # X | None
        hint = next(a for a in args if a is not type(None))
        origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: must be true or false, got {value!r}")
        return value
    if hint in (int, float):
        try:
            return check_number(where, value, s, integer=hint is int)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
    if hint is str:
        return _check_string(where, value, s)
    if origin is tuple:
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"{where}: must be a list of strings, got {value!r}")
        return tuple(value)
    if hint is list:
        return _check_list(where, (section, key), value, s)
    if origin is Mapping or hint is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: must be a table, got {value!r}")
        return dict(value)
    raise AssertionError(f"no rule for {where} ({hint!r})")


def _section(name: str, raw: Any) -> Any:
    cls = SECTIONS[name]
    if not isinstance(raw, dict):
        raise ConfigError(f"[{name}]: must be a table, got {raw!r}")
    known = {f.name: s for f, s in declared(cls)}
    unknown = sorted(set(raw) - set(known))
    if unknown:
        raise ConfigError(f"[{name}] {unknown[0]}: unknown key; known keys are {', '.join(known)}")
    hints = typing.get_type_hints(cls)
    values = {k: _check_value(name, k, v, hints[k], known[k]) for k, v in raw.items()}
    try:
        return cls(**values).validate() if hasattr(cls, "validate") else cls(**values)
    except ValueError as exc:       # a rule across keys of the section (e.g. the dialog's min_samples)
        raise ConfigError(f"[{name}] {exc}") from None


# --- zenoh endpoints and remote access (docs/remote-access.md) ----------------------------------

# what a zenoh JSON5 file must set before labelbot listens or connects beyond loopback
_TLS = "transport/link/tls"
_TLS_FILES = {"root CA": ("root_ca_certificate",),
              "listen": ("listen_certificate", "listen_private_key"),
              "connect": ("connect_certificate", "connect_private_key")}


def _endpoints(key: str, endpoints: tuple[str, ...]) -> list[Endpoint]:
    out = []
    for text in endpoints:
        try:
            out.append(parse_endpoint(text))
        except EndpointError as exc:
            raise ConfigError(f"[zenoh] {key}: {exc}") from None
    return out


def _zenoh_json(conf: Any, path: str) -> Any:
    return json.loads(conf.get_json(path))


def _load_zenoh_file(config_file: str) -> Any:
    path = pathlib.Path(config_file).expanduser()
    try:
        return zenoh.Config.from_file(str(path))
    except zenoh.ZError as exc:
        why = str(exc).split(" at /", 1)[0].strip()     # zenoh appends its source location
        raise ConfigError(f"[zenoh] config_file: {config_file!r} is not a usable zenoh configuration: {why}") from None


def _check_secure_file(z: ZenohConfig, conf: Any, need: tuple[str, ...], why: str) -> None:
    """Raises ConfigError unless ``conf`` has mutual TLS (CA and the certificate+key of ``need``) and a
    deny-by-default access control."""
    where = f"[zenoh] config_file: {z.config_file!r} (needed because {why})"
    if _zenoh_json(conf, f"{_TLS}/enable_mtls") is not True:
        raise ConfigError(f"{where} does not enable mutual TLS: set {_TLS}/enable_mtls = true")
    for part in ("root CA", *need):
        for name in _TLS_FILES[part]:
            value = _zenoh_json(conf, f"{_TLS}/{name}")
            if value is None and _zenoh_json(conf, f"{_TLS}/{name}_base64") is None:
                raise ConfigError(f"{where} has no {_TLS}/{name} (the {part} certificate/key of mutual TLS)")
            if value is not None and not pathlib.Path(str(value)).expanduser().is_file():
                raise ConfigError(f"{where}: {_TLS}/{name} {value!r} does not exist")
    if _zenoh_json(conf, "access_control/enabled") is not True:
        raise ConfigError(f"{where} does not enable access control: set access_control/enabled = true "
                          "with rules for operators and viewers")
    if _zenoh_json(conf, "access_control/default_permission") != "deny":
        raise ConfigError(f"{where}: access_control/default_permission must be \"deny\" (allow what each "
                          "subject may do, nothing else)")


def check_zenoh(z: ZenohConfig, listen: tuple[str, ...] | None = None,
                connect: tuple[str, ...] | None = None) -> None:
    """The remote-access rule for every listen and connect endpoint (``None`` = the configured ones).

    Loopback endpoints are always allowed. Anything else needs ``remote_access = true``, a TLS
    protocol (tls, quic) and ``config_file`` with mutual TLS and deny-by-default access control.
    Raises :class:`ConfigError` naming the key and what is missing.
    """
    listen_eps = _endpoints("listen", z.listen_endpoints if listen is None else listen)
    connect_eps = _endpoints("connect", z.connect if connect is None else connect)
    for ep in connect_eps:
        if ep.port == 0:
            raise ConfigError(f"[zenoh] connect: {ep.text!r}: port 0 cannot be connected to")
    conf = _load_zenoh_file(z.config_file) if z.config_file is not None else None
    beyond = [("listen", ep) for ep in listen_eps if not ep.is_loopback]
    beyond += [("connect", ep) for ep in connect_eps if not ep.is_loopback]
    for key, ep in beyond:
        if not z.remote_access:
            raise ConfigError(f"[zenoh] {key}: {ep.text!r} is not a loopback address; reaching beyond this "
                              "machine needs remote_access = true (see docs/remote-access.md)")
        if not ep.is_tls:
            raise ConfigError(f"[zenoh] {key}: {ep.text!r} is not loopback and not TLS; beyond this machine "
                              "use tls/ or quic/ with mutual TLS (see docs/remote-access.md)")
        if conf is None:
            raise ConfigError(f"[zenoh] config_file: missing; {key} {ep.text!r} goes beyond this machine and "
                              "needs a zenoh JSON5 file with mutual TLS and access control")
        _check_secure_file(z, conf, (key,), f"[zenoh] {key} has {ep.text!r}")


def _check_keys(keys: Any) -> dict[str, str]:
    if not isinstance(keys, dict):
        raise ConfigError(f"[keys]: must be a table of role = \"key\", got {keys!r}")
    for role, key in keys.items():
        if role not in ROLES:
            raise ConfigError(f"[keys] {role}: unknown role; roles are {', '.join(ROLES)}")
        try:
            check_key(key, "key")
        except KeyExprError as exc:
            raise ConfigError(f"[keys] {role}: {exc}") from None
    return dict(keys)


def parse_config(raw: Mapping[str, Any], source: str | None = None) -> Config:
    """Validates a parsed TOML document (a dict) and builds the Config: every key against its declaration,
    then the rules across keys. ``labelbot run`` and ``--check-config`` both go through here."""
    if not isinstance(raw, Mapping):
        raise ConfigError("the configuration must be a TOML table")
    allowed = set(SECTIONS) | {"keys"}
    unknown = sorted(set(raw) - allowed)
    if unknown:
        raise ConfigError(f"[{unknown[0]}]: unknown section; sections are {', '.join(sorted(allowed))}")
    built: dict[str, Any] = {name: _section(name, raw[name]) for name in SECTIONS if name in raw}
    if "hands" in built:    # a [hands.watch_rate_hz] given sets those states' rates; the others keep theirs
        h = built["hands"]
        built["hands"] = dataclasses.replace(h, watch_rate_hz={**HandsConfig().watch_rate_hz, **h.watch_rate_hz})
    cfg = Config(**built, keys=_check_keys(raw.get("keys", {})), source=source)
    try:
        Keys(cfg.robot.name, cfg.keys)
    except KeyExprError as exc:
        raise ConfigError(f"[robot] name: {exc}") from None
    z = cfg.zenoh
    if z.config_file is not None and not pathlib.Path(z.config_file).expanduser().is_file():
        raise ConfigError(f"[zenoh] config_file: {z.config_file!r} does not exist")
    check_zenoh(z)
    _check_hands(cfg)
    _check_screen(cfg.screen)
    _check_ros2(cfg.ros2)
    _check_record(cfg)
    if cfg.foxglove.enabled and not _loopback_host(cfg.foxglove.host):
        raise ConfigError(f"[foxglove] host: {cfg.foxglove.host!r} is not a loopback address; the Foxglove server "
                          "has no authentication, reach it through an SSH tunnel (docs/foxglove.md)")
    return cfg


def _check_ros2(r: Ros2Config) -> None:
    if not r.node_name or set(r.node_name) & set("/*$#?%, "):
        raise ConfigError(f"[ros2] node_name: one plain word, got {r.node_name!r}")
    if not r.namespace.startswith("/") or (r.namespace != "/" and (r.namespace.endswith("/") or "//" in r.namespace)):
        raise ConfigError(f"[ros2] namespace: / or /a/b, got {r.namespace!r}")
    for key in ("color_topic", "depth_topic", "camera_info_topic", "pose_topic", "odom_topic", "state_topic",
                "preview_topic", "boxes_topic", "goal_topic"):
        value = getattr(r, key)
        if value:
            try:
                check_topic(value)
            except Ros2Error as exc:
                raise ConfigError(f"[ros2] {key}: {exc}") from None


def _check_states(section: str, key: str, states: tuple[str, ...]) -> None:
    """Every name in ``[section] key`` is a dialog state."""
    bad = [state for state in states if state not in STATE_NAMES]
    if bad:
        raise ConfigError(f"[{section}] {key}: {bad[0]!r} is not a dialog state; states are {', '.join(STATE_NAMES)}")


def _check_low_rate(section: str, rate_hz: float, cfg: Config, what: str, key: str = "low_rate_hz") -> None:
    """Inputs go stale (and the dialog pauses) after ``[slam] stale_after_s`` without one: two frames at
    ``[section] key`` must fit in it."""
    if 2.0 / rate_hz > cfg.slam.stale_after_s:
        raise ConfigError(f"[{section}] {key}: {rate_hz:g} Hz is too low; {what} go stale after "
                          f"[slam] stale_after_s = {cfg.slam.stale_after_s:g} s, so at least "
                          f"{2.0 / cfg.slam.stale_after_s:g} Hz is needed")


def _check_hands(cfg: Config) -> None:
    h = cfg.hands
    _check_states("hands", "full_rate_states", h.full_rate_states)
    _check_states("hands", "watch_rate_hz", tuple(h.watch_rate_hz))
    for state, rate in h.watch_rate_hz.items():
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not 0 < rate <= 120:
            raise ConfigError(f"[hands] watch_rate_hz: {state} must be a rate > 0 and <= 120 Hz, got {rate!r}")
    if h.gate:
        _check_low_rate("hands", h.low_rate_hz, cfg, "hands")
        for state, rate in h.watch_rate_hz.items():
            _check_low_rate("hands", float(rate), cfg, "hands", f"watch_rate_hz.{state}")


def _check_record(cfg: Config) -> None:
    r = cfg.record
    _check_states("record", "full_rate_states", r.full_rate_states)
    _check_low_rate("record", r.low_rate_hz, cfg, "the replayed camera's frames would")


SERVER_NAME = re.compile(r"^(?=.{1,253}$)[A-Za-z0-9]([A-Za-z0-9-]{0,61}[A-Za-z0-9])?(\.[A-Za-z0-9]([A-Za-z0-9-]{0,61}"
                         r"[A-Za-z0-9])?)*\.?$")


def _check_screen(s: ScreenConfig) -> None:
    """The screen's access rules (docs/screen.md): loopback unless opted in, and then HTTPS + a token."""
    if (s.tls_cert is None) != (s.tls_key is None):
        missing = "tls_key" if s.tls_key is None else "tls_cert"
        raise ConfigError(f"[screen] {missing}: HTTPS needs both tls_cert and tls_key")
    for key in ("tls_cert", "tls_key"):
        value = getattr(s, key)
        if value is not None and not pathlib.Path(value).expanduser().is_file():
            raise ConfigError(f"[screen] {key}: {value!r} does not exist")
    if s.token is not None and len(s.token) < 12:
        raise ConfigError("[screen] token: must be at least 12 characters")
    if s.remote_access and s.token is None:
        raise ConfigError("[screen] token: remote_access needs a token, wherever the screen listens (a reverse "
                          "proxy or an SSH tunnel reaches a loopback screen from beyond this machine)")
    if s.server_names and not s.remote_access:
        raise ConfigError("[screen] server_names: names beyond this machine need remote_access = true")
    for name in s.server_names:
        if not SERVER_NAME.match(name):
            raise ConfigError(f"[screen] server_names: {name[:80]!r} is not a host name (letters, digits, '-' and '.')")
    host = f"[{s.host}]" if ":" in s.host and not s.host.startswith("[") else s.host
    if not is_loopback(f"tcp/{host}:1"):
        if not s.remote_access:
            raise ConfigError(f"[screen] host: {s.host!r} is not a loopback address; serving the screen beyond "
                              "this machine needs remote_access = true (see docs/screen.md)")
        if s.tls_cert is None:
            raise ConfigError("[screen] tls_cert: serving the screen beyond this machine needs HTTPS "
                              "(tls_cert and tls_key)")
        if s.token is None:
            raise ConfigError("[screen] token: serving the screen beyond this machine needs a token")


def load_config(path: str | pathlib.Path | None = None) -> Config:
    """Reads and validates a TOML config file; ``None`` gives all defaults."""
    if path is None:
        return parse_config({}, None)
    p = pathlib.Path(path).expanduser()
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"cannot read config file {p}: {exc.strerror or exc}") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p} is not valid TOML: {exc}") from None
    try:
        return parse_config(raw, str(p))
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None


def _loopback_host(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
