"""Group-size bad input (one line, exit 2, nothing written): a validation group too small
for the CP's neighbour slots, a fixed graph giving the target more neighbours than the
CP's slots, an unknown VT in --members."""

from __future__ import annotations

import pytest


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (("--members", "5,4"), "at least 4 players"),
        (("--members", "5,6,4", "--mode", "closed_loop"), "this group has 3"),
        (("--group", "all", "--topology", "complete"), "use max_neighbours >= 6"),
        (("--members", "5,6,VT8,4"), "unknown virtual trainer 'VT8'"),
    ],
)
def test_validate_refuses_groups_that_do_not_fit_the_cp(cli, tmp_path, args, match) -> None:
    out = tmp_path / "out"
    r = cli("validate", *args, "--trials", "2", "--duration", "10", "--out", out)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and match in lines[0], r.stderr
    assert not out.exists()


@pytest.mark.parametrize(
    ("group", "match"),
    [
        ("5,9,4", "unknown virtual trainer '9'"),
        ("5*x,4", "the count after '*' must be a positive integer"),
        ("nobody", "unknown group 'nobody'"),
    ],
)
def test_train_refuses_a_bad_members_list(cli, tmp_path, group, match) -> None:
    out = tmp_path / "out"
    r = cli("train", "--set", f"group={group}", "--max-trials", "1", "--out", out)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and match in lines[0], r.stderr
    assert not out.exists()


def test_a_cp_trains_in_a_group_given_as_a_members_list() -> None:
    from cyberplayer.learn import DQNTrainer, preset

    # Nine players, VT4 last, eight neighbour slots: the trainer's game is that group.
    cfg = preset(
        "closed_loop",
        group="1*2,5*3,6*3,4",
        max_neighbours=8,
        imitation_trials=1,
        max_trials=1,
        min_trials=0,
        trial_s=3.0,
    )
    tr = DQNTrainer(cfg, seed=3)
    assert [m.name for m in tr.game.members] == ["VT1"] * 2 + ["VT5"] * 3 + ["VT6"] * 3 + ["VT4"]
    assert tr.game.target == 8
    log = tr.run_trial()
    from cyberplayer.core.constants import n_steps

    assert log.steps == n_steps(3.0) - 1 and 1 <= log.n_neighbours <= 8


def test_assess_applies_the_group_size_rules_of_validate(cli, tmp_path) -> None:
    # Too small a group, and a fixed graph giving the target too many neighbours: refused
    # with one line, nothing written.
    refused = [
        (("--members", "5,4"), "at least 4 players"),
        (("--group", "all", "--topology", "complete"), "max_neighbours >= 6"),
    ]
    for args, match in refused:
        out = tmp_path / "refused"
        r = cli(
            "assess",
            *args,
            "--blocks",
            "1",
            "--trials",
            "2",
            "--duration",
            "10",
            "--modes",
            "shadow",
            "--out",
            out,
        )
        assert r.returncode == 2, (r.stdout, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and match in lines[0], r.stderr
        assert not out.exists()
    # A random graph in a group of seven is redrawn until the 3-slot CP's target has at
    # most 3 neighbours, as in validate.
    out = tmp_path / "ok"
    r = cli(
        "assess",
        "--group",
        "all",
        "--blocks",
        "1",
        "--trials",
        "3",
        "--duration",
        "10",
        "--modes",
        "shadow",
        "--out",
        out,
    )
    assert r.returncode == 0, r.stderr
    summary = __import__("json").loads((out / "summary.json").read_text())
    assert summary["modes"]["shadow"]["equivalence"]["rms"]["n"] <= 3
