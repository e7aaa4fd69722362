"""Validation wall time: the paper's protocol, 60 trials of 60 s (the original: an hour)."""

from __future__ import annotations

import time

from threadpoolctl import threadpool_limits

import cyberplayer
from cyberplayer.evaluation.validation import ValidationConfig, validate


def run(quick: bool = False) -> dict[str, float]:
    policy = cyberplayer.load_policy(cyberplayer.pretrained_policy_path())
    validate(policy, ValidationConfig(n_trials=2, duration_s=12.0))  # warm-up (JIT)
    trials = 10 if quick else 60
    with threadpool_limits(1):  # as `cyberplayer validate` runs it
        t0 = time.perf_counter()
        res = validate(policy, ValidationConfig(n_trials=trials, duration_s=60.0, seed=0))
        wall = time.perf_counter() - t0
    return {
        f"validate_{trials}x60s_wall_s": wall,
        "validate_realtime_factor": trials * 60.0 / wall,
        "validate_cp_rms": float(res.summary["rms"]["cp"]["mean"]),
    }
