"""Group synchronisation of VT groups of different sizes, against size-matched surrogates.

The cluster-phase index (paper Eq. 5) of independent players is about sqrt(pi / (4 P)),
so raw values of groups of 4, 7 and 16 are not comparable. This prints, per group size,
the mean index of the VT groups, the mean of their time-shifted surrogates
(:func:`cyberplayer.analysis.metrics.group_synchronization_surrogates`) and the excess, each with
the standard deviation over trials.

    python examples/group_size_sync.py [--trials 20] [--seed 40000000]
"""

from __future__ import annotations

import argparse

import numpy as np

from cyberplayer.analysis.metrics import (
    group_synchronization,
    group_synchronization_surrogates,
    phase,
)
from cyberplayer.game import presets
from cyberplayer.game.simulation import simulate

GROUPS = {4: "5,6,7,4", 7: "1,2,3,4,5,6,7", 16: "1*3,2*2,3*2,4*3,5*2,6*2,7*2"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--seed", type=int, default=40_000_000)
    args = ap.parse_args()
    print("| players | VT group sync | surrogate (chance) | excess |")
    print("| --- | --- | --- | --- |")
    for size, members in GROUPS.items():
        group = [presets.paper_vt(k) for k in presets.parse_members(members)]
        res = simulate(group, duration_s=60.0, n_trials=args.trials, seed=args.seed)
        th = np.stack([[phase(x) for x in trial] for trial in res.x])
        _, rho = group_synchronization(th)
        chance, _ = group_synchronization_surrogates(th, np.random.default_rng(args.seed))
        excess = rho - chance
        print(
            f"| {size} | {rho.mean():.3f} +- {rho.std(ddof=1):.3f} | "
            f"{chance.mean():.3f} +- {chance.std(ddof=1):.3f} | "
            f"{excess.mean():.3f} +- {excess.std(ddof=1):.3f} |"
        )


if __name__ == "__main__":
    main()
