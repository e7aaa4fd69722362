"""Does the compiled replay sampler (``cyberplayer.learn.fast_random``) matter end to end?

A training step of the default trainer is one compiled call
(:meth:`~cyberplayer.learn.numpy_learner.FastQLearner.replay_step`: the buffer's add, the
mini-batch draw, the fused update, the next greedy action). Its mini-batch rows are drawn
either inside that call from the generator's own state (``sampler="compiled"``, the
ctypes reimplementation of NumPy's bounded integers) or by ``Generator.integers`` before
it (``sampler="numpy"``). Both draw the same numbers (``tests/test_agents.py`` checks the
trainings are identical to the bit), so the only difference is time.

Measured in the same run, interleaved, on the default preset's training (its lead
calibration excluded): trials per second of each, their ratio, and the draw alone
(``rng.integers(0, n, 32)`` from Python against the compiled fill).
"""

from __future__ import annotations

import time

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from cyberplayer.learn import DQNTrainer, preset
from cyberplayer.learn.fast_random import NEXT_UINT32, lemire_fill


def _trainer(sampler: str) -> DQNTrainer:
    # The paper's fixed leads: no calibration run before the trials being timed.
    cfg = preset("default", anticipation="fixed", learning_starts=32)
    tr = DQNTrainer(cfg, seed=0)
    tr.learner.sampler = sampler
    tr.run_trial()  # warm-up (JIT, caches)
    return tr


def _trials_per_s(rounds: int, trials: int) -> dict[str, float]:
    """Both samplers' trials/s, alternating rounds so that load on the machine hits both."""
    trainers = {s: _trainer(s) for s in ("compiled", "numpy")}
    spent = dict.fromkeys(trainers, 0.0)
    for _ in range(rounds):
        for name, tr in trainers.items():
            t0 = time.perf_counter()
            for _ in range(trials):
                tr.run_trial()
            spent[name] += time.perf_counter() - t0
    a, b = trainers["compiled"], trainers["numpy"]
    if not np.array_equal(a.learner.online.flat, b.learner.online.flat):
        raise AssertionError("the two samplers trained different networks")
    return {name: rounds * trials / s for name, s in spent.items()}


def _draw_us(reps: int) -> tuple[float, float]:
    """Median time of one 32-row draw from 200,000: NumPy's call, and the compiled fill."""
    rng = np.random.default_rng(0)
    out = np.empty(32, np.int64)
    address = rng.bit_generator.ctypes.state_address
    lemire_fill(NEXT_UINT32, address, 200_000, out)
    numpy_t, compiled_t = np.empty(reps), np.empty(reps)
    for k in range(reps):
        t0 = time.perf_counter()
        rng.integers(0, 200_000, 32)
        t1 = time.perf_counter()
        lemire_fill(NEXT_UINT32, address, 200_000, out)
        compiled_t[k] = time.perf_counter() - t1
        numpy_t[k] = t1 - t0
    return float(np.median(numpy_t) * 1e6), float(np.median(compiled_t) * 1e6)


def run(quick: bool = False) -> dict[str, float]:
    torch.set_num_threads(1)
    with threadpool_limits(1):
        rate = _trials_per_s(1 if quick else 3, 2 if quick else 5)
        numpy_us, compiled_us = _draw_us(2000 if quick else 20000)
    return {
        "fast_random_train_trials_per_s_compiled": rate["compiled"],
        "fast_random_train_trials_per_s_numpy": rate["numpy"],
        "fast_random_train_compiled_vs_numpy": rate["compiled"] / rate["numpy"],
        "fast_random_draw_us_numpy": numpy_us,
        "fast_random_draw_us_compiled": compiled_us,
    }


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key}: {value:.6g}")
