"""`labelbot demo` refuses to overwrite a previous run; the contact sheet is a readable grid."""
from __future__ import annotations

import subprocess
import sys

import cv2
import numpy as np

CLI = [sys.executable, "-m", "labelbot.service.cli", "demo"]


def test_demo_refuses_an_out_folder_holding_a_previous_run(tmp_path):
    out = tmp_path / "demo-out"
    out.mkdir()
    (out / "report.txt").write_text("the previous run\n")
    r = subprocess.run([*CLI, "--scene", "tiny", "--out", str(out)], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "already holds a demo run (report.txt)" in r.stderr and "--force" in r.stderr
    assert (out / "report.txt").read_text() == "the previous run\n"


def test_contact_sheet_is_a_grid_with_large_labels(tmp_path, monkeypatch):
    from labelbot.service.demo import report

    class View:
        def __init__(self, i):
            self.id = f"{i:06d}"
            self.preview_path = tmp_path / f"{i}.jpg"
            cv2.imwrite(str(self.preview_path), np.full((480, 640, 3), 120, np.uint8))

    class Session:
        views = [View(i) for i in range(1, 5)]

    monkeypatch.setattr(report, "load_session", lambda _: Session())
    out = report.contact_sheet(tmp_path, tmp_path / "sheet.jpg")
    sheet = cv2.imread(str(out))
    h, w = sheet.shape[:2]
    assert 0.6 < h / w < 1.4, (w, h)   # 4 views: 2 x 2, not a 1920 x 270 strip
    assert w >= 1280
    band = sheet[:60, :640].mean(axis=2)
    assert (band > 200).sum() > 800   # white label pixels: letters tens of pixels high
