"""The mirror-game environment: Gymnasium conformance, observation layout, reward, modes."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import gymnasium
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env
from numpy.typing import NDArray

import cyberplayer.envs
from cyberplayer.core.constants import DT, n_steps
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.envs import ENV_ID, MirrorGameEnv, VectorMirrorGame
from cyberplayer.game import engine, graphs, presets
from cyberplayer.game.engine import tracking_reward
from cyberplayer.game.hkb import clip_to_track, rk4_step
from cyberplayer.game.optimal_control import VTParams, optimal_control_step
from cyberplayer.game.simulation import simulate
from cyberplayer.policy import ACTIONS

SHORT = 2.0  # seconds: n_steps(2.0) = 75 samples, 74 steps


@dataclass(frozen=True)
class SineSignature:
    """A deterministic signature (ignores the generator), so runs can be compared exactly."""

    name: str
    freq_hz: float
    amp: float = 0.3
    phase: float = 0.0

    def generate(
        self, duration_s: float, rng: np.random.Generator
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        t = DT * np.arange(n_steps(duration_s))
        arg = 2 * np.pi * self.freq_hz * t + self.phase
        return self.amp * np.sin(arg), self.amp * 2 * np.pi * self.freq_hz * np.cos(arg)


def sine_group() -> list[presets.VirtualTrainerSpec]:
    """The training group (VT1..VT4 parameters) with deterministic signatures."""
    out = []
    for k, vt in enumerate(presets.group("training")):
        sig = SineSignature(vt.name, 0.25 + 0.05 * k, phase=0.7 * k)
        out.append(presets.VirtualTrainerSpec(vt.name, vt.params, sig))
    return out


def reference_cp(actions: list[int], omega: float = 0.75) -> list[tuple[float, float]]:
    """CP states after each action, with the library's HKB RK4 step and the track clip."""
    x, v, out = np.array(0.0), np.array(0.0), []
    for a in actions:
        x, v = rk4_step(x, v, ACTIONS[a], omega=omega)
        x = clip_to_track(x)
        out.append((float(x), float(v)))
    return out


def run(env: MirrorGameEnv, actions: list[int], seed: int = 0) -> dict[str, np.ndarray]:
    """Reset with ``seed``, play ``actions``; stack observations, rewards and info."""
    obs, info = env.reset(seed=seed)
    rec: dict[str, list] = {"obs": [obs], "reward": []}
    keys = ("target_position", "target_velocity", "neighbour_mean", "cp_position")
    for key in keys:
        rec[key] = [info[key]]
    for a in actions:
        obs, reward, _, _, info = env.step(a)
        rec["obs"].append(obs)
        rec["reward"].append(reward)
        for key in keys:
            rec[key].append(info[key])
    return {k: np.array(v) for k, v in rec.items()}


# ------------------------------------------------------------------ conformance


@pytest.mark.parametrize("mode", ["shadow", "closed_loop"])
def test_check_env_passes(mode: str) -> None:
    env = MirrorGameEnv(mode=mode, duration_s=SHORT)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    # Velocities are honestly unbounded, and without a spec the render modes cannot be
    # remade: those are the only complaints allowed.
    messages = [str(w.message) for w in caught if "WARN" in str(w.message)]
    assert all("infinity" in m or "render" in m for m in messages), messages


def test_gymnasium_make() -> None:
    env = gymnasium.make(ENV_ID, max_neighbours=3, mode="shadow", duration_s=SHORT)
    obs, _ = env.reset(seed=3)
    assert obs.shape == (12,) and obs.dtype == np.float64
    assert isinstance(env.unwrapped, MirrorGameEnv)
    obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
    assert obs in env.observation_space
    assert isinstance(reward, float) and reward <= 0.0
    assert terminated is False and truncated is False
    env.close()


def test_registration_is_idempotent() -> None:
    import importlib

    importlib.reload(cyberplayer.envs)
    assert ENV_ID in gymnasium.registry


def test_spaces() -> None:
    env = MirrorGameEnv(max_neighbours=2)
    assert env.action_space == gymnasium.spaces.Discrete(9)
    assert env.observation_space.shape == (8,)
    inf = np.inf
    assert env.observation_space.low.tolist() == [-0.5, -inf, -0.5, -inf, -1, -inf, -1, -inf]
    assert env.observation_space.high.tolist() == [0.5, inf, 0.5, inf, 1, inf, 1, inf]


# ------------------------------------------------------------- observation layout


# (adjacency, neighbours of the target, player 3): one graph for each M = 1, 2, 3.
PATH = graphs.path(4)  # target's neighbours: [2]
CUSTOM = np.array([[0, 1, 0, 0], [1, 0, 0, 1], [0, 0, 0, 1], [0, 1, 1, 0]])  # [1, 2]
STAR = graphs.star(4, centre=3)  # [0, 1, 2]


@pytest.mark.parametrize(
    ("adjacency", "n_slots", "neighbours"),
    [
        (PATH, 1, (2,)),
        (PATH, 3, (2,)),
        (CUSTOM, 2, (1, 2)),
        (CUSTOM, 3, (1, 2)),
        (STAR, 3, (0, 1, 2)),
        (STAR, 4, (0, 1, 2)),
    ],
)
def test_observation_layout_with_ghosts(
    adjacency: np.ndarray, n_slots: int, neighbours: tuple[int, ...]
) -> None:
    members = sine_group()
    # The VT trajectories of this group and graph, from the group simulator.
    sim = simulate(members, duration_s=SHORT, topology="custom", adjacency=adjacency)
    X, V = sim.x[0], sim.v[0]
    env = MirrorGameEnv(
        members=members, adjacency=adjacency, max_neighbours=n_slots, duration_s=SHORT
    )
    actions = [8, 8, 0, 5, 3, 6, 2, 7, 1, 4] * 3
    cp = reference_cp(actions)
    obs, info = env.reset(seed=0)
    assert info["neighbours"] == neighbours and info["n_neighbours"] == len(neighbours)
    assert obs.tolist() == [0.0] * (4 * n_slots)
    for k, a in enumerate(actions, start=1):
        obs, _, _, _, info = env.step(a)
        x, v = cp[k - 1]
        y = [X[j, k] for j in neighbours]
        vy = [V[j, k] for j in neighbours]
        if (n_slots, len(neighbours)) == (1, 1):
            expected = [y[0], vy[0], x - y[0], v - vy[0]]
        elif (n_slots, len(neighbours)) == (3, 1):
            expected = [y[0], vy[0], x, v, x, v, x - y[0], v - vy[0], 0, 0, 0, 0]
        elif (n_slots, len(neighbours)) == (2, 2):
            expected = [y[0], vy[0], y[1], vy[1], x - y[0], v - vy[0], x - y[1], v - vy[1]]
        elif (n_slots, len(neighbours)) == (3, 2):
            expected = [y[0], vy[0], y[1], vy[1], x, v]
            expected += [x - y[0], v - vy[0], x - y[1], v - vy[1], 0, 0]
        elif (n_slots, len(neighbours)) == (3, 3):
            expected = [y[0], vy[0], y[1], vy[1], y[2], vy[2]]
            expected += [x - y[0], v - vy[0], x - y[1], v - vy[1], x - y[2], v - vy[2]]
        else:  # (4, 3)
            expected = [y[0], vy[0], y[1], vy[1], y[2], vy[2], x, v]
            expected += [x - y[0], v - vy[0], x - y[1], v - vy[1], x - y[2], v - vy[2], 0, 0]
        np.testing.assert_allclose(obs, expected, rtol=1e-13, atol=1e-15)
        target = (info["target_position"], info["target_velocity"])
        assert target == pytest.approx((X[3, k], V[3, k]), rel=1e-13, abs=1e-15)
        assert info["neighbour_mean"] == pytest.approx(np.mean(y), abs=1e-15)
        assert (info["cp_position"], info["cp_velocity"]) == pytest.approx((x, v), abs=1e-15)


def _rk4_by_hand(x, v, u, omega, dt=DT):
    # Classical RK4 of x'' = u - (x^2 + 2 v^2 + 1) v - omega^2 x, written out here.
    def f(x, v):
        return u - (x * x + 2.0 * v * v + 1.0) * v - omega * omega * x

    k1x, k1v = v, f(x, v)
    k2x, k2v = v + 0.5 * dt * k1v, f(x + 0.5 * dt * k1x, v + 0.5 * dt * k1v)
    k3x, k3v = v + 0.5 * dt * k2v, f(x + 0.5 * dt * k2x, v + 0.5 * dt * k2v)
    k4x, k4v = v + dt * k3v, f(x + dt * k3x, v + dt * k3v)
    return (
        x + dt / 6 * (k1x + 2 * k2x + 2 * k3x + k4x),
        v + dt / 6 * (k1v + 2 * k2v + 2 * k3v + k4v),
    )


def test_cp_rows_of_the_engine_move_by_rk4_and_are_clipped() -> None:
    rng = np.random.default_rng(4)
    x = rng.uniform(-0.5, 0.5, (200, 2))
    v = rng.uniform(-2.0, 2.0, (200, 2))
    u = rng.choice(ACTIONS, 200)
    members = presets.group("validation")[:2]
    params = VTParams.stack([replace(m.params, omega=0.4) for m in members])
    W = np.tile([[0.0, 1.0], [1.0, 0.0]], (200, 1, 1))
    nxt = engine.step(x, v, W, np.zeros((200, 2)), params, cp=np.array([1]), cp_accel=u[:, None])
    xr, vr = _rk4_by_hand(x[:, 1], v[:, 1], u, 0.4)
    np.testing.assert_allclose(nxt.x[:, 1], np.clip(xr, -0.5, 0.5), rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(nxt.v[:, 1], vr, rtol=1e-14, atol=1e-16)
    assert (np.abs(xr) > 0.5).any()  # the clip was exercised
    # The VT row took its optimal-control step towards the CP's state it saw.
    xv, vv = optimal_control_step(
        x[:, 0],
        v[:, 0],
        x[:, 1] + DT * v[:, 1],
        v[:, 1],
        0.0,
        replace(members[0].params, omega=0.4),
    )
    np.testing.assert_array_equal(nxt.x[:, 0], np.clip(xv, -0.5, 0.5))
    np.testing.assert_array_equal(nxt.v[:, 0], vv)


# ------------------------------------------------------------------------ reward


def test_reward_formula_by_hand() -> None:
    # Worked example of the docstring: -0.7 * 0.05^2 - 0.3 * 0.1^2 - 1e-4 * 2^2.
    assert float(tracking_reward(0.10, 0.20, 2.0, 0.05, 0.10)) == pytest.approx(-0.00515)
    assert float(tracking_reward(0.0, 0.0, -4.0, 0.5, -1.0, (1.0, 0.1, 0.0))) == pytest.approx(
        -0.25 - 0.1
    )


@pytest.mark.parametrize("mode", ["shadow", "closed_loop"])
def test_reward_is_eq1_on_the_state_after_the_step(mode: str) -> None:
    env = MirrorGameEnv(mode=mode, duration_s=SHORT)
    env.reset(seed=5)
    for a in [8, 8, 7, 0, 4, 2, 6, 1] * 4:
        _, reward, _, _, info = env.step(a)
        ex = info["cp_position"] - info["target_position"]
        ev = info["cp_velocity"] - info["target_velocity"]
        assert reward == pytest.approx(-0.7 * ex**2 - 0.3 * ev**2 - 1e-4 * ACTIONS[a] ** 2)
    assert reward < 0.0


def test_reward_weights_option() -> None:
    env = MirrorGameEnv(duration_s=SHORT, reward_weights=(0.0, 0.0, 1.0))
    env.reset(seed=0)
    assert env.step(0)[1] == pytest.approx(-16.0)


# ------------------------------------------------------------------------- modes


def test_shadow_vts_ignore_the_cp() -> None:
    env = MirrorGameEnv(mode="shadow", duration_s=SHORT)
    n = env.game.n_samples - 1
    rng = np.random.default_rng(0)
    a = run(env, [8] * n, seed=9)
    b = run(env, rng.integers(0, 9, n).tolist(), seed=9)
    for key in ("target_position", "target_velocity", "neighbour_mean"):
        np.testing.assert_array_equal(a[key], b[key])
    m = env.reset(seed=9)[1]["n_neighbours"]
    np.testing.assert_array_equal(a["obs"][:, : 2 * m], b["obs"][:, : 2 * m])
    assert not np.allclose(a["cp_position"], b["cp_position"])


def test_closed_loop_neighbours_react_to_the_cp() -> None:
    env = MirrorGameEnv(mode="closed_loop", topology="complete", duration_s=SHORT)
    up = run(env, [8] * 40, seed=2)
    down = run(env, [0] * 40, seed=2)
    y_up, y_down = up["obs"][:, 0:6:2], down["obs"][:, 0:6:2]
    # The VTs' state at step 1 is computed from the start (all at rest): no difference yet.
    np.testing.assert_array_equal(y_up[:2], y_down[:2])
    assert np.abs(y_up[-1] - y_down[-1]).min() > 1e-3
    assert (y_up[-1] > y_down[-1]).all()  # pulled towards a CP moving up
    # The shadow target reacts through its neighbours too.
    assert up["target_position"][-1] > down["target_position"][-1]


def test_closed_loop_starts_like_shadow() -> None:
    # Both modes see the same VTs until the VTs have reacted to a CP state that differs
    # from the target's: the neighbours at sample 2 (states at 1 are computed from all
    # agents at rest), the shadow target, one more step removed, at sample 3.
    shadow = run(MirrorGameEnv(mode="shadow", duration_s=SHORT), [8, 8, 8], seed=6)
    closed = run(MirrorGameEnv(mode="closed_loop", duration_s=SHORT), [8, 8, 8], seed=6)
    for key, first in (("obs", 2), ("neighbour_mean", 2), ("target_position", 3)):
        same, later = slice(0, first), first
        np.testing.assert_allclose(shadow[key][same], closed[key][same], rtol=1e-13, atol=1e-15)
        assert not np.allclose(shadow[key][later], closed[key][later], rtol=0, atol=1e-7)
    assert shadow["reward"][:2] == pytest.approx(closed["reward"][:2], rel=1e-13)


def test_shadow_trajectories_equal_the_group_simulator() -> None:
    members = sine_group()
    sim = simulate(members, duration_s=SHORT, topology="ring")
    env = MirrorGameEnv(members=members, topology="ring", duration_s=SHORT)
    rec = run(env, [5] * (env.game.n_samples - 1))
    np.testing.assert_allclose(rec["target_position"], sim.x[0, 3], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(
        rec["neighbour_mean"], sim.neighbour_mean(3)[0], rtol=1e-12, atol=1e-15
    )


# ---------------------------------------------------------- seeding and episodes


@pytest.mark.parametrize("mode", ["shadow", "closed_loop"])
def test_same_seed_same_episode(mode: str) -> None:
    actions = np.random.default_rng(1).integers(0, 9, 60).tolist()
    a = run(MirrorGameEnv(mode=mode, duration_s=SHORT), actions, seed=42)
    b = run(MirrorGameEnv(mode=mode, duration_s=SHORT), actions, seed=42)
    c = run(MirrorGameEnv(mode=mode, duration_s=SHORT), actions, seed=43)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    assert not np.array_equal(a["target_position"], c["target_position"])


def test_unseeded_resets_continue_the_generator() -> None:
    env = MirrorGameEnv(duration_s=SHORT)
    env.reset(seed=0)
    seen = set()
    for _ in range(12):
        _, info = env.reset()
        graph = info["graph"]
        assert graph.any(axis=1).all()
        seen.add(graph.tobytes())
        graph[:] = False  # a copy: the episode is not affected
        assert env.game.graphs.any()
    assert len(seen) > 1  # a new random graph per episode


def test_random_graphs_are_redrawn_to_fit_the_slots() -> None:
    env = MirrorGameEnv(max_neighbours=1, duration_s=0.5)
    env.reset(seed=0)
    for _ in range(15):
        _, info = env.reset()
        assert info["n_neighbours"] == 1 and info["graph"][3].sum() == 1


def test_uniform_target_degrees_give_every_count_its_share() -> None:
    # A group of 7, six slots: the original graph gives the target 1 or 6 neighbours in
    # about 10% and 2% of trials (Binomial(6, 1/2) without 0); uniform: 1/6 each.
    game = VectorMirrorGame(
        600, max_neighbours=6, group="all", duration_s=0.5, target_degrees="uniform"
    )
    game.reset(seed=3)
    _, mask = game.target_neighbours
    counts = np.bincount(mask.sum(axis=1), minlength=7)
    assert counts[0] == 0 and counts[1:].min() >= 70, counts  # 100 expected, sd about 9
    g = np.asarray(game.graphs)
    assert (g == g.transpose(0, 2, 1)).all() and g.any(axis=2).all()  # no isolated player
    assert not g[:, np.arange(7), np.arange(7)].any()
    base = VectorMirrorGame(600, max_neighbours=6, group="all", duration_s=0.5)
    base.reset(seed=3)
    assert np.bincount(base.target_neighbours[1].sum(axis=1), minlength=7)[6] < 30
    with pytest.raises(CyberplayerError, match="needs a random topology"):
        VectorMirrorGame(1, topology="ring", target_degrees="uniform")
    with pytest.raises(CyberplayerError, match="unknown target_degrees"):
        VectorMirrorGame(1, target_degrees="sometimes")


@pytest.mark.parametrize("mode", ["shadow", "closed_loop"])
def test_truncation_after_509_steps(mode: str) -> None:
    env = MirrorGameEnv(mode=mode)  # 15 s
    assert env.game.n_samples == 510
    env.reset(seed=0)
    for k in range(1, 510):
        _, _, terminated, truncated, info = env.step(4)
        assert terminated is False
        assert truncated is (k == 509)
    assert info["step"] == 509 and info["t"] == pytest.approx(509 * DT)
    with pytest.raises(ResetNeeded):
        env.step(4)
    env.reset()
    env.step(4)


def test_step_before_reset_raises() -> None:
    with pytest.raises(ResetNeeded):
        MirrorGameEnv(duration_s=SHORT).step(0)
    with pytest.raises(ResetNeeded):
        VectorMirrorGame(2, duration_s=SHORT).step(np.zeros(2, int))


# ------------------------------------------------------------------ vector env


@pytest.mark.parametrize("mode", ["shadow", "closed_loop"])
def test_vector_env_equals_single_envs(mode: str) -> None:
    B, seed = 3, 11
    game = VectorMirrorGame(B, mode=mode, group="validation", duration_s=SHORT)
    singles = [MirrorGameEnv(mode=mode, group="validation", duration_s=SHORT) for _ in range(B)]
    obs, info = game.reset(seed=seed)
    for b, env in enumerate(singles):
        o, i = env.reset(seed=seed + b)
        np.testing.assert_array_equal(obs[b], o)
        np.testing.assert_array_equal(info["graph"][b], i["graph"])
        assert info["n_neighbours"][b] == i["n_neighbours"]
    actions = np.random.default_rng(0).integers(0, 9, (game.n_samples - 1, B))
    for a in actions:
        obs, reward, terminated, truncated, info = game.step(a)
        for b, env in enumerate(singles):
            o, r, te, tr, i = env.step(int(a[b]))
            np.testing.assert_allclose(obs[b], o, rtol=0, atol=1e-14)
            assert reward[b] == pytest.approx(r, rel=1e-12, abs=1e-15)
            assert (terminated[b], truncated[b]) == (te, tr)
            assert info["target_position"][b] == pytest.approx(i["target_position"], abs=1e-14)
    assert truncated.all() and not terminated.any() and len(actions) == n_steps(SHORT) - 1


def test_vector_env_seed_list_and_spaces() -> None:
    game = VectorMirrorGame(2, max_neighbours=3, duration_s=SHORT)
    assert game.observation_space.shape == (2, 12)
    assert game.single_observation_space.shape == (12,)
    assert game.action_space.shape == (2,)
    a = game.reset(seed=[5, 6])[1]["graph"]
    b = game.reset(seed=5)[1]["graph"]
    np.testing.assert_array_equal(a, b)
    with pytest.raises(CyberplayerError, match="2 integers"):
        game.step(np.zeros(3, int))
    with pytest.raises(CyberplayerError, match=r"0\.\.8"):
        game.step(np.array([0, 9]))


# ------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"max_neighbours": 0}, "at least 1"),
        ({"max_neighbours": -2}, "at least 1"),
        ({"max_neighbours": 2.5}, "integer"),
        ({"mode": "open_loop"}, "unknown mode 'open_loop'"),
        ({"topology": "cube"}, "unknown topology 'cube'"),
        ({"group": "nope"}, "unknown group preset 'nope'"),
        ({"target": 4}, r"target must be a player index in 0\.\.3"),
        ({"duration_s": -1.0}, "positive"),
        ({"reward_weights": (0.7, 0.3)}, "three"),
        ({"reward_weights": (0.7, -0.3, 0.0)}, "non-negative"),
        ({"group": "training", "members": presets.group("training")}, "not both"),
        ({"topology": "ring", "adjacency": CUSTOM}, "only to topology='custom'"),
        ({"topology": "complete", "max_neighbours": 2}, "has 3 neighbours"),
        ({"topology": "custom"}, "needs an adjacency"),
        ({"render_mode": "ansi"}, "unknown render_mode 'ansi'"),
    ],
)
def test_bad_arguments_raise(kwargs: dict, match: str) -> None:
    with pytest.raises(CyberplayerError, match=match):
        MirrorGameEnv(**kwargs)
    assert issubclass(CyberplayerError, ValueError)


def test_bad_actions_raise() -> None:
    env = MirrorGameEnv(duration_s=SHORT)
    env.reset(seed=0)
    with pytest.raises(CyberplayerError, match=r"0\.\.8"):
        env.step(9)
    with pytest.raises(CyberplayerError, match="integer"):
        env.step(1.5)  # type: ignore[arg-type]
    env.step(np.int64(3))


def test_signature_driven_cp_observation():
    from cyberplayer.envs.mirror_game import VectorMirrorGame

    base = VectorMirrorGame(2, duration_s=6.0)
    tgt = VectorMirrorGame(2, duration_s=6.0, cp_signature="target")
    ind = VectorMirrorGame(2, duration_s=6.0, cp_signature="independent")
    lead = VectorMirrorGame(2, duration_s=6.0, cp_signature="target", cp_signature_lead=3)
    obs = [g.reset(seed=5)[0] for g in (base, tgt, ind, lead)]
    assert obs[0].shape == (2, 12) and all(o.shape == (2, 13) for o in obs[1:])
    assert tgt.single_observation_space.shape == (13,)
    # Same graphs and VT signatures whatever the CP's signature source.
    np.testing.assert_array_equal(base.graphs, ind.graphs)
    np.testing.assert_array_equal(base._v_sigma, ind._v_sigma)
    a = np.zeros(2, np.int64)
    for k in range(1, 5):
        outs = [g.step_unchecked(a)[0] for g in (base, tgt, ind, lead)]
        np.testing.assert_array_equal(outs[1][:, :12], outs[0])
        # "target": the target VT's own signature velocity at this sample.
        np.testing.assert_array_equal(outs[1][:, 12], tgt._v_sigma[:, tgt.target, k])
        np.testing.assert_array_equal(outs[3][:, 12], tgt._v_sigma[:, tgt.target, k + 3])
        assert not np.allclose(outs[2][:, 12], outs[1][:, 12])
    with pytest.raises(CyberplayerError, match="cp_signature"):
        VectorMirrorGame(1, cp_signature="mine")


def test_target_lead_shifts_the_reward_reference():
    from cyberplayer.envs.mirror_game import VectorMirrorGame

    now = VectorMirrorGame(1, duration_s=6.0)
    ahead = VectorMirrorGame(1, duration_s=6.0, target_lead=4)
    now.reset(seed=2)
    ahead.reset(seed=2)
    a = np.array([4])  # u = 0: the CP's state is the same in both games
    for k in range(1, 10):
        now.step_unchecked(a)
        _, r1 = ahead.step_unchecked(a)
        x = now._x[0]
        v = now._v[0]
        y, vy = now._X[k + 4, 0, now.target], now._V[k + 4, 0, now.target]
        assert r1[0] == pytest.approx(-0.7 * (x - y) ** 2 - 0.3 * (v - vy) ** 2)
    with pytest.raises(CyberplayerError, match="target_lead"):
        VectorMirrorGame(1, mode="closed_loop", target_lead=2)
