"""Hostile trajectories and an unlucky relabel (issue 27, item 7, the relabel half).

Before: stamps of 1e300 s gave an OverflowError traceback; a 1 M-line TUM file peaked at ~750 MB; a
relabel stopped by a full disk left files rewritten and did not say that ``--undo`` restores them;
kill -9 mid-relabel left ``revisions/.tmp-*`` and ``views/N/.tmp-labels.json.*`` that ``labelbot
repair`` did not remove; ten alternating corrected trajectories made ten full revisions (14.8 MB
beside a 14.3 MB session). Now: one line and exit 2 for a stamp out of range, the file streamed
and bounded, the full disk's line names ``--undo``, repair removes every leftover, and revisions keep
each distinct previous file once (content-addressed), with undo still byte-exact."""
from __future__ import annotations

import errno
import hashlib
import os
import pathlib
import random
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import scene_util as su

from labelbot.service.dataset.session import SessionWriter
from labelbot.service.dataset.trajectory import Trajectory, TrajectoryError, format_tum, read_tum
from labelbot.wire.spatial import R_CAMERABASE_OPTICAL, invert_T, make_T, rot_z

INTR = su.intrinsics(320, 240, 260.0)
T_CB_C = make_T(R_CAMERABASE_OPTICAL, [0.0, 0.0, 0.0])
STAMPS = [1_000_000_000, 2_000_000_000, 3_000_000_000, 4_000_000_000]
LABELBOT = pathlib.Path(sys.executable).parent / "labelbot"


def _poses() -> list[np.ndarray]:
    return [su.camera_pose(0.5, 0.2, 1.0, 0.0, 0.4), su.camera_pose(0.6, 0.6, 1.0, -0.3, 0.35),
            su.camera_pose(0.7, -0.3, 1.0, 0.3, 0.35), su.camera_pose(0.4, 0.0, 1.1, 0.05, 0.4)]


@pytest.fixture()
def session(tmp_path) -> pathlib.Path:
    poses = _poses()
    obj = su.box_on_floor("Red Cup", [0.3, 0.2, 0.25], 2.0, 0.2, 0.3, T_world_camera_at_label=poses[0])
    import dataclasses
    obj = dataclasses.replace(obj, details={"stamp_ns_at_label": STAMPS[0]})
    with SessionWriter(tmp_path / "data", INTR, [obj], session_id="s") as w:
        for k in (1, 2, 3):
            w.write_view(su.render([obj], poses[k], INTR, stamp_ns=STAMPS[k]), poses[k])
    return tmp_path / "data" / "s"


def _tum(path: pathlib.Path, shift_m: float) -> pathlib.Path:
    moved = [make_T(rot_z(0.0), [shift_m, 0.0, 0.0]) @ T @ invert_T(T_CB_C) for T in _poses()]
    path.write_text(format_tum(Trajectory.from_poses(STAMPS, moved)))
    return path


def _labelbot(*args, timeout=180):
    return subprocess.run([str(LABELBOT), *map(str, args)], capture_output=True, text=True, timeout=timeout)


def _files(folder: pathlib.Path) -> dict[str, str]:
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and "revisions" not in p.relative_to(folder).parts
            and p.name != ".lock"}


def _size(folder: pathlib.Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


# --- hostile trajectories ---------------------------------------------------------------------------

@pytest.mark.parametrize("line", ["1e300 0 0 0 0 0 0 1", "-5 0 0 0 0 0 0 1", "9.3e9 0 0 0 0 0 0 1",
                                  "1e18 0 0 0 0 0 0 1", "1 1e300 0 0 0 0 0 1", "1 0 0 0 1e200 0 0 1"])
def test_absurd_stamps_and_values_are_one_line(session, tmp_path, line):
    traj = tmp_path / "bad.tum"
    traj.write_text("1.5 0 0 0 0 0 0 1\n" + line + "\n")
    r = _labelbot("relabel", session, "--trajectory", traj)
    assert r.returncode == 2 and "Traceback" not in r.stderr and f"{traj}:2" in r.stderr, r.stderr[-1500:]
    assert len(r.stderr.strip().splitlines()) == 1


def test_a_million_line_trajectory_is_streamed(tmp_path):
    """1 000 000 poses: read in bounded memory (a child process measures its own peak)."""
    path = tmp_path / "long.tum"
    with open(path, "w") as f:
        for k in range(1_000_000):
            f.write(f"{k * 0.01:.6f} {k * 1e-4:.6f} 0.5 0.25 0 0 0.0998334 0.9950042\n")
    code = ("import resource, sys\n"
            "from labelbot.service.dataset.trajectory import read_tum\n"
            "n = len(read_tum(sys.argv[1])) if sys.argv[2] == 'read' else 0\n"
            "print(n, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024)\n")
    base = subprocess.run([sys.executable, "-c", code, str(path), "no"], capture_output=True, text=True, timeout=300)
    r = subprocess.run([sys.executable, "-c", code, str(path), "read"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and base.returncode == 0, (r.stderr[-1500:], base.stderr[-500:])
    n, peak_mb = map(int, r.stdout.split())
    base_mb = int(base.stdout.split()[1])
    print(f"1 M poses: peak RSS {peak_mb} MB, {base_mb} MB before reading (was ~750 MB)")
    assert n == 1_000_000 and peak_mb - base_mb < 250, (peak_mb, base_mb)


def test_a_trajectory_beyond_the_bound_is_refused(tmp_path, monkeypatch):
    import labelbot.service.dataset.trajectory as tr
    assert tr.MAX_POSES >= 1_000_000
    monkeypatch.setattr(tr, "MAX_POSES", 100)
    path = tmp_path / "t.tum"
    path.write_text("".join(f"{k}.0 0 0 0 0 0 0 1\n" for k in range(101)))
    with pytest.raises(TrajectoryError, match="more than 100 poses"):
        read_tum(path)
    path.write_text("1.0 " + "0 " * 100_000 + "\n")
    with pytest.raises(TrajectoryError, match=":1: .*longer than"):
        read_tum(path)


# --- a full disk, a kill -9 ---------------------------------------------------------------------------

def test_a_full_disk_mid_relabel_says_undo_restores(session, tmp_path, monkeypatch, capsys):
    import argparse

    from labelbot.service.commands import relabel as relabel_cmd
    from labelbot.service.dataset import revisions
    before = _files(session)
    calls = {"n": 0}
    real = revisions.atomic_write_bytes

    def filling(path, data):
        if "revisions" not in pathlib.Path(path).parts:
            calls["n"] += 1
            if calls["n"] == 4:           # three label files rewritten, then the disk is full
                raise OSError(errno.ENOSPC, "No space left on device")
        real(path, data)
    monkeypatch.setattr(revisions, "atomic_write_bytes", filling)
    parser = argparse.ArgumentParser()
    relabel_cmd.add_arguments(parser)
    code = relabel_cmd.run(parser.parse_args([str(session), "--trajectory", str(_tum(tmp_path / "a.tum", 0.05))]))
    err = capsys.readouterr().err
    assert code == 1, err
    line = err.strip().splitlines()[-1]
    assert "No space left on device" in line and "3 of" in line and f"labelbot relabel {session} --undo" in line
    monkeypatch.setattr(revisions, "atomic_write_bytes", real)
    r = _labelbot("relabel", session, "--undo")
    assert r.returncode == 0, r.stderr
    assert _files(session) == before                    # every file as it was


CHILD = """
import sys, time
from labelbot.service.dataset import atomic, revisions
slow = atomic.atomic_write_bytes
def crawling(path, data):       # a slow disk: the kill lands in the middle
    time.sleep(0.02)
    slow(path, data)
revisions.atomic_write_bytes = crawling
from labelbot.service.cli import main
print("go", flush=True)
sys.exit(main(["relabel", sys.argv[1], "--trajectory", sys.argv[2]]))
"""


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_kill_9_mid_relabel_then_repair_leaves_nothing_and_undo_restores(session, tmp_path, seed):
    before = _files(session)
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    child = subprocess.Popen([sys.executable, str(script), str(session), str(_tum(tmp_path / "a.tum", 0.05))],
                             stdout=subprocess.PIPE, text=True)
    assert child.stdout.readline().strip() == "go"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (session / "revisions").exists():
        time.sleep(0.005)
    time.sleep(random.Random(seed).uniform(0.0, 0.3))
    os.kill(child.pid, signal.SIGKILL)
    child.wait()
    child.stdout.close()
    r = _labelbot("repair", session)
    assert r.returncode == 0, r.stderr
    leftovers = [p.relative_to(session).as_posix() for p in session.rglob("*") if p.name.startswith(".tmp")]
    assert leftovers == [], leftovers
    if any((session / "revisions").glob("[0-9]*")):
        assert _labelbot("relabel", session, "--undo").returncode == 0
    assert _files(session) == before


# --- revisions keep what changed ----------------------------------------------------------------------

def test_alternating_trajectories_store_each_previous_file_once_and_undo_is_exact(session, tmp_path):
    a, b = _tum(tmp_path / "a.tum", 0.04), _tum(tmp_path / "b.tum", -0.04)
    states = [_files(session)]
    session_size = _size(session)
    for k in range(10):
        r = _labelbot("relabel", session, "--trajectory", a if k % 2 == 0 else b)
        assert r.returncode == 0, r.stderr
        states.append(_files(session))
    kept = _size(session / "revisions")
    print(f"10 alternating relabels: revisions {kept / 1e6:.2f} MB beside a {session_size / 1e6:.2f} MB session")
    assert kept < 0.5 * session_size, (kept, session_size)     # was: ten full copies, more than the session
    for k in range(10, 0, -1):                                   # undo walks back, byte for byte
        r = _labelbot("relabel", session, "--undo")
        assert r.returncode == 0, r.stderr
        assert _files(session) == states[k - 1], k
    assert not [p for p in (session / "revisions").rglob("*") if p.is_file()]     # no blob left behind
