"""Sweeps: many cyber players (seeds x targets x overrides), trained and assessed on Ray.

:func:`load_spec` reads a sweep specification (:mod:`cyberplayer.app.sweep.spec`),
:func:`run_sweep` runs its cells as Ray tasks on this machine or a cluster
(:mod:`cyberplayer.app.sweep.run`), each cell being what ``train`` (or ``emulate``) and
``assess`` write (:mod:`cyberplayer.app.sweep.cell`), and writes ``results.csv``,
``results.png`` and ``report.md`` (:mod:`cyberplayer.app.sweep.results`).
"""

from cyberplayer.app.sweep.run import SweepResult, run_sweep
from cyberplayer.app.sweep.spec import Cell, Spec, Target, load_spec

__all__ = ["Cell", "Spec", "SweepResult", "Target", "load_spec", "run_sweep"]
