"""Every setting has one home, its declaration: the packaged default file, the docs' table and the
service's settings come from it, and every number has a range."""
from __future__ import annotations

import dataclasses
import pathlib
import re
import subprocess
import tomllib
import typing

from labelbot.service.adapters.node import settings_from_config
from labelbot.service.config import loader, render
from labelbot.service.config.sections import SECTIONS, Config
from labelbot.service.core.settings import ServiceSettings
from labelbot.wire.setting import declared, setting_of

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_the_packaged_file_is_rendered_from_the_declarations():
    assert loader.DEFAULT_CONFIG_FILE.read_text() == render.render_toml(), \
        "run: python -m labelbot.service.config.render write"


def test_the_packaged_file_gives_the_declared_defaults():
    cfg = loader.parse_config(tomllib.loads(loader.DEFAULT_CONFIG_FILE.read_text()))
    assert dataclasses.replace(cfg, source=None) == Config()


def test_the_docs_table_is_current():
    text = (ROOT / "docs" / "configuration.md").read_text()
    table = text.split("<!-- config:begin -->\n", 1)[1].split("<!-- config:end -->", 1)[0]
    assert table == render.render_docs(), "run: python -m labelbot.service.config.render write"


def test_every_field_of_every_section_is_declared():
    undeclared = [f"[{name}] {f.name}" for name, cls in SECTIONS.items() for f in dataclasses.fields(cls)
                  if setting_of(f) is None and not f.name.startswith("_")]
    assert undeclared == []


def test_every_number_has_a_range_and_every_setting_a_sentence():
    missing = []
    for name, cls in SECTIONS.items():
        hints = typing.get_type_hints(cls)
        for f, s in declared(cls):
            kind = hints[f.name]
            optional = type(None) in typing.get_args(kind)
            numeric = kind in (int, float) or (optional and {int, float} & set(typing.get_args(kind)))
            if numeric and (s.low is None or s.high is None):
                missing.append(f"[{name}] {f.name}: no range")
            if len(s.doc) < 8:
                missing.append(f"[{name}] {f.name}: no sentence")
    assert missing == []


def test_the_service_settings_are_the_config_sections_themselves():
    cfg = loader.load_config(None)
    s = settings_from_config(cfg)
    for name in ("geometry", "scan", "sync", "slam", "camera", "dataset", "dialog"):
        assert getattr(s, name) is getattr(cfg, name)
    assert s.robot == cfg.robot.name
    plain = ServiceSettings()        # the core's defaults are the declarations' own
    assert (plain.geometry, plain.scan, plain.sync, plain.dialog) == (cfg.geometry, cfg.scan, cfg.sync, cfg.dialog)


def test_no_key_string_of_a_section_is_repeated_outside_the_config():
    """A section's key is read through its dataclass, never as a string into a raw table
    (``cfg.dialog.get("hold_s", 1.0)``, ``raw["scan"]["plan"]``)."""
    files = subprocess.run(["git", "ls-files", "service", "drivers", "dialogs", "wire"], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.split()
    sections = "|".join(SECTIONS)
    bad = re.compile(r'(\[["\'](' + sections + r')["\']\]\s*(\[|\.get\())|(\b(cfg|config)\.(' + sections + r')\.get\()')
    found = [f"{f}:{i}: {line.strip()}" for f in files if f.endswith(".py") and not f.startswith("service/config/")
             for i, line in enumerate((ROOT / f).read_text().split("\n"), 1) if bad.search(line)]
    assert found == []
