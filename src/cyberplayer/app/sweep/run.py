"""Running a sweep: every cell a Ray task, on a private Ray or a cluster (``cyberplayer sweep``).

The driver checks the spec, the output folder and the address before anything starts,
starts (or joins) Ray, submits one task of one CPU per cell (:func:`run_cell_task`,
retried by Ray when its worker dies), shows progress and finally writes the results
from the cells' files (:mod:`cyberplayer.app.sweep.results`). Cells take their randomness
from their own seeds and results are sorted by cell id, so ``results.csv`` is the same
whatever the number of workers, the nodes or the order the cells ran in (but for
``wall_s``).
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from cyberplayer.app.sweep.cell import (
    MARKER,
    RECORD,
    STOPPED,
    cell_dir,
    finished,
    one_line,
    run_cell_task,
    write_record,
)
from cyberplayer.app.sweep.results import (
    best_cell,
    cell_row,
    check_metric,
    columns,
    plot_results,
    report_markdown,
    results_csv,
)
from cyberplayer.app.sweep.spec import Cell, Spec, load_spec, read_table
from cyberplayer.core.errors import CyberplayerError


@dataclass
class SweepResult:
    """What :func:`run_sweep` did: every cell's ``results.csv`` row, and where it ran."""

    out: Path
    rows: list[dict[str, Any]]
    where: str
    wall_s: float
    ran: int
    #: Seconds to start (or join) Ray, to run the cells, to shut Ray down.
    timings: dict[str, float]

    @property
    def failed(self) -> list[dict[str, Any]]:
        """Rows of the cells that did not finish (but those a search's scheduler stopped)."""
        return [r for r in self.rows if r["status"] not in ("done", STOPPED)]

    @property
    def stopped(self) -> list[dict[str, Any]]:
        """Rows of the cells a search's early-stopping scheduler stopped."""
        return [r for r in self.rows if r["status"] == STOPPED]


def _check_resume(spec: Spec, out: Path) -> None:
    """Refuse a sweep folder ``--resume`` cannot continue, before anything starts."""
    from cyberplayer.io.files import require_writable

    if out.exists() and not out.is_dir():
        raise CyberplayerError(f"output path {str(out)!r} exists and is not a folder")
    if not (out / "spec.toml").is_file():
        raise CyberplayerError(f"nothing to resume: {str(out)!r} holds no sweep (no spec.toml)")
    if read_table(out / "spec.toml")[0] != spec.table:
        raise CyberplayerError(
            f"{spec.path} differs from {out / 'spec.toml'}, the spec "
            "this sweep started with; resume with that one"
        )
    require_writable(out)


def _inputs(spec: Spec) -> list[str | Path | None]:
    """The files a sweep reads: its spec and its recording targets."""
    return [spec.path, *(c.target.file for c in spec.cells)]


def _where(info: Any) -> str:
    if info is None:
        return "nothing (every cell had finished)"
    if info.address is None:
        return f"a local Ray with {info.cpus:g} CPUs"
    return f"the Ray cluster at {info.address} ({info.cpus:g} CPUs on {info.nodes} nodes)"


def _run_cells(
    todo: list[Cell], out: Path, limit: int | None, total: int, progress: bool | None
) -> None:
    """Run ``todo`` as Ray tasks, at most ``limit`` at once; progress on stderr."""
    import ray

    from cyberplayer.core.cluster import MAX_RETRIES
    from cyberplayer.core.progress import bar as progress_bar

    task = ray.remote(num_cpus=1, max_retries=MAX_RETRIES)(run_cell_task)
    queue, pending = list(todo), dict[Any, Cell]()
    bar = progress_bar(total, "sweep", "cell", progress, initial=total - len(todo))
    lines = bool(bar.disable) and progress is not False
    start, ran, failed = time.perf_counter(), 0, 0
    try:
        while queue or pending:
            while queue and (limit is None or len(pending) < limit):
                cell = queue.pop(0)
                pending[task.remote(cell, str(out))] = cell
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            for ref in ready:
                cell = pending.pop(ref)
                try:
                    record = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    record = {
                        "cell": cell.id,
                        "status": "failed",
                        "failure": "error",
                        "wall_s": 0.0,
                        "error": f"its Ray task failed (retried up to "
                        f"{MAX_RETRIES} times if its worker died): "
                        f"{type(exc).__name__}: {one_line(exc)}",
                    }
                    write_record(cell_dir(out, cell), record)
                else:
                    if not (cell_dir(out, cell) / RECORD).is_file():  # the worker could not
                        write_record(cell_dir(out, cell), record)
                ran += 1
                failed += record["status"] != "done"
                bar.update(1)
                if record["status"] != "done" and progress is not False:
                    bar.write(f"cell {cell.id} failed: {record['error']}", file=sys.stderr)
                elif lines:
                    left = (time.perf_counter() - start) / ran * (len(todo) - ran)
                    bar.write(
                        f"cell {cell.id} done in {record['wall_s']:.1f} s "
                        f"({total - len(todo) + ran}/{total} done, {failed} failed, "
                        f"about {left:.0f} s left)",
                        file=sys.stderr,
                    )
            running = sum((cell_dir(out, c) / MARKER).is_file() for c in pending.values())
            bar.set_postfix(running=running, failed=failed, refresh=False)
    except BaseException:
        for ref in pending:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # already finished, or the cluster is gone
                continue
        raise
    finally:
        bar.close()


def _write_results(
    spec: Spec,
    out: Path,
    info: Any,
    wall_s: float,
    ran: int,
    argv: list[str],
    timings: dict[str, float],
) -> list[dict[str, Any]]:
    """``results.csv``, ``results.png``, ``report.md`` and ``meta.json`` of the sweep."""
    import json

    from cyberplayer.io.files import atomic_write_text, provenance, write_json

    rows = [cell_row(c, out) for c in spec.cells]
    atomic_write_text(out / "results.csv", results_csv(rows, columns(spec)))
    plot_results(spec, rows, out / "results.png")
    atomic_write_text(out / "report.md", report_markdown(spec, rows, _where(info), wall_s))
    try:
        runs = list(json.loads((out / "meta.json").read_text(encoding="utf-8"))["runs"])
    except (OSError, ValueError, KeyError, TypeError):
        runs = []
    runs.append(
        {
            "argv": argv,
            "cells_run": ran,
            "wall_time_s": round(wall_s, 3),
            **{k: round(v, 3) for k, v in timings.items()},
            "ray": None if info is None else info.as_dict(),
        }
    )
    write_json(
        out / "meta.json",
        {
            "command": "sweep",
            "argv": argv,
            "spec": "spec.toml",
            "cells": [c.id for c in spec.cells],
            "grid": {
                "seeds": sorted({c.seed for c in spec.cells}),
                "targets": spec.targets,
                "overrides": list(dict.fromkeys(c.override for c in spec.cells)),
                "axes": list(spec.axes),
            },
            "assess": asdict(spec.assess),
            **_search_meta(spec, rows),
            "done": sum(r["status"] == "done" for r in rows),
            "stopped": sum(r["status"] == STOPPED for r in rows),
            "failed": sum(r["status"] not in ("done", STOPPED) for r in rows),
            "runs": runs,
            "files": {
                "results": "results.csv",
                "plot": "results.png",
                "report": "report.md",
                "cells": "cells/",
            },
            "provenance": provenance(),
        },
    )
    return rows


def _search_meta(spec: Spec, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """``meta.json``'s ``search``: the checked ``[search]`` and its best done cell."""
    if spec.search is None:
        return {}
    best = best_cell(spec, rows)
    return {
        "search": {
            **asdict(spec.search),
            "best": None if best is None else {"cell": best["cell"], "set": best["set"]},
            "best_value": None if best is None else best[spec.search.metric],
            "tune": "tune/",
        }
    }


def run_sweep(
    spec: str | Path | Spec,
    out: str | Path,
    *,
    address: str | None = None,
    workers: int | None = None,
    resume: bool = False,
    force: bool = False,
    progress: bool | None = None,
    argv: list[str] | None = None,
) -> SweepResult:
    """Run every cell of a sweep spec and write the sweep folder ``out``.

    Parameters
    ----------
    spec : path or Spec
        The spec file (:func:`cyberplayer.app.sweep.load_spec`).
    out : path
        The sweep folder: ``cells/<id>/``, ``results.csv``, ``results.png``,
        ``report.md``, ``spec.toml``, ``meta.json``. On a cluster it must be on a
        filesystem every node sees.
    address : str, optional
        A running Ray cluster to join (``"auto"``, ``"HOST:PORT"``, ``"ray://HOST:PORT"``);
        None starts a private Ray on this machine.
    workers : int, optional
        Cells run at once (a private Ray gets that many CPUs; default: the machine's
        cores, or on a cluster as many as it has CPUs for).
    resume : bool
        Continue the sweep in ``out``: finished cells are kept, the others run again from
        what they left (an interrupted training from its checkpoint).
    force : bool
        Replace an existing ``out``.
    progress : bool or None
        Progress on stderr: True always, False never, None a bar on a terminal and one
        line per finished cell otherwise.

    Raises
    ------
    CyberplayerError
        For a bad spec, output folder or address, before anything starts.
    """
    from cyberplayer.io.files import claimed_output_dir

    spec = spec if isinstance(spec, Spec) else load_spec(spec)
    check_metric(spec)
    out = Path(out)
    if resume:
        _check_resume(spec, out)
        return _sweep_in(spec, out, address, workers, True, progress, argv)
    with claimed_output_dir(out, force=force, inputs=_inputs(spec)) as work:
        res = _sweep_in(spec, work, address, workers, False, progress, argv)
    res.out = out
    return res


def _sweep_in(
    spec: Spec,
    out: Path,
    address: str | None,
    workers: int | None,
    resume: bool,
    progress: bool | None,
    argv: list[str] | None,
) -> SweepResult:
    """Run the cells of ``spec`` still to do into the sweep folder ``out`` (:func:`run_sweep`)."""
    from cyberplayer.core.cluster import ray_session
    from cyberplayer.io.files import atomic_write_text
    from cyberplayer.pipelines.workflows import say

    todo = [c for c in spec.cells if not (resume and finished(cell_dir(out, c)))]
    start = time.perf_counter()
    info = None
    timings = dict.fromkeys(("ray_start_s", "cells_s", "ray_stop_s"), 0.0)
    if todo:
        with ray_session(address, num_cpus=workers) as info:
            timings["ray_start_s"] = time.perf_counter() - start
            if not resume:
                out.mkdir(parents=True, exist_ok=True)
                atomic_write_text(out / "spec.toml", spec.text)
            if progress is not False:
                say(f"sweep: {len(todo)} of {len(spec.cells)} cells to run on {_where(info)}")
            limit = workers if workers is not None else None
            if spec.search is None:
                _run_cells(todo, out.resolve(), limit, len(spec.cells), progress)
            else:
                from cyberplayer.app.sweep.search import run_search

                tune_run = run_search(todo, out.resolve(), limit, spec.search)
                if progress is not False:
                    say(f"sweep: the search's Tune run is in {out / tune_run}")
            timings["cells_s"] = time.perf_counter() - start - timings["ray_start_s"]
        timings["ray_stop_s"] = time.perf_counter() - start - sum(timings.values())
    wall = time.perf_counter() - start
    rows = _write_results(spec, out, info, wall, len(todo), list(argv or []), timings)
    return SweepResult(out, rows, _where(info), wall, len(todo), timings)
