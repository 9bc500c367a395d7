"""mypy on the packages that must pass it, under the names they install as (config: [tool.mypy]).

The source folders install under other names: pyproject's ``[tool.setuptools.package-dir]`` maps
``wire/`` to ``labelbot.wire`` and so on. mypy names a module after its path and cannot follow the
editable install (an import hook), so it is given the installed layout: a folder of links made from
that table at every run (one link per entry, so new modules are seen at once and nothing repeats the
table), under .venv/. Its report names the source files (``wire/bus.py``, not ``labelbot/wire/bus.py``).

    .venv/bin/python .ci/typecheck.py [mypy options]
"""
from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import sys
import tomllib

ROOT = pathlib.Path(__file__).resolve().parents[1]
# Every package of the product, with its subpackages: the wire, the dialogs, the drivers and the
# simulator, every room of the service (labelbot.service.cli, the entry point, included).
CHECKED = ("labelbot.wire", "labelbot.dialogs", "labelbot.drivers", "labelbot.service")


def package_dirs(pyproject: pathlib.Path = ROOT / "pyproject.toml") -> dict[str, str]:
    """Installed package name -> its source folder, as setuptools installs them."""
    table = tomllib.loads(pyproject.read_text())["tool"]["setuptools"]["package-dir"]
    return {str(name): str(folder) for name, folder in table.items()}


def installed_tree(tree: pathlib.Path, dirs: dict[str, str]) -> None:
    """``tree`` afresh: ``tree/labelbot/wire`` -> ``ROOT/wire`` and so on."""
    shutil.rmtree(tree, ignore_errors=True)
    for name, folder in dirs.items():
        link = tree.joinpath(*name.split("."))
        link.parent.mkdir(parents=True, exist_ok=True)
        link.symlink_to(ROOT / folder, target_is_directory=True)


def source_path(line: str, dirs: dict[str, str]) -> str:
    """A report line with the installed path of its file turned into the source path."""
    for name, folder in sorted(dirs.items(), key=lambda item: -len(item[0])):
        prefix = name.replace(".", "/") + "/"
        if line.startswith(prefix):
            return f"{folder}/{line[len(prefix):]}"
    return line


def main(argv: list[str]) -> int:
    dirs = package_dirs()
    work = ROOT / ".venv" / "typecheck"
    tree = work / "tree"
    installed_tree(tree, dirs)
    packages = [arg for name in CHECKED for arg in ("-p", name)]
    proc = subprocess.run(
        [sys.executable, "-m", "mypy", "--config-file", str(ROOT / "pyproject.toml"),
         "--cache-dir", str(work / "cache"), *argv, *packages],
        cwd=tree, env={**os.environ, "MYPYPATH": str(tree)}, capture_output=True, text=True)
    for line in proc.stdout.splitlines():
        print(source_path(line, dirs))
    print(proc.stderr, end="", file=sys.stderr)
    return proc.returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
