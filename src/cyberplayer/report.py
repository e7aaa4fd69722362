"""Files of a validation run: ``metrics.csv``, ``summary.json``, ``report.md`` and figures."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from .files import atomic_write_text, provenance, write_json
from .plots import plot_metric_boxplots, plot_trial, plot_velocity_distributions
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
