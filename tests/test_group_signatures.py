"""Person-derived VTs among a CP's neighbours (``group_signatures``): the training group
carries them, the model records them, and bad entries are refused with one line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game import presets
from cyberplayer.game.signature import load as load_signature
from cyberplayer.learn.config import TrainingConfig
from cyberplayer.learn.dqn import training_members


def _config(**flat: object) -> TrainingConfig:
    return TrainingConfig.from_dict(flat)


def test_the_named_neighbours_carry_the_person_and_nobody_else(tmp_path, person_signature):
    sig = person_signature(tmp_path / "p.npz")
    config = _config(group="5,6,6,4", group_signatures=f"VT6={sig}")
    members = training_members(config)
    plain = presets.group("5,6,6,4")
    person = load_signature(sig)
    # Both copies of VT6 carry the person (generated motion equal to the file's), VT5 and
    # the target VT4 keep their built-in signatures.
    want = person.generate(100, np.random.default_rng(0))[0]
    for i in (1, 2):
        got = members[i].signature.generate(100, np.random.default_rng(0))[0]
        np.testing.assert_array_equal(got, want)
    for i in (0, 3):
        assert members[i] == plain[i]
    assert config.game.group_signature_files() == {"VT6": str(sig)}


def test_the_same_file_on_another_neighbour_is_another_calibration_group(
    tmp_path, person_signature
):
    from cyberplayer.learn.dqn import _signatures_key

    sig = person_signature(tmp_path / "p.npz")
    keys = {
        _signatures_key(_config(group="5,6,4", group_signatures=f"VT{k}={sig}")) for k in (5, 6)
    }
    assert len(keys) == 2


@pytest.mark.parametrize(
    ("entry", "match"),
    [
        ("VT5", "give VTk=FILE"),
        ("VT5=", "give VTk=FILE"),
        ("VT9=x.npz", "unknown virtual trainer 'VT9'"),
        ("VT4=FILE", "VT4 is not a neighbour"),
        ("VT6=missing.npz", "file not found"),
    ],
)
def test_bad_entries_are_refused_with_one_line(tmp_path, person_signature, entry, match):
    sig = person_signature(tmp_path / "p.npz")
    entry = entry.replace("FILE", str(sig))
    with pytest.raises(CyberplayerError, match=match):
        _config(group="validation", group_signatures=entry)


def test_train_records_the_neighbours_signatures_and_refuses_a_bad_one(
    cli, tmp_path, person_signature
):
    sig = person_signature(tmp_path / "p.npz")
    out = tmp_path / "cp"
    tiny = [
        "--set",
        "trial_s=3",
        "--set",
        "max_trials=1",
        "--set",
        "min_trials=1",
        "--set",
        "learning_starts=64",
        "--set",
        "anticipation=fixed",
        "--no-progress",
    ]
    # The default training group is VT1, VT2, VT3 and the target VT4.
    r = cli("train", "--set", f"group_signatures=VT1={sig}", "--out", out, *tiny)
    assert r.returncode == 0, r.stderr
    meta = json.loads((out / "meta.json").read_text())
    assert meta["config"]["group_signatures"] == f"VT1={sig}"
    import hashlib

    digest = hashlib.sha256(sig.read_bytes()).hexdigest()
    from cyberplayer.learn.model_io import load_policy

    recorded = load_policy(out / "model.pt").metadata["group_signatures_sha256"]  # type: ignore[attr-defined]
    assert recorded == {"VT1": digest}
    bad = tmp_path / "bad"
    r = cli("train", "--set", "group_signatures=VT1=nowhere.npz", "--out", bad, *tiny)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "file not found" in lines[0]
    assert not bad.exists()


def test_a_member_position_gives_one_copy_a_person_and_a_later_entry_wins(
    tmp_path, person_signature
):
    sig = person_signature(tmp_path / "p.npz")
    rec = sig.with_suffix(".csv")  # the recording the fixture fitted: another signature
    plain = presets.group("5,6,6,4")
    one = training_members(_config(group="5,6,6,4", group_signatures=f"#2={sig}"))
    assert [m == p for m, p in zip(one, plain, strict=True)] == [True, False, True, True]
    # VT6's two copies get the fitted model, then the third member alone the recording.
    config = _config(group="5,6,6,4", group_signatures=f"VT6={sig};#3={rec}")
    both = training_members(config)
    rng = np.random.default_rng
    for i, file in ((1, sig), (2, rec)):
        want = load_signature(file).generate(100, rng(0))[0]
        np.testing.assert_array_equal(both[i].signature.generate(100, rng(0))[0], want)
    assert config.game.group_signature_files() == {"VT6": str(sig), "#3": str(rec)}


@pytest.mark.parametrize(
    ("entry", "match"),
    [
        ("#4=FILE", "#4 is not a neighbour"),
        ("#5=FILE", "member '#5' is not in the group of 4"),
        ("#0=FILE", "member '#0' is not in the group of 4"),
        ("#x=FILE", "member '#x' is not in the group of 4"),
    ],
)
def test_bad_member_positions_are_refused_with_one_line(tmp_path, person_signature, entry, match):
    sig = person_signature(tmp_path / "p.npz")
    with pytest.raises(CyberplayerError, match=match):
        _config(group="5,6,6,4", group_signatures=entry.replace("FILE", str(sig)))


def test_the_command_line_gives_a_member_position_its_own_signature(tmp_path, person_signature):
    import argparse

    from cyberplayer.app.cli import resolve_group

    sig = person_signature(tmp_path / "p.npz")
    args = argparse.Namespace(
        role="joint_improviser",
        matlab_signatures=None,
        preset="all",
        members="5,6,6,4",
        signature=[f"#3={sig}"],
    )
    got = resolve_group(args)
    plain = presets.group("5,6,6,4")
    assert [m == p for m, p in zip(got, plain, strict=True)] == [True, True, False, True]
    args.signature = [f"#7={sig}"]
    with pytest.raises(CyberplayerError, match=r"--signature '#7=.*member '#7' is not in the"):
        resolve_group(args)
