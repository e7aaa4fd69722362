"""Incremental recording of live games in the ``cyberplayer simulate`` file format.

``trajectories.csv`` (columns trial, t, agent, name, x, v, sigma_v, one row per
sample and player, as :func:`cyberplayer.files.write_trajectories`) is appended sample by
sample and flushed to the operating system at least every :data:`FLUSH_EVERY_S` seconds, so
a crash of the server loses at most that much. ``meta.json`` is written when the room
opens and rewritten after every trial; ``summary.json`` after every trial.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from ..constants import DT
from ..errors import CyberplayerError
from ..files import TRAJECTORY_COLUMNS, write_json

#: Longest time, in seconds of game, between two flushes of ``trajectories.csv``.
FLUSH_EVERY_S = 0.5


def check_record_dir(path: Path) -> None:
    """Raise :class:`CyberplayerError` unless ``path`` is a new or empty folder."""
    if path.exists() and not path.is_dir():
        raise CyberplayerError(f"--record {str(path)!r} exists and is not a folder")
    if path.is_dir() and any(path.iterdir()):
        raise CyberplayerError(f"--record folder {str(path)!r} is not empty")


def _num(value: float) -> str:
    return f"{value:.7g}" if math.isfinite(value) else ""


class Recorder:
    """Append-only writer of one room's recording folder."""

    def __init__(self, directory: str | os.PathLike[str]) -> None:
        self.dir = Path(directory)
        check_record_dir(self.dir)
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CyberplayerError(f"cannot create {str(self.dir)!r}: {exc.strerror}") from None
        self.csv_path = self.dir / "trajectories.csv"
        self._fh: TextIO | None = self.csv_path.open("w", encoding="utf-8", newline="\n")
        self._fh.write(",".join(TRAJECTORY_COLUMNS) + "\n")
        self._fh.flush()
        self._pending: list[str] = []
        self._every = max(1, round(FLUSH_EVERY_S / DT))
        self.rows = 0

    def sample(
        self,
        trial: int,
        k: int,
        names: list[str],
        x: np.ndarray,
        v: np.ndarray,
        sigma_v: np.ndarray,
    ) -> None:
        """Append sample ``k`` (time ``k * DT``) of every player."""
        t = "%.2f" % (k * DT)
        for i, name in enumerate(names):
            self._pending.append(
                f"{trial},{t},{i},{name},{_num(x[i])},{_num(v[i])},{_num(sigma_v[i])}\n"
            )
        self.rows += len(names)
        if len(self._pending) >= self._every * len(names):
            self.flush()

    def flush(self) -> None:
        """Hand the pending rows to the operating system."""
        if self._fh is None:
            return
        if self._pending:
            self._fh.write("".join(self._pending))
            self._pending.clear()
        self._fh.flush()

    def sync(self) -> None:
        """Flush and ``fsync`` (end of a trial)."""
        self.flush()
        if self._fh is not None:
            os.fsync(self._fh.fileno())

    def write_meta(self, meta: dict[str, Any]) -> None:
        write_json(self.dir / "meta.json", meta)

    def write_summary(self, summary: dict[str, Any]) -> None:
        write_json(self.dir / "summary.json", summary)

    def close(self) -> None:
        if self._fh is not None:
            self.sync()
            self._fh.close()
            self._fh = None
