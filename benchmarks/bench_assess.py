"""Assessment wall time: 20 blocks x 60 trials x 60 s in both modes (target: <= 120 s on the
project's 2-core machine), against one block validated alone in the same run."""

from __future__ import annotations

import time

import cyberplayer
from cyberplayer.evaluation.assessment import AssessConfig, assess
from cyberplayer.evaluation.validation import ValidationConfig, validate_modes


def run(quick: bool = False) -> dict[str, float]:
    policies = {
        m: cyberplayer.load_policy(cyberplayer.pretrained_policy_path(m))
        for m in ("shadow", "closed_loop")
    }
    validate_modes(
        policies, ValidationConfig(n_trials=2, duration_s=12.0), ("shadow", "closed_loop")
    )  # warm-up (JIT)
    blocks = 2 if quick else 20
    t0 = time.perf_counter()
    validate_modes(
        policies, ValidationConfig(n_trials=60, duration_s=60.0, seed=1), ("shadow", "closed_loop")
    )
    one = time.perf_counter() - t0
    t0 = time.perf_counter()
    assess(policies, AssessConfig(blocks=blocks, seed=5_000_000), workers=2)
    wall = time.perf_counter() - t0
    return {
        "assess_one_block_both_modes_s": one,
        f"assess_{blocks}_blocks_both_modes_wall_s": wall,
        "assess_speedup_vs_serial_blocks": blocks * one / wall,
    }
