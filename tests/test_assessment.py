"""The equivalence test and ``cyberplayer assess``: known answers on synthetic and real data."""

from __future__ import annotations

import importlib.metadata
import json

import numpy as np
import pytest

import cyberplayer
from cyberplayer.analysis.stats import equivalence_test
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.evaluation.assessment import AssessConfig, assess
from cyberplayer.game import presets
from cyberplayer.io.files import sha256_file
from cyberplayer.learn.vt_player import VirtualTrainerPlayer

# ----------------------------------------------------------------- synthetic paired data


def _pairs(n: int, shift_sd: float, noise_sd: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    target = rng.normal(0.05, 0.01, n)  # sd 0.01: the unit of the margin
    cp = target + shift_sd * 0.01 + rng.normal(0.0, noise_sd * 0.01, n)
    return cp, target


def test_equivalent_when_the_difference_is_small_and_the_trials_many() -> None:
    cp, target = _pairs(1200, 0.0, 1.0, 1)
    e = equivalence_test(cp, target, margin=0.2)
    assert e.equivalent
    assert -0.2 < e.ci90_sd[0] < e.diff_sd < e.ci90_sd[1] < 0.2
    assert e.n == 1200 and e.p < 0.05
    assert e.scale == pytest.approx(np.std(target, ddof=1))


def test_not_equivalent_when_the_difference_exceeds_the_margin() -> None:
    cp, target = _pairs(1200, 0.5, 1.0, 2)
    e = equivalence_test(cp, target, margin=0.2)
    assert not e.equivalent
    assert e.diff_sd == pytest.approx(0.5, abs=0.1)
    assert e.ci90_sd[0] > 0.2  # the whole interval beyond the margin
    assert e.p > 0.5


def test_too_few_trials_are_not_evidence_of_equivalence() -> None:
    # The same CP as in the first test, 12 trials: no significant difference, yet the
    # interval is far wider than the margin.
    from scipy import stats

    cp, target = _pairs(12, 0.0, 1.0, 3)
    assert stats.wilcoxon(cp, target).pvalue > 0.05
    e = equivalence_test(cp, target, margin=0.2)
    assert not e.equivalent
    assert e.ci90_sd[1] - e.ci90_sd[0] > 0.4


def test_tost_size_at_the_margin_is_alpha() -> None:
    # True difference exactly at the margin: the verdict "equivalent" is a type I error,
    # which two one-sided tests at alpha = 0.05 make in at most (about) 5% of samples.
    # The scale is fixed (target values with sd exactly 1) so the margin is exact.
    rng = np.random.default_rng(4)
    base = rng.normal(size=40)
    base = (base - base.mean()) / base.std(ddof=1)
    hits = sum(
        equivalence_test(base + 0.2 + rng.normal(0, 0.5, 40), base, margin=0.2).equivalent
        for _ in range(2000)
    )
    assert 0.03 < hits / 2000 < 0.07


def test_interval_duality_with_the_t_distribution() -> None:
    from scipy import stats

    cp, target = _pairs(50, 0.1, 1.0, 5)
    e = equivalence_test(cp, target, margin=0.3)
    d = cp - target
    lo, hi = stats.t.interval(0.9, 49, loc=d.mean(), scale=stats.sem(d))
    s = np.std(target, ddof=1)
    assert e.ci90_sd == pytest.approx((lo / s, hi / s))
    assert e.equivalent == (-0.3 < lo / s and hi / s < 0.3)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"margin": 0.0}, "margin must be > 0"),
        ({"margin": float("nan")}, "margin must be > 0"),
        ({"alpha": 0.5}, "alpha must be in"),
    ],
)
def test_bad_arguments_are_refused(kwargs: dict[str, float], message: str) -> None:
    cp, target = _pairs(20, 0.0, 1.0, 6)
    with pytest.raises(CyberplayerError, match=message):
        equivalence_test(cp, target, **kwargs)


def test_a_constant_target_has_no_scale() -> None:
    with pytest.raises(CyberplayerError, match="does not vary"):
        equivalence_test([1.0, 2.0, 3.0], [1.0, 1.0, 1.0])


# -------------------------------------------------------------------- the assessment


def test_vt4_itself_in_closed_loop_is_equivalent_and_the_detached_copy_is_not() -> None:
    # A "CP" that is VT4's control law with an independent signature draw: in closed loop
    # (its neighbours follow it) it is VT4 playing another trial and must come out
    # equivalent; in shadow mode (followed by nobody) it is the detached copy, which lags.
    vt4 = VirtualTrainerPlayer(presets.group("validation")[-1].params)
    cfg = AssessConfig(blocks=3, trials=40, duration_s=30.0, seed=31_000, margin=0.35)
    res = assess(vt4, cfg, workers=2)
    closed, shadow = res.modes["closed_loop"], res.modes["shadow"]
    assert closed.equivalence["phase_error"].n == 120
    assert closed.all_equivalent, {k: e.ci90_sd for k, e in closed.equivalence.items()}
    lag = shadow.equivalence["time_lag"]
    assert not lag.equivalent and lag.ci90_sd[1] < -0.5


def test_blocks_are_disjoint_and_the_result_does_not_depend_on_workers(pretrained) -> None:
    cfg = AssessConfig(blocks=2, trials=4, duration_s=12.0, seed=7, modes=("closed_loop",))
    one = assess(pretrained, cfg, workers=1)
    two = assess(pretrained, cfg, workers=2)
    blocks = one.modes["closed_loop"].blocks
    assert [b.seed for b in blocks] == [7, 11]
    for name, e in one.modes["closed_loop"].equivalence.items():
        assert e == two.modes["closed_loop"].equivalence[name]
    # Block 1 is exactly a validation run on seed 11.
    from cyberplayer.evaluation.validation import ValidationConfig, validate

    v = validate(
        pretrained, ValidationConfig(n_trials=4, duration_s=12.0, seed=11, mode="closed_loop")
    )
    np.testing.assert_array_equal(blocks[1].metrics["cp"]["rms"], v.metrics["cp"]["rms"])
    # Each trial's count of the target's neighbours is that trial's graph's.
    np.testing.assert_array_equal(
        blocks[1].metrics["target"]["n_neighbours"], [len(nb) for nb in v.neighbours]
    )


def test_the_differences_by_neighbour_count_are_those_of_each_subset() -> None:
    from cyberplayer.evaluation.assessment import Block, ModeAssessment
    from cyberplayer.evaluation.validation import PAPER_METRICS

    rng = np.random.default_rng(4)
    n = 90
    counts = np.repeat([1.0, 2.0, 3.0], 30)
    target = {k: rng.normal(0, 1, n) for k in PAPER_METRICS}
    # The CP is +0.5 target sd off with one neighbour and exactly the target otherwise.
    cp = {
        k: v + np.where(counts == 1, 0.5 * np.std(v[counts == 1], ddof=1), 0.0)
        for k, v in target.items()
    }
    zeros = np.zeros(n)
    metrics = {
        who: {**m, "degenerate": zeros, "n_neighbours": counts}
        for who, m in (("cp", cp), ("target", target))
    }
    block = Block(index=0, seed=0, checks={}, p={}, cp_mean={}, metrics=metrics)
    ma = ModeAssessment(mode="shadow", blocks=[block], equivalence={})
    ma.equivalence = {k: equivalence_test(cp[k], target[k]) for k in PAPER_METRICS}
    by = ma.by_neighbour_count()
    assert sorted(by) == [1, 2, 3]
    assert by[1]["rms"].diff_sd == pytest.approx(0.5) and by[1]["rms"].n == 30
    assert by[2]["rms"].diff_sd == 0.0 and by[3]["phase_error"].diff_sd == 0.0
    assert by[1]["rms"].ci90_sd[0] == pytest.approx(0.5)  # a constant shift: no spread
    assert sorted(ma.by_neighbour_count(min_trials=31)) == []


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"blocks": 0}, "blocks must be an integer >= 1"),
        ({"margin": -0.1}, "margin must be > 0"),
        ({"modes": ("shadow", "sideways")}, "unknown mode 'sideways'"),
        ({"modes": ()}, "at least one mode"),
        ({"trials": 1}, "at least 2 trials"),
    ],
)
def test_bad_config_is_refused(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(CyberplayerError, match=message):
        AssessConfig(**kwargs)  # type: ignore[arg-type]


# ------------------------------------------------------------------- the command line


def test_assess_command_writes_every_file(cli, tmp_path) -> None:
    out = tmp_path / "a"
    r = cli(
        "assess",
        "--blocks",
        "2",
        "--trials",
        "3",
        "--duration",
        "12",
        "--seed",
        "50",
        "--workers",
        "1",
        "--no-progress",
        "--out",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    for name in ("summary.json", "blocks.csv", "trials.csv", "report.md", "equivalence.png"):
        assert (out / name).is_file(), name
    s = json.loads((out / "summary.json").read_text())
    assert set(s["modes"]) == {"shadow", "closed_loop"}
    eq = s["modes"]["shadow"]["equivalence"]["rms"]
    assert len(eq["ci90_sd"]) == 2 and isinstance(eq["equivalent"], bool)
    assert s["policy"]["closed_loop"]["source"].endswith("pretrained_cp_closed_loop.pt")
    assert s["policy"]["shadow"]["source"].endswith("pretrained_cp.pt")
    for mode in ("shadow", "closed_loop"):  # the shipped model's file, named by its hash
        shipped = cyberplayer.pretrained_policy_path(mode)
        assert s["policy"][mode]["source_sha256"] == sha256_file(shipped)
    assert s["provenance"]["torch"] == importlib.metadata.version("torch")
    assert {"gymnasium", "pyarrow"} <= set(s["provenance"])
    rows = (out / "blocks.csv").read_text().splitlines()
    assert rows[0].startswith("mode,block,seed,gate,p_phase_error") and len(rows) == 5
    trials = (out / "trials.csv").read_text().splitlines()
    assert len(trials) == 1 + 2 * 2 * 3 * 2  # modes x blocks x trials x players
    assert trials[0].startswith("mode,block,trial_seed,player,n_neighbours,phase_error")
    assert {row.split(",")[4] for row in trials[1:]} <= {"1", "2", "3"}
    assert "shadow" in r.stdout and "closed_loop" in r.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--model", "missing.pt"], "missing.pt"),
        (["--margin", "0"], "must be a positive number"),
        (["--margin", "-1"], "must be a positive number"),
        (["--blocks", "0"], "blocks"),
        (["--modes", "shadow,upside_down"], "unknown mode 'upside_down'"),
        (["--max-neighbours", "2"], "neighbour slots, not 2"),
    ],
)
def test_assess_bad_input_exits_2_and_writes_nothing(cli, tmp_path, args, message) -> None:
    out = tmp_path / "a"
    r = cli(
        "assess",
        *args,
        "--blocks" if "--blocks" not in args else "--trials",
        "1" if "--blocks" not in args else "3",
        "--out",
        str(out),
    )
    assert r.returncode == 2
    assert message in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_assess_refuses_a_file_that_is_not_a_cp(cli, tmp_path) -> None:
    bogus = tmp_path / "model.pt"
    bogus.write_text("t,x\n0,0\n")
    r = cli("assess", "--model", str(bogus), "--blocks", "1", "--out", str(tmp_path / "a"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "a").exists()


def test_assess_applies_validates_slot_rules_to_a_larger_group(cli, tmp_path) -> None:
    # Five players: VT4 could have 4 neighbours, the shipped CP has 3 slots. As in
    # validate, random graphs are redrawn to fit the slots, and a fixed graph that gives
    # VT4 four neighbours is refused.
    ok = cli(
        "assess",
        "--members",
        "1,2,3,5,4",
        "--blocks",
        "1",
        "--trials",
        "3",
        "--duration",
        "10",
        "--modes",
        "shadow",
        "--out",
        str(tmp_path / "a"),
    )
    assert ok.returncode == 0, ok.stderr
    # The resolved configuration names the group that played, not the default preset.
    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["config"]["group"] == "1,2,3,5,4"
    bad = cli(
        "assess",
        "--members",
        "1,2,3,5,4",
        "--topology",
        "complete",
        "--blocks",
        "1",
        "--trials",
        "3",
        "--duration",
        "10",
        "--out",
        str(tmp_path / "b"),
    )
    assert bad.returncode == 2 and "use max_neighbours >= 4" in bad.stderr, bad.stderr
    assert not (tmp_path / "b").exists()
