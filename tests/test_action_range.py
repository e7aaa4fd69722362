"""The CP's action set scaled to its target: known answers, the trainer, files, refusals."""

from dataclasses import replace

import numpy as np
import pytest

from cyberplayer.core.constants import n_steps
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.envs.mirror_game import VectorMirrorGame
from cyberplayer.game.presets import group
from cyberplayer.game.signature import RecordedSignature
from cyberplayer.learn import DQNTrainer, preset
from cyberplayer.learn.action_range import calibrate_action_scale, scale_for
from cyberplayer.learn.imitation import expert_scores
from cyberplayer.learn.model_io import load_policy, save_model
from cyberplayer.policy import ACTIONS, action_scale, action_set


def _fast_mover(tmp_path):
    """A recording of a 1 Hz, 0.3-amplitude stroke: |a| up to (2 pi)^2 0.3 = 11.8."""
    t = np.arange(n_steps(60.0)) * 0.03
    path = tmp_path / "fast.csv"
    x = 0.3 * np.sin(2 * np.pi * 1.0 * t)
    np.savetxt(path, np.column_stack([t, x]), delimiter=",", header="t,x", comments="")
    return path


def test_scale_rule_and_action_sets():
    assert scale_for(0.0) == scale_for(4.0) == 1.0
    assert scale_for(4.01) == 1.25 and scale_for(11.8) == 3.0 and scale_for(1e9) == 16.0
    assert action_set() is ACTIONS
    np.testing.assert_array_equal(action_set(2.5), 2.5 * ACTIONS)
    assert action_scale(3 * ACTIONS) == 3.0
    for bad in ([1.0, 2.0], 2 * ACTIONS + 0.1, -ACTIONS, 100 * ACTIONS, "x"):
        with pytest.raises(CyberplayerError, match="actions must be the game's"):
            action_scale(bad)
    with pytest.raises(CyberplayerError, match="action scale must be"):
        action_set(0.1)


def test_the_builtin_vt4_keeps_the_papers_actions_and_a_fast_mover_gets_more(tmp_path):
    assert calibrate_action_scale(group("training"), n_trials=10).scale == 1.0
    members = group("training")
    members[-1] = replace(members[-1], signature=RecordedSignature.from_csv(_fast_mover(tmp_path)))
    cal = calibrate_action_scale(members, n_trials=10)
    assert cal.target_accel_q99 > 6.0 and cal.scale == scale_for(cal.target_accel_q99) > 1.5


def test_a_trained_model_records_and_replays_its_scaled_actions(tmp_path):
    fast = str(_fast_mover(tmp_path))
    cfg = preset(
        "closed_loop",
        target_signature=fast,
        action_range="target",
        max_trials=1,
        min_trials=1,
        imitation_trials=1,
        trial_s=3.0,
        learning_starts=32,
    )
    tr = DQNTrainer(cfg, seed=0)
    scale = tr.action_calibration.scale
    assert scale > 1.5 and tr.game.actions.tolist() == (scale * ACTIONS).tolist()
    tr.train()
    meta = tr.metadata()
    assert meta["actions"] == (scale * ACTIONS).tolist()
    assert meta["action_calibration"]["scale"] == scale
    path = save_model(tmp_path / "m.pt", tr.policy(), meta)
    pol = load_policy(path)
    np.testing.assert_array_equal(pol.actions, scale * ACTIONS)
    # The game moves the CP by the policy's accelerations: action 8 is +4 * scale.
    game, ref = (VectorMirrorGame(1, duration_s=2.0, actions=a) for a in (pol.actions, None))
    game.reset(seed=0)
    ref.reset(seed=0)
    game.step_unchecked(np.array([8]))
    ref.step_accelerations(np.array([4.0 * scale]))
    assert game.velocities()[0][0] == ref.velocities()[0][0] > 0.2
    # Imitation scores are highest at the action nearest the law's acceleration.
    obs = np.zeros((1, 13))
    s1 = expert_scores(tr.expert, obs, tr.actions)
    assert s1.shape == (1, 9) and s1.max() <= 0 and s1.min() >= -1.0


def test_fixed_scale_and_refusals(tmp_path):
    assert (
        DQNTrainer(preset("dqn_signature", action_scale=2.0, max_trials=1), seed=0).actions[-1]
        == 8.0
    )
    assert preset("dqn_signature", action_scale=2.0).game.action_range == "fixed"
    with pytest.raises(CyberplayerError, match=r"action_scale must be a number in \[0.25, 16\]"):
        preset("dqn_signature", action_scale=20.0)
    with pytest.raises(CyberplayerError, match="unknown action_range 'huge'"):
        preset("dqn_signature", action_range="huge")
    with pytest.raises(CyberplayerError, match="actions must be the game's"):
        VectorMirrorGame(1, actions=[1.0, 2.0])
