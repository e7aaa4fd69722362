"""docs/cli.md is what the parsers and docs/cli-notes/ give now (cyberplayer.app.reference)."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from cyberplayer.app import reference
from cyberplayer.app.main import build_parser
from cyberplayer.core.errors import CyberplayerError

ROOT = Path(__file__).resolve().parent.parent
CLI_MD = ROOT / "docs" / "cli.md"


def test_the_committed_reference_is_up_to_date() -> None:
    committed = CLI_MD.read_text(encoding="utf-8") if CLI_MD.exists() else ""
    assert committed == reference.render(), (
        f"docs/cli.md differs from what the parsers and docs/cli-notes/ give now: "
        f"regenerate it with {reference.REGENERATE}"
    )


def test_every_command_and_option_is_in_the_reference() -> None:
    text = reference.render()
    for name, parser in reference.commands(build_parser()):
        title = f"cyberplayer {name}".strip()
        level = "#" * (2 + max(0, name.count(" ")))
        assert f"\n{level} {title}\n" in text, title
        for action in parser._actions:
            for flag in action.option_strings:
                assert f"`{flag}" in text or f", {flag}" in text, (title, flag)
    assert "\n### cyberplayer signature fit\n" in text  # a sub-sub-command


def _toy_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="toy", description="A toy command.")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run it", description="Run the toy.")
    run.add_argument("input", help="the file to read")
    run.add_argument("--mode", choices=["a", "b"], default="a", help="a|b (default %(default)s)")
    run.add_argument("--rate", type=float, default=0.5, metavar="R", help="rate *per* step")
    run.add_argument("--out", required=True, help="output folder")
    run.add_argument("--force", action="store_true", help="replace --out")
    run.add_argument("--tag", action="append", default=[], help="repeatable")
    run.add_argument("--hidden", help=argparse.SUPPRESS)
    return parser


def test_a_toy_parser_renders_as_known() -> None:
    text = reference.render(_toy_parser(), {"run": "### Outputs\n\n`out/x.csv`"})
    assert "| [`toy run`](#toy-run) | run it |" in text
    section = text[text.index("\n## toy run\n") :]
    assert section == (
        "\n## toy run\n\nRun the toy.\n\n```\n"
        "toy run [-h] [--mode {a,b}] [--rate R] --out OUT [--force] [--tag TAG] input\n"
        "```\n\n"
        "| option | default | meaning |\n"
        "| --- | --- | --- |\n"
        "| `-h, --help` |  | show this help message and exit |\n"
        "| `input` | required | the file to read |\n"
        "| `--mode {a,b}` | a | a\\|b (default a) |\n"
        "| `--rate R` | 0.5 | rate \\*per\\* step |\n"
        "| `--out OUT` | required | output folder |\n"
        "| `--force` | off | replace --out |\n"
        "| `--tag TAG` | none | repeatable |\n"
        "\n### Outputs\n\n`out/x.csv`\n"
    )


def test_a_note_for_no_command_is_refused() -> None:
    with pytest.raises(CyberplayerError, match=r"notes for no command: sim\.md"):
        reference.render(_toy_parser(), {"sim": "typo of a command name"})


def test_the_generator_writes_the_file_and_refuses_bad_input(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "cli.md"
    assert reference.main(["--out", str(out)]) == 0
    assert out.read_text(encoding="utf-8") == reference.render()
    assert reference.main(["--notes", str(tmp_path / "absent"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: the notes folder") and err.count("\n") == 1
    assert reference.main(["--out", str(tmp_path / "no" / "cli.md")]) == 2
    assert not (tmp_path / "no").exists()
