"""``train --target``: the calibration's search and seeds, the target's group, bad input."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.pipelines import calibration as cal_mod
from cyberplayer.pipelines.calibration import (
    CALIBRATION_BLOCKS,
    CALIBRATION_TRIALS,
    SEED_STRIDE,
    STEP,
    Candidate,
    assessment_seed,
    calibrate,
    calibration_seed,
    candidate_from,
)
from cyberplayer.pipelines.target import parse_target, target_config, target_members


def linear_world(root: dict[str, float]):
    """A stand-in for the calibration's figures: the imbalance RMS - K rises with the gain
    and the lag with the extrapolation, both zero at ``root`` (with some cross-talk)."""
    calls = []

    def evaluate(x: dict[str, float]) -> Candidate:
        calls.append(dict(x))
        dg = x["gain"] - root["gain"]
        dl = x.get("extrapolation", 0.0) - root.get("extrapolation", 0.0)
        imbalance = 12.0 * dg + 0.05 * dl
        time_lag = 0.3 * dl - 4.0 * dg
        diff = {"phase_error": 0.0, "rms": imbalance / 2, "time_lag": time_lag}
        diff["max_xcov"] = -imbalance / 2
        diff["group_sync"] = 0.0
        bound = {k: abs(v) + 0.05 for k, v in diff.items()}
        return Candidate(dict(x), diff, bound, 0.5)

    return evaluate, calls


@pytest.mark.parametrize("root", [0.94, 1.0, 1.02, 1.07])
def test_closed_loop_search_finds_a_known_gain(root):
    evaluate, calls = linear_world({"gain": root})
    cal = calibrate("closed_loop", evaluate)
    assert abs(cal.best.constants["gain"] - root) <= 0.005  # the grid
    assert len(calls) <= cal_mod.MAX_CANDIDATES
    assert calls[0] == {"gain": 1.0}  # the target's own law first: no target-tuned start


def test_shadow_search_finds_known_extrapolation_and_gain():
    evaluate, calls = linear_world({"gain": 0.925, "extrapolation": 4.5})
    cal = calibrate("shadow", evaluate)
    best = cal.best.constants
    assert abs(best["extrapolation"] - 4.5) <= 0.25 and abs(best["gain"] - 0.925) <= 0.005
    assert len(calls) <= cal_mod.MAX_CANDIDATES
    over = cal.overrides()
    assert over["imitation_lead"] == over["signature_lead"] == over["target_lead"] == 4


def _offset(c: Candidate, d_imbalance: float, d_lag: float = 0.0) -> Candidate:
    """``c`` as a trained CP that sits off the proxy by the given statistics."""
    diff = {**c.diff_sd, "time_lag": c.diff_sd["time_lag"] + d_lag}
    diff["rms"] += d_imbalance / 2
    diff["max_xcov"] -= d_imbalance / 2
    return Candidate(
        dict(c.constants), diff, {k: abs(v) + 0.05 for k, v in diff.items()}, 0.5, kind="trained"
    )


@pytest.mark.parametrize("offset", [0.24, -0.12])
def test_refinement_lands_the_trained_cp_on_the_root_within_one_grid_step(offset):
    """A trained CP off the proxy by a constant: one Newton step with the proxy's
    Jacobian gives the constants where the trained CP's statistic is zero (the linear
    world: imbalance 12 per unit of gain, so the gain moves by -offset / 12)."""
    evaluate, calls = linear_world({"gain": 1.0})
    cal = calibrate("closed_loop", evaluate)
    assert cal.best.constants == {"gain": 1.0} and len(calls) == 1  # on the root at once
    trained = _offset(cal.best, offset)
    x = cal_mod.refinement(cal, trained, evaluate)
    assert len(calls) == 2  # one more proxy candidate: a single one spans no slope
    assert x is not None and abs(x["gain"] - (1.0 - offset / 12.0)) <= 0.005
    assert (x["gain"] - 1.0) * offset < 0
    # close enough already: no second training
    assert cal_mod.refinement(cal, _offset(cal.best, 0.04), evaluate) is None


def test_shadow_refinement_solves_both_statistics_with_the_candidates_plane():
    evaluate, calls = linear_world({"gain": 0.925, "extrapolation": 4.5})
    cal = calibrate("shadow", evaluate)
    n = len(calls)
    best = cal.best
    trained = _offset(best, 0.3, -0.3)
    x = cal_mod.refinement(cal, trained, evaluate)
    assert len(calls) == n and x is not None  # the search's candidates span the plane
    # the trained CP's world: the linear one shifted by the offsets; x is its root
    dg, dl = (
        x["gain"] - best.constants["gain"],
        x["extrapolation"] - best.constants["extrapolation"],
    )
    f_imb = trained.statistic("imbalance") + 12.0 * dg + 0.05 * dl
    f_lag = trained.statistic("time_lag") + 0.3 * dl - 4.0 * dg
    assert abs(f_imb) <= 12.0 * 0.005 + 0.05 * 0.25 and abs(f_lag) <= 0.3 * 0.25 + 4.0 * 0.005
    assert cal_mod.refinement(cal, replace(trained, failed="no usable trial"), evaluate) is None


def test_the_kept_trained_cp_is_the_one_nearer_its_target():
    evaluate, _ = linear_world({"gain": 1.0})
    cal = calibrate("closed_loop", evaluate)
    first = _offset(cal.best, 0.3)
    second = replace(_offset(cal.best, 0.01), constants={"gain": 0.975})
    cal.trained += [first, second]
    assert cal.chosen is second and cal.overrides()["imitation_signature_gain"] == 0.975
    d = cal.to_dict()
    assert d["chosen"] == {"gain": 0.975} and d["proxy_best"] == {"gain": 1.0}
    assert [r["kind"] for r in d["trained"]] == ["trained", "trained"]


def test_failed_candidates_are_kept_and_reported():
    def evaluate(x):
        raise CyberplayerError("the group has too few players")

    cal = calibrate("closed_loop", evaluate)
    assert cal.all_failed and len(cal.candidates) == 1
    assert cal.candidates[0].row()["failed"] == "the group has too few players"


def test_calibration_and_assessment_seeds_never_meet():
    for seed in range(50):
        cal = range(calibration_seed(seed), calibration_seed(seed) + SEED_STRIDE)
        for other in range(50):
            a = assessment_seed(other)
            assert a not in cal and a + SEED_STRIDE - 1 not in cal
    with pytest.raises(CyberplayerError, match="below 50"):
        cal_mod.check_seed_ranges(50, 180, 600)
    with pytest.raises(CyberplayerError, match="more than"):
        cal_mod.check_seed_ranges(0, 180, SEED_STRIDE + 1)


def test_known_gain_of_the_targets_own_law_is_recovered_within_one_step():
    """The target's own law played as the CP with a known gain offset: the target is VT4
    with the signature weight ``c theta_s``, the CP VT4's law at gain ``g`` (``g theta_s``),
    the target's own law exactly at ``g = c`` (no random actions, and the matched hold, so
    that the held acceleration ends each step where the target's law would: the start-of-step
    hold alone makes the player more coordinated and moves the root to about c + 0.03)."""
    from cyberplayer.evaluation.assessment import AssessConfig, assess
    from cyberplayer.game.group import Group
    from cyberplayer.learn.vt_player import VirtualTrainerPlayer

    c = 1.06
    members = Group.parse("5,6,7,4").vt_specs()
    vt4 = members[-1]
    target = replace(vt4, params=replace(vt4.params, theta_s=vt4.params.theta_s * c))
    members = [*members[:-1], target]
    acfg = AssessConfig(
        blocks=1, trials=60, duration_s=60.0, seed=calibration_seed(0), modes=("closed_loop",)
    )

    def evaluate(x):
        p = replace(vt4.params, theta_s=vt4.params.theta_s * x["gain"])
        res = assess(VirtualTrainerPlayer(p, 3, hold="matched"), acfg, members=members)
        return candidate_from(x, res.modes["closed_loop"])

    cal = calibrate("closed_loop", evaluate)
    assert abs(cal.best.constants["gain"] - c) <= STEP["gain"]


def test_target_parsing_and_its_seat(tmp_path):
    assert parse_target("VT6").vt == 6 and parse_target("vt2").name == "VT2"
    assert target_members(parse_target("VT6"), None) == "5,7,4,6"
    assert target_members(parse_target("VT2"), None) == "1,3,4,2"
    assert target_members(parse_target("VT4"), None) == "5,6,7,4"
    assert target_members(parse_target("VT4"), "4,1*2,2") == "1,1,2,4"
    with pytest.raises(CyberplayerError, match="VT9"):
        parse_target("VT9")
    with pytest.raises(CyberplayerError, match="unknown target"):
        parse_target(str(tmp_path / "missing.npz"))
    with pytest.raises(CyberplayerError, match="not in the group 1,2,3"):
        target_members(parse_target("VT6"), "1,2,3")


def test_target_config_holds_no_target_tuned_value():
    cl = target_config("closed_loop", parse_target("VT4"), "5,6,7,4")
    assert cl.imitation.signature_gain == 1.0 and cl.game.action_range == "target"
    assert cl.game.max_neighbours == 3 and cl.game.group == "5,6,7,4"
    sh = target_config("shadow", parse_target("VT4"), "1*2,2*2,3*2,5*3,6*3,7*3,4")
    assert sh.imitation.signature_gain == 1.0 and sh.imitation.extrapolation == 0.0
    assert sh.game.signature_lead == sh.game.target_lead == 0 and sh.game.max_neighbours == 15
    with pytest.raises(CyberplayerError, match="calibrated"):
        target_config("closed_loop", parse_target("VT4"), "5,6,7,4", {"imitation_lead": 2})


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--target", "VT9"], "VT9"),
        (["--target", "VT6", "--group", "1,2,3,4"], "not in the group"),
        (["--target", "VT4", "--blocks", "0"], "--blocks must be"),
        (["--target", "VT4", "--mode", "both", "--preset", "shadow"], "--preset does not go"),
        (["--group", "1,2,3,4"], "--group needs --target"),
    ],
)
def test_bad_target_input_is_one_line_exit_2(cli, tmp_path, args, message):
    out = tmp_path / "run"
    r = cli("train", *args, "--out", out)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0]
    assert not out.exists()


def test_a_recording_too_short_to_fit_is_one_line(cli, tmp_path):
    short = tmp_path / "short.csv"
    t = np.arange(0.0, 0.3, 0.03)
    short.write_text("t,x\n" + "".join(f"{a:.3f},{0.1 * a:.4f}\n" for a in t))
    out = tmp_path / "run"
    r = cli("train", "--target", short, "--out", out)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert not out.exists()


def _tiny(monkeypatch):
    """Calibrations of one candidate and training of two trials (the pipeline, not the
    figures)."""
    monkeypatch.setattr(cal_mod, "MAX_CANDIDATES", 2)


def test_a_tiny_run_writes_everything_and_never_plays_assessment_seeds_in_calibration(
    tmp_path, monkeypatch
):
    """The whole pipeline at toy sizes; every validation it plays is recorded, and no
    calibration trial (the proxy, :class:`ImitatedLaw`) has an assessment's seed."""
    import json

    from cyberplayer.evaluation import assessment
    from cyberplayer.learn.imitation import ImitatedLaw
    from cyberplayer.learn.model_io import load_policy
    from cyberplayer.pipelines import target as target_mod
    from cyberplayer.pipelines.target import train_target

    played: list[tuple[str, int, int]] = []
    real = assessment.validate_modes
    real_assess = target_mod.run_assess
    final = []  # set while the final assessment (run_assess) plays

    def spy(policy, vcfg, modes, members=None, progress=False):
        if final:
            kind = "assessment"
        else:  # the proxy, or a trained CP on the calibration blocks
            kind = "calibration" if isinstance(policy, ImitatedLaw) else "trained"
        played.append((kind, vcfg.seed, vcfg.n_trials))
        return real(policy, vcfg, modes, members=members, progress=progress)

    def assess_spy(*args, **kwargs):
        final.append(1)
        try:
            return real_assess(*args, **kwargs)
        finally:
            final.pop()

    monkeypatch.setattr(assessment, "validate_modes", spy)
    monkeypatch.setattr(target_mod, "run_assess", assess_spy)
    _tiny(monkeypatch)
    out = tmp_path / "run"
    run = train_target(
        "VT6",
        out,
        mode="both",
        seed=3,
        blocks=2,
        calibration_blocks=1,
        overrides={"max_trials": 8, "min_trials": 8},
        workers=1,
        progress=False,
        trials=10,
        duration_s=10.0,
    )
    cal_seeds = {s + i for k, s, n in played if k == "calibration" for i in range(n)}
    ass_seeds = {s + i for k, s, n in played if k == "assessment" for i in range(n)}
    trained_seeds = {s + i for k, s, n in played if k == "trained" for i in range(n)}
    assert cal_seeds and ass_seeds and not cal_seeds & ass_seeds
    # the refinement: the trained CPs on more calibration blocks, the candidates' first
    assert trained_seeds > cal_seeds and not trained_seeds & ass_seeds
    assert max(trained_seeds) < calibration_seed(3) + SEED_STRIDE
    assert min(cal_seeds) == calibration_seed(3) and min(ass_seeds) == assessment_seed(3)
    for mode in ("closed_loop", "shadow"):
        d = out / mode
        for f in ("model.pt", "meta.json", "calibration.csv", "report.md", "verdict.json"):
            assert (d / f).is_file(), f
        meta = load_policy(d / "model.pt").metadata
        assert meta["target"]["name"] == "VT6" and meta["group"] == "5,7,4,6"
        assert meta["mode"] == mode and meta["calibration"]["chosen"]
        assert meta["config"]["imitation_signature_gain"] == meta["calibration"]["chosen"]["gain"]
        cal = run.runs[mode].calibration
        rows = (d / "calibration.csv").read_text().splitlines()
        assert len(rows) == 1 + len(cal.candidates) + len(cal.trained)
        assert 1 <= len(cal.trained) <= 2 and rows[-1].startswith("trained,")
        assert meta["calibration"]["chosen"] == cal.chosen.constants
        assert (d / "rejected_training" / "model.pt").is_file() == (len(cal.trained) == 2)
        assert not (d / "trainings").exists()
        book = json.loads((d / "columns.json").read_text())["files"]["calibration.csv"]
        assert all(e["definition"] for e in book), [e["name"] for e in book if not e["definition"]]
        report = (d / "report.md").read_text()
        assert report.startswith(
            f"The {'closed-loop' if mode == 'closed_loop' else 'shadow-mode'} CP"
        )
        verdict = json.loads((d / "verdict.json").read_text())
        assert verdict["equivalent"] == run.runs[mode].equivalent
    assert (out / "report.md").read_text().startswith("The closed-loop CP")


def test_a_model_of_train_target_is_validated_in_its_own_group(cli, tmp_path, monkeypatch):
    from cyberplayer.pipelines.target import train_target

    _tiny(monkeypatch)
    out = tmp_path / "run"
    train_target(
        "VT2",
        out,
        mode="closed_loop",
        blocks=1,
        calibration_blocks=1,
        overrides={"max_trials": 8, "min_trials": 8},
        workers=1,
        progress=False,
        trials=10,
        duration_s=10.0,
    )
    r = cli(
        "validate",
        "--model",
        out / "model.pt",
        "--trials",
        3,
        "--duration",
        10,
        "--out",
        tmp_path / "v",
        "--no-progress",
    )
    assert r.returncode == 0, r.stderr
    summary = (tmp_path / "v" / "summary.json").read_text()
    assert '"closed_loop"' in summary and "VT2" in r.stdout
    import json

    cfg = json.loads(summary)["config"]
    assert cfg["group"] == "1,3,4,2" and cfg["mode"] == "closed_loop"
    a = cli(
        "assess",
        "--model",
        out / "model.pt",
        "--blocks",
        1,
        "--trials",
        3,
        "--duration",
        10,
        "--workers",
        1,
        "--out",
        tmp_path / "a",
        "--no-progress",
    )
    assert a.returncode == 0, a.stderr
    assessed = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert list(assessed["modes"]) == ["closed_loop"] and "VT2" in a.stdout
    # Told otherwise, it plays where it is told.
    b = cli(
        "validate",
        "--model",
        out / "model.pt",
        "--members",
        "5,6,7,2",
        "--mode",
        "shadow",
        "--trials",
        3,
        "--duration",
        10,
        "--out",
        tmp_path / "b",
        "--no-progress",
    )
    assert b.returncode == 0, b.stderr
    told = json.loads((tmp_path / "b" / "summary.json").read_text())["config"]
    assert told["group"] == "5,6,7,2" and told["mode"] == "shadow"


def test_every_calibration_candidate_failing_writes_what_it_found(tmp_path, monkeypatch):
    from cyberplayer.pipelines import target as target_mod

    def failing(*args, **kwargs):
        def evaluate(x):
            raise CyberplayerError("no usable trial")

        return evaluate

    monkeypatch.setattr(target_mod, "proxy_evaluator", failing)
    out = tmp_path / "run"
    with pytest.raises(CyberplayerError, match="every closed_loop calibration candidate failed"):
        target_mod.train_target("VT4", out, blocks=1, progress=False)
    assert (out / "calibration.csv").is_file() and "no usable trial" in (
        out / "calibration.csv"
    ).read_text()
    assert not (out / "model.pt").exists()
    assert CALIBRATION_BLOCKS * CALIBRATION_TRIALS < SEED_STRIDE
