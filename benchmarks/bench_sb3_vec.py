"""Stable-Baselines3 DQN on the fast VecEnv adapter vs ``DummyVecEnv`` of single envs.

Environment steps per second of SB3's ``DQN.learn`` (one gradient step per vector step,
the paper's network and hyper-parameters as in ``bench_dqn``), with the same number of
environments (16 trials of ``cyberplayer/MirrorGame-v0``, training group, 15 s trials)
in each mode, on :class:`cyberplayer.envs.sb3.MirrorGameVecEnv` (one
:class:`~cyberplayer.envs.VectorMirrorGame` stepping every trial with arrays) and on SB3's
``DummyVecEnv`` over 16 :class:`~cyberplayer.envs.MirrorGameEnv`, measured in the same
run, one torch/BLAS thread; each measurement spans two whole trials (resets included).
The ``raw`` figures step the same vector environments with random actions, no learning.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from threadpoolctl import threadpool_limits

from benchmarks.bench_dqn import paper_sb3_dqn
from cyberplayer.envs import MirrorGameEnv
from cyberplayer.envs.sb3 import MirrorGameVecEnv

N_ENVS = 16


def _learn_rate(venv: VecEnv, trial_steps: int, trials: int) -> float:
    model = paper_sb3_dqn(venv)
    model.learn(total_timesteps=10 * N_ENVS)  # warm-up
    steps = trials * trial_steps * N_ENVS
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - t0)


def _raw_rate(venv: VecEnv, trial_steps: int, trials: int) -> float:
    rng = np.random.default_rng(0)
    venv.seed(0)
    venv.reset()
    venv.step(rng.integers(0, 9, N_ENVS))  # warm-up
    t0 = time.perf_counter()
    for _ in range(trials * trial_steps):
        venv.step(rng.integers(0, 9, N_ENVS))
    return trials * trial_steps * N_ENVS / (time.perf_counter() - t0)


def run(quick: bool = False) -> dict[str, float]:
    kw: dict[str, Any] = {"duration_s": 2.0 if quick else 15.0}
    trial_steps = MirrorGameEnv(**kw).game.n_samples - 1
    out: dict[str, float] = {}
    torch.set_num_threads(1)
    with threadpool_limits(1):
        for mode in ("shadow", "closed_loop"):
            fast_env = MirrorGameVecEnv(N_ENVS, mode=mode, **kw)
            dummy_env = DummyVecEnv([lambda m=mode: MirrorGameEnv(mode=m, **kw)] * N_ENVS)
            fast = _learn_rate(fast_env, trial_steps, 2)
            dummy = _learn_rate(dummy_env, trial_steps, 2)
            raw_fast = _raw_rate(fast_env, trial_steps, 2)
            raw_dummy = _raw_rate(dummy_env, trial_steps, 2)
            out[f"sb3_dqn_{mode}_vec_env_steps_per_s"] = fast
            out[f"sb3_dqn_{mode}_dummy_vec_env_steps_per_s"] = dummy
            out[f"sb3_dqn_{mode}_vec_vs_dummy"] = fast / dummy
            out[f"sb3_raw_{mode}_vec_env_steps_per_s"] = raw_fast
            out[f"sb3_raw_{mode}_dummy_vec_env_steps_per_s"] = raw_dummy
            out[f"sb3_raw_{mode}_vec_vs_dummy"] = raw_fast / raw_dummy
    return out
