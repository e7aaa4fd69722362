"""Shadow-mode experiments with an anticipating version of VT4's law (docs/method.md,
"Finding: the shadow-mode bound"; the runs: docs/lab/experiments.md).

Each setting is a JSON object of knobs of :class:`AnticipatingLaw`; every setting is
assessed on the same seed blocks (no training: the law plays the CP's part, rounded to the
nine actions) and printed as one line: the share of blocks passing the paper's gate, the
pooled CP - VT4 differences in VT4 sd (phase error, RMS, lag, K, group sync) and the
checks that failed::

    python examples/shadow_law_search.py --seed 7000000 --blocks 6 '{}' '{"cx": 0.94}'
    python examples/shadow_law_search.py --seed 5000000 --blocks 10 --mode closed_loop \
        '{"Lr": 0, "Ls": 0, "cs": 1.0, "eps": 0.1}'
    python examples/shadow_law_search.py --count 2 '{"by": {"2": {"Lr": 4.2}}}'
    python examples/shadow_law_search.py --group all --slots 6 '{}'
    python examples/shadow_law_search.py --signature people/reference2-4/signature.npz \
        --scale 1 '{"Ls": 1, "Lr": 2.5, "cs": 1.0}'
    python examples/shadow_law_search.py --group 1*2,2*2,3*2,5*3,6*3,7*3,4 --slots 15 \
        --member-signature '#1=a.npz' --member-signature '#2=b.npz' --mode closed_loop '{...}'

``--signature`` gives the target (the group's last VT) a fitted signature, ``--scale`` the
law's nine actions times S (a person's scaled action set).

Knobs (defaults: the ``shadow`` training preset's law):

- ``Ls`` signature seen this many samples ahead; ``Lr`` the neighbours' mean extrapolated
  this many samples beyond the VT's one-step reference; ``cs``, ``cp`` scale theta_s and
  theta_p; ``cx`` shrinks the neighbours' mean position before the extrapolation;
- ``eps`` share of random actions (as a trained CP at validation), drawn from the law's
  actions times ``emag`` (``1 / --scale``: the paper's nine);
- ``tau`` (s) low-pass filter of the neighbours' mean state before the extrapolation;
- ``jit`` (samples), ``jtau`` (s): an Ornstein-Uhlenbeck jitter of the extrapolation;
- ``vnoise``, ``vtau`` (s): an Ornstein-Uhlenbeck noise added to the signature input;
- ``g``, ``A0``, ``w``: theta_s scaled by ``1 + g (A0 - A) / A0``, ``A`` the amplitude of the
  neighbours' mean (``sqrt(r_p^2 + (r_v / w)^2)``);
- ``matched``: 1 to play the matched hold (``imitation_hold=matched``, what ``emulate``'s
  closed-loop CP imitates) before the rounding;
- ``mean_acc``: 1 to play the step's mean acceleration ``(v(t + dt) - v(t)) / dt`` instead
  of the initial one;
- ``qeps``, ``qA``, ``qmag``: a share ``qeps`` of random actions (the actions times ``qmag``)
  only in the steps where the law's own amplitude ``sqrt(x^2 + (v / w)^2)`` is below ``qA``;
- ``by``: ``{"1": {...}, "2": {...}, "3": {...}}`` per neighbour count overrides of ``Lr``,
  ``cs``, ``cx``, ``cp`` (the CP sees its count in its ghost slots).

``--search Lr,cs,cx,cp`` runs Nelder-Mead over those knobs from each setting (sum of the
five squared z statistics, ``--evals`` evaluations).

``--count C`` pools only the trials in which VT4 has ``C`` neighbours (trials are
independent, so the law for one count can be chosen on its own).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from typing import Any

import numpy as np

from cyberplayer.core.constants import DT, n_steps
from cyberplayer.evaluation.assessment import _KEEP, AssessConfig, Block, _pool
from cyberplayer.evaluation.validation import PAPER_METRICS, acceptance, validate_modes
from cyberplayer.game.optimal_control import VTParams, optimal_control_solve
from cyberplayer.learn.config import TrainingConfig
from cyberplayer.learn.dqn import training_members
from cyberplayer.learn.vt_player import VirtualTrainerPlayer, matched_hold, observed_state
from cyberplayer.policy import ACTIONS

DEFAULTS: dict[str, Any] = {
    "Ls": 4,
    "Lr": 4.5,
    "cs": 0.925,
    "cx": 1.0,
    "cp": 1.0,
    "eps": 0.0,
    "tau": 0.0,
    "jit": 0.0,
    "jtau": 1.0,
    "vnoise": 0.0,
    "vtau": 0.5,
    "g": 0.0,
    "A0": 0.15,
    "w": 1.4,
    "seed": 0,
    "mean_acc": 0,
    "qeps": 0.0,
    "qA": 0.05,
    "qmag": 1.0,
    "emag": 1.0,
    "matched": 0,
}
PER_COUNT = ("Lr", "cs", "cx", "cp")


class AnticipatingLaw(VirtualTrainerPlayer):
    """VT4's law with the knobs of the module docstring; state is reset every trial."""

    def __init__(
        self, params: VTParams, knobs: dict[str, Any], steps_per_trial: int, slots: int = 3
    ):
        unknown = set(knobs) - set(DEFAULTS) - {"by"}
        if unknown:
            raise SystemExit(f"unknown knobs: {', '.join(sorted(unknown))}")
        self.k = {**DEFAULTS, **knobs}
        super().__init__(params, slots, "law", lead=int(self.k["Ls"]), extrapolation=self.k["Lr"])
        by = self.k.get("by", {})
        self.table = {
            name: np.array([by.get(str(c), {}).get(name, self.k[name]) for c in range(slots + 1)])
            for name in PER_COUNT
        }
        self.steps, self.calls, self.scale = steps_per_trial, 0, 1.0
        self.rng = np.random.default_rng(self.k["seed"])
        self.state: dict[str, Any] = {}

    def accelerations(self, obs: Any) -> Any:
        k, n = self.k, self.max_neighbours
        if self.calls % self.steps == 0:
            self.state = {}
        self.calls += 1
        x, v, r_p, r_v, m, sig = observed_state(obs, n)
        B = len(x)
        s = self.state
        if not s:
            s.update(fp=r_p.copy(), fv=r_v.copy(), j=np.zeros(B), n=np.zeros(B))
        amplitude = np.sqrt(r_p**2 + (r_v / k["w"]) ** 2)
        if k["tau"] > 0:
            a = DT / (k["tau"] + DT)
            s["fp"] += a * (r_p - s["fp"])
            s["fv"] += a * (r_v - s["fv"])
            r_p, r_v = s["fp"].copy(), s["fv"].copy()
        lead = self.table["Lr"][m]
        if k["jit"] > 0:
            a = DT / k["jtau"]
            s["j"] += -a * s["j"] + np.sqrt(2 * a) * k["jit"] * self.rng.standard_normal(B)
            lead = lead + s["j"]
        r_p = self.table["cx"][m] * r_p + (1 + lead) * DT * r_v
        if k["vnoise"] > 0:
            a = DT / k["vtau"]
            s["n"] += -a * s["n"] + np.sqrt(2 * a) * k["vnoise"] * self.rng.standard_normal(B)
            sig = sig + s["n"]
        gain = self.table["cs"][m]
        if k["g"] != 0:
            gain = gain * np.clip(1 + k["g"] * (k["A0"] - amplitude) / k["A0"], 0.2, 3.0)
        p = replace(
            self.params,
            theta_s=self.params.theta_s * gain,
            theta_p=self.params.theta_p * self.table["cp"][m],
        )
        x_next, v_next, info = optimal_control_solve(x, v, r_p, r_v, sig, p)
        u = (v_next - v) / DT if k["mean_acc"] else -info.l2_0 / self.params.eta
        if k["matched"]:
            u = matched_hold(x, v, u, x_next, v_next, p)
        acts = ACTIONS * self.scale
        u = acts[np.abs(u[:, None] - acts[None, :]).argmin(axis=1)]
        if k["eps"] > 0:
            rand = self.rng.random(B) < k["eps"]
            u = np.where(rand, self.rng.choice(acts * k["emag"], B), u)
        if k["qeps"] > 0:
            quiet = np.sqrt(x**2 + (v / k["w"]) ** 2) < k["qA"]
            rand = quiet & (self.rng.random(B) < k["qeps"])
            u = np.where(rand, self.rng.choice(acts * k["qmag"], B), u)
        return u


def run(
    knobs: dict[str, Any],
    seed: int,
    blocks: int,
    mode: str,
    count: int | None,
    group: str = "validation",
    slots: int = 3,
    signature: str | None = None,
    scale: float = 1.0,
    member_signatures: tuple[str, ...] = (),
) -> str:
    """One setting on ``blocks`` blocks of 60 trials of 60 s from ``seed``: one line."""
    start = time.perf_counter()
    # The group as training builds it: the target's and the neighbours' signatures.
    members = training_members(
        TrainingConfig.from_dict(
            {
                "group": group,
                "target_signature": signature or "",
                "group_signatures": ";".join(member_signatures),
            }
        )
    )
    target = members[-1]
    cfg = AssessConfig(blocks=blocks, seed=seed, modes=(mode,), group=group)
    law = AnticipatingLaw(target.params, knobs, n_steps(cfg.duration_s) - 1, slots)
    law.scale = scale
    kept = []
    for j in range(blocks):
        vcfg = cfg.block_config(j)
        r = validate_modes(law, vcfg, (mode,), members=members)[mode]
        sel = np.array([count is None or len(nb) == count for nb in r.neighbours])
        kept.append(
            Block(
                index=j,
                seed=vcfg.seed,
                checks=acceptance(r.summary),
                p={name: r.summary[name]["p"] for name in PAPER_METRICS},
                cp_mean={},
                metrics={
                    who: {name: r.metrics[who][name][sel] for name in _KEEP}
                    for who in ("cp", "target")
                },
            )
        )
    ma = _pool(mode, kept, cfg.margin)
    eq = ma.equivalence
    diffs = " ".join(f"{eq[name].diff_sd:+.2f}" for name in PAPER_METRICS)
    z = " ".join(
        f"{eq[name].diff_sd / ((eq[name].ci90_sd[1] - eq[name].ci90_sd[0]) / 2 / 1.645):+.1f}"
        for name in PAPER_METRICS
    )
    fails: dict[str, int] = {}
    for b in kept:
        for check, ok in b.checks.items():
            fails[check] = fails.get(check, 0) + (not ok)
    failed = ", ".join(f"{c} {v}" for c, v in fails.items() if v)
    took = time.perf_counter() - start
    return (
        f"{json.dumps(knobs)} {mode} gate {ma.gate_pass_fraction:.0%} | {diffs} | z {z} "
        f"| n {eq['rms'].n} | failed: {failed or 'none'} | {took:.0f} s"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("settings", nargs="+", help="JSON objects of knobs")
    ap.add_argument("--seed", type=int, default=7_000_000, help="first validation seed")
    ap.add_argument("--blocks", type=int, default=6)
    ap.add_argument("--mode", default="shadow", choices=("shadow", "closed_loop"))
    ap.add_argument("--count", type=int, default=None, help="pool trials with this count")
    ap.add_argument("--group", default="validation", help="group preset (target last)")
    ap.add_argument("--slots", type=int, default=3, help="neighbour slots N of the law")
    ap.add_argument("--signature", default=None, help="the target's fitted signature (.npz)")
    ap.add_argument("--scale", type=float, default=1.0, help="the law's actions times this")
    ap.add_argument(
        "--member-signature",
        action="append",
        default=[],
        metavar="KEY=FILE",
        help="a neighbour's fitted signature: '#i=FILE' (the i-th member) or "
        "'VTk=FILE' (every copy of VTk); repeatable",
    )
    ap.add_argument(
        "--search",
        default="",
        metavar="K1,K2,...",
        help="Nelder-Mead over these knobs from each setting, minimising the sum "
        "of the five squared z statistics; every evaluation printed",
    )
    ap.add_argument("--evals", type=int, default=40, help="evaluations of --search")
    args = ap.parse_args()

    def line_of(knobs: dict[str, Any]) -> str:
        return run(
            knobs,
            args.seed,
            args.blocks,
            args.mode,
            args.count,
            args.group,
            args.slots,
            args.signature,
            args.scale,
            tuple(args.member_signature),
        )

    for text in args.settings:
        if args.search:
            search(json.loads(text), args.search.split(","), args.evals, line_of)
        else:
            print(line_of(json.loads(text)), flush=True)


def search(start: dict[str, Any], names: list[str], evals: int, line_of: Any) -> None:
    """Nelder-Mead over ``names`` from ``start`` (sum of squared z); prints each line."""
    from scipy.optimize import minimize

    def objective(p: Any) -> float:
        knobs = {**start, **{n: round(float(v), 4) for n, v in zip(names, p, strict=True)}}
        line = line_of(knobs)
        z = [float(t) for t in line.split("| z ")[1].split("|")[0].split()]
        value = float(np.sum(np.square(z)))
        print(f"{value:8.1f} {line}", flush=True)
        return value

    x0 = [float({**DEFAULTS, **start}[n]) for n in names]
    res = minimize(
        objective, x0, method="Nelder-Mead", options={"maxfev": evals, "xatol": 0.01, "fatol": 0.5}
    )
    best = dict(zip(names, np.round(res.x, 4).tolist(), strict=True))
    print(f"best {best} sum z^2 {res.fun:.1f}")


if __name__ == "__main__":
    main()
