"""Which window features tell a CP from VT4: their means for the CP and for VT4.

Plays the validation protocol in closed loop (greedy unless ``--epsilon``) for each model
and prints, for every feature of :data:`cyberplayer.evaluation.observer.FEATURES` (4 s
windows at the game's 33 Hz, :func:`~cyberplayer.evaluation.observer.window_features`),
the CP's window mean, VT4's and their difference in VT4's window sd (a standardised mean
difference), largest first. ``--json`` writes the rows.

    python examples/observer_features.py --model M/model.pt --seed 120200000 --trials 60
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

import cyberplayer
from cyberplayer.evaluation.observer import FEATURES, from_validation, window_features
from cyberplayer.evaluation.validation import ValidationConfig, validate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", action="append", required=True)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--trials", type=int, default=60)
    ap.add_argument("--epsilon", type=float, default=0.0)
    ap.add_argument("--top", type=int, default=10)
    ap.add_argument("--json", default="")
    args = ap.parse_args()
    out = []
    for path in args.model:
        cfg = ValidationConfig(
            n_trials=args.trials, duration_s=60.0, seed=args.seed, epsilon=args.epsilon
        )
        cp, vt = from_validation(validate(cyberplayer.load_policy(path), cfg))
        f_cp, f_vt = window_features(cp.x, cp.neighbours), window_features(vt.x, vt.neighbours)
        sd = f_vt.std(axis=0)
        smd = (f_cp.mean(axis=0) - f_vt.mean(axis=0)) / np.where(sd > 0, sd, 1.0)
        rows = [
            {
                "feature": name,
                "cp": float(f_cp[:, k].mean()),
                "vt4": float(f_vt[:, k].mean()),
                "smd": float(smd[k]),
            }
            for k, name in enumerate(FEATURES)
        ]
        rows.sort(key=lambda r: -abs(r["smd"]))
        print(f"{path} (epsilon {args.epsilon}, seeds {args.seed}+, {args.trials} trials)")
        for r in rows[: args.top]:
            cp, vt4, smd = r["cp"], r["vt4"], r["smd"]
            print(f"  {r['feature']:24s} CP {cp:9.4f}  VT4 {vt4:9.4f}  smd {smd:+.2f}")
        out.append({"model": path, "epsilon": args.epsilon, "seed": args.seed, "rows": rows})
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
