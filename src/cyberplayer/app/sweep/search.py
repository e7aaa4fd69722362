"""A sweep's ``[search]`` on Ray Tune: the same cells, run as Tune trials with a scheduler.

The points of the search are drawn when the spec is read (:mod:`cyberplayer.app.sweep.spec`,
``algorithm = "random"`` from ``search.seed``), so a search's cells, their ids and their
folders are fixed by the spec, as a grid's are, and ``--resume`` knows which are left.
Tune runs one trial per cell still to do (:func:`run_search`); a trial is exactly
:func:`~cyberplayer.app.sweep.cell.run_cell_task`, which reports each training trial's
``search.report`` figure (a ``training.csv`` column) to the scheduler. ``asha`` (Ray Tune's
asynchronous successive halving) stops the cells whose figure is among the worst at a rung
(``grace_trials`` x ``reduction_factor``\\ :sup:`k` training trials); a stopped cell is
recorded in its ``cell.json`` with status ``stopped``, the training trial it reached and
its figure there, and ``--resume`` does not run it again.

Tune's files (its experiment state, one folder per trial named by the cell id) go to
``--out/tune/runN`` (one per run of the sweep); its working files stay in the Ray session's
temporary folder (:func:`cyberplayer.core.cluster.ray_session`).

Which cells the scheduler stops depends on the order in which their reports arrive, so on
more than one worker it can differ from run to run; a cell that runs to its end gives the
same numbers whatever stopped the others.
"""

from __future__ import annotations

import math
import socket
from pathlib import Path
from typing import Any

from cyberplayer.app.sweep.cell import (
    MARKER,
    STOPPED,
    CellStopped,
    cell_dir,
    read_record,
    run_cell_task,
    write_record,
)
from cyberplayer.app.sweep.spec import Cell, Search

#: The key of the training trials done in the reports a cell makes (the scheduler's time).
TIME_KEY = "training_trial"


def _trial(
    config: dict[str, Any],
    cells: dict[str, Cell],
    out: str,
    report: str | None,
    scheduler: str,
) -> None:
    """One Tune trial: the cell ``config["cell"]``, each training trial reported."""
    from ray import tune

    last = {report: math.nan} if report else {}

    def on_trial(lg: Any) -> None:
        assert report is not None
        last[report] = float(getattr(lg, report))
        try:
            tune.report({**last, TIME_KEY: int(lg.trial) + 1})
        except SystemExit:  # how Tune's session ends a trial its scheduler stopped
            raise CellStopped(
                f"stopped by the {scheduler} scheduler after training trial "
                f"{lg.trial + 1} ({report} {last[report]:.4g})",
                int(lg.trial) + 1,
                last[report],
            ) from None

    record = run_cell_task(cells[config["cell"]], out, on_trial if report else None)
    if record["status"] != STOPPED:
        # Tune wants the scheduler's figure in every report; without TIME_KEY ASHA skips it.
        tune.report({**last, "cell_status": str(record["status"])})


def _max_trials(cells: list[Cell]) -> int:
    """The largest training cap of the built-in-target cells (the scheduler's horizon)."""
    caps = [c.train_config().learner.max_trials for c in cells if c.target.file is None]
    return max(caps, default=1)


def _scheduler(search: Search, cells: list[Cell]) -> Any:
    from ray.tune.schedulers import ASHAScheduler, FIFOScheduler

    if search.scheduler == "none":
        return FIFOScheduler()
    return ASHAScheduler(
        time_attr=TIME_KEY,
        metric=search.report,
        mode=search.report_mode,
        max_t=max(_max_trials(cells), search.grace_trials + 1),
        grace_period=search.grace_trials,
        reduction_factor=search.reduction_factor,
        stop_last_trials=False,  # a cell's last training trial goes on to its assessment
    )


def _run_name(out: Path) -> str:
    """``runN``: the first name not used under ``out/tune`` (one per run of the sweep)."""
    n = 1
    while (out / "tune" / f"run{n}").exists():
        n += 1
    return f"run{n}"


def run_search(todo: list[Cell], out: Path, limit: int | None, search: Search) -> str:
    """Run ``todo`` as Ray Tune trials under ``search``'s scheduler, at most ``limit`` at
    once; every cell ends with its ``cell.json`` (``done``, ``failed`` or ``stopped``).
    Needs a Ray connection; returns the Tune run's folder, relative to ``out``."""
    from ray import tune

    cells = {c.id: c for c in todo}
    report = search.report if search.scheduler != "none" else None
    name = _run_name(out)
    tuner = tune.Tuner(
        tune.with_parameters(
            _trial, cells=cells, out=str(out), report=report, scheduler=search.scheduler
        ),
        param_space={"cell": tune.grid_search(sorted(cells))},
        tune_config=tune.TuneConfig(
            scheduler=_scheduler(search, todo),
            max_concurrent_trials=limit,
            trial_dirname_creator=lambda t: str(t.config["cell"]),
        ),
        run_config=tune.RunConfig(
            storage_path=str((out / "tune").resolve()),
            name=name,
            verbose=0,
        ),
    )
    grid = tuner.fit()
    for result in (grid[i] for i in range(len(grid))):
        cell = cells[(result.config or {})["cell"]]
        folder = cell_dir(out, cell)
        if read_record(folder) is not None:
            continue
        metrics = result.metrics or {}
        record: dict[str, Any] = {"cell": cell.id, "host": socket.gethostname()}
        record["wall_s"] = round(float(metrics.get("time_total_s", 0.0)), 3)
        if result.error is not None:
            text = (str(result.error).strip().splitlines() or [type(result.error).__name__])[0]
            record.update(status="failed", failure="error", error=f"its Tune trial failed: {text}")
        else:  # ended without its record (its worker died as it was being stopped)
            record.update(
                status=STOPPED,
                failure="",
                error=f"stopped by the {search.scheduler} scheduler after training trial "
                f"{metrics.get(TIME_KEY)}",
                stopped_at_trial=metrics.get(TIME_KEY),
                stopped_figure=metrics.get(search.report),
            )
        write_record(folder, record)
        (folder / MARKER).unlink(missing_ok=True)
    return f"tune/{name}"
