"""The CP's actuation (policy/actuation.py): decoding, actuator, and every player of a model
playing the actuation the model records."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cyberplayer.core.constants import DT
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.envs.mirror_game import VectorMirrorGame
from cyberplayer.evaluation.validation import ValidationConfig, validate
from cyberplayer.learn.config import preset
from cyberplayer.learn.dqn import DQNTrainer
from cyberplayer.learn.export import export_metadata
from cyberplayer.policy import ACTIONS, MLPPolicy, action_set, epsilon_greedy
from cyberplayer.policy.actuation import (
    SET,
    Actuation,
    actuation_of,
    regression_accelerations,
    regression_row,
    vertex_accelerations,
    vertex_rows,
)


def _scores(u: float) -> np.ndarray:
    """Imitation's scores for the acceleration ``u`` (learn/imitation.py's shape)."""
    return -(((ACTIONS - u) / 8.0) ** 2)


def test_vertex_recovers_the_imitated_acceleration() -> None:
    q = np.stack([_scores(u) for u in (-3.3, -0.2, 0.0, 0.7, 2.5)])
    assert vertex_accelerations(q, ACTIONS) == pytest.approx([-3.3, -0.2, 0.0, 0.7, 2.5])
    # Beyond the action range: clipped, as imitation clips its label.
    assert vertex_accelerations(_scores(6.0), ACTIONS).tolist() == [4.0]
    # Not concave: the greedy action's acceleration.
    q_up = ((ACTIONS - 1.0) / 8.0) ** 2
    assert vertex_accelerations(q_up, ACTIONS).tolist() == [ACTIONS[int(np.argmax(q_up))]]
    # The exported rows give the same coefficients.
    rows = np.array(vertex_rows(ACTIONS))
    c1, c2 = rows @ _scores(0.7)
    assert -c1 / (2 * c2) == pytest.approx(0.7)


def test_regression_recovers_the_imitated_acceleration() -> None:
    for scale in (1.0, 2.5):
        acts = action_set(scale)
        us = np.array([-3.1, 0.0, 0.35, 3.9]) * scale
        q = np.stack([-(((acts - u) / (8.0 * scale)) ** 2) for u in us])
        assert regression_accelerations(q, acts) == pytest.approx(us)
        row = np.array(regression_row(acts))
        assert q @ row[:-1] + row[-1] == pytest.approx(us)
    assert regression_accelerations(_scores(-7.0), ACTIONS).tolist() == [-4.0]
    # A constant offset of every output changes nothing.
    assert regression_accelerations(_scores(1.3) + 0.4, ACTIONS) == pytest.approx([1.3])


def test_commands_use_the_epsilon_greedy_draws() -> None:
    q = np.stack([_scores(u) for u in np.linspace(-3, 3, 50)])
    set_cmd = SET.commands(ACTIONS, 50)(q, np.random.default_rng(5), 0.3)
    idx = epsilon_greedy(q, np.random.default_rng(5), 0.3)
    assert np.array_equal(set_cmd, ACTIONS[idx])
    cont = Actuation("continuous").commands(ACTIONS, 50)(q, np.random.default_rng(5), 0.3)
    rng = np.random.default_rng(5)
    explore = rng.random(50) < 0.3
    drawn = rng.integers(0, 9, size=50)
    assert explore.any() and (~explore).any()
    assert np.array_equal(cont[explore], ACTIONS[drawn[explore]])
    assert cont[~explore] == pytest.approx(np.linspace(-3, 3, 50)[~explore])
    with pytest.raises(CyberplayerError, match="epsilon"):
        SET.commands(ACTIONS, 50)(q, None, 1.5)


def test_lagged_random_actions_keep_the_impulse() -> None:
    """A lagged random action adds deviations that sum to the paper's one-step kick."""
    for order in (1, 2):
        cmd = Actuation("continuous", random_tau_s=0.1, random_order=order).commands(ACTIONS, 1)
        q = _scores(0.5)[None]
        first = cmd.mix(cmd.decode(q), np.array([True]), np.array([4.0]))
        later = [cmd.mix(cmd.decode(q), np.array([False]), np.array([0.0])) for _ in range(400)]
        dev = np.concatenate([first, *later]) - 0.5
        assert dev.sum() == pytest.approx(4.0 - 0.5)
        k = 1.0 - math.exp(-DT / 0.1)
        assert dev[0] == pytest.approx(3.5 * k**order)
        cmd.reset()
        assert cmd.mix(cmd.decode(q), np.array([False]), np.array([0.0])) == pytest.approx([0.5])


def test_actuator_lag_and_jerk_limit_known_answers() -> None:
    assert SET.actuator(2).apply(np.array([4.0, -1.0])).tolist() == [4.0, -1.0]
    lag = Actuation(tau_s=0.1).actuator(1)
    k = 1.0 - math.exp(-DT / 0.1)
    assert lag.apply(np.array([2.0]))[0] == pytest.approx(2.0 * k)
    assert lag.apply(np.array([2.0]))[0] == pytest.approx(2.0 * k + (2.0 - 2.0 * k) * k)
    lag.reset()
    assert lag.acceleration.tolist() == [0.0]
    two = Actuation(tau_s=0.1, order=2).actuator(1)
    assert two.apply(np.array([2.0]))[0] == pytest.approx(2.0 * k * k)
    s1 = 2.0 * k + (2.0 - 2.0 * k) * k
    assert two.apply(np.array([2.0]))[0] == pytest.approx(2.0 * k * k + (s1 - 2.0 * k * k) * k)
    assert two.state[0, 0] == pytest.approx(s1)
    limit = Actuation(jerk_limit=10.0).actuator(2)
    assert limit.apply(np.array([4.0, 0.1])) == pytest.approx([10.0 * DT, 0.1])
    assert limit.apply(np.array([-4.0, 0.1])) == pytest.approx([0.0, 0.1])


@pytest.mark.parametrize(
    "kwargs",
    [
        {"decoding": "smooth"},
        {"tau_s": -0.1},
        {"tau_s": 2.0},
        {"jerk_limit": math.inf},
        {"order": 3},
    ],
)
def test_bad_actuation_is_one_clear_error(kwargs: dict[str, object]) -> None:
    with pytest.raises(CyberplayerError, match="actuat"):
        Actuation(**kwargs)  # type: ignore[arg-type]
    with pytest.raises(CyberplayerError, match="actuation"):
        Actuation.from_dict({"decoding": "set", "gain": 2})


def test_the_game_applies_its_actuator() -> None:
    """A lagged game given constant commands moves as the plain game given the lagged
    accelerations (computed by hand)."""
    kw = {"max_neighbours": 3, "duration_s": 2.0, "mode": "closed_loop"}
    lagged = VectorMirrorGame(2, actuation=Actuation(tau_s=0.2), **kw)
    plain = VectorMirrorGame(2, **kw)
    lagged.reset(seed=3)
    plain.reset(seed=3)
    k = 1.0 - math.exp(-DT / 0.2)
    a = np.zeros(2)
    cmd = np.array([3.0, -2.0])
    for _ in range(20):
        a = a + k * (cmd - a)
        lagged.step_accelerations(cmd)
        plain.step_accelerations(a)
    assert np.array_equal(lagged.positions()[0], plain.positions()[0])
    assert np.array_equal(lagged.positions()[1], plain.positions()[1])
    lagged.reset(seed=3)  # the actuator starts at rest again
    plain.reset(seed=3)
    lagged.step_accelerations(cmd)
    plain.step_accelerations(k * cmd)
    assert np.array_equal(lagged.positions()[0], plain.positions()[0])


def _constant_policy(u: float, actuation: Actuation | None) -> MLPPolicy:
    """A signature-driven network whose outputs are imitation's scores of ``u`` everywhere."""
    meta = {"signature_lead": 0} | ({} if actuation is None else {"actuation": actuation.to_dict()})
    return MLPPolicy(
        [np.zeros((9, 13))], [_scores(u)], max_neighbours=3, signature_inputs=1, metadata=meta
    )


def test_validation_plays_the_recorded_actuation() -> None:
    cfg = ValidationConfig(
        n_trials=2, duration_s=10.0, seed=77_100_000, epsilon=0.0, mode="closed_loop"
    )
    cont = _constant_policy(0.7, Actuation("continuous", tau_s=0.05))
    res = validate(cont, cfg)
    game = VectorMirrorGame(
        2,
        max_neighbours=3,
        duration_s=10.0,
        mode="closed_loop",
        group=cfg.to_group(),
        cp_signature="independent",
        actuation=Actuation("continuous", tau_s=0.05),
    )
    game.reset(seed=cfg.seed)
    xs = [game.positions()[0].copy()]
    while game.steps_left:
        game.step_accelerations(np.full(2, 0.7))
        xs.append(game.positions()[0].copy())
    # The decoded 0.7 differs from 0.7 by rounding only.
    np.testing.assert_allclose(res.cp_x, np.stack(xs, axis=1), rtol=0, atol=1e-9)
    # The same network recorded with the paper's actuation plays its nearest action, 0.5.
    assert actuation_of(_constant_policy(0.7, None)) == SET
    res_set = validate(_constant_policy(0.7, None), cfg)
    assert not np.array_equal(res_set.cp_x, res.cp_x)


def test_training_records_and_plays_its_actuation() -> None:
    cfg = preset(
        "closed_loop",
        actuation="continuous",
        actuator_tau=0.05,
        max_trials=1,
        min_trials=0,
        trial_s=2.0,
        learning_starts=10,
    )
    trainer = DQNTrainer(cfg, seed=1)
    trainer.run_trial()
    meta = trainer.metadata()
    assert meta["actuation"] == {
        "decoding": "continuous",
        "tau_s": 0.05,
        "jerk_limit": 0.0,
        "order": 1,
        "random_tau_s": 0.0,
        "random_order": 1,
    }
    assert meta["config"]["actuation"] == "continuous"
    policy = trainer.policy()
    assert actuation_of(policy) == Actuation("continuous", 0.05)
    assert trainer.game.actuation == Actuation("continuous", 0.05)
    assert "actuation" not in DQNTrainer(preset("closed_loop", max_trials=1), seed=1).metadata()
    with pytest.raises(CyberplayerError, match="need algorithm=imitation"):
        preset("paper", actuation="continuous")
    with pytest.raises(CyberplayerError, match="actuator_tau"):
        preset("closed_loop", actuator_tau=5.0)


def test_export_records_the_actuation() -> None:
    pol = _constant_policy(0.7, Actuation("continuous", jerk_limit=20.0))
    meta = export_metadata(pol, "0" * 64, "float64")
    assert meta["actuation"] == {
        "decoding": "continuous",
        "tau_s": 0.0,
        "jerk_limit": 20.0,
        "order": 1,
        "random_tau_s": 0.0,
        "random_order": 1,
    }
    assert np.array(meta["vertex_rows"]).shape == (2, 9)
    plain = export_metadata(dataclasses.replace(pol, metadata={}), "0" * 64, "float64")
    assert plain["actuation"] == SET.to_dict() and "vertex_rows" not in plain


def test_pettingzoo_and_gym_envs_take_the_actuation() -> None:
    pytest.importorskip("pettingzoo")
    from cyberplayer.envs import MirrorGameEnv
    from cyberplayer.envs.pettingzoo import MirrorGameParallelEnv

    act = Actuation("continuous", tau_s=0.1)
    pz = MirrorGameParallelEnv(controlled=(3,), duration_s=1.0, actuation=act)
    ref = MirrorGameParallelEnv(controlled=(3,), duration_s=1.0)
    assert pz.action_space("player_3").shape == (1,)
    pz.reset(seed=2)
    ref.reset(seed=2)
    k = 1.0 - math.exp(-DT / 0.1)
    pz.step({"player_3": np.array([4.0])})
    ref_state = MirrorGameParallelEnv(
        controlled=(3,), duration_s=1.0, actuation=Actuation("continuous")
    )
    ref_state.reset(seed=2)
    ref_state.step({"player_3": np.array([4.0 * k])})
    assert np.array_equal(pz.state(), ref_state.state())
    with pytest.raises(CyberplayerError, match="finite acceleration"):
        pz.step({"player_3": float("nan")})
    env = MirrorGameEnv(duration_s=1.0, actuation=act)
    assert env.action_space.shape == (1,)
    env.reset(seed=0)
    obs, reward, *_ = env.step(np.array([1.0]))
    assert reward <= 0.0 and obs.shape == (12,)


def test_serve_plays_the_recorded_actuation() -> None:
    """The live game's CP moves under the model's decoding and actuator: from rest, its
    first step takes the lagged acceleration ``k * 0.7``, then ``0.7 (1 - (1 - k)^2)``."""
    pytest.importorskip("starlette")
    from cyberplayer.app.live.game import LiveConfig, LiveGame
    from cyberplayer.game.hkb import rk4_scalar

    act = Actuation("regression", tau_s=0.1)
    pol = dataclasses.replace(_constant_policy(0.7, act), signature_inputs=1)
    g = LiveGame(LiveConfig(humans=0, cp=1, vt=1, duration_s=3.0), pol)
    assert g.actuation == act
    cp = int(g.cps[0])
    p = g.seats[cp].vt.params
    hkb = (float(p.omega), float(p.alpha), float(p.beta), float(p.gamma))
    k = 1.0 - math.exp(-DT / 0.1)
    x, v = 0.0, 0.0
    for u in (0.7 * k, 0.7 * (1 - (1 - k) ** 2)):
        g.step()
        x, v = rk4_scalar(x, v, u, *hkb, DT)
        assert g.x[cp] == pytest.approx(x, abs=1e-12) and g.v[cp] == pytest.approx(v, abs=1e-12)
    g.new_trial()
    assert g.actuator.acceleration.tolist() == [0.0]
