"""Result files: atomic output folders, tidy trajectory CSV, metadata JSON.

Every output folder holds the resolved configuration, the seed and the package version
beside the data and figures (``meta.json``). Folders are written under a temporary name
next to the destination and renamed into place only when complete, so an interrupted or
failed run never leaves a half-written folder behind.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import shutil
import sys
import tempfile
from collections.abc import Iterator, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import __version__
from .errors import CyberplayerError

TRAJECTORY_COLUMNS = ("trial", "t", "agent", "name", "x", "v", "sigma_v")


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def provenance() -> dict[str, Any]:
    """Package, interpreter and library versions, and the time of the run."""
    import numba
    import scipy

    return {
        "cyberplayer": __version__,
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "numba": numba.__version__,
        "platform": platform.platform(),
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
    }


@contextlib.contextmanager
def atomic_output_dir(out: str | Path, *, force: bool = False) -> Iterator[Path]:
    """Yield a temporary folder that becomes ``out`` only if the block succeeds.

    Parameters
    ----------
    out : path
        Destination folder. It must not exist, or be replaced with ``force=True``
        (the old folder is removed only after the new one is complete).

    Raises
    ------
    CyberplayerError
        If ``out`` exists (without ``force``) or is not a folder, or its parent cannot
        be created.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise CyberplayerError(f"output path {str(out)!r} exists and is not a folder")
    if out.exists() and any(out.iterdir()) and not force:
        raise CyberplayerError(
            f"output folder {str(out)!r} already exists and is not empty (use --force to replace)"
        )
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CyberplayerError(f"cannot create {str(out.parent)!r}: {exc.strerror}") from None
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent))
    except OSError as exc:
        raise CyberplayerError(f"cannot write in {str(out.parent)!r}: {exc.strerror}") from None
    tmp.chmod(0o777 & ~_umask())  # mkdtemp makes it private; results are ordinary files
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        out.rename(old)
    tmp.rename(out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` that replaces ``path`` if the block succeeds.

    The one atomic writer of the package: whatever the block writes to the yielded path
    appears at ``path`` in one rename (an ordinary file mode, as the umask allows), or not
    at all when the block raises (the temporary file is removed).
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def claim_output_dir(out: str | Path, *, force: bool) -> None:
    """Refuse an existing file or non-empty folder at ``out``; with ``force``, remove it.

    For commands that write their folder as they go (``train``, ``emulate``) rather than
    atomically at the end (:func:`atomic_output_dir`).
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise CyberplayerError(f"output path {str(out)!r} exists and is not a folder")
    if out.exists() and any(out.iterdir()):
        if not force:
            raise CyberplayerError(
                f"output folder {str(out)!r} already exists and is not empty "
                "(use --resume to continue it or --force to replace it)"
            )
        shutil.rmtree(out)
    require_writable(out)


def require_writable(folder: str | Path) -> None:
    """Refuse (one line) a folder where no file can be written: its nearest existing
    ancestor is probed with a temporary file, so nothing is created."""
    probe = Path(folder)
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    try:
        if not probe.is_dir():
            raise NotADirectoryError(20, "Not a directory")
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as exc:
        raise CyberplayerError(f"cannot write in {str(probe)!r}: {exc.strerror}") from None


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (:func:`atomic_path`)."""
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (:func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def csv_text(rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> str:
    """CSV text of ``rows`` (header ``columns``): floats as ``%.6g``, anything else as text."""
    lines = [",".join(columns)] + [
        ",".join(f"{r[c]:.6g}" if isinstance(r[c], float) else str(r[c]) for c in columns)
        for r in rows
    ]
    return "\n".join(lines) + "\n"


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's content."""
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def write_json(path: str | Path, data: dict[str, Any]) -> None:
    """Write ``data`` as indented JSON (NumPy values converted, NaN as null)."""
    atomic_write_text(path, json.dumps(_jsonable(data), indent=2, allow_nan=False) + "\n")


def write_trajectories(
    path: str | Path,
    t: NDArray[np.float64],
    x: NDArray[np.float64],
    v: NDArray[np.float64],
    names: Sequence[str],
    sigma_v: NDArray[np.float64] | None = None,
) -> None:
    """Write trajectories as a tidy CSV, one row per (trial, sample, agent).

    Columns: ``trial`` (0-based), ``t`` (s), ``agent`` (0-based index), ``name``,
    ``x`` (position), ``v`` (velocity, units/s), ``sigma_v`` (signature velocity, empty
    where there is none). Readable by pandas (``read_csv``), R (``read.csv``) and MATLAB
    (``readtable``).

    Parameters
    ----------
    t : ndarray, shape (samples,)
    x, v, sigma_v : ndarray, shape (trials, agents, samples)
    """
    x = np.asarray(x)
    n_trials, n_agents, n_samples = x.shape
    if len(names) != n_agents or v.shape != x.shape or t.shape != (n_samples,):
        raise ValueError("trajectory arrays and names do not have matching shapes")
    sv = np.full_like(x, np.nan) if sigma_v is None else np.asarray(sigma_v)
    trial = np.repeat(np.arange(n_trials), n_samples * n_agents)
    tt = np.tile(np.repeat(t, n_agents), n_trials)
    agent = np.tile(np.arange(n_agents), n_trials * n_samples)
    # (trials, samples, agents) order: all agents of one instant are adjacent rows.
    xs = x.transpose(0, 2, 1).reshape(-1)
    vs = v.transpose(0, 2, 1).reshape(-1)
    ss = sv.transpose(0, 2, 1).reshape(-1)
    name_arr = np.asarray(list(names), dtype=object)[agent]
    cols = [
        trial.astype(str),
        np.char.mod("%.2f", tt),
        agent.astype(str),
        name_arr.astype(str),
        np.char.mod("%.7g", xs),
        np.char.mod("%.7g", vs),
        np.where(np.isfinite(ss), np.char.mod("%.7g", ss), ""),
    ]
    body = "\n".join(",".join(row) for row in zip(*cols, strict=True))
    atomic_write_text(path, ",".join(TRAJECTORY_COLUMNS) + "\n" + body + "\n")


def read_trajectories(path: str | Path) -> dict[str, Any]:
    """Read a ``trajectories.csv`` back into arrays.

    Returns
    -------
    dict
        ``t`` (samples,), ``x``, ``v``, ``sigma_v`` (trials, agents, samples) and
        ``names`` (agents,).
    """
    path = Path(path)
    if not path.is_file():
        raise CyberplayerError(f"trajectory file {str(path)!r} not found")
    with path.open(encoding="utf-8") as fh:
        header = fh.readline().strip().split(",")
        missing = [c for c in ("trial", "t", "agent", "x", "v") if c not in header]
        if missing:
            raise CyberplayerError(f"{path}: missing column(s) {', '.join(missing)}")
        rows = [line.rstrip("\n").split(",") for line in fh if line.strip()]
    if not rows:
        raise CyberplayerError(f"{path}: no data rows")
    col = {name: i for i, name in enumerate(header)}
    try:
        trial = np.array([int(r[col["trial"]]) for r in rows])
        agent = np.array([int(r[col["agent"]]) for r in rows])
        t = np.array([float(r[col["t"]]) for r in rows])
        xv = np.array([float(r[col["x"]]) for r in rows])
        vv = np.array([float(r[col["v"]]) for r in rows])
        sv = (
            np.array([float(r[col["sigma_v"]]) if r[col["sigma_v"]] else np.nan for r in rows])
            if "sigma_v" in col
            else np.full(len(rows), np.nan)
        )
    except (ValueError, IndexError) as exc:
        raise CyberplayerError(f"{path}: malformed row ({exc})") from None
    shape = _trial_shape(path, trial, agent, t)
    n_agents = shape[2]
    names = (
        [rows[i][col["name"]] for i in range(n_agents)]
        if "name" in col
        else [str(i) for i in range(n_agents)]
    )
    return {
        "t": t.reshape(shape)[0, :, 0],
        "x": xv.reshape(shape).transpose(0, 2, 1),
        "v": vv.reshape(shape).transpose(0, 2, 1),
        "sigma_v": sv.reshape(shape).transpose(0, 2, 1),
        "names": names,
    }


def _trial_shape(
    path: Path, trial: NDArray[np.int_], agent: NDArray[np.int_], t: NDArray[np.float64]
) -> tuple[int, int, int]:
    """``(trials, samples, agents)`` of the rows, or CyberplayerError if they are not every
    agent's row of every sample of every trial, in that order, with one time base."""
    if trial.min() < 0 or agent.min() < 0:
        raise CyberplayerError(f"{path}: negative trial or agent number")
    n_trials, n_agents = int(trial.max()) + 1, int(agent.max()) + 1
    rows = np.bincount(trial, minlength=n_trials)
    if np.any(rows % n_agents) or np.any(rows == 0):
        bad = int(np.flatnonzero((rows % n_agents) | (rows == 0))[0])
        raise CyberplayerError(
            f"{path}: trial {bad} has {rows[bad]} rows, not whole samples of {n_agents} agents "
            "(the file was cut short, e.g. a recording that stopped, or rows are missing)"
        )
    samples = rows // n_agents
    if np.any(samples != samples[0]):
        bad = int(np.flatnonzero(samples != samples[0])[0])
        raise CyberplayerError(
            f"{path}: trial {bad} has {samples[bad]} samples but trial 0 has {samples[0]} "
            "(the file was cut short, e.g. a recording that stopped mid-trial); keep only "
            "trials of equal length to read it"
        )
    shape = (n_trials, int(samples[0]), n_agents)
    want_trial = np.repeat(np.arange(n_trials), shape[1] * n_agents)
    want_agent = np.tile(np.arange(n_agents), n_trials * shape[1])
    if not (np.array_equal(trial, want_trial) and np.array_equal(agent, want_agent)):
        raise CyberplayerError(f"{path}: rows are not in (trial, t, agent) order")
    tt = t.reshape(shape)
    if not np.allclose(tt, tt[:1, :, :1], rtol=0, atol=1e-6):
        raise CyberplayerError(f"{path}: the agents or trials do not share one time base")
    return shape
