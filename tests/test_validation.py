"""Validation protocol, summary statistics and report files (paper section 4.2)."""

import json

import numpy as np
import pytest

import cyberplayer
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.evaluation.report import write_validation
from cyberplayer.evaluation.validation import METRICS, ValidationConfig, acceptance, validate
from cyberplayer.game import presets
from cyberplayer.learn import DQNTrainer, preset
from cyberplayer.learn.model_io import save_model
from cyberplayer.policy import ACTIONS, MLPPolicy

MATLAB_QNET = (
    __import__("pathlib").Path(__file__).resolve().parents[1].parent
    / "shared/reference-data/cyberplayer_dqn/Q_nn_1500trials.mat"
)


def constant_policy(action: int) -> MLPPolicy:
    """A CP that always picks ``action`` (output = bias only)."""
    W = [np.zeros((9, 12))]
    b = [np.where(np.arange(9) == action, 1.0, 0.0)]
    return MLPPolicy(W, b, max_neighbours=3, name=f"always-{ACTIONS[action]:g}")


def test_shadow_validation_pairs_cp_and_target_in_the_same_trials():
    cfg = ValidationConfig(n_trials=6, duration_s=20.0, seed=1, epsilon=0.0)
    res = validate(constant_policy(4), cfg)  # u = 0: the CP stays at rest at 0
    assert res.cp_x.shape == (6, res.t.size) and np.all(res.cp_x == 0)
    # VT4 plays normally; its RMS to its neighbours' mean is what the simulator gives.
    rms_vt = np.sqrt(np.mean((res.vt_x[:, 3] - res.neighbour_mean) ** 2, axis=1))
    np.testing.assert_allclose(res.metrics["target"]["rms"], rms_vt)
    # A CP at rest: its RMS is the neighbour mean's own RMS, and it is flagged degenerate.
    np.testing.assert_allclose(
        res.metrics["cp"]["rms"], np.sqrt(np.mean(res.neighbour_mean**2, axis=1))
    )
    assert np.all(res.metrics["cp"]["degenerate"] == 1)
    assert res.summary["rms"]["n_degenerate"] == 6
    assert not acceptance(res.summary)["p>0.05:rms"]


def test_same_seed_same_validation_and_group_is_the_papers():
    pol = constant_policy(5)
    cfg = ValidationConfig(n_trials=3, duration_s=15.0, seed=7)
    a = validate(pol, cfg)
    b = validate(pol, cfg)
    np.testing.assert_array_equal(a.vt_x, b.vt_x)
    np.testing.assert_array_equal(a.cp_x, b.cp_x)
    assert a.names == ("VT5", "VT6", "VT7", "VT4") and a.target == 3
    assert all(1 <= len(nb) <= 3 and 3 not in nb for nb in a.neighbours)


def test_closed_loop_cp_moves_the_group():
    pol = constant_policy(8)  # always +4: the CP runs to the end of the track
    shadow = validate(pol, ValidationConfig(n_trials=3, duration_s=15.0, mode="shadow"))
    closed = validate(pol, ValidationConfig(n_trials=3, duration_s=15.0, mode="closed_loop"))
    # The VT4 row is the same world in both; the CP's neighbours are pulled in closed loop.
    np.testing.assert_allclose(shadow.metrics["target"]["rms"], closed.metrics["target"]["rms"])
    assert np.abs(closed.cp_neighbour_mean - shadow.neighbour_mean).max() > 0.05


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n_trials": 0}, "at least 2 trials"),
        ({"duration_s": 3.0}, "too short"),
        ({"epsilon": 2.0}, "epsilon"),
        ({"mode": "open"}, "unknown mode"),
    ],
)
def test_bad_configuration(kwargs, match):
    with pytest.raises(CyberplayerError, match=match):
        ValidationConfig(**kwargs)


def test_authors_network_in_this_simulator(tmp_path, markov_dir):
    if not MATLAB_QNET.is_file():
        pytest.skip("../shared reference data not available")
    pol = cyberplayer.load_policy(MATLAB_QNET)
    members = presets.group("validation", matlab_dir=markov_dir)
    res = validate(pol, ValidationConfig(n_trials=12, duration_s=60.0, seed=0), members=members)
    s = res.summary
    # The paper reports CP RMS 0.062 +- 0.018, K 0.881, group sync 0.821 (section 4.2).
    assert 0.045 < s["rms"]["cp"]["mean"] < 0.08
    assert s["max_xcov"]["cp"]["mean"] > 0.8
    assert 0.7 < s["group_sync"]["cp"]["mean"] < 0.95
    write_validation(res, tmp_path, policy_info=pol.describe())
    summary = json.loads((tmp_path / "summary.json").read_text())
    for name in METRICS:
        entry = summary["metrics"][name]
        assert {"cp", "target", "W", "p", "effect_size"} <= set(entry)
        assert {"mean", "sd", "n"} <= set(entry["cp"])
    rows = (tmp_path / "metrics.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 12 and rows[0].startswith("trial,player,name,phase_error")
    assert rows[1].startswith("0,cp,CP,") and rows[2].startswith("0,target,VT4,")  # roles
    for f in ("report.md", "boxplots.png", "sample_trial.png", "velocity_distributions.png"):
        assert (tmp_path / f).stat().st_size > 500


@pytest.fixture(scope="module")
def small_model(tmp_path_factory):
    # The default preset's leads, without their 8 s calibration (not what these tests check).
    cfg = preset(
        "dqn_signature", trial_s=3.0, learning_starts=64, buffer_size=5000, anticipation="fixed"
    )
    tr = DQNTrainer(cfg, seed=0)
    tr.train(max_trials=2)
    return save_model(tmp_path_factory.mktemp("m") / "model.pt", tr.policy(), tr.metadata())


def test_validate_cli_end_to_end(cli, tmp_path, small_model):
    out = tmp_path / "val"
    r = cli("validate", "--model", small_model, "--trials", "3", "--duration", "12", "--out", out)
    assert r.returncode == 0, r.stderr
    assert "wall_time_s:" in r.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["wall_time_s"] > 0 and summary["config"]["n_trials"] == 3
    assert set(summary["metrics"]) >= set(METRICS)
    assert summary["provenance"]["cyberplayer"]


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (("--trials", "0"), "at least 1"),
        (("--duration", "2"), "too short"),
        (("--max-neighbours", "4"), "N = 3"),
        (("--mode", "open"), "invalid choice: 'open'"),
    ],
)
def test_validate_cli_bad_input(cli, tmp_path, small_model, args, match):
    out = tmp_path / "val"
    r = cli("validate", "--model", small_model, *args, "--out", out)
    assert r.returncode == 2 and match in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not out.exists()


def test_validate_cli_missing_model_and_bad_signature_dir(cli, tmp_path, small_model):
    r = cli("validate", "--model", tmp_path / "none.pt", "--out", tmp_path / "v")
    assert r.returncode == 2 and "not found" in r.stderr
    empty = tmp_path / "sigs"
    empty.mkdir()
    r = cli(
        "validate", "--model", small_model, "--matlab-signatures", empty, "--out", tmp_path / "v"
    )
    assert r.returncode == 2 and "trained_MM_player" in r.stderr, r.stderr
    assert not (tmp_path / "v").exists()


def test_shipped_pretrained_cp_validates_by_default(cli, tmp_path):
    path = cyberplayer.pretrained_policy_path()
    pol = cyberplayer.load_policy(path)
    assert pol.max_neighbours == 3 and pol.metadata["command"].startswith("cyberplayer train")
    out = tmp_path / "v"
    r = cli("validate", "--trials", "8", "--duration", "30", "--out", out)
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["policy"]["source"].endswith("pretrained_cp.pt")
    assert summary["policy"]["signature_inputs"] == 1  # the signature-driven default
    # The pretrained CP coordinates: close to its neighbours, well correlated with them
    # (full 60 x 60 s figures: docs/results.md; this is a short smoke-size check).
    assert summary["metrics"]["rms"]["cp"]["mean"] < 0.085
    assert summary["metrics"]["max_xcov"]["cp"]["mean"] > 0.8


def test_validate_reports_the_equivalence_statistics_of_its_block(cli, tmp_path, small_model):
    out = tmp_path / "val"
    r = cli("validate", "--model", small_model, "--trials", "6", "--duration", "12", "--out", out)
    assert r.returncode == 0, r.stderr
    s = json.loads((out / "summary.json").read_text())
    for name in ("phase_error", "rms", "time_lag", "max_xcov", "group_sync"):
        e = s["metrics"][name]["equivalence"]
        lo, hi = e["ci90_sd"]
        assert lo <= e["diff_sd"] <= hi and e["n"] <= 6
        assert e["equivalent"] == (-0.2 < lo and hi < 0.2)
    assert "## Equivalence" in (out / "report.md").read_text()


def _summary(cp: dict[str, float], target: dict[str, float]) -> dict:
    """A summary with every p = 0.5 and the given CP / target means."""
    out = {}
    for name in ("phase_error", "rms", "time_lag", "max_xcov", "group_sync"):
        out[name] = {
            "p": 0.5,
            "cp": {"mean": cp.get(name, 0.0)},
            "target": {"mean": target.get(name, 0.0)},
        }
    return out


def test_the_papers_bars_hold_unless_the_target_itself_misses_them():
    from cyberplayer.evaluation.validation import bars_waived

    good = {"rms": 0.05, "max_xcov": 0.9, "group_sync": 0.8}
    # A group of four: VT4 clears every bar, so a CP below one fails it.
    s = _summary({**good, "max_xcov": 0.80}, good)
    assert bars_waived(s) == []
    assert not acceptance(s)["cp_K>=0.85"] and acceptance(s)["cp_rms<=0.075"]
    # A larger group: the target's own K (0.79) and sync (0.65) are below the bars; those
    # two are waived, the RMS bar still applies.
    big = {"rms": 0.06, "max_xcov": 0.79, "group_sync": 0.65}
    s = _summary({"rms": 0.08, "max_xcov": 0.70, "group_sync": 0.60}, big)
    assert bars_waived(s) == ["cp_K>=0.85", "cp_group_sync>=0.75"]
    checks = acceptance(s)
    assert checks["cp_K>=0.85"] and checks["cp_group_sync>=0.75"]
    assert not checks["cp_rms<=0.075"]
    # Boundaries: a target exactly on a bar meets it, so the bar applies to the CP.
    s = _summary({**good, "rms": 0.0751}, {**good, "rms": 0.075})
    assert bars_waived(s) == [] and not acceptance(s)["cp_rms<=0.075"]
