"""Sweep on Ray: 4 cells (2 seeds x 2 learning rates, the built-in target) on a private Ray
with 2 workers, against the same cells run one after another in this process (target:
speedup >= 1.8x on the project's 2-core machine), and Ray's overhead per cell.

Each cell trains a CP (default preset, fixed anticipation lead, exactly 80 trials of 15 s)
and assesses it (3 blocks of 60 trials of 60 s in both modes), about 40 s on one core.
Overhead per cell: the worker time the sweep did not spend inside cells, divided by the
number of cells, ``(workers x wall - sum of the cells' wall) / cells``; ``ray_overhead``
counts the whole sweep (Ray's start-up and shut-down included), ``task_overhead`` only
the part with Ray up (the workers' imports, scheduling, the wait for the last cell).
"""

from __future__ import annotations

import csv
import tempfile
import time
from pathlib import Path

SPEC = """\
[grid]
seeds = [0, 1]
targets = ["builtin"]
[grid.overrides.lr1e-4]
[grid.overrides.lr3e-4]
set = {{lr = 3e-4}}

[train.set]
anticipation = "fixed"
min_trials = {trials}
max_trials = {trials}
{extra}
[assess]
blocks = {blocks}
trials = {assess_trials}
duration = {duration}
seed = {seed}
"""


def _rows(out: Path) -> list[dict[str, str]]:
    with (out / "results.csv").open(newline="") as fh:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]


def run(quick: bool = False) -> dict[str, float]:
    from cyberplayer.app.sweep import load_spec, run_sweep
    from cyberplayer.app.sweep.cell import run_cell_task
    from cyberplayer.app.sweep.results import cell_row, columns, results_csv

    workers = 2
    if quick:
        sizes = {
            "trials": 2,
            "extra": "trial_s = 3\nlearning_starts = 64\n",
            "blocks": 2,
            "assess_trials": 4,
            "duration": 10.5,
            "seed": 0,
        }
    else:
        sizes = {
            "trials": 80,
            "extra": "",
            "blocks": 3,
            "assess_trials": 60,
            "duration": 60.0,
            "seed": 5_000_000,
        }
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "sweep.toml"
        path.write_text(SPEC.format(**sizes))
        spec = load_spec(path)
        seq = Path(tmp) / "sequential"
        seq.mkdir()
        t0 = time.perf_counter()
        for cell in spec.cells:
            run_cell_task(cell, str(seq))
        sequential = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = run_sweep(spec, Path(tmp) / "sweep", workers=workers, progress=False)
        wall = time.perf_counter() - t0
        in_cells = sum(float(r["wall_s"]) for r in res.rows)
        (seq / "results.csv").write_text(
            results_csv([cell_row(c, seq) for c in spec.cells], columns(spec))
        )
        rows = _rows(Path(tmp) / "sweep")
        identical = rows == _rows(seq)
        n, cells_s = len(spec.cells), res.timings["cells_s"]
        return {
            "sweep_4_cells_sequential_s": sequential,
            "sweep_4_cells_ray_2_workers_s": wall,
            "sweep_speedup_vs_sequential": sequential / wall,
            "sweep_speedup_cells_only": sequential / cells_s,
            "sweep_ray_start_s": res.timings["ray_start_s"],
            "sweep_ray_stop_s": res.timings["ray_stop_s"],
            "sweep_ray_overhead_per_cell_s": (workers * wall - in_cells) / n,
            "sweep_task_overhead_per_cell_s": (workers * cells_s - in_cells) / n,
            "sweep_mean_cell_s_sequential": sequential / n,
            "sweep_mean_cell_s_in_ray": in_cells / n,
            "sweep_results_identical": int(identical),
            "sweep_cells_failed": sum(r["status"] != "done" for r in rows),
        }
