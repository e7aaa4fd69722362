"""How smooth a cyber player moves next to VT4: jerk sd and rhythm of the positions.

For each CP model (and, with ``--actuation``, the same network played with another
actuation, :mod:`cyberplayer.policy.actuation`), plays the validation protocol in closed
loop (greedy and with the protocol's 10 % random actions) through
``cyberplayer.validate`` and reports, from the positions alone as an observer sees them:

* ``jerk_sd``: sd of the jerk, third finite difference of the position / dt^3 (units/s^3);
* ``acc_sd``: sd of the acceleration, second difference / dt^2 (units/s^2);
* ``zc_hz``: velocity zero crossings per second (first difference's sign changes);

for the CP and for VT4 on the same trial seeds (VT4's row of the shadow world), the first
2 s of every trial left out (the start from rest). Each figure is a mean over trials with
a 90 % CI (t) of the per-trial CP - VT4 differences.

    python examples/actuation_smoothness.py --seed 77000000 --trials 20 \\
        --model src/cyberplayer/data/pretrained_cp_closed_loop.pt \\
        --actuation set --actuation continuous --actuation continuous:0:8
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from typing import Any

import numpy as np

import cyberplayer
from cyberplayer.core.constants import DT
from cyberplayer.evaluation.validation import ValidationConfig, validate
from cyberplayer.policy.actuation import Actuation

SKIP_S = 2.0


def smoothness(x: np.ndarray) -> dict[str, np.ndarray]:
    """Per-trial figures of positions ``x`` ``(trials, samples)`` (module docstring)."""
    x = x[:, int(SKIP_S / DT) :]
    v = np.diff(x, axis=1) / DT
    acc = np.diff(x, 2, axis=1) / DT**2
    jerk = np.diff(x, 3, axis=1) / DT**3
    crossings = (np.diff(np.sign(v), axis=1) != 0).sum(axis=1) / (x.shape[1] * DT)
    return {"jerk_sd": jerk.std(axis=1), "acc_sd": acc.std(axis=1), "zc_hz": crossings}


def parse_actuation(text: str) -> Actuation:
    """``decoding[:tau_s[:jerk_limit[:order[:random_tau_s[:random_order]]]]]``."""
    parts = text.split(":")
    kinds = (float, float, int, float, int)
    names = ("tau_s", "jerk_limit", "order", "random_tau_s", "random_order")
    kw = {n: k(p) for n, k, p in zip(names, kinds, parts[1:], strict=False)}
    return Actuation(parts[0], **kw)


def with_actuation(policy: Any, actuation: Actuation) -> Any:
    """The same network recorded with another actuation (a copy; the file is untouched)."""
    meta = {**policy.metadata, "actuation": actuation.to_dict()}
    return dataclasses.replace(policy, metadata=meta)


def row(label: str, cp: dict[str, np.ndarray], vt: dict[str, np.ndarray]) -> dict[str, Any]:
    out: dict[str, Any] = {"label": label}
    for k in cp:
        d = cp[k] - vt[k]
        half = 1.729 * d.std(ddof=1) / np.sqrt(d.size)  # t(0.95, 19 df); ~ for other n
        out[k] = {
            "cp": round(float(cp[k].mean()), 3),
            "vt4": round(float(vt[k].mean()), 3),
            "diff_ci90": [round(float(d.mean() - half), 3), round(float(d.mean() + half), 3)],
        }
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", action="append", required=True)
    ap.add_argument(
        "--actuation",
        action="append",
        default=None,
        help="decoding[:tau_s[:jerk_limit[:order[:random_tau_s[:random_order]]]]]",
    )
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--epsilon", type=float, action="append", default=None)
    ap.add_argument("--json", default="")
    args = ap.parse_args()
    rows = []
    for path in args.model:
        base = cyberplayer.load_policy(path)
        variants = [None] if not args.actuation else [parse_actuation(a) for a in args.actuation]
        for act in variants:
            policy = base if act is None else with_actuation(base, act)
            for eps in args.epsilon or [0.0, 0.1]:
                cfg = ValidationConfig(
                    n_trials=args.trials,
                    duration_s=args.duration,
                    seed=args.seed,
                    epsilon=eps,
                    mode="closed_loop",
                )
                res = validate(policy, cfg)
                cp = smoothness(res.cp_x)
                vt = smoothness(res.vt_x[:, res.target])
                label = f"{path} | {(act or Actuation()).to_dict() if act else 'own'} | eps={eps}"
                r = row(label, cp, vt)
                rows.append(r)
                print(json.dumps(r), flush=True)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
