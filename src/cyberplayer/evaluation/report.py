"""Files of a validation run (``metrics.csv``, ``summary.json``, ``summary.csv``,
``comparison.csv``, ``report.md``, figures) and of an assessment (``summary.json``,
``summary.csv``, ``comparison.csv``, ``blocks.csv``, ``trials.csv``, ``report.md``,
``equivalence.png``).

Every table is tidy and written by :func:`cyberplayer.io.files.write_table`; ``summary.csv``
and ``comparison.csv`` hold the figures of ``summary.json`` (full precision), one row per
mode, metric and player, and one per mode and metric (the CP against the target).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from cyberplayer.analysis.stats import Equivalence, GroupSummary
from cyberplayer.evaluation.assessment import AssessConfig, AssessResult, ModeAssessment
from cyberplayer.evaluation.observer import FEATURE_SETS, ROWS, ObserverResult
from cyberplayer.evaluation.plots import (
    plot_equivalence,
    plot_metric_boxplots,
    plot_observer,
    plot_trial,
    plot_velocity_distributions,
)
from cyberplayer.evaluation.validation import (
    METRICS,
    PAPER_METRICS,
    PAPER_RESULTS,
    ValidationResult,
    acceptance,
    bars_waived,
)
from cyberplayer.io.files import atomic_write_text, provenance, write_json, write_table

_CSV_METRICS = (*METRICS[:1], "phase_error_plain", *METRICS[1:])
#: The ``player`` column of every table: the cyber player or the VT it emulates. The
#: player's name (``CP``, ``VT4``) is the ``name`` column.
PLAYERS = ("cp", "target")

#: Types of ``metrics.csv``'s columns (its Parquet file).
_METRICS_TYPES = {
    "trial": "int64",
    "player": "string",
    "name": "string",
    **dict.fromkeys(_CSV_METRICS, "float64"),
    "degenerate": "int64",
    "n_neighbours": "int64",
    "neighbours": "string",
}

#: Columns of ``summary.csv``: one row per mode, metric and player (``cp``, ``target``:
#: :data:`PLAYERS`). ``mean, sd, n``: the trials the Wilcoxon test used (outlier pairs
#: removed; over every usable trial in an assessment); ``mean_all, sd_all, n_all``: every
#: non-degenerate trial (the paper's mean +- sd).
SUMMARY_COLUMNS: tuple[str, ...] = ("mode", "metric", "player", "name", "mean", "sd", "n")
SUMMARY_COLUMNS += ("mean_all", "sd_all", "n_all")
#: Columns of ``comparison.csv``: one row per mode and metric, the paired comparison of the
#: CP with the target (once, not on both players' rows). ``n_pairs, n_degenerate``; ``W,
#: p, effect_size``: the paired Wilcoxon test; ``margin`` to ``equivalent`` (1/0): the
#: equivalence test (TOST) of the CP - target difference in target sd units, where there
#: is one; empty: none.
COMPARISON_COLUMNS: tuple[str, ...] = ("mode", "metric", "n_pairs", "n_degenerate", "W", "p")
COMPARISON_COLUMNS += ("effect_size",)
COMPARISON_COLUMNS += ("margin", "diff_sd", "ci90_lo", "ci90_hi", "p_tost", "equivalent")
_SUMMARY_TYPES = {
    **dict.fromkeys(SUMMARY_COLUMNS + COMPARISON_COLUMNS, "float64"),
    **dict.fromkeys(("mode", "metric", "player", "name"), "string"),
    **dict.fromkeys(("n", "n_all", "n_pairs", "n_degenerate", "equivalent"), "int64"),
}


def metrics_table(res: ValidationResult) -> list[list[str]]:
    """``metrics.csv``: one row per trial and player (``player``: ``cp`` or ``target``,
    :data:`PLAYERS`; ``name``: ``CP`` or the target's name), header first."""
    target_name = res.names[res.target]
    head = ["trial", "player", "name", *_CSV_METRICS, "degenerate", "n_neighbours", "neighbours"]
    rows = [head]
    for b in range(res.config.n_trials):
        nbs = ";".join(res.names[j] for j in res.neighbours[b])
        for who, label in (("cp", "CP"), ("target", target_name)):
            m = res.metrics[who]
            vals = [f"{m[k][b]:.6g}" for k in _CSV_METRICS]
            flag = "1" if m["degenerate"][b] else "0"
            rows.append([str(b), who, label, *vals, flag, str(len(res.neighbours[b])), nbs])
    return rows


def _figure(value: Any) -> str:
    """A figure of ``summary.json`` as a cell: full precision (``repr``), bools as 1/0, empty
    for None and NaN (JSON null)."""
    if value is None:
        return ""
    if isinstance(value, bool | np.bool_):
        return "1" if value else "0"
    if isinstance(value, int | np.integer):
        return str(int(value))
    return repr(float(value)) if math.isfinite(value) else ""


def summary_rows(
    mode: str, metrics: Mapping[str, Any], names: Mapping[str, str]
) -> tuple[list[list[str]], list[list[str]]]:
    """Rows of ``summary.csv`` (:data:`SUMMARY_COLUMNS`) and of ``comparison.csv``
    (:data:`COMPARISON_COLUMNS`) for one mode.

    ``metrics``: ``summary.json``'s entries, metric -> {``cp``, ``target`` (mean, sd, n),
    optionally ``cp_all``, ``target_all``, ``n_pairs``, ``W``, ``p``, ``equivalence``...};
    ``names``: the players' names (``cp`` -> ``CP``, ``target`` -> ``VT4``).
    """
    players, pairs = [], []
    for metric, e in metrics.items():
        eq = e.get("equivalence") or {}
        lo, hi = eq.get("ci90_sd") or (None, None)
        for who in ("cp", "target"):
            g, a = e.get(who) or {}, e.get(f"{who}_all") or {}
            own = [g.get("mean"), g.get("sd"), g.get("n"), a.get("mean"), a.get("sd"), a.get("n")]
            players.append([mode, metric, who, names[who], *map(_figure, own)])
        shared = [e.get("n_pairs"), e.get("n_degenerate"), e.get("W"), e.get("p")]
        shared += [e.get("effect_size"), eq.get("margin"), eq.get("diff_sd"), lo, hi]
        shared += [eq.get("p_tost"), eq.get("equivalent")]
        pairs.append([mode, metric, *map(_figure, shared)])
    return players, pairs


def write_summary_table(
    out: Path, rows: tuple[list[list[str]], list[list[str]]], fmt: str = "csv"
) -> Path:
    """Write ``summary.csv`` and ``comparison.csv`` (or ``.parquet``) in ``out``
    (:func:`summary_rows`); return the first."""
    players, pairs = rows
    write_table(
        out / "comparison.csv", [list(COMPARISON_COLUMNS), *pairs], fmt=fmt, types=_SUMMARY_TYPES
    )
    return write_table(
        out / "summary.csv", [list(SUMMARY_COLUMNS), *players], fmt=fmt, types=_SUMMARY_TYPES
    )


def _fmt(entry: dict[str, Any] | None, digits: int = 3) -> str:
    if not entry or entry.get("mean") is None:
        return "n/a"
    sd = entry.get("sd")
    return (
        f"{entry['mean']:.{digits}g} ± {sd:.2g}"
        if sd is not None
        else f"{entry['mean']:.{digits}g}"
    )


def policy_label(info: Mapping[str, Any]) -> str:
    """A policy as reports name it: its name and, for a model cyberplayer trained, the
    algorithm that made it (``info``: :func:`cyberplayer.pipelines.workflows.policy_info`)."""
    name = f"`{info.get('name', 'cp')}`"
    if info.get("algorithm"):
        name += f" (trained by {info['algorithm']}: {info['algorithm_description']})"
    return name


def protocol_phrase(epsilon: float, random_actions: str) -> str:
    """Which protocol a report's figures come from: greedy, or random actions with their
    probability and magnitudes (``random_actions``: ``"paper"`` or ``"own"``).

    >>> protocol_phrase(0.0, "paper")
    'protocol greedy (epsilon 0: no random actions, as in live play)'
    >>> protocol_phrase(0.1, "own").endswith("at the CP's own magnitudes: its action set)")
    True
    """
    if float(epsilon) == 0.0:
        return "protocol greedy (epsilon 0: no random actions, as in live play)"
    where = (
        "the paper's magnitudes: its nine accelerations, -4..4 units/s^2"
        if random_actions == "paper"
        else "the CP's own magnitudes: its action set"
    )
    return f"protocol epsilon {epsilon:g} (random actions with probability {epsilon:g}, at {where})"


def report_markdown(res: ValidationResult, title: str, policy_name: str) -> str:
    """The paper's table beside this run's, and the acceptance checks."""
    s = res.summary
    cfg = res.config
    lines = [
        f"# {title}",
        "",
        f"Cyber player {policy_name} against {res.names[res.target]} in the group "
        f"{', '.join(res.names)}: {cfg.n_trials} trials of {cfg.duration_s:g} s, "
        f"{cfg.topology} graph per trial, {cfg.mode} mode, "
        f"{protocol_phrase(cfg.epsilon, cfg.random_actions)}, seed {cfg.seed}. "
        f"Wall time {res.wall_time_s:.1f} s.",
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
    waived = bars_waived(s)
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
        *[
            f"- {'PASS' if ok else 'FAIL'} {name}"
            + (" (waived: the target itself misses this bar)" if name in waived else "")
            for name, ok in checks.items()
        ],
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


_OBSERVER_ROW_WORDS = {
    "cp": "CP vs target, all features",
    "cp_no_acc_jerk": "CP vs target, without acceleration and jerk",
    "cp_own_motion": "CP vs target, own motion only",
    "cp_relation": "CP vs target, relation to the group only",
    "self": "sanity: target vs itself on other seeds (about 0.5)",
    "noise": "sanity: target vs target + white noise (must be detected)",
}


def observer_markdown(results: Mapping[str, ObserverResult]) -> list[str]:
    """``report.md``'s observer section: every row per mode and rate, the importance."""
    if not results:
        return []
    cfg = next(iter(results.values())).config
    lines = [
        "## Observer test",
        "",
        f"Can a classifier tell the CP's positions from the target's? Windows of "
        f"{cfg.window_s:g} s, features of the positions by finite differences (velocity, "
        "acceleration, jerk; rhythm; the relation to the neighbours' mean), a gradient-"
        f"boosting classifier cross-validated over {cfg.n_splits} folds grouped by trial; "
        "window AUC and whole-trial AUC (mean window score per trial), 90% CI by bootstrap "
        f"over trials ({cfg.n_boot} replicates), seed {cfg.seed}. 0.5: indistinguishable; 1: "
        "always told apart. The second rate resamples the positions (linear interpolation) "
        f"to a person recording's {cfg.rates[-1]:g} Hz. The relation to the group is apart "
        "from the own motion: in shadow mode the neighbours follow the target and not the "
        "CP, a difference the protocol itself makes. With few trials the AUC of two "
        "indistinguishable players scatters widely around 0.5, below it as often as above; "
        "the interval covers the sampling of trials, not the refitting of the classifier. "
        "Feature sets: "
        + "; ".join(f"`{k}` = {', '.join(v)}" for k, v in FEATURE_SETS.items())
        + ".",
        "",
    ]
    for mode, res in results.items():
        lines += [
            f"### {mode}",
            "",
            "| comparison | rate | trials | window AUC [90% CI] | trial AUC [90% CI] |",
            "| --- | --- | --- | --- | --- |",
        ]
        for rate in res.config.rates:
            for name in ROWS:
                key = f"{name}@{rate:.0f}Hz"
                if key not in res.rows:
                    continue
                r = res.rows[key]
                lines.append(
                    f"| {_OBSERVER_ROW_WORDS[name]} | {rate:.0f} Hz | "
                    f"{r.n_trials[0]} vs {r.n_trials[1]} | {r.window_auc:.3f} "
                    f"[{r.window_ci[0]:.3f}, {r.window_ci[1]:.3f}] | {r.trial_auc:.3f} "
                    f"[{r.trial_ci[0]:.3f}, {r.trial_ci[1]:.3f}] |"
                )
        main = res.rows.get(f"cp@{res.config.rates[0]:.0f}Hz")
        if main is not None and main.importance:
            top = sorted(main.importance.items(), key=lambda kv: -kv[1])[:5]
            lines += [
                "",
                "Permutation importance (drop of the window AUC, all features, "
                f"{res.config.rates[0]:.0f} Hz): groups "
                + ", ".join(f"{g} {v:.3f}" for g, v in main.group_importance.items())
                + "; top features "
                + ", ".join(f"{f} {v:.3f}" for f, v in top)
                + ".",
            ]
        lines.append("")
    lines += ["Figure: `observer.png` (ROC curves, importance).", ""]
    return lines


def write_observer(results: Mapping[str, ObserverResult], out: Path, title: str) -> None:
    """``observer.png`` of :func:`plot_observer` when there is an observer test."""
    if results:
        plot_observer(results, out / "observer.png", title=title)


def write_validation(
    res: ValidationResult,
    out: Path,
    *,
    policy_info: dict[str, Any],
    extra: dict[str, Any] | None = None,
    title: str = "Validation of the cyber player",
    fmt: str = "csv",
) -> None:
    """Write every validation output into the folder ``out`` (tables in ``fmt``), with the
    observer test's section, figure and ``summary.json`` entry when ``res.observer`` holds
    one."""
    observed = {} if res.observer is None else {res.config.mode: res.observer}
    write_table(out / "metrics.csv", metrics_table(res), fmt=fmt, types=_METRICS_TYPES)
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
        **({"observer": {m: o.as_dict() for m, o in observed.items()}} if observed else {}),
        "provenance": provenance(),
        **(extra or {}),
    }
    write_json(out / "summary.json", summary)
    names = {"cp": "CP", "target": res.names[res.target]}
    write_summary_table(out, summary_rows(res.config.mode, res.summary, names), fmt)
    text = report_markdown(res, title, policy_label(policy_info))
    atomic_write_text(out / "report.md", "\n".join([text, *observer_markdown(observed)]))
    write_observer(observed, out, f"CP vs {res.names[res.target]}: the observer test")
    plot_metric_boxplots(
        res.metrics,
        out / "boxplots.png",
        p_values={k: res.summary[k].get("p") for k in PAPER_METRICS},
        title=f"CP vs {res.names[res.target]} over {res.config.n_trials} trials",
    )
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
        t,
        positions,
        labels,
        out / "sample_trial.png",
        title=f"trial {b}: CP ({res.config.mode}) and the group; {res.names[tgt]}'s neighbours: "
        f"{', '.join(res.names[j] for j in res.neighbours[b])}",
        highlight="CP",
        target=tgt + 1,
        neighbour_mean=res.cp_neighbour_mean[b],
        neighbour_mean_label=f"mean of {res.names[tgt]}'s neighbours",
        graph=graph,
    )
    plot_velocity_distributions(
        res.cp_v,
        res.vt_v[:, tgt],
        out / "velocity_distributions.png",
        labels=("CP", res.names[tgt]),
        title=f"velocity distributions over {res.config.n_trials} trials "
        f"(mean EMD CP-{res.names[tgt]} {np.mean(res.metrics['cp']['velocity_emd']):.3f})",
    )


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
            # The groups the equivalence tests compare: every usable trial of every block.
            "pooled": {
                k: {who: asdict(GroupSummary.of(ma.pooled(who, k))) for who in ("cp", "target")}
                for k in PAPER_METRICS
            },
            "by_neighbour_count": {
                str(c): {k: e.as_dict() for k, e in eq.items()}
                for c, eq in ma.by_neighbour_count().items()
            },
        }
    observer = {m: o.as_dict() for m, o in res.observer.items()}
    return {
        "modes": modes,
        "target": res.target_name,
        **({"observer": observer} if observer else {}),
        "config": asdict(res.config),
        "wall_time_s": round(res.wall_time_s, 3),
    }


def _cell(value: float | None) -> str:
    return "" if value is None or not np.isfinite(value) else f"{value:.6g}"


def blocks_table(res: AssessResult) -> list[list[str]]:
    """One row per mode and block: seed, gate, the five p-values and the CP's means."""
    rows = [
        [
            "mode",
            "block",
            "seed",
            "gate",
            *(f"p_{k}" for k in PAPER_METRICS),
            *(f"cp_{k}" for k in PAPER_METRICS),
        ]
    ]
    for mode, ma in res.modes.items():
        for b in ma.blocks:
            rows.append(
                [
                    mode,
                    str(b.index),
                    str(b.seed),
                    str(int(b.passed)),
                    *(_cell(b.p[k]) for k in PAPER_METRICS),
                    *(_cell(b.cp_mean[k]) for k in PAPER_METRICS),
                ]
            )
    return rows


def assessment_trials_table(res: AssessResult) -> list[list[str]]:
    """Tidy per-trial table: mode, block, trial seed, player (cp/target) and every metric."""
    names = (
        "phase_error",
        "rms",
        "time_lag",
        "max_xcov",
        "group_sync",
        "dyadic_sync",
        "velocity_emd",
    )
    rows = [["mode", "block", "trial_seed", "player", "n_neighbours", *names, "degenerate"]]
    for mode, ma in res.modes.items():
        for b in ma.blocks:
            n = b.metrics["cp"]["rms"].size
            for i in range(n):
                for who in ("cp", "target"):
                    m = b.metrics[who]
                    rows.append(
                        [
                            mode,
                            str(b.index),
                            str(b.seed + i),
                            who,
                            str(int(m["n_neighbours"][i])),
                            *(_cell(float(m[k][i])) for k in names),
                            str(int(m["degenerate"][i])),
                        ]
                    )
    return rows


def assessment_markdown(res: AssessResult, policy_name: str) -> str:
    """``report.md``: the gate per block and the pooled equivalence tests, per mode."""
    c = res.config
    last = c.seed + c.blocks * c.trials - 1
    lines = [
        "# Assessment of the cyber player",
        "",
        f"Cyber player {policy_name} against {res.target_name}: {c.blocks} blocks of "
        f"{c.trials} trials of {c.duration_s:g} s per mode (validation seeds {c.seed}..{last}, "
        f"block j starting at {c.seed} + {c.trials} j), {c.topology} graph per trial, "
        f"{protocol_phrase(c.epsilon, c.random_actions)}. Wall time {res.wall_time_s:.1f} s.",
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
            lines.append(
                f"| {name} | {e.diff_sd:+.3f} | [{e.ci90_sd[0]:+.3f}, "
                f"{e.ci90_sd[1]:+.3f}] | {e.p:.3g} | "
                f"{'yes' if e.equivalent else 'NO'} |"
            )
        lines += ["", *_by_count_lines(ma)]
    lines += observer_markdown(res.observer)
    lines += [
        "Files: `summary.json`, `summary.csv` (its figures, one row per mode, metric and "
        "player), `comparison.csv` (one row per mode and metric), `blocks.csv` (one row per "
        "block), `trials.csv` (one row per trial and player), `columns.json` (every "
        "column's unit and definition), `equivalence.png` (forest plot).",
        "",
    ]
    return "\n".join(lines)


def _by_count_lines(ma: ModeAssessment) -> list[str]:
    """``report.md``'s table of the paired differences per number of the target's
    neighbours (:meth:`ModeAssessment.by_neighbour_count`)."""
    by = ma.by_neighbour_count()
    if len(by) < 2:
        return []
    lines = [
        "By the target's number of neighbours (CP - target in the sd of those trials, "
        "90% CI; a description, not a test):",
        "",
        "| neighbours | trials | " + " | ".join(PAPER_METRICS) + " |",
        "| --- | --- |" + " --- |" * len(PAPER_METRICS),
    ]
    for c, eq in by.items():
        cells = [
            f"{e.diff_sd:+.2f} [{e.ci90_sd[0]:+.2f}, {e.ci90_sd[1]:+.2f}]" for e in eq.values()
        ]
        lines.append(f"| {c} | {eq[PAPER_METRICS[0]].n} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def write_assessment(
    res: AssessResult, out: Path, *, policy_info: dict[str, Any], extra: dict[str, Any]
) -> None:
    """Write every assessment output into the folder ``out`` (``policy_info``: per mode)."""
    summary = assessment_summary(res)
    write_json(
        out / "summary.json",
        {**summary, "policy": policy_info, "provenance": provenance(), **extra},
    )
    players: list[list[str]] = []
    pairs: list[list[str]] = []
    for mode, s in summary["modes"].items():
        per_metric = {
            k: {**s["pooled"][k], "n_pairs": e["n"], "equivalence": e}
            for k, e in s["equivalence"].items()
        }
        mode_players, mode_pairs = summary_rows(
            mode, per_metric, {"cp": "CP", "target": res.target_name}
        )
        players += mode_players
        pairs += mode_pairs
    write_summary_table(out, (players, pairs))
    write_table(out / "blocks.csv", blocks_table(res))
    write_table(out / "trials.csv", assessment_trials_table(res))
    # One CP, or one per mode: name each distinct one.
    name = ", ".join(dict.fromkeys(policy_label(i) for i in policy_info.values()))
    atomic_write_text(out / "report.md", assessment_markdown(res, name))
    intervals = {
        mode: {k: (e.diff_sd, *e.ci90_sd) for k, e in ma.equivalence.items()}
        for mode, ma in res.modes.items()
    }
    plot_equivalence(
        intervals,
        res.config.margin,
        out / "equivalence.png",
        title=f"{name} vs {res.target_name}: {res.config.blocks} blocks x "
        f"{res.config.trials} trials per mode",
    )
    write_observer(res.observer, out, f"{name} vs {res.target_name}: the observer test")


# ----------------------------------------------------------------- reproduce report

_CRITERIA = {
    "cp_rms<=0.075": "CP RMS error at most 0.075",
    "cp_K>=0.85": "CP maximum cross-covariance K at least 0.85",
    "cp_group_sync>=0.75": "CP group synchronisation at least 0.75",
}


def criterion_words(name: str) -> str:
    """An :func:`~cyberplayer.evaluation.validation.acceptance` check's name in words."""
    if name.startswith("p>0.05:"):
        return f"{name.split(':', 1)[1]}: CP and VT4 not significantly different (p > 0.05)"
    return _CRITERIA.get(name, name)


#: Blocks of a full assessment (``cyberplayer assess``'s default): fewer are a short one.
FULL_ASSESSMENT_BLOCKS = 20


def _margin(ma: ModeAssessment) -> float:
    """The equivalence margin of an assessment (target sd)."""
    e = next(iter(ma.equivalence.values()))
    return float(e.margin)


def _count(n: int, noun: str) -> str:
    """``"1 block"``, ``"4 blocks"``."""
    return f"{n} {noun}{'' if n == 1 else 's'}"


def _reproduce_equivalence(mine: ModeAssessment, shipped: ModeAssessment) -> list[str]:
    """The short assessment of ``reproduce``: both CPs' equivalence, and in words what so
    few blocks can and cannot show."""
    blocks, margin = len(mine.blocks), _margin(mine)
    half = max((e.ci90_sd[1] - e.ci90_sd[0]) / 2 for e in mine.equivalence.values())

    def said(ma: ModeAssessment) -> str:
        n_eq = sum(e.equivalent for e in ma.equivalence.values())
        gate = sum(b.passed for b in ma.blocks)
        return (
            f"equivalent on {n_eq} of {len(ma.equivalence)} metrics, gate passed in {gate} "
            f"of {_count(blocks, 'block')}"
        )

    def cell(e: Equivalence) -> str:
        verdict = "yes" if e.equivalent else "NO"
        return f"{e.diff_sd:+.2f} [{e.ci90_sd[0]:+.2f}, {e.ci90_sd[1]:+.2f}] {verdict}"

    short = blocks < FULL_ASSESSMENT_BLOCKS
    if short:
        words = [
            f"What {_count(blocks, 'block')} can show: a CP clearly unlike VT4 (an interval "
            f"beyond ±{margin:g} sd) and roughly where each metric lies (the widest interval "
            f"here is ±{half:.2f} sd). What they cannot show: that a CP is equivalent to VT4. "
            "With intervals this wide, a CP whose true difference lies near the margin falls "
            f"inside or outside it by chance; a gate count over {_count(blocks, 'block')} "
            f"moves in steps of {1 / blocks:.0%}; and one seed range can favour a CP (the "
            "shipped closed-loop CP's lag ranged from +0.04 to +0.14 sd over four 20-block "
            "seed ranges). "
            f"The project's equivalence claims rest on {FULL_ASSESSMENT_BLOCKS} blocks on "
            f"seeds never used in development (`cyberplayer assess --modes {mine.mode} "
            f"--blocks {FULL_ASSESSMENT_BLOCKS} --seed S`, docs/method.md)."
        ]
    else:
        words = [
            f"{_count(blocks, 'block')}: the assessment the project's equivalence claims rest "
            f"on (the widest interval here is ±{half:.2f} sd), provided its seeds were never "
            "used to choose the CP's settings (docs/method.md, 'How a CP is assessed')."
        ]
    return [
        "## Equivalence (a short assessment)" if short else "## Equivalence",
        "",
        f"Your CP: {said(mine)}. The shipped CP: {said(shipped)}. CP - VT4 in VT4's sd, "
        "90% interval, equivalent when the interval lies inside "
        f"±{margin:g} sd (`assess/report.md`, `assess_shipped/report.md`):",
        "",
        "| metric | your CP | shipped CP |",
        "| --- | --- | --- |",
        *[
            f"| {k} | {cell(e)} | {cell(shipped.equivalence[k])} |"
            for k, e in mine.equivalence.items()
        ],
        "",
        *words,
        "",
    ]


def _reproduce_verdict(res: ValidationResult, shipped: ValidationResult, quick: bool) -> list[str]:
    """The verdict in words, the criteria table and the metric table, quick CP vs shipped."""
    mine, theirs = acceptance(res.summary), acceptance(shipped.summary)
    n_ok, n_all = sum(mine.values()), len(mine)
    if all(mine.values()):
        verdict = f"**The CP you trained passes all {n_all} criteria** of the paper's validation."
    else:
        failed = [criterion_words(k) for k, ok in mine.items() if not ok]
        which = f"it fails: {'; '.join(failed)}" if len(failed) <= 2 else "table below"
        verdict = (
            f"**The CP you trained passes {n_ok} of {n_all} criteria** of the paper's "
            f"validation ({which})."
        )
    if quick and not all(mine.values()):
        verdict += (
            " That is expected of a quick run: a CP needs the full training to move "
            "like VT4 (drop `--quick`, about 1.5 minutes)."
        )
    verdict += (
        f" The shipped CP passes {sum(theirs.values())} of {n_all} on the same trials. One "
        "validation is a single draw: even VT4's own control law, playing as a CP, fails the "
        "paper's gate in 30-40% of runs. Whether a CP is *equivalent* to VT4 is what "
        "`cyberplayer assess` tests, over 20 blocks of 60 trials (README, *Results*)."
    )

    def cell(s: dict[str, Any], name: str, who: str) -> str:
        e = s[name].get(f"{who}_all", s[name][who])
        if e.get("mean") is None:
            return "n/a"
        return f"{e['mean']:.3g} ± {e['sd']:.2g}" if e.get("sd") is not None else f"{e['mean']:.3g}"

    def pval(s: dict[str, Any], name: str) -> str:
        return "n/a" if s[name].get("p") is None else f"{s[name]['p']:.3f}"

    return [
        "## Verdict",
        "",
        verdict,
        "",
        "| criterion | your CP | shipped CP |",
        "| --- | --- | --- |",
        *[
            f"| {criterion_words(k)} | {'pass' if mine[k] else 'FAIL'} | "
            f"{'pass' if theirs[k] else 'FAIL'} |"
            for k in mine
        ],
        "",
        "Mean ± sd over the trials, and the paired Wilcoxon p against VT4:",
        "",
        "| metric | your CP | shipped CP | VT4 | p (your CP) | p (shipped CP) |",
        "| --- | --- | --- | --- | --- | --- |",
        *[
            f"| {k} | {cell(res.summary, k, 'cp')} | {cell(shipped.summary, k, 'cp')} | "
            f"{cell(res.summary, k, 'target')} | {pval(res.summary, k)} | "
            f"{pval(shipped.summary, k)} |"
            for k in PAPER_METRICS
        ],
        "",
    ]


_REPRODUCE_FIGURES = [
    "## Figures",
    "",
    "**Training** (paper Figure 2): RMS error of the CP and of VT4 against each neighbour, "
    "per trial.",
    "",
    "![training curve](train/training_curve.png)",
    "",
    "**A validation trial** (paper Figure 3): your CP, then the shipped CP.",
    "",
    "![your CP](validate/sample_trial.png)",
    "![shipped CP](validate_shipped/sample_trial.png)",
    "",
    "**The five metrics over all trials** (paper Figure 4): your CP, then the shipped CP.",
    "",
    "![your CP](validate/boxplots.png)",
    "![shipped CP](validate_shipped/boxplots.png)",
    "",
    "**Velocity distributions** of the CP and VT4.",
    "",
    "![your CP](validate/velocity_distributions.png)",
    "![shipped CP](validate_shipped/velocity_distributions.png)",
    "",
    "Each folder's `report.md` has the full table (W, effect sizes, the paper's figures) and "
    "its `summary.json` the numbers.",
    "",
]


_MODE_WORDS = {
    "shadow": "in shadow mode (it sees VT4's neighbours, nobody sees it)",
    "closed_loop": "in closed loop (in VT4's seat: VT4's neighbours see it and follow it)",
}


def reproduce_markdown(
    res: ValidationResult,
    shipped: ValidationResult,
    assessed: ModeAssessment,
    shipped_assessed: ModeAssessment,
    *,
    training: str,
    shipped_name: str,
    quick: bool,
    train_meta: str,
    assess_config: AssessConfig,
) -> str:
    """``report.md`` of ``cyberplayer reproduce``: what was done and the verdicts in words,
    the equivalence of a short assessment, the figures, the CP just trained beside the
    shipped one, the configuration last.

    ``training`` is a sentence on the training run; ``train_meta`` its ``meta.json``.
    """
    cfg = res.config
    mode = _MODE_WORDS.get(cfg.mode, f"in {cfg.mode} mode")
    blocks = len(assessed.blocks)
    lines = [
        "# cyberplayer reproduce: a cyber player trained and validated",
        "",
        "## What was done",
        "",
        "1. **Training** (`train/`): a cyber player (a Q-network) learnt to move like the "
        f"virtual trainer VT4 while coordinating with its neighbours. {training}",
        f"2. **Validation** (`validate/`): the paper's protocol on {cfg.n_trials} trials of "
        f"{cfg.duration_s:g} s (the paper uses 60): the group VT5, VT6, VT7, VT4 on a new "
        f"random graph per trial, the CP {mode} with {cfg.epsilon:.0%} random actions, "
        "compared with VT4 trial by trial.",
        f"3. **Equivalence** (`assess/`): {_count(blocks, 'block')} of "
        f"{_count(assess_config.trials, 'trial')} of {assess_config.duration_s:g} s from seed "
        f"{assess_config.seed}, the same mode: is the CP within ±{assess_config.margin:g} sd "
        "of VT4 on each of the five metrics?",
        f"4. **For comparison** (`validate_shipped/`, `assess_shipped/`): the shipped CP for "
        f"this mode (`{shipped_name}`, a full training) on the same trials.",
        "",
        *_reproduce_verdict(res, shipped, quick),
        *_reproduce_equivalence(assessed, shipped_assessed),
        *_REPRODUCE_FIGURES,
        "## Appendix: configuration",
        "",
        "The training run's `train/meta.json` (configuration, seed, versions):",
        "",
        "```json",
        train_meta.rstrip(),
        "```",
        "",
    ]
    return "\n".join(lines)
