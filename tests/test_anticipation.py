"""Anticipation lead calibration: known answers, determinism, the trainer's use of it."""

from dataclasses import replace

import numpy as np
import pytest

from cyberplayer.core.constants import DT, n_steps
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game.presets import group
from cyberplayer.learn import DQNTrainer, preset
from cyberplayer.learn.anticipation import GAIN, calibrate_lead
from cyberplayer.learn.dqn import lead_calibration

from .conftest import SHARED


class StillSignature:
    """A motor signature that never moves: a VT with it only follows its neighbours."""

    name = "still"

    def generate(self, duration_s, rng):
        z = np.zeros(n_steps(duration_s))
        return z, z.copy()


def test_a_pure_follower_needs_no_lead():
    # With a signature that never moves, the target and its detached copy get the same
    # inputs from the same start: the same trajectory, so no delay at all.
    members = group("training")
    members[-1] = replace(members[-1], signature=StillSignature())
    cal = calibrate_lead(members, n_trials=8, duration_s=20.0)
    assert cal.copy_delay == pytest.approx(0.0, abs=1e-9)
    assert cal.target_lag_s == pytest.approx(cal.copy_lag_s, abs=1e-12)
    assert cal.lead == 0


def test_a_vt_its_neighbours_follow_is_lagged_by_its_copy_and_calibration_is_deterministic():
    members = group("training")
    a = calibrate_lead(members, n_trials=30, duration_s=30.0)
    b = calibrate_lead(members, n_trials=30, duration_s=30.0)
    assert a == b
    # The copy lags the neighbours more than the followed target (both behind them).
    assert a.copy_lag_s < a.target_lag_s
    assert a.copy_delay == pytest.approx((a.target_lag_s - a.copy_lag_s) / DT)
    assert a.copy_delay > 2.0
    assert a.lead == round(GAIN * a.copy_delay)
    assert calibrate_lead(members, n_trials=30, duration_s=30.0, seed=1) != a
    for kwargs, match in (({"n_trials": 0}, "at least one trial"), ({"gain": 0.0}, "positive")):
        with pytest.raises(CyberplayerError, match=match):
            calibrate_lead(members, **kwargs)


def test_the_default_preset_calibrates_and_an_explicit_lead_fixes_it():
    cfg = preset("dqn_signature", max_trials=1)
    assert cfg.game.anticipation == "calibrated"
    tr = DQNTrainer(cfg, seed=0)
    cal = lead_calibration(cfg)
    # The built-in VT4 gets the 6 samples its shipped CP was trained with.
    assert cal.lead == 6 and tr.target_lead == tr.signature_lead == 6
    meta = tr.metadata()
    assert meta["lead_calibration"]["lead"] == 6 and meta["target_lead"] == 6
    fixed = preset("dqn_signature", target_lead=2)
    assert fixed.game.anticipation == "fixed"
    tr2 = DQNTrainer(fixed, seed=0)
    assert (tr2.target_lead, tr2.signature_lead, tr2.calibration) == (2, 6, None)
    assert "lead_calibration" not in tr2.metadata()
    # The paper's CP (no signature input) is never calibrated.
    tr3 = DQNTrainer(preset("dqn_signature", signature_input=False), seed=0)
    assert tr3.calibration is None
    with pytest.raises(CyberplayerError, match="unknown anticipation"):
        preset("dqn_signature", anticipation="psychic")
    with pytest.raises(CyberplayerError, match=r"target_lead must be a whole number in \[0,"):
        preset("dqn_signature", target_lead=-1)


def test_a_slow_human_mover_gets_a_short_lead(tmp_path):
    mat = SHARED / "reference-data" / "mirrorgame" / "reference2.mat"
    if not mat.is_file():
        pytest.skip("../shared reference data not available")
    from cyberplayer.game.signature.fit import fit_signature, read_recordings

    path = tmp_path / "person.npz"
    # The rule was fitted on the plain signature fit (docs/lab/experiments.md, "The lead
    # calibrated per target").
    fit_signature(read_recordings(mat, index=1), seed=0, equalise=False).signature.save(path)
    cfg = preset("dqn_signature", target_signature=str(path))
    cal = lead_calibration(cfg)
    # reference2.mat recording 1 mostly follows its neighbours (docs/lab/experiments.md).
    assert 0.4 < cal.copy_delay < 1.2 and cal.lead == 1
    assert DQNTrainer(cfg, seed=0).target_lead == 1
