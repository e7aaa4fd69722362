"""The imitation loss's smoothness term (``imitation_smoothness``): known answers, the
gradient against autograd, its effect on a trained network, the key through ``train``."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from threadpoolctl import threadpool_limits

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.envs.mirror_game import VectorMirrorGame
from cyberplayer.game import presets
from cyberplayer.learn.dqn import DQNTrainer, preset
from cyberplayer.learn.imitation import expert_scores
from cyberplayer.learn.numpy_learner import FastQLearner, smoothness_term
from cyberplayer.learn.qnet import init_params, layer_sizes
from cyberplayer.learn.torch_learner import TorchQLearner
from cyberplayer.learn.vt_player import VirtualTrainerPlayer
from cyberplayer.policy import ACTIONS
from cyberplayer.policy.actuation import regression_accelerations, regression_row

VT4 = presets.group("validation")[-1].params
ROW = np.asarray(regression_row(ACTIONS)[:-1])
SIZES = layer_sizes(13, 9)


def test_smoothness_term_known_answers() -> None:
    rng = np.random.default_rng(0)
    o = rng.normal(0, 0.3, (5, 9)).astype(np.float32)
    # The same output at both states: no change, no gradient.
    value, grad = smoothness_term(o, o.copy(), ROW)
    assert value == 0.0 and not grad.any()
    # A shift common to the nine outputs does not move the decoded acceleration.
    value, _ = smoothness_term(o, o + np.float32(0.25), ROW)
    assert value == pytest.approx(0.0, abs=1e-10)

    # By hand: the outputs of the scores of u = 1 then of u = 1.5 (row 0), of u = -2 then
    # -2 (row 1): the decoded change is 0.5 and 0, the term (0.25 + 0) / 2 = 0.125.
    def scores(u: float) -> np.ndarray:
        return -(((ACTIONS - u) / 8.0) ** 2)

    o0 = np.array([scores(1.0), scores(-2.0)], np.float32)
    o1 = np.array([scores(1.5), scores(-2.0)], np.float32)
    np.testing.assert_allclose(regression_accelerations(o1, ACTIONS), [1.5, -2.0], atol=1e-5)
    value, grad = smoothness_term(o0, o1, ROW)
    assert value == pytest.approx(0.125, rel=1e-4)
    # d/do1 of mean_i d_i^2 = 2 d_i row / B: row 0 gets 0.5 * row, row 1 nothing.
    np.testing.assert_allclose(grad[0], 0.5 * ROW, rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(grad[1], 0.0, atol=1e-6)


SCALE = {
    "in_offset": np.linspace(-0.2, 0.2, 13),
    "in_gain": np.linspace(1.0, 3.0, 13),
    "in_ymin": -1.0,
    "out_offset": np.linspace(0.0, 0.2, 9),
    "out_gain": np.linspace(2.0, 2.9, 9),
    "out_ymin": -1.0,
}


def test_smoothness_gradient_equals_torch_autograd() -> None:
    rng = np.random.default_rng(1)
    init = init_params(SIZES, rng)
    fast = FastQLearner(SIZES, init, optimizer="sgd", lr=0.1, **SCALE)  # type: ignore[arg-type]
    ref = TorchQLearner(SIZES, init, optimizer="sgd", lr=0.1, **SCALE)  # type: ignore[arg-type]
    obs = rng.normal(0, 0.3, (16, 13)).astype(np.float32)
    nxt = obs + rng.normal(0, 0.02, obs.shape).astype(np.float32)
    y = -rng.random((16, 9)).astype(np.float32)
    weight = 0.3
    st = fast.regression_update(obs, y, nxt, weight, ROW)
    # The same loss by autograd, in Q units for the decoding: sum of the regression's
    # mean squared error on the output scale and weight * mean (u(nxt) - u(obs))^2.
    o0 = ref.online(ref._scale(obs))
    o1 = ref.online(ref._scale(nxt))
    y_scaled = (torch.from_numpy(y) - ref.out_offset) * ref.out_gain + ref.out_ymin
    row = torch.from_numpy(ROW.astype(np.float32))
    du = (ref._unscale(o1) - ref._unscale(o0)) @ row
    loss = ((o0 - y_scaled) ** 2).mean() + weight * (du**2).mean()
    loss.backward()
    assert st.loss == pytest.approx(float(loss.detach()), rel=1e-4)
    for g_fast, p in zip(fast.grad.views, ref.online.parameters(), strict=True):
        assert p.grad is not None
        np.testing.assert_allclose(g_fast, p.grad.numpy(), rtol=5e-4, atol=1e-7)


def test_zero_smoothness_is_the_regression_alone() -> None:
    rng = np.random.default_rng(2)
    init = init_params(SIZES, rng)
    a, b = FastQLearner(SIZES, init), FastQLearner(SIZES, init)
    obs = rng.normal(0, 0.3, (8, 13)).astype(np.float32)
    y = -rng.random((8, 9)).astype(np.float32)
    a.regression_update(obs, y)
    b.regression_update(obs, y, obs[::-1].copy(), 0.0, ROW)
    np.testing.assert_array_equal(a.online.flat, b.online.flat)
    with pytest.raises(ValueError, match="needs next_obs"):
        b.regression_update(obs, y, None, 0.5, ROW)


def _vt_pairs(n_trials: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Consecutive states (k, k+1) of VT4's law played in the CP's seat."""
    game = VectorMirrorGame(n_trials, mode="closed_loop", cp_signature="independent", duration_s=8)
    obs, _ = game.reset(seed=seed)
    expert = VirtualTrainerPlayer(VT4)
    before, after = [], []
    while game.steps_left > 0:
        nxt, _ = game.step_accelerations(expert.accelerations(obs))
        before.append(obs)
        after.append(nxt)
        obs = nxt
    return np.concatenate(before).astype(np.float32), np.concatenate(after).astype(np.float32)


def test_smoothness_term_makes_the_decoded_acceleration_change_less() -> None:
    # The same imitation of VT4's law, with and without the term: with it, the decoded
    # acceleration changes less from one held-out step to the next. One BLAS thread, as
    # training runs (pipelines/workflows.py): tiny matrices.
    train0, train1 = _vt_pairs(3, 1)
    held0, held1 = _vt_pairs(1, 999)
    changes = {}
    for weight in (0.0, 1.0):
        tr = DQNTrainer(preset("closed_loop", max_trials=1), seed=5)
        y = expert_scores(tr.expert, train0)
        rng = np.random.default_rng(0)
        tr.learner.lr = 1e-3
        with threadpool_limits(1):
            for _ in range(500):
                b = rng.integers(0, len(train0), 64)
                tr.learner.regression_update(train0[b], y[b], train1[b], weight, ROW)
        u0 = regression_accelerations(tr.learner.q_values(held0), ACTIONS)
        u1 = regression_accelerations(tr.learner.q_values(held1), ACTIONS)
        changes[weight] = float(np.mean((u1 - u0) ** 2))
    assert changes[1.0] < 0.5 * changes[0.0], changes


def test_trainer_uses_consecutive_states_and_records_the_weight(monkeypatch) -> None:
    quick = {"max_trials": 1, "trial_s": 3.0, "learning_starts": 64}
    cfg = preset("closed_loop", **quick)  # type: ignore[arg-type]
    tr = DQNTrainer(preset("closed_loop", imitation_smoothness=0.5, **quick), seed=0)  # type: ignore[arg-type]
    seen: list[tuple[np.ndarray, np.ndarray, float, np.ndarray]] = []
    update = tr.learner.regression_update

    def spy(obs, y, next_obs=None, smoothness=0.0, row=None):  # type: ignore[no-untyped-def]
        seen.append((obs, next_obs, smoothness, row))
        return update(obs, y, next_obs, smoothness, row)

    monkeypatch.setattr(tr.learner, "regression_update", spy)
    tr.run_trial()
    assert len(seen) == tr.total_steps - 64 + 1
    obs, nxt, weight, row = seen[-1]
    assert weight == 0.5
    np.testing.assert_allclose(row, ROW)
    # Each pair is a replayed transition: next_obs is the state that followed obs.
    buf = tr.buffer
    for o, n in zip(obs[:5], nxt[:5], strict=True):
        i = int(np.flatnonzero((buf.obs[: len(buf)] == o).all(axis=1))[0])
        np.testing.assert_array_equal(buf.next_obs[i], n)
        if i + 1 < len(buf):
            np.testing.assert_array_equal(buf.obs[i + 1], n)
    assert tr.metadata()["config"]["imitation_smoothness"] == 0.5
    assert DQNTrainer(cfg, seed=0).metadata()["config"]["imitation_smoothness"] == 0.0
    with pytest.raises(CyberplayerError, match="imitation_smoothness and imitation_hold need"):
        preset("dqn_signature", imitation_smoothness=0.1)


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ("-0.5", "imitation_smoothness must be a number in [0, 1000], got -0.5"),
        ("nan", "imitation_smoothness must be a number in [0, 1000]"),
        ("smooth", "not a valid imitation_smoothness"),
    ],
)
def test_train_refuses_a_bad_smoothness_in_one_line(cli, tmp_path, value, match) -> None:
    out = tmp_path / "t"
    r = cli("train", "--out", out, "--set", f"imitation_smoothness={value}", "--no-progress")
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert r.stderr.startswith("error:") and match in r.stderr, r.stderr
    assert not out.exists() or not any(out.iterdir())
