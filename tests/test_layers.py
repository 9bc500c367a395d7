"""Layers point one way (docs/architecture.md): a walk over every import of every module."""
from __future__ import annotations

import layers


def test_no_import_breaks_the_layering():
    assert layers.violations() == []


def test_the_rules_catch_a_violation():
    # a driver that imports the service, inside a function: must be found
    bad = layers.ROOT / "drivers" / "_layer_probe.py"
    bad.write_text("def f():\n    from labelbot.service.config import loader as config\n    import requests\n")
    try:
        found = layers.violations(bad)
        assert not any("_layer_probe" in v for v in layers.violations())   # a probe is its own test's only
    finally:
        bad.unlink()
    assert any("_layer_probe.py:2" in v and "labelbot.service.config" in v for v in found)


def test_dialogs_stay_pure():
    probe = layers.ROOT / "dialogs" / "_purity_probe.py"
    probe.write_text("import socket\nimport zenoh\nfrom labelbot.wire import bus\n")
    try:
        found = [v for v in layers.violations(probe) if "_purity_probe" in v]
    finally:
        probe.unlink()
    assert len(found) == 2  # zenoh (third party) and the bus (I/O); the stdlib is not policed
    assert any("zenoh" in v for v in found) and any("labelbot.wire.bus" in v for v in found)


def test_only_the_demo_imports_the_simulator():
    users = {layers.part_of(layers.module_name(p)) for p in layers.source_files()
             for _, t in layers.imports(p) if t.startswith("labelbot.drivers.sim")}
    assert users <= {"labelbot.drivers.sim", "labelbot.service.demo"}


def test_relative_imports_are_resolved():
    path = layers.ROOT / "service" / "dataset" / "_rel_probe.py"
    path.write_text("from ..geometry import cuboid\nfrom . import atomic\n")
    try:
        got = [t for _, t in layers.imports(path)]
    finally:
        path.unlink()
    assert got == ["labelbot.service.geometry", "labelbot.service.dataset"]


def test_architecture_doc_has_the_current_diagram():
    doc = (layers.ROOT / "docs" / "architecture.md").read_text()
    start, end = "<!-- layers:begin -->\n", "<!-- layers:end -->"
    assert start in doc and end in doc, "docs/architecture.md lost its diagram markers"
    current = doc.split(start, 1)[1].split(end, 1)[0]
    assert current == layers.mermaid(), "regenerate with: python tests/layers.py"
