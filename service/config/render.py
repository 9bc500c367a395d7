"""The packaged ``default_config.toml`` and the docs' table of keys, both rendered from the declarations.

``python -m labelbot.service.config.render write`` (in a checkout) writes both after a declaration changed;
``... toml`` prints the default file, ``... docs`` the Markdown tables of docs/configuration.md.
tests/test_config_defaults.py checks that both are current.
"""
from __future__ import annotations

import dataclasses
import json
import pathlib
import sys
import textwrap
import typing
from collections.abc import Iterator, Mapping
from typing import Any

from labelbot.service.config.sections import SECTIONS, Config
from labelbot.wire.setting import Setting, declared, range_text

HEADER = """\
# labelbot configuration: every key with its default. Copy, change what differs, and pass it with
#   labelbot run --config FILE      or      labelbot driver KIND --config FILE
# Unknown keys are rejected; durations are seconds (*_s), distances metres (*_m).
# Check a file without starting anything:  labelbot run --config FILE --check-config
# Ready-made files: deploy/examples/replay.toml (no hardware), deploy/examples/kinect-rtabmap.toml
# This file is rendered from the declarations (service/config/sections.py): python -m labelbot.service.config.render toml
"""
DOCS_BEGIN, DOCS_END = "<!-- config:begin -->\n", "<!-- config:end -->"
COLUMN = 32          # where a key's comment starts
WIDTH = 118


def toml_value(value: Any) -> str:
    """A default as TOML writes it (strings, numbers, booleans, arrays)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise TypeError(f"no TOML form for {value!r}")


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    raise TypeError(f"{f.name} has no default")


def _with_comment(text: str, doc: str) -> list[str]:
    lines = textwrap.wrap(doc, WIDTH - COLUMN - 2) or [""]
    pad = max(COLUMN - len(text), 2)
    out = [f"{text}{' ' * pad}# {lines[0]}".rstrip()]
    out += [f"{' ' * max(COLUMN, len(text) + 2)}# {line}" for line in lines[1:]]
    return out


def section_doc(cls: type) -> str:
    """The first paragraph of a section's docstring, on one line."""
    return " ".join((cls.__doc__ or "").strip().split("\n\n")[0].split())


def _is_table(hint: Any) -> bool:
    return typing.get_origin(hint) is Mapping or hint is dict


def _section_lines(name: str, cls: type) -> list[str]:
    hints = typing.get_type_hints(cls)
    doc = section_doc(cls)
    lines = [f"# {line}" for line in textwrap.wrap(doc, WIDTH - 2)] + [f"[{name}]"]
    tables: list[str] = []
    for f, s in declared(cls):
        value = _default(f)
        if _is_table(hints[f.name]):
            tables += _with_comment(f"[{name}.{f.name}]", s.doc)
            tables += [f"{k} = {toml_value(v)}" for k, v in value.items()]
        elif value is None:
            lines += _with_comment(f"# {f.name} = {s.example}", s.doc)
        else:
            lines += _with_comment(f"{f.name} = {toml_value(value)}", s.doc)
    return lines + tables


def _keys_lines() -> list[str]:
    f = next(f for f in dataclasses.fields(Config) if f.name == "keys")
    s = f.metadata["setting"]
    return ["[keys]", *[f"# {line}" for line in textwrap.wrap(s.doc, WIDTH - 2)],
            '# slam_pose = "rtabmap/localization_pose"']


def render_toml() -> str:
    out = [HEADER]
    for name, cls in SECTIONS.items():
        out += _section_lines(name, cls) + [""]
        if name == "zenoh":
            out += _keys_lines() + [""]
    return "\n".join(out).rstrip("\n") + "\n"


# --- the docs' table ------------------------------------------------------------------------------

def _type_name(hint: Any) -> str:
    args = typing.get_args(hint)
    if type(None) in args:
        return _type_name(next(a for a in args if a is not type(None))) + " (optional)"
    if typing.get_origin(hint) is tuple:
        return "list of strings"
    if _is_table(hint):
        return "table"
    return {bool: "bool", int: "integer", float: "number", str: "string", list: "list"}.get(hint, str(hint))


def allowed_text(hint: Any, s: Setting) -> str:
    """What a key allows, in words."""
    if s.choices:
        return " \\| ".join(f"`{c}`" for c in s.choices)
    if s.low is not None or s.high is not None:
        return range_text(s, integer=hint is int or int in typing.get_args(hint))
    if s.shape:
        return s.shape
    return ""


def _rows(name: str, cls: type) -> Iterator[str]:
    hints = typing.get_type_hints(cls)
    for f, s in declared(cls):
        value = _default(f)
        shown = "unset" if value is None else ("table" if _is_table(hints[f.name]) else toml_value(value))
        doc = s.doc.replace("|", "\\|")
        yield f"| `{f.name}` | {_type_name(hints[f.name])} | `{shown}` | {allowed_text(hints[f.name], s)} | {doc} |"


def render_docs() -> str:
    out = []
    for name, cls in SECTIONS.items():
        out += [f"### `[{name}]`", "", section_doc(cls), "", "| key | type | default | allowed | what it does |",
                "|---|---|---|---|---|", *_rows(name, cls), ""]
    return "\n".join(out)


def write_all(checkout: pathlib.Path) -> None:
    """Renders the packaged default file and the docs' table in a checkout (after a declaration changed)."""
    (checkout / "service" / "config" / "default_config.toml").write_text(render_toml())
    page = checkout / "docs" / "configuration.md"
    head, rest = page.read_text().split(DOCS_BEGIN, 1)
    page.write_text(head + DOCS_BEGIN + render_docs() + DOCS_END + rest.split(DOCS_END, 1)[1])


def main(argv: list[str]) -> int:
    what = argv[0] if argv else ""
    if what == "write":
        write_all(pathlib.Path(argv[1]) if len(argv) > 1 else pathlib.Path.cwd())
    elif what == "toml":
        sys.stdout.write(render_toml())
    elif what == "docs":
        sys.stdout.write(render_docs())
    else:
        print("usage: python -m labelbot.service.config.render toml|docs|write [CHECKOUT]", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
