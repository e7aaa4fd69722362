"""One cell of a sweep: train (or emulate), then assess, in the cell's own folder.

A cell's folder ``cells/<id>/`` holds exactly what the single commands write:
``train/`` (``cyberplayer train``) or ``emulate/`` (``cyberplayer emulate``), and
``assess/`` (``cyberplayer assess --model ...``), each recording the single command
that repeats it (``meta.json``/``summary.json``, ``provenance.invocation``), plus
``cell.json``: the cell's status, its one-line error if it failed, its wall time.

Every stage starts from what is on disk, so a cell run again (a Ray retry after its
worker died, or ``sweep --resume``) skips finished stages and continues an interrupted
training from its checkpoint: the result is the same as an undisturbed run's.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

from cyberplayer.app.sweep.spec import Cell
from cyberplayer.core.errors import CyberplayerError, SolverError

#: The per-cell record and the marker of a cell being run.
RECORD, MARKER = "cell.json", ".running"
#: The status of a cell a search's early-stopping scheduler stopped.
STOPPED = "stopped"


def cell_dir(out: str | Path, cell: Cell) -> Path:
    """The folder of ``cell`` in the sweep folder ``out``."""
    return Path(out) / "cells" / cell.id


def read_record(folder: Path) -> dict[str, Any] | None:
    """A cell's ``cell.json`` (None when the cell never finished)."""
    try:
        return dict(json.loads((folder / RECORD).read_text(encoding="utf-8")))
    except (OSError, ValueError):
        return None


@contextlib.contextmanager
def _invocation(argv: list[str]) -> Iterator[None]:
    """Record ``cyberplayer ARGV`` as the running command, as the command line would."""
    from cyberplayer.app.cli import commands_parser
    from cyberplayer.app.parsing import parse
    from cyberplayer.io.files import record_invocation

    parse(commands_parser(), argv)
    try:
        yield
    finally:
        record_invocation(None)


#: Called with each training trial's ``training.csv`` row (a search's scheduler).
Report = Callable[[Any], None]


class CellStopped(Exception):
    """Raised by a :data:`Report` when a search's scheduler stops the cell: it ends
    ``stopped`` (not failed) after ``trial`` training trials, its figure ``value``."""

    def __init__(self, text: str, trial: int, value: float) -> None:
        super().__init__(text)
        self.trial, self.value = trial, value


def _train(cell: Cell, out: Path, report: Report | None = None) -> Path:
    """The ``train`` stage: ``cyberplayer train`` into ``out``; returns the model."""
    from cyberplayer.pipelines.workflows import train

    if not (out / "meta.json").is_file():
        resume = (out / "checkpoint.npz").is_file()
        argv = [
            "train",
            "--preset",
            cell.preset,
            "--seed",
            str(cell.seed),
            *(a for item in cell.set_items for a in ("--set", item)),
            "--snapshot-every",
            str(cell.snapshot_every),
            "--no-progress",
            *(["--resume"] if resume else []),
            "--out",
            str(out),
        ]
        with _invocation(argv):
            train(
                cell.train_config(),
                out,
                seed=cell.seed,
                resume=resume,
                force=not resume,
                snapshot_every=cell.snapshot_every,
                progress=False,
                argv=argv,
                on_trial=report,
            )
    return out / "model.pt"


def _emulate(cell: Cell, out: Path) -> Path:
    """The ``emulate`` stage: ``cyberplayer emulate FILE`` into ``out``; returns the model."""
    from cyberplayer.pipelines.emulation import emulate

    t = cell.target
    if not (out / "meta.json").is_file():
        resume = (out / "signature.npz").is_file()
        argv = [
            "emulate",
            str(t.file),
            *(["--index", str(t.index)] if t.index is not None else []),
            *(["--agent", t.agent] if t.agent is not None else []),
            "--seed",
            str(cell.seed),
            *(["--quick"] if cell.quick else []),
            *(a for item in cell.set_items for a in ("--set", item)),
            "--select",
            cell.select,
            "--shadow-only",
            "--no-progress",
            *(["--resume"] if resume else []),
            "--out",
            str(out),
        ]
        with _invocation(argv):
            emulate(
                [str(t.file)],
                out,
                index=t.index,
                agent=t.agent,
                seed=cell.seed,
                quick=cell.quick,
                overrides=cell.overrides(),
                select=cell.select,
                resume=resume,
                force=not resume,
                progress=False,
                argv=argv,
                closed_loop=False,  # the cell's assess stage assesses it
            )
    return out / "model.pt"


def _assess(cell: Cell, out: Path, model: Path, signature: Path | None) -> None:
    """The ``assess`` stage: ``cyberplayer assess --model MODEL`` into ``out``."""
    from cyberplayer.game import presets
    from cyberplayer.game.signature import load as load_signature
    from cyberplayer.learn.model_io import load_policy
    from cyberplayer.pipelines.workflows import run_assess

    if (out / "summary.json").is_file():
        return
    c = cell.assess
    policy = load_policy(model)
    members = presets.group(c.group)
    if signature is not None:
        members[-1] = replace(members[-1], signature=load_signature(signature))
    if policy.max_neighbours < len(members) - 1:
        raise CyberplayerError(
            f"{model}: the CP has {policy.max_neighbours} neighbour "
            f"slots, but the target can have {len(members) - 1} "
            "neighbours"
        )
    argv = [
        "assess",
        "--model",
        str(model),
        *(["--signature", f"VT4={signature}"] if signature is not None else []),
        "--blocks",
        str(c.blocks),
        "--trials",
        str(c.trials),
        "--duration",
        f"{c.duration_s!r}",
        "--seed",
        str(c.seed),
        "--modes",
        ",".join(c.modes),
        "--margin",
        f"{c.margin!r}",
        "--epsilon",
        f"{c.epsilon!r}",
        "--random-actions",
        c.random_actions,
        "--workers",
        "1",
        "--no-progress",
        "--out",
        str(out),
    ]
    with _invocation(argv):
        run_assess(
            policy,
            out,
            c,
            members=members if signature is not None else None,
            source=str(model),
            workers=1,
            force=True,
            progress=False,
            argv=argv,
        )


def _remove_partials(folder: Path) -> None:
    """Temporary files and folders of atomic writes a killed worker left behind."""
    for p in sorted(folder.rglob(".*.partial"), reverse=True):
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)


def run_cell(cell: Cell, folder: Path, report: Report | None = None) -> None:
    """Run the stages of ``cell`` in ``folder``, skipping those already finished;
    ``report`` receives each trial of a built-in target's training (a recording's
    emulation reports nothing)."""
    _remove_partials(folder)
    if cell.target.file is None:
        model, signature = _train(cell, folder / "train", report), None
    else:
        model = _emulate(cell, folder / "emulate")
        signature = folder / "emulate" / "signature.npz"
    _assess(cell, folder / "assess", model, signature)


def one_line(exc: BaseException) -> str:
    """An exception as the one line the command line would print."""
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def write_record(folder: Path, record: dict[str, Any]) -> None:
    """Write ``cell.json`` atomically."""
    from cyberplayer.io.files import write_json

    folder.mkdir(parents=True, exist_ok=True)
    write_json(folder / RECORD, record)


def run_cell_task(cell: Cell, out: str, report: Report | None = None) -> dict[str, Any]:
    """A cell as a Ray task: run it and return (and write) its record.

    A cell that fails on its own input (:class:`CyberplayerError`, a solver failure:
    ``failure = "input"``) or on anything else (``"error"``) is recorded as failed with a
    one-line error; only the death of the worker itself (which Ray retries) escapes.
    """
    from cyberplayer.io.files import write_json

    root = Path(out)
    if not root.is_dir():
        return {
            "cell": cell.id,
            "status": "failed",
            "failure": "error",
            "wall_s": 0.0,
            "attempt": 1,
            "host": socket.gethostname(),
            "error": f"the sweep folder {out!r} is not visible on {socket.gethostname()} "
            "(on a cluster, --out must be on a filesystem every node shares)",
        }
    folder = cell_dir(root, cell)
    folder.mkdir(parents=True, exist_ok=True)
    marker = folder / MARKER
    attempt = 1
    with contextlib.suppress(OSError, ValueError):
        attempt += int(json.loads(marker.read_text(encoding="utf-8"))["attempt"])
    write_json(marker, {"pid": os.getpid(), "host": socket.gethostname(), "attempt": attempt})
    start = time.perf_counter()
    record: dict[str, Any] = {"cell": cell.id, "status": "done", "error": ""}
    try:
        run_cell(cell, folder, report)
    except CellStopped as exc:
        record.update(
            status=STOPPED,
            failure="",
            error=one_line(exc),
            stopped_at_trial=exc.trial,
            stopped_figure=exc.value,
        )
    except (CyberplayerError, SolverError) as exc:  # its input: the same on every run
        record.update(status="failed", failure="input", error=one_line(exc))
    except OSError as exc:  # the machine's (a full disk): worth running again
        record.update(status="failed", failure="error", error=one_line(exc))
    except (Exception, SystemExit) as exc:
        record.update(
            status="failed",
            failure="error",
            error=f"{type(exc).__name__}: {one_line(exc)}",
            traceback=traceback.format_exc(),
        )
    record.update(
        wall_s=round(time.perf_counter() - start, 3), attempt=attempt, host=socket.gethostname()
    )
    write_record(folder, record)
    marker.unlink(missing_ok=True)
    return record


def finished(folder: Path) -> bool:
    """Whether ``--resume`` skips the cell: it is done, was stopped early by a search's
    scheduler, or failed on its own input (which would fail again). A cell interrupted,
    or failed for another reason, runs again."""
    rec = read_record(folder)
    return rec is not None and (
        rec.get("status") in ("done", STOPPED) or rec.get("failure") == "input"
    )
