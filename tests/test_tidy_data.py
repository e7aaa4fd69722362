"""Tidy tables: one CSV writer, ``summary.csv``, the fast trajectory reader, ``--format parquet``.

Each test checks a known answer: ``summary.csv`` holds exactly ``summary.json``'s figures,
awkward player names come back unchanged, :func:`read_trajectories` gives what
``pandas.read_csv`` reads, and the Parquet files hold the very table the CSV files read as.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from cyberplayer.app.live.record import Recorder
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.evaluation import plots, report
from cyberplayer.io.files import csv_rows, read_trajectories, write_table, write_trajectories

#: Names a CSV writer joining cells with commas would get wrong.
AWKWARD = ["x,y", 'say "hi"', "two\nlines", "cr\r\nlf", " lead space", "VT4"]


@pytest.fixture
def no_figures(monkeypatch: pytest.MonkeyPatch) -> None:
    """The commands without their figures (these tests are about the tables)."""
    for module in (plots, report):
        for name in (
            "plot_trial",
            "plot_metric_boxplots",
            "plot_velocity_distributions",
            "plot_equivalence",
        ):
            if hasattr(module, name):
                monkeypatch.setattr(module, name, lambda *a, **k: None)


def _trajectories(trials: int = 2, agents: int = 3, samples: int = 40) -> dict[str, Any]:
    rng = np.random.default_rng(1)
    x = rng.normal(size=(trials, agents, samples))
    sigma = rng.normal(size=x.shape)
    sigma[0, 1, 5] = np.nan  # no signature velocity at that sample: an empty cell
    return {"t": np.arange(samples) * 0.03, "x": x, "v": x / 3, "sigma_v": sigma}


def _values(table: pd.DataFrame, shape: tuple[int, int, int], name: str) -> np.ndarray:
    return table[name].to_numpy(float).reshape(shape).transpose(0, 2, 1)


# ------------------------------------------------------------------ summary.csv


def _same(where: Any, cell: Any, figure: Any) -> None:
    if figure is None:
        assert math.isnan(cell), (where, cell)
    else:
        assert cell == figure, (where, cell, figure)  # full precision: equal


def _check_summary(row: pd.Series, entry: dict[str, Any]) -> None:
    """Every figure of one summary.csv row (a player's) against its summary.json entry."""
    group, everyone = entry[row["player"]], entry.get(f"{row['player']}_all") or {}
    for col, key in (("mean", "mean"), ("sd", "sd"), ("n", "n")):
        _same(row["metric"], row[col], group[key])
        _same(row["metric"], row[f"{col}_all"], everyone.get(key))


def _check_comparison(row: pd.Series, entry: dict[str, Any], eq: dict[str, Any] | None) -> None:
    """Every figure of one comparison.csv row against its summary.json entry (exactly)."""
    for col in ("W", "p", "effect_size", "n_degenerate"):
        _same(row["metric"], row[col], entry.get(col))
    if eq is None:
        assert np.isnan(row[["diff_sd", "ci90_lo", "p_tost", "equivalent"]].to_numpy(float)).all()
        return
    for col in ("diff_sd", "p_tost", "margin"):
        _same(row["metric"], row[col], eq[col])
    _same(row["metric"], row["ci90_lo"], eq["ci90_sd"][0])
    _same(row["metric"], row["ci90_hi"], eq["ci90_sd"][1])
    _same(row["metric"], row["equivalent"], int(eq["equivalent"]))


def test_summary_csv_of_validate_holds_the_figures_of_summary_json(cli, tmp_path, no_figures):
    out = tmp_path / "val"
    r = cli("validate", "--trials", "4", "--duration", "10", "--seed", "2", "--out", out)
    assert r.returncode == 0, r.stderr
    metrics = json.loads((out / "summary.json").read_text())["metrics"]
    table = pd.read_csv(out / "summary.csv")  # no options: the obvious columns and types
    assert tuple(table.columns) == report.SUMMARY_COLUMNS
    assert table["mean"].dtype == float and table["n"].dtype == np.int64
    assert len(table) == 2 * len(metrics) and set(table["mode"]) == {"shadow"}
    assert table.set_index(["metric", "player"])["name"].loc["rms"].to_dict() == {
        "cp": "CP",
        "target": "VT4",
    }
    for _, row in table.iterrows():
        _check_summary(row, metrics[row["metric"]])
    pairs = pd.read_csv(out / "comparison.csv")  # the pair's figures, once per metric
    assert tuple(pairs.columns) == report.COMPARISON_COLUMNS
    assert list(pairs["metric"]) == list(metrics) and pairs["n_pairs"].dtype == np.int64
    for _, row in pairs.iterrows():
        entry = metrics[row["metric"]]
        _check_comparison(row, entry, entry.get("equivalence"))


def test_summary_csv_of_assess_holds_the_pooled_figures_and_equivalence(cli, tmp_path, no_figures):
    out = tmp_path / "ass"
    r = cli(
        "assess",
        "--blocks",
        "2",
        "--trials",
        "3",
        "--duration",
        "10",
        "--workers",
        "1",
        "--no-progress",
        "--out",
        out,
    )
    assert r.returncode == 0, r.stderr
    modes = json.loads((out / "summary.json").read_text())["modes"]
    table = pd.read_csv(out / "summary.csv")
    assert tuple(table.columns) == report.SUMMARY_COLUMNS
    assert len(table) == 2 * 5 * 2  # modes x paper metrics x players
    for _, row in table.iterrows():
        s = modes[row["mode"]]
        _check_summary(row, s["pooled"][row["metric"]])
        assert row["n"] == s["equivalence"][row["metric"]]["n"]  # the pairs compared
    pairs = pd.read_csv(out / "comparison.csv")
    assert len(pairs) == 2 * 5  # modes x paper metrics: once each
    for _, row in pairs.iterrows():
        s = modes[row["mode"]]
        eq = s["equivalence"][row["metric"]]
        _check_comparison(row, s["pooled"][row["metric"]], eq)
        assert row["n_pairs"] == eq["n"]


# ---------------------------------------------------------------- CSV quoting


def test_csv_rows_quotes_what_needs_it_and_only_that() -> None:
    rows = [["name", "x"], *([n, "0.5"] for n in AWKWARD), ["", None]]
    text = csv_rows(rows)
    assert text.startswith('name,x\n"x,y",0.5\n"say ""hi""",0.5\n"two\nlines",0.5\n')
    assert "\n VT4" not in text and "\nVT4,0.5\n" in text and text.endswith("\n,\n")
    back = list(csv.reader(io.StringIO(text, newline="")))
    assert back == [[c or "" for c in r] for r in rows]


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_awkward_player_names_round_trip(tmp_path, fmt) -> None:
    d = _trajectories(agents=len(AWKWARD))
    path = write_trajectories(
        tmp_path / "trajectories.csv", d["t"], d["x"], d["v"], AWKWARD, d["sigma_v"], fmt=fmt
    )
    assert path.suffix == f".{fmt}"
    back = read_trajectories(path)
    assert back["names"] == AWKWARD
    np.testing.assert_array_equal(back["x"], np.vectorize(lambda q: float(f"{q:.7g}"))(d["x"]))
    table = pd.read_csv(path) if fmt == "csv" else pd.read_parquet(path)
    assert table["name"].iloc[: len(AWKWARD)].tolist() == AWKWARD


def test_a_live_recording_quotes_awkward_names(tmp_path) -> None:
    rec = Recorder(tmp_path / "rec")
    d = _trajectories(trials=1, agents=len(AWKWARD))
    for k in range(d["x"].shape[2]):
        rec.sample(0, k, AWKWARD, d["x"][0, :, k], d["v"][0, :, k], d["sigma_v"][0, :, k])
    rec.close()
    back = read_trajectories(tmp_path / "rec" / "trajectories.csv")
    assert back["names"] == AWKWARD and back["x"].shape == (1, len(AWKWARD), 40)


# ------------------------------------------------------- reading trajectories


@pytest.fixture(scope="module")
def simulated(cli, tmp_path_factory) -> dict[str, Path]:
    """The same simulation written by ``simulate`` as CSV and as Parquet."""
    root = tmp_path_factory.mktemp("sim")
    out = {}
    for fmt in ("csv", "parquet"):
        r = cli(
            "simulate",
            "--trials",
            "3",
            "--duration",
            "8",
            "--seed",
            "4",
            "--format",
            fmt,
            "--no-progress",
            "--out",
            root / fmt,
        )
        assert r.returncode == 0, r.stderr
        out[fmt] = root / fmt / f"trajectories.{fmt}"
    return out


def test_read_trajectories_gives_what_pandas_reads(simulated) -> None:
    path = simulated["csv"]
    tr = read_trajectories(path)
    table = pd.read_csv(path)
    shape = (3, tr["t"].size, 4)
    assert len(table) == np.prod(shape) and tr["names"] == ["VT5", "VT6", "VT7", "VT4"]
    np.testing.assert_array_equal(tr["t"], table["t"].to_numpy()[: shape[1] * 4 : 4])
    for name in ("x", "v", "sigma_v"):
        np.testing.assert_array_equal(tr[name], _values(table, shape, name))


@pytest.mark.parametrize(
    ("cut", "words"),
    [
        (lambda lines: [*lines[:-1], lines[-1][:9]], "Expected 7 columns"),  # mid-row
        (lambda lines: [lines[0], *lines[3:]], "rows, not whole samples"),  # first trial cut
        (lambda lines: lines[:1], "no data rows"),
        (lambda lines: [], "empty file"),
        (lambda lines: [*lines[:2], "0,0.00,1,VT6,abc,0,0\n", *lines[3:]], "invalid value 'abc'"),
        (lambda lines: [*lines[:2], "0,0.00,1,VT6,0,0,0,9\n", *lines[3:]], "Expected 7 columns"),
    ],
)
def test_read_trajectories_refuses_a_damaged_file_in_one_line(simulated, tmp_path, cut, words):
    lines = simulated["csv"].read_text().splitlines(keepends=True)
    path = tmp_path / "trajectories.csv"
    path.write_text("".join(cut(lines)))
    with pytest.raises(CyberplayerError, match=words) as info:
        read_trajectories(path)
    assert "\n" not in str(info.value)


def test_a_file_cut_in_its_last_trial_reads_as_its_complete_trials(simulated, tmp_path) -> None:
    lines = simulated["csv"].read_text().splitlines(keepends=True)
    path = tmp_path / "trajectories.csv"
    path.write_text("".join(lines[:-2]))  # the third trial cut mid-sample
    whole = read_trajectories(simulated["csv"])
    cut = read_trajectories(path)
    assert cut["cut_trial"] == 2 and whole["cut_trial"] is None
    np.testing.assert_array_equal(cut["x"], whole["x"][:2])


def test_read_trajectories_refuses_a_parquet_file_cut_short(simulated, tmp_path) -> None:
    path = tmp_path / "trajectories.parquet"
    path.write_bytes(simulated["parquet"].read_bytes()[:-100])
    with pytest.raises(CyberplayerError, match="Parquet file") as info:
        read_trajectories(path)
    assert "\n" not in str(info.value)


# ------------------------------------------------------------------- Parquet


def test_simulate_parquet_reads_back_equal_to_the_csv(simulated) -> None:
    csv_table, parquet_table = pd.read_csv(simulated["csv"]), pd.read_parquet(simulated["parquet"])
    pd.testing.assert_frame_equal(parquet_table, csv_table)  # columns, dtypes, values
    a, b = read_trajectories(simulated["csv"]), read_trajectories(simulated["parquet"])
    assert a["names"] == b["names"]
    for name in ("t", "x", "v", "sigma_v"):
        np.testing.assert_array_equal(a[name], b[name])
    meta = json.loads((simulated["parquet"].parent / "meta.json").read_text())
    assert meta["files"]["trajectories"] == "trajectories.parquet"
    assert not (simulated["parquet"].parent / "trajectories.csv").exists()


def test_validate_parquet_reads_back_equal_to_the_csv(cli, tmp_path, no_figures) -> None:
    for fmt in ("csv", "parquet"):
        r = cli(
            "validate",
            "--trials",
            "3",
            "--duration",
            "10",
            "--seed",
            "1",
            "--format",
            fmt,
            "--out",
            tmp_path / fmt,
        )
        assert r.returncode == 0, r.stderr
    for table in ("metrics", "summary"):
        assert not (tmp_path / "parquet" / f"{table}.csv").exists()
        pd.testing.assert_frame_equal(
            pd.read_parquet(tmp_path / "parquet" / f"{table}.parquet"),
            pd.read_csv(tmp_path / "csv" / f"{table}.csv"),
        )


def test_a_live_recording_in_parquet_equals_the_csv_one(tmp_path) -> None:
    d = _trajectories(trials=2, agents=3)
    names = ["H0", "CP0", "VT4"]
    for fmt in ("csv", "parquet"):
        rec = Recorder(tmp_path / fmt, fmt)
        for trial in range(2):
            for k in range(d["x"].shape[2]):
                rec.sample(
                    trial,
                    k,
                    names,
                    d["x"][trial, :, k],
                    d["v"][trial, :, k],
                    d["sigma_v"][trial, :, k],
                )
            rec.sync()  # end of a trial: the Parquet file holds every trial so far
            if fmt == "parquet":
                assert read_trajectories(tmp_path / fmt / "trajectories.parquet")["x"].shape == (
                    trial + 1,
                    3,
                    40,
                )
        rec.close()
    assert sorted(p.name for p in (tmp_path / "parquet").iterdir()) == [
        "columns.json",
        "trajectories.parquet",
    ]
    pd.testing.assert_frame_equal(
        pd.read_parquet(tmp_path / "parquet" / "trajectories.parquet"),
        pd.read_csv(tmp_path / "csv" / "trajectories.csv"),
    )


def test_a_failed_parquet_write_leaves_nothing(tmp_path, monkeypatch) -> None:
    import pyarrow.parquet as pq

    def fail(table: Any, where: Any, **kw: Any) -> None:
        Path(where).write_bytes(b"PAR1 half a file")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pq, "write_table", fail)
    with pytest.raises(OSError, match="No space"):
        write_table(tmp_path / "t.csv", [["a", "b"], ["1", "x"]], fmt="parquet")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--format", "xlsx"],
        ["validate", "--format", "json"],
        ["serve", "--format", "hdf5"],
        ["serve", "--format", "parquet", "--no-record"],  # nothing to record
    ],
)
def test_a_bad_format_is_one_line_exit_2(cli, tmp_path, argv) -> None:
    r = cli(*argv, *(["--out", tmp_path / "out"] if argv[0] != "serve" else []))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and r.stderr.startswith("error:")
    assert "format" in r.stderr and not (tmp_path / "out").exists()
