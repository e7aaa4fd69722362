"""The VT stand-in player, the imitation targets and the learner's regression update."""

from __future__ import annotations

import numpy as np
import pytest

from cyberplayer.core.constants import DT
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.envs.mirror_game import VectorMirrorGame
from cyberplayer.game import engine, presets
from cyberplayer.game.hkb import rk4_scalar
from cyberplayer.game.optimal_control import optimal_control_solve
from cyberplayer.learn.dqn import DQNTrainer, preset
from cyberplayer.learn.imitation import expert_scores
from cyberplayer.learn.vt_player import VirtualTrainerPlayer
from cyberplayer.policy import ACTIONS

VT4 = presets.group("validation")[-1].params


def test_vt_player_reads_the_vt_reference_from_the_observation() -> None:
    # CP at (0.1, 0.3); two real neighbours at (0.2, 0.5) and (-0.1, 0.1); one ghost.
    x, v = np.array([0.1]), np.array([0.3])
    y, vy = np.array([[0.2, -0.1, 9.0]]), np.array([[0.5, 0.1, 9.0]])
    mask = np.array([[True, True, False]])
    obs = engine.observe(x, v, y, vy, mask, np.array([0.7]))
    u = VirtualTrainerPlayer(VT4).accelerations(obs)
    # The VT's own step: reference = the neighbours' mean one step ahead.
    r_v = 0.3
    _, _, info = optimal_control_solve(0.1, 0.3, 0.05 + DT * r_v, r_v, 0.7, VT4)
    assert u[0] == pytest.approx(-float(info.l2_0) / VT4.eta)


def test_vt_player_without_neighbours_follows_itself() -> None:
    x, v = np.array([0.0]), np.array([0.0])
    obs = engine.observe(
        x, v, np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3), bool), np.array([0.0])
    )
    assert VirtualTrainerPlayer(VT4).accelerations(obs)[0] == pytest.approx(0.0, abs=1e-9)


def test_vt_player_refuses_an_observation_without_signature() -> None:
    with pytest.raises(CyberplayerError, match="expected 13"):
        VirtualTrainerPlayer(VT4).accelerations(np.zeros((1, 12)))


def test_expert_scores_peak_at_the_nearest_action() -> None:
    game = VectorMirrorGame(4, mode="closed_loop", cp_signature="independent", duration_s=12)
    obs, _ = game.reset(seed=3)
    expert = VirtualTrainerPlayer(VT4)
    rows = []
    for _ in range(60):
        obs, _ = game.step_accelerations(expert.accelerations(obs))
        rows.append(obs)
    o = np.concatenate(rows)
    s = expert_scores(expert, o)
    u = np.clip(expert.accelerations(o), -4, 4)
    nearest = np.abs(u[:, None] - ACTIONS[None, :]).argmin(axis=1)
    np.testing.assert_array_equal(s.argmax(axis=1), nearest)
    assert (s <= 0).all() and (s >= -1).all()


def _vt_states(n_trials: int, seed: int) -> np.ndarray:
    game = VectorMirrorGame(n_trials, mode="closed_loop", cp_signature="independent", duration_s=15)
    obs, _ = game.reset(seed=seed)
    expert = VirtualTrainerPlayer(VT4)
    out = []
    while game.steps_left > 0:
        obs, _ = game.step_accelerations(expert.accelerations(obs))
        out.append(obs)
    return np.concatenate(out)


def test_regression_update_teaches_the_network_the_vt_law() -> None:
    # Imitation targets on VT4's own closed-loop states: after training, the greedy
    # acceleration is much nearer VT4's (clipped) optimal acceleration on held-out states.
    tr = DQNTrainer(preset("closed_loop", imitation_trials=1, max_trials=1), seed=5)
    train, held = _vt_states(6, 1), _vt_states(4, 999)
    y = expert_scores(tr.expert, train)
    u_held = np.clip(tr.expert.accelerations(held), -4, 4)

    def error() -> float:
        return float(np.mean(np.abs(ACTIONS[tr.policy().act(held)] - u_held)))

    before = error()
    rng = np.random.default_rng(0)
    tr.learner.lr = 1e-3
    for _ in range(6000):
        b = rng.integers(0, len(train), 64)
        st = tr.learner.regression_update(train[b].astype(np.float32), y[b])
    after = error()
    assert after < 0.6 * before and after < 0.45, (before, after)
    assert st.loss < 0.01


def test_imitation_trials_update_by_regression_then_q_learning() -> None:
    cfg = preset(
        "closed_loop",
        algorithm="dqn",  # a warm start: imitation for the first trial, then Q-learning
        imitation_trials=1,
        max_trials=2,
        min_trials=0,
        trial_s=6.0,
        learning_starts=64,
    )
    tr = DQNTrainer(cfg, seed=2)
    tr.one_call_steps = False  # count the step-by-step calls (the one-call path equals it)
    calls = {"regression": 0, "td": 0}
    reg, td = tr.learner.regression_update, tr.learner.update_from

    def counting(name, fn):  # type: ignore[no-untyped-def]
        def inner(*a):  # type: ignore[no-untyped-def]
            calls[name] += 1
            return fn(*a)

        return inner

    tr.learner.regression_update = counting("regression", reg)  # type: ignore[method-assign]
    tr.learner.update_from = counting("td", td)  # type: ignore[method-assign]
    tr.run_trial()
    assert calls == {"regression": tr.total_steps - 64 + 1, "td": 0}
    tr.run_trial()
    assert calls["td"] == tr.logs[-1].steps


def test_imitation_needs_the_signature_input_at_lead_zero() -> None:
    with pytest.raises(
        CyberplayerError,
        match="a signature lead of imitation_lead = 0",
    ):
        DQNTrainer(
            preset(
                "dqn_signature",
                imitation_trials=5,
                anticipation="fixed",
                target_lead=0,
                signature_lead=3,
            ),
            seed=0,
        )
    with pytest.raises(CyberplayerError, match="imitation_trials must be"):
        preset("closed_loop", imitation_trials=-1)


def test_matched_hold_ends_the_cps_step_nearest_the_vts_state() -> None:
    # A fast stroke: the start-of-step acceleration held for 0.03 s ends far from the
    # VT's own step; the matched one minimises the end-state error (a brute-force search
    # over u finds the same minimum).
    from scipy.optimize import minimize_scalar

    x, v = np.array([0.1, -0.2]), np.array([1.2, -0.8])
    y, vy = np.array([[0.3, 0.0, 0.0], [0.1, 0.0, 0.0]]), np.array([[2.0, 0, 0], [-2.0, 0, 0]])
    mask = np.array([[True, False, False], [True, False, False]])
    sigma = np.array([2.5, -2.5])
    obs = engine.observe(x, v, y, vy, mask, sigma)
    start = VirtualTrainerPlayer(VT4)
    matched = VirtualTrainerPlayer(VT4, hold="matched")
    x_vt, v_vt, _ = optimal_control_solve(x, v, y[:, 0] + DT * vy[:, 0], vy[:, 0], sigma, VT4)
    u_start, u_matched = start.accelerations(obs), matched.accelerations(obs)

    def error(u: np.ndarray) -> np.ndarray:
        # The CP's RK4 step under constant u, against the VT's: (2 dx / dt, dv).
        ends = [
            rk4_scalar(x[b], v[b], u[b], VT4.omega, VT4.alpha, VT4.beta, VT4.gamma, DT)
            for b in range(2)
        ]
        xx, vv = np.array(ends).T
        return (2 * (xx - x_vt) / DT) ** 2 + (vv - v_vt) ** 2

    for b in range(2):

        def err_b(ub: float, b: int = b) -> float:
            u = u_matched.copy()
            u[b] = ub
            return float(error(u)[b])

        best = minimize_scalar(err_b, bracket=(u_matched[b] - 50, u_matched[b] + 50), tol=1e-12)
        assert u_matched[b] == pytest.approx(best.x, abs=1e-4)
    assert np.all(error(u_matched) < 0.1 * error(u_start))
    with pytest.raises(CyberplayerError, match="unknown hold 'end'"):
        VirtualTrainerPlayer(VT4, hold="end")
    with pytest.raises(CyberplayerError, match="imitation_hold need imitation"):
        preset("dqn_signature", imitation_hold="matched")
    assert (
        DQNTrainer(
            preset("closed_loop", imitation_hold="matched", max_trials=1), seed=0
        ).expert.hold
        == "matched"
    )
