"""The observer test (cyberplayer.evaluation.observer): known answers of the features and
the AUC, and the two sanity rows on VT trials with a fixed seed."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from cyberplayer.core.constants import DT
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.evaluation import observer as O
from cyberplayer.game.graphs import neighbour_mean_matrix
from cyberplayer.game.presets import group
from cyberplayer.game.simulation import simulate


def _sine(f_hz: float, amp: float, n: int, delay_s: float = 0.0) -> np.ndarray:
    t = np.arange(n) / O.FS
    return amp * np.sin(2 * np.pi * f_hz * (t - delay_s))[None, :]


def test_features_of_a_sine_are_its_known_values() -> None:
    f, amp = 0.75, 0.3
    nb = _sine(f, amp, 1000)
    x = _sine(f, amp, 1000, delay_s=0.3)  # follows the neighbours 0.3 s later
    feats = O.window_features(x, nb, O.FS, 4.0)
    col = {name: feats[:, k] for k, name in enumerate(O.FEATURES)}
    w = 2 * np.pi * f
    # Finite differences of a slow sine: sd of the k-th derivative A w^k / sqrt 2 (1%).
    np.testing.assert_allclose(col["vel_sd"], amp * w / np.sqrt(2), rtol=0.05)
    np.testing.assert_allclose(col["acc_sd"], amp * w**2 / np.sqrt(2), rtol=0.05)
    np.testing.assert_allclose(col["jerk_sd"], amp * w**3 / np.sqrt(2), rtol=0.05)
    np.testing.assert_allclose(col["dominant_hz"], f, atol=0.1)
    np.testing.assert_allclose(col["vel_zero_crossing_hz"], 2 * f, atol=0.26)
    np.testing.assert_allclose(col["xcorr_lag_s"], 0.3, atol=0.031)
    np.testing.assert_allclose(col["phase_diff"], -w * 0.3, atol=0.1)
    assert (col["phase_locking"] > 0.95).all()
    assert (col["jerk_power_above_3hz"] < 0.01).all()
    # White noise puts the jerk's power at high frequency.
    noisy = x + np.random.default_rng(0).normal(0, 1e-3, x.shape)
    nf = O.window_features(noisy, nb, O.FS, 4.0)[:, O.FEATURES.index("jerk_power_above_3hz")]
    assert (nf > 0.9).all()


def test_weighted_auc_is_sklearns() -> None:
    rng = np.random.default_rng(1)
    y = rng.integers(0, 2, 300)
    s = np.round(rng.normal(size=300) + y, 1)  # ties
    w = rng.integers(0, 4, (3, 300)).astype(float)
    got = O.weighted_auc(y, s, w)
    want = [roc_auc_score(y, s, sample_weight=row) for row in w]
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_resample_hits_the_slower_clock() -> None:
    x = np.arange(34, dtype=float)[None, :] / O.FS  # x(t) = t
    r = O.resample(x, 13.0)
    np.testing.assert_allclose(r[0], np.arange(r.shape[1]) / 13.0, atol=1e-12)
    assert r.shape[1] == 13  # 33 steps of 0.03 s = 0.99 s: 0 .. 12 / 13 s


def test_bad_input_is_one_clear_error() -> None:
    with pytest.raises(CyberplayerError, match="of one shape"):
        O.ObservedTrials(np.zeros((2, 10)), np.zeros((2, 11)))
    x = O.ObservedTrials(np.zeros((6, 700)), np.zeros((6, 700)))
    with pytest.raises(CyberplayerError, match="unknown observer row"):
        O.observer_test(x, x, rows=("cq",))


@pytest.fixture(scope="module")
def vt4_trials() -> O.ObservedTrials:
    """VT4 in the validation group: 16 trials of 24 s (fixed seed)."""
    res = simulate(group("validation"), n_trials=16, duration_s=24.0, seed=110_031_000)
    target = len(res.names) - 1
    W = neighbour_mean_matrix(np.asarray(res.graphs))[:, target, :]
    nb = np.einsum("bj,bjs->bs", W, res.x)
    return O.ObservedTrials(res.x[:, target], nb)


def test_sanity_rows_self_near_half_noise_detected(vt4_trials: O.ObservedTrials) -> None:
    cfg = O.ObserverConfig(seed=110_031_001, n_boot=200, n_splits=4, max_iter=50)
    res = O.observer_test(vt4_trials, vt4_trials, cfg, rows=("self", "noise"))
    for rate in cfg.rates:
        self_row, noise_row = res.row("self", rate), res.row("noise", rate)
        assert self_row.n_trials == (8, 8)
        # The target against itself on other seeds: within 0.5 +- 0.2 (8 against 8
        # trials of 6 windows: over seeds 110_031_001..006 the window AUC ranged
        # 0.37..0.64, and this seed, the first one tried, gives 0.63 and 0.64).
        assert 0.3 <= self_row.window_auc <= 0.7
        # 1 mm of white position noise: detected, the interval well above 0.5.
        assert noise_row.window_auc > 0.9
        assert noise_row.window_ci[0] > 0.8
    # Deterministic: the same seed, the same figures.
    again = O.observer_test(vt4_trials, vt4_trials, cfg, rows=("self",))
    assert again.row("self").window_auc == res.row("self").window_auc


def test_a_jerky_copy_is_told_apart_by_its_jerk(vt4_trials: O.ObservedTrials) -> None:
    """Add an acceleration that flips between +1 and -1 units/s^2 every 0.03 s step (the
    step-to-step jumps of a CP choosing among nine accelerations): a position change of
    0.25 * DT^2 = 0.2 mm at most, and the observer sees it by the acceleration and jerk."""
    x = vt4_trials.x
    k = np.arange(x.shape[1])
    jerky = x + 0.25 * DT**2 * (-1.0) ** k
    np.testing.assert_allclose(np.diff(jerky - x, 2, axis=1)[0, :2], DT**2 * np.array([1, -1]))
    cp = O.ObservedTrials(jerky, vt4_trials.neighbours)
    cfg = O.ObserverConfig(seed=110_031_002, n_boot=100, n_splits=4, max_iter=50, rates=(O.FS,))
    res = O.observer_test(cp, vt4_trials, cfg, rows=("cp",))
    row = res.row("cp")
    assert row.window_auc > 0.9
    top = max(row.group_importance, key=row.group_importance.__getitem__)
    assert top in ("acceleration", "jerk")
