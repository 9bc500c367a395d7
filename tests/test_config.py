"""Config loading: defaults, the packaged file, and errors that name the bad key."""
from __future__ import annotations

import dataclasses
import json

import pytest

from labelbot.dialogs.config import DialogConfig
from labelbot.service.config.loader import DEFAULT_CONFIG_FILE, ConfigError, load_config, parse_config
from labelbot.service.config.sections import Config


def write(tmp_path, text: str):
    p = tmp_path / "labelbot.toml"
    p.write_text(text, encoding="utf-8")
    return p


def test_packaged_default_file_equals_built_in_defaults():
    from_file = load_config(DEFAULT_CONFIG_FILE)
    assert dataclasses.replace(from_file, source=None) == load_config(None)
    assert from_file.zenoh.listen_endpoints == ("tcp/127.0.0.1:7447",)
    assert str(from_file.dataset.root_path).endswith("labelbot-data") and "~" not in str(from_file.dataset.root_path)


def test_values_and_overrides(tmp_path):
    cfg = load_config(write(tmp_path, """
[robot]
name = "turtle"
[zenoh]
port = 7500
connect = ["tcp/127.0.0.1:7600"]
[keys]
slam_pose = "rtabmap/localization_pose"
[camera]
driver = "replay"
[camera.options]
path = "rec"
loop = true
[speech]
driver = "typed"
[slam]
msgtype = "geometry_msgs/msg/PoseWithCovarianceStamped"
[base]
settle_s = 1
[dialog]
hold_s = 0.8
[geometry]
method = "paper"
"""))
    assert isinstance(cfg, Config) and cfg.robot.name == "turtle"
    assert cfg.zenoh.listen_endpoints == ("tcp/127.0.0.1:7500",) and cfg.zenoh.connect == ("tcp/127.0.0.1:7600",)
    assert cfg.camera.options == {"path": "rec", "loop": True}
    assert cfg.base.settle_s == 1.0 and isinstance(cfg.base.settle_s, float)
    assert cfg.dialog.hold_s == 0.8 and cfg.dialog.min_score == DialogConfig().min_score
    keys = cfg.key_map()
    assert keys.key("slam_pose") == "rtabmap/localization_pose"
    assert keys.key("camera_color") == "labelbot/turtle/camera/color/image_raw"
    assert keys.alive("camera") == "labelbot/turtle/alive/camera"
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.robot.name = "x"


@pytest.mark.parametrize("text, message", [
    ('[camera]\ndriver = "kinnect"', "[camera] driver: 'kinnect' is not one of k4a, k4a_playback, replay, zenoh, sim"),
    ('[camera]\ndrivr = "k4a"', "[camera] drivr: unknown key"),
    ('[cameras]\ndriver = "k4a"', "[cameras]: unknown section"),
    ('[base]\nsettle_s = -0.5', "[base] settle_s: must be 0..30, got -0.5"),
    ('[base]\nsettle_s = "long"', "[base] settle_s: must be a number"),
    ('[sync]\nmax_skew_s = 0', "[sync] max_skew_s: must be > 0 and <= 1, got 0"),
    ('[geometry]\nmin_inliers = 2.5', "[geometry] min_inliers: must be a whole number"),
    ('[geometry]\nmargin_m = [0.1, -1, 0]', "[geometry] margin_m: must be 3 numbers, each 0..1"),
    ('[scan]\nstops = [[1, 2]]', "[scan] stops: must be a list of at most 64 [x_m, y_m, yaw_deg]"),
    ('[scan]\nplan = "spiral"', "[scan] plan: 'spiral' is not one of coverage, circle, list, around, stops"),
    ('[camera]\nT_camerabase_camera = [[1, 0, 0, 0]]', "[camera] T_camerabase_camera: must be a 4x4 rigid transform"),
    ('[hands]\nmirrored = "yes"', "[hands] mirrored: must be true or false"),
    ('[zenoh]\nlisten = "tcp/127.0.0.1:1"', "[zenoh] listen: must be a list of strings"),
    ('[zenoh]\nport = 70000', "[zenoh] port: must be 1..65535, got 70000"),
    ('[zenoh]\nlisten = ["tcp/0.0.0.0:7447"]', "needs remote_access = true"),
    ('[keys]\nslam = "x"', "[keys] slam: unknown role"),
    ('[keys]\nslam_pose = "a/*/b"', "[keys] slam_pose:"),
    ('[robot]\nname = "a/b"', "[robot] name:"),
    ('[speech]\ndriver = "whisper"', "[speech] driver: 'whisper' is not one of pocketsphinx, azure, typed, zenoh"),
    ("[robot\nname=1", "is not valid TOML"),
    # what run refused and --check-config let through (issue 27, item 8): one validation for both
    ('[dialog]\nfoo = 1', "[dialog] foo: unknown key"),
    ('[dialog]\nhold_s = -5', "[dialog] hold_s: must be > 0 and <= 10, got -5"),
    ('[dialog]\nstops = "many"', "[dialog] stops: must be an integer, got 'many'"),
    ('[dialog]\nmin_samples = 30', "[dialog] dialog config 'min_samples' (30) must not exceed 'sample_count' (20)"),
    ('[camera]\nT_camerabase_camera = [[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1]]',
     "[camera] T_camerabase_camera: must be a 4x4 rigid transform"),
    ('[scan]\ncount = 1000000000000', "[scan] count: must be 0..64, got 1000000000000"),
    ('[scan]\nradius_m = 1e300', "[scan] radius_m: must be > 0 and <= 10"),
    ('[ros2]\nnode_name = "a\\u001bb"', "[ros2] node_name: must be printable text"),
])
def test_errors_name_the_key(tmp_path, text, message):
    with pytest.raises(ConfigError) as err:
        load_config(write(tmp_path, text))
    assert message in str(err.value)
    assert str(tmp_path) in str(err.value)  # the file is named too


def secure_file(tmp_path, *, mtls=True, listen=True, connect=True, acl=True, default="deny"):
    """A zenoh JSON5 file for remote access; the keyword arguments leave parts out."""
    for name in ("ca.pem", "robot-cert.pem", "robot-key.pem", "laptop-cert.pem", "laptop-key.pem"):
        (tmp_path / name).write_text("not read by the config check\n")
    tls = {"root_ca_certificate": str(tmp_path / "ca.pem"), "enable_mtls": mtls}
    if listen:
        tls.update(listen_certificate=str(tmp_path / "robot-cert.pem"), listen_private_key=str(tmp_path / "robot-key.pem"))
    if connect:
        tls.update(connect_certificate=str(tmp_path / "laptop-cert.pem"),
                   connect_private_key=str(tmp_path / "laptop-key.pem"))
    body = {"transport": {"link": {"tls": tls}}}
    if acl:
        body["access_control"] = {"enabled": True, "default_permission": default, "rules": [], "subjects": [],
                                  "policies": []}
    path = tmp_path / "zenoh-tls.json5"
    path.write_text(json.dumps(body))
    return str(path)


def test_remote_access_is_an_explicit_choice(tmp_path):
    z = {"listen": ["tls/0.0.0.0:7447"], "remote_access": True, "config_file": secure_file(tmp_path)}
    cfg = parse_config({"zenoh": z})
    assert cfg.zenoh.listen_endpoints == ("tls/0.0.0.0:7447",)
    cfg = parse_config({"zenoh": {**z, "listen": [], "connect": ["quic/[2001:db8::1]:7447"]}})
    assert cfg.zenoh.connect == ("quic/[2001:db8::1]:7447",)
    with pytest.raises(ConfigError, match="config_file"):
        parse_config({"zenoh": {"config_file": str(tmp_path / "missing.json5")}})


def test_the_default_stays_loopback_tcp_without_a_file():
    cfg = parse_config({})
    assert cfg.zenoh.listen_endpoints == ("tcp/127.0.0.1:7447",) and cfg.zenoh.config_file is None
    parse_config({"zenoh": {"listen": ["tcp/[::1]:7447", "tcp/localhost:0"], "connect": ["tcp/127.0.0.1:7448"]}})


@pytest.mark.parametrize("zenoh, message", [
    # the old prefix test let these through
    ({"listen": ["tcp/127.attacker.example:7462"]}, "[zenoh] listen: 'tcp/127.attacker.example:7462' is not a loopback"),
    ({"listen": ["tcp/127.0.0.1:7447#iface=eth0"]}, "[zenoh] listen: 'tcp/127.0.0.1:7447#iface=eth0' is not a loopback"),
    # connect endpoints were never checked
    ({"connect": ["tcp/192.168.1.20:7447"]}, "[zenoh] connect: 'tcp/192.168.1.20:7447' is not a loopback"),
    ({"connect": ["tcp/127.attacker.example:7462"]}, "[zenoh] connect: 'tcp/127.attacker.example:7462' is not"),
    # malformed endpoints name the key and the value
    ({"listen": ["127.0.0.1:7447"]}, "[zenoh] listen: '127.0.0.1:7447': must start with <protocol>/"),
    ({"connect": ["tcp/127.0.0.1"]}, "[zenoh] connect: 'tcp/127.0.0.1'"),
    ({"connect": ["tcp/127.0.0.1:99999"]}, "[zenoh] connect: 'tcp/127.0.0.1:99999'"),
    ({"connect": ["tcp/127.0.0.1:0"]}, "[zenoh] connect: 'tcp/127.0.0.1:0': port 0 cannot be connected to"),
    # remote_access alone is not enough
    ({"listen": ["tcp/0.0.0.0:7447"], "remote_access": True}, "[zenoh] listen: 'tcp/0.0.0.0:7447' is not loopback and not TLS"),
    ({"connect": ["tcp/robot.local:7447"], "remote_access": True},
     "[zenoh] connect: 'tcp/robot.local:7447' is not loopback and not TLS"),
    ({"listen": ["tls/0.0.0.0:7447"], "remote_access": True}, "[zenoh] config_file: missing; listen 'tls/0.0.0.0:7447'"),
    ({"connect": ["tls/robot.local:7447"], "remote_access": True}, "[zenoh] config_file: missing; connect"),
])
def test_remote_access_holes_are_closed(zenoh, message):
    with pytest.raises(ConfigError) as err:
        parse_config({"zenoh": zenoh})
    assert message in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("key, endpoint, parts, message", [
    ("listen", "tls/0.0.0.0:7447", {"mtls": False}, "does not enable mutual TLS"),
    ("listen", "tls/0.0.0.0:7447", {"listen": False}, "has no transport/link/tls/listen_certificate"),
    ("connect", "tls/robot.local:7447", {"connect": False}, "has no transport/link/tls/connect_certificate"),
    ("listen", "quic/0.0.0.0:7447", {"acl": False}, "does not enable access control"),
    ("connect", "tls/robot.local:7447", {"acl": False}, "does not enable access control"),
    ("listen", "tls/0.0.0.0:7447", {"default": "allow"}, 'default_permission must be "deny"'),
])
def test_remote_access_needs_mutual_tls_and_access_control(tmp_path, key, endpoint, parts, message):
    z = {key: [endpoint], "remote_access": True, "config_file": secure_file(tmp_path, **parts)}
    with pytest.raises(ConfigError) as err:
        parse_config({"zenoh": z})
    text = str(err.value)
    assert text.startswith("[zenoh] config_file:") and message in text and f"[zenoh] {key} has {endpoint!r}" in text


def test_the_zenoh_file_is_read_by_zenoh(tmp_path):
    bad = tmp_path / "bad.json5"
    bad.write_text("{ transport: { linkk: {} } }")
    with pytest.raises(ConfigError, match=r"\[zenoh\] config_file: .* is not a usable zenoh configuration: .*linkk"):
        parse_config({"zenoh": {"config_file": str(bad)}})
    path = secure_file(tmp_path)
    (tmp_path / "ca.pem").unlink()
    with pytest.raises(ConfigError, match="root_ca_certificate .*ca.pem' does not exist"):
        parse_config({"zenoh": {"listen": ["tls/0.0.0.0:7447"], "remote_access": True, "config_file": path}})


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read config file"):
        load_config(tmp_path / "nope.toml")


# --- driver options and what a driver needs (labelbot.service.adapters.driver_factory) ------------------

@pytest.mark.parametrize("options, message", [
    ({"path": "rec"}, "[camera.options] path: unknown option of driver 'replay'; its options are folder, rate_hz"),
    ({"rate_hz": 10.0}, "[camera.options] folder: driver 'replay' needs this option"),
    ({"folder": "rec", "rate_hz": "fast"}, "[camera.options] rate_hz: must be a number, got 'fast'"),
    ({"folder": "rec", "loop": 1}, "[camera.options] loop: must be true or false, got 1"),
    ({"folder": "rec", "rate_hz": -1.0}, "[camera.options] of driver 'replay': rate_hz must be positive"),
])
def test_camera_options_are_checked_naming_the_key(options, message):
    from labelbot.service.adapters.driver_factory import build_driver
    cfg = parse_config({"camera": {"driver": "replay", "options": options}})
    with pytest.raises(ConfigError) as err:
        build_driver("camera", cfg)
    assert message in str(err.value)


def test_replay_options_from_the_documented_keys(data_dir):
    from labelbot.service.adapters.driver_factory import build_driver, check_config
    cfg = parse_config({"camera": {"driver": "replay", "options": {
        "folder": str(data_dir / "rgbd_slambook2"), "rate_hz": 10.0, "loop": True, "restamp": True}},
        "speech": {"driver": "typed"}})
    check_config(cfg)
    cam = build_driver("camera", cfg)
    assert cam.restamp and cam.loop and cam.rate_hz == 10.0


def test_default_camera_needs_no_extra_and_k4a_says_what_it_needs():
    import importlib.util

    from labelbot.service.adapters.driver_factory import check_config
    assert load_config(None).camera.driver == "zenoh"
    check_config(parse_config({"speech": {"driver": "typed"}}))
    if importlib.util.find_spec("pyk4a") is None:
        with pytest.raises(ConfigError, match=r"\[camera\] driver: the Azure Kinect driver needs the kinect extra"):
            check_config(parse_config({"camera": {"driver": "k4a"}, "speech": {"driver": "typed"}}))


def test_shipped_example_configs_are_valid():
    root = DEFAULT_CONFIG_FILE.parents[2]
    examples = sorted((root / "deploy" / "examples").glob("*.toml"))
    assert {p.name for p in examples} >= {"replay.toml", "kinect-rtabmap.toml"}
    for p in examples:
        load_config(p)
    kinect = load_config(root / "deploy" / "examples" / "kinect-rtabmap.toml")
    assert kinect.camera.driver == "k4a" and kinect.key_map().key("slam_pose") == "rtabmap/localization_pose"
