"""A full disk, for real: a 40 MB tmpfs when this test may mount one (root), else a session writer
whose disk 'fills up' (ENOSPC). Full at the start: one line naming the full disk, exit 1, no
session folder and no report. Full mid-run: the scan goes on, the failed saves are counted, the
dialog says 'Done, but 2 of 3 views were lost', the demo's last line says 'lost 2 of 3 views',
exit 3; no temporary view folder is left behind. (Before: 'Done: the object is labeled', exit 0;
full at the start: 'the dialog state scan was not published'.) LABELBOT_TEST_NO_MOUNT=1 tries the
size-limited writer where mounting would work."""
from __future__ import annotations

import argparse
import errno
import os
import pathlib
import subprocess
import sys

import pytest

from labelbot.service.commands import demo as demo_cmd
from labelbot.service.dataset import session as session_mod
from labelbot.service.demo import run as run_mod

LABELBOT = pathlib.Path(sys.executable).parent / "labelbot"
TINY = pathlib.Path(run_mod.__file__).resolve().parents[2] / "drivers" / "sim" / "scenes" / "tiny.toml"


def _scene(tmp_path: pathlib.Path) -> pathlib.Path:
    path = tmp_path / "tiny_half.toml"
    path.write_text(TINY.read_text() + "resolution_scale = 0.5\n")   # the file ends in [camera]
    return path


class Disk:
    """A small disk to fill: a tmpfs (real) or, without mount rights, a flag the writer obeys."""

    def __init__(self, path: pathlib.Path, real: bool) -> None:
        self.path, self.real, self.full = path, real, False
        self._filler = path / "filler.bin"

    def fill(self) -> None:
        self.full = True
        if self.real:
            fd = os.open(self._filler, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
            try:
                for chunk in (1 << 20, 4096, 1):
                    try:
                        while os.write(fd, b"\0" * chunk):
                            pass
                    except OSError as exc:
                        assert exc.errno == errno.ENOSPC
            finally:
                os.close(fd)

    def free(self) -> None:
        self.full = False
        if self.real:
            self._filler.unlink(missing_ok=True)


@pytest.fixture
def disk(tmp_path, monkeypatch):
    path = tmp_path / "disk"
    path.mkdir()
    real = False
    if os.geteuid() == 0 and not os.environ.get("LABELBOT_TEST_NO_MOUNT"):
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=40m", "tmpfs", str(path)], capture_output=True)
        real = r.returncode == 0
    d = Disk(path, real)
    if not real:   # the size-limited writer: a full disk refuses every view and every session
        write_view, init = session_mod.SessionWriter.write_view, session_mod.SessionWriter.__init__

        def limited_write(self, *a, **kw):
            if d.full:
                raise session_mod.DatasetError(f"could not save view in {self.path}: No space left on device")
            return write_view(self, *a, **kw)

        def limited_init(self, root, *a, **kw):
            if d.full and pathlib.Path(root).resolve().is_relative_to(path.resolve()):
                raise session_mod.DatasetError(f"cannot create the session folder in {root}: No space left on device")
            init(self, root, *a, **kw)
        monkeypatch.setattr(session_mod.SessionWriter, "write_view", limited_write)
        monkeypatch.setattr(session_mod.SessionWriter, "__init__", limited_init)
    try:
        yield d
    finally:
        if real:
            subprocess.run(["umount", "-l", str(path)], check=False)


def _no_temp_views(root: pathlib.Path) -> list[str]:
    return [str(p) for p in root.rglob("views/*") if p.name.startswith(session_mod.TEMP_PREFIX)]


def test_disk_full_at_the_start_is_one_line_and_no_output(tmp_path, disk):
    if not disk.real:
        pytest.skip("the CLI runs in its own process: needs a real small disk (mount not permitted here)")
    out = disk.path / "out"
    out.mkdir()
    disk.fill()
    r = subprocess.run([str(LABELBOT), "demo", "--scene", str(_scene(tmp_path)), "--plan", "list", "--out", str(out),
                        "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 1, r.stderr[-3000:]
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr[-3000:]
    assert "No space left on device" in r.stderr and "cannot start the session" in r.stderr
    # no session folder, no report (the object map's lock file may stay: taking it is what failed to write)
    assert sorted(p.name for p in out.iterdir() if not p.name.endswith(".lock")) == []


def test_disk_full_mid_run_loses_views_and_says_so(tmp_path, disk, monkeypatch, capsys):
    lines: list[str] = []
    saves = []
    real_run_demo = run_mod.run_demo

    def run_demo(*a, progress=print, **kw):
        def watch(text: str) -> None:
            progress(text)
            lines.append(text)
            saves.append("save" in text.split("]")[-1][:6])
            if len(saves) >= 2 and saves[-2] and not saves[-1] and not disk.full:
                disk.fill()             # the first view is saved: now the disk is full
            if " done " in text:
                disk.free()             # room again for the report
        return real_run_demo(*a, progress=watch, **kw)
    monkeypatch.setattr(run_mod, "run_demo", run_demo)
    out = disk.path / "out"
    parser = argparse.ArgumentParser()
    demo_cmd.add_arguments(parser)          # the command's own arguments, with their defaults
    args = parser.parse_args(["--scene", str(_scene(tmp_path)), "--plan", "list", "--out", str(out)])
    code = demo_cmd.run(args)
    err = capsys.readouterr().err
    assert code == 3, err[-3000:]
    assert err.strip().splitlines()[-1].startswith("labelbot demo: the session lost 2 of 3 views (stop 1:")
    assert "No space left on device" in err.strip().splitlines()[-1]
    assert any("Done, but 2 of 3 views were lost" in line for line in lines), lines
    assert _no_temp_views(out) == []
    assert (out / "report.txt").is_file()      # the report covers the view saved
