"""deploy/install-service.sh staged below a temporary root (no user, no systemctl), and the unit it
installs checked with systemd-analyze (verify, security) where the machine has it."""
from __future__ import annotations

import os
import pathlib
import re
import shutil
import subprocess
import sys

import pytest

from labelbot.wire.instances import SYSTEM_RUNTIME_DIR

REPO = pathlib.Path(__file__).resolve().parents[1]
INSTALL = REPO / "deploy" / "install-service.sh"
BIN = pathlib.Path(sys.executable).with_name("labelbot")
ANALYZE = shutil.which("systemd-analyze")


def stage(tmp_path, *args):
    root = tmp_path / "root"
    venv_bin = root / "opt" / "labelbot" / "venv" / "bin"
    venv_bin.mkdir(parents=True, exist_ok=True)
    if not (venv_bin / "labelbot").exists():
        (venv_bin / "labelbot").symlink_to(BIN)  # stands in for the venv the installer builds
    r = subprocess.run(["bash", str(INSTALL), "--root", str(root), "--no-venv", *args], capture_output=True,
                       text=True, timeout=120, env=dict(os.environ, XDG_RUNTIME_DIR=str(tmp_path)))
    return root, r


def test_staged_install_copies_no_checkout_and_starts_only_a_valid_config(tmp_path):
    root, r = stage(tmp_path, "--config", str(REPO / "deploy" / "examples" / "replay.toml"))
    assert r.returncode == 0, r.stderr
    assert "config OK" in r.stdout and "not starting anything" in r.stdout
    prefix = root / "opt" / "labelbot"
    assert sorted(p.name for p in prefix.iterdir()) == ["README.md", "venv"]  # no .git, no .venv, no sources
    assert (root / "etc" / "labelbot" / "labelbot.toml").read_text() == (REPO / "deploy/examples/replay.toml").read_text()
    unit = (root / "etc" / "systemd" / "system" / "labelbot.service").read_text()
    assert "ExecStart=/opt/labelbot/venv/bin/labelbot run --config /etc/labelbot/labelbot.toml" in unit
    assert "--check-config" in unit and "RestartPreventExitStatus=2" in unit

    bad = tmp_path / "bad.toml"
    bad.write_text('[camera]\ndriver = "replay"\n[camera.options]\npath = "rec"\n')
    root, r = stage(tmp_path, "--config", str(bad))
    assert r.returncode == 3
    assert "[camera.options] path: unknown option" in r.stderr and "not starting labelbot" in r.stderr
    assert (root / "etc" / "labelbot" / "labelbot.toml.bak").is_file()  # the previous config is kept


def test_default_config_install_points_datasets_at_var_lib(tmp_path):
    root, r = stage(tmp_path)
    toml = (root / "etc" / "labelbot" / "labelbot.toml").read_text()
    assert 'root = "/var/lib/labelbot/datasets"' in toml
    # the default config needs a microphone (PortAudio); without it the installer refuses to start
    assert r.returncode in (0, 3), r.stderr
    if r.returncode == 3:
        assert "PortAudio" in r.stderr


def test_runtime_directory_of_the_unit_is_where_ctl_looks():
    unit = (REPO / "deploy" / "labelbot.service").read_text()
    (runtime,) = re.findall(r"^RuntimeDirectory=(\S+)$", unit, re.M)
    assert SYSTEM_RUNTIME_DIR == pathlib.Path("/run") / runtime


@pytest.mark.skipif(ANALYZE is None, reason="systemd-analyze is not installed on this machine")
def test_installed_unit_verifies_and_is_hardened(tmp_path):
    root, r = stage(tmp_path, "--config", str(REPO / "deploy" / "examples" / "replay.toml"))
    assert r.returncode == 0, r.stderr
    unit = root / "etc" / "systemd" / "system" / "labelbot.service"
    # verify resolves ExecStart= on this machine's root: point the copy at the staged venv
    check = tmp_path / "labelbot.service"
    check.write_text(unit.read_text().replace("/opt/labelbot", str(root / "opt" / "labelbot")))
    v = subprocess.run([ANALYZE, "verify", "--man=no", str(check)], capture_output=True, text=True, timeout=60)
    problems = [ln for ln in (v.stdout + v.stderr).splitlines()
                if "labelbot.service" in ln and "Failed to resolve group" not in ln
                and "Failed to resolve user" not in ln]
    assert not problems, v.stdout + v.stderr
    s = subprocess.run([ANALYZE, "security", "--offline=true", f"--root={root}", "--threshold=40",
                        "/etc/systemd/system/labelbot.service"], capture_output=True, text=True, timeout=60)
    score = re.search(r"Overall exposure level for labelbot.service: ([\d.]+)", s.stdout)
    assert score, s.stdout + s.stderr
    assert float(score.group(1)) <= 4.0, s.stdout
    assert s.returncode == 0


@pytest.mark.slow
def test_a_wheel_of_the_checkout_builds_without_warnings_and_holds_its_data(tmp_path):
    """deploy/setup.sh printed ~95 lines of setuptools' "Package would be ignored": folders of data
    only (the screen's page, the scenes) were importable folders left out of pyproject's packages."""
    import zipfile
    src = tmp_path / "src"             # a copy: the build leaves its build/ folder there, not in the checkout
    shutil.copytree(REPO, src, ignore=shutil.ignore_patterns(".git", ".venv", "build", "*.egg-info", "__pycache__",
                                                             "demo-out", "data", "figures"))
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--disable-pip-version-check", "-q",
                        "-w", str(tmp_path), str(src)], capture_output=True, text=True, timeout=600,
                       env=dict(os.environ, PIP_NO_INPUT="1"))
    assert r.returncode == 0, r.stderr
    assert "would be ignored" not in r.stdout + r.stderr and "Warning" not in r.stdout + r.stderr, r.stderr
    (wheel,) = tmp_path.glob("labelbot-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for data in ("labelbot/service/screen/static/index.html", "labelbot/service/screen/static/screen.js",
                 "labelbot/drivers/sim/scenes/paper_workspace.toml", "labelbot/service/config/default_config.toml"):
        assert data in names, data
