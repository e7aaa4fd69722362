"""The data dictionary (cyberplayer.io.columns): ``columns.json`` beside the tables of
every output folder, naming every column written with its unit, definition and type, and
the same in the schema metadata of every Parquet file."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cyberplayer.io import columns
from cyberplayer.io.files import atomic_output_dir, write_table


def test_simulate_csv_and_parquet(cli, codebook, tmp_path: Path) -> None:
    for fmt in ("csv", "parquet"):
        out = tmp_path / fmt
        args = ["simulate", "--duration", "2", "--trials", "2", "--out", out, "--format", fmt]
        assert cli(*args, "--no-progress").returncode == 0
        written = codebook(out)
        assert written == {
            f"trajectories.{fmt}": ["trial", "t", "agent", "name", "x", "v", "sigma_v"]
        }


def test_validate_assess_and_train(cli, codebook, tmp_path: Path) -> None:
    quick = ["--trials", "2", "--duration", "10", "--no-progress"]
    assert cli("validate", *quick, "--out", tmp_path / "v", "--format", "parquet").returncode == 0
    assert set(codebook(tmp_path / "v")) == {
        "metrics.parquet",
        "summary.parquet",
        "comparison.parquet",
    }
    assert cli("assess", *quick, "--blocks", "2", "--out", tmp_path / "a").returncode == 0
    assert set(codebook(tmp_path / "a")) == {
        "summary.csv",
        "comparison.csv",
        "blocks.csv",
        "trials.csv",
    }
    args = ["train", "--max-trials", "2", "--out", tmp_path / "t", "--no-progress"]
    assert cli(*args).returncode == 0
    assert "rms_cp_3" in codebook(tmp_path / "t")["training.csv"]


@pytest.mark.parametrize(
    "name, file_name, unit, words",
    [
        ("x", "trajectories.csv", "track units", "position"),
        ("time_lag", "metrics.csv", "s", "lag"),
        ("player", "metrics.csv", "", "role"),
        ("name", "metrics.csv", "", "name"),
        ("trial", "training-2.csv", "", "training trial"),  # a session's file
        ("rms_vt_4", "training.csv", "track units", "slot 4"),
        ("p_group_sync", "blocks.csv", "1", "group_sync"),
        ("closed_loop_phase_error_ci_lo", "results.csv", "target sd", "closed_loop"),
        ("closed_loop_phase_error_equivalent", "results.csv", "", "phase_error is equivalent"),
        ("shadow_equivalent", "results.csv", "", "all five"),
        ("shadow_gate", "results.csv", "1", "shadow blocks"),
    ],
)
def test_known_definitions(name: str, file_name: str, unit: str, words: str) -> None:
    found = columns.describe(name, file_name)
    assert found is not None and found.unit == unit and words in found.definition


def test_an_unknown_column_is_listed_without_a_definition(tmp_path: Path) -> None:
    with atomic_output_dir(tmp_path / "out") as tmp:
        write_table(tmp / "odd.csv", [["trial", "mystery"], ["0", "1"]])
        (tmp / "sub").mkdir()
        write_table(tmp / "sub" / "inner.csv", [["x"], ["0.1"]])  # a sub-folder's own
    book = json.loads((tmp_path / "out" / "columns.json").read_text())["files"]
    assert list(book) == ["odd.csv"]
    assert book["odd.csv"][1] == {"name": "mystery", "unit": None, "definition": None, "type": None}
    assert book["odd.csv"][0]["name"] == "trial" and book["odd.csv"][0]["type"] == "int64"
