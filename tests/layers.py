"""The layering of labelbot, read from the code: every import (top level and inside functions).

``python tests/layers.py`` prints the package graph as a mermaid diagram (docs/architecture.md
keeps it between its markers; tests/test_layers.py checks that it is current and that no import
breaks a rule below).
"""
from __future__ import annotations

import ast
import pathlib
import sys
import tomllib
from collections.abc import Iterator

ROOT = pathlib.Path(__file__).resolve().parents[1]
# source folder -> the package it installs as: pyproject.toml's package-dir, its one home
PACKAGES = {folder: name for name, folder in
            tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"].items()}

# The parts the diagram and the rules speak of, most specific first.
PARTS = (
    "labelbot.wire",
    "labelbot.dialogs",
    "labelbot.drivers.sim",
    "labelbot.drivers",
    "labelbot.service.geometry",
    "labelbot.service.planning",
    "labelbot.service.dataset",
    "labelbot.service.config",
    "labelbot.service.core",
    "labelbot.service.adapters",
    "labelbot.service.replay",
    "labelbot.service.demo",
    "labelbot.service.screen",
    "labelbot.service.commands",
    "labelbot.service",
)

_BELOW_THE_SERVICE = {"labelbot.wire", "labelbot.dialogs", "labelbot.drivers"}
_LIBRARIES = {"labelbot.service.geometry", "labelbot.service.dataset", "labelbot.service.planning"}
# part -> the parts it may import (besides itself). Third-party imports are free except in dialogs.
ALLOWED = {
    "labelbot.wire": set(),
    "labelbot.dialogs": {"labelbot.wire"},
    "labelbot.drivers": {"labelbot.wire"},
    "labelbot.drivers.sim": {"labelbot.wire", "labelbot.drivers"},
    "labelbot.service.geometry": {"labelbot.wire"},
    # where the robot goes to see an object: grids and boxes in, stops out (pure numpy/scipy)
    "labelbot.service.planning": {"labelbot.wire", "labelbot.service.geometry"},
    "labelbot.service.dataset": {"labelbot.wire", "labelbot.service.geometry"},
    # every setting's declaration and validation: below the core and the adapters that read it
    "labelbot.service.config": {"labelbot.wire", "labelbot.dialogs"},
    # the labeling core never imports an adapter
    "labelbot.service.core": _BELOW_THE_SERVICE | _LIBRARIES | {"labelbot.service.config"},
    # the adapters connect the core to the outside (bus node, remote control, ROS 2, Foxglove, recorder, ...)
    "labelbot.service.adapters": _BELOW_THE_SERVICE | _LIBRARIES | {"labelbot.service.config",
                                                                    "labelbot.service.core"},
    # composition roots: the replay of a bag and the simulated world around the real service
    "labelbot.service.replay": _BELOW_THE_SERVICE | _LIBRARIES | {"labelbot.service.config", "labelbot.service.core",
                                                                  "labelbot.service.adapters"},
    "labelbot.service.demo": _BELOW_THE_SERVICE | _LIBRARIES | {"labelbot.drivers.sim", "labelbot.service.config",
                                                                "labelbot.service.core", "labelbot.service.adapters"},
    # the robot's screen: a process of its own beside the service, on the bus like the drivers
    "labelbot.service.screen": _BELOW_THE_SERVICE | _LIBRARIES | {"labelbot.service.config",
                                                                  "labelbot.service.adapters"},
    "labelbot.service.commands": _BELOW_THE_SERVICE | _LIBRARIES | {
        "labelbot.service.config", "labelbot.service.core", "labelbot.service.adapters", "labelbot.service.replay",
        "labelbot.service.demo", "labelbot.service.screen", "labelbot.service"},
    "labelbot.service": {"labelbot.service.commands"},   # cli.py: the entry point
}
# dialogs/ is pure: no I/O, so no third-party package but these
DIALOGS_THIRD_PARTY = {"numpy", "transitions"}
# within the wire, only these modules may be imported by dialogs (plain value types and declarations, no I/O)
DIALOGS_FROM_WIRE = {"labelbot.wire.types", "labelbot.wire.setting"}


def module_name(path: pathlib.Path) -> str:
    rel = path.relative_to(ROOT)
    pkg = PACKAGES[rel.parts[0]]
    rest = list(rel.with_suffix("").parts[1:])
    if rest and rest[-1] == "__init__":
        rest = rest[:-1]
    return ".".join([pkg, *rest])


PROBE_SUFFIX = "_probe.py"    # a test's probe module, written into the tree for a moment: only its own test sees it


def source_files() -> Iterator[pathlib.Path]:
    for folder in PACKAGES:
        yield from sorted(p for p in (ROOT / folder).rglob("*.py") if not p.name.endswith(PROBE_SUFFIX))


def imports(path: pathlib.Path) -> Iterator[tuple[int, str]]:
    """(line, absolute module) of every import in the file, relative ones resolved."""
    mod = module_name(path)
    is_pkg = path.name == "__init__.py"
    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = mod.split(".") if is_pkg else mod.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target in ("labelbot", "labelbot.service", "labelbot.drivers", "labelbot.wire") and node.names:
                # "from labelbot.wire import messages": the module imported is the name
                for alias in node.names:
                    yield node.lineno, f"{target}.{alias.name}"
            else:
                yield node.lineno, target


def part_of(module: str) -> str | None:
    for part in PARTS:
        if module == part or module.startswith(part + "."):
            return part
    return None


def violations(probe: pathlib.Path | None = None) -> list[str]:
    """Every import that breaks a rule, in the product (and in ``probe``, a test's probe module)."""
    out = []
    for path in [*source_files(), *([probe] if probe is not None else [])]:
        src = part_of(module_name(path))
        assert src is not None, path
        for line, target in imports(path):
            where = f"{path.relative_to(ROOT)}:{line}"
            top = target.split(".")[0]
            dst = part_of(target) if top == "labelbot" else None
            if top == "labelbot":
                if dst is None:
                    out.append(f"{where}: imports {target}, which is no labelbot package")
                elif dst != src and dst not in ALLOWED[src]:
                    out.append(f"{where}: {src} must not import {target} ({dst})")
                elif src == "labelbot.dialogs" and dst == "labelbot.wire" and target not in DIALOGS_FROM_WIRE:
                    out.append(f"{where}: dialogs may take only {sorted(DIALOGS_FROM_WIRE)} from the wire, "
                               f"not {target}")
            elif src == "labelbot.dialogs" and top not in DIALOGS_THIRD_PARTY \
                    and top not in sys.stdlib_module_names and top != "__future__":
                out.append(f"{where}: dialogs must stay pure, but imports {target}")
    return out


def graph() -> dict[str, set[str]]:
    """part -> the other parts it imports, as the code has it."""
    edges: dict[str, set[str]] = {p: set() for p in PARTS}
    for path in source_files():
        src = part_of(module_name(path))
        for _, target in imports(path):
            dst = part_of(target) if target.startswith("labelbot.") else None
            if dst and dst != src and src:
                edges[src].add(dst)
    return edges


def short(part: str) -> str:
    return part.removeprefix("labelbot.").replace(".", "/")


def mermaid() -> str:
    lines = ["```mermaid", "flowchart BT"]
    for part in PARTS:
        lines.append(f'  {part.replace(".", "_")}["{short(part)}"]')
    for src, dsts in graph().items():
        for dst in sorted(dsts):
            lines.append(f"  {src.replace('.', '_')} --> {dst.replace('.', '_')}")
    lines.append("```")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(mermaid(), end="")
