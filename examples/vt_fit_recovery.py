"""Recovery check of game.vt_fit on a simulated group (docs/lab/fit-vt.md).

python examples/vt_fit_recovery.py SEED OMEGA THETA_P THETA_S
"""

import sys
import time
from dataclasses import replace

import numpy as np

from cyberplayer.game.graphs import neighbour_mean_matrix
from cyberplayer.game.optimal_control import VTParams
from cyberplayer.game.presets import paper_vt
from cyberplayer.game.simulation import simulate
from cyberplayer.game.vt_fit import GroupTrial, fit_vt

seed = int(sys.argv[1]) if len(sys.argv) > 1 else 701
hidden = dict(
    omega=float(sys.argv[2]) if len(sys.argv) > 2 else 0.55,
    theta_p=float(sys.argv[3]) if len(sys.argv) > 3 else 0.72,
    theta_s=float(sys.argv[4]) if len(sys.argv) > 4 else 0.18,
)
p = paper_vt(4)
person = replace(p, name="P", params=VTParams(**hidden))
members = [person, paper_vt(5), paper_vt(6), paper_vt(7)]
res = simulate(members, duration_s=60, n_trials=6, topology="complete", seed=seed)
x = res.x  # (trials, n, L)?
print(type(x), getattr(x, "shape", None))
W = np.ones((4, 4)) - np.eye(4)
W = neighbour_mean_matrix(W)
trials = [GroupTrial(x[t], W, 0) for t in range(x.shape[0])]
model = [paper_vt(4), paper_vt(5), paper_vt(6), paper_vt(7)]
t0 = time.time()
fit = fit_vt(trials, model, person.signature, rng=np.random.default_rng(seed + 1))
print("time", round(time.time() - t0, 1), "s")
print("hidden", hidden)
for k, f in fit.parameters.items():
    print(k, round(f.estimate, 3), [round(c, 3) for c in f.ci90], f.identified)
print("observed", {k: round(v, 3) for k, v in fit.observed.items()})
