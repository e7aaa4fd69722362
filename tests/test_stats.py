"""Known-answer tests of the validation statistics (cyberplayer.analysis.stats)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as sps

from cyberplayer.analysis import stats as st
from cyberplayer.core.errors import CyberplayerError

# --------------------------------------------------------------------------- outliers


def test_remove_outliers_known_set() -> None:
    values = [1.0] * 9 + [10.0]  # mean 1.9, sd sqrt(8.1) = 2.846; 8.1 > 2.5 * 2.846
    res = st.remove_outliers(values)
    assert res.mean == pytest.approx(1.9) and res.sd == pytest.approx(math.sqrt(8.1))
    assert res.kept.tolist() == [1.0] * 9
    assert res.mask.tolist() == [True] * 9 + [False]
    assert res.outliers.tolist() == [False] * 9 + [True]
    kept, mask = res  # unpacks as a pair
    assert kept is res.kept and mask is res.mask


def test_remove_outliers_threshold_is_strict() -> None:
    # symmetric set: +-a at distance exactly k sd is kept, only "more than" is removed
    x = np.array([-1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    sd = x.std(ddof=1)
    assert st.remove_outliers(x, n_sd=1.0 / sd).mask.all()
    assert st.remove_outliers(x, n_sd=0.99 / sd).mask.tolist() == [False, False] + [True] * 4
    assert st.remove_outliers(np.full(5, 3.0)).mask.all()  # constant: nothing removed


def test_remove_outliers_bad_input() -> None:
    with pytest.raises(CyberplayerError, match="non-finite"):
        st.remove_outliers([1.0, np.nan, 2.0])
    with pytest.raises(ValueError, match="1-D"):
        st.remove_outliers(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="n_sd"):
        st.remove_outliers([1.0, 2.0], n_sd=0)


# --------------------------------------------------------------------------- Wilcoxon


def test_wilcoxon_hand_computed_exact() -> None:
    # d = 1, -2, 3, 4, 5: ranks 1..5, W+ = 13, W- = 2; exact two-sided p = 2 * 3 / 32
    res = st.paired_wilcoxon([1, 0, 3, 4, 5], [0, 2, 0, 0, 0], n_sd=None)
    assert (res.W, res.W_minus, res.statistic) == (13.0, 2.0, 2.0)
    assert res.p == pytest.approx(6 / 32)
    assert res.effect_size == pytest.approx(11 / 15)
    assert res.n == 5 and res.n_nonzero == 5 and res.method == "exact"


def test_wilcoxon_hand_computed_ties_and_zero() -> None:
    # d = 0, 1, -1, 2, 2, -3, 4: the zero is dropped; |d| ranks 1.5 1.5 3.5 3.5 5 6
    cp = np.array([5.0, 1, -1, 2, 2, -3, 4])
    target = np.array([5.0, 0, 0, 0, 0, 0, 0])
    res = st.paired_wilcoxon(cp, target, n_sd=None, method="asymptotic")
    assert res.W == 14.5 and res.W_minus == 6.5 and res.n == 7 and res.n_nonzero == 6
    var = 6 * 7 * 13 / 24 - (2 * (2**3 - 2)) / 48  # 22.5
    z = (14.5 - 10.5 - 0.5) / math.sqrt(var)
    assert res.z == pytest.approx(z)
    assert res.p == pytest.approx(2 * sps.norm.sf(z))
    assert res.r_z == pytest.approx(z / math.sqrt(6))
    assert res.effect_size == pytest.approx((14.5 - 6.5) / 21)


def _pairs_with_w_plus(n: int, w_plus: int) -> tuple[np.ndarray, np.ndarray]:
    """n pairs whose differences have distinct |d| = rank and positive ranks summing to W+."""
    signs = -np.ones(n)
    left = w_plus
    for r in range(n, 0, -1):
        if r <= left:
            signs[r - 1] = 1.0
            left -= r
    assert left == 0
    d = signs * np.arange(1, n + 1) * 0.001
    target = np.linspace(0.7, 0.9, n)
    return target + d, target


@pytest.mark.parametrize(
    ("w_plus", "p", "effect"),
    [(732, 0.753, -0.049), (606, 0.171, -0.213), (593, 0.139, -0.230), (801, 0.798, 0.040)],
)
def test_wilcoxon_reproduces_paper_triples(w_plus: int, p: float, effect: float) -> None:
    """The paper's W(54) triples are n = 55 pairs, W = W+, rank-biserial effect size."""
    cp, target = _pairs_with_w_plus(55, w_plus)
    res = st.paired_wilcoxon(cp, target, n_sd=None)
    assert res.W == w_plus and res.n == 55 and res.method == "asymptotic"
    assert round(res.p, 3) == p
    assert round(res.effect_size, 3) == effect
    # Z / sqrt(n) is a different, smaller number
    assert abs(res.r_z) < abs(res.effect_size)


def test_wilcoxon_p_matches_scipy_asymptotic() -> None:
    rng = np.random.default_rng(0)
    cp, target = rng.normal(size=(2, 60))
    res = st.paired_wilcoxon(cp, target, n_sd=None)
    ref = sps.wilcoxon(cp, target, correction=True, method="asymptotic")
    assert res.p == pytest.approx(ref.pvalue)
    assert res.p == pytest.approx(2 * sps.norm.sf(abs(res.z)))
    assert res.statistic == min(res.W, res.W_minus)
    assert res.W + res.W_minus == 60 * 61 / 2


def test_wilcoxon_outlier_removes_pair() -> None:
    target = np.linspace(0.7, 0.9, 30)  # no outliers
    cp = target + 0.01 * np.sin(np.arange(30.0))
    cp[4] = 5.0  # an outlier of cp only, paired with an ordinary target value
    assert st.remove_outliers(target).mask.all()
    res = st.paired_wilcoxon(cp, target)
    assert res.n == 29 and not res.kept[4] and res.kept.sum() == 29
    assert res.cp.n == res.target.n == 29 and res.cp_all.n == 30
    assert res.target.mean == pytest.approx(np.delete(target, 4).mean())
    assert res.cp_all.mean == pytest.approx(cp.mean())
    assert "W(28)" in str(res)
    full = st.paired_wilcoxon(cp, target, n_sd=None)
    assert full.n == 30


def test_wilcoxon_bad_input() -> None:
    with pytest.raises(ValueError, match="trials"):
        st.paired_wilcoxon([1.0, 2.0, 3.0], [1.0, 2.0])
    with pytest.raises(CyberplayerError, match="non-finite"):
        st.paired_wilcoxon([1.0, np.nan, 3.0], [1.0, 2.0, 3.0])
    with pytest.raises(CyberplayerError, match="non-zero difference"):
        st.paired_wilcoxon([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="method"):
        st.paired_wilcoxon([1.0, 2.0, 3.0], [0.0, 0.0, 0.0], method="bogus")  # type: ignore[arg-type]


# --------------------------------------------------------------------------- power


def test_trials_for_power_known_normal_values() -> None:
    # (z_0.975 + z_0.8)^2 / 0.5^2 = 31.40 -> 32 pairs; Wilcoxon: / (3 / pi) -> 32.88 -> 33
    assert st.trials_for_power(0.5, power=0.8, test="t") == 32
    assert st.trials_for_power(0.5, power=0.8) == 33
    # power 0.9: 42.03 -> 43, Wilcoxon 44.01 -> 45
    assert st.trials_for_power(0.5, power=0.9, test="t") == 43
    assert st.trials_for_power(0.5, power=0.9) == 45
    assert st.trials_for_power(-0.5, power=0.9) == 45  # the sign does not matter


def test_trials_for_power_monotonic() -> None:
    by_effect = [st.trials_for_power(d) for d in (0.2, 0.3, 0.5, 0.8, 1.2)]
    assert by_effect == sorted(by_effect, reverse=True) and len(set(by_effect)) == 5
    by_power = [st.trials_for_power(0.4, power=p) for p in (0.5, 0.7, 0.8, 0.9, 0.95)]
    assert by_power == sorted(by_power) and len(set(by_power)) == 5
    by_alpha = [st.trials_for_power(0.4, alpha=a) for a in (0.01, 0.05, 0.1)]
    assert by_alpha == sorted(by_alpha, reverse=True)


def test_trials_for_power_t_method() -> None:
    n_t = st.trials_for_power(0.5, power=0.9, test="t", method="t")
    assert n_t >= st.trials_for_power(0.5, power=0.9, test="t")
    assert st.paired_power(n_t, 0.5, test="t", method="t") >= 0.9
    assert st.paired_power(n_t - 1, 0.5, test="t", method="t") < 0.9
    assert n_t == 44  # G*Power, paired t test, d = 0.5, alpha 0.05, power 0.9


def test_paired_power_monotonic_and_consistent() -> None:
    powers = [st.paired_power(n, 0.4) for n in (10, 20, 40, 80)]
    assert powers == sorted(powers)
    n = st.trials_for_power(0.4, power=0.9)
    assert st.paired_power(n, 0.4) >= 0.9 > st.paired_power(n - 1, 0.4)
    assert st.paired_power(30, 0.0) == pytest.approx(0.05)


def test_power_analysis_from_data() -> None:
    rng = np.random.default_rng(2)
    target = rng.normal(0.80, 0.05, 60)
    cp = target + rng.normal(0.02, 0.04, 60)
    pa = st.power_analysis(cp, target)
    d = cp - target
    kept = st.remove_outliers(cp).mask & st.remove_outliers(target).mask
    assert pa.effect_size == pytest.approx(d[kept].mean() / d[kept].std(ddof=1))
    assert pa.n_trials == st.trials_for_power(pa.effect_size, 0.9, 0.05)
    assert pa.n_observed == int(kept.sum())
    assert 0.0 < pa.observed_power < 1.0


def test_power_bad_input() -> None:
    with pytest.raises(ValueError, match="effect_size"):
        st.trials_for_power(0.0)
    with pytest.raises(ValueError, match="power"):
        st.trials_for_power(0.5, power=1.0)
    with pytest.raises(ValueError, match="alpha"):
        st.trials_for_power(0.5, alpha=0.0)
    with pytest.raises(ValueError, match="test"):
        st.trials_for_power(0.5, test="z")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="constant"):
        st.power_analysis([1.0, 2.0, 3.0], [0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="non-finite"):
        st.power_analysis([1.0, np.inf, 3.0], [0.0, 1.0, 2.0])
