"""The observer test (cyberplayer.evaluation.observer) of a CP against VT4, per actuation.

Plays the validation protocol in closed loop (``--trials`` trials of 60 s on the seeds
``--seed`` onwards), greedy and with the protocol's 10 % random actions, and reports the
window AUC [90 % CI] of the observer's classifier telling the CP's 4 s windows from VT4's
(all features; without acceleration and jerk), at the game's 33 Hz and at 13 Hz, with the
sanity rows (VT4 against itself on other seeds; with a small known noise), and the jerk sd
and velocity zero-crossing rate of both (examples/actuation_smoothness.py).

    python examples/actuation_observer.py --seed 77200000 --trials 60 \\
        --model M.pt [--actuation regression:0.05:0:1:0.1:2] --json out.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import cyberplayer
from cyberplayer.evaluation.observer import ObserverConfig, from_validation, observer_test
from cyberplayer.evaluation.validation import ValidationConfig, validate
from cyberplayer.game.presets import paper_vt
from cyberplayer.learn.vt_player import VirtualTrainerPlayer

sys.path.insert(0, str(Path(__file__).resolve().parent))
from actuation_smoothness import parse_actuation, smoothness, with_actuation

ROWS = ("cp", "cp_no_acc_jerk", "self", "noise")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="", help="a model file, or none for --vt")
    ap.add_argument(
        "--vt",
        action="store_true",
        help="play VT4's own law as the CP (VirtualTrainerPlayer: no network error; greedy)",
    )
    ap.add_argument("--vt-hold", default="start", help="the law's hold: start or matched")
    ap.add_argument("--actuation", default="", help="as examples/actuation_smoothness.py")
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--trials", type=int, default=60)
    ap.add_argument("--epsilon", type=float, action="append", default=None)
    ap.add_argument("--json", default="")
    args = ap.parse_args()
    if args.vt:
        policy: Any = VirtualTrainerPlayer(paper_vt(4).params, 3, name="VT4 law", hold=args.vt_hold)
    else:
        policy = cyberplayer.load_policy(args.model)
    if args.actuation:
        policy = with_actuation(policy, parse_actuation(args.actuation))
    out: list[dict[str, Any]] = []
    for eps in args.epsilon or [0.0, 0.1]:
        cfg = ValidationConfig(
            n_trials=args.trials, duration_s=60.0, seed=args.seed, epsilon=eps, mode="closed_loop"
        )
        res = validate(policy, cfg)
        cp, target = from_validation(res)
        obs = observer_test(cp, target, ObserverConfig(seed=args.seed), rows=ROWS)
        sm_cp, sm_vt = smoothness(res.cp_x), smoothness(res.vt_x[:, res.target])
        entry: dict[str, Any] = {
            "model": args.model or f"VT4 law, hold {args.vt_hold}",
            "actuation": (policy.metadata or {}).get("actuation"),
            "epsilon": eps,
            "seed": args.seed,
            "trials": args.trials,
            "smoothness": {k: [float(sm_cp[k].mean()), float(sm_vt[k].mean())] for k in sm_cp},
        }
        for key, row in obs.rows.items():
            entry[key] = {
                "window_auc": round(row.window_auc, 3),
                "window_ci": [round(c, 3) for c in row.window_ci],
                "trial_auc": round(row.trial_auc, 3),
                "trial_ci": [round(c, 3) for c in row.trial_ci],
                **(
                    {"top": sorted(row.group_importance.items(), key=lambda kv: -kv[1])[:3]}
                    if row.group_importance
                    else {}
                ),
            }
        out.append(entry)
        print(json.dumps(entry), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
