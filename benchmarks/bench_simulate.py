"""Group simulation throughput: the paper's validation workload (60 trials of 60 s)."""

from __future__ import annotations

import time

from cyberplayer import presets
from cyberplayer.simulate import simulate


def run(quick: bool = False) -> dict[str, float]:
    agents = presets.group("validation")
    simulate(agents, duration_s=2.0, n_trials=2, seed=0)  # warm-up (JIT)
    trials = 6 if quick else 60
    t0 = time.perf_counter()
    res = simulate(agents, duration_s=60.0, n_trials=trials, seed=0)
    wall = time.perf_counter() - t0
    steps = res.x.shape[0] * res.x.shape[1] * (res.x.shape[2] - 1)
    return {
        f"simulate_{trials}x60s_validation_group_wall_s": wall,
        "simulate_us_per_agent_step": wall / steps * 1e6,
        "simulate_realtime_factor": trials * 60.0 / wall,
    }
