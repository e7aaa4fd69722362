"""The synthetic likelihood of a few candidate VTs for one simulated participant (the
measurements of docs/lab/fit-vt.md). Development seed 701 (simulation) and 3 (replays)."""

import time
from dataclasses import replace

import numpy as np

from cyberplayer.game.graphs import neighbour_mean_matrix
from cyberplayer.game.optimal_control import VTParams
from cyberplayer.game.presets import paper_vt
from cyberplayer.game.simulation import simulate
from cyberplayer.game.vt_fit import GroupTrial, Replays

hidden = dict(omega=0.55, theta_p=0.72, theta_s=0.18, theta_v=0.05)
person = replace(paper_vt(4), name="P", params=VTParams(**hidden))
members = [person, paper_vt(5), paper_vt(6), paper_vt(7)]
res = simulate(members, duration_s=60, n_trials=6, topology="complete", seed=701)
x = res.x
W = neighbour_mean_matrix(np.ones((4, 4)) - np.eye(4))
trials = [GroupTrial(x[t], W, 0) for t in range(6)]
model = [paper_vt(4), paper_vt(5), paper_vt(6), paper_vt(7)]
rep = Replays(trials, model, person.signature, np.random.default_rng(3), 16)
th = np.array(
    [
        [0.55, 0.8, 0.476, 0.645],
        [0.55, 0.72, 0.18, 0.0],
        [0.55, 0.72, 0.10, 0.15],
        [0.55, 1.44, 0.36, 0.10],
        [0.55, 0.36, 0.09, 0.025],
        [0.55, 2.88, 0.72, 0.2],
        [0.117, 1.093, 0.405, 0.389],
        [0.55, 0.72, 0.18, 0.05],
        [1.414, 0.154, 0.334, 0.5],
        [0.75, 0.8, 0.15, 0.05],
        [0.55, 0.3, 0.18, 0.05],
        [0.55, 0.72, 0.4, 0.05],
        [1.0, 0.72, 0.18, 0.05],
        [0.3, 0.72, 0.18, 0.05],
    ]
)
t0 = time.time()
st = rep.simulate(th)
print("s", time.time() - t0)
ll = rep.log_likelihood(st)
print("obs ", np.round(rep.observed, 3))
for i in range(len(th)):
    print(
        th[i],
        "mu",
        np.round(st[i].mean(0), 3),
        "sd",
        np.round(st[i].std(0), 3),
        "ll",
        round(ll[i], 1),
    )
