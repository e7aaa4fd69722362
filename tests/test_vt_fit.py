"""A person's VT from group play: the synthetic likelihood prefers the hidden parameters,
the search reports intervals and identification, and fit-vt reads recordings."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game.graphs import neighbour_mean_matrix
from cyberplayer.game.optimal_control import VTParams
from cyberplayer.game.presets import paper_vt
from cyberplayer.game.simulation import simulate
from cyberplayer.game.vt_fit import PARAMETERS, GroupTrial, Replays, fit_vt, trial_statistics

HIDDEN = VTParams(omega=0.55, theta_p=0.72, theta_s=0.18, theta_v=0.05)
W = neighbour_mean_matrix(np.ones((4, 4), bool) & ~np.eye(4, dtype=bool))


def _group(seed: int, trials: int, duration: float) -> tuple[list[GroupTrial], list]:
    person = replace(paper_vt(4), name="P", params=HIDDEN)
    others = [paper_vt(5), paper_vt(6), paper_vt(7)]
    res = simulate(
        [person, *others], duration_s=duration, n_trials=trials, topology="complete", seed=seed
    )
    return [GroupTrial(res.x[t], W, 0) for t in range(trials)], [paper_vt(4), *others]


def test_statistics_of_a_follower_that_copies_its_reference() -> None:
    t = np.arange(400) * 0.03
    seen = 0.2 * np.sin(2 * np.pi * 0.5 * t)
    s = trial_statistics(seen, seen)
    assert s[0] == 0 and s[1] == pytest.approx(1.0) and s[2] == 0  # rms, K, lag
    assert s[5] == pytest.approx(0.5, abs=0.05)  # crossings per second = the frequency


def test_the_synthetic_likelihood_prefers_the_hidden_weights() -> None:
    trials, members = _group(seed=811, trials=3, duration=20.0)
    rep = Replays(trials, members, paper_vt(4).signature, np.random.default_rng(5), replays=8)
    thetas = np.array(
        [
            [0.55, 0.72, 0.18, 0.05],  # the hidden VT
            [0.55, 0.30, 0.18, 0.05],  # a weak follower
            [0.55, 0.72, 0.60, 0.05],  # a strong self
        ]
    )
    ll = rep.log_likelihood(rep.simulate(thetas))
    assert ll[0] > ll[1] + 5 and ll[0] > ll[2] + 5, ll


def test_a_search_reports_every_parameter_with_its_interval() -> None:
    trials, members = _group(seed=812, trials=2, duration=10.0)
    fit = fit_vt(
        trials,
        members,
        paper_vt(4).signature,
        rng=np.random.default_rng(1),
        replays=4,
        first_design=12,
        round_design=6,
        rounds=1,
    )
    assert set(fit.parameters) == set(PARAMETERS) and len(fit.evaluated) == 18
    assert set(fit.ratios) == {"theta_s/theta_p", "theta_v/theta_p"}
    assert fit.parameters["theta_p"].estimate == 0.8  # the seat's: the scale is not fitted
    assert not fit.parameters["theta_p"].identified
    for p in [*fit.parameters.values(), *fit.ratios.values()]:
        lo, hi = p.ci90
        assert lo <= p.estimate <= hi and isinstance(p.identified, bool)
    assert fit.log_likelihood == max(e["log_likelihood"] for e in fit.evaluated)


def test_group_trials_are_checked() -> None:
    x = np.zeros((4, 400))
    with pytest.raises(CyberplayerError, match="too short"):
        GroupTrial(x[:, :100], W, 0)
    with pytest.raises(CyberplayerError, match="must see someone"):
        GroupTrial(x, np.zeros((4, 4)), 0)
    with pytest.raises(CyberplayerError, match="seat"):
        GroupTrial(x, W, 7)


def test_fit_vt_reads_a_simulate_folder_and_refuses_in_one_line(
    tmp_path: Path, cli, codebook
) -> None:
    rec = tmp_path / "sim"
    res = cli(
        "simulate",
        "--members",
        "4,5,6",
        "--topology",
        "complete",
        "--trials",
        "2",
        "--duration",
        "8",
        "--out",
        rec,
        "--no-progress",
    )
    assert res.returncode == 0, res.stderr
    from cyberplayer.pipelines.vt_fitting import read_participant

    data = read_participant(rec, "VT4")
    assert data.seat == 0 and len(data.group) == 2 and not data.solo
    assert data.members[1].params.omega == paper_vt(5).params.omega
    for args, words in [
        (["--participant", "P99"], "not in the recording"),
        (["--participant", "VT4", "--out", rec], "input"),
    ]:
        argv = ["fit-vt", rec, "--out", tmp_path / "fit", *args]
        res = cli(*argv)
        assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
        assert words in res.stderr
        assert not (tmp_path / "fit").exists()
    assert json.loads((rec / "meta.json").read_text())["command"] == "simulate"
    res = cli("fit-vt", rec, "--participant", "VT4", "--out", tmp_path / "fit", "--no-progress")
    assert res.returncode == 0, res.stderr
    doc = json.loads((tmp_path / "fit" / "vt.json").read_text())
    for k in PARAMETERS:
        lo, hi = doc[k]["ci90"]
        assert lo <= doc[k]["estimate"] <= hi and isinstance(doc[k]["identified"], bool)
    assert doc["signature_from"].startswith("all trials") and doc["trials"]["group"] == 2
    assert not doc["theta_p"]["identified"]  # the weights' scale: never
    assert "candidates.csv" in codebook(tmp_path / "fit")
    from cyberplayer.pipelines.vt_fitting import load_vt

    vt = load_vt(tmp_path / "fit" / "vt.json")
    assert vt.params.theta_s == pytest.approx(doc["theta_s"]["estimate"])
