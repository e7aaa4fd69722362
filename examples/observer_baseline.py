"""The observer test of the shipped CPs (docs/lab/observer.md): can a classifier tell
each CP's positions from VT4's? Regenerate the note's tables with::

    nice -n 5 python examples/observer_baseline.py OUT_DIR

Trials (fresh, reporting seeds): the shipped shadow CP in shadow mode and the shipped
closed-loop CP in closed loop, both with the protocol's 10% random actions, on validation
seeds 110_000_000 .. 110_000_059 (one shared shadow world); the closed-loop CP greedy on
110_000_100 .. 110_000_159. The observer's own randomness (folds, classifier, bootstrap,
permutations, the noise row): seed 110_000_900. The live dot (what ``serve``'s page draws:
the ticks linearly interpolated at a 60 Hz display, ``observer.DISPLAY_FS``) on the same
trials, observer seed 110_000_901. Writes ``OUT_DIR/observer.json`` and prints the markdown
tables of the note.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import cyberplayer
from cyberplayer.evaluation import observer as O
from cyberplayer.evaluation.validation import ValidationConfig, validate_modes

SEED_EPS = 110_000_000
SEED_GREEDY = 110_000_100
SEED_OBSERVER = 110_000_900
TRIALS, DURATION_S = 60, 60.0


def runs() -> dict[str, tuple[O.ObservedTrials, O.ObservedTrials]]:
    pol = {m: cyberplayer.load_policy(cyberplayer.pretrained_policy_path(m)) for m in O_MODES}
    cfg = ValidationConfig(n_trials=TRIALS, duration_s=DURATION_S, seed=SEED_EPS, epsilon=0.1)
    both = validate_modes(pol, cfg, O_MODES)
    greedy = validate_modes(
        pol["closed_loop"],
        ValidationConfig(n_trials=TRIALS, duration_s=DURATION_S, seed=SEED_GREEDY, epsilon=0.0),
        ("closed_loop",),
    )["closed_loop"]
    return {
        "closed-loop CP, closed loop, 10% random actions": O.from_validation(both["closed_loop"]),
        "closed-loop CP, closed loop, greedy": O.from_validation(greedy),
        "shadow CP, shadow mode, 10% random actions": O.from_validation(both["shadow"]),
    }


O_MODES = ("shadow", "closed_loop")


def cell(row: dict) -> str:
    w, t = row["window_ci"], row["trial_ci"]
    return (
        f"{row['window_auc']:.2f} [{w[0]:.2f}, {w[1]:.2f}] / "
        f"{row['trial_auc']:.2f} [{t[0]:.2f}, {t[1]:.2f}]"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("out", type=Path)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    data = runs()
    t_play = time.perf_counter() - start
    cfg = O.ObserverConfig(seed=SEED_OBSERVER)
    out: dict = {"seeds": {"eps": SEED_EPS, "greedy": SEED_GREEDY, "observer": SEED_OBSERVER}}
    out["play_s"] = t_play
    for label, (cp, target) in data.items():
        res = O.observer_test(cp, target, cfg)
        fc = O.window_features(cp.x, cp.neighbours)
        ft = O.window_features(target.x, target.neighbours)
        means = {
            f: (float(np.nanmean(fc[:, k])), float(np.nanmean(ft[:, k])))
            for k, f in enumerate(O.FEATURES)
        }
        # Which features give the CP away once acceleration and jerk are left out.
        w = (cp.x.shape[1] - 3) // round(cfg.window_s * O.FS)
        nj = O.compare(
            fc,
            ft,
            windows_per_trial=w,
            name="cp_no_acc_jerk",
            rate_hz=O.FS,
            feature_set="no_acc_jerk",
            config=cfg,
            seed=SEED_OBSERVER + 1,
        )
        live = O.observer_test(
            cp,
            target,
            O.ObserverConfig(seed=SEED_OBSERVER + 1, rates=(O.DISPLAY_FS,)),
            rows=("cp", "cp_no_acc_jerk", "self", "noise"),
        )
        out[label] = {
            "live_dot": live.as_dict(),
            **res.as_dict(),
            "feature_means_cp_target": means,
            "no_acc_jerk_importance": nj.as_dict(),
        }
        print(f"{label}: observer {res.wall_time_s:.0f} s", flush=True)
    (args.out / "observer.json").write_text(json.dumps(out, indent=1))
    names = [k for k in out if isinstance(out[k], dict) and "rows" in out[k]]
    for rate in ("33Hz", "13Hz"):
        print(f"\n#### {rate}: window AUC [90% CI] / whole-trial AUC [90% CI]\n")
        print(
            "| CP, mode | all features | without acceleration and jerk | own motion | "
            "relation to the group |"
        )
        print("| --- | --- | --- | --- | --- |")
        for n in names:
            r = out[n]["rows"]
            print(
                f"| {n} | "
                + " | ".join(
                    cell(r[f"{k}@{rate}"])
                    for k in ("cp", "cp_no_acc_jerk", "cp_own_motion", "cp_relation")
                )
                + " |"
            )
        r = out[names[0]]["rows"]
        print(f"| VT4 against VT4 on other seeds (sanity) | {cell(r[f'self@{rate}'])} | | | |")
        print(f"| VT4 + 1 mm white noise (power) | {cell(r[f'noise@{rate}'])} | | | |")
    print("\n#### The live dot (60 Hz display): window AUC [90% CI] / whole-trial AUC [90% CI]\n")
    print("| CP, mode | all features | without acceleration and jerk |")
    print("| --- | --- | --- |")
    for n in names:
        r = out[n]["live_dot"]["rows"]
        print(f"| {n} | {cell(r['cp@60Hz'])} | {cell(r['cp_no_acc_jerk@60Hz'])} |")
    r = out[names[0]]["live_dot"]["rows"]
    print(f"| VT4 against VT4 on other seeds (sanity) | {cell(r['self@60Hz'])} | |")
    print(f"| VT4 + 1 mm white noise (power) | {cell(r['noise@60Hz'])} | |")
    print("\n#### Feature means (CP / VT4, 33 Hz) and the permutation importance of the groups\n")
    for n in names:
        m = out[n]["feature_means_cp_target"]
        gi = out[n]["rows"]["cp@33Hz"]["group_importance"]
        top = sorted(out[n]["rows"]["cp@33Hz"]["importance"].items(), key=lambda kv: -kv[1])[:3]
        print(
            f"- {n}: jerk sd {m['jerk_sd'][0]:.1f} / {m['jerk_sd'][1]:.1f}, acceleration sd "
            f"{m['acc_sd'][0]:.2f} / {m['acc_sd'][1]:.2f}, velocity zero crossings "
            f"{m['vel_zero_crossing_hz'][0]:.2f} / {m['vel_zero_crossing_hz'][1]:.2f} Hz; "
            "group importance "
            + ", ".join(f"{g} {v:.3f}" for g, v in gi.items())
            + "; top features "
            + ", ".join(f"{f} {v:.3f}" for f, v in top)
        )
        nj = out[n]["no_acc_jerk_importance"]
        top = sorted(nj["importance"].items(), key=lambda kv: -kv[1])[:3]
        print(
            f"  - without acceleration and jerk (window AUC {nj['window_auc']:.2f}): groups "
            + ", ".join(f"{g} {v:.3f}" for g, v in nj["group_importance"].items())
            + "; top features "
            + ", ".join(f"{f} {v:.3f} (CP {m[f][0]:.3g}, VT4 {m[f][1]:.3g})" for f, v in top)
        )


if __name__ == "__main__":
    main()
