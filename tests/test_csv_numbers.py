"""The one-pass CSV number parser behind read_trajectories: exact conversions (bit for bit
what Python's float() gives), and a refusal (None, so that Arrow reads the file) for
everything outside the plain subset it handles."""

from __future__ import annotations

import numpy as np
import pytest

from cyberplayer.io import csv_numbers
from cyberplayer.io.csv_numbers import FLOAT, INT, parse_columns
from cyberplayer.io.files import TRAJECTORY_COLUMNS, read_trajectories, write_trajectories

HEADER = ["i", "name", "a", "b"]
KINDS = {"i": INT, "a": FLOAT, "b": FLOAT}


def _file(tmp_path, lines, newline="\n", end="\n"):
    path = tmp_path / "t.csv"
    path.write_bytes((newline.join([",".join(HEADER), *lines]) + end).encode())
    return path


def test_numbers_are_converted_bit_for_bit_as_float_does(tmp_path) -> None:
    rng = np.random.default_rng(3)
    all_formats = ("%.7g", "%.2f", "%.15g", "%.10e")
    groups = [  # (values, formats): what the package writes and more, inside the fast path
        (rng.normal(0, 1, 3000), all_formats),
        (rng.normal(0, 1e9, 1000), all_formats),
        (rng.normal(0, 1e-6, 1000), ("%.7g", "%.10e")),
        (10.0 ** rng.uniform(-6, 6, 1000), ("%.7g", "%.10e")),
        (np.array([0.0, -0.0, 1.0, 0.1, 0.3, 1e22, 1e-22]), ("%.7g",)),
    ]
    texts = [fmt % v for values, formats in groups for v in values for fmt in formats]
    texts += [
        "+1.5",
        "-.5",
        "5.",
        "007",
        "1E3",
        "2e+05",
        "3e-0",
        "0.000000000000000001",
        "0.0000000000000000012345e10",
        "-000000000000000000000012.5e-1",
    ]
    lines = [f"{k},n{k},{s},{s}" for k, s in enumerate(texts)]
    cols = parse_columns(_file(tmp_path, lines), HEADER, KINDS)
    assert cols is not None, "all these are inside the simple subset"
    expected = np.array([float(s) for s in texts])
    got = cols["a"]
    minus_zero = texts.index("-0")
    assert got[minus_zero] == 0.0 and np.signbit(got[minus_zero])
    assert np.array_equal(got.view(np.int64), expected.view(np.int64))
    assert np.array_equal(cols["b"], got)
    assert np.array_equal(cols["i"], np.arange(len(texts)))


@pytest.mark.parametrize(
    "cell",
    [
        '"1"',
        "nan",
        "inf",
        "-inf",
        "1e",
        "-",
        ".",
        "+",
        "1.2.3",
        "1x",
        "12345678901234567890",
        "9007199254740993",
        "1e23",
        "1e-23",
        "0x10",
        " 1",
        "1234567890123456789e-5",
    ],
)
def test_anything_outside_the_plain_subset_is_left_to_arrow(tmp_path, cell) -> None:
    lines = ["0,a,1.5,2", f"1,b,{cell},2", "2,c,3,4"]
    assert parse_columns(_file(tmp_path, lines), HEADER, KINDS) is None


@pytest.mark.parametrize(
    "lines",
    [
        ["0,a,1,2", "1,b,1,2,3"],  # a cell too many
        ["0,a,1,2", "1,b,1"],  # a cell missing
        ["0,a,1,2", ",b,1,2"],  # an empty integer
        ["0,a,1,2", "1.5,b,1,2"],  # a fraction in an integer column
        ['0,"a,b",1,2'],  # a quoted name (may hold a comma)
        ["0,a,1,2", ""],  # an empty line
    ],
)
def test_malformed_rows_are_left_to_arrow(tmp_path, lines) -> None:
    assert parse_columns(_file(tmp_path, lines), HEADER, KINDS) is None


def test_a_different_header_or_no_rows_is_left_to_arrow(tmp_path) -> None:
    path = _file(tmp_path, ["0,a,1,2"])
    assert parse_columns(path, ["i", "name", "a", "c"], KINDS) is None
    assert parse_columns(_file(tmp_path, [], end=""), HEADER, KINDS) is None


@pytest.mark.parametrize(("newline", "end"), [("\n", "\n"), ("\r\n", "\r\n"), ("\n", "")])
def test_line_endings_and_a_last_line_without_newline(tmp_path, newline, end) -> None:
    path = _file(tmp_path, ["0,a,1.25,", "1,b,-2,3e-3"], newline, end)
    cols = parse_columns(path, HEADER, KINDS)
    assert cols is not None
    assert cols["i"].tolist() == [0, 1]
    assert cols["a"].tolist() == [1.25, -2.0]
    assert np.isnan(cols["b"][0]) and cols["b"][1] == 0.003  # an empty cell is NaN


def test_the_chunks_of_several_threads_join_into_the_same_columns(tmp_path, monkeypatch):
    lines = [f"{k},n,{k / 7:.7g},{-k}" for k in range(5000)]
    path = _file(tmp_path, lines)
    one = parse_columns(path, HEADER, KINDS)
    monkeypatch.setattr(csv_numbers, "_THREADS", 7)
    assert len(csv_numbers._chunks(csv_numbers._read_bytes(path), 8, 7)) == 7
    seven = parse_columns(path, HEADER, KINDS)
    assert one is not None and seven is not None
    for name in KINDS:
        assert np.array_equal(one[name], seven[name])
    assert seven["a"][4999] == float(f"{4999 / 7:.7g}")


def test_read_trajectories_gives_the_same_arrays_through_either_reader(tmp_path) -> None:
    """A file the fast parser reads and the same file with one quoted name (which sends it
    to Arrow) read back to identical arrays."""
    rng = np.random.default_rng(0)
    t = np.arange(50) * 0.03
    x, v, sv = (rng.normal(0, 0.2, (3, 4, 50)) for _ in range(3))
    sv[:, 2] = np.nan
    plain = write_trajectories(tmp_path / "plain", t, x, v, ["A", "B", "CP", "D"], sv)
    quoted = write_trajectories(tmp_path / "quoted", t, x, v, ["A", "B,2", "CP", "D"], sv)
    assert parse_columns(plain, list(TRAJECTORY_COLUMNS), {"t": FLOAT}) is not None
    assert parse_columns(quoted, list(TRAJECTORY_COLUMNS), {"t": FLOAT}) is None
    a, b = read_trajectories(plain), read_trajectories(quoted)
    assert b["names"] == ["A", "B,2", "CP", "D"]
    for key in ("t", "x", "v", "sigma_v"):
        assert np.array_equal(a[key], b[key], equal_nan=True)
    assert np.array_equal(a["x"], np.array([float(f"{e:.7g}") for e in x.ravel()]).reshape(x.shape))
