"""Paired CP - target differences per number of the target's neighbours, from an
assessment's ``trials.csv``, in units of the target's sd over *all* trials (the pooled
ruler of the equivalence test; ``report.md``'s table uses each count's own sd)::

    python examples/by_count.py ASSESS_DIR/trials.csv [--mode closed_loop]

Prints one row per count: trials, then phase error, RMS, lag, K and group sync, and the
target's and the CP's mean RMS and K (raw units).
"""

from __future__ import annotations

import argparse

import pandas as pd

METRICS = ["phase_error", "rms", "time_lag", "max_xcov", "group_sync"]


def table(trials: pd.DataFrame) -> pd.DataFrame:
    """One row per neighbour count of the usable (non-degenerate) paired trials."""
    keys = ["mode", "block", "trial_seed"]
    cp = trials[trials.player == "cp"].set_index(keys)
    tg = trials[trials.player == "target"].set_index(keys)
    ok = (cp.degenerate == 0) & (tg.degenerate == 0)
    cp, tg = cp[ok], tg[ok]
    sd = tg[METRICS].std(ddof=1)
    diff = (cp[METRICS] - tg[METRICS]) / sd
    diff["n_neighbours"] = tg.n_neighbours
    out = diff.groupby("n_neighbours").mean()
    out.insert(0, "trials", diff.groupby("n_neighbours").size())
    for who, frame in (("target", tg), ("cp", cp)):
        means = frame.groupby("n_neighbours")[["rms", "max_xcov"]].mean()
        out[f"{who}_rms"], out[f"{who}_K"] = means["rms"], means["max_xcov"]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("trials", help="an assessment's trials.csv")
    ap.add_argument("--mode", default=None, help="shadow or closed_loop (default: each)")
    args = ap.parse_args()
    trials = pd.read_csv(args.trials)
    for mode in [args.mode] if args.mode else sorted(trials["mode"].unique()):
        print(f"{mode} (CP - target in the target's sd over all trials)")
        print(table(trials[trials["mode"] == mode]).round(3).to_string())


if __name__ == "__main__":
    main()
