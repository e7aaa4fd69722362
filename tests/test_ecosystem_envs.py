"""The mirror game in the ecosystem: Gymnasium (single and vector), Stable-Baselines3,
PettingZoo, rendering, and the two-CP example."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from gymnasium.wrappers.vector import NormalizeObservation, RecordEpisodeStatistics
from pettingzoo.test import parallel_api_test, parallel_seed_test
from stable_baselines3 import DQN
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor

import cyberplayer  # noqa: F401  (registers the environment)
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.envs import ENV_ID, MirrorGameEnv
from cyberplayer.envs import render as render_mod
from cyberplayer.envs.pettingzoo import MirrorGameParallelEnv
from cyberplayer.envs.sb3 import MirrorGameVecEnv
from cyberplayer.envs.vector import MirrorGameVectorEnv
from cyberplayer.game.engine import tracking_reward
from cyberplayer.policy import ACTIONS

SHORT = 2.0  # seconds: 75 samples, 74 steps per episode
STEPS = 74
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "two_cps.py"


# --------------------------------------------------------------- single env, rendering


def test_gymnasium_check_env_with_every_render_mode_it_declares() -> None:
    env = gym.make(ENV_ID, duration_s=SHORT, render_mode="rgb_array").unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env)  # has a spec: remakes the env in each declared render mode
    messages = [str(w.message) for w in caught]
    assert all("infinity" in m for m in messages), messages  # honest unbounded velocities
    assert env.metadata["render_fps"] == pytest.approx(100 / 3)


def test_rgb_array_frame_has_a_dot_per_player_at_its_position() -> None:
    env = MirrorGameEnv(duration_s=SHORT, render_mode="rgb_array")
    env.reset(seed=4)
    for _ in range(30):
        env.step(8)
    img = env.render()
    assert img is not None and img.shape == (5 * 24, 320, 3) and img.dtype == np.uint8
    cp_x, vt_x = env.game.positions()
    xs = [*vt_x[0].tolist(), float(cp_x[0])]
    colours = [render_mod.VT_COLOUR] * 3 + [render_mod.TARGET_COLOUR, render_mod.CP_COLOUR]
    for lane, (x, colour) in enumerate(zip(xs, colours, strict=True)):
        row = img[lane * 24 + 12]
        on = np.flatnonzero((row == colour).all(axis=1))
        # A dot of radius 7 centred on the position's column, 320 px for the track + margins.
        assert on.min() == render_mod.column(x) - 7 and on.max() == render_mod.column(x) + 7
    assert render_mod.column(-0.5) == 12 and render_mod.column(0.5) == 307
    with pytest.warns(UserWarning, match="render\\(\\) needs a render_mode"):
        assert MirrorGameEnv(duration_s=SHORT).render() is None


def test_human_mode_is_refused_without_a_display(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    with pytest.raises(CyberplayerError, match="render_mode='human' needs a display: no display"):
        MirrorGameEnv(render_mode="human")
    with pytest.raises(CyberplayerError, match="unknown render_mode 'ansi'"):
        MirrorGameEnv(render_mode="ansi")
    assert MirrorGameEnv().metadata["render_modes"] == ["rgb_array"]
    assert MirrorGameEnv.metadata["render_modes"] == ["rgb_array", "human"]
    assert render_mod.has_display({"WAYLAND_DISPLAY": "wayland-0"}, "linux")
    assert render_mod.has_display({}, "darwin") and not render_mod.has_display({}, "linux")


def test_sb3_check_env_and_make_vec_env_with_its_defaults() -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(MirrorGameEnv(duration_s=SHORT))
    assert [str(w.message) for w in caught] == []
    venv = make_vec_env(ENV_ID)  # one Monitor-wrapped env made with render_mode="rgb_array"
    assert isinstance(venv, DummyVecEnv) and venv.render_mode == "rgb_array"
    obs = venv.reset()
    assert obs.shape == (1, 12) and not obs.any()
    frame = venv.render()
    assert frame is not None and frame.shape == (120, 320, 3)
    for k in range(1, 510):  # a 15 s trial: 509 steps
        obs, _, dones, infos = venv.step(np.array([4]))
        assert bool(dones[0]) is (k == 509)
    assert infos[0]["episode"]["l"] == 509 and infos[0]["TimeLimit.truncated"]
    assert infos[0]["terminal_observation"].any() and not obs.any()  # then the reset


# ------------------------------------------------------------------ Gymnasium vector env


def test_make_vec_gives_the_fast_vector_env() -> None:
    envs = gym.make_vec(
        ENV_ID, num_envs=64, vectorization_mode="vector_entry_point", duration_s=SHORT
    )
    assert type(envs) is MirrorGameVectorEnv and isinstance(envs, VectorEnv)
    assert envs.num_envs == 64 and envs.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    single = MirrorGameEnv()
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space == gym.spaces.Discrete(9)
    assert envs.observation_space == batch_space(single.observation_space, 64)
    assert envs.action_space == batch_space(single.action_space, 64)
    assert envs.observation_space.shape == (64, 12) and envs.spec is not None
    obs, infos = envs.reset(seed=0)
    assert obs in envs.observation_space and infos["_graph"].all()
    assert type(gym.make_vec(ENV_ID, num_envs=2)) is MirrorGameVectorEnv  # the default mode
    for bad, match in ((0, "at least 1"), (2.5, "integer"), (True, "integer")):
        with pytest.raises(CyberplayerError, match=match):
            gym.make_vec(ENV_ID, num_envs=bad)
    with pytest.raises(CyberplayerError, match="unknown render_mode 'human'"):
        MirrorGameVectorEnv(2, render_mode="human")


def _assert_infos_equal(a: dict[str, Any], b: dict[str, Any]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        x, y = np.asarray(a[key]), np.asarray(b[key])
        assert x.dtype == y.dtype and x.shape == y.shape, key
        if x.dtype.kind == "f":
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-14, err_msg=key)
        else:
            assert x.tolist() == y.tolist(), key


@pytest.mark.parametrize("mode", ["shadow", "closed_loop"])
def test_fast_vector_env_equals_gymnasiums_sync_vector_env(mode: str) -> None:
    # Same seeds, same actions, across two autoresets: the same observations, rewards,
    # flags and infos (keys, masks, dtypes) as SyncVectorEnv over single environments.
    kw = {"num_envs": 3, "duration_s": SHORT, "mode": mode}
    fast = gym.make_vec(ENV_ID, vectorization_mode="vector_entry_point", **kw)
    sync = gym.make_vec(ENV_ID, vectorization_mode="sync", **kw)
    assert sync.metadata["autoreset_mode"] is fast.metadata["autoreset_mode"]
    out_f, out_s = fast.reset(seed=21), sync.reset(seed=21)
    np.testing.assert_array_equal(out_f[0], out_s[0])
    _assert_infos_equal(out_f[1], out_s[1])
    actions = np.random.default_rng(2).integers(0, 9, (2 * (STEPS + 1) + 5, 3))
    for a in actions:
        f, s = fast.step(a), sync.step(a)
        np.testing.assert_allclose(f[0], s[0], rtol=0, atol=1e-14)
        np.testing.assert_allclose(f[1], s[1], rtol=1e-12, atol=1e-15)
        np.testing.assert_array_equal(f[2], s[2])
        np.testing.assert_array_equal(f[3], s[3])
        _assert_infos_equal(f[4], s[4])
    sync.close()


def test_next_step_autoreset_with_known_answers() -> None:
    envs = MirrorGameVectorEnv(4, duration_s=SHORT)
    envs.reset(seed=7)
    for k in range(1, STEPS + 1):
        obs, rewards, terminations, truncations, infos = envs.step(np.full(4, 8))
        assert not terminations.any() and bool(truncations.all()) is (k == STEPS)
    assert obs.any() and (rewards < 0).all() and infos["step"].tolist() == [STEPS] * 4
    # The step after the end ignores its actions and returns the next trials' start: every
    # agent at rest at 0 (all-zero observations), reward 0, flags False, step 0.
    obs, rewards, terminations, truncations, infos = envs.step(np.full(4, 0))
    assert not obs.any() and not rewards.any() and not (terminations | truncations).any()
    assert infos["step"].tolist() == [0] * 4 and infos["_step"].all()
    # ... the second episode of each sub-environment: MirrorGameEnv's after reset(seed=7 + b)
    # and an unseeded reset().
    for b in range(4):
        single = MirrorGameEnv(duration_s=SHORT)
        single.reset(seed=7 + b)
        np.testing.assert_array_equal(infos["graph"][b], single.reset()[1]["graph"])
    obs, rewards, _, _, infos = envs.step(np.full(4, 8))
    assert obs.any() and (rewards < 0).all() and infos["step"].tolist() == [1] * 4


def test_gymnasium_vector_wrappers_accept_it() -> None:
    envs = NormalizeObservation(RecordEpisodeStatistics(MirrorGameVectorEnv(3, duration_s=SHORT)))
    envs.reset(seed=0)
    total = np.zeros(3)
    for _ in range(STEPS):
        _, rewards, _, _, infos = envs.step(np.full(3, 2))
        total += rewards
    assert infos["episode"]["l"].tolist() == [STEPS] * 3
    np.testing.assert_allclose(infos["episode"]["r"], total)
    frames = MirrorGameVectorEnv(2, duration_s=SHORT, render_mode="rgb_array")
    frames.reset(seed=0)
    assert [f.shape for f in frames.render() or ()] == [(120, 320, 3)] * 2


# ---------------------------------------------------------------- Stable-Baselines3 adapter


@pytest.mark.parametrize("mode", ["shadow", "closed_loop"])
def test_sb3_adapter_equals_dummy_vec_env_of_single_envs(mode: str) -> None:
    fast = MirrorGameVecEnv(3, duration_s=SHORT, mode=mode)
    dummy = DummyVecEnv([lambda: MirrorGameEnv(duration_s=SHORT, mode=mode)] * 3)
    assert fast.seed(5) == dummy.seed(5) == [5, 6, 7]
    np.testing.assert_array_equal(fast.reset(), dummy.reset())
    assert fast.reset_infos[2].keys() == dummy.reset_infos[2].keys()
    actions = np.random.default_rng(3).integers(0, 9, (STEPS + 3, 3))
    for k, a in enumerate(actions, start=1):
        f, d = fast.step(a), dummy.step(a)
        np.testing.assert_allclose(f[0], d[0], rtol=0, atol=1e-14)
        assert f[1].dtype == d[1].dtype == np.float32
        np.testing.assert_allclose(f[1], d[1], rtol=1e-6)
        assert f[2].tolist() == d[2].tolist() == [k == STEPS] * 3
        for fi, di in zip(f[3], d[3], strict=True):
            assert fi.keys() == di.keys()
            assert fi["TimeLimit.truncated"] is di["TimeLimit.truncated"] is (k == STEPS)
            assert fi["neighbours"] == di["neighbours"] and fi["step"] == di["step"]
            np.testing.assert_allclose(fi["target_position"], di["target_position"], atol=1e-14)
            if k == STEPS:  # the last observation kept, the reset one returned
                np.testing.assert_allclose(
                    fi["terminal_observation"], di["terminal_observation"], atol=1e-14
                )
        assert bool(f[0].any()) is (k != STEPS)  # the reset observation is all zeros


def test_sb3_adapter_sub_environment_methods() -> None:
    venv = MirrorGameVecEnv(3, duration_s=SHORT, render_mode="rgb_array")
    venv.seed(0)
    venv.reset()
    assert venv.get_attr("render_mode") == ["rgb_array"] * 3
    assert venv.get_attr("max_neighbours", indices=[1]) == [3]
    assert venv.get_attr("observation_space")[0] == MirrorGameEnv().observation_space
    np.testing.assert_array_equal(venv.get_attr("graph", 2)[0], venv.game.graphs[2])
    venv.set_attr("label", "cp", indices=[0, 2])
    assert venv.get_attr("label", [0, 2]) == ["cp", "cp"] and not venv.has_attr("label")
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        venv.get_attr("nothing")
    frames = venv.env_method("render", indices=[1])
    assert frames[0].shape == (120, 320, 3)
    assert venv.render().shape == (240, 640, 3)  # SB3 tiles the three frames 2 x 2
    assert venv.env_is_wrapped(gym.Wrapper) == [False] * 3
    seeds = venv.seed()
    assert len(seeds) == 3 and seeds[1] == seeds[0] + 1  # type: ignore[operator]
    with pytest.raises(CyberplayerError, match=r"0\.\.8"):
        venv.step(np.array([0, 1, 9]))
    monitored = VecMonitor(MirrorGameVecEnv(2, duration_s=SHORT))
    monitored.reset()
    for _ in range(STEPS):
        _, _, _, infos = monitored.step(np.array([4, 4]))
    assert infos[0]["episode"]["l"] == STEPS


def _mean_reward(policy: Any, seed: int, n: int = 16) -> float:
    """Mean reward per step over one trial of ``n`` envs (policy None: uniform random)."""
    venv = MirrorGameVecEnv(n, duration_s=1.0)
    venv.seed(seed)
    obs = venv.reset()
    rng = np.random.default_rng(seed)
    total, steps, done = 0.0, 0, False
    while not done:
        a = rng.integers(0, 9, n) if policy is None else policy(obs)
        obs, rewards, dones, _ = venv.step(a)
        total += float(rewards.mean())
        steps += 1
        done = bool(dones.all())
    return total / steps


def test_sb3_dqn_learns_on_the_adapter() -> None:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        model = DQN(
            "MlpPolicy",
            MirrorGameVecEnv(8, duration_s=1.0),
            learning_starts=256,
            buffer_size=20_000,
            batch_size=64,
            gamma=0.9,
            learning_rate=1e-3,
            train_freq=1,
            gradient_steps=2,
            target_update_interval=100,
            exploration_fraction=0.5,
            exploration_final_eps=0.05,
            policy_kwargs={"net_arch": [64, 64]},
            seed=0,
            device="cpu",
        )
        model.learn(2000)
    finally:
        torch.set_num_threads(threads)
    trained = _mean_reward(lambda obs: model.predict(obs, deterministic=True)[0], 1000)
    random = _mean_reward(None, 1000)
    still = _mean_reward(lambda obs: np.full(len(obs), 4), 1000)  # u = 0: the CP stays at 0
    assert trained > still > random, (trained, still, random)


# ---------------------------------------------------------------------------- PettingZoo


@pytest.mark.parametrize("mode", ["closed_loop", "shadow"])
def test_pettingzoo_api_and_seed_tests(mode: str, capsys: pytest.CaptureFixture[str]) -> None:
    parallel_api_test(MirrorGameParallelEnv(controlled=(1, 3), duration_s=SHORT, mode=mode))
    parallel_seed_test(lambda: MirrorGameParallelEnv(duration_s=SHORT, mode=mode))
    assert capsys.readouterr().out == "Passed Parallel API test\n"


@pytest.mark.parametrize("mode", ["closed_loop", "shadow"])
def test_one_controlled_target_seat_is_the_single_env(mode: str) -> None:
    par = MirrorGameParallelEnv(controlled=[3], duration_s=SHORT, mode=mode)
    single = MirrorGameEnv(duration_s=SHORT, mode=mode)
    obs, infos = par.reset(seed=8)
    o, i = single.reset(seed=8)
    np.testing.assert_array_equal(obs["player_3"], o)
    assert infos["player_3"].keys() == i.keys()
    for a in np.random.default_rng(4).integers(0, 9, STEPS):
        obs, rewards, terms, truncs, infos = par.step({"player_3": int(a)})
        o, r, te, tr, i = single.step(int(a))
        np.testing.assert_allclose(obs["player_3"], o, rtol=0, atol=1e-14)
        assert rewards["player_3"] == pytest.approx(r, rel=1e-12, abs=1e-15)
        assert (terms["player_3"], truncs["player_3"]) == (te, tr)
        for key in ("target_position", "neighbour_mean", "cp_velocity"):
            assert infos["player_3"][key] == pytest.approx(i[key], abs=1e-14)
    assert tr and par.agents == []
    with pytest.raises(ResetNeeded):
        par.step({})


def test_agents_see_each_other_and_are_rewarded_against_their_references() -> None:
    env = MirrorGameParallelEnv(controlled=(2, 3), topology="complete", duration_s=SHORT)
    obs, _ = env.reset(seed=1)
    assert env.possible_agents == ["player_2", "player_3"] and not obs["player_2"].any()
    for _ in range(40):
        actions = {"player_2": 8, "player_3": 4}
        obs, rewards, _, _, infos = env.step(actions)
        me, other = infos["player_3"], infos["player_2"]
        # Seat 3's neighbours 0, 1, 2 fill its slots: slot 3 is the other agent, as it is.
        assert obs["player_3"][4:6].tolist() == [other["cp_position"], other["cp_velocity"]]
        assert obs["player_3"][10] == me["cp_position"] - other["cp_position"]
        for agent, a in actions.items():
            inf = infos[agent]
            expected = tracking_reward(
                inf["cp_position"],
                inf["cp_velocity"],
                ACTIONS[a],
                inf["target_position"],
                inf["target_velocity"],
            )
            assert rewards[agent] == pytest.approx(float(expected), rel=1e-12)
        assert me["cp_position"] == 0.0  # u = 0 from rest: the HKB oscillator stays at 0
    assert other["cp_position"] > 0.1 and me["neighbours"] == (0, 1, 2)
    # Rows: seats 0..3 as played, then the references of seats 2 and 3.
    state = env.state()
    assert state.shape == (12,) and state[2] == other["cp_position"]
    assert (state[4], state[5]) == (other["target_position"], me["target_position"])


def test_random_graphs_are_redrawn_for_every_controlled_seat() -> None:
    env = MirrorGameParallelEnv(controlled=(0, 3), max_neighbours=1, duration_s=0.5)
    env.reset(seed=3)
    graphs = set()
    for _ in range(10):
        _, infos = env.reset()
        graph = infos["player_0"]["graph"]
        assert graph[[0, 3]].sum(axis=1).tolist() == [1, 1]
        assert infos["player_3"]["n_neighbours"] == 1
        graphs.add(graph.tobytes())
    assert len(graphs) > 1
    img = MirrorGameParallelEnv(render_mode="rgb_array", duration_s=0.5)
    img.reset(seed=0)
    frame = img.render()
    assert frame is not None and frame.shape == (8 * 24, 320, 3)  # 4 seats + 4 references


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"controlled": ()}, "at least one"),
        ({"controlled": (1, 1)}, "distinct"),
        ({"controlled": ("a",)}, "seat indices"),
        ({"controlled": (4,)}, r"seats must be player indices in 0\.\.3"),
        ({"topology": "complete", "max_neighbours": 2}, "player 0 has 3 neighbours"),
        ({"render_mode": "human"}, "unknown render_mode 'human'"),
        ({"mode": "open_loop"}, "unknown mode"),
    ],
)
def test_pettingzoo_bad_arguments(kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(CyberplayerError, match=match):
        MirrorGameParallelEnv(**kwargs)


def test_pettingzoo_bad_actions() -> None:
    env = MirrorGameParallelEnv(controlled=(2, 3), duration_s=SHORT)
    with pytest.raises(ResetNeeded):
        env.step({"player_2": 0, "player_3": 0})
    env.reset(seed=0)
    with pytest.raises(CyberplayerError, match=r"missing \['player_3'\]"):
        env.step({"player_2": 0})
    with pytest.raises(CyberplayerError, match=r"unknown \['player_9'\]"):
        env.step({"player_2": 0, "player_3": 0, "player_9": 1})
    with pytest.raises(CyberplayerError, match=r"player_3 must be an index in 0\.\.8"):
        env.step({"player_2": 0, "player_3": 9})


# ------------------------------------------------------------------ example, lazy imports


def test_two_cps_example_trains_and_validates_both(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    spec = importlib.util.spec_from_file_location("two_cps", EXAMPLE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "two_cps", module)  # for its dataclass
    spec.loader.exec_module(module)
    argv = ["--trials", "2", "--validation-trials", "1", "--duration", "0.5"]
    table = module.main(argv)
    out = capsys.readouterr().out
    assert list(table) == ["player_2", "player_3"]
    for agent, row in table.items():
        assert sorted(row) == sorted(
            f"{m}_{who}"
            for m in ("reward", "rms_to_reference", "rms_gap")
            for who in ("cp", "random")
        )
        assert row["reward_cp"] < 0 and row["reward_random"] < 0 and row["rms_to_reference_cp"] > 0
        assert agent in out
    assert "trained 2 agents for 2 trials (118 steps each)" in out
    assert module.main(argv) == table  # seeded: the same run again


def test_the_package_imports_without_sb3_and_pettingzoo() -> None:
    code = (
        "import sys, gymnasium, cyberplayer.envs; "
        "print('stable_baselines3' in sys.modules, 'pettingzoo' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]
