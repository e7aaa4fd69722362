"""Incremental recording of live games in the ``cyberplayer simulate`` file format.

``trajectories.csv`` (columns trial, t, agent, name, x, v, sigma_v, one row per
sample and player, as :func:`cyberplayer.io.files.write_trajectories`, then the live columns
:data:`LIVE_COLUMNS`) is appended sample by sample and flushed to the operating system at
least every :data:`FLUSH_EVERY_S` seconds, so a crash of the server (even ``SIGKILL``)
loses at most that much. ``meta.json`` is written when the room opens and rewritten after
every trial; ``summary.json`` after every trial (both atomically: always complete).

The live columns: ``controller`` (who moved the seat at that sample: ``human``, ``cp``,
``vt``; a human seat played by its stand-in VT after a disconnect is ``vt``),
``server_time`` (the server's clock at the sample, Unix seconds), ``client_time`` (when
the client sent the position in use, mapped to the server's clock: see
:mod:`cyberplayer.app.live.timing`) and ``latency_s`` (that message's one-way latency; both
empty for seats without a timed client); ``participant`` (the id of who plays a human
seat, empty for a CP or a VT), ``block`` and ``condition`` (a study's trial: its block and
its condition as ``key=value;...``, empty outside a study), so that no join with
``meta.json`` is needed.

A folder may be used again: a server started on a folder holding an earlier recording
continues it in new files of the next session number (``trajectories-1.csv``,
``meta-1.json``, ``summary-1.json``, then ``-2`` ...); nothing is overwritten.

With the Parquet format (``serve --format parquet``) the CSV is the crash-safe journal:
``trajectories.parquet`` (the same table, :func:`cyberplayer.io.files.write_table`) is
rewritten atomically from it after every trial and when the recording closes, and the
journal is removed once that last Parquet file is written. A crash leaves the journal and
the Parquet file of the trials finished before.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from cyberplayer.core.constants import DT
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.io.files import (
    TRAJECTORY_COLUMNS,
    TRAJECTORY_TYPES,
    atomic_write_bytes,
    check_format,
    csv_rows,
    read_table,
    require_writable,
    write_codebook,
    write_json,
    write_parquet,
)

#: Longest time, in seconds of game, between two flushes of ``trajectories.csv``.
FLUSH_EVERY_S = 0.5
#: Columns of a live recording after the ``simulate`` ones (see above).
LIVE_COLUMNS = (
    "controller",
    "server_time",
    "client_time",
    "latency_s",
    "participant",
    "block",
    "condition",
)
#: Types of the live recording's columns (``controller``, ``participant``, ``block`` and
#: ``condition`` inferred: empty without a game, a person or a study).
LIVE_TYPES = {
    **TRAJECTORY_TYPES,
    "server_time": "float64",
    "client_time": "float64",
    "latency_s": "float64",
}
#: ``controller`` of a sample whose participant withdrew and had their data deleted.
DELETED = "deleted"
#: The live columns a deleted sample keeps (the server's clock and the trial's labels).
DELETED_KEEPS = ("server_time", "block", "condition")
_STEMS = ("trajectories.csv", "trajectories.parquet", "meta.json", "summary.json")


def session_name(name: str, session: int) -> str:
    """File ``name`` of recording session ``session`` (0: the name itself).

    >>> session_name("trajectories.csv", 0), session_name("meta.json", 2)
    ('trajectories.csv', 'meta-2.json')
    """
    if session == 0:
        return name
    stem, _, ext = name.partition(".")
    return f"{stem}-{session}.{ext}"


def _is_recording(path: Path) -> bool:
    """Whether ``path`` holds a ``serve`` recording (or folders of them, one per room)."""
    entries = list(path.iterdir())
    if any(p.name.startswith("meta") and p.suffix == ".json" for p in entries):
        return True
    return bool(entries) and all(p.is_dir() and _is_recording(p) for p in entries)


def check_record_dir(path: Path) -> None:
    """Raise :class:`CyberplayerError` unless ``path`` is a new or empty folder, or one of a
    recording to continue (see above), where files can be written."""
    if path.exists() and not path.is_dir():
        raise CyberplayerError(f"--record {str(path)!r} exists and is not a folder")
    if path.is_dir() and any(path.iterdir()) and not _is_recording(path):
        raise CyberplayerError(
            f"--record folder {str(path)!r} is not empty and holds no earlier recording"
        )
    require_writable(path)


def next_session(path: Path) -> int:
    """The first session number none of whose files exist in ``path``."""
    k = 0
    while any((path / session_name(n, k)).exists() for n in _STEMS):
        k += 1
    return k


def _num(value: float) -> str:
    return f"{value:.7g}" if math.isfinite(value) else ""


def _time(value: float) -> str:
    return f"{value:.4f}" if math.isfinite(value) else ""


def _floats(values: Any, n: int) -> list[float]:
    """The first ``n`` values as Python floats (one conversion per sample, not per cell)."""
    if isinstance(values, list) and all(type(a) is float for a in values):
        return values[:n]
    out: list[float] = np.asarray(values, dtype=np.float64)[:n].tolist()
    return out


@functools.lru_cache(maxsize=4096)
def _cell(text: str) -> str:
    """A text cell as :func:`cyberplayer.io.files.csv_rows` writes it inside a row."""
    return csv_rows([["", text]])[1:-1]


class Recorder:
    """Append-only writer of one room's recording folder.

    A failed write (a full disk, ``ENOSPC``; any ``OSError``) stops the recording without
    raising: ``trajectories.csv`` is cut back to its last complete sample (every player's
    row of that instant), so it stays readable; ``error`` tells what happened and later
    samples are not written. ``meta.json`` and ``summary.json`` are still tried (small, they
    may fit in the space the cut freed) and are replaced atomically, so a failed rewrite
    leaves the previous version.

    Parameters
    ----------
    directory : path
        A new or empty folder, or one of an earlier recording (continued in the next
        session's files).
    fmt : {"csv", "parquet"}
        Format of the trajectories (with ``"parquet"`` the CSV is a journal, see above).
    """

    _write_some = staticmethod(os.write)  # the one call that writes the CSV's bytes

    def __init__(self, directory: str | os.PathLike[str], fmt: str = "csv") -> None:
        self.dir = Path(directory)
        self.fmt = check_format(fmt)
        check_record_dir(self.dir)
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CyberplayerError(f"cannot create {str(self.dir)!r}: {exc.strerror}") from None
        self.session = next_session(self.dir)
        self.csv_path = self.dir / session_name("trajectories.csv", self.session)
        self.error: str | None = None
        try:  # O_EXCL: never truncate a file of another session or process
            self._fd: int | None = os.open(
                self.csv_path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666
            )
        except OSError as exc:
            raise CyberplayerError(
                f"cannot record to {str(self.csv_path)!r}: {exc.strerror}"
            ) from None
        self._size = 0  # bytes of complete samples in the file
        self._pending: list[str] = []  # CSV lines of samples not yet written
        self._every = max(1, round(FLUSH_EVERY_S / DT))
        self.rows = 0
        self._write(csv_rows([TRAJECTORY_COLUMNS + LIVE_COLUMNS]).encode())
        if self.error is not None:
            raise CyberplayerError(f"cannot record to {str(self.dir)!r}: {self.error}")

    def sample(
        self,
        trial: int,
        k: int,
        names: list[str],
        x: np.ndarray,
        v: np.ndarray,
        sigma_v: np.ndarray,
        *,
        controller: list[str] | None = None,
        server_time: float = math.nan,
        client_time: np.ndarray | list[float] | None = None,
        latency: np.ndarray | list[float] | None = None,
        participant: list[str] | None = None,
        block: str = "",
        condition: str = "",
    ) -> None:
        """Append sample ``k`` (time ``k * DT``) of every player, with the live columns
        (:data:`LIVE_COLUMNS`; empty when not given): ``participant`` per seat (empty for
        a CP or a VT), the trial's ``block`` and ``condition`` (a study's)."""
        if self._fd is None:
            return
        # Each row's line as csv_rows writes it (numbers never need quotes; the text cells
        # quoted by csv_rows itself, once per distinct text: names, ids, labels repeat).
        head = f"{trial},{'%.2f' % (k * DT)},"
        tail = f"{_time(server_time)},"
        end = f",{_cell(block)},{_cell(condition)}\n"
        n = len(names)
        xs, vs, ss = _floats(x, n), _floats(v, n), _floats(sigma_v, n)
        ct = [""] * n if client_time is None else [_time(c) for c in _floats(client_time, n)]
        lat = [""] * n if latency is None else [_num(c) for c in _floats(latency, n)]
        ctl = [""] * n if controller is None else controller
        pid = [""] * n if participant is None else participant
        self._pending.extend(
            f"{head}{i},{_cell(name)},{_num(xs[i])},{_num(vs[i])},{_num(ss[i])},"
            f"{_cell(ctl[i])},{tail}{ct[i]},{lat[i]},{_cell(pid[i])}{end}"
            for i, name in enumerate(names)
        )
        self.rows += n
        if len(self._pending) >= self._every * len(names):
            self.flush()

    def _write(self, data: bytes) -> None:
        if self._fd is None:
            return
        view = memoryview(data)
        try:
            while view:
                view = view[self._write_some(self._fd, view) :]
        except OSError as exc:
            self._fail(exc, self.csv_path)
            return
        self._size += len(data)

    def _fail(self, exc: OSError | CyberplayerError, path: Path) -> None:
        """Stop recording: cut the CSV back to its last complete sample and close it."""
        if self.error is None:
            self.error = f"{path.name}: {getattr(exc, 'strerror', None) or exc}"
        self._pending.clear()
        if self._fd is not None:
            fd, self._fd = self._fd, None
            with contextlib.suppress(OSError):
                os.ftruncate(fd, self._size)  # frees space, so it works on a full disk
            with contextlib.suppress(OSError):
                os.fsync(fd)
            with contextlib.suppress(OSError):
                os.close(fd)

    def flush(self) -> None:
        """Hand the pending rows to the operating system."""
        if self._pending:
            data = "".join(self._pending).encode()
            self._pending.clear()
            self._write(data)

    def sync(self) -> None:
        """Flush and ``fsync`` (end of a trial); rewrite ``trajectories.parquet`` (Parquet
        format)."""
        self.flush()
        if self._fd is not None:
            try:
                os.fsync(self._fd)
            except OSError as exc:
                self._fail(exc, self.csv_path)
        if self._fd is not None and self.fmt == "parquet":
            parquet = self.dir / session_name("trajectories.parquet", self.session)
            try:  # the journal's complete samples, parsed back: the CSV's table exactly
                write_parquet(parquet, read_table(self.csv_path, LIVE_TYPES))
            except (OSError, CyberplayerError) as exc:
                self._fail(exc, parquet)

    def redact(self, pids: set[str]) -> int:
        """Blank the samples of the participants ``pids`` (``serve``'s ``on_withdraw =
        "delete"``): each of their rows keeps its trial, t, agent, name, server_time, block
        and condition (so every sample still has every player's row and the file reads
        with :func:`cyberplayer.io.files.read_trajectories`, their seat's ``x``, ``v``,
        ``sigma_v`` as NaN), loses ``x``, ``v``, ``sigma_v``, ``client_time``,
        ``latency_s`` and ``participant``, and has ``controller`` = ``deleted``; every other
        row is kept byte for byte. Call it between trials only (nothing pending): the file
        is rewritten atomically and appended to from then on. Returns the rows blanked."""
        if self._fd is None or not pids:
            return 0
        import csv

        self.flush()
        col = len(TRAJECTORY_COLUMNS) + LIVE_COLUMNS.index("participant")
        keep = {TRAJECTORY_COLUMNS.index(c) for c in ("trial", "t", "agent", "name")}
        keep |= {len(TRAJECTORY_COLUMNS) + LIVE_COLUMNS.index(c) for c in DELETED_KEEPS}
        ctl = len(TRAJECTORY_COLUMNS) + LIVE_COLUMNS.index("controller")
        try:
            lines = self.csv_path.read_bytes()[: self._size].splitlines(keepends=True)
            out, blanked = [lines[0]], 0
            for line in lines[1:]:
                if not any(p.encode() in line for p in pids):
                    out.append(line)
                    continue
                cells = next(csv.reader([line.decode()]))
                if cells[col] not in pids:
                    out.append(line)
                    continue
                cells = [c if k in keep else "" for k, c in enumerate(cells)]
                cells[ctl] = DELETED
                out.append(csv_rows([cells]).encode())
                blanked += 1
            data = b"".join(out)
            atomic_write_bytes(self.csv_path, data)
            fd = os.open(self.csv_path, os.O_WRONLY | os.O_APPEND)
        except OSError as exc:
            self._fail(exc, self.csv_path)
            return 0
        old, self._fd, self._size = self._fd, fd, len(data)
        with contextlib.suppress(OSError):
            os.close(old)
        self.sync()  # fsync, and the Parquet file rewritten from the new journal
        return blanked

    def write_meta(self, meta: dict[str, Any]) -> None:
        self._write_json(session_name("meta.json", self.session), meta)
        self.write_codebook()

    def write_codebook(self) -> None:
        """``columns.json``: the data dictionary of every table of the folder
        (:func:`cyberplayer.io.files.write_codebook`), sessions before this one included."""
        try:
            write_codebook(self.dir)
        except OSError as exc:
            self._fail(exc, self.dir / "columns.json")

    def write_summary(self, summary: dict[str, Any]) -> None:
        self._write_json(session_name("summary.json", self.session), summary)

    def _write_json(self, name: str, data: dict[str, Any]) -> None:
        try:
            write_json(self.dir / name, data)
        except OSError as exc:
            self._fail(exc, self.dir / name)

    def close(self) -> None:
        """Sync and close; with the Parquet format, remove the journal once it is converted."""
        if self._fd is not None:
            self.sync()
        if self._fd is not None:
            fd, self._fd = self._fd, None
            with contextlib.suppress(OSError):
                os.close(fd)
            if self.fmt == "parquet":  # sync wrote the Parquet file of every sample
                with contextlib.suppress(OSError):
                    self.csv_path.unlink()
            self.write_codebook()
