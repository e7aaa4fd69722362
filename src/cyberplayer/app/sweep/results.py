"""What a sweep writes beside its cells: ``results.csv``, ``results.png``, ``report.md``.

Every figure comes from the cells' own files (``cell.json``, the stages' ``meta.json``
and ``assess/summary.json``), so the results are rebuilt the same way whichever run, node
or order produced each cell. ``results.csv`` has one row per cell, sorted by cell id:

``cell, target, target_file, override, preset, set, seed, stage``
    the cell's parameters (``set``: the ``--set`` values, ``;``-separated);
``train.KEY, assess.KEY, emulate.KEY``
    the cell's value of each ``[grid.set]`` or ``[search.space]`` axis, one column each;
``status, error, wall_s``
    ``done`` or ``failed`` with the one-line error; the cell's wall time (s), the only
    column that differs from run to run;
``trials, stop_reason``
    of its training;
``MODE_gate, MODE_equivalent``
    per assessed mode: the share of blocks passing the paper's gate, 1 when all five
    metrics are equivalent;
``MODE_METRIC_diff_sd, MODE_METRIC_ci_lo, MODE_METRIC_ci_hi, MODE_METRIC_equivalent``
    per mode and paper metric: the pooled CP - target difference in target sd units, its
    90% CI and the equivalence verdict at the margin.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cyberplayer.app.sweep.cell import STOPPED, cell_dir, read_record
from cyberplayer.app.sweep.spec import Cell, Spec
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.evaluation.validation import PAPER_METRICS

_SHORT = {
    "phase_error": "phase",
    "rms": "RMS",
    "time_lag": "lag",
    "max_xcov": "K",
    "group_sync": "sync",
}


def columns(spec: Spec) -> list[str]:
    """The columns of ``results.csv`` for ``spec``'s modes."""
    cols = [
        "cell",
        "target",
        "target_file",
        "override",
        "preset",
        "set",
        "seed",
        *spec.axes,
        "stage",
        "status",
        "error",
        "wall_s",
        "trials",
        "stop_reason",
    ]
    for mode in spec.assess.modes:
        cols += [f"{mode}_gate", f"{mode}_equivalent"]
        for m in PAPER_METRICS:
            cols += [f"{mode}_{m}_{k}" for k in ("diff_sd", "ci_lo", "ci_hi", "equivalent")]
    return cols


#: The ``results.csv`` columns that are not numbers.
_TEXT_COLUMNS = (
    "cell",
    "target",
    "target_file",
    "override",
    "preset",
    "set",
    "stage",
    "status",
    "error",
    "stop_reason",
)


def check_metric(spec: Spec) -> None:
    """Refuse a ``[search]`` metric that is not a numeric column of ``spec``'s
    ``results.csv`` (one :class:`CyberplayerError` line)."""
    if spec.search is None:
        return
    numeric = [c for c in columns(spec) if c not in _TEXT_COLUMNS and c not in spec.axes]
    if spec.search.metric not in numeric:
        raise CyberplayerError(
            f"{spec.path}: search.metric {spec.search.metric!r} is not a numeric column "
            f"of results.csv (for the modes {', '.join(spec.assess.modes)}: e.g. "
            f"{', '.join(numeric[2:6])})"
        )


def best_cell(spec: Spec, rows: Sequence[dict[str, Any]]) -> dict[str, Any] | None:
    """The done cell with the best ``[search]`` metric (ties: the first by cell id), or
    None without a search or a done cell with that figure."""
    if spec.search is None:
        return None
    key, sign = spec.search.metric, 1.0 if spec.search.mode == "min" else -1.0
    scored = [
        r
        for r in rows
        if r["status"] == "done"
        and isinstance(r.get(key), int | float)
        and not isinstance(r.get(key), bool)
    ]
    return min(scored, key=lambda r: sign * float(r[key])) if scored else None


def _json(path: Path) -> dict[str, Any]:
    try:
        return dict(json.loads(path.read_text(encoding="utf-8")))
    except (OSError, ValueError):
        return {}


def cell_row(cell: Cell, out: Path) -> dict[str, Any]:
    """The ``results.csv`` row of ``cell`` from its files in the sweep folder ``out``."""
    folder = cell_dir(out, cell)
    rec = read_record(folder) or {"status": "not run", "error": "", "wall_s": None}
    t = cell.target
    row: dict[str, Any] = {
        "cell": cell.id,
        "target": t.name,
        "target_file": t.given if t.file else "",
        "override": cell.override,
        "preset": cell.preset,
        "set": ";".join(cell.set_items),
        "seed": cell.seed,
        **dict(cell.axes),
        "stage": t.stage,
        "status": rec.get("status"),
        "error": rec.get("error", ""),
        "wall_s": rec.get("wall_s"),
    }
    train_dir = folder / "train" if t.file is None else folder / "emulate" / "train"
    meta = _json(train_dir / "meta.json")
    row["trials"], row["stop_reason"] = meta.get("trials"), meta.get("stop_reason")
    summary = _json(folder / "assess" / "summary.json") if rec.get("status") == "done" else {}
    for mode in cell.assess.modes:
        ma = summary.get("modes", {}).get(mode, {})
        row[f"{mode}_gate"] = ma.get("gate_pass_fraction")
        row[f"{mode}_equivalent"] = ma.get("all_equivalent")
        for m in PAPER_METRICS:
            e = ma.get("equivalence", {}).get(m, {})
            ci = e.get("ci90_sd") or [None, None]
            row.update(
                {
                    f"{mode}_{m}_diff_sd": e.get("diff_sd"),
                    f"{mode}_{m}_ci_lo": ci[0],
                    f"{mode}_{m}_ci_hi": ci[1],
                    f"{mode}_{m}_equivalent": e.get("equivalent"),
                }
            )
    return row


def _text(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def results_csv(rows: Sequence[dict[str, Any]], cols: Sequence[str]) -> str:
    """CSV text (RFC 4180 quoting; floats as ``%.6g``, booleans as 1/0, missing empty)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        w.writerow([_text(r.get(c)) for c in cols])
    return buf.getvalue()


def _interval(row: dict[str, Any], mode: str, m: str) -> tuple[float, float, float] | None:
    keys = (f"{mode}_{m}_diff_sd", f"{mode}_{m}_ci_lo", f"{mode}_{m}_ci_hi")
    values = [row.get(k) for k in keys]
    if any(not isinstance(v, int | float) for v in values):
        return None
    return (float(values[0]), float(values[1]), float(values[2]))  # type: ignore[arg-type]


def plot_results(spec: Spec, rows: Sequence[dict[str, Any]], path: Path) -> None:
    """``results.png``: per cell, mode and metric the difference and its CI vs the margin."""
    from cyberplayer.evaluation.plots import plot_sweep

    modes = spec.assess.modes
    intervals = {
        mode: {m: [_interval(r, mode, m) for r in rows] for m in PAPER_METRICS} for mode in modes
    }
    a = spec.assess
    plot_sweep(
        [r["cell"] for r in rows],
        [r["target"] for r in rows],
        intervals,
        a.margin,
        path,
        title=f"{len(rows)} cells, each assessed over {_assessed(spec)} per mode",
    )


def _assessed(spec: Spec) -> str:
    """``B blocks x T trials of D s``, or what varies between the cells."""
    a, varied = spec.assess, spec.varied
    if any(k in varied for k in ("blocks", "trials", "duration")):
        return "blocks x trials x duration set per cell (results.csv)"
    return f"{a.blocks} blocks x {a.trials} trials of {a.duration_s:g} s"


def _fmt_interval(row: dict[str, Any], mode: str, m: str) -> str:
    iv = _interval(row, mode, m)
    if iv is None:
        return ""
    text = f"{iv[0]:+.2f} [{iv[1]:+.2f}, {iv[2]:+.2f}]"
    return f"**{text}**" if row.get(f"{mode}_{m}_equivalent") else text


def _search_lines(spec: Spec, rows: Sequence[dict[str, Any]]) -> list[str]:
    """``report.md``'s paragraph on a ``[search]`` (none without one)."""
    s = spec.search
    if s is None:
        return []
    best = best_cell(spec, rows)
    stopped = sum(r["status"] == STOPPED for r in rows)
    found = (
        f"best by {s.metric} ({s.mode}): `{best['cell']}` ({_text(best[s.metric])})"
        if best is not None
        else f"no done cell has {s.metric}"
    )
    sched = (
        f"the {s.scheduler} scheduler on each training trial's {s.report} ({s.report_mode}; "
        f"grace {s.grace_trials} trials, reduction factor {s.reduction_factor}) stopped "
        f"{stopped}"
        if s.scheduler != "none"
        else "no scheduler"
    )
    return [
        f"Search ({s.algorithm}, {s.samples} points drawn from seed {s.seed}, run by Ray "
        f"Tune, files in `tune/`): {sched}; {found}.",
        "",
    ]


def report_markdown(spec: Spec, rows: Sequence[dict[str, Any]], where: str, wall_s: float) -> str:
    """``report.md``: the grid, then per mode a table of every cell's verdicts."""
    a = spec.assess
    done = sum(r["status"] == "done" for r in rows)
    failed = [r for r in rows if r["status"] != "done"]
    seeds = sorted({r["seed"] for r in rows})
    overrides = list(dict.fromkeys(r["override"] for r in rows))
    lines = [
        "# cyberplayer sweep",
        "",
        f"{len(rows)} cells (`spec.toml`): seeds {', '.join(map(str, seeds))} x targets "
        f"{', '.join(spec.targets)} x overrides {', '.join(overrides)}. Each cell trains a CP "
        "(`train`, or `emulate` for a recording) and assesses it (`assess`): "
        f"{_assessed(spec)} per mode from seed {a.seed}, equivalence margin ±{a.margin:g} sd"
        + (
            f" (set per cell: {', '.join(f'assess.{k}' for k in spec.varied)})"
            if spec.varied
            else ""
        )
        + f". Ran on {where} in {wall_s:.1f} s; {done} done, {len(failed)} failed.",
        "",
        *_search_lines(spec, rows),
        "Per mode: the share of blocks passing the paper's gate, then the mean paired CP - "
        "target difference in target sd units with its 90% CI; **bold** = equivalent.",
        "",
    ]
    for mode in a.modes:
        head = " | ".join(_SHORT[m] for m in PAPER_METRICS)
        lines += [
            f"## {mode}",
            "",
            f"| cell | wall (s) | gate | {head} |",
            "| --- | --- | --- |" + " --- |" * len(PAPER_METRICS),
        ]
        for r in rows:
            if r["status"] != "done":
                lines.append(f"| {r['cell']} | | {r['status']} |" + " |" * len(PAPER_METRICS))
                continue
            gate = r.get(f"{mode}_gate")
            cells = " | ".join(_fmt_interval(r, mode, m) for m in PAPER_METRICS)
            wall = "" if r["wall_s"] is None else f"{r['wall_s']:.1f}"
            lines.append(
                f"| {r['cell']} | {wall} | {'' if gate is None else f'{gate:.0%}'} | {cells} |"
            )
        lines.append("")
    if failed:
        lines += ["## Failed cells", ""]
        lines += [f"- `{r['cell']}`: {r['error'] or r['status']}" for r in failed]
        lines.append("")
    lines += [
        "Files: `results.csv` (one row per cell), `results.png` (every interval against "
        "the margin), `cells/<cell>/` (the folders of `train` or `emulate` and `assess`, "
        "with `cell.json`), `spec.toml`, `meta.json`.",
        "",
    ]
    return "\n".join(lines)
