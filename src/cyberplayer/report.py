"""Files of a validation run (``metrics.csv``, ``summary.json``, ``report.md``, figures) and
of an assessment (``summary.json``, ``blocks.csv``, ``trials.csv``, ``report.md``,
``equivalence.png``)."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from .assessment import AssessResult
from .files import atomic_write_text, provenance, write_json
from .plots import plot_equivalence, plot_metric_boxplots, plot_trial, plot_velocity_distributions
from .validation import METRICS, PAPER_METRICS, PAPER_RESULTS, ValidationResult, acceptance

_CSV_METRICS = (*METRICS[:1], "phase_error_plain", *METRICS[1:])


def metrics_csv(res: ValidationResult) -> str:
    """One row per trial and player (``cp`` and the target), tidy format."""
    target_name = res.names[res.target]
    cols = ["trial", "player", *_CSV_METRICS, "degenerate", "n_neighbours", "neighbours"]
    lines = [",".join(cols)]
    for b in range(res.config.n_trials):
        nbs = ";".join(res.names[j] for j in res.neighbours[b])
        for who, label in (("cp", "CP"), ("target", target_name)):
            m = res.metrics[who]
            vals = [f"{m[k][b]:.6g}" for k in _CSV_METRICS]
            flag = "1" if m["degenerate"][b] else "0"
            lines.append(",".join([str(b), label, *vals, flag, str(len(res.neighbours[b])), nbs]))
    return "\n".join(lines) + "\n"


def _fmt(entry: dict[str, Any] | None, digits: int = 3) -> str:
    if not entry or entry.get("mean") is None:
        return "n/a"
    sd = entry.get("sd")
    return (
        f"{entry['mean']:.{digits}g} ± {sd:.2g}"
        if sd is not None
        else f"{entry['mean']:.{digits}g}"
    )


def report_markdown(res: ValidationResult, title: str, policy_name: str) -> str:
    """The paper's table beside this run's, and the acceptance checks."""
    s = res.summary
    cfg = res.config
    lines = [
        f"# {title}",
        "",
        f"Cyber player `{policy_name}` against {res.names[res.target]} in the group "
        f"{', '.join(res.names)}: {cfg.n_trials} trials of {cfg.duration_s:g} s, "
        f"{cfg.topology} graph per trial, {cfg.mode} mode, random actions with probability "
        f"{cfg.epsilon:g}, seed {cfg.seed}. Wall time {res.wall_time_s:.1f} s.",
        "",
        "Mean ± sd over all trials; W, p (paired Wilcoxon signed-rank test, CP vs target, after "
        "removing pairs with an outlier beyond 2.5 sd) and effect size (matched-pairs "
        "rank-biserial correlation).",
        "",
        "| metric | CP (paper) | VT4 (paper) | p (paper) | CP (this run) | VT4 (this run) "
        "| W | p | effect size |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name in METRICS:
        e = s[name]
        paper = PAPER_RESULTS.get(name)
        pc = f"{paper['cp'][0]:.4g} ± {paper['cp'][1]:.2g}" if paper else "—"
        pt = f"{paper['target'][0]:.4g} ± {paper['target'][1]:.2g}" if paper else "—"
        pp = f"{paper['p']:.3f}" if paper else "—"
        W = f"{e['W']:g}" if e.get("W") is not None else "n/a"
        p = f"{e['p']:.3f}" if e.get("p") is not None else "n/a"
        eff = f"{e['effect_size']:.3f}" if e.get("effect_size") is not None else "n/a"
        lines.append(
            f"| {name} | {pc} | {pt} | {pp} | {_fmt(e.get('cp_all', e['cp']))} | "
            f"{_fmt(e.get('target_all', e['target']))} | {W} | {p} | {eff} |"
        )
    checks = acceptance(s)
    lines += [
        "",
        "Definitions: relative phase error = circular mean over the trial of the wrapped "
        "difference between the phase of the neighbours' mean position and the player's "
        "(Hilbert protophase, Kralemann et al. 2008 transformation), radians. "
        "`group_sync` is Eq. 5 (cluster phase, the player with the three other VTs); "
        "`dyadic_sync` is |mean exp(i (phase of the neighbour mean - phase of the player))|, "
        "what the paper's reported group synchronisation equals (docs/original.md); "
        "`velocity_emd` is the earth mover's distance between the player's velocity "
        "distribution and VT4's (the VT4 row: VT4 against itself in the next trial).",
        "",
        "## Acceptance",
        "",
        *[f"- {'PASS' if ok else 'FAIL'} {name}" for name, ok in checks.items()],
        "",
        "## Equivalence (this block; `cyberplayer assess` pools many)",
        "",
        "Mean CP - target difference in units of the target's between-trial sd, 90% CI, "
        "equivalent when inside ±0.2 sd (two one-sided tests). One block of 60 trials is "
        "rarely enough to show equivalence.",
        "",
        "| metric | CP - target (sd) | 90% CI (sd) | equivalent |",
        "| --- | --- | --- | --- |",
        *[
            f"| {k} | {e['diff_sd']:+.3f} | [{e['ci90_sd'][0]:+.3f}, {e['ci90_sd'][1]:+.3f}] | "
            f"{'yes' if e['equivalent'] else 'no'} |"
            for k in PAPER_METRICS
            if (e := s[k].get("equivalence"))
        ],
        "",
        f"Degenerate trials (phase ill-defined, left out of the tests): "
        f"{s['rms']['n_degenerate']}.",
        "",
        "Figures: `boxplots.png` (paper Figure 4), `sample_trial.png` (Figure 3), "
        "`velocity_distributions.png`.",
        "",
    ]
    return "\n".join(lines)


def write_validation(
    res: ValidationResult,
    out: Path,
    *,
    policy_info: dict[str, Any],
    extra: dict[str, Any] | None = None,
    title: str = "Validation of the cyber player",
) -> None:
    """Write every validation output into the folder ``out``."""
    atomic_write_text(out / "metrics.csv", metrics_csv(res))
    summary = {
        "metrics": res.summary,
        "acceptance": acceptance(res.summary),
        "all_accepted": all(acceptance(res.summary).values()),
        "paper": {k: dict(v) for k, v in PAPER_RESULTS.items()},
        "config": {
            **res.config.__dict__,
            "group_members": list(res.names),
            "target": res.names[res.target],
        },
        "policy": policy_info,
        "wall_time_s": round(res.wall_time_s, 3),
        "provenance": provenance(),
        **(extra or {}),
    }
    write_json(out / "summary.json", summary)
    name = str(policy_info.get("name", "cp"))
    atomic_write_text(out / "report.md", report_markdown(res, title, name))
    plot_metric_boxplots(
        res.metrics, out / "boxplots.png",
        p_values={k: res.summary[k].get("p") for k in PAPER_METRICS},
        title=f"CP vs {res.names[res.target]} over {res.config.n_trials} trials",
    )  # fmt: skip
    b = 0
    t = res.t
    tgt = res.target
    positions = np.vstack([res.cp_x[b][None], res.vt_x[b]])
    labels = ["CP", *res.names]
    # The CP (node 0) observes the target's neighbours; the VT graph sits behind it.
    n = len(res.names)
    graph = np.zeros((n + 1, n + 1), bool)
    graph[1:, 1:] = res.graphs[b]
    for j in res.neighbours[b]:
        graph[0, j + 1] = graph[j + 1, 0] = True
    plot_trial(
        t, positions, labels, out / "sample_trial.png",
        title=f"trial {b}: CP ({res.config.mode}) and the group; {res.names[tgt]}'s neighbours: "
        f"{', '.join(res.names[j] for j in res.neighbours[b])}",
        highlight="CP", neighbour_mean=res.cp_neighbour_mean[b],
        neighbour_mean_label=f"mean of {res.names[tgt]}'s neighbours",
        graph=graph,
    )  # fmt: skip
    plot_velocity_distributions(
        res.cp_v, res.vt_v[:, tgt], out / "velocity_distributions.png",
        labels=("CP", res.names[tgt]),
        title=f"velocity distributions over {res.config.n_trials} trials "
        f"(mean EMD CP-{res.names[tgt]} {np.mean(res.metrics['cp']['velocity_emd']):.3f})",
    )  # fmt: skip


# ------------------------------------------------------------------------- assessment


def assessment_summary(res: AssessResult) -> dict[str, Any]:
    """The ``summary.json`` body of an assessment (without provenance)."""
    modes = {}
    for mode, ma in res.modes.items():
        modes[mode] = {
            "gate_pass_fraction": ma.gate_pass_fraction,
            "all_equivalent": ma.all_equivalent,
            "n_blocks": len(ma.blocks),
            "n_pairs": ma.equivalence[PAPER_METRICS[0]].n,
            "blocks": [
                {
                    "block": b.index,
                    "seed": b.seed,
                    "gate": b.passed,
                    "checks": b.checks,
                    "p": b.p,
                    "cp_mean": b.cp_mean,
                }
                for b in ma.blocks
            ],
            "equivalence": {k: e.as_dict() for k, e in ma.equivalence.items()},
        }
    return {"modes": modes, "target": res.target_name, "config": asdict(res.config),
            "wall_time_s": round(res.wall_time_s, 3)}  # fmt: skip


def _cell(value: float | None) -> str:
    return "" if value is None or not np.isfinite(value) else f"{value:.6g}"


def blocks_csv(res: AssessResult) -> str:
    """One row per mode and block: seed, gate, the five p-values and the CP's means."""
    cols = ["mode", "block", "seed", "gate", *(f"p_{k}" for k in PAPER_METRICS),
            *(f"cp_{k}" for k in PAPER_METRICS)]  # fmt: skip
    lines = [",".join(cols)]
    for mode, ma in res.modes.items():
        for b in ma.blocks:
            lines.append(",".join([
                mode, str(b.index), str(b.seed), str(int(b.passed)),
                *(_cell(b.p[k]) for k in PAPER_METRICS),
                *(_cell(b.cp_mean[k]) for k in PAPER_METRICS),
            ]))  # fmt: skip
    return "\n".join(lines) + "\n"


def assessment_trials_csv(res: AssessResult) -> str:
    """Tidy per-trial table: mode, block, trial seed, player (cp/target) and every metric."""
    names = ("phase_error", "rms", "time_lag", "max_xcov", "group_sync", "dyadic_sync",
             "velocity_emd")  # fmt: skip
    lines = [",".join(["mode", "block", "trial_seed", "player", *names, "degenerate"])]
    for mode, ma in res.modes.items():
        for b in ma.blocks:
            n = b.metrics["cp"]["rms"].size
            for i in range(n):
                for who in ("cp", "target"):
                    m = b.metrics[who]
                    lines.append(",".join([mode, str(b.index), str(b.seed + i), who,
                                           *(_cell(float(m[k][i])) for k in names),
                                           str(int(m["degenerate"][i]))]))  # fmt: skip
    return "\n".join(lines) + "\n"


def assessment_markdown(res: AssessResult, policy_name: str) -> str:
    """``report.md``: the gate per block and the pooled equivalence tests, per mode."""
    c = res.config
    last = c.seed + c.blocks * c.trials - 1
    lines = [
        "# Assessment of the cyber player",
        "",
        f"Cyber player `{policy_name}` against {res.target_name}: {c.blocks} blocks of "
        f"{c.trials} trials of {c.duration_s:g} s per mode (validation seeds {c.seed}..{last}, "
        f"block j starting at {c.seed} + {c.trials} j), {c.topology} graph per trial, random "
        f"actions with probability {c.epsilon:g}. Wall time {res.wall_time_s:.1f} s.",
        "",
        "Gate (per block): five paired Wilcoxon p > 0.05, CP RMS <= 0.075, K >= 0.85, group "
        "synchronisation >= 0.75. Equivalence (pooled over every paired trial): mean CP - "
        "target difference in units of the target's between-trial sd, 90% t interval, "
        f"equivalent when the interval lies inside ±{c.margin:g} sd (two one-sided tests, "
        "alpha 0.05 each).",
        "",
    ]
    for mode, ma in res.modes.items():
        lines += [
            f"## {mode}",
            "",
            f"Gate passed in {sum(b.passed for b in ma.blocks)} of {len(ma.blocks)} blocks "
            f"({ma.gate_pass_fraction:.0%}); equivalent on "
            f"{sum(e.equivalent for e in ma.equivalence.values())} of {len(ma.equivalence)} "
            f"metrics ({ma.equivalence[PAPER_METRICS[0]].n} paired trials).",
            "",
            "| metric | CP - target (sd) | 90% CI (sd) | TOST p | equivalent |",
            "| --- | --- | --- | --- | --- |",
        ]
        for name, e in ma.equivalence.items():
            lines.append(f"| {name} | {e.diff_sd:+.3f} | [{e.ci90_sd[0]:+.3f}, "
                         f"{e.ci90_sd[1]:+.3f}] | {e.p:.3g} | "
                         f"{'yes' if e.equivalent else 'NO'} |")  # fmt: skip
        lines.append("")
    lines += ["Files: `summary.json`, `blocks.csv` (one row per block), `trials.csv` (one row "
              "per trial and player), `equivalence.png` (forest plot).", ""]  # fmt: skip
    return "\n".join(lines)


def write_assessment(
    res: AssessResult, out: Path, *, policy_info: dict[str, Any], extra: dict[str, Any]
) -> None:
    """Write every assessment output into the folder ``out`` (``policy_info``: per mode)."""
    write_json(out / "summary.json", {**assessment_summary(res), "policy": policy_info,
                                      "provenance": provenance(), **extra})  # fmt: skip
    atomic_write_text(out / "blocks.csv", blocks_csv(res))
    atomic_write_text(out / "trials.csv", assessment_trials_csv(res))
    # One CP, or one per mode: name each distinct one.
    name = ", ".join(dict.fromkeys(str(i.get("name", "cp")) for i in policy_info.values()))
    atomic_write_text(out / "report.md", assessment_markdown(res, name))
    intervals = {mode: {k: (e.diff_sd, *e.ci90_sd) for k, e in ma.equivalence.items()}
                 for mode, ma in res.modes.items()}  # fmt: skip
    plot_equivalence(intervals, res.config.margin, out / "equivalence.png",
                     title=f"{name} vs {res.target_name}: {res.config.blocks} blocks x "
                     f"{res.config.trials} trials per mode")  # fmt: skip
