"""Known-answer tests of the cyber player's policy interface (cyberplayer.policy)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game import engine
from cyberplayer.policy import (
    ACTIONS,
    MinMaxScaling,
    MLPPolicy,
    Policy,
    build_observation,
    epsilon_greedy,
    observation_size,
)

# CP at (x, v) = (1, 2); players 0..3 at positions 10, 20, 30, 40 with velocities
# 100, 200, 300, 400: errors of real slots are 1 - 10k and 2 - 100k, of ghosts 0.
X, V = 1.0, 2.0
POSITIONS = np.array([10.0, 20.0, 30.0, 40.0])
VELOCITIES = np.array([100.0, 200.0, 300.0, 400.0])

# EXPECTED[N][M]: observation with the first M players as neighbours and N slots.
EXPECTED = {
    1: {
        0: [1, 2, 0, 0],
        1: [10, 100, -9, -98],
    },
    2: {
        0: [1, 2, 1, 2, 0, 0, 0, 0],
        1: [10, 100, 1, 2, -9, -98, 0, 0],
        2: [10, 100, 20, 200, -9, -98, -19, -198],
    },
    3: {
        0: [1, 2, 1, 2, 1, 2, 0, 0, 0, 0, 0, 0],
        1: [10, 100, 1, 2, 1, 2, -9, -98, 0, 0, 0, 0],
        2: [10, 100, 20, 200, 1, 2, -9, -98, -19, -198, 0, 0],
        3: [10, 100, 20, 200, 30, 300, -9, -98, -19, -198, -29, -298],
    },
    4: {
        0: [1, 2, 1, 2, 1, 2, 1, 2, 0, 0, 0, 0, 0, 0, 0, 0],
        1: [10, 100, 1, 2, 1, 2, 1, 2, -9, -98, 0, 0, 0, 0, 0, 0],
        2: [10, 100, 20, 200, 1, 2, 1, 2, -9, -98, -19, -198, 0, 0, 0, 0],
        3: [10, 100, 20, 200, 30, 300, 1, 2, -9, -98, -19, -198, -29, -298, 0, 0],
        4: [10, 100, 20, 200, 30, 300, 40, 400, -9, -98, -19, -198, -29, -298, -39, -398],
    },
}
CASES = [(n, m) for n in EXPECTED for m in EXPECTED[n]]


def test_actions_and_sizes() -> None:
    assert ACTIONS.tolist() == [-4, -2, -1, -0.5, 0, 0.5, 1, 2, 4]
    assert ACTIONS.dtype == np.float64
    assert not ACTIONS.flags.writeable
    assert [observation_size(n) for n in (1, 2, 3, 4)] == [4, 8, 12, 16]
    for bad in (0, -1, 2.5, True):
        with pytest.raises(CyberplayerError, match="neighbour slots"):
            observation_size(bad)  # type: ignore[arg-type]


def _graph_with_cp(neighbours: list[list[int]]) -> np.ndarray:
    """Graphs of players 0..3 and the CP (player 4), one per row of ``neighbours``."""
    g = np.zeros((len(neighbours), 5, 5), dtype=bool)
    for b, nbs in enumerate(neighbours):
        for j in nbs:
            g[b, 4, j] = g[b, j, 4] = True
    return g


def _observe(neighbours: list[list[int]], n: int) -> np.ndarray:
    idx, mask = engine.neighbour_slots(_graph_with_cp(neighbours), 4, n)
    pos = np.append(POSITIONS, X)
    vel = np.append(VELOCITIES, V)
    B = len(neighbours)
    return engine.observe(np.full(B, X), np.full(B, V), pos[idx], vel[idx], mask)


@pytest.mark.parametrize(("n", "m"), CASES)
def test_observation_layout_via_the_engine(n: int, m: int) -> None:
    _, mask = engine.neighbour_slots(_graph_with_cp([list(range(m))]), 4, n)
    assert mask.tolist() == [[k < m for k in range(n)]]
    obs = _observe([list(range(m))], n)
    assert obs.shape == (1, 4 * n)
    assert obs.dtype == np.float64
    np.testing.assert_array_equal(obs[0], EXPECTED[n][m])


@pytest.mark.parametrize(("n", "m"), CASES)
def test_ghost_slots_ignore_their_contents(n: int, m: int) -> None:
    # Slots beyond M hold garbage; the mask alone makes them ghosts.
    y = np.full(n, 1e6)
    vy = np.full(n, -1e6)
    y[:m] = POSITIONS[:m]
    vy[:m] = VELOCITIES[:m]
    mask = np.arange(n) < m
    obs = build_observation(X, V, y, vy, mask)
    assert obs.shape == (4 * n,)
    np.testing.assert_array_equal(obs, EXPECTED[n][m])


def test_batch_of_rows_with_different_neighbour_counts() -> None:
    # Row b is a CP whose neighbours are players 0..b-1.
    obs = _observe([[], [0], [0, 1], [0, 1, 2]], 3)
    np.testing.assert_array_equal(obs, [EXPECTED[3][m] for m in range(4)])


def test_slots_follow_player_order_and_the_signature_input_comes_last() -> None:
    idx, mask = engine.neighbour_slots(_graph_with_cp([[2, 0], [1]]), 4, 3)
    assert idx[mask].tolist() == [0, 2, 1]  # increasing player index within each row
    assert mask.tolist() == [[True, True, False], [True, False, False]]
    pos = np.append(POSITIONS, X)
    vel = np.append(VELOCITIES, V)
    obs = engine.observe(
        np.full(2, X), np.full(2, V), pos[idx], vel[idx], mask, np.array([0.25, -0.5])
    )
    assert obs.shape == (2, 13)
    assert obs[:, -1].tolist() == [0.25, -0.5]
    np.testing.assert_array_equal(obs[1, :12], [20, 200, 1, 2, 1, 2, -19, -198, 0, 0, 0, 0])


def test_too_many_neighbours_for_the_slots_is_refused() -> None:
    with pytest.raises(CyberplayerError, match=r"4 neighbours .* 3 neighbour slots"):
        engine.neighbour_slots(_graph_with_cp([[0, 1, 2, 3]]), 4, 3)


def test_signature_look_ahead_holds_the_last_sample() -> None:
    sigma = np.arange(6.0)[None]
    assert engine.signature_ahead(sigma, 2).tolist() == [[2, 3, 4, 5, 5, 5]]
    assert engine.signature_ahead(sigma, 0).tolist() == [[0, 1, 2, 3, 4, 5]]
    with pytest.raises(CyberplayerError, match=">= 0"):
        engine.signature_ahead(sigma, -1)


def test_build_observation_rejects_mismatched_shapes() -> None:
    with pytest.raises(CyberplayerError, match="shape"):
        build_observation([X, X], [V, V], [[1.0, 2.0]], [[1.0, 2.0]])


def test_build_observation_without_mask_treats_every_slot_as_real() -> None:
    obs = build_observation(X, V, POSITIONS[:2], VELOCITIES[:2])
    np.testing.assert_array_equal(obs, EXPECTED[2][2])


# A hand-made network 4 -> 2 -> 9 (N = 1): the hidden layer reads the first two inputs,
# with inputs atanh(0.5), atanh(-0.5) it outputs (0.5, -0.5); output k is k h1 + h2 + b2_k.
W1 = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
B1 = np.zeros(2)
W2 = np.column_stack([np.arange(9.0), np.ones(9)])
B2 = np.linspace(0.0, 0.8, 9)  # 0.1 k
OBS = np.array([np.arctanh(0.5), np.arctanh(-0.5), 7.0, -7.0])
Q_KNOWN = 0.5 * np.arange(9) - 0.5 + 0.1 * np.arange(9)  # 0.6 k - 0.5


def small_policy(**kwargs: object) -> MLPPolicy:
    return MLPPolicy([W1, W2], [B1, B2], max_neighbours=1, **kwargs)  # type: ignore[arg-type]


def test_mlp_known_outputs() -> None:
    policy = small_policy()
    q = policy.q_values(OBS)
    assert q.shape == (1, 9)
    assert q.dtype == np.float64
    np.testing.assert_allclose(q[0], Q_KNOWN, rtol=0, atol=1e-12)
    np.testing.assert_allclose(policy.q_values(np.stack([OBS, OBS])), [Q_KNOWN, Q_KNOWN])
    assert policy.act(OBS).tolist() == [8]
    assert policy.layer_sizes == [4, 2, 9]


def test_mlp_input_scaling_is_affine_without_clipping() -> None:
    # (x - 1) * 2 - 1: inputs 1.25 and 0.75 give -0.5 and -1.5 (outside [-1, 1]).
    scaling = MinMaxScaling(xoffset=np.ones(4), gain=np.full(4, 2.0), ymin=-1.0)
    policy = small_policy(input_scaling=scaling)
    q = policy.q_values([1.25, 0.75, 0.0, 0.0])
    h = np.tanh([-0.5, -1.5])
    np.testing.assert_allclose(q[0], W2 @ h + B2, rtol=0, atol=1e-12)
    assert scaling.apply([3.0, 0.0, 1.0, 1.0]).tolist() == [3.0, -3.0, -1.0, -1.0]


def test_mlp_output_unscaling() -> None:
    # Reverse mapminmax: (y - ymin) / gain + xoffset with ymin = -1, gain 4, xoffset 10 + k.
    scaling = MinMaxScaling(xoffset=np.linspace(10.0, 18.0, 9), gain=np.full(9, 4.0))
    q = small_policy(output_scaling=scaling).q_values(OBS)[0]
    np.testing.assert_allclose(q, (Q_KNOWN + 1.0) / 4.0 + 10.0 + np.arange(9), atol=1e-12)
    back = scaling.apply(scaling.reverse(np.array([[-3.0, 0.0, 5.0, 1, 1, 1, 1, 1, 1]])))
    np.testing.assert_allclose(back, [[-3.0, 0.0, 5.0, 1, 1, 1, 1, 1, 1]])


def test_minmax_from_range_matches_matlab_fit() -> None:
    s = MinMaxScaling.from_range([0.2, -1.0], [0.6, 3.0])
    np.testing.assert_allclose(s.gain, [5.0, 0.5])
    np.testing.assert_allclose(s.apply([0.2, 3.0]), [-1.0, 1.0])
    with pytest.raises(CyberplayerError, match="zero"):
        MinMaxScaling(xoffset=np.zeros(1), gain=np.zeros(1))
    with pytest.raises(CyberplayerError, match="differ in length"):
        MinMaxScaling(xoffset=np.zeros(2), gain=np.ones(1))


def test_mlp_is_a_policy_and_describes_itself_in_json() -> None:
    policy = small_policy(name="toy", metadata={"source": "hand-made"})
    assert isinstance(policy, Policy)
    info = json.loads(json.dumps(policy.describe()))
    assert info["kind"] == "MLPPolicy"
    assert info["name"] == "toy"
    assert info["layer_sizes"] == [4, 2, 9]
    assert info["observation_size"] == 4
    assert info["actions"] == ACTIONS.tolist()
    assert info["input_scaling"] is None
    assert info["metadata"] == {"source": "hand-made"}


def test_mlp_does_not_modify_inputs_and_holds_read_only_weights() -> None:
    obs = OBS.copy()
    w1 = W1.copy()
    policy = MLPPolicy([w1, W2], [B1, B2], max_neighbours=1)
    policy.q_values(obs)
    np.testing.assert_array_equal(obs, OBS)
    w1[0, 0] = 99.0  # the policy holds its own copy
    np.testing.assert_allclose(policy.q_values(OBS)[0], Q_KNOWN, atol=1e-12)
    assert not policy.weights[0].flags.writeable
    with pytest.raises(dataclasses.FrozenInstanceError):
        policy.name = "other"  # type: ignore[misc]


def test_mlp_rejects_inconsistent_layers() -> None:
    with pytest.raises(CyberplayerError, match=r"layer 1 weights have shape \(2, 4\)"):
        MLPPolicy([W1, W2], [B1, B2], max_neighbours=2)
    with pytest.raises(CyberplayerError, match="layer 2 bias has 8 values"):
        MLPPolicy([W1, W2], [B1, B2[:8]], max_neighbours=1)
    with pytest.raises(CyberplayerError, match="8 outputs but there are 9 actions"):
        MLPPolicy([W1, W2[:8]], [B1, B2[:8]], max_neighbours=1)
    with pytest.raises(CyberplayerError, match="as many bias vectors"):
        MLPPolicy([W1, W2], [B1], max_neighbours=1)
    with pytest.raises(CyberplayerError, match="input scaling has 3 elements"):
        small_policy(input_scaling=MinMaxScaling(np.zeros(3), np.ones(3)))
    with pytest.raises(CyberplayerError, match="NaN"):
        MLPPolicy([W1, W2 * np.nan], [B1, B2], max_neighbours=1)


def test_wrong_observation_size_names_the_sizes() -> None:
    policy = MLPPolicy([np.zeros((9, 12))], [np.zeros(9)], max_neighbours=3)
    msg = r"observation has 11 values but this policy expects 4N = 12 \(N = 3 neighbours\)"
    with pytest.raises(CyberplayerError, match=msg):
        policy.q_values(np.zeros(11))
    with pytest.raises(CyberplayerError, match="observation has 16 values"):
        policy.act(np.zeros((5, 16)))
    with pytest.raises(CyberplayerError, match="more than 2 axes"):
        policy.q_values(np.zeros((2, 2, 12)))
    with pytest.raises(CyberplayerError, match="NaN"):
        policy.q_values(np.full(12, np.nan))
    with pytest.raises(ValueError, match="expects 4N"):  # CyberplayerError is a ValueError
        policy.q_values([])


def test_greedy_ties_go_to_the_lowest_index() -> None:
    q = np.array(
        [
            np.zeros(9),
            [0, 0, 0, 5, 0, 5, 0, 0, 0],
            [-1, -1, -1, -1, -1, -1, -1, -1, -0.5],
            [2, 1, 1, 1, 1, 1, 1, 1, 2],
        ]
    )
    assert epsilon_greedy(q).tolist() == [0, 3, 8, 0]
    policy = MLPPolicy([np.zeros((9, 4))], [np.zeros(9)], max_neighbours=1)
    assert policy.act(np.ones((3, 4))).tolist() == [0, 0, 0]


def test_epsilon_greedy_statistics() -> None:
    n, eps, greedy = 200_000, 0.3, 6
    q = np.zeros((n, 9))
    q[:, greedy] = 1.0
    a = epsilon_greedy(q, np.random.default_rng(12345), eps)
    assert a.shape == (n,)
    freq = np.bincount(a, minlength=9) / n
    # Greedy with probability 1 - eps, plus eps / 9 from exploring onto it.
    p = np.full(9, eps / 9)
    p[greedy] += 1 - eps
    sd = np.sqrt(p * (1 - p) / n)
    assert np.all(np.abs(freq - p) < 5 * sd), (freq, p)


def test_epsilon_one_is_uniform_and_zero_is_greedy() -> None:
    q = np.tile(np.arange(9.0), (90_000, 1))
    freq = np.bincount(epsilon_greedy(q, np.random.default_rng(1), 1.0), minlength=9) / 90_000
    np.testing.assert_allclose(freq, 1 / 9, atol=5 * np.sqrt((1 / 9) * (8 / 9) / 90_000))
    rng = np.random.default_rng(2)
    state = rng.bit_generator.state
    assert np.all(epsilon_greedy(q[:10], rng, 0.0) == 8)
    assert rng.bit_generator.state == state  # epsilon = 0 draws nothing


def test_epsilon_greedy_is_reproducible_and_checks_its_arguments() -> None:
    policy = small_policy()
    obs = np.tile(OBS, (1000, 1))
    a1 = policy.act(obs, np.random.default_rng(7), 0.5)
    a2 = policy.act(obs, np.random.default_rng(7), 0.5)
    np.testing.assert_array_equal(a1, a2)
    assert 0.5 < np.mean(a1 == 8) < 0.6  # about 1 - 0.5 + 0.5 / 9 = 0.556
    with pytest.raises(CyberplayerError, match=r"needs a numpy\.random\.Generator"):
        policy.act(OBS, epsilon=0.1)
    for bad in (-0.1, 1.5, np.nan):
        with pytest.raises(CyberplayerError, match="epsilon must be in"):
            policy.act(OBS, np.random.default_rng(0), bad)
