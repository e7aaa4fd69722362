"""Training over mixed groups (the ``groups`` key; docs/lab/group-size.md, "One CP for
groups of 4, 7 and 16"): a trial's group drawn from the list by its own generator, each
sample imitated with its group's gain, bad entries refused in one line, and the
validation of such a CP in its smallest training group."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from cyberplayer.core.errors import CyberplayerError

G16 = "1*2,2*2,3*2,5*3,6*3,7*3,4"
GROUPS = f"5,6,7,4@1.02;all@0.98;{G16}@1.01"


def _config(**over: object):
    from cyberplayer.learn import preset

    flat = dict(
        max_neighbours=15,
        group="5,6,7,4",
        groups=GROUPS,
        max_trials=3,
        min_trials=3,
        trial_s=1.0,
        batch_size=8,
        learning_starts=8,
    )
    flat.update(over)
    return preset("closed_loop", **flat)


def test_a_trials_group_is_drawn_from_the_seed_and_the_trial_alone() -> None:
    from cyberplayer.learn.dqn import trial_group

    a = [trial_group(7, t, 3) for t in range(3000)]
    assert a == [trial_group(7, t, 3) for t in range(3000)]  # same seed, same sequence
    assert a != [trial_group(8, t, 3) for t in range(3000)]
    # Uniform: each of three groups within 5 sd of 1000 (binomial sd 25.8).
    counts = np.bincount(a, minlength=3)
    assert counts.sum() == 3000 and np.all(np.abs(counts - 1000) < 130), counts
    # Trial 41's group does not depend on the trials drawn before it.
    assert trial_group(7, 41, 3) == a[41]
    assert {trial_group(7, t, 1) for t in range(50)} == {0}  # one group: no draw


def test_the_groups_key_parses_to_groups_with_their_gains() -> None:
    cfg = _config(groups=f"5,6,7,4@1.02;all;{G16}@1.01", imitation_signature_gain=0.97)
    got = [(len(g), g.target_vt, gain) for g, gain in cfg.training_groups()]
    # An entry without @GAIN takes imitation_signature_gain.
    assert got == [(4, 4, 1.02), (7, 4, 0.97), (16, 4, 1.01)]
    assert cfg.replace(groups="").training_groups()[0][1] == 0.97
    assert [len(g) for g, _ in cfg.replace(groups="").training_groups()] == [4]


def test_each_trial_plays_its_group_and_each_sample_is_imitated_with_its_gain() -> None:
    from cyberplayer.learn.dqn import DQNTrainer, trial_group
    from cyberplayer.learn.imitation import expert_scores

    tr = DQNTrainer(_config(max_trials=4, min_trials=4), seed=5)
    # The experts are VT4's law with theta_s times each group's gain.
    theta = tr.games[0].members[-1].params.theta_s
    assert [e.params.theta_s for e in tr.experts] == pytest.approx(
        [theta * 1.02, theta * 0.98, theta * 1.01]
    )
    tr.train()
    drawn = [trial_group(5, t, 3) for t in range(4)]
    assert [lg.group for lg in tr.logs] == drawn
    assert tr.logs[0].row(15)["group"] == drawn[0]
    # Every sample of the buffer is marked with its trial's group, in play order.
    steps = [lg.steps for lg in tr.logs]
    marks = np.repeat(drawn, steps)
    assert np.array_equal(tr.sample_group[: len(tr.buffer)], marks)
    idx = np.arange(len(tr.buffer))
    obs = tr.buffer.take(idx).obs
    want = np.concatenate(
        [expert_scores(tr.experts[g], obs[marks == g], tr.actions) for g in sorted(set(drawn))]
    )
    order = np.argsort(marks, kind="stable")
    assert np.array_equal(tr.imitation_targets(idx, obs)[order], want)
    meta = tr.metadata()["trained_groups"]
    assert [(m["players"], m["signature_gain"]) for m in meta] == [(4, 1.02), (7, 0.98), (16, 1.01)]


def test_training_over_mixed_groups_is_reproducible_and_resumes_exactly(tmp_path) -> None:
    from cyberplayer.learn.dqn import DQNTrainer

    cfg = _config()
    a = DQNTrainer(cfg, seed=2)
    a.train()
    b = DQNTrainer(cfg, seed=2)
    b.train(max_trials=2)
    b.save_checkpoint(tmp_path / "c.npz")
    c = DQNTrainer.from_checkpoint(tmp_path / "c.npz")
    assert np.array_equal(c.sample_group, b.sample_group)
    c.train()
    for x, y in zip(a.learner.online.copy_arrays(), c.learner.online.copy_arrays(), strict=True):
        assert np.array_equal(x, y)
    assert [lg.group for lg in a.logs] == [lg.group for lg in c.logs]


@pytest.mark.parametrize(
    ("over", "match"),
    [
        ({"groups": "5,6,7@1.0"}, "does not end with the target VT4"),
        ({"groups": f"5,6,7,4;{G16}", "max_neighbours": 6}, "max_neighbours=6 is too small"),
        ({"groups": "5,6,7,4@x"}, "the gain after '@' must be a number in (0, 10]"),
        ({"groups": "5,6,7,4@0"}, "the gain after '@' must be a number in (0, 10]"),
        ({"groups": "5,6,9,4"}, "unknown virtual trainer"),
        ({"groups": "5,6,7,4;;all"}, "groups: empty entry"),
    ],
)
def test_bad_groups_are_refused_in_one_line(over, match) -> None:
    with pytest.raises(CyberplayerError, match=match.replace("(", r"\(").replace(")", r"\)")):
        _config(**over)


def test_gains_of_groups_need_imitation() -> None:
    from cyberplayer.learn import preset

    with pytest.raises(CyberplayerError, match="need imitation"):
        preset("paper", max_neighbours=15, group="5,6,7,4", groups=GROUPS)


def test_train_refuses_bad_groups_with_exit_2_and_writes_nothing(cli, tmp_path) -> None:
    out = tmp_path / "out"
    r = cli(
        "train",
        "--preset",
        "closed_loop",
        "--set",
        "max_neighbours=6",
        "--set",
        f"groups=5,6,7,4;{G16}",
        "--out",
        out,
    )
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "max_neighbours=6 is too small" in lines[0], r.stderr
    assert not out.exists()


def test_a_cp_trained_over_mixed_groups_is_validated_in_its_smallest_group() -> None:
    from cyberplayer.evaluation.validation import smallest_group

    plain = SimpleNamespace(max_neighbours=15, metadata={})
    mixed = SimpleNamespace(
        max_neighbours=15,
        metadata={"trained_groups": [{"players": 16}, {"players": 4}, {"players": 7}]},
    )
    assert smallest_group(plain) == 16
    assert smallest_group(mixed) == 4


def test_the_paper_groups_of_each_size_hold_the_target_last() -> None:
    from cyberplayer.pipelines.target import parse_target, size_members

    vt4, vt2 = parse_target("VT4"), parse_target("VT2")
    assert [size_members(vt4, n) for n in (4, 7, 16)] == [
        "5,6,7,4",
        "1,2,3,5,6,7,4",
        ",".join(["1"] * 2 + ["2"] * 2 + ["3"] * 2 + ["5"] * 3 + ["6"] * 3 + ["7"] * 3 + ["4"]),
    ]
    assert size_members(vt2, 16).endswith(",7,7,7,2") and size_members(vt2, 4) == "1,3,4,2"


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--target", "VT4", "--group-sizes", "4,5"], "unknown group size '5'"),
        (["--target", "VT4", "--group-sizes", "4,4"], "names 4 twice"),
        (["--target", "VT4", "--group-sizes", "7"], "give two sizes or more"),
        (["--target", "VT4", "--group-sizes", "4,16", "--mode", "shadow"], "closed-loop CP only"),
        (["--target", "VT4", "--group-sizes", "4,7", "--group", "all"], "does not go with --group"),
        (
            ["--target", "VT4", "--group-sizes", "4,16", "--set", "max_neighbours=6"],
            "max_neighbours=6 is too small",
        ),
        (["--group-sizes", "4,7"], "--group-sizes needs --target"),
    ],
)
def test_bad_group_sizes_are_one_line_exit_2(cli, tmp_path, args, message) -> None:
    out = tmp_path / "run"
    r = cli("train", *args, "--out", out)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], r.stderr
    assert not out.exists()


def test_a_tiny_mixed_size_run_calibrates_trains_and_assesses_every_size(
    tmp_path, monkeypatch
) -> None:
    """The --group-sizes pipeline at toy sizes: a calibration per size, one training over
    the groups with their gains, the CP (15 slots) assessed in each size."""
    import json

    from cyberplayer.learn.model_io import load_policy
    from cyberplayer.pipelines import calibration as cal_mod
    from cyberplayer.pipelines.target import train_target

    monkeypatch.setattr(cal_mod, "MAX_CANDIDATES", 1)
    out = tmp_path / "run"
    run = train_target(
        "VT4",
        out,
        group_sizes=(4, 16),
        seed=1,
        blocks=1,
        calibration_blocks=1,
        overrides={"max_trials": 4},
        workers=1,
        progress=False,
        trials=4,
        duration_s=10.0,
    )
    assert list(run.runs) == ["4 players", "16 players"]
    meta = load_policy(out / "model.pt").metadata
    assert meta["max_neighbours"] == 15 and meta["group"] == "5,6,7,4"
    assert [g["players"] for g in meta["trained_groups"]] == [4, 16]
    assert meta["config"]["groups"] == (
        f"5,6,7,4@{meta['calibration']['4']['chosen']['gain']:g};"
        f"{meta['group_sizes']['16']}@{meta['calibration']['16']['chosen']['gain']:g}"
    )
    for n in (4, 16):
        assert (out / "calibration" / str(n) / "calibration.csv").is_file()
        assert (out / "assess" / str(n) / "report.md").is_file()
        assert (out / "assess_law" / str(n) / "report.md").is_file()
    verdict = json.loads((out / "verdict.json").read_text())
    assert set(verdict["sizes"]) == {"4", "16"}
    assert verdict["sizes"]["4"]["group"] == "5,6,7,4"
    assert (out / "report.md").read_text().startswith("The closed-loop CP is")
