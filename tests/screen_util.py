"""Headless Debian Chromium for the screen tests (Playwright drives the system browser; nothing is downloaded)."""
from __future__ import annotations

import os
import pathlib
import tempfile

import pytest

CHROMIUM = pathlib.Path("/usr/bin/chromium")
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", "--no-first-run"]
FIGURES = pathlib.Path(__file__).resolve().parents[1] / "docs" / "figures" / "screen"


def launch(pw):
    if not CHROMIUM.is_file():
        pytest.skip("Debian's chromium is not installed (deploy/setup.sh --test)")
    return pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS, headless=True)


def shot(page, name: str, jpeg: bool = False) -> None:
    """A screenshot of the page: into docs/figures/screen/<name>.png (or .jpg, quality 80) for
    docs/screen.md when LABELBOT_SCREENSHOTS=1, else into a temporary folder (a test run leaves the
    checkout as it was)."""
    folder = FIGURES if os.environ.get("LABELBOT_SCREENSHOTS") == "1" else \
        pathlib.Path(tempfile.gettempdir()) / "labelbot-screen-shots"
    folder.mkdir(parents=True, exist_ok=True)
    if jpeg:
        page.screenshot(path=str(folder / f"{name}.jpg"), type="jpeg", quality=80)
    else:
        page.screenshot(path=str(folder / f"{name}.png"))
