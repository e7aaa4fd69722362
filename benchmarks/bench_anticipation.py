"""Anticipation-lead calibration: its cost next to the training it precedes, its leads.

The calibration simulates 200 trials of 60 s of the training group with a detached copy of
the target; the baseline is the measured time of default-preset training trials,
extrapolated to the preset's 1000 trials.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

from threadpoolctl import threadpool_limits

from cyberplayer.game.presets import group
from cyberplayer.learn import DQNTrainer, preset
from cyberplayer.learn.anticipation import calibrate_lead

MIRRORGAME = Path(__file__).resolve().parents[1].parent / "shared" / "reference-data" / "mirrorgame"


def run(quick: bool = False) -> dict[str, float]:
    members = group("training")
    calibrate_lead(members, n_trials=2, duration_s=12.0)  # warm-up (JIT)
    n_trials = 40 if quick else 200
    with threadpool_limits(1):
        t0 = time.perf_counter()
        cal = calibrate_lead(members, n_trials=n_trials)
        wall = time.perf_counter() - t0
        cfg = preset("dqn_signature", anticipation="fixed")
        tr = DQNTrainer(cfg, seed=0)
        n_train = 3 if quick else 20
        tr.train(max_trials=n_train)  # past learning_starts: updates every step
        t0 = time.perf_counter()
        tr.train(max_trials=2 * n_train)
        per_trial = (time.perf_counter() - t0) / n_train
    out = {
        f"lead_calibration_{n_trials}x60s_wall_s": wall,
        "lead_calibration_over_1000_training_trials": wall / (1000 * per_trial),
        "lead_calibration_vt4_delay_samples": cal.copy_delay,
        "lead_calibration_vt4_lead_samples": float(cal.lead),
    }
    mat = MIRRORGAME / "reference2.mat"
    if mat.is_file():
        from cyberplayer.game.signature.fit import fit_signature, read_recordings

        sig = fit_signature(read_recordings(mat, index=1), seed=0).signature
        members[-1] = replace(members[-1], signature=sig)
        human = calibrate_lead(members, n_trials=n_trials)
        out["lead_calibration_reference2_1_delay_samples"] = human.copy_delay
        out["lead_calibration_reference2_1_lead_samples"] = float(human.lead)
    return out


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key}: {value:.6g}")
