"""Virtual-trainer optimal-control step: accuracy and speed against scipy's solve_bvp.

Baseline (measured in the same run): :func:`scipy.integrate.solve_bvp` with the original's
setting (6-point mesh, guess [x, v, 1, 0], tolerance 0.1), one call per agent-step, with an
analytic Jacobian (which makes the baseline faster, not slower).
"""

from __future__ import annotations

import time

import numpy as np

from cyberplayer.game.optimal_control import (
    FOLLOWER,
    LEADER,
    optimal_control_step,
    optimal_control_step_collocation,
)
from cyberplayer.game.presets import PAPER_VT

ROLES = [LEADER, FOLLOWER] + [
    {"omega": w, "theta_p": tp, "theta_s": ts, "theta_v": 0.05} for w, tp, ts in PAPER_VT.values()
]


def _cases(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack(
        [
            rng.uniform(-0.5, 0.5, n),
            rng.uniform(-2, 2, n),
            rng.uniform(-0.5, 0.5, n),
            rng.uniform(-2, 2, n),
            rng.uniform(-2, 2, n),
        ]
    )


def run(quick: bool = False) -> dict[str, float]:
    rng = np.random.default_rng(12345)
    n_acc = 5 if quick else 30
    err = {"fast_x": 0.0, "fast_v": 0.0, "orig_x": 0.0, "orig_v": 0.0}
    t_bvp, n_bvp = 0.0, 0
    for params in ROLES:
        cases = _cases(rng, n_acc)
        x1, v1 = optimal_control_step(*cases.T, **params)
        for i, c in enumerate(cases):
            xr, vr = optimal_control_step_collocation(*c, **params, tol=1e-8)
            t0 = time.perf_counter()
            xl, vl = optimal_control_step_collocation(*c, **params, tol=0.1)
            t_bvp += time.perf_counter() - t0
            n_bvp += 1
            err["fast_x"] = max(err["fast_x"], abs(x1[i] - xr))
            err["fast_v"] = max(err["fast_v"], abs(v1[i] - vr))
            err["orig_x"] = max(err["orig_x"], abs(xl - xr))
            err["orig_v"] = max(err["orig_v"], abs(vl - vr))
    bvp_us = t_bvp / n_bvp * 1e6

    # Many agents at once: 1000 trials x 4 agents, all role sets.
    n_many = 4000
    cases = _cases(rng, n_many)
    best = np.inf
    for params in ROLES[:3]:
        optimal_control_step(*cases.T, **params)  # compiled/warm
        for _ in range(3):
            t0 = time.perf_counter()
            optimal_control_step(*cases.T, **params)
            best = min(best, time.perf_counter() - t0)
    many_us = best / n_many * 1e6

    # One group of four (live play): whole-call latency including argument handling.
    group = _cases(rng, 4)
    params = {
        k: np.array([p[k] for p in ROLES[2:6]]) for k in ("omega", "theta_p", "theta_s", "theta_v")
    }
    times = []
    for _ in range(300 if quick else 3000):
        t0 = time.perf_counter()
        optimal_control_step(*group.T, **params)
        times.append(time.perf_counter() - t0)
    group_us = float(np.median(times) * 1e6)
    return {
        "trainer_max_err_x_vs_tight": err["fast_x"],
        "trainer_max_err_v_vs_tight": err["fast_v"],
        "solve_bvp_tol0.1_max_err_x_vs_tight": err["orig_x"],
        "solve_bvp_tol0.1_max_err_v_vs_tight": err["orig_v"],
        "solve_bvp_tol0.1_us_per_agent_step": bvp_us,
        "trainer_us_per_agent_step_4000_agents": many_us,
        "trainer_speedup_vs_solve_bvp": bvp_us / many_us,
        "trainer_group_of_4_step_us_median": group_us,
        "trainer_group_of_4_step_us_p99": float(np.percentile(times, 99) * 1e6),
    }
