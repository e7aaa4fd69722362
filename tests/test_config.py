"""Every training configuration field has a stated range, checked before any work starts."""

from __future__ import annotations

from pathlib import Path

import pytest

from cyberplayer.app.main import main
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.learn.dqn import preset

# (--set item, the words of the one-line error)
BAD = [
    ("checkpoint_every=0", "checkpoint_every must be a whole number in [1,"),
    ("hidden=0", "hidden must be 1 to 8 layer sizes"),
    ("hidden=-3", "hidden must be 1 to 8 layer sizes"),
    ("epsilon_start=5", "epsilon_start must be a number in [0, 1]"),
    ("epsilon_min=-1", "epsilon_min must be a number in [0, 1]"),
    ("epsilon_decay=nan", "epsilon_decay must be a number"),
    ("momentum=nan", "momentum must be a number"),
    ("stop_rms_gap=nan", "stop_rms_gap must be a number"),
    ("learning_starts=-5", "learning_starts must be a whole number"),
    ("target_lead=100000", "target_lead must be a whole number"),
    ("signature_lead=1000000000", "signature_lead must be a whole number"),
    ("batch_size=1000000000", "batch_size must be a whole number in [1, 4096]"),
    ("trial_s=0.01", "trial_s must be a number in [1, 600]"),
    ("gamma=1", "gamma must be a number in (0, 1)"),
    ("lr=0", "lr must be a number in (0, 1e+06)"),
    ("group=nobody", "unknown group 'nobody'"),
    ("topology=custom", "unknown topology 'custom'"),
    ("algorithm=genetic", "unknown algorithm 'genetic'; choose one of imitation, dqn"),
    ("algorithm=dqn", "need imitation (algorithm=imitation"),
    ("signature_training=target", "expected KEY=VALUE with KEY one of"),
    ("target_degrees=often", "unknown target_degrees 'often'"),
    ("imitation_trials=5", "is a Q-learning warm start"),
]


@pytest.mark.parametrize(("item", "words"), BAD)
def test_train_refuses_each_out_of_range_field(
    item: str, words: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    status = main(["train", "--out", str(out), "--set", item, "--no-progress"])
    err = capsys.readouterr().err
    assert status == 2
    assert err.startswith("error: ") and words in err and err.count("\n") == 1
    assert not out.exists()


def test_ranges_that_depend_on_each_other() -> None:
    with pytest.raises(CyberplayerError, match=r"epsilon_min .* must not exceed epsilon_start"):
        preset("dqn_signature", epsilon_start=0.5, epsilon_min=0.9)
    with pytest.raises(CyberplayerError, match=r"batch_size .* must not exceed buffer_size"):
        preset("dqn_signature", batch_size=64, buffer_size=32)
    with pytest.raises(CyberplayerError, match="target_degrees='uniform' needs a random"):
        preset("dqn_signature", target_degrees="uniform", topology="complete")
    with pytest.raises(CyberplayerError, match="below the trial's 510 samples"):
        preset("dqn_signature", target_lead=510)
    # The presets themselves are valid, and so are the bounds.
    assert preset("paper").learner.lr == pytest.approx(0.1)
    assert preset("dqn_signature", target_lead=509, epsilon_min=1.0).game.target_lead == 509


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--out", "X", "--seed", "-1"],
        ["train", "--out", "X", "--seed", "-1"],
        ["validate", "--out", "X", "--seed", "-1"],
        ["reproduce", "--out", "X", "--seed", "-1"],
        ["serve", "--seed", "-1"],
    ],
)
def test_a_negative_seed_is_refused(
    argv: list[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "argument --seed: must be >= 0, got -1" in capsys.readouterr().err
    assert not (tmp_path / "X").exists()


def test_reproduce_quick_keeps_the_users_trial_cap() -> None:
    from cyberplayer.pipelines.workflows import QUICK_TRIALS, reproduce_config

    # The user's max_trials wins over --quick (it used to be overwritten with 400).
    assert (
        reproduce_config("dqn_signature", {"max_trials": 40}, quick=True).learner.max_trials == 40
    )
    # --quick caps a larger budget, and leaves a smaller one (the default method's 300) alone.
    assert reproduce_config("dqn_signature", None, quick=True).learner.max_trials == QUICK_TRIALS
    default = reproduce_config(None, None, quick=False).learner.max_trials
    assert default < QUICK_TRIALS
    assert reproduce_config(None, None, quick=True).learner.max_trials == default
