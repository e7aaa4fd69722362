"""The closed-loop signature gain's search rule (cyberplayer.pipelines.gain_calibration)."""

from __future__ import annotations

import pytest

from cyberplayer.pipelines.gain_calibration import GAIN_RANGE, GAIN_STEP, GainCandidate, next_gain

METRICS = ("phase_error", "rms", "time_lag", "max_xcov", "group_sync")


def _cand(gain: float, rms: float, k: float, score: float = 0.3) -> GainCandidate:
    diff = dict.fromkeys(METRICS, 0.0) | {"rms": rms, "max_xcov": k}
    return GainCandidate(gain, diff, dict.fromkeys(METRICS, score), 0.0)


def test_the_first_step_follows_the_imbalance():
    # Too far from the neighbours and too little coordinated: less weight on the signature.
    assert next_gain(_cand(1.02, 0.25, -0.15)) == pytest.approx(1.02 - GAIN_STEP)
    # Too coordinated: more.
    assert next_gain(_cand(1.02, -0.05, 0.25)) == pytest.approx(1.02 + GAIN_STEP)


def test_the_third_candidate_is_the_secant_root_within_two_steps():
    a, b = _cand(1.00, 0.30, -0.10), _cand(0.97, 0.10, 0.00)  # imbalance 0.4 -> 0.1
    assert next_gain(a, b) == pytest.approx(0.96)  # root at 0.96
    far = _cand(0.97, 0.38, -0.01)  # nearly flat: the root would be far away
    assert next_gain(a, far) == pytest.approx(0.97 - 2 * GAIN_STEP)


def test_a_reversed_slope_steps_beyond_the_better_candidate():
    a = _cand(1.00, 0.10, 0.00, score=0.3)
    better = _cand(0.97, 0.20, 0.00, score=0.2)  # imbalance rose when it should fall
    assert next_gain(a, better) == pytest.approx(0.94)
    worse = _cand(0.97, 0.20, 0.00, score=0.4)
    assert next_gain(a, worse) == pytest.approx(1.03)


def test_gains_stay_in_range_and_on_the_grid():
    lo, hi = GAIN_RANGE
    assert next_gain(_cand(lo, 0.5, -0.5)) == lo  # pinned: calibrate_gain stops there
    assert next_gain(_cand(hi, -0.5, 0.5)) == hi
    g = next_gain(_cand(1.0, 0.31, -0.1), _cand(0.97, 0.12, 0.0))
    assert round(g / 0.005) * 0.005 == pytest.approx(g)
