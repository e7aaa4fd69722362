"""Group simulation throughput: the paper's validation workload (60 trials of 60 s)."""

from __future__ import annotations

import time

import numpy as np

from cyberplayer.game import presets
from cyberplayer.game.simulation import simulate


def run(quick: bool = False) -> dict[str, float]:
    agents = presets.group("validation")
    simulate(agents, duration_s=2.0, n_trials=2, seed=0)  # warm-up (JIT)
    trials = 6 if quick else 60
    t0 = time.perf_counter()
    res = simulate(agents, duration_s=60.0, n_trials=trials, seed=0)
    wall = time.perf_counter() - t0
    steps = res.x.shape[0] * res.x.shape[1] * (res.x.shape[2] - 1)
    sig = presets.paper_vt(4).signature
    rng = np.random.default_rng(0)
    reps = 20 if quick else 200
    t0 = time.perf_counter()
    for _ in range(reps):
        sig.generate(60.0, rng)
    gen_ms = (time.perf_counter() - t0) / reps * 1e3
    return {
        "signature_builtin_generate_60s_ms": gen_ms,
        f"simulate_{trials}x60s_validation_group_wall_s": wall,
        "simulate_us_per_agent_step": wall / steps * 1e6,
        "simulate_realtime_factor": trials * 60.0 / wall,
    }
