"""The README's command table is the command line: every command, every option, every choice, held to
the argparse parsers of `labelbot` (the table had lost demo's --screen, --ros2, --foxglove, --record)."""
from __future__ import annotations

import argparse
import pathlib
import re

import pytest

from labelbot.service.cli import COMMANDS, build_parser

README = pathlib.Path(__file__).resolve().parents[1] / "README.md"


def _rows() -> dict[str, str]:
    """command -> the code of its row's first cell (every usage in it, joined), from the Commands table."""
    text = README.read_text(encoding="utf-8")
    section = text.split("\n## Commands\n", 1)[1].split("\n## ", 1)[0]
    rows: dict[str, str] = {}
    for line in section.splitlines():
        if not line.startswith("| `labelbot "):
            continue
        first = re.split(r"(?<!\\)\|", line)[1]
        code = " ".join(re.findall(r"`([^`]*)`", first)).replace("\\|", "|")
        words = code.split()
        name = words[1]
        rows[name] = rows.get(name, "") + " " + code
    return rows


def _parsers() -> dict[str, argparse.ArgumentParser]:
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _choice_groups(code: str) -> list[set[str]]:
    """Every ``a|b|c`` of the row, as a set of words."""
    return [set(g.split("|")) for g in re.findall(r"[\w.-]+(?:\|[\w.-]+)+", code)]


def test_the_table_has_every_command_and_nothing_else():
    assert set(_rows()) - {"--version"} == set(COMMANDS)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_option_and_choice_of_a_command_is_in_its_row(command):
    code, parser = _rows()[command], _parsers()[command]
    shown = set(re.findall(r"--[a-z][a-z0-9-]*", code))
    options = {o for a in parser._actions if not isinstance(a, argparse._HelpAction)
               for o in a.option_strings if o.startswith("--")}
    assert shown == options, f"README row of {command}: missing {sorted(options - shown)}, extra {sorted(shown - options)}"
    groups = _choice_groups(code)
    for action in parser._actions:
        if not action.choices or isinstance(action, argparse._SubParsersAction):
            continue
        choices = {str(c) for c in action.choices}
        if len(choices) == 1:            # one choice (relabel --format tum): the word itself
            assert re.search(rf"{action.option_strings[-1]} {next(iter(choices))}\b", code), (command, choices)
            continue
        assert choices in groups, f"README row of {command}: {action.option_strings or action.dest} " \
                                  f"offers {sorted(choices)}"


def test_the_version_row_is_the_top_parser():
    top = {o for a in build_parser()._actions for o in a.option_strings}
    assert "--version" in top and "--version" in _rows()
