"""Sweeps: many cyber players (seeds x targets x overrides), trained and assessed on Ray.

:func:`load_spec` reads a sweep specification (:mod:`cyberplayer.app.sweep.spec`),
:func:`run_sweep` runs its cells as Ray tasks on this machine or a cluster
(:mod:`cyberplayer.app.sweep.run`), each cell being what ``train`` (or ``emulate``) and
``assess`` write (:mod:`cyberplayer.app.sweep.cell`), and writes ``results.csv``,
``results.png`` and ``report.md`` (:mod:`cyberplayer.app.sweep.results`).

The names below are imported on first use: ``cyberplayer sweep --help`` builds its parser
(:mod:`cyberplayer.app.sweep.cli`) without importing Ray or the training code.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cyberplayer.app.sweep.run import SweepResult, run_sweep
    from cyberplayer.app.sweep.spec import Cell, Spec, Target, load_spec

#: Public name -> the module that defines it.
_LAZY: dict[str, str] = {
    "SweepResult": "cyberplayer.app.sweep.run",
    "run_sweep": "cyberplayer.app.sweep.run",
    "Cell": "cyberplayer.app.sweep.spec",
    "Spec": "cyberplayer.app.sweep.spec",
    "Target": "cyberplayer.app.sweep.spec",
    "load_spec": "cyberplayer.app.sweep.spec",
}

__all__ = ["Cell", "Spec", "SweepResult", "Target", "load_spec", "run_sweep"]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
