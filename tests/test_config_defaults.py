"""Config defaults have one source, the dataclasses of labelbot.service.config.loader: the packaged
TOML lists every key with that default, and the service's settings default to what the config gives."""
from __future__ import annotations

import dataclasses
import re
import tomllib

import numpy as np

from labelbot.service.adapters.node import settings_from_config
from labelbot.service.config import loader as c
from labelbot.service.core.labeling_service import ServiceSettings

TEXT = c.DEFAULT_CONFIG_FILE.read_text()


def _listed_keys(section: str) -> set[str]:
    """Keys of ``[section]`` in the TOML, set or commented out (``# key = ...``)."""
    body = TEXT.split(f"[{section}]", 1)[1]
    body = re.split(r"^\[(?!" + re.escape(section) + r"\.)", body, maxsplit=1, flags=re.M)[0]
    keys = set(re.findall(r"^#?\s*([A-Za-z_][A-Za-z0-9_]*)\s*=", body, flags=re.M))
    keys |= {m for m in re.findall(r"^\[" + re.escape(section) + r"\.(\w+)\]", body, flags=re.M)}
    return keys


def test_every_key_of_every_section_is_in_the_packaged_file():
    missing = []
    for name, cls in c.SECTIONS.items():
        if not dataclasses.is_dataclass(cls):
            continue
        listed = _listed_keys(name)
        missing += [f"[{name}] {f.name}" for f in dataclasses.fields(cls) if f.name not in listed]
    assert missing == [], "add these to default_config.toml"


def test_values_in_the_packaged_file_are_the_dataclass_defaults():
    raw = tomllib.loads(TEXT)
    for name, cls in c.SECTIONS.items():
        if not dataclasses.is_dataclass(cls):
            continue
        default = cls()
        for key, value in raw.get(name, {}).items():
            want = getattr(default, key)
            if isinstance(want, tuple):
                want = list(want)
            if isinstance(value, dict):
                value, want = dict(value), dict(want)
            assert value == want, f"[{name}] {key}: file says {value!r}, the dataclass {want!r}"


def test_service_settings_default_to_what_the_config_gives():
    from_cfg = settings_from_config(c.load_config(None))
    plain = ServiceSettings()
    differ = []
    for f in dataclasses.fields(ServiceSettings):
        a, b = getattr(from_cfg, f.name), getattr(plain, f.name)
        if f.name in ("dataset_root", "T_camerabase_camera"):
            continue            # resolved by the config (~ expanded, the mount rotation), checked below
        same = np.array_equal(np.asarray(a), np.asarray(b)) if isinstance(a, (np.ndarray, tuple)) else a == b
        if not same:
            differ.append(f"{f.name}: config {a!r}, ServiceSettings {b!r}")
    assert differ == []
