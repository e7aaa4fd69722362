"""Statistics of the validation: outlier removal, paired Wilcoxon test, power analysis.

The paper (section 4.2) compares the cyber player (CP) with the target virtual trainer
(VT4) over 60 paired trials: outliers more than 2.5 standard deviations from the mean are
removed, then a Wilcoxon signed-rank test is reported with W, p and an effect size; the
number of trials came from a power analysis on the group synchronisation index at power
0.9. Pure NumPy/SciPy.

What the published triples tell
-------------------------------
The five reported (W, p, effect size) triples, "W(54) = 732, p = 0.753, effect-size =
-0.049" and so on, are reproduced to every printed digit by

* n = 55 pairs (60 trials minus 5 outlier pairs; "54" is n - 1, written like degrees of
  freedom), or n = 50 for the time lag, whose differences are multiples of 0.03 s so that
  five pairs tie at zero and are dropped by the test;
* W = W+, the sum of the ranks of the positive differences (MATLAB ``signrank``'s
  ``signedrank``; W = 801 > n(n+1)/4 = 770 for K, so it is not the smaller of W+ and W-);
* p from the normal approximation with continuity correction (MATLAB ``signrank`` for
  n > 15), with the tie correction of the variance for the lag;
* effect size = the matched-pairs rank-biserial correlation
  r = (W+ - W-) / (n (n + 1) / 2) = 4 W+ / (n (n + 1)) - 1:
  -0.049, -0.213, -0.264, +0.040, -0.230 (the paper prints -0.040 for K: a sign slip).

Neither Z / sqrt(n) (-0.042, -0.185, -0.229, 0.034, -0.199) nor Z / sqrt(2 n) matches.
:func:`paired_wilcoxon` returns both the rank-biserial ``effect_size`` (the paper's) and
``r_z`` = Z / sqrt(n).
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import stats as sps

from cyberplayer.core.errors import CyberplayerError

__all__ = [
    "WILCOXON_ARE",
    "Equivalence",
    "GroupSummary",
    "OutlierRemoval",
    "PowerAnalysis",
    "WilcoxonResult",
    "equivalence_test",
    "paired_power",
    "paired_wilcoxon",
    "power_analysis",
    "remove_outliers",
    "trials_for_power",
]

FloatArray = NDArray[np.float64]

#: Asymptotic relative efficiency of the Wilcoxon signed-rank test to the t test for
#: normally distributed differences (Hodges & Lehmann 1956).
WILCOXON_ARE: float = 3.0 / math.pi
#: Outlier threshold of the paper, in sample standard deviations.
N_SD: float = 2.5
#: Up to this many non-zero differences MATLAB's ``signrank`` computes the exact p-value.
_MATLAB_EXACT_MAX = 15

Test = Literal["wilcoxon", "t"]
Method = Literal["normal", "t"]


def _values(x: ArrayLike, name: str, min_n: int = 1) -> FloatArray:
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CyberplayerError(f"{name} must be a 1-D array of numbers: {exc}") from exc
    if arr.ndim != 1:
        raise CyberplayerError(f"{name} must be 1-D (one value per trial), got shape {arr.shape}")
    if arr.size < min_n:
        raise CyberplayerError(f"{name} has {arr.size} values; at least {min_n} needed")
    bad = ~np.isfinite(arr)
    if bad.any():
        i = int(np.argmax(bad))
        raise CyberplayerError(
            f"{name} contains {int(bad.sum())} non-finite value(s), first at index {i}: "
            f"{arr[i]!r}; flag degenerate trials and drop them before the test"
        )
    return arr


def _n_sd(n_sd: float) -> float:
    if not (isinstance(n_sd, int | float | np.number) and math.isfinite(n_sd) and n_sd > 0):
        raise CyberplayerError(f"n_sd must be a positive number, got {n_sd!r}")
    return float(n_sd)


def _probability(value: float, name: str) -> float:
    if not (isinstance(value, int | float | np.number) and 0.0 < value < 1.0):
        raise CyberplayerError(f"{name} must be strictly between 0 and 1, got {value!r}")
    return float(value)


# --------------------------------------------------------------------------- outliers


@dataclass(frozen=True)
class OutlierRemoval:
    """Result of :func:`remove_outliers`; unpacks as ``kept, mask``.

    Attributes
    ----------
    kept : ndarray
        The values that are not outliers, in their original order.
    mask : ndarray of bool
        True for the kept values (same length as the input).
    mean, sd : float
        Mean and sample standard deviation (ddof = 1) of all the values, which define
        the threshold.
    """

    kept: FloatArray
    mask: NDArray[np.bool_]
    mean: float
    sd: float

    @property
    def outliers(self) -> NDArray[np.bool_]:
        """True for the removed values."""
        return ~self.mask

    def __iter__(self) -> Iterator[FloatArray | NDArray[np.bool_]]:
        yield self.kept
        yield self.mask


def remove_outliers(values: ArrayLike, n_sd: float = N_SD) -> OutlierRemoval:
    r"""Remove the values more than ``n_sd`` sample standard deviations from the mean.

    Parameters
    ----------
    values : array_like, shape (n,)
        One value per trial.
    n_sd : float, default 2.5
        Threshold in standard deviations (the paper's 2.5).

    Returns
    -------
    OutlierRemoval
        The kept values, the mask of kept values, and the mean and sd used.

    Notes
    -----
    One pass, not iterated: value :math:`x_i` is an outlier when

    .. math:: |x_i - \bar x| > n_{sd}\, s, \qquad
              s = \sqrt{\tfrac{1}{n - 1}\textstyle\sum_j (x_j - \bar x)^2},

    with the sample standard deviation (MATLAB's ``std``). A constant series has no
    outliers.

    References
    ----------
    .. [1] M. Lombardi, D. Liuzza, M. di Bernardo, Front. Robot. AI 8:665301 (2021),
       section 4.2. doi:10.3389/frobt.2021.665301

    Examples
    --------
    >>> kept, mask = remove_outliers([1.0] * 9 + [10.0])
    >>> kept.tolist(), mask.tolist()[-2:]
    ([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0], [True, False])
    """
    k = _n_sd(n_sd)
    x = _values(values, "values", 1)
    mean = float(x.mean())
    sd = float(x.std(ddof=1)) if x.size > 1 else 0.0
    mask = np.abs(x - mean) <= k * sd
    if sd == 0.0:
        mask = np.ones_like(mask)
    return OutlierRemoval(kept=x[mask], mask=mask, mean=mean, sd=sd)


# --------------------------------------------------------------------------- Wilcoxon


@dataclass(frozen=True)
class GroupSummary:
    """Mean, sample standard deviation and size of one group of values."""

    mean: float
    sd: float
    n: int

    @classmethod
    def of(cls, x: FloatArray) -> GroupSummary:
        """Summary of the values ``x`` (sd with ddof = 1; nan for fewer than 2 values)."""
        sd = float(x.std(ddof=1)) if x.size > 1 else math.nan
        return cls(mean=float(x.mean()) if x.size else math.nan, sd=sd, n=int(x.size))

    def __str__(self) -> str:
        return f"{self.mean:.4g} +- {self.sd:.3g} (n={self.n})"


@dataclass(frozen=True)
class WilcoxonResult:
    """Result of :func:`paired_wilcoxon` (the cp - target differences).

    Attributes
    ----------
    W : float
        W+, the sum of the ranks of the positive differences (MATLAB's ``signedrank``,
        the paper's W).
    W_minus : float
        W-, the sum of the ranks of the negative differences.
    statistic : float
        SciPy's two-sided statistic, min(W+, W-).
    p : float
        Two-sided p-value.
    z : float
        Normal-approximation statistic of W+ (continuity and tie corrected), positive
        when cp tends to exceed target.
    effect_size : float
        Matched-pairs rank-biserial correlation (W+ - W-) / (W+ + W-), in [-1, 1]: the
        paper's effect size.
    r_z : float
        The other common effect size, z / sqrt(n_nonzero).
    n : int
        Number of pairs after outlier removal (the paper prints n - 1 as "W(54)").
    n_nonzero : int
        Number of non-zero differences, the sample size of the test.
    method : str
        How p was computed: "exact" or "asymptotic" (SciPy's ``method``; "auto" if SciPy
        chose).
    kept : ndarray of bool
        Mask of the kept pairs over the input trials.
    cp, target : GroupSummary
        Per-group mean, sd and n after outlier removal.
    cp_all, target_all : GroupSummary
        Per-group mean, sd and n over all trials (what the paper's "mean +- sd" report).
    """

    W: float
    W_minus: float
    statistic: float
    p: float
    z: float
    effect_size: float
    r_z: float
    n: int
    n_nonzero: int
    method: str
    kept: NDArray[np.bool_]
    cp: GroupSummary
    target: GroupSummary
    cp_all: GroupSummary
    target_all: GroupSummary

    def __str__(self) -> str:
        return (
            f"CP {self.cp_all}; target {self.target_all}; W({self.n - 1}) = {self.W:g}, "
            f"p = {self.p:.3f}, effect-size = {self.effect_size:.3f}"
        )


def _signed_rank_z(d: FloatArray) -> tuple[float, float, float]:
    """W+, W- and the continuity- and tie-corrected z of W+ for non-zero differences."""
    ranks = sps.rankdata(np.abs(d))
    w_plus = float(ranks[d > 0].sum())
    w_minus = float(ranks[d < 0].sum())
    n = d.size
    mean = n * (n + 1) / 4.0
    _, ties = np.unique(ranks, return_counts=True)
    var = n * (n + 1) * (2 * n + 1) / 24.0 - float(np.sum(ties**3 - ties)) / 48.0
    dev = w_plus - mean
    z = (dev - 0.5 * np.sign(dev)) / math.sqrt(var) if var > 0 else 0.0
    return w_plus, w_minus, float(z)


def paired_wilcoxon(
    cp: ArrayLike,
    target: ArrayLike,
    n_sd: float | None = N_SD,
    method: Literal["matlab", "auto", "exact", "asymptotic"] = "matlab",
) -> WilcoxonResult:
    r"""The paper's test: outlier pairs removed, then a Wilcoxon signed-rank test.

    Parameters
    ----------
    cp : array_like, shape (n_trials,)
        A metric of the cyber player, one value per trial.
    target : array_like, shape (n_trials,)
        The same metric of the target VT, same trials.
    n_sd : float or None, default 2.5
        Outlier threshold in standard deviations; None keeps every pair.
    method : {"matlab", "auto", "exact", "asymptotic"}, default "matlab"
        "matlab" reproduces MATLAB's ``signrank`` (the authors'): exact p for up to 15
        non-zero differences, otherwise the normal approximation with continuity
        correction. The others are passed to ``scipy.stats.wilcoxon`` (the asymptotic one
        with continuity correction).

    Returns
    -------
    WilcoxonResult
        W (= W+), p, z, the effect sizes, the sample sizes and the group summaries.

    Raises
    ------
    CyberplayerError
        If the inputs are not 1-D of the same length, contain NaN or inf, or fewer than
        two pairs with a non-zero difference remain.

    Notes
    -----
    Outliers are found in each series separately (:func:`remove_outliers`, one pass over
    all trials); because the test is paired, an outlier in either series removes the whole
    pair. With :math:`d_i = cp_i - target_i` over the kept pairs, zero differences are
    dropped (``zero_method="wilcox"``, as MATLAB), the others ranked by :math:`|d_i|`
    (ties get average ranks), and

    .. math::

        W^+ = \sum_{d_i > 0} R_i, \qquad W^- = \sum_{d_i < 0} R_i, \qquad
        z = \frac{W^+ - \tfrac{n(n+1)}{4} - \tfrac12 \operatorname{sgn}(\cdot)}
                 {\sqrt{\tfrac{n(n+1)(2n+1)}{24} - \tfrac{1}{48}\sum_j (t_j^3 - t_j)}},

    .. math::

        r = \frac{W^+ - W^-}{W^+ + W^-} = \frac{4 W^+}{n(n+1)} - 1, \qquad
        r_z = \frac{z}{\sqrt n},

    with :math:`t_j` the sizes of the groups of tied ranks. The paper's (W, p, effect
    size) triples are reproduced by W = W+, the continuity-corrected normal p-value and
    the rank-biserial r with n = 55 pairs (n = 50 non-zero for the time lag); see the
    module docstring.

    References
    ----------
    .. [1] F. Wilcoxon, "Individual comparisons by ranking methods", Biometrics Bull. 1,
       80-83 (1945). doi:10.2307/3001968
    .. [2] D. S. Kerby, "The simple difference formula: an approach to teaching
       nonparametric correlation", Compr. Psychol. 3 (2014). doi:10.2466/11.IT.3.1
    .. [3] M. Lombardi, D. Liuzza, M. di Bernardo, Front. Robot. AI 8:665301 (2021),
       section 4.2. doi:10.3389/frobt.2021.665301

    Examples
    --------
    Differences 1, -2, 3, 4, 5 have ranks 1..5; W+ = 1 + 3 + 4 + 5 = 13, W- = 2:

    >>> res = paired_wilcoxon([1.0, 0.0, 3.0, 4.0, 5.0], [0.0, 2.0, 0.0, 0.0, 0.0], n_sd=None)
    >>> res.W, res.W_minus, res.statistic, round(res.p, 4), round(res.effect_size, 3)
    (13.0, 2.0, 2.0, 0.1875, 0.733)
    """
    x = _values(cp, "cp", 1)
    y = _values(target, "target", 1)
    if x.shape != y.shape:
        raise CyberplayerError(
            f"cp has {x.size} trials but target has {y.size}; the test pairs them trial by trial"
        )
    if method not in ("matlab", "auto", "exact", "asymptotic"):
        raise CyberplayerError(f"unknown method {method!r}")
    if n_sd is None:
        kept = np.ones(x.size, dtype=bool)
    else:
        kept = remove_outliers(x, n_sd).mask & remove_outliers(y, n_sd).mask
    xk, yk = x[kept], y[kept]
    d = xk - yk
    nz = d[d != 0]
    if nz.size < 2:
        raise CyberplayerError(
            f"only {nz.size} pair(s) with a non-zero difference remain after outlier removal "
            f"({int(kept.sum())} of {x.size} pairs kept); the test needs at least 2"
        )
    w_plus, w_minus, z = _signed_rank_z(nz)
    if method == "matlab":
        scipy_method = "exact" if nz.size <= _MATLAB_EXACT_MAX else "asymptotic"
    else:
        scipy_method = method
    res = sps.wilcoxon(
        xk,
        yk,
        zero_method="wilcox",
        correction=scipy_method == "asymptotic",
        method=scipy_method,
    )
    total = w_plus + w_minus
    return WilcoxonResult(
        W=w_plus,
        W_minus=w_minus,
        statistic=float(res.statistic),
        p=float(res.pvalue),
        z=z,
        effect_size=(w_plus - w_minus) / total,
        r_z=z / math.sqrt(nz.size),
        n=int(kept.sum()),
        n_nonzero=int(nz.size),
        method=scipy_method,
        kept=kept,
        cp=GroupSummary.of(xk),
        target=GroupSummary.of(yk),
        cp_all=GroupSummary.of(x),
        target_all=GroupSummary.of(y),
    )


# --------------------------------------------------------------------------- power


def _ttest_power(n_eff: float, d: float, alpha: float) -> float:
    """Two-sided one-sample (paired) t-test power at effective sample size ``n_eff``."""
    df = n_eff - 1.0
    if df <= 0:
        return 0.0
    crit = float(sps.t.ppf(1.0 - alpha / 2.0, df))
    nc = abs(d) * math.sqrt(n_eff)
    return float(sps.nct.sf(crit, df, nc) + sps.nct.cdf(-crit, df, nc))


def _normal_power(n_eff: float, d: float, alpha: float) -> float:
    zc = float(sps.norm.ppf(1.0 - alpha / 2.0))
    s = abs(d) * math.sqrt(n_eff)
    return float(sps.norm.sf(zc - s) + sps.norm.cdf(-zc - s))


def _efficiency(test: Test) -> float:
    if test == "wilcoxon":
        return WILCOXON_ARE
    if test == "t":
        return 1.0
    raise CyberplayerError(f"unknown test {test!r}; use 'wilcoxon' or 't'")


def paired_power(
    n: int,
    effect_size: float,
    alpha: float = 0.05,
    test: Test = "wilcoxon",
    method: Method = "normal",
) -> float:
    r"""Power of a two-sided paired test with ``n`` pairs at standardised effect ``d``.

    Parameters
    ----------
    n : int
        Number of pairs (trials).
    effect_size : float
        Cohen's :math:`d_z`: mean of the paired differences over their standard deviation.
    alpha : float, default 0.05
        Two-sided significance level.
    test : {"wilcoxon", "t"}, default "wilcoxon"
        The Wilcoxon signed-rank test is treated as a t test with :math:`n \cdot 3/\pi`
        pairs (its asymptotic relative efficiency for normal differences).
    method : {"normal", "t"}, default "normal"
        Normal approximation, or the noncentral t distribution.

    Returns
    -------
    float
        The power, in [alpha, 1).

    Notes
    -----
    With :math:`n' = n \cdot \mathrm{ARE}` and :math:`z_c = \Phi^{-1}(1 - \alpha/2)`:

    .. math:: 1 - \beta = \Phi(d_z\sqrt{n'} - z_c) + \Phi(-d_z\sqrt{n'} - z_c)

    (normal), or the same with the noncentral t distribution of :math:`n' - 1` degrees of
    freedom and noncentrality :math:`d_z\sqrt{n'}` (G*Power's A.R.E. method).

    References
    ----------
    .. [1] J. Cohen, *Statistical Power Analysis for the Behavioral Sciences*, 2nd ed.,
       Erlbaum (1988). doi:10.4324/9780203771587
    .. [2] J. L. Hodges, E. L. Lehmann, "The efficiency of some nonparametric competitors
       of the t-test", Ann. Math. Stat. 27, 324-335 (1956). doi:10.1214/aoms/1177728261

    Examples
    --------
    >>> round(paired_power(32, 0.5, test="t"), 3)
    0.807
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 2:
        raise CyberplayerError(f"n must be an integer >= 2, got {n!r}")
    if not (isinstance(effect_size, int | float | np.number) and math.isfinite(effect_size)):
        raise CyberplayerError(f"effect_size must be a finite number, got {effect_size!r}")
    a = _probability(alpha, "alpha")
    n_eff = float(n) * _efficiency(test)
    if method == "normal":
        return _normal_power(n_eff, float(effect_size), a)
    if method == "t":
        return _ttest_power(n_eff, float(effect_size), a)
    raise CyberplayerError(f"unknown method {method!r}; use 'normal' or 't'")


def trials_for_power(
    effect_size: float,
    power: float = 0.9,
    alpha: float = 0.05,
    test: Test = "wilcoxon",
    method: Method = "normal",
) -> int:
    r"""Number of paired trials needed to detect effect ``d`` with the given power.

    Parameters
    ----------
    effect_size : float
        Cohen's :math:`d_z` of the paired differences (its sign is ignored).
    power : float, default 0.9
        Required power (the paper's 0.9).
    alpha : float, default 0.05
        Two-sided significance level.
    test : {"wilcoxon", "t"}, default "wilcoxon"
        Wilcoxon signed-rank (the paper's test) or paired t test.
    method : {"normal", "t"}, default "normal"
        Normal approximation (closed form) or noncentral t (smallest n by search).

    Returns
    -------
    int
        The number of trials (pairs), rounded up.

    Notes
    -----
    Normal approximation for the paired test, then divided by the asymptotic relative
    efficiency of the Wilcoxon test, :math:`\mathrm{ARE} = 3/\pi \approx 0.955`
    (normal differences; never below 0.864 for any distribution):

    .. math:: n = \left\lceil \frac{(z_{1-\alpha/2} + z_{1-\beta})^2}
              {d_z^2 \cdot \mathrm{ARE}} \right\rceil .

    (The other tail of the two-sided test is neglected, as usual.) With ``method="t"``
    the smallest n whose :func:`paired_power` reaches ``power``.

    References
    ----------
    .. [1] J. Cohen, *Statistical Power Analysis for the Behavioral Sciences*, 2nd ed.,
       Erlbaum (1988). doi:10.4324/9780203771587
    .. [2] G. E. Noether, "Sample size determination for some common nonparametric
       tests", J. Am. Stat. Assoc. 82, 645-647 (1987). doi:10.1080/01621459.1987.10478478

    Examples
    --------
    >>> trials_for_power(0.5, power=0.8, test="t"), trials_for_power(0.5, power=0.8)
    (32, 33)
    """
    if not (isinstance(effect_size, int | float | np.number) and math.isfinite(effect_size)):
        raise CyberplayerError(f"effect_size must be a finite number, got {effect_size!r}")
    if effect_size == 0:
        raise CyberplayerError("effect_size must be non-zero: no sample size detects d = 0")
    pw = _probability(power, "power")
    a = _probability(alpha, "alpha")
    are = _efficiency(test)
    d = abs(float(effect_size))
    z_sum = float(sps.norm.ppf(1.0 - a / 2.0) + sps.norm.ppf(pw))
    n_normal = max(2, math.ceil((z_sum / d) ** 2 / are - 1e-9))
    if method == "normal":
        return n_normal
    if method != "t":
        raise CyberplayerError(f"unknown method {method!r}; use 'normal' or 't'")
    n = n_normal
    while n > 2 and paired_power(n - 1, d, a, test, "t") >= pw:
        n -= 1
    while paired_power(n, d, a, test, "t") < pw:
        n += 1
    return n


@dataclass(frozen=True)
class PowerAnalysis:
    """Result of :func:`power_analysis`.

    Attributes
    ----------
    effect_size : float
        Cohen's d_z of the observed paired differences (after outlier removal).
    n_trials : int
        Trials needed for ``power`` at ``alpha``.
    power, alpha : float
        The requested power and significance level.
    observed_power : float
        Power of the test with the observed number of pairs at the observed effect.
    n_observed : int
        Number of pairs the effect was estimated from.
    """

    effect_size: float
    n_trials: int
    power: float
    alpha: float
    observed_power: float
    n_observed: int


def power_analysis(
    cp: ArrayLike,
    target: ArrayLike,
    power: float = 0.9,
    alpha: float = 0.05,
    n_sd: float | None = N_SD,
    test: Test = "wilcoxon",
    method: Method = "normal",
) -> PowerAnalysis:
    r"""Trials needed to detect the observed cp-target difference of a metric.

    Parameters
    ----------
    cp, target : array_like, shape (n_trials,)
        A metric of the cyber player and of the target VT over paired (pilot) trials.
    power : float, default 0.9
        Required power (the paper's 0.9, on the group synchronisation index).
    alpha : float, default 0.05
        Two-sided significance level.
    n_sd : float or None, default 2.5
        Outlier threshold as in :func:`paired_wilcoxon`; None keeps every pair.
    test, method
        As :func:`trials_for_power`.

    Returns
    -------
    PowerAnalysis
        The observed effect size, the trials needed and the observed power.

    Notes
    -----
    .. math:: d_z = \frac{\overline{cp - target}}{s_{cp - target}}

    over the pairs kept by the outlier rule, then :func:`trials_for_power`.

    References
    ----------
    .. [1] J. Cohen, *Statistical Power Analysis for the Behavioral Sciences*, 2nd ed.,
       Erlbaum (1988). doi:10.4324/9780203771587

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> target = rng.normal(0.80, 0.05, 40)
    >>> cp = target + rng.normal(0.02, 0.04, 40)
    >>> pa = power_analysis(cp, target)
    >>> pa.n_trials == trials_for_power(pa.effect_size, 0.9)
    True
    """
    x = _values(cp, "cp", 3)
    y = _values(target, "target", 3)
    if x.shape != y.shape:
        raise CyberplayerError(f"cp has {x.size} trials but target has {y.size}")
    if n_sd is None:
        kept = np.ones(x.size, dtype=bool)
    else:
        kept = remove_outliers(x, n_sd).mask & remove_outliers(y, n_sd).mask
    d = x[kept] - y[kept]
    if d.size < 3:
        raise CyberplayerError(f"only {d.size} pairs remain after outlier removal; need 3")
    sd = float(d.std(ddof=1))
    if sd == 0.0:
        raise CyberplayerError("the paired differences are constant; d_z is undefined")
    dz = float(d.mean()) / sd
    if dz == 0.0:
        raise CyberplayerError("the mean paired difference is exactly 0; no effect to detect")
    return PowerAnalysis(
        effect_size=dz,
        n_trials=trials_for_power(dz, power, alpha, test, method),
        power=float(power),
        alpha=float(alpha),
        observed_power=paired_power(int(d.size), dz, alpha, test, method),
        n_observed=int(d.size),
    )


# ------------------------------------------------------------------------- equivalence


@dataclass(frozen=True)
class Equivalence:
    """Two one-sided tests (TOST) of a paired difference against a margin in sd units.

    Attributes
    ----------
    n : int
        Paired trials used.
    diff : float
        Mean paired difference ``cp - target``, in the metric's units.
    scale : float
        The target's between-trial standard deviation (the unit of ``diff_sd``).
    diff_sd : float
        ``diff / scale``.
    ci90_sd : (float, float)
        The ``1 - 2 alpha`` (90%) t confidence interval of the mean difference, in units
        of ``scale``.
    margin : float
        Equivalence margin, in units of ``scale``.
    p : float
        The larger of the two one-sided p-values (H0: difference <= -margin; H0:
        difference >= +margin).
    equivalent : bool
        Both null hypotheses rejected at ``alpha``: the 90% interval lies inside
        ``(-margin, +margin)``.
    """

    n: int
    diff: float
    scale: float
    diff_sd: float
    ci90_sd: tuple[float, float]
    margin: float
    alpha: float
    p: float
    equivalent: bool

    def as_dict(self) -> dict[str, object]:
        """JSON-ready fields (``ci90_sd`` as a list)."""
        return {
            "n": self.n,
            "diff": self.diff,
            "scale": self.scale,
            "diff_sd": self.diff_sd,
            "ci90_sd": list(self.ci90_sd),
            "margin": self.margin,
            "alpha": self.alpha,
            "p_tost": self.p,
            "equivalent": self.equivalent,
        }


def equivalence_test(
    cp: ArrayLike, target: ArrayLike, margin: float = 0.2, alpha: float = 0.05
) -> Equivalence:
    """Is the CP equivalent to its target within ``margin`` target standard deviations?

    The paired differences ``d = cp - target`` are scaled by the target's between-trial
    standard deviation ``s``; the CP is declared equivalent when the paired t test rejects
    both ``mean(d) <= -margin s`` and ``mean(d) >= +margin s`` at level ``alpha`` (Schuirmann's
    two one-sided tests), which is the same as the ``1 - 2 alpha`` confidence interval of
    ``mean(d) / s`` lying inside ``(-margin, margin)``. ``s`` is treated as known: with the
    hundreds of trials an equivalence claim needs its relative standard error is a few
    percent. Absence of a significant difference is *not* equivalence: with few trials the
    interval is wide and the verdict is "not equivalent".

    Parameters
    ----------
    cp, target : array_like (n,)
        Paired per-trial values (finite; at least 2 pairs).
    margin : float
        Equivalence margin in units of ``s`` (> 0).
    alpha : float
        Level of each one-sided test, in (0, 0.5).
    """
    a = _values(cp, "cp", min_n=2)
    b = _values(target, "target", min_n=2)
    if a.shape != b.shape:
        raise CyberplayerError(f"paired samples differ in length: {a.size} vs {b.size}")
    if not (math.isfinite(margin) and margin > 0):
        raise CyberplayerError(f"the equivalence margin must be > 0, got {margin}")
    if not 0 < alpha < 0.5:
        raise CyberplayerError(f"alpha must be in (0, 0.5), got {alpha}")
    n = a.size
    scale = float(np.std(b, ddof=1))
    if not scale > 0:
        raise CyberplayerError("the target does not vary between trials: no scale for the margin")
    d = a - b
    mean = float(np.mean(d))
    se = float(np.std(d, ddof=1)) / math.sqrt(n)
    t_crit = float(sps.t.ppf(1 - alpha, n - 1))
    lo, hi = (mean - t_crit * se) / scale, (mean + t_crit * se) / scale
    bound = margin * scale
    if se > 0:
        p_low = float(sps.t.sf((mean + bound) / se, n - 1))  # H0: mean <= -bound
        p_high = float(sps.t.cdf((mean - bound) / se, n - 1))  # H0: mean >= +bound
        p = max(p_low, p_high)
    else:  # identical differences: the interval is a point
        p = 0.0 if abs(mean) < bound else 1.0
    return Equivalence(
        n=n,
        diff=mean,
        scale=scale,
        diff_sd=mean / scale,
        ci90_sd=(lo, hi),
        margin=margin,
        alpha=alpha,
        p=p,
        equivalent=bool(p < alpha),
    )
