"""Reading ``.npz`` archives whose every array header is checked before anything is read.

An ``.npz`` file is a ZIP archive of ``.npy`` entries; each entry's header promises a
dtype and a shape. A damaged or hostile file can promise tens of GiB in a few bytes, or
hold Python objects, and ``np.load`` would allocate (or unpickle) before any check. Here
each entry's header is read first and must keep its promise: a plain numeric, boolean or
text dtype, a shape whose bytes are exactly what the entry holds, and a total that fits
in memory (:func:`cyberplayer.core.limits.require_memory`).
"""

from __future__ import annotations

import math
import os
import zipfile
from pathlib import Path
from typing import IO, Any

import numpy as np

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.core.limits import human_bytes, require_memory

__all__ = ["check_npz_headers", "load_npz"]

_HEADER_READERS = {
    (1, 0): np.lib.format.read_array_header_1_0,
    (2, 0): np.lib.format.read_array_header_2_0,
}


def _entry_header(fh: IO[bytes], where: str) -> tuple[tuple[int, ...], np.dtype[Any], int]:
    """(shape, dtype, header length in bytes) of one ``.npy`` stream."""
    try:
        version = np.lib.format.read_magic(fh)
        reader = _HEADER_READERS.get(version)
        if reader is None:
            raise CyberplayerError(f"{where}: unsupported .npy format version {version}")
        shape, _, dtype = reader(fh)
    except CyberplayerError:
        raise
    except (ValueError, EOFError, OSError, SyntaxError, TypeError) as exc:
        reason = str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__
        raise CyberplayerError(f"{where}: not a readable .npy header ({reason})") from None
    return tuple(int(s) for s in shape), dtype, fh.tell()


def check_npz_headers(path: str | os.PathLike[str]) -> dict[str, tuple[tuple[int, ...], str]]:
    """Every entry's ``(shape, dtype string)`` from its header, each checked; raise
    :class:`CyberplayerError` naming the file and entry otherwise.

    Refused: an entry that is not ``.npy``, a header that cannot be read, a dtype holding
    Python objects (or a structured one), a shape whose bytes differ from the entry's
    size, and a total beyond the memory a run may use.
    """
    p = Path(path)
    out: dict[str, tuple[tuple[int, ...], str]] = {}
    total = 0
    try:
        with zipfile.ZipFile(p) as zf:
            for info in zf.infolist():
                name = info.filename
                where = f"{p}: entry {name.removesuffix('.npy')!r}"
                if not name.endswith(".npy"):
                    raise CyberplayerError(f"{where} is not a .npy array")
                with zf.open(info) as fh:
                    shape, dtype, head = _entry_header(fh, where)
                if dtype.hasobject or dtype.fields is not None or dtype.kind not in "biufcSUM":
                    raise CyberplayerError(f"{where} has unsupported dtype {dtype.str!r}")
                nbytes = math.prod(shape) * dtype.itemsize
                if head + nbytes != info.file_size:
                    raise CyberplayerError(
                        f"{where}: its header promises shape {shape} of {dtype.str} "
                        f"({human_bytes(nbytes)}), the entry holds "
                        f"{human_bytes(max(info.file_size - head, 0))}"
                    )
                total += nbytes
                out[name.removesuffix(".npy")] = (shape, dtype.str)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError) as exc:
        reason = str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__
        raise CyberplayerError(f"{p}: not a readable .npz file ({reason})") from None
    require_memory(2.0 * total, f"{p}: its arrays")
    return out


def load_npz(path: str | os.PathLike[str]) -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` file, read eagerly (no pickles) after
    :func:`check_npz_headers`; a one-line error naming the file otherwise."""
    p = Path(path)
    check_npz_headers(p)
    try:
        with np.load(p, allow_pickle=False) as npz:
            if not isinstance(npz, np.lib.npyio.NpzFile):  # pragma: no cover - checked above
                raise CyberplayerError(f"{p}: not an .npz archive")
            return {k: npz[k] for k in npz.files}
    except CyberplayerError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        reason = str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__
        raise CyberplayerError(f"{p}: not a readable .npz file ({reason})") from None
