"""``cyberplayer sweep`` with a ``[search]``: the points drawn from the spec's seed, the cells
run as Ray Tune trials under the ASHA scheduler on the private Ray, stopped cells recorded.

Budgets are tiny (3-trial trainings of 3 s trials, one assessment block of 4 trials of
10.5 s): the numbers mean nothing; what is checked is which cells exist, how each ended,
what results.csv and resume make of them, and where Ray and Tune wrote their files.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

SEARCH = """\
[grid]
seeds = [0]
targets = ["builtin"]

[search]
algorithm = "random"
samples = 4
seed = 3
metric = "closed_loop_rms_diff_sd"
mode = "min"
scheduler = "asha"
report = "rms_gap"
grace_trials = 2
reduction_factor = 2

[search.space]
lr = {low = 1e-4, high = 1e-2, log = true}
gamma = [0.9, 0.95, 0.99]

[train.set]
trial_s = 3
learning_starts = 64
buffer_size = 5000
max_trials = 3
anticipation = "fixed"

[assess]
blocks = 1
trials = 4
duration = 10.5
seed = 0
modes = "closed_loop"
"""


def test_a_search_draws_its_points_from_its_seed(tmp_path: Path) -> None:
    from cyberplayer.app.sweep import load_spec

    path = tmp_path / "s.toml"
    path.write_text(SEARCH)
    spec = load_spec(path)
    cells = spec.cells
    assert len(cells) == 4 and spec.search is not None and spec.search.scheduler == "asha"
    assert [c.id for c in load_spec(path).cells] == [c.id for c in cells]  # same spec, same
    for c in cells:
        config = c.train_config()
        lr, gamma = config.learner.lr, config.dqn.gamma
        assert 1e-4 <= lr <= 1e-2 and gamma in (0.9, 0.95, 0.99)
        assert c.id == f"builtin-lr{lr}_gamma{gamma}-s0"  # the name shows the values used
        assert lr == float(f"{lr:.4g}")
    path.write_text(SEARCH.replace("seed = 3", "seed = 4"))
    assert {c.id for c in load_spec(path).cells} != {c.id for c in cells}
    # whole-number ranges draw whole numbers within their ends
    path.write_text(SEARCH.replace("gamma = [0.9, 0.95, 0.99]", "batch_size = {low=8, high=9}"))
    sizes = {c.train_config().learner.batch_size for c in load_spec(path).cells}
    assert sizes <= {8, 9}
    # an assessment key as a search axis: each cell's assessment, not its training
    path.write_text(
        SEARCH.replace("gamma = [0.9, 0.95, 0.99]", "assess.epsilon = {low=0.0, high=0.2}")
    )
    spec = load_spec(path)
    assert spec.axes == ("train.lr", "assess.epsilon")
    for c in spec.cells:
        eps = dict(c.axes)["assess.epsilon"]
        assert 0.0 <= c.assess.epsilon == eps <= 0.2 and not any(
            "epsilon" in i for i in c.set_items
        )


@pytest.mark.parametrize(
    ("change", "words"),
    [
        (('algorithm = "random"', 'algorithm = "bohb"'), "search.algorithm 'bohb' is not one of"),
        (('scheduler = "asha"', 'scheduler = "pbt"'), "search.scheduler 'pbt' is not one of"),
        (('report = "rms_gap"', 'report = "loss"'), "search.report 'loss' is not one of"),
        (('mode = "min"', 'mode = "least"'), "search.mode 'least'"),
        (("high = 1e-2", "high = 1e-4"), "search.space.lr is an empty range"),
        (("gamma = [0.9, 0.95, 0.99]", "gamma = []"), "search.space.gamma is an empty list"),
        (("samples = 4", "samples = 0"), "search.samples must be a whole number >= 1"),
        (("gamma = [0.9, 0.95, 0.99]", "gama = [0.9]"), "gama"),
        (("[search.space]", "[grid.set]\nx = [1]\n[search.space]"), "grid.set and .search."),
        (
            ("lr = {low = 1e-4, high = 1e-2, log = true}\n", ""),
            "only 3 distinct points",
        ),
        (
            ('metric = "closed_loop_rms_diff_sd"', 'metric = "shadow_rms_diff_sd"'),
            "search.metric 'shadow_rms_diff_sd' is not a numeric column",
        ),
        (('metric = "closed_loop_rms_diff_sd"', 'metric = "status"'), "not a numeric column"),
    ],
)
def test_a_bad_search_is_one_error_line(
    tmp_path: Path, cli, change: tuple[str, str], words: str
) -> None:
    import re

    spec = tmp_path / "s.toml"
    spec.write_text(SEARCH.replace(*change))
    out = tmp_path / "out"
    r = cli("sweep", spec, "--out", out, "--no-progress")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert re.search(words, lines[0]), lines[0]
    assert not out.exists()  # nothing started


def _rows(out: Path) -> list[dict[str, str]]:
    with (out / "results.csv").open(newline="") as fh:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]


def test_a_search_with_asha_runs_on_the_private_ray_and_resumes(
    tmp_path: Path, cli, monkeypatch: pytest.MonkeyPatch
) -> None:
    pytest.importorskip("ray.tune")
    home = tmp_path / "home"  # where Ray and Tune would write ~/.ray and ~/ray_results
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    spec = tmp_path / "search.toml"
    spec.write_text(SEARCH)
    out = tmp_path / "out"
    # one worker: the cells run in id order, so which the scheduler stops is fixed
    r = cli("sweep", spec, "--out", out, "--workers", "1", "--no-progress")
    if r.returncode != 0 and "cannot start a local Ray" in r.stderr:
        pytest.skip(f"Ray cannot start here: {r.stderr.strip()}")
    assert r.returncode == 0, r.stderr
    assert "swept 4 cells (4 run now, " in r.stdout
    rows = _rows(out)
    from cyberplayer.app.sweep import load_spec

    ids = [c.id for c in load_spec(spec).cells]
    assert [row["cell"] for row in rows] == ids
    stopped = [row for row in rows if row["status"] == "stopped"]
    ran = [row for row in rows if row["status"] != "stopped"]
    assert stopped and ran, rows  # ASHA stopped some cells after a rung, not all
    for row in stopped:
        record = json.loads((out / "cells" / row["cell"] / "cell.json").read_text())
        assert record["status"] == "stopped" and record["stopped_at_trial"] == 2
        assert "stopped by the asha scheduler after training trial" in row["error"]
        assert row["closed_loop_gate"] == ""  # never assessed
        assert not (out / "cells" / row["cell"] / "assess" / "summary.json").exists()
        assert not (out / "cells" / row["cell"] / ".running").exists()
    for row in ran:  # ran to the end: the cell's folder is the single commands'
        folder = out / "cells" / row["cell"]
        assert json.loads((folder / "train" / "meta.json").read_text())["trials"] == 3
        if row["status"] == "done":
            assert (folder / "assess" / "summary.json").is_file()
            assert row["closed_loop_rms_diff_sd"] != ""
    # Tune's trials, one folder per cell, under --out/tune
    tune_dirs = {p.name for p in (out / "tune" / "run1").iterdir() if p.is_dir()}
    assert set(ids) <= tune_dirs
    meta = json.loads((out / "meta.json").read_text())
    assert meta["search"]["scheduler"] == "asha" and meta["stopped"] == len(stopped)
    done = [row for row in rows if row["status"] == "done"]
    if done:
        best = min(done, key=lambda row: float(row["closed_loop_rms_diff_sd"]))
        assert meta["search"]["best"]["cell"] == best["cell"]
    assert "Search (random, 4 points drawn from seed 3" in (out / "report.md").read_text()
    # resume: finished and stopped cells are not run again
    r = cli("sweep", spec, "--out", out, "--resume", "--no-progress")
    assert r.returncode == 0, r.stderr
    assert "swept 4 cells (0 run now, " in r.stdout
    assert _rows(out) == rows
    assert not (home / ".ray").exists() and not (home / "ray_results").exists()
