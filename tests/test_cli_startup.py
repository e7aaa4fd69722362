"""The command line answers at once: ``--help``, ``--version`` and every command's
``--help`` import neither PyTorch nor SciPy nor Numba, since each command builds only its
own parser (cyberplayer.app.commands) from light modules of constants."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pytest

from cyberplayer.app.commands import COMMANDS
from cyberplayer.app.main import build_parser, chosen_command, main
from cyberplayer.core import version

HEAVY = ("torch", "scipy", "numba")

#: Every help a new user asks for first.
HELPS = [["--help"], ["--version"], *([name, "--help"] for name in COMMANDS)]
HELPS += [["signature", "fit", "--help"], ["signature", "compare", "--help"]]


def test_help_and_version_import_no_heavy_library() -> None:
    script = (
        "import json, sys\n"
        "from cyberplayer.app.main import main\n"
        "for argv in json.loads(sys.argv[1]):\n"
        "    try:\n"
        "        main(argv)\n"
        "    except SystemExit as exc:\n"
        "        assert exc.code == 0, (argv, exc.code)\n"
        f"print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", script, json.dumps(HELPS)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "usage: cyberplayer train" in out and "cyberplayer 0" in out  # the helps ran
    assert json.loads(out.strip().splitlines()[-1]) == []


def _sub_parsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


@pytest.mark.parametrize("name", list(COMMANDS))
def test_a_command_alone_parses_and_helps_as_the_whole_parser(name: str) -> None:
    whole, alone = _sub_parsers(build_parser())[name], _sub_parsers(build_parser(name))[name]
    assert alone.format_help() == whole.format_help()
    assert [a.dest for a in alone._actions] == [a.dest for a in whole._actions]


def test_the_top_level_help_lists_every_command_from_the_table() -> None:
    light = build_parser(None).format_help()
    assert light == build_parser().format_help()
    for name, entry in COMMANDS.items():
        assert name in light and entry.help.split()[0] in light


@pytest.mark.parametrize(
    "argv, command",
    [
        (["train", "--out", "x"], "train"),
        (["--config", "train.toml", "train"], "train"),  # --config's value is no command
        (["signature", "fit", "a.csv"], "signature"),
        (["--version"], None),
        ([], None),
        (["trian", "--out", "x"], None),
    ],
)
def test_the_chosen_command(argv: list[str], command: str | None) -> None:
    assert chosen_command(argv) == command


def test_an_unknown_command_is_one_error_line_naming_the_commands(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["trian", "--out", "x"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "invalid choice: 'trian'" in err and "train" in err


def test_the_preset_table_is_the_presets() -> None:
    from cyberplayer.learn.config import PRESETS
    from cyberplayer.learn.preset_names import PRESET_ALGORITHMS, PRESET_HELP

    assert list(PRESETS) == list(PRESET_ALGORITHMS) == list(PRESET_HELP)
    assert {k: c.algorithm for k, c in PRESETS.items()} == PRESET_ALGORITHMS


def test_the_version_is_read_from_the_metadata_file(tmp_path: Path) -> None:
    (tmp_path / "cyberplayer_extras-9.9.dist-info").mkdir()  # another package
    (tmp_path / "cyberplayer-extras-9.9.dist-info").mkdir()
    info = tmp_path / "cyberplayer-1.2.3.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.4\nName: cyberplayer\nVersion: 1.2.3\n")
    assert version._metadata_version([str(tmp_path / "missing"), str(tmp_path)]) == "1.2.3"
    assert version._metadata_version([str(tmp_path / "missing")]) is None
    from importlib.metadata import version as metadata_version

    assert version.__version__ == metadata_version("cyberplayer")
