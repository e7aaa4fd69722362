"""The training configuration: one algorithm field, parts by concern, flat keys that read
every earlier file, and the files of version 0.1 (before the split) still load.

``tests/data/v01_closed_loop/`` and ``tests/data/v01_default/`` were written by the code
before the split (commit 4060023), with small networks (``hidden=8``) so that they stay a
few KB:

    cyberplayer train --preset closed_loop --max-trials 2 --seed 0 --set trial_s=3 \\
        --set learning_starts=64 --set buffer_size=256 --set hidden=8 --no-progress --out X
    cyberplayer train --preset default --max-trials 2 --seed 0 --set trial_s=3 \\
        --set learning_starts=64 --set buffer_size=256 --set hidden=8 \\
        --set anticipation=fixed --set checkpoint_every=2 --no-progress --out Y
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cyberplayer.app.cli import commands_parser
from cyberplayer.app.main import main
from cyberplayer.app.parsing import parse
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.learn.config import (
    DEFAULT_PRESET,
    DELETED_KEYS,
    FLAT_KEYS,
    PRESETS,
    TrainingConfig,
    model_algorithm,
    parse_overrides,
    preset,
)
from cyberplayer.learn.dqn import DQNTrainer
from cyberplayer.learn.model_io import load_policy
from cyberplayer.pipelines.workflows import policy_info

DATA = Path(__file__).parent / "data"
OLD_IMITATION = DATA / "v01_closed_loop"
OLD_DQN = DATA / "v01_default"
#: The overrides both old files were trained with.
SMALL = {"trial_s": 3.0, "learning_starts": 64, "buffer_size": 256, "hidden": (8,)}


def _weights(policy: Any) -> list[np.ndarray]:
    return [*policy.weights, *policy.biases]


def _old_config(folder: Path) -> dict[str, Any]:
    return dict(json.loads((folder / "meta.json").read_text())["config"])


def test_every_preset_round_trips_through_its_flat_keys() -> None:
    for name, config in PRESETS.items():
        flat = config.to_dict()
        assert TrainingConfig.from_dict(flat) == config, name
        assert set(flat) == {"preset", "algorithm", *FLAT_KEYS}
        assert set(parse_overrides([f"{k}=1" for k in ("max_trials", "lr")])) == {
            "max_trials",
            "lr",
        }
    # The resolved imitation count is recorded: every trial of an imitation run imitates.
    assert PRESETS["closed_loop"].to_dict()["imitation_trials"] == 300
    assert PRESETS["closed_loop"].imitation.trials == 0
    assert PRESETS["paper"].to_dict()["imitation_trials"] == 0


def test_the_default_is_imitation_in_closed_loop_and_the_paper_is_dqn() -> None:
    assert DEFAULT_PRESET == "closed_loop"
    default = preset(DEFAULT_PRESET)
    assert (default.algorithm, default.game.mode) == ("imitation", "closed_loop")
    assert default.imitation.signature_gain == 1.02 and default.learner.max_trials == 300
    assert preset("paper").algorithm == "dqn" and preset("dqn_signature").algorithm == "dqn"
    assert preset("shadow").algorithm == "imitation"
    # The old name of the Q-learning preset still works, with a DeprecationWarning.
    with pytest.warns(DeprecationWarning, match="'default' is now called 'dqn_signature'"):
        assert preset("default") == preset("dqn_signature")
    # A longer imitation run imitates on every trial.
    assert preset(DEFAULT_PRESET, max_trials=600).imitation_trials() == 600


def test_the_algorithm_and_its_options_are_checked_together() -> None:
    with pytest.raises(CyberplayerError, match="unknown algorithm 'sgd'"):
        preset("paper", algorithm="sgd")
    with pytest.raises(CyberplayerError, match="need imitation"):
        preset("closed_loop", algorithm="dqn")  # its signature gain is imitation's
    with pytest.raises(CyberplayerError, match="set algorithm=imitation"):
        preset("paper", imitation_trials=1500)
    with pytest.raises(CyberplayerError, match="is a Q-learning warm start"):
        preset("closed_loop", imitation_trials=100)
    warm = preset("dqn_signature", imitation_trials=5, signature_lead=0)
    assert warm.algorithm == "dqn" and warm.imitation_trials() == 5
    assert warm.describe().endswith("after 5 trials of imitation")


def test_an_old_file_without_the_algorithm_is_described_by_its_imitation_trials() -> None:
    old = {k: v for k, v in _old_config(OLD_DQN).items()}
    assert "algorithm" not in old and "signature_training" in old  # a 0.1 file
    assert TrainingConfig.from_dict(old).algorithm == "dqn"
    assert TrainingConfig.from_dict({**old, "imitation_trials": 1}).algorithm == "dqn"
    old_cl = _old_config(OLD_IMITATION)
    assert (old_cl["imitation_trials"], old_cl["max_trials"]) == (300, 2)
    config = TrainingConfig.from_dict(old_cl)
    assert config.algorithm == "imitation" and config.imitation_trials() == 2
    assert config.imitation.signature_gain == 1.02 and config.game.mode == "closed_loop"


@pytest.mark.parametrize(
    ("key", "value"),
    [("signature_training", "target"), ("imitation_extrapolation_by_count", "1,2,3")],
)
def test_a_deleted_option_loads_at_its_neutral_value_only(key: str, value: str) -> None:
    old = _old_config(OLD_IMITATION)
    assert old[key] == DELETED_KEYS[key]  # the 0.1 file records it, neutral
    TrainingConfig.from_dict(old)
    with pytest.raises(CyberplayerError, match=f"{key}='{value}' is no longer supported") as exc:
        TrainingConfig.from_dict({**old, key: value})
    assert "\n" not in str(exc.value)
    with pytest.raises(CyberplayerError, match="unknown configuration keys: bogus"):
        TrainingConfig.from_dict({**old, "bogus": 1})


def test_a_model_of_version_01_loads_says_imitation_and_retrains_identically() -> None:
    old = load_policy(OLD_IMITATION / "model.pt")
    assert model_algorithm(old.metadata) == (
        "imitation",
        "imitation of the target VT's control law at the states the CP visits",
    )
    info = policy_info(old, "old.pt")
    assert info["algorithm"] == "imitation"
    # The same run today: the same weights, tensor for tensor.
    tr = DQNTrainer(preset("closed_loop", **SMALL, max_trials=2), seed=0)
    tr.train()
    for a, b in zip(_weights(tr.policy()), _weights(old), strict=True):
        np.testing.assert_array_equal(a, b)
    assert tr.metadata()["algorithm"] == "imitation"


def test_a_checkpoint_of_version_01_resumes_exactly(tmp_path: Path) -> None:
    old = load_policy(OLD_DQN / "model.pt")
    assert model_algorithm(old.metadata) == ("dqn", "deep Q-learning on the paper's reward")
    config = preset(
        "dqn_signature", **SMALL, anticipation="fixed", checkpoint_every=2, max_trials=3
    )
    shutil.copy(OLD_DQN / "checkpoint.npz", tmp_path / "checkpoint.npz")
    resumed = DQNTrainer.from_checkpoint(tmp_path / "checkpoint.npz", max_trials=3)
    assert resumed.trial == 2 and resumed.config.preset == "default"  # its name then
    assert resumed.config.replace(preset="dqn_signature") == config
    resumed.train()
    fresh = DQNTrainer(config, seed=0)
    fresh.train()
    for a, b in zip(_weights(resumed.policy()), _weights(fresh.policy()), strict=True):
        np.testing.assert_array_equal(a, b)
    # The old checkpoint's model is the fresh run's after 2 trials.
    two = DQNTrainer(config.replace(max_trials=2), seed=0)
    two.train()
    for a, b in zip(_weights(two.policy()), _weights(old), strict=True):
        np.testing.assert_array_equal(a, b)


def test_group_and_training_presets_have_their_own_flags(
    capsys: pytest.CaptureFixture[str],
) -> None:
    args = parse(commands_parser(), ["simulate", "--out", "x"])
    assert args.group == "validation"  # --group's default, not the old spelling's
    args = parse(commands_parser(), ["simulate", "--group", "all", "--out", "x"])
    assert args.group == "all" and capsys.readouterr().err == ""
    args = parse(
        commands_parser(), ["simulate", "--preset", "all", "--out", "x"]
    )  # the old spelling
    err = capsys.readouterr().err
    assert args.group == "all" and err.count("\n") == 1
    assert err.startswith("warning: --preset is deprecated here; use --group")
    args = parse(commands_parser(), ["train", "--out", "x"])
    assert args.preset is None  # not given (train --target refuses one): closed_loop at run time
    args = parse(commands_parser(), ["train", "--out", "x", "--preset", "default"])
    err = capsys.readouterr().err
    assert args.preset == "dqn_signature" and err.count("\n") == 1
    assert err.startswith("warning: training preset 'default' is now called 'dqn_signature'")


def test_train_help_names_the_algorithm_of_every_preset(
    capsys: pytest.CaptureFixture[str],
) -> None:
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "imitation of VT4's control law" in text and "(algorithm dqn)" in text
    for name, config in PRESETS.items():
        assert f"{name} [{config.algorithm}]:" in text
    assert "it does not emulate VT4 on unseen trials" in text


def test_train_refuses_an_unknown_preset_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "t"
    with pytest.raises(SystemExit) as exc:
        main(["train", "--out", str(out), "--preset", "turbo"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and err.startswith("error: ") and err.count("\n") == 1
    assert "unknown training preset 'turbo'" in err and not out.exists()
