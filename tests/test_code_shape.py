"""The product's shape (issue 31): no function over 80 lines, no class over 300 lines (the simulator's
classes: 400), read from the code with ``ast``. ``python tests/test_code_shape.py`` lists the longest.
Imports at the top of a module: one inside a function says why beside it (``# lazy: <reason>``: an
optional dependency, a start-up cost, a module loaded only when configured, an import cycle).

A part that must stay longer for a while goes into ``ALLOWED`` with its length then; the test fails
when it grows, and when it no longer needs the entry (so the list only shrinks). Complexity is
ruff's C901 (pyproject.toml), not this test's.
"""
from __future__ import annotations

import ast
from collections.abc import Iterator
from dataclasses import dataclass

from layers import PACKAGES, ROOT, module_name, source_files

MAX_FUNCTION_LINES = 80
MAX_CLASS_LINES = 300
MAX_SIM_CLASS_LINES = 400          # the simulated world's own classes (renderer, person)
SIMULATOR = "labelbot.drivers.sim"

# "path::qualified.name" -> its length in lines when it was allowed; empty once issue 31 is done.
ALLOWED: dict[str, int] = {}


@dataclass(frozen=True)
class Part:
    path: str          # relative to the repository
    name: str          # qualified: Class.method, function.<locals>.inner
    kind: str          # "function" | "class"
    line: int
    lines: int
    limit: int

    @property
    def key(self) -> str:
        return f"{self.path}::{self.name}"


def _limit(kind: str, module: str) -> int:
    if kind == "function":
        return MAX_FUNCTION_LINES
    in_sim = module == SIMULATOR or module.startswith(SIMULATOR + ".")
    return MAX_SIM_CLASS_LINES if in_sim else MAX_CLASS_LINES


def _walk(node: ast.AST, prefix: str) -> Iterator[tuple[str, str, ast.AST]]:
    for child in ast.iter_child_nodes(node):
        if isinstance(child, ast.ClassDef):
            name = f"{prefix}{child.name}"
            yield name, "class", child
            yield from _walk(child, name + ".")
        elif isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
            name = f"{prefix}{child.name}"
            yield name, "function", child
            yield from _walk(child, name + ".<locals>.")
        else:
            yield from _walk(child, prefix)


def parts() -> Iterator[Part]:
    """Every function and class of the product (the packages of tests/layers.py)."""
    for path in source_files():
        module = module_name(path)
        tree = ast.parse(path.read_text(), str(path))
        rel = str(path.relative_to(ROOT))
        for name, kind, node in _walk(tree, ""):
            assert isinstance(node, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
            lines = (node.end_lineno or node.lineno) - node.lineno + 1
            yield Part(rel, name, kind, node.lineno, lines, _limit(kind, module))


def test_the_walk_sees_the_product():
    found = list(parts())
    assert {p.path.split("/")[0] for p in found} == set(PACKAGES)
    names = {p.name for p in found}
    assert "Renderer" in names and "Renderer.render" in names   # classes, methods, the simulator


def test_no_function_or_class_over_its_limit():
    over = [p for p in parts() if p.lines > p.limit and p.lines > ALLOWED.get(p.key, 0)]
    assert not over, "split by meaning (one job per part):\n" + "\n".join(
        f"  {p.path}:{p.line} {p.kind} {p.name}: {p.lines} lines > {ALLOWED.get(p.key, p.limit)}" for p in over)


def test_the_allow_list_only_shrinks():
    by_key = {p.key: p for p in parts()}
    stale = [key for key in ALLOWED if key not in by_key or by_key[key].lines <= by_key[key].limit]
    assert not stale, f"no longer over the limit (or gone): remove from ALLOWED: {stale}"


def imports_inside_functions(tree: ast.AST, lines: list[str]) -> Iterator[tuple[int, str]]:
    """(line, text) of every import inside a function that gives no reason (``# lazy: <reason>``)."""
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for sub in node.body:
                for inner in ast.walk(sub):
                    if isinstance(inner, (ast.Import, ast.ImportFrom)):
                        text = lines[inner.lineno - 1:inner.end_lineno or inner.lineno]
                        reason = next((t.split("# lazy:", 1)[1].strip() for t in text if "# lazy:" in t), "")
                        if not reason:
                            yield inner.lineno, text[0].strip()


def test_imports_are_at_the_top_or_say_why():
    found = set()
    for path in source_files():
        text = path.read_text()
        for line, code in imports_inside_functions(ast.parse(text), text.splitlines()):
            found.add(f"  {path.relative_to(ROOT)}:{line}: {code}")
    assert not found, "an import inside a function: move it to the top, or say why (# lazy: reason):\n" + \
        "\n".join(sorted(found))


def test_an_import_without_a_reason_is_found():
    code = "import os\ndef f():\n    import json\n    import re  # lazy: a reason\n    import sys  # lazy:\n"
    assert [line for line, _ in imports_inside_functions(ast.parse(code), code.splitlines())] == [3, 5]


def test_a_long_function_is_found():
    """The measure itself: a function's lines run from its def to its last line, nested ones apart."""
    body = "\n".join(f"        x{i} = {i}" for i in range(MAX_FUNCTION_LINES))
    tree = ast.parse(f"class A:\n    def f(self):\n        def g():\n            pass\n{body}\n")
    found = {name: (node.end_lineno or 0) - node.lineno + 1 for name, _, node in _walk(tree, "")}
    assert found == {"A": MAX_FUNCTION_LINES + 4, "A.f": MAX_FUNCTION_LINES + 3, "A.f.<locals>.g": 2}
    assert _limit("class", "labelbot.drivers.sim.render") == MAX_SIM_CLASS_LINES
    assert _limit("class", "labelbot.drivers.simple") == MAX_CLASS_LINES


if __name__ == "__main__":
    for p in sorted(parts(), key=lambda p: p.lines / p.limit, reverse=True)[:20]:
        print(f"{p.lines:4d} / {p.limit:3d}  {p.kind:<8} {p.path}:{p.line} {p.name}")
