"""A one-pass parser for the plain numeric CSV files the package writes.

``read_trajectories`` must be at least as fast as ``pandas.read_csv``; Arrow's C++ reader
tokenises and converts every column in general form and comes out at about pandas' speed.
The files written by :func:`cyberplayer.io.files.write_trajectories` are much simpler than
general CSV: unquoted decimal numbers (``%.7g``, ``%.2f``, integers), empty cells for
missing values, a text column nobody needs past its first rows. This module parses exactly
that subset in one pass over the bytes (Numba, one thread per core) and gives up, returning
``None``, on anything else (a quote, ``nan``/``inf`` text, a number whose digits exceed
``2**53`` or with a large exponent, a row with the wrong number of cells). The caller
then falls back on Arrow, which handles every case and gives the error messages.

Numbers are converted exactly as ``strtod`` converts them: a decimal whose digits form an
integer ``m <= 2**53`` is ``m`` times ``10**e``; with ``|e| <= 22`` both are exactly
representable, and one IEEE multiplication or division of two exact doubles is
correctly rounded (Clinger's fast path). Anything outside that path is left to Arrow.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numba
import numpy as np
from numpy.typing import NDArray

#: Column kinds of :func:`parse_columns`.
SKIP, INT, FLOAT = 0, 1, 2

_COMMA, _NL, _CR, _QUOTE = 44, 10, 13, 34
_MINUS, _PLUS, _DOT, _ZERO, _E, _e = 45, 43, 46, 48, 69, 101
_POW10 = np.array([10.0**k for k in range(23)])  # exact doubles for k <= 22
#: Threads that parse one file (plain threads: the kernels release the GIL, so no Numba
#: threading layer, which could not be called from several threads at once).
_THREADS = min(4, os.cpu_count() or 1)


# The helpers are inlined into the kernel by Numba (inline="always"); left as calls, or
# returning more than a couple of values, they made the kernel 1.5-3x slower (measured).
@numba.njit(cache=True, nogil=True, inline="always")
def _skip(buf: NDArray[np.uint8], i: int) -> int:
    """The index of the comma or newline that ends the text cell at ``buf[i]``, or -1 at
    a quote (a quoted cell may hold commas and newlines: the general reader's case)."""
    ch = buf[i]
    while ch != 44 and ch != 10:
        if ch == 34:
            return -1
        i += 1
        ch = buf[i]
    return i


@numba.njit(cache=True, nogil=True, inline="always")
def _exponent(buf: NDArray[np.uint8], i: int) -> tuple[int, int]:
    """The index after the exponent digits from ``buf[i]`` on (sign included, at most 5
    digits) and the exponent; the index is -1 when there are no digits."""
    ch = buf[i]
    neg = ch == 45
    if neg or ch == 43:
        i += 1
        ch = buf[i]
    e = 0
    start = i
    while 48 <= ch <= 57 and i - start < 6:
        e = e * 10 + (ch - 48)
        i += 1
        ch = buf[i]
    return (i if i > start else -1), (-e if neg else e)


@numba.njit(cache=True, nogil=True)
def _significant(buf: NDArray[np.uint8], start: int, end: int) -> int:
    """Significant digits of the number text ``buf[start:end]`` (the rare path of numbers
    with many digits: they may still be exact if most are leading zeros)."""
    count = 0
    for i in range(start, end):
        if 48 <= buf[i] <= 57 and (count > 0 or buf[i] != 48):
            count += 1
    return count


@numba.njit(cache=True, nogil=True)
def _parse(
    buf: NDArray[np.uint8],
    start: int,
    end: int,
    kinds: NDArray[np.int64],
    slots: NDArray[np.int64],
    floats: NDArray[np.float64],
    ints: NDArray[np.int64],
    pow10: NDArray[np.float64],
) -> int:
    """Parse the lines of ``buf[start:end]`` (whole lines; ``buf[end - 1]`` is a newline)
    into the rows of ``floats`` / ``ints`` (one row per line, ``slots[c]`` the column of
    cell ``c`` in its array; rows, not columns, so that one line's writes are adjacent).
    Returns the number of lines, or -1 if the text leaves the simple subset (the caller
    then reads the file another way). Every scan stops at the newline that ends each line,
    so no bounds checks are needed."""
    i = start
    row = 0
    while i < end:
        if row == floats.shape[0]:
            return -1
        for c in range(kinds.size):
            kind = kinds[c]
            if kind == 0:  # a cell nobody needs
                i = _skip(buf, i)
                if i < 0:
                    return -1
            else:  # [sign] digits [. digits] [e [sign] digits], or empty
                cell_start = i
                ch = buf[i]
                neg = ch == 45
                if neg or ch == 43:
                    i += 1
                    ch = buf[i]
                digits_start = i
                m = 0
                while 48 <= ch <= 57:
                    m = m * 10 + (ch - 48)
                    i += 1
                    ch = buf[i]
                seen = i - digits_start
                exp10 = 0
                if ch == 46:
                    if kind == 1:
                        return -1
                    i += 1
                    ch = buf[i]
                    frac_start = i
                    while 48 <= ch <= 57:
                        m = m * 10 + (ch - 48)
                        i += 1
                        ch = buf[i]
                    seen += i - frac_start
                    exp10 = frac_start - i
                if seen == 0:  # an empty cell; or a bare sign or point, nan, inf, ...
                    if i != cell_start or kind == 1:
                        return -1
                    floats[row, slots[c]] = np.nan
                else:
                    if m > 9_007_199_254_740_992 or (  # 2**53: m not exact (or overflowed)
                        seen > 18 and _significant(buf, digits_start, i) > 18
                    ):
                        return -1
                    if ch == 69 or ch == 101:
                        if kind == 1:
                            return -1
                        i, e = _exponent(buf, i + 1)
                        if i < 0:
                            return -1
                        exp10 += e
                    if kind == 1:
                        ints[row, slots[c]] = -m if neg else m
                    elif -22 <= exp10 <= 22:  # one correctly rounded operation, exact inputs
                        val = m / pow10[-exp10] if exp10 < 0 else m * pow10[exp10]
                        floats[row, slots[c]] = -val if neg else val
                    else:
                        return -1
            # the cell must end here: a comma between cells, a line end after the last
            ch = buf[i]
            if c == kinds.size - 1:
                if ch == 13:
                    i += 1
                    ch = buf[i]
                if ch != 10:
                    return -1
            elif ch != 44:
                return -1
            i += 1
        row += 1
    return row


@numba.njit(cache=True, nogil=True)
def _count_lines(buf: NDArray[np.uint8], start: int, end: int) -> int:
    """Newlines in ``buf[start:end]`` (written so that it vectorises: 4 ms for 22 MB)."""
    count = 0
    part = buf[start:end]
    for i in range(part.size):
        count += part[i] == 10
    return count


def _read_bytes(path: str | Path) -> NDArray[np.uint8]:
    """The file's bytes, ending with a newline (one is added after a last line without)."""
    with open(path, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        buf = np.empty(size + 1, dtype=np.uint8)
        got = fh.readinto(buf.data[:size])
    buf = buf[: got + 1]
    if got and buf[got - 1] == _NL:
        return buf[:got]
    buf[got] = _NL
    return buf


def _chunks(buf: NDArray[np.uint8], start: int, parts: int) -> list[tuple[int, int]]:
    """``parts`` (or fewer) ranges of whole lines covering ``buf[start:]``."""
    edges = [start]
    for k in range(1, parts):
        cut = max(edges[-1], start + (buf.size - start) * k // parts)
        nl = bytes(buf[cut : cut + 65536]).find(b"\n")
        if nl < 0:
            break
        edges.append(cut + nl + 1)
    edges.append(buf.size)
    return [(a, b) for a, b in itertools.pairwise(edges) if b > a]


def parse_columns(
    path: str | Path, header: Sequence[str], kinds: dict[str, int]
) -> dict[str, NDArray[np.float64] | NDArray[np.int64]] | None:
    """The columns of a simple numeric CSV file, or ``None`` if it is not one.

    Parameters
    ----------
    path : path
        A CSV file whose first line is ``header`` (comma-separated, no quotes).
    header : sequence of str
        Its column names, in order.
    kinds : dict
        ``INT`` or ``FLOAT`` for the columns wanted; all others are skipped.

    Returns
    -------
    dict or None
        One array per wanted column (``int64`` or ``float64``; empty float cells are NaN),
        or ``None`` when the file leaves the simple subset (see the module's docstring).
    """
    buf = _read_bytes(path)
    first = bytes(buf[:65536]).find(b"\n")
    if first < 0 or first + 1 >= buf.size:
        return None  # no data row at all (or a huge header): the general reader decides
    names = bytes(buf[:first]).rstrip(b"\r").decode("utf-8", "replace").split(",")
    if names != list(header) or len(set(names)) != len(names):
        return None
    col_kinds = np.array([kinds.get(name, SKIP) for name in header], dtype=np.int64)
    slots = np.zeros(col_kinds.size, dtype=np.int64)
    for kind in (INT, FLOAT):
        where = col_kinds == kind
        slots[where] = np.arange(int(where.sum()))
    chunks = _chunks(buf, first + 1, _THREADS)
    with ThreadPoolExecutor(len(chunks)) as pool:  # the kernels release the GIL
        counts = list(pool.map(lambda ab: _count_lines(buf, *ab), chunks))
        offsets = np.concatenate([[0], np.cumsum(counts)]).tolist()
        n_rows = offsets[-1]
        floats = np.empty((n_rows, int((col_kinds == FLOAT).sum())), np.float64)
        ints = np.empty((n_rows, int((col_kinds == INT).sum())), np.int64)

        def parse(k: int) -> bool:
            lo, hi = offsets[k], offsets[k + 1]
            got = _parse(buf, *chunks[k], col_kinds, slots, floats[lo:hi], ints[lo:hi], _POW10)
            return bool(got == hi - lo)

        if not all(pool.map(parse, range(len(chunks)))):
            return None
    out: dict[str, NDArray[np.float64] | NDArray[np.int64]] = {}
    for name, kind, slot in zip(header, col_kinds.tolist(), slots.tolist(), strict=True):
        if kind == FLOAT:
            out[name] = floats[:, slot]
        elif kind == INT:
            out[name] = ints[:, slot]
    return out
