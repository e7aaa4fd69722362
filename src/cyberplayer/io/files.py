"""Result files: atomic output folders, tidy tables (CSV or Parquet), metadata JSON.

Every output folder holds the resolved configuration, the seed and the package version
beside the data and figures (``meta.json``). Folders are written under a temporary name
next to the destination and renamed into place only when complete, so an interrupted or
failed run never leaves a half-written folder behind.

Tables are tidy (one row per observation, one column per variable) and written by one CSV
writer (:func:`csv_rows`, the standard :mod:`csv` module) or, with ``--format parquet``, as
Parquet files holding the same columns, values and types (:func:`write_table`).
"""

from __future__ import annotations

import contextlib
import csv
import glob
import io
import itertools
import json
import math
import os
import platform
import shutil
import sys
import tempfile
from collections.abc import Iterable, Iterator, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.core.version import __version__

if TYPE_CHECKING:
    import numpy as np
    import pyarrow as pa
    from numpy.typing import NDArray

TRAJECTORY_COLUMNS = ("trial", "t", "agent", "name", "x", "v", "sigma_v")
#: Type of each trajectory column, in the CSV (as read) and in the Parquet file.
TRAJECTORY_TYPES = {
    "trial": "int64",
    "t": "float64",
    "agent": "int64",
    "name": "string",
    "x": "float64",
    "v": "float64",
    "sigma_v": "float64",
}
#: File formats of the tidy tables (``--format``).
TABLE_FORMATS = ("csv", "parquet")
#: Bytes per block of the CSV reader (1 MiB: fastest on a 60 x 60 s trajectory file, 2 cores).
_CSV_BLOCK = 1 << 20


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: How this process's command was invoked (set by the command line, else None).
_INVOCATION: dict[str, Any] | None = None


def record_invocation(
    command: str | None,
    options: dict[str, Any] | None = None,
    config_file: str | None = None,
    argv: Sequence[str] | None = None,
) -> None:
    """Remember the running command and its resolved options for :func:`provenance`
    (``None`` forgets them)."""
    global _INVOCATION
    if command is None:
        _INVOCATION = None
        return
    _INVOCATION = {
        "command": command,
        "argv": list(argv or []),
        "config_file": config_file,
        "options": dict(options or {}),
    }


#: The libraries whose versions every output records (read from the installed
#: distributions' metadata: nothing is imported).
RECORDED_LIBRARIES = (
    "numpy",
    "scipy",
    "numba",
    "torch",
    "gymnasium",
    "pyarrow",
    "matplotlib",
    "scikit-learn",
)


def library_versions() -> dict[str, str | None]:
    """The installed version of each of :data:`RECORDED_LIBRARIES` (None: not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    out: dict[str, str | None] = {}
    for name in RECORDED_LIBRARIES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def provenance() -> dict[str, Any]:
    """Package, interpreter and library versions, the time of the run and, when run from
    the command line, the command with its resolved options (TOML-loadable values)."""
    out: dict[str, Any] = {
        "cyberplayer": __version__,
        "python": sys.version.split()[0],
        **library_versions(),
        "platform": platform.platform(),
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    if _INVOCATION is not None:
        out["invocation"] = _INVOCATION
    return out


@contextlib.contextmanager
def atomic_output_dir(
    out: str | Path, *, force: bool = False, inputs: Iterable[str | Path | None] = ()
) -> Iterator[Path]:
    """Yield a temporary folder that becomes ``out`` only if the block succeeds.

    Parameters
    ----------
    out : path
        Destination folder. It must not exist, or be replaced with ``force=True``
        (the old folder is removed only after the new one is complete).
    inputs : paths
        The run's input files and folders (besides those :func:`protect_inputs`
        recorded): an ``out`` that is, holds or lies inside one is refused
        (:func:`check_output`).

    Raises
    ------
    CyberplayerError
        If ``out`` exists (without ``force``) or is not a folder, overlaps an input, or
        its parent cannot be created.
    """
    out = check_output(out, inputs, folder=True)
    if out.is_dir() and any(out.iterdir()) and not force:
        raise CyberplayerError(
            f"output folder {_shown(out)} already exists and is not empty (use --force to replace)"
        )
    with _built_beside(out) as tmp:
        yield tmp
        write_codebook(tmp)


def _sibling_dir(out: Path) -> Path:
    """A new empty folder beside ``out`` (hidden, ``.partial``), with an ordinary mode."""
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CyberplayerError(f"cannot create {_shown(out.parent)}: {exc.strerror}") from None
    remove_stale_partials(out)
    try:
        tmp = Path(tempfile.mkdtemp(prefix=_partial_prefix(out), suffix=".partial", dir=out.parent))
    except OSError as exc:
        raise CyberplayerError(f"cannot write in {_shown(out.parent)}: {exc.strerror}") from None
    tmp.chmod(0o777 & ~_umask())  # mkdtemp makes it private; results are ordinary files
    return tmp


@contextlib.contextmanager
def _built_beside(out: Path) -> Iterator[Path]:
    """A new folder beside ``out`` that replaces it (:func:`_swap_into_place`) only when
    the block succeeds; removed when it does not."""
    tmp = _sibling_dir(out)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _swap_into_place(tmp, out)


def _swap_into_place(new: Path, out: Path) -> None:
    """Rename the finished folder ``new`` to ``out``; an old ``out`` is renamed aside
    first and removed only once ``new`` is in place."""
    old = None
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        out.rename(old)
    new.rename(out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


#: Resolved input paths of the running command (:func:`protect_inputs`).
_PROTECTED: tuple[Path, ...] = ()


def protect_inputs(paths: Iterable[str | Path | None] | None) -> None:
    """Record the running command's input files and folders: every output helper of this
    module then refuses an output that is, holds or lies inside one (``None`` forgets)."""
    global _PROTECTED
    _PROTECTED = () if paths is None else tuple(_resolved(p) for p in paths if p)


def _resolved(path: str | Path) -> Path:
    return Path(os.path.realpath(os.path.expanduser(os.fspath(path))))


def shown_path(path: str | Path) -> str:
    """``path`` quoted for a one-line message: a line break, a control character or an
    undecodable byte in it is escaped, never printed raw."""
    text = os.fspath(path)
    return repr(text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace"))


_shown = shown_path


def check_output(
    out: str | Path,
    inputs: Iterable[str | Path | None] = (),
    *,
    folder: bool | None,
    option: str = "--out",
) -> Path:
    """Refuse an output path that would destroy an input; return it absolute.

    ``out`` (a folder with ``folder=True``, else a file) is refused in one line when it
    is, holds or lies inside any of ``inputs`` or of the inputs :func:`protect_inputs`
    recorded, symlinks followed and hard links seen through; when it exists and is not a
    folder (``folder=True``) or not a regular file (``folder=False``: a device node, a
    FIFO, a socket is never replaced; ``None``: either kind); and when it names no file at
    all (``/``). ``option``: the option that named it, for the message.
    """
    given = Path(out)
    absolute = Path(os.path.abspath(os.path.expanduser(os.fspath(given))))
    if absolute.parent == absolute:
        raise CyberplayerError(f"output path {_shown(given)} is a filesystem root")
    real = _resolved(absolute)
    for source in (*(_resolved(p) for p in inputs if p), *_PROTECTED):
        same = real == source or _same_file(real, source)
        if same or real in source.parents or source in real.parents:
            how = "is" if same else ("holds" if real in source.parents else "lies inside")
            raise CyberplayerError(
                f"output path {_shown(given)} {how} the input {_shown(source)}: choose "
                f"another {option} (an input is never replaced)"
            )
    if folder is not None and os.path.lexists(absolute):
        import stat

        mode = os.stat(absolute).st_mode if absolute.exists() else 0
        if folder and not stat.S_ISDIR(mode):
            raise CyberplayerError(f"output path {_shown(given)} exists and is not a folder")
        if not folder and not stat.S_ISREG(mode):
            what = "a folder" if stat.S_ISDIR(mode) else "not a regular file"
            raise CyberplayerError(
                f"output {_shown(given)} exists and is {what}; it is never replaced"
            )
    return absolute


def check_input_file(path: str | Path, what: str, *, max_bytes: int | None = None) -> Path:
    """``path`` if it is a regular file (of at most ``max_bytes``), else a one-line error
    naming it as ``what``: a missing file, a folder, and a FIFO, device or socket (which
    could block or never end) are refused before anything is read."""
    import stat

    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise CyberplayerError(f"{what} {_shown(p)} not found") from None
    except OSError as exc:
        raise CyberplayerError(f"cannot read {what} {_shown(p)}: {exc.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise CyberplayerError(f"{what} {_shown(p)} is a folder, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise CyberplayerError(
            f"{what} {_shown(p)} is not a regular file (a FIFO, device or socket)"
        )
    if max_bytes is not None and st.st_size > max_bytes:
        raise CyberplayerError(
            f"{what} {_shown(p)} is {st.st_size / 2**20:.0f} MiB, more than the "
            f"{max_bytes / 2**20:.0f} MiB one may be"
        )
    return p


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` that replaces ``path`` if the block succeeds.

    The one atomic writer of the package: whatever the block writes to the yielded path
    appears at ``path`` in one rename (an ordinary file mode, as the umask allows), or not
    at all when the block raises (the temporary file is removed).
    """
    path = Path(path)
    remove_stale_partials(path)
    fd, tmp = tempfile.mkstemp(prefix=_partial_prefix(path), suffix=".partial", dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _start_time(pid: int) -> str | None:
    """The start time of process ``pid`` in clock ticks since boot (Linux ``/proc``), or
    ``None`` where it cannot be read: with the pid it names one process, a reused pid
    another."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            stat = f.read()
    except OSError:
        return None
    fields = stat[stat.rfind(b")") + 2 :].split()
    return fields[19].decode() if len(fields) > 19 else None


_OWN_TAG: dict[int, str] = {}  # pid -> "PID-START": read once per process (a fork: anew)


def _partial_prefix(path: Path) -> str:
    """The temporary name's prefix for ``path``: ``.NAME.PID-START-``, the writing
    process's id and start time, so a later run can tell a leftover from a live build."""
    pid = os.getpid()
    if pid not in _OWN_TAG:
        _OWN_TAG[pid] = f"{pid}-{_start_time(pid) or 0}"
    return f".{path.name}.{_OWN_TAG[pid]}-"


def _owner_alive(partial: Path, name: str) -> bool:
    """Whether the process that made ``partial`` (named by :func:`_partial_prefix`) may
    still run: true for a name without an owner, a live pid whose start time matches, or
    a pid whose start time cannot be read; false only for an owner known to be gone."""
    tag = partial.name[len(name) + 2 :].split("-")
    if len(tag) < 3 or not tag[0].isdecimal() or not tag[1].isdecimal():
        return True  # not ours, or from an older version: left alone
    pid = int(tag[0])
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    started = _start_time(pid)
    return started is None or tag[1] == "0" or started == tag[1]


def remove_stale_partials(path: str | Path) -> int:
    """Remove the temporary files and folders that a killed process (``kill -9``: no
    clean-up ran) left beside ``path``, and only those: a build whose owner still runs,
    or whose owner cannot be told, is never touched. Return how many were removed."""
    path = Path(path)
    removed = 0
    try:
        leftovers = list(path.parent.glob(f".{glob.escape(path.name)}.*.partial"))
    except OSError:
        return 0
    for partial in leftovers:
        if _owner_alive(partial, path.name):
            continue
        if partial.is_dir() and not partial.is_symlink():
            shutil.rmtree(partial, ignore_errors=True)
        else:
            with contextlib.suppress(OSError):
                partial.unlink()
        removed += not os.path.lexists(partial)
    return removed


def remove_partials(path: str | Path) -> int:
    """Remove the temporary files :func:`atomic_path` left beside ``path`` when its
    process was killed (``kill -9``: no clean-up ran); return how many. Call it only
    where no other process writes ``path`` (a run resumed from its folder)."""
    path = Path(path)
    stale = list(path.parent.glob(f".{glob.escape(path.name)}.*.partial"))
    for f in stale:
        with contextlib.suppress(OSError):
            f.unlink()
    return len(stale)


@contextlib.contextmanager
def claimed_output_dir(
    out: str | Path,
    *,
    force: bool,
    inputs: Iterable[str | Path | None] = (),
    resume_point: str | None = None,
) -> Iterator[Path]:
    """Yield the folder a run writes as it goes (``train``, ``emulate``, ``sweep``).

    An absent or empty ``out`` is yielded itself (what the run leaves there if it stops
    is its checkpoint to resume). With ``resume_point`` (a file name, ``checkpoint.npz``)
    a run that stops before writing that file leaves nothing: what it wrote is removed,
    and the folder too if the run made it, so ``out`` is left resumable or as it was, never
    half-written. An existing file or non-empty folder is refused, or with ``force`` the
    run is built in a new folder beside it that replaces ``out`` (by rename) only when the
    block succeeds: a refused, failed or interrupted run leaves the earlier one intact and
    its own folder removed. ``out`` is checked against the inputs first
    (:func:`check_output`).
    """
    out = check_output(out, inputs, folder=True)
    if not (out.is_dir() and any(out.iterdir())):
        require_writable(out)
        made = not out.exists()
        try:
            yield out
        except BaseException:
            if resume_point is not None and not (out / resume_point).is_file():
                _empty_folder(out, remove=made)
            raise
        write_codebook(out)
        return
    if not force:
        raise CyberplayerError(
            f"output folder {_shown(out)} already exists and is not empty "
            "(use --resume to continue it or --force to replace it)"
        )
    with _built_beside(out) as tmp:
        yield tmp
        write_codebook(tmp)


def _empty_folder(folder: Path, *, remove: bool) -> None:
    """Remove what a run wrote into ``folder`` (absent or empty before it), and the folder
    itself with ``remove``; what cannot be removed is left."""
    if not folder.is_dir() or folder.is_symlink():
        return
    for entry in folder.iterdir():
        with contextlib.suppress(OSError):
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()
    if remove:
        with contextlib.suppress(OSError):
            folder.rmdir()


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


def csv_rows(rows: Iterable[Sequence[str | None]]) -> str:
    """CSV text of ``rows``: the one CSV writer of the package (the standard :mod:`csv` module).

    Comma-separated, ``\\n`` line ends; a cell is quoted only when it holds a comma, a double
    quote (doubled inside the quotes) or a line break, so any text (a player named ``x,y``)
    reads back unchanged in pandas (``read_csv``), R (``read.csv``) and MATLAB
    (``readtable``). Cells are strings as the file shows them (``None`` is an empty cell):
    format numbers before.

    Examples
    --------
    >>> print(csv_rows([["name", "x"], ['VT "4", left', "0.5"], ["CP", None]]), end="")
    name,x
    "VT ""4"", left",0.5
    CP,
    """
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    return buf.getvalue()


def csv_text(rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> str:
    """CSV text of ``rows`` (header ``columns``): floats as ``%.6g``, anything else as text."""
    return csv_rows(
        [list(columns)]
        + [[f"{r[c]:.6g}" if isinstance(r[c], float) else str(r[c]) for c in columns] for r in rows]
    )


def check_format(fmt: str) -> str:
    """``fmt`` if it is one of :data:`TABLE_FORMATS`, else :class:`CyberplayerError`."""
    if fmt not in TABLE_FORMATS:
        raise CyberplayerError(f"unknown table format {fmt!r}; choose {' or '.join(TABLE_FORMATS)}")
    return fmt


def write_table(
    path: str | Path,
    rows: Iterable[Sequence[str | None]],
    *,
    fmt: str = "csv",
    types: Mapping[str, str] | None = None,
) -> Path:
    """Write a tidy table as CSV or Parquet, atomically; return the path written.

    Parameters
    ----------
    path : path
        Destination; its suffix becomes ``.csv`` or ``.parquet`` (``fmt``).
    rows : iterable of sequences of str
        The header, then the data rows, each cell as the CSV shows it (:func:`csv_rows`).
    fmt : {"csv", "parquet"}
    types : mapping, optional
        Arrow type names (``"int64"``, ``"float64"``, ``"string"``) of some columns; the
        others' types are inferred from the cells, as ``pandas.read_csv`` infers them.

    Notes
    -----
    The Parquet file is the table the CSV reads as (:func:`read_table`): the same columns,
    types and values (numbers rounded as the CSV prints them), so both give the same results.
    """
    import pyarrow as pa

    path = Path(path).with_suffix("." + check_format(fmt))
    data = csv_rows(rows).encode("utf-8")
    if fmt == "csv":
        atomic_write_bytes(path, data)
    else:
        write_parquet(path, _parse_csv(pa.BufferReader(data), types, quoted=b'"' in data))
    return path


def write_parquet(path: str | Path, table: pa.Table) -> None:
    """Write an Arrow table as a Parquet file (Snappy, readable everywhere) atomically."""
    import pyarrow.parquet as pq

    from cyberplayer.io.columns import parquet_metadata

    own = parquet_metadata(list(table.column_names), Path(path).name)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), **own})
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp)


def read_table(
    path: str | Path,
    types: Mapping[str, str] | None = None,
    columns: Sequence[str] | None = None,
) -> pa.Table:
    """Read a CSV or Parquet table file (told apart by content) as an Arrow table.

    CSV goes through Arrow's multithreaded C++ reader: empty cells are nulls, the columns
    named in ``types`` get those types and the others inferred ones (an empty column is
    float64, as in ``pandas.read_csv``). Raises :class:`CyberplayerError` (one line) for a
    missing, empty or malformed file: a row with too few or too many cells, a cell of the
    wrong type, a Parquet file cut short. ``columns``: read only these (all if None).
    """
    import pyarrow as pa

    path = Path(path)
    try:
        with path.open("rb") as fh:
            parquet = fh.read(4) == b"PAR1"
            size = os.fstat(fh.fileno()).st_size
    except OSError as exc:
        raise CyberplayerError(f"cannot read {str(path)!r}: {exc.strerror or exc}") from None
    if not size:
        raise CyberplayerError(f"{path}: empty file")
    try:
        if parquet:
            import pyarrow.parquet as pq

            return pq.read_table(path, columns=None if columns is None else list(columns))
        try:
            with pa.memory_map(str(path)) as source:
                return _parse_csv(source, types, quoted=False, columns=columns)
        except pa.ArrowInvalid:
            # A quoted cell holding a line break splits its row into two that both have
            # the wrong number of cells, so it never passes unseen: read again, quote-aware.
            with pa.memory_map(str(path)) as source:
                return _parse_csv(source, types, quoted=True, columns=columns)
    except (pa.ArrowException, ValueError, OSError) as exc:
        what = "Parquet file (cut short?)" if parquet else "CSV table"
        reason = str(exc).strip().splitlines()[0][:200] if str(exc).strip() else type(exc).__name__
        raise CyberplayerError(f"{path}: not a readable {what}: {reason}") from None


def _parse_csv(
    source: Any,
    types: Mapping[str, str] | None,
    *,
    quoted: bool,
    columns: Sequence[str] | None = None,
) -> pa.Table:
    import pyarrow as pa
    import pyarrow.csv as pc

    column_types = {k: pa.type_for_alias(v) for k, v in (types or {}).items()}
    table = pc.read_csv(
        source,
        read_options=pc.ReadOptions(block_size=_CSV_BLOCK),
        parse_options=pc.ParseOptions(newlines_in_values=quoted),
        convert_options=pc.ConvertOptions(
            column_types=column_types,
            null_values=[""],
            strings_can_be_null=True,
            include_columns=list(columns or []),
            include_missing_columns=False,
        ),
    )
    for i, field in enumerate(table.schema):
        if pa.types.is_null(field.type):  # an empty column: all NaN, as pandas reads it
            table = table.set_column(i, field.name, table.column(i).cast(pa.float64()))
    return table


def sha256_file(path: str | Path) -> str:
    """Hex SHA-256 of a file's content."""
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    numpy = sys.modules.get("numpy")  # no NumPy value without NumPy imported
    if numpy is not None and isinstance(obj, numpy.ndarray):
        return _jsonable(obj.tolist())
    if numpy is not None and isinstance(obj, numpy.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_codebook(folder: str | Path) -> Path | None:
    """Write ``columns.json``, the data dictionary of the tables of ``folder``
    (:func:`cyberplayer.io.columns.codebook`: unit, definition and type of every column),
    atomically; return its path (None: a folder without tables gets none). The
    output-folder helpers call it when a folder is complete."""
    from cyberplayer.io.columns import CODEBOOK, codebook

    book = codebook(Path(folder))
    if not book["files"]:
        return None
    path = Path(folder) / CODEBOOK
    write_json(path, book)
    return path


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
    *,
    fmt: str = "csv",
) -> Path:
    """Write trajectories as a tidy table, one row per (trial, sample, agent).

    Columns: ``trial`` (0-based), ``t`` (s), ``agent`` (0-based index), ``name``,
    ``x`` (position), ``v`` (velocity, units/s), ``sigma_v`` (signature velocity, empty
    where there is none); ``t`` printed to 0.01 s, the others to 7 significant digits.
    Readable by pandas (``read_csv``, ``read_parquet``), R (``read.csv``,
    ``arrow::read_parquet``), MATLAB (``readtable``, ``parquetread``) and
    :func:`read_trajectories`.

    Parameters
    ----------
    path : path
        Destination; the suffix is set by ``fmt`` (:func:`write_table`).
    t : ndarray, shape (samples,)
    x, v, sigma_v : ndarray, shape (trials, agents, samples)
    fmt : {"csv", "parquet"}

    Returns
    -------
    Path
        The file written.
    """
    import numpy as np

    x = np.asarray(x)
    n_trials, n_agents, n_samples = x.shape
    if len(names) != n_agents or v.shape != x.shape or t.shape != (n_samples,):
        raise ValueError("trajectory arrays and names do not have matching shapes")
    # (trials, samples, agents) order: all agents of one instant are adjacent rows.
    trial = np.repeat(np.arange(n_trials), n_samples * n_agents)
    sample = np.tile(np.repeat(np.arange(n_samples), n_agents), n_trials)
    agent = np.tile(np.arange(n_agents), n_trials * n_samples)

    def labels(cells: Iterable[str], index: NDArray[np.int_]) -> list[str]:
        return np.asarray(list(cells), dtype=object)[index].tolist()

    def numbers(a: NDArray[np.float64]) -> list[str]:
        return list(map("%.7g".__mod__, a.transpose(0, 2, 1).reshape(-1).tolist()))

    sigma = [""] * trial.size
    if sigma_v is not None:
        sigma = numbers(np.asarray(sigma_v))
        for i in np.flatnonzero(~np.isfinite(np.asarray(sigma_v).transpose(0, 2, 1))):
            sigma[i] = ""
    cols = [
        labels(map(str, range(n_trials)), trial),
        labels(map("%.2f".__mod__, t.tolist()), sample),
        labels(map(str, range(n_agents)), agent),
        labels(map(str, names), agent),
        numbers(x),
        numbers(np.asarray(v)),
        sigma,
    ]
    rows = itertools.chain([TRAJECTORY_COLUMNS], zip(*cols, strict=True))
    return write_table(path, rows, fmt=fmt, types=TRAJECTORY_TYPES)


def read_trajectories(path: str | Path) -> dict[str, Any]:
    """Read a ``trajectories.csv`` or ``trajectories.parquet`` back into arrays.

    Either format (:func:`read_table`: Arrow's C++ reader, about as fast as
    ``pandas.read_csv``); the rows must be every agent's row of every sample of every
    trial, in that order, with one time base. A recording whose last trial was cut
    short (a server stopped mid-trial) reads as its complete trials, the cut one named in
    ``cut_trial``; any other file cut short is refused in one line.

    Returns
    -------
    dict
        ``t`` (samples,), ``x``, ``v``, ``sigma_v`` (trials, agents, samples),
        ``names`` (agents,) and ``cut_trial`` (the number of a last trial left out because
        it was cut short, else None).
    """
    import numpy as np

    path = Path(path)
    if not path.is_file():
        raise CyberplayerError(f"trajectory file {str(path)!r} not found")
    # The name column is the costly one to parse and only its first rows are needed: a
    # CSV is read without it and its names are taken from the head of the file. A file as
    # this package writes it (plain numbers) is parsed in one pass (csv_numbers); anything
    # else, and every error message, goes through Arrow's reader.
    header = _csv_header(path)
    columns: dict[str, NDArray[Any]] | None = None
    empty: set[str] = set()  # the columns with empty cells
    table = None
    if header is not None:
        from cyberplayer.io.csv_numbers import FLOAT, INT, parse_columns

        kinds = {
            c: INT if TRAJECTORY_TYPES[c] == "int64" else FLOAT
            for c in TRAJECTORY_COLUMNS
            if c != "name"
        }
        columns = parse_columns(path, header, kinds)  # empty numbers come back as NaN
        if columns is not None and "t" in columns and np.isnan(columns["t"]).any():
            empty.add("t")
    if columns is None:
        numeric = None if header is None else [c for c in header if c != "name"]
        table = read_table(path, TRAJECTORY_TYPES, columns=numeric)
        columns, empty = _table_columns(table)
    missing = [c for c in ("trial", "t", "agent", "x", "v") if c not in columns]
    if missing:
        raise CyberplayerError(f"{path}: missing column(s) {', '.join(missing)}")
    n_rows = len(columns["trial"])
    if n_rows == 0:
        raise CyberplayerError(f"{path}: no data rows")

    def column(name: str, dtype: type, *, empty_ok: bool = True) -> NDArray[Any]:
        if name not in columns:
            return np.full(n_rows, np.nan)
        if name in empty and not empty_ok:
            raise CyberplayerError(f"{path}: malformed row (an empty {name!r} cell)")
        try:
            return np.asarray(columns[name][:n_rows], dtype=dtype)
        except (TypeError, ValueError) as exc:  # e.g. a Parquet file of text
            raise CyberplayerError(f"{path}: column {name!r} is not numeric ({exc})") from None

    trial = column("trial", np.int64, empty_ok=False)
    # A recording stopped in a later trial (a killed server): the complete trials before
    # it are read, and the cut one is named in ``cut_trial``.
    cut_trial, n_rows = _cut_last_trial(trial)
    trial = trial[:n_rows]
    if cut_trial is not None and "t" in empty:  # only the kept rows' times must be there
        if not np.isnan(np.asarray(columns["t"][:n_rows], dtype=np.float64)).any():
            empty.discard("t")
    agent = column("agent", np.int64, empty_ok=False)
    t = column("t", np.float64, empty_ok=False)
    shape = _trial_shape(path, trial, agent, t)
    n_agents = shape[2]
    if header is not None and "name" in header:
        names = _csv_head_cells(path, header.index("name"), n_agents)
    elif table is not None and "name" in table.column_names:
        head = table.column("name").slice(0, n_agents).to_pylist()
        names = ["" if n is None else str(n) for n in head]
    else:
        names = [str(i) for i in range(n_agents)]

    def players(name: str) -> NDArray[np.float64]:
        return column(name, np.float64).reshape(shape).transpose(0, 2, 1)

    return {
        "t": t.reshape(shape)[0, :, 0],
        "x": players("x"),
        "v": players("v"),
        "sigma_v": players("sigma_v"),
        "names": names,
        "cut_trial": cut_trial,
    }


def _cut_last_trial(trial: NDArray[np.int_]) -> tuple[int | None, int]:
    """``(k, rows)`` when the last trial ``k >= 1`` has fewer rows than each of the trials
    before it (``rows``: theirs, all of equal length), else ``(None, len(trial))``.

    >>> import numpy as np
    >>> _cut_last_trial(np.array([0, 0, 0, 1, 1, 1, 2]))
    (2, 6)
    >>> _cut_last_trial(np.array([0, 0, 1, 1]))
    (None, 4)
    """
    import numpy as np

    n = int(trial.size)
    last = int(trial[-1])
    if last < 1:
        return None, n
    before = np.flatnonzero(trial != last)
    start = int(before[-1]) + 1 if before.size else 0
    if start == 0 or start % last or trial[start - 1] != last - 1 or n - start >= start // last:
        return None, n  # not a short last trial after equal ones: _trial_shape says why
    return last, start


def _table_columns(table: pa.Table) -> tuple[dict[str, NDArray[Any]], set[str]]:
    """An Arrow table's columns but the names as NumPy arrays (empty numbers as NaN) and
    the names of those with empty cells."""
    import numpy as np
    import pyarrow as pa

    out: dict[str, NDArray[Any]] = {}
    for name in table.column_names:
        col = table.column(name)
        if name == "name":
            continue
        if pa.types.is_integer(col.type) or pa.types.is_floating(col.type):
            if col.null_count:
                col = col.cast(pa.float64())  # nulls become NaN
            out[name] = col.to_numpy()
        else:
            out[name] = np.asarray(col.to_pylist(), dtype=object)
    return out, {name for name in table.column_names if table.column(name).null_count}


def _csv_header(path: Path) -> list[str] | None:
    """The column names of a CSV file (None for a Parquet or unreadable file)."""
    try:
        with path.open("rb") as fh:
            if fh.read(4) == b"PAR1":
                return None
        with path.open(newline="", encoding="utf-8") as fh:
            return next(csv.reader(fh), None)
    except (OSError, UnicodeDecodeError, csv.Error):
        return None  # read_table gives the error


def _csv_head_cells(path: Path, column: int, n: int) -> list[str]:
    """Column ``column`` of the first ``n`` data rows of a CSV file (quotes honoured)."""
    with path.open(newline="", encoding="utf-8") as fh:
        rows = csv.reader(fh)
        next(rows)
        head = itertools.islice(rows, n)
        return [row[column] if column < len(row) else "" for row in head]


def _trial_shape(
    path: Path, trial: NDArray[np.int_], agent: NDArray[np.int_], t: NDArray[np.float64]
) -> tuple[int, int, int]:
    """``(trials, samples, agents)`` of the rows, or CyberplayerError if they are not every
    agent's row of every sample of every trial, in that order, with one time base."""
    import numpy as np

    # Fast path (read time matters here): the shape the last row implies, checked by two
    # broadcast comparisons that hold only for that complete, ordered layout.
    n_trials, n_agents = int(trial[-1]) + 1, int(agent.max()) + 1
    if n_trials > 0 and n_agents > 0 and trial.size % (n_trials * n_agents) == 0:
        shape = (n_trials, trial.size // (n_trials * n_agents), n_agents)
        if (trial.reshape(n_trials, -1) == np.arange(n_trials)[:, None]).all() and (
            agent.reshape(-1, n_agents) == np.arange(n_agents)
        ).all():
            _check_time_base(path, t, shape)
            return shape
    # Otherwise say what is wrong.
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
    # Broadcast comparisons: no index arrays as long as the file (read time matters here).
    if not (
        (trial.reshape(n_trials, -1) == np.arange(n_trials)[:, None]).all()
        and (agent.reshape(-1, n_agents) == np.arange(n_agents)).all()
    ):
        raise CyberplayerError(f"{path}: rows are not in (trial, t, agent) order")
    _check_time_base(path, t, shape)
    return shape


def _check_time_base(path: Path, t: NDArray[np.float64], shape: tuple[int, int, int]) -> None:
    import numpy as np

    tt = t.reshape(shape)
    if (tt == tt[:1, :, :1]).all():  # the usual case: the same time text in every row
        return
    if not np.abs(tt - tt[:1, :, :1]).max() <= 1e-6:  # also refuses NaN times
        raise CyberplayerError(f"{path}: the agents or trials do not share one time base")
