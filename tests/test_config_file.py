"""``--config FILE.toml``: the same keys as the flags, flags override, options recorded."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest

from cyberplayer.app.main import _parse, build_parser, main
from cyberplayer.app.parsing import command_parser as _command_parser
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.io.config_file import apply_config, load_config, to_toml

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


@pytest.mark.parametrize("name", sorted(p.name for p in EXAMPLES.glob("*.toml")))
def test_every_example_file_is_valid_for_its_command(name):
    command = name.removesuffix(".toml").split("_")[0]
    if command == "sweep":  # a sweep's SPEC.toml (cyberplayer sweep SPEC), not a --config file
        from cyberplayer.app.sweep import load_spec

        assert load_spec(EXAMPLES / name).cells
        return
    if command == "protocol":  # an experiment protocol (serve --protocol FILE), not --config
        from cyberplayer.app.live.protocol import load_protocol

        assert load_protocol(EXAMPLES / name).rooms
        return
    found = _command_parser(build_parser(), [command])
    assert found is not None and found[0] == command
    table = load_config(EXAMPLES / name)
    assert table, "an example file with no options"
    apply_config(found[1], table, name, command)  # raises on any unknown key or bad value


def test_simulate_from_a_file_flags_override_and_options_recorded(tmp_path, capsys):
    cfg = _write(
        tmp_path / "sim.toml",
        f'duration = 1.5\ntrials = 2\nseed = 5\nout = "{tmp_path / "a"}"\nno-progress = true\n',
    )
    assert main(["simulate", "--config", str(cfg), "--seed", "6"]) == 0
    meta = json.loads((tmp_path / "a" / "meta.json").read_text())
    inv = meta["provenance"]["invocation"]
    assert inv["command"] == "simulate" and inv["config_file"] == str(cfg)
    opts = inv["options"]
    assert (opts["duration"], opts["trials"], opts["seed"]) == (1.5, 2, 6)
    assert opts["no-progress"] is True
    assert meta["config"]["seed"] == 6 and meta["config"]["n_trials"] == 2

    # The recorded options are a configuration file that repeats the run exactly, in a
    # place given anew: where the first run wrote is not in it.
    text = to_toml(opts)
    assert "out" not in tomllib.loads(text)
    assert tomllib.loads(to_toml(opts, keep_places=True))["out"] == str(tmp_path / "a")
    again = _write(tmp_path / "again.toml", text)
    assert main(["simulate", "--config", str(again), "--out", str(tmp_path / "b")]) == 0
    a = (tmp_path / "a" / "trajectories.csv").read_bytes()
    assert a == (tmp_path / "b" / "trajectories.csv").read_bytes()
    capsys.readouterr()


def test_set_table_and_switches_become_flags(tmp_path):
    cfg = _write(
        tmp_path / "t.toml",
        f'out = "{tmp_path / "m"}"\nforce = true\n'
        "max-trials = 3\n[set]\nlr = 3e-4\ndouble_dqn = false\n"
        "hidden = [64, 64]\n",
    )
    args = _parse(["train", "--config", str(cfg), "--set", "lr=1e-3", "--max-trials", "7"])
    assert args.force is True and args.max_trials == 7 and args.out == tmp_path / "m"
    assert args.set == ["lr=0.0003", "double_dqn=false", "hidden=64,64", "lr=1e-3"]
    from cyberplayer.learn.dqn import parse_overrides

    over = parse_overrides(args.set)  # the flag, given last, wins
    assert over["lr"] == 1e-3 and over["double_dqn"] is False and over["hidden"] == (64, 64)


def test_a_required_flag_can_come_from_the_file(tmp_path):
    cfg = _write(tmp_path / "v.toml", f'out = "{tmp_path / "v"}"\ntrials = 2\n')
    args = _parse(["validate", "--config", str(cfg)])
    assert args.out == tmp_path / "v" and args.trials == 2
    with pytest.raises(SystemExit):  # without the file --out is still required
        _parse(["validate", "--trials", "2"])


def test_nested_command_takes_a_file(tmp_path):
    cfg = _write(tmp_path / "f.toml", "states = 16\n")
    found = _command_parser(build_parser(), ["signature", "fit", "x.csv"])
    assert found is not None and found[0] == "signature fit"
    apply_config(found[1], load_config(cfg), "f.toml", found[0])


BAD = [
    ("trails = 3\n", "'trails' is not an option of cyberplayer simulate"),
    ('trials = "3"\n', "trials = '3': expected a whole number"),
    ("trials = 2.5\n", "expected a whole number"),
    ("trials = true\n", "expected a whole number"),
    ("trials = 0\n", "must be at least 1"),
    ('duration = "long"\n', "expected a number"),
    ("group = 4\n", "expected a string"),
    ("force = 1\n", "expected true or false"),
    ("signature = 3\n", "expected a list of strings"),
    ("trials = [\n", "is not valid TOML"),
    ("\xff\n", "not UTF-8"),
]


@pytest.mark.parametrize("text, words", BAD, ids=[b[1][:30] for b in BAD])
def test_bad_config_file_is_one_line_exit_2_nothing_written(tmp_path, capsys, text, words):
    cfg = tmp_path / "bad.toml"
    cfg.write_bytes(text.encode("latin-1"))
    out = tmp_path / "out"
    assert main(["simulate", "--config", str(cfg), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err
    assert not out.exists()


def test_bad_choice_and_missing_file(tmp_path, capsys):
    cfg = _write(tmp_path / "m.toml", 'mode = "sideways"\n')
    assert main(["validate", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    assert "choose one of shadow, closed_loop" in capsys.readouterr().err
    assert main(["validate", "--config", str(tmp_path / "none.toml"), "--out", "x"]) == 2
    assert "not found" in capsys.readouterr().err
    assert main(["--config", str(cfg)]) == 2
    assert "--config goes after a command" in capsys.readouterr().err
    with pytest.raises(CyberplayerError, match="needs a FILE"):
        _parse(["simulate", "--config"])


def test_to_toml_round_trips_awkward_values():
    opts = {
        "name": 'a "b"\n\tc\\d\x01é',
        "n": 3,
        "x": 0.1,
        "flag": False,
        "list": ["p,q", "r"],
        "plot-trial": 0,
    }
    assert tomllib.loads(to_toml(opts)) == opts
    places = {"out": "/r", "tensorboard": "/tb", "force": True, "resume": True}
    assert tomllib.loads(to_toml({**opts, **places})) == opts
    assert tomllib.loads(to_toml(places, keep_places=True)) == places


def test_an_old_key_of_a_renamed_flag_still_configures_with_a_warning(tmp_path, capsys):
    # simulate's group was --preset before --group: a file of the earlier version still runs.
    cfg = _write(tmp_path / "old.toml", 'preset = "training"\nduration = 1.5\nno-progress = true\n')
    out = tmp_path / "run"
    assert main(["simulate", "--config", str(cfg), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning: preset is deprecated here; use group" in err
    meta = json.loads((out / "meta.json").read_text())
    assert meta["provenance"]["invocation"]["options"]["group"] == "training"
