"""The command line: --version, every --help with its defaults and an example, no BrokenPipe traceback."""
from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys

import pytest

from labelbot.service.cli import COMMANDS

CLI = [sys.executable, "-m", "labelbot.service.cli"]


def test_version_says_the_commit_of_the_checkout(tmp_path):
    from importlib.metadata import version

    from labelbot.service import cli
    r = subprocess.run([*CLI, "--version"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.startswith(f"labelbot {version('labelbot')}")
    repo = pathlib.Path(cli.__file__).resolve().parents[1]
    if (repo / ".git").exists():           # installed from this checkout (setup.sh: editable)
        head = subprocess.run(["git", "-C", str(repo), "rev-parse", "--short=10", "HEAD"], capture_output=True,
                              text=True, timeout=30).stdout.strip()
        assert f"(commit {head}" in r.stdout
    # a plain install built from a checkout: the commit setup.sh wrote next to the package
    (tmp_path / "commit.txt").write_text("0123456789\n")
    assert cli._commit(tmp_path) == "0123456789"
    assert cli._commit(tmp_path / "nowhere") is None


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_help_has_an_example_and_defaults(command):
    r = subprocess.run([*CLI, command, "--help"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert "example" in r.stdout and f"labelbot {command}" in r.stdout.split("example", 1)[1]
    if command in ("run", "ctl", "demo", "fit", "export"):
        assert "(default" in r.stdout


def test_fit_help_describes_points_json():
    r = subprocess.run([*CLI, "fit", "--help"], capture_output=True, text=True, timeout=60)
    assert "POINTS.json maps each of P0, P1, P2, P3, Aux1, Aux2" in r.stdout and '"Aux2": [' in r.stdout


POINTS = {"P0": [-0.2, 0.3, 1.5], "P1": [-0.2, 0.1, 1.5], "P2": [0.2, 0.1, 1.5], "P3": [0.2, 0.1, 1.8],
          "Aux1": [-0.1, 0.1, 1.5], "Aux2": [0.1, 0.1, 1.5]}


def test_a_closed_pipe_is_no_traceback(tmp_path):
    """`labelbot fit --json | head -c 1`: the reader leaves before labelbot writes."""
    path = tmp_path / "points.json"
    path.write_text(json.dumps(POINTS))
    read_fd, write_fd = os.pipe()
    os.close(read_fd)  # nobody reads: the first write gets EPIPE
    proc = subprocess.run([*CLI, "fit", str(path), "--json"], stdout=write_fd, stderr=subprocess.PIPE,
                          text=True, timeout=120)
    os.close(write_fd)
    assert "Traceback" not in proc.stderr and "BrokenPipeError" not in proc.stderr, proc.stderr
    assert proc.returncode == 141
