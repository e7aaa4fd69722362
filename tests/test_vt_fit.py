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
from cyberplayer.game.vt_fit import (
    DELAY_GRID_S,
    PARAMETERS,
    STATISTICS,
    GroupTrial,
    Replays,
    fit_vt,
    trial_statistics,
)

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
    # a 0.5 Hz sine passes the 2 Hz filter: position sd 0.2 / sqrt 2, velocity sd x 2 pi f
    assert s[3] == pytest.approx(0.2 / np.sqrt(2), rel=0.01)
    assert s[4] == pytest.approx(0.2 * np.pi / np.sqrt(2), rel=0.01)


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


def _log(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_a_text_log_is_one_trial_resampled_onto_the_games_grid(tmp_path: Path) -> None:
    from cyberplayer.core.constants import DT
    from cyberplayer.pipelines.vt_fitting import read_participant

    rng = np.random.default_rng(5)
    t = np.cumsum(rng.uniform(0.03, 0.15, 120))  # irregular, about 11 Hz, from t[0]
    lines = [f"{ti:.6f} {0.01 * ti - 0.2:.6f}, {0.3 - 0.02 * ti:.6f}" for ti in t]
    path = _log(tmp_path / "dyad.txt", "time human vp\n" + "\n".join(lines) + "\n")
    data = read_participant(path, "vp")  # a header name, as a seat number would be
    (trial,) = data.group
    assert data.seat == 1 and data.participant == "vp" and not data.solo
    grid = t[0] + DT * np.arange(trial.positions.shape[1])
    assert grid[-1] <= t[-1] < grid[-1] + DT
    # linear motion resampled linearly: known values on the grid (to the log's 6 digits)
    np.testing.assert_allclose(trial.positions[0], 0.01 * grid - 0.2, atol=2e-6)
    np.testing.assert_allclose(trial.positions[1], 0.3 - 0.02 * grid, atol=2e-6)
    assert [m.name for m in data.members] == ["VT4", "VT4"]


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("0 0 0\n1 0.1 0.1\n2 0.1 0.1\n", "too short"),
        ("0 0 0\n0.03 0.1\n", "all of the same length"),
        ("0 0 0\n0.03 0.1 x\n", "line 2 is not all numbers"),
        ("0 0 0\n0.03 0.1 ٣\n", "line 2 is not all numbers"),  # an Arabic-Indic digit
        ("0 0 0\n0 0.1 0.1\n", "the times must increase"),
        ("0 0 0\n0.03 nan 0.1\n", "not finite"),
        ("0 0 0\n10 4 0.1\n", "beyond +-1 m"),
        ("0 0\n10 0.1\n", "at least two positions"),
    ],
)
def test_a_bad_text_log_is_one_line(tmp_path: Path, cli, text: str, words: str) -> None:
    path = _log(tmp_path / "log.txt", text)
    res = cli("fit-vt", path, "--participant", "0", "--out", tmp_path / "fit")
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert words in res.stderr and not (tmp_path / "fit").exists()


def test_the_authors_dyadic_log_goes_through_fit_vt(tmp_path: Path, cli) -> None:
    from .conftest import REFDATA

    log = REFDATA / "mirrorgame" / "Time_HP_VP.txt"
    if not log.is_file():
        pytest.skip("../shared reference data not available")
    res = cli("fit-vt", log, "--participant", "0", "--out", tmp_path / "hp", "--no-progress")
    assert res.returncode == 0, res.stderr
    doc = json.loads((tmp_path / "hp" / "vt.json").read_text())
    assert doc["trials"] == {"solo": 0, "group": 1, "left_out": []}
    assert doc["signature_from"].startswith("all trials")
    assert not doc["theta_p"]["identified"]  # 20 s of one dyad: the scale never is
    for k in PARAMETERS:
        lo, hi = doc[k]["ci90"]
        assert lo <= doc[k]["estimate"] <= hi


def _delayed_reference(W, sig, params, n_samples, delays):
    """play_vts by hand: every step's neighbour means from the states ``delays`` steps back."""
    from cyberplayer.core.constants import DT, X_MAX, X_MIN
    from cyberplayer.game.optimal_control import optimal_control_step

    B, n = W.shape[0], W.shape[1]
    X, V = np.zeros((B, n, n_samples)), np.zeros((B, n, n_samples))
    for k in range(n_samples - 1):
        back = np.maximum(k - np.asarray(delays), 0)
        mx = np.empty((B, n))
        mv = np.empty((B, n))
        for i in range(n):
            mx[:, i] = np.einsum("bj,bj->b", W[:, i], X[:, :, back[i]])
            mv[:, i] = np.einsum("bj,bj->b", W[:, i], V[:, :, back[i]])
        x1, v1 = optimal_control_step(
            X[:, :, k], V[:, :, k], mx + DT * mv, mv, sig[:, :, k], params
        )
        X[:, :, k + 1] = np.clip(x1, X_MIN, X_MAX)
        V[:, :, k + 1] = v1
    return X, V


def test_a_perceptual_delay_in_the_replays_is_the_means_of_states_that_many_steps_back() -> None:
    from cyberplayer.game.engine import play_vts
    from cyberplayer.game.simulation import stack_params

    rng = np.random.default_rng(4)
    members = [paper_vt(4), paper_vt(5), paper_vt(6)]
    params = stack_params(members)
    Wd = np.broadcast_to(neighbour_mean_matrix(~np.eye(3, dtype=bool)), (2, 3, 3)).copy()
    sig = 0.3 * rng.standard_normal((2, 3, 120))
    delays = [5, 0, 2]
    X, V = play_vts(Wd, sig, params, 120, delay_steps=delays)
    Xr, Vr = _delayed_reference(Wd, sig, params, 120, delays)
    np.testing.assert_allclose(X, Xr, atol=1e-9)
    np.testing.assert_allclose(V, Vr, atol=1e-9)
    X0, _ = play_vts(Wd, sig, params, 120)
    assert np.array_equal(X0, play_vts(Wd, sig, params, 120, delay_steps=[0, 0, 0])[0])
    assert not np.allclose(X0[:, 0], X[:, 0])  # the delayed player moved otherwise
    with pytest.raises(CyberplayerError, match="delay_steps"):
        play_vts(Wd, sig, params, 120, delay_steps=[1, 2])


def test_the_profiled_delay_recovers_a_known_one() -> None:
    """A person who sees the others 0.18 s late (6 steps): the fit's profile says so; a
    recording of VTs without delay gives 0."""
    from cyberplayer.game.engine import play_vts
    from cyberplayer.game.simulation import stack_params

    rng = np.random.default_rng(21)
    person = replace(paper_vt(4), name="P", params=HIDDEN)
    others = [paper_vt(5), paper_vt(6), paper_vt(7)]
    L, T = 700, 3
    Wd = np.broadcast_to(W, (T, 4, 4)).copy()
    sig = np.stack(
        [
            np.stack([m.signature.generate((L + 1) * 0.03, rng)[1][:L] for m in [person, *others]])
            for _ in range(T)
        ]
    )
    found = {}
    for true in (0, 6):
        X, _ = play_vts(Wd, sig, stack_params([person, *others]), L, delay_steps=[true, 0, 0, 0])
        trials = [GroupTrial(X[t], W, 0) for t in range(T)]
        fit = fit_vt(
            trials,
            [paper_vt(4), *others],
            paper_vt(4).signature,
            rng=np.random.default_rng(2),
            replays=16,
            first_design=6,
            round_design=4,
            rounds=1,
        )
        found[true] = fit.delay_s
        assert set(fit.delay_profile) == set(DELAY_GRID_S)
    assert found[0] <= 0.03 and abs(found[6] - 0.18) <= 0.03 + 1e-9, found


def test_the_misfit_test_flags_data_the_replays_cannot_give() -> None:
    from cyberplayer.game.vt_fit import MISFIT_ALPHA, _misfit

    rng = np.random.default_rng(8)
    stats = rng.standard_normal((16, len(STATISTICS)))
    inside = _misfit(stats, stats.mean(axis=0) + 0.3)
    assert not inside["failed"] and inside["p"] > MISFIT_ALPHA
    far = np.array(stats.mean(axis=0))
    far[4] += 20 * stats[:, 4].std()
    outside = _misfit(stats, far)
    assert outside["failed"] and outside["worst"] == STATISTICS[4]
