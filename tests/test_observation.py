"""The observation module (cyberplayer.policy.observation) against known answers, and the
readers that must agree with it: the env's space, the engine, the learner's scaling."""

from __future__ import annotations

import numpy as np
import pytest

import cyberplayer.policy as policy_pkg
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game import engine
from cyberplayer.learn.dqn import input_scaling
from cyberplayer.policy import observation as ob


def test_layout_names_and_columns_follow_the_table() -> None:
    states = ["y1", "v1", "y2", "v2", "y3", "v3"]
    assert ob.input_names(3) == [*states, "x-y1", "v-v1", "x-y2", "v-v2", "x-y3", "v-v3"]
    assert ob.input_names(1, 1) == ["y1", "v1", "x-y1", "v-v1", "sigma_v"]
    names = ob.input_names(3, 1)
    for field in (*ob.SLOT_FIELDS, ob.SIGNATURE_FIELD):
        cols = range(len(names))[ob.columns(field.name, 3)]
        expected = [k for k, n in enumerate(names) if n.rstrip("0123456789") == field.name]
        assert list(cols) == expected
    with pytest.raises(CyberplayerError, match="unknown observation field 'z'"):
        ob.columns("z", 3)


def test_a_built_observation_puts_each_named_value_in_its_column() -> None:
    # CP at (0.1, 0.3); slot k real with (y, v) = (0.1 k, k), the last slot a ghost.
    x, v = 0.1, 0.3
    y, vy = np.array([0.1, 0.2, 0.0]), np.array([1.0, 2.0, 0.0])
    obs = ob.build_observation(x, v, y, vy, [True, True, False], sigma=0.7)
    by_name = dict(zip(ob.input_names(3, 1), obs.tolist(), strict=True))
    assert by_name["y2"] == 0.2 and by_name["v2"] == 2.0
    assert by_name["x-y1"] == pytest.approx(0.0) and by_name["v-v2"] == pytest.approx(-1.7)
    assert (by_name["y3"], by_name["v3"], by_name["x-y3"], by_name["v-v3"]) == (x, v, 0, 0)
    assert by_name["sigma_v"] == 0.7
    assert obs.shape == (ob.observation_size(3, ob.SIGNATURE_INPUTS),) == (13,)
    with pytest.raises(CyberplayerError, match="one signature input per row"):
        ob.build_observation([x, x], [v, v], [y, y], [vy, vy], sigma=[0.1, 0.2, 0.3])


def test_sizes_bounds_and_signature_inputs() -> None:
    assert [ob.observation_size(n) for n in (1, 3, 8)] == [4, 12, 32]
    assert ob.observation_size(3, 1) == 13 and ob.signature_inputs(True) == 1
    assert ob.signature_inputs(False) == 0
    low, high = ob.bounds(2, 1)
    inf = np.inf
    assert low.tolist() == [-0.5, -inf, -0.5, -inf, -1.0, -inf, -1.0, -inf, -inf]
    assert high.tolist() == [0.5, inf, 0.5, inf, 1.0, inf, 1.0, inf, inf]
    for bad in (0, -2, 1.5, True):
        with pytest.raises(CyberplayerError, match="neighbour slots"):
            ob.observation_size(bad)  # type: ignore[arg-type]


def test_the_input_scalings_map_the_documented_ranges_to_minus_one_one() -> None:
    lo, hi = ob.scaling_range("physical", 2, 1)
    assert hi.tolist() == [0.5, 2.0, 0.5, 2.0, 1.0, 4.0, 1.0, 4.0, 2.0]
    np.testing.assert_array_equal(lo, -hi)
    for kind, (a, b) in (("physical", (lo, hi)), ("unit", (np.zeros(9), np.ones(9)))):
        s = input_scaling(kind, 2, 1)
        np.testing.assert_allclose(s.apply(a), -1.0, atol=1e-15)
        np.testing.assert_allclose(s.apply(b), 1.0, atol=1e-15)
    assert ob.INPUT_SCALINGS == ("unit", "physical")
    with pytest.raises(CyberplayerError, match="unknown input scaling 'raw'"):
        ob.scaling_range("raw", 2)


@pytest.mark.parametrize("signature", [None, "independent"])
def test_the_env_space_and_observations_are_the_modules(signature) -> None:  # type: ignore[no-untyped-def]
    from cyberplayer.envs.mirror_game import MirrorGameEnv

    env = MirrorGameEnv(max_neighbours=3, cp_signature=signature)
    sig = ob.signature_inputs(signature is not None)
    low, high = ob.bounds(3, sig)
    np.testing.assert_array_equal(env.observation_space.low, low)
    np.testing.assert_array_equal(env.observation_space.high, high)
    obs, _ = env.reset(seed=1)
    assert obs.shape == (ob.observation_size(3, sig),) and env.observation_space.contains(obs)


def test_engine_observe_is_build_observation_with_the_signature_last() -> None:
    rng = np.random.default_rng(0)
    x, v, y, vy = (
        rng.normal(size=2),
        rng.normal(size=2),
        rng.normal(size=(2, 3)),
        rng.normal(size=(2, 3)),
    )
    mask = np.array([[True, False, False], [True, True, True]])
    sigma = np.array([0.5, -0.5])
    got = engine.observe(x, v, y, vy, mask, sigma)
    np.testing.assert_array_equal(got[:, :12], ob.build_observation(x, v, y, vy, mask))
    np.testing.assert_array_equal(got[:, 12], sigma)


def test_the_package_re_exports_every_public_name_of_its_modules() -> None:
    from cyberplayer.policy import actions, mlp, plugins, protocol

    for module, names in (
        (
            actions,
            ["ACTIONS", "ACTION_SCALE_RANGE", "action_set", "action_scale", "epsilon_greedy"],
        ),
        (ob, ["build_observation", "check_observation", "observation_size", "SIGNATURE_INPUTS"]),
        (protocol, ["Policy", "check_policy", "POLICY_MEMBERS"]),
        (plugins, ["policy_from_spec"]),
        (mlp, ["MinMaxScaling", "MLPPolicy", "mlp_forward"]),
    ):
        for name in names:
            assert getattr(policy_pkg, name) is getattr(module, name), name
            assert name in policy_pkg.__all__
