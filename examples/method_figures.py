"""Every figure of docs/method.md, by one command::

    python examples/method_figures.py --out docs/figures        # or: make figures

Recomputed here (about 2-3 minutes of CPU; on the 2-core machine shared with others, 8
minutes at a load of 10 and 17 at a load of 20-30; progress printed; every seed is from
60,000,000 on, disjoint from every range the lab notes report):

- ``overview.png``: one 60 s trial of the paper's group of four (VT5, VT6, VT7 and VT4's
  seat) with the shipped closed-loop CP in VT4's seat, and the same trial with VT4 itself
  in its seat (trial seed 60,000,000);
- ``oracle.png``: the shadow-mode bound. The detached copy (VT4's law with the CP's own
  signature draw, rounded to the nine actions, no anticipation) at a few signature gains,
  its trajectory advanced by ``d`` samples after the fact, against the lab's recorded
  causal laws and oracle (blocks from 61,000,000);
- ``gate.png``: the share of blocks in which VT4's own law, played as a CP in closed
  loop, passes the paper's per-block gate (blocks from 62,000,000), beside the lab's
  recorded rates.

Replotted from the lab's recorded figures (``docs/lab/data/*.csv``, whose provenance is in
``docs/lab/data/README.md``): ``verdicts.png`` (Q-learning against imitation),
``group_size.png``, ``sync_by_size.png`` and ``people.png``. The recomputed numbers are
written to ``OUT/recomputed.csv``.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from cyberplayer.analysis import metrics as M
from cyberplayer.analysis.stats import equivalence_test
from cyberplayer.core.constants import DT, n_steps
from cyberplayer.evaluation import plots
from cyberplayer.evaluation.assessment import AssessConfig, assess
from cyberplayer.evaluation.plots import _save
from cyberplayer.evaluation.validation import (
    PAPER_METRICS,
    ValidationConfig,
    _play,
    _table,
)
from cyberplayer.game import presets
from cyberplayer.io.files import atomic_write_text, csv_text
from cyberplayer.learn.model_io import load_policy
from cyberplayer.learn.vt_player import VirtualTrainerPlayer
from cyberplayer.policy.pretrained import pretrained_policy_path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from shadow_law_search import AnticipatingLaw  # the lab's law, beside this script

FloatArray = NDArray[np.float64]
REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "docs" / "lab" / "data"
#: The five paper metrics as the figures name them (same order as PAPER_METRICS).
SHORT = ("phase", "rms", "lag", "k", "sync")
TITLES = ("phase error", "RMS", "time lag", "K", "group sync")
MARGIN = 0.2
#: Ticks of the forest plots' axis (linear within +-0.5 sd, logarithmic beyond).
FOREST_TICKS = (-1.0, -0.2, 0.0, 0.2, 1.0)
OVERVIEW_SEED = 60_000_000
ORACLE_SEED = 61_000_000
GATE_SEED = 62_000_000
#: (signature gain, advance in samples) of the recomputed oracle points.
ORACLE_POINTS = ((1.0, 0), (1.0, 4), (0.95, 4), (0.9, 4), (0.85, 4))
#: The lab's fitted line through every causal law: sync excess = a + b x RMS excess.
TRADEOFF_LINE = (0.073, -0.126)


def read_rows(path: Path) -> list[dict[str, str]]:
    """The rows of one of the lab's tidy CSV files."""
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def value(row: dict[str, Any], key: str) -> float:
    """A number of a row; NaN where the lab recorded none (an empty cell)."""
    text = str(row.get(key, "")).strip()
    return float(text) if text else float("nan")


def _progress(message: str, start: float) -> None:
    print(f"[{time.perf_counter() - start:6.0f} s] {message}", flush=True)


# -- recomputation -----------------------------------------------------------------------


@dataclass
class Overview:
    """One trial: the closed-loop world (the CP in VT4's seat) and VT4's own world."""

    t: FloatArray
    names: tuple[str, ...]
    target: int
    closed_loop: FloatArray  # (players, samples): the CP in the target's row
    own: FloatArray  # (players, samples): VT4 itself in its row
    neighbours: tuple[int, ...]


def overview_trial(seed: int = OVERVIEW_SEED) -> Overview:
    """Trial ``seed`` of the validation protocol, the shipped closed-loop CP in VT4's seat
    (with the protocol's 10 % random actions) and VT4 itself (the shadow world)."""
    policy = load_policy(pretrained_policy_path("closed_loop"))
    cfg = ValidationConfig(n_trials=2, seed=seed, mode="closed_loop")
    game, _, _, own, _, _ = _play(policy, cfg, None, "shadow")
    _, cp_x, _, world, _, _ = _play(policy, cfg, None, "closed_loop")
    tgt = game.target
    closed = world[0].copy()
    closed[tgt] = cp_x[0]
    idx, mask = game.target_neighbours
    return Overview(
        t=np.arange(cp_x.shape[1], dtype=np.float64) * DT,
        names=tuple(m.name for m in game.members),
        target=tgt,
        closed_loop=closed,
        own=own[0],
        neighbours=tuple(int(j) for j in idx[0, mask[0]]),
    )


def oracle_sweep(
    seed: int = ORACLE_SEED,
    blocks: int = 1,
    points: Sequence[tuple[float, int]] = ORACLE_POINTS,
    start: float | None = None,
) -> list[dict[str, Any]]:
    """The detached copy at signature gain ``g``, its trajectory advanced by ``d`` samples
    after the fact (``x(t + d)``; no causal player can do this), against VT4 on the same
    trials, for each ``(g, d)`` of ``points``. Rows: the five pooled CP - VT4 differences
    in VT4 sd with their 90 % CIs; both players are scored on the same window."""
    start = time.perf_counter() if start is None else start
    vt4 = presets.group("validation")[-1].params
    steps = n_steps(60.0) - 1
    pooled: dict[tuple[float, int], dict[str, dict[str, list[FloatArray]]]] = {}
    for j in range(blocks):
        cfg = ValidationConfig(seed=seed + 60 * j)
        target: dict[int, dict[str, FloatArray]] = {}  # VT4's metrics per advance
        for gain in sorted({g for g, _ in points}, reverse=True):
            law = AnticipatingLaw(vt4, {"Ls": 0, "Lr": 0, "cs": gain}, steps)
            game, x, v, vt_x, vt_v, nb_mean = _play(law, cfg, None, "shadow")
            tgt = game.target
            others = np.delete(vt_x, tgt, axis=1)
            S = x.shape[1]
            for d in sorted({d for g, d in points if g == gain}):
                w = S - d
                if d not in target:  # the shadow world does not depend on the CP
                    target[d] = _table(
                        M.trial_metrics(
                            vt_x[:, tgt, :w],
                            vt_v[:, tgt, :w],
                            nb_mean[:, :w],
                            others[..., :w],
                            np.roll(vt_v[:, tgt, :w], -1, axis=0),
                        )
                    )
                cp = _table(
                    M.trial_metrics(
                        x[:, d:], v[:, d:], nb_mean[:, :w], others[..., :w], vt_v[:, tgt, :w]
                    )
                )
                ok = (cp["degenerate"] == 0) & (target[d]["degenerate"] == 0)
                cell = pooled.setdefault((gain, d), {"cp": {}, "target": {}})
                for who, table in (("cp", cp), ("target", target[d])):
                    for name in PAPER_METRICS:
                        cell[who].setdefault(name, []).append(table[name][ok])
                _progress(f"oracle: block {j + 1} of {blocks}, gain {gain:g}, advance {d}", start)
    rows = []
    for gain, d in points:
        cell = pooled[(gain, d)]
        row: dict[str, Any] = {"figure": "oracle", "player": f"gain {gain:g}, advance {d}"}
        row.update(seeds=seed, blocks=blocks)
        for short, name in zip(SHORT, PAPER_METRICS, strict=True):
            eq = equivalence_test(
                np.concatenate(cell["cp"][name]), np.concatenate(cell["target"][name]), MARGIN
            )
            row[short] = round(eq.diff_sd, 3)
            row[f"{short}_lo"], row[f"{short}_hi"] = (round(c, 3) for c in eq.ci90_sd)
        rows.append(row)
    return rows


def gate_rate(
    seed: int = GATE_SEED, blocks: int = 4, with_cp: bool = True, start: float | None = None
) -> list[dict[str, Any]]:
    """VT4's own law as the CP in closed loop (and, ``with_cp``, the shipped closed-loop
    CP) on the same ``blocks`` blocks of the paper's protocol: the gate's pass rate and
    the five pooled differences (VT4 sd) with their 90 % CIs."""
    start = time.perf_counter() if start is None else start
    vt4 = presets.group("validation")[-1].params
    players: dict[str, Any] = {"VT4's own law": VirtualTrainerPlayer(vt4)}
    if with_cp:
        players["shipped closed-loop CP"] = load_policy(pretrained_policy_path("closed_loop"))
    rows = []
    for label, player in players.items():
        cfg = AssessConfig(blocks=blocks, seed=seed, modes=("closed_loop",))
        ma = assess(player, cfg).modes["closed_loop"]
        row: dict[str, Any] = {"figure": "gate", "player": label, "seeds": seed}
        row.update(blocks=blocks, gate=round(ma.gate_pass_fraction, 3))
        row["passed"] = "".join("1" if b.passed else "0" for b in ma.blocks)
        for short, name in zip(SHORT, PAPER_METRICS, strict=True):
            eq = ma.equivalence[name]
            row[short] = round(eq.diff_sd, 3)
            row[f"{short}_lo"], row[f"{short}_hi"] = (round(c, 3) for c in eq.ci90_sd)
        rows.append(row)
        _progress(f"gate: {label}, {ma.gate_pass_fraction:.0%} of {blocks} blocks", start)
    return rows


# -- figures -----------------------------------------------------------------------------


def plot_overview(ov: Overview, path: Path) -> Path:
    """Positions over the trial: the CP (bold) in VT4's seat, and VT4 itself (bold) in
    the same trial; the other players thin."""
    fig = Figure(figsize=(10, 5.6), layout="constrained")
    axes = fig.subplots(2, 1, sharex=True, sharey=True)
    tgt_name = ov.names[ov.target]
    panels = (
        (ov.closed_loop, f"closed-loop CP in {tgt_name}'s seat", plots.CP_COLOUR),
        (ov.own, f"{tgt_name} (the CP's target) in its seat", plots.TARGET_COLOUR),
    )
    nb = ", ".join(ov.names[j] for j in ov.neighbours)
    others = plots.player_colours(list(ov.names), ov.target)  # the package's role colours
    for ax, (world, who, colour) in zip(axes, panels, strict=True):
        for k, name in enumerate(ov.names):
            if k != ov.target:
                label = f"{name} (neighbour)" if k in ov.neighbours else name
                ax.plot(ov.t, world[k], lw=0.8, color=others[k], alpha=0.7, label=label)
        ax.plot(ov.t, world[ov.target], lw=2.0, color=colour, label=who)
        ax.set_ylabel("position")
        ax.set_ylim(-0.55, 0.55)
        ax.legend(loc="upper right", fontsize=7, ncols=4)
    axes[0].set_title(
        f"One 60 s trial of the paper's group of four ({tgt_name}'s neighbours: {nb})",
        fontsize=10,
    )
    axes[1].set_xlabel("time (s)")
    return _save(fig, path)


def plot_forest(rows: Sequence[dict[str, Any]], path: Path, title: str) -> Path:
    """CP - target differences (target sd) with their 90 % CIs, one panel per metric, the
    +-0.2 equivalence margin shaded; the gate's pass rate in the labels."""
    fig = Figure(figsize=(12, 0.42 * len(rows) + 1.6), layout="constrained")
    axes = fig.subplots(1, 5, sharey=True)
    y = np.arange(len(rows))[::-1]
    colours = {"q-learning": "C3", "imitation": "C0", "yardstick": "C2"}
    for ax, short, name in zip(axes, SHORT, TITLES, strict=True):
        ax.axvspan(-MARGIN, MARGIN, color="0.9")
        ax.axvline(0.0, color="0.5", lw=0.8)
        for yi, row in zip(y, rows, strict=True):
            c = colours.get(
                str(row.get("method", "")), "C0" if row.get("mode") != "shadow" else "C1"
            )
            mid, lo, hi = value(row, short), value(row, f"{short}_lo"), value(row, f"{short}_hi")
            if np.isfinite(lo) and np.isfinite(hi):
                ax.plot([lo, hi], [yi, yi], color=c, lw=2)
            ax.plot([mid], [yi], "o", color=c, ms=4)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("CP - target (target sd)", fontsize=7)
        ax.set_xscale("symlog", linthresh=0.5, linscale=2.0)
        ax.set_xlim(-3.0, 3.0)
        ax.set_xticks(FOREST_TICKS, [f"{t:g}" for t in FOREST_TICKS], fontsize=6)
    labels = [
        f"{r['player'] if 'player' in r else r['cp']} ({r['mode'].replace('_', ' ')}, "
        f"gate {value(r, 'gate'):.0%})"
        for r in rows
    ]
    axes[0].set_yticks(y, labels, fontsize=7)
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def plot_tradeoff(
    recorded: Sequence[dict[str, Any]], recomputed: Sequence[dict[str, Any]], path: Path
) -> Path:
    """Group-sync excess against RMS excess (VT4 sd) in shadow mode: every causal law and
    CP the lab recorded, the lab's and this run's oracle (the detached copy advanced in
    time), and the line fitted through the causal laws."""
    fig = Figure(figsize=(7, 5), layout="constrained")
    ax = fig.subplots()
    box = [-MARGIN, MARGIN]
    ax.fill_between(box, -MARGIN, MARGIN, color="0.92", label="both within the ±0.2 margin")
    styles = {
        "law": ("o", "C0", "causal anticipating laws (recorded)"),
        "oracle": ("s", "C3", "oracle: detached copy advanced in time (recorded)"),
        "cp": ("*", "C1", "trained shadow CPs (recorded)"),
    }
    for kind, (marker, colour, label) in styles.items():
        pts = [r for r in recorded if r["kind"] == kind]
        ax.plot(
            [value(r, "rms") for r in pts],
            [value(r, "sync") for r in pts],
            marker,
            color=colour,
            ms=9 if kind == "cp" else 5,
            ls="none",
            label=label,
        )
    if recomputed:
        ax.plot(
            [value(r, "rms") for r in recomputed],
            [value(r, "sync") for r in recomputed],
            "x",
            color="C3",
            ms=7,
            ls="none",
            label="oracle, recomputed by this script",
        )
    x = np.linspace(-1.0, 2.0, 50)
    a, b = TRADEOFF_LINE
    ax.plot(x, a + b * x, color="0.3", lw=1, ls="--", label=f"sync = {a} {b:+} x RMS (lab fit)")
    ax.plot([0], [0], "P", color="black", ms=10, label="VT4 (the target)")
    ax.set_xlim(-1.0, 2.0)
    ax.set_ylim(-0.1, 0.25)
    ax.set_xlabel("RMS excess over VT4 (VT4 sd)")
    ax.set_ylabel("group-sync excess over VT4 (VT4 sd)")
    ax.set_title(
        "Shadow mode: matching VT4's RMS costs about +0.1 sd of synchronisation", fontsize=9
    )
    ax.legend(fontsize=7, loc="upper right", framealpha=0.9)
    return _save(fig, path)


def plot_gate(
    recorded: Sequence[dict[str, Any]], recomputed: Sequence[dict[str, Any]], path: Path
) -> Path:
    """The share of blocks passing the paper's gate, for players that are (or are not)
    equivalent to their target; this run's recomputed rates hatched."""
    rows = [dict(r, source="recorded") for r in recorded]
    rows += [dict(r, source="recomputed", mode="closed_loop", equivalent="") for r in recomputed]
    fig = Figure(figsize=(10, 0.3 * len(rows) + 1.4), layout="constrained")
    ax = fig.subplots()
    y = np.arange(len(rows))[::-1]
    for yi, r in zip(y, rows, strict=True):
        colour = "C0" if r["mode"] == "closed_loop" else "C1"
        hatch = "//" if r["source"] == "recomputed" else None
        ax.barh(yi, value(r, "gate"), color=colour, hatch=hatch, edgecolor="black", lw=0.5)
    ax.set_yticks(
        y,
        [
            f"{r['player']} ({r['mode'].replace('_', ' ')}, seeds {r['seeds']}, "
            f"{r['blocks']} blocks{', recomputed' if r['source'] == 'recomputed' else ''})"
            for r in rows
        ],
        fontsize=7,
    )
    ax.set_xlim(0, 1)
    ax.axvline(0.6, color="0.4", ls="--", lw=1)
    ax.set_xlabel("share of blocks passing the paper's gate")
    fig.suptitle(
        "The gate is noisy: the target's own law passes it in 60-70 % of blocks", fontsize=9
    )
    return _save(fig, path)


def plot_people(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """Per recorded person: the largest |90 % CI bound| of the five differences in each
    mode (log scale, the 0.2 margin dashed) and the gate's pass rate."""
    fig = Figure(figsize=(11, 5.5), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True)
    x = np.arange(len(rows))
    for offset, mode, colour in ((-0.18, "closed_loop", "C0"), (0.18, "shadow", "C1")):
        bound = [value(r, f"{mode}_bound") for r in rows]
        gate = [value(r, f"{mode}_gate") for r in rows]
        label = mode.replace("_", " ")
        top.bar(x + offset, bound, width=0.36, color=colour, label=label)
        bottom.bar(x + offset, gate, width=0.36, color=colour, label=label)
    top.axhline(MARGIN, color="black", ls="--", lw=1, label="margin 0.2 sd")
    top.set_yscale("log")
    top.set_ylabel("largest |CI bound| (VT sd)")
    top.legend(fontsize=7)
    bottom.axhline(0.6, color="black", ls="--", lw=1)
    bottom.set_ylabel("gate pass rate")
    bottom.set_ylim(0, 1)
    names = [
        f"{r['recording']}{' †' if r['development'] == 'yes' else ''}\n{r['mover']}" for r in rows
    ]
    bottom.set_xticks(x, names, rotation=60, fontsize=7)
    top.set_title(
        "18 recorded people: a CP per person against the person's VT (reporting seeds 1,000,000+)",
        fontsize=9,
    )
    return _save(fig, path)


def plot_sync_by_size(rows: Sequence[dict[str, Any]], path: Path) -> Path:
    """The raw group-synchronisation index of built-in VT groups, its size-matched chance
    level (surrogates) and the excess, by group size (mean +- sd over trials)."""
    fig = Figure(figsize=(6, 4), layout="constrained")
    ax = fig.subplots()
    n = [value(r, "players") for r in rows]
    for key, label in (
        ("vt_sync", "VT group"),
        ("surrogate", "surrogates (chance)"),
        ("excess", "excess"),
    ):
        ax.errorbar(
            n,
            [value(r, key) for r in rows],
            [value(r, f"{key}_sd") for r in rows],
            marker="o",
            capsize=3,
            label=label,
        )
    ax.set_xscale("log")
    ax.set_xticks(n, [f"{int(k)}" for k in n])
    ax.set_xlabel("players")
    ax.set_ylabel("group synchronisation (Eq. 5)")
    ax.legend(fontsize=8)
    return _save(fig, path)


def replot(
    data: Path,
    out: Path,
    oracle: Sequence[dict[str, Any]] = (),
    gate: Sequence[dict[str, Any]] = (),
) -> list[Path]:
    """Every figure from the lab's CSV files in ``data`` (plus any recomputed rows)."""
    verdicts = read_rows(data / "verdicts.csv")
    return [
        plot_forest(
            verdicts,
            out / "verdicts.png",
            "Q-learning (red) against imitation (blue) and VT4's own law (green): CP - VT4",
        ),
        plot_forest(
            read_rows(data / "group_size.csv"),
            out / "group_size.png",
            "Larger groups: CP - VT4 (closed loop blue, shadow orange)",
        ),
        plot_tradeoff(read_rows(data / "tradeoff.csv"), oracle, out / "oracle.png"),
        plot_gate(read_rows(data / "gate.csv"), gate, out / "gate.png"),
        plot_people(read_rows(data / "people.csv"), out / "people.png"),
        plot_sync_by_size(read_rows(data / "sync_by_size.csv"), out / "sync_by_size.png"),
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "figures")
    ap.add_argument("--data", type=Path, default=DATA, help="the lab's CSV files")
    ap.add_argument("--oracle-blocks", type=int, default=1, help="blocks of 60 trials")
    ap.add_argument("--gate-blocks", type=int, default=4, help="blocks of 60 trials per player")
    args = ap.parse_args()
    start = time.perf_counter()
    ov = overview_trial()
    written = [plot_overview(ov, args.out / "overview.png")]
    _progress("overview trial", start)
    oracle = oracle_sweep(blocks=args.oracle_blocks, start=start)
    gate = gate_rate(blocks=args.gate_blocks, start=start)
    written += replot(args.data, args.out, oracle, gate)
    columns = ["figure", "player", "seeds", "blocks", "gate", "passed", *SHORT]
    columns += [f"{s}_{e}" for s in SHORT for e in ("lo", "hi")]
    table = [{c: r.get(c, "") for c in columns} for r in [*oracle, *gate]]
    atomic_write_text(args.out / "recomputed.csv", csv_text(table, columns))
    for p in written:
        print(p)
    _progress(f"done: {len(written)} figures and {args.out / 'recomputed.csv'}", start)


if __name__ == "__main__":
    main()
