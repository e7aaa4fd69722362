"""``cyberplayer study analyse``: a tiny pilot recording (two synthetic participants over the
real server, a solo trial and a group trial), analysed per participant; known answers and
the refusals."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("starlette")
pytest.importorskip("uvicorn")
pytest.importorskip("websockets")

from cyberplayer.app.live.pilot import parse_participants, pilot
from cyberplayer.pipelines.study import METRIC_COLUMNS

PROTOCOL = """
name = "study-test"
seed = 3
countdown = 0.1
consent = "I agree."
[[rooms]]
name = "a"
participants = ["S01", "S02"]
[[seats]]
kind = "human"
[[seats]]
kind = "human"
[[seats]]
kind = "vt"
preset = 5
[[seats]]
kind = "vt"
preset = 6
[[blocks]]
order = "fixed"
break = 0.2
conditions = [
    {topology = "complete", duration = 1.5, visibility = "none"},
    {topology = "complete", duration = 10.0},
]
"""

#: A study in which the participant only ever plays alone.
SOLO = """
name = "solo-test"
seed = 4
countdown = 0.1
consent = "I agree."
[[rooms]]
name = "b"
participants = ["S09"]
[[seats]]
kind = "human"
[[seats]]
kind = "vt"
preset = 5
[[blocks]]
order = "fixed"
conditions = [{topology = "complete", duration = 1.5, visibility = "none"}]
"""

#: A small search, so that a fit takes a second or two (the estimator is fit-vt's).
BUDGET = [
    "--set",
    "fit.replays=4",
    "--set",
    "fit.first_design=8",
    "--set",
    "fit.round_design=4",
    "--set",
    "fit.rounds=1",
]


@pytest.fixture(scope="module")
def recordings(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("study")
    (root / "p.toml").write_text(PROTOCOL)
    (root / "solo.toml").write_text(SOLO)
    run = pilot(root / "p.toml", parse_participants("VT4,VT6"), root / "rec", delay_s=0.05)
    assert run.complete
    solo = pilot(root / "solo.toml", parse_participants("VT4"), root / "solo", delay_s=0.05)
    assert solo.complete
    return root


@pytest.fixture(scope="module")
def analysed(recordings: Path, cli) -> Path:
    out = recordings / "analysis"
    res = cli("study", "analyse", recordings / "rec", "--out", out, *BUDGET, "--no-progress")
    assert res.returncode == 0, res.stderr
    assert "S01 (room a, seat 0)" in res.stdout
    return out


def test_every_participant_is_found_and_written(analysed: Path, codebook) -> None:
    study = json.loads((analysed / "study.json").read_text())
    assert [p["participant"] for p in study["participants"]] == ["S01", "S02"]
    assert [p["seat"] for p in study["participants"]] == [0, 1]
    assert study["seed"] == 0 and study["fit_budget"]["replays"] == 4
    assert "numpy" in study["provenance"] and "invocation" in study["provenance"]
    assert codebook(analysed) == {"recorded_metrics.csv": list(METRIC_COLUMNS)}
    for pid in ("S01", "S02"):
        folder = analysed / "participants" / pid
        assert {p.name for p in folder.iterdir()} == {
            "vt.json",
            "signature.npz",
            "candidates.csv",
            "profile.png",
            "columns.json",
            "report.md",
            "trial.png",
        }
        vt = json.loads((folder / "vt.json").read_text())
        assert vt["participant"] == pid and vt["trials"] == {"solo": 1, "group": 1, "left_out": []}
        assert vt["signature_from"] == "solo trials"
        page = (folder / "report.md").read_text()
        assert f"# Participant {pid}" in page and "| theta_s/theta_p |" in page
        assert "](trial.png)" in page and "visibility=neighbours | 1 |" in page
    report = (analysed / "report.md").read_text()
    assert "[S01](participants/S01/report.md)" in report
    assert "[S02](participants/S02/report.md)" in report


def test_the_fit_is_fit_vts_own(analysed: Path, recordings: Path, tmp_path: Path) -> None:
    """Same estimator, same seed, same budget: the same candidates and estimates."""
    from cyberplayer.pipelines.vt_fitting import fit_participant

    budget = {"replays": 4, "first_design": 8, "round_design": 4, "rounds": 1}
    direct = fit_participant(
        recordings / "rec" / "a", "S02", tmp_path / "fit", progress=False, budget=budget
    )
    got = json.loads((analysed / "participants" / "S02" / "vt.json").read_text())
    for k in ("omega", "theta_s", "theta_v"):
        assert got[k] == direct[k]
    assert (tmp_path / "fit" / "candidates.csv").read_text() == (
        analysed / "participants" / "S02" / "candidates.csv"
    ).read_text()


def test_a_trials_metrics_recomputed_from_the_recording(analysed: Path, recordings: Path) -> None:
    rows = pd.read_csv(analysed / "recorded_metrics.csv")
    assert list(rows.participant) == ["S01", "S02"] and list(rows.trial) == [1, 1]
    assert set(rows.n_neighbours) == {3} and list(rows.room) == ["a", "a"]
    # S01's group trial: seat 0 against the mean of seats 1, 2 and 3 (a complete graph)
    traj = pd.read_csv(recordings / "rec" / "a" / "trajectories.csv")
    trial = traj[traj.trial == 1].sort_values(["t", "agent"])
    x = trial.x.to_numpy().reshape(-1, 4).T
    rms = float(np.sqrt(np.mean((x[0] - (x[1] + x[2] + x[3]) / 3) ** 2)))
    assert rows.rms[0] == pytest.approx(rms, rel=1e-5)
    # the server's own summary of the trial gives the same RMS and lag for each seat
    summary = json.loads((recordings / "rec" / "a" / "summary.json").read_text())
    players = next(t for t in summary["trials"] if t["trial"] == 1)["players"]
    for i in (0, 1):
        assert rows.rms[i] == pytest.approx(players[i]["rms"], rel=1e-5)
        assert rows.time_lag[i] == pytest.approx(players[i]["lag_s"], abs=1e-9)
    assert rows.group_sync[0] == rows.group_sync[1]  # one group, one index


def test_two_workers_fit_the_same(analysed: Path, recordings: Path, tmp_path: Path, cli) -> None:
    out = tmp_path / "two"
    args = ["study", "analyse", recordings / "rec", "--out", out, "--workers", "2", *BUDGET]
    res = cli(*args, "--no-progress")
    assert res.returncode == 0, res.stderr
    for pid in ("S01", "S02"):
        mine, theirs = (d / "participants" / pid / "candidates.csv" for d in (out, analysed))
        assert mine.read_text() == theirs.read_text()
    assert (out / "recorded_metrics.csv").read_text() == (
        analysed / "recorded_metrics.csv"
    ).read_text()
    assert json.loads((out / "study.json").read_text())["workers"] == 2


def test_participants_are_chosen(recordings: Path, tmp_path: Path, cli) -> None:
    out = tmp_path / "one"
    res = cli(
        "study",
        "analyse",
        recordings / "rec" / "a",
        "--participants",
        "S02",
        "--out",
        out,
        *BUDGET,
        "--no-progress",
    )
    assert res.returncode == 0, res.stderr
    assert [p.name for p in (out / "participants").iterdir()] == ["S02"]
    assert list(pd.read_csv(out / "recorded_metrics.csv").participant) == ["S02"]


def _cut_copy(recordings: Path, tmp_path: Path, whole_samples: bool = False) -> Path:
    """Room a as a server stopped mid-trial leaves it: the last samples missing (a part of
    a sample's rows, or whole samples, and then the trial absent from summary.json, which
    the server writes after each trial)."""
    cut = tmp_path / "cut"
    shutil.copytree(recordings / "rec" / "a", cut)
    lines = (cut / "trajectories.csv").read_text().splitlines(keepends=True)
    (cut / "trajectories.csv").write_text("".join(lines[: -40 if whole_samples else -10]))
    if whole_samples:
        summary = json.loads((cut / "summary.json").read_text())
        summary["trials"] = summary["trials"][:-1]
        (cut / "summary.json").write_text(json.dumps(summary))
    return cut


@pytest.mark.parametrize(
    "case, words",
    [
        ("not a recording", "not a recording"),
        ("unknown id", "'S07' is not in the recordings"),
        ("never saw anyone", "'S09' never saw anyone"),
        ("out inside", "input"),
        ("cut short", "was cut short"),
        ("cut at a sample", "was cut short"),
        ("bad set", "fit.KEY=N"),
        ("cp sizes without --cp", "need --cp"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(
    recordings: Path, tmp_path: Path, cli, case: str, words: str
) -> None:
    rec = recordings / "rec"
    out = tmp_path / "out"
    extra: list[object] = []
    if case == "not a recording":
        (tmp_path / "notes").mkdir()
        (tmp_path / "notes" / "readme.txt").write_text("no recording here")
        rec = tmp_path / "notes"
    elif case == "unknown id":
        extra = ["--participants", "S01,S07"]
    elif case == "never saw anyone":
        rec = recordings / "solo"
    elif case == "out inside":
        out = rec / "a" / "analysis"
    elif case == "cut short":
        rec = _cut_copy(recordings, tmp_path)
    elif case == "cut at a sample":
        rec = _cut_copy(recordings, tmp_path, whole_samples=True)
    elif case == "bad set":
        extra = ["--set", "replays=4"]
    else:
        extra = ["--set", "cp.blocks=1"]
    before = sorted(p.relative_to(rec) for p in rec.rglob("*"))
    res = cli("study", "analyse", rec, "--out", out, *extra, *BUDGET, "--no-progress")
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert res.stderr.startswith("error:") and words in res.stderr, res.stderr
    assert not out.exists()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no partial
    assert sorted(p.relative_to(rec) for p in rec.rglob("*")) == before  # inputs untouched


def test_a_cp_per_participant_assessed_against_the_fitted_vt(
    recordings: Path, tmp_path: Path, cli, codebook, monkeypatch: pytest.MonkeyPatch
) -> None:
    """``--cp`` at toy sizes (test_fitted_vt's): train --target on the fitted vt.json, its
    assessment on the page."""
    from cyberplayer.learn.model_io import load_policy
    from cyberplayer.pipelines import calibration as cal_mod

    monkeypatch.setattr(cal_mod, "MAX_CANDIDATES", 2)
    out = tmp_path / "cp"
    sizes = ["cp.blocks=1", "cp.calibration_blocks=1", "cp.trials=10", "cp.duration=10"]
    sizes += ["cp.replays=3"]
    sizes += ["train.max_trials=8", "train.min_trials=8"]
    res = cli(
        *["study", "analyse", recordings / "rec", "--participants", "S02", "--cp"],
        *["--out", out, *BUDGET, *(x for s in sizes for x in ("--set", s)), "--no-progress"],
    )
    assert res.returncode == 0, res.stderr
    folder = out / "participants" / "S02"
    study = json.loads((out / "study.json").read_text())
    if "cp_failed" in study["participants"][0]:
        # the recording is real time, so the toy fit varies: a fitted VT the solver cannot
        # play (seen twice) leaves no CP, says so, and no replays in the seat
        assert "not solved" in study["participants"][0]["cp_failed"]
        assert not (folder / "cp").exists() and not (out / "cp_in_seat.csv").exists()
        assert (
            "No CP: train --target on this fitted VT failed" in (folder / "report.md").read_text()
        )
        assert "| no CP |" in (out / "report.md").read_text()
        return
    verdict = json.loads((folder / "cp" / "verdict.json").read_text())
    assert verdict["mode"] == "closed_loop" and verdict["blocks"] == 1
    vt = json.loads((folder / "vt.json").read_text())
    meta = load_policy(folder / "cp" / "model.pt").metadata
    assert meta["target_vt"]["params"]["theta_s"] == pytest.approx(vt["theta_s"]["estimate"])
    page = (folder / "report.md").read_text()
    assert "## The CP against the fitted VT" in page
    for m, e in verdict["equivalence"].items():
        lo, hi = e["ci90_sd"]
        assert f"| {m} | {e['diff_sd']:.2f} | [{lo:.2f}, {hi:.2f}] |" in page
    study = json.loads((out / "study.json").read_text())
    assert study["participants"][0]["cp_equivalent"] == verdict["equivalent"]
    assert study["cp"]["sizes"] == {
        "blocks": 1,
        "calibration_blocks": 1,
        "trials": 10,
        "duration": 10.0,
        "replays": 3,
    }
    assert "CP equivalent to the VT" in (out / "report.md").read_text()
    # (b): the CP in S02's seat of the recorded trial, against VT4 (S01, not analysed), VT5, VT6
    seat = pd.read_csv(out / "cp_in_seat.csv")
    assert list(seat.metric) == ["phase_error", "rms", "time_lag", "max_xcov", "group_sync"]
    assert set(seat.trial) == {1} and set(seat.replays) == {3}
    recorded = pd.read_csv(out / "recorded_metrics.csv").iloc[0]
    for _, r in seat.iterrows():
        assert r.recorded == pytest.approx(recorded[r.metric], rel=1e-5)
        assert r["diff"] == pytest.approx(r.cp_mean - r.recorded, abs=1e-5)
    in_seat = study["participants"][0]["cp_in_seat"]
    for m in in_seat:
        assert in_seat[m]["diff"] == pytest.approx(seat["diff"][seat.metric == m].mean(), abs=1e-5)
        assert in_seat[m]["trials"] == 1 and in_seat[m]["ci90"] == [None, None]  # one trial
    assert "## The CP in the participant's seat" in page
    assert codebook(out)["cp_in_seat.csv"] == list(seat.columns)
    # trained inside the study's temporary folder: the recorded paths are gone, and
    # validate --model finds the fitted VT and its signature beside the model
    assert not Path(meta["config"]["target_vt"]).exists()
    r = cli(
        *["validate", "--model", folder / "cp" / "model.pt", "--trials", 2, "--duration", 10],
        *["--out", tmp_path / "v", "--no-progress"],
    )
    assert r.returncode == 0, r.stderr
    players = json.loads((tmp_path / "v" / "summary.json").read_text())["players"]
    assert players[-1]["params"]["theta_s"] == pytest.approx(vt["theta_s"]["estimate"])
