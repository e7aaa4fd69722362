"""File helpers of the signature layer: MAT and ``.npz`` reading with one-line errors.

Every problem with a user's file becomes a :class:`~cyberplayer.core.errors.CyberplayerError`
whose message starts with the file name and says what is wrong.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import scipy.io

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.io.arrays import load_npz

__all__ = [
    "NPZ_FORMAT_VERSION",
    "is_npz",
    "npz_kind",
    "read_mat",
    "read_npz",
    "real_array",
    "require_file",
    "write_npz",
]

#: Version of the ``.npz`` layout written by :func:`write_npz`.
NPZ_FORMAT_VERSION: int = 1

_ZIP_MAGIC = b"PK\x03\x04"


def require_file(path: str | os.PathLike[str]) -> Path:
    """Return ``path`` as a :class:`~pathlib.Path`, or raise if it is not a readable file."""
    p = Path(path)
    if not p.exists():
        raise CyberplayerError(f"{p}: no such file")
    if not p.is_file():
        raise CyberplayerError(f"{p}: not a regular file")
    return p


def read_mat(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a MATLAB v5 file as the original data are read (structs as attribute objects).

    Returns the variables without MATLAB's ``__header__``-style entries.
    """
    p = require_file(path)
    try:
        data = scipy.io.loadmat(p, squeeze_me=True, struct_as_record=False)
    except Exception as exc:  # scipy raises many types for corrupt input; report any one line.
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise CyberplayerError(f"{p}: not a readable MAT file ({reason})") from exc
    return {k: v for k, v in data.items() if not k.startswith("__")}


def real_array(value: Any, what: str) -> np.ndarray:
    """``value`` as float64 values, refusing complex numbers (NumPy would warn and drop
    their imaginary part) and anything not numeric: one line naming ``what``."""
    a = np.asarray(value)
    if np.iscomplexobj(a) or (a.dtype == object and any(isinstance(e, complex) for e in a.flat)):
        raise CyberplayerError(f"{what} holds complex numbers; expected real numbers")
    try:
        return np.asarray(a, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CyberplayerError(f"{what} is not numeric ({exc})") from None


def is_npz(path: str | os.PathLike[str]) -> bool:
    """Whether ``path`` starts like a ZIP archive (the container of ``.npz`` files)."""
    with open(require_file(path), "rb") as fh:
        return fh.read(4) == _ZIP_MAGIC


def write_npz(path: str | os.PathLike[str], kind: str, **arrays: Any) -> Path:
    """Write a compressed ``.npz`` tagged with ``kind`` and the format version.

    The file is written exactly at ``path`` (no ``.npz`` suffix is appended).
    """
    p = Path(path)
    payload: dict[str, Any] = {k: np.asarray(v) for k, v in arrays.items()}
    payload["kind"] = np.asarray(kind)
    payload["format_version"] = np.asarray(NPZ_FORMAT_VERSION)
    with open(p, "wb") as fh:
        np.savez_compressed(fh, **payload)
    return p


def npz_kind(path: str | os.PathLike[str]) -> str:
    """The ``kind`` tag of a signature ``.npz`` file (``"markov"``, ``"recorded"``, ...)."""
    return str(read_npz(path, kind=None)["kind"])


def read_npz(
    path: str | os.PathLike[str], kind: str | None, required: tuple[str, ...] = ()
) -> dict[str, np.ndarray]:
    """Read a signature ``.npz`` written by :func:`write_npz`.

    Parameters
    ----------
    path : path-like
        The file.
    kind : str or None
        Expected ``kind`` tag; ``None`` accepts any.
    required : tuple of str
        Arrays that must be present.

    Returns
    -------
    dict of str to ndarray
        All arrays, loaded eagerly (no pickles are allowed).
    """
    p = require_file(path)
    with open(p, "rb") as fh:
        if fh.read(6) == b"\x93NUMPY":
            raise CyberplayerError(f"{p}: not a signature .npz file (a bare .npy array)")
    data = load_npz(p)  # every entry's header checked before it is read
    if "kind" not in data:
        raise CyberplayerError(f"{p}: not a signature .npz file (no 'kind' entry)")
    found = str(data["kind"])
    if kind is not None and found != kind:
        raise CyberplayerError(f"{p}: holds a {found!r} signature, expected {kind!r}")
    version = npz_scalar(data, "format_version", -1, int, p)
    if version > NPZ_FORMAT_VERSION:
        raise CyberplayerError(
            f"{p}: format version {version} is newer than this library's {NPZ_FORMAT_VERSION}"
        )
    missing = [k for k in required if k not in data]
    if missing:
        raise CyberplayerError(f"{p}: missing entries {', '.join(missing)}")
    return data


def npz_scalar(
    data: dict[str, Any],
    key: str,
    default: Any,
    kind: type,
    where: str | os.PathLike[str] | None = None,
) -> Any:
    """The entry ``key`` of a loaded ``.npz`` as one ``kind`` (``int``, ``float``, ``bool``
    or ``str``), ``default`` when absent; a one-line error for an array of several values,
    a complex number, a string where a number belongs or a fraction where a whole number
    does (``filter_order = 2.7`` is not truncated). The range is the signature's to check.
    ``where`` (a file name) opens the message."""
    if key not in data:
        return default
    a = np.asarray(data[key])
    bad = (
        "" if where is None else f"{where}: "
    ) + f"entry {key!r} must be one {kind.__name__}, got "
    if a.ndim != 0:
        raise CyberplayerError(bad + f"an array of shape {a.shape}")
    if kind is str:
        if a.dtype.kind != "U":
            raise CyberplayerError(bad + f"a {a.dtype} value")
        return str(a)
    if a.dtype.kind not in ("b", "i", "u", "f") or (kind is not float and a.dtype.kind == "f"):
        if not (a.dtype.kind == "f" and kind is int and float(a).is_integer()):
            raise CyberplayerError(bad + f"{a.item()!r}"[:80])
    if kind is bool:
        return bool(a)
    return kind(a.item())
