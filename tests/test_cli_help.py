"""Every command's ``--help`` reads as plain text: no doubled %, no reStructuredText."""

from __future__ import annotations

import argparse
import re

import pytest

from cyberplayer.app.main import build_parser


def _parsers() -> list[tuple[str, argparse.ArgumentParser]]:
    out = []
    todo = [("cyberplayer", build_parser())]
    while todo:
        name, parser = todo.pop()
        out.append((name, parser))
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                todo.extend((f"{name} {k}", p) for k, p in action.choices.items())
    return out


PARSERS = _parsers()


def test_every_command_is_listed():
    names = {n for n, _ in PARSERS}
    for cmd in (
        "simulate",
        "train",
        "validate",
        "assess",
        "reproduce",
        "emulate",
        "serve",
        "signature fit",
        "signature compare",
    ):
        assert f"cyberplayer {cmd}" in names


@pytest.mark.parametrize("name, parser", PARSERS, ids=[n for n, _ in PARSERS])
def test_help_is_plain_text(name, parser):
    text = parser.format_help()
    assert "%%" not in text and "%(" not in text, name
    assert "``" not in text and not re.search(r":(func|mod|class|data|meth):`", text), name


@pytest.mark.parametrize(
    "cmd, flag",
    [
        ("serve", "--topology"),
        ("simulate", "--topology"),
        ("validate", "--mode"),
        ("simulate", "--role"),
    ],
)
def test_choices_are_in_the_usage(cmd, flag):
    parser = dict(PARSERS)[f"cyberplayer {cmd}"]
    usage = parser.format_usage()
    action = next(a for a in parser._actions if flag in a.option_strings)
    assert action.choices and "{" + ",".join(action.choices) + "}" in usage.replace("\n", "")
