"""The observer test: can a classifier tell the CP's motion from its target's?

The five metrics of the validation compare averages. An observer who sees the positions
sees more: how smooth the motion is, its rhythm, how it relates to the neighbours. This
module cuts each trial into windows (default 4 s), computes named features of what an
observer of the positions sees, and cross-validates a gradient-boosting classifier
(scikit-learn's :class:`~sklearn.ensemble.HistGradientBoostingClassifier`) that tells the
CP's windows from the target's. Folds are grouped by trial (every window of a trial in one
fold only, :class:`~sklearn.model_selection.StratifiedGroupKFold`), so a trial is never
scored by a classifier that saw it.

Reported per comparison (:class:`ObserverRow`): the window AUC (out-of-fold scores of
every window), the whole-trial AUC (mean window score per trial), each with a 90%
confidence interval by bootstrap over trials (trials resampled with replacement within each
class, the out-of-fold scores kept: the interval covers the sampling of trials, not the
refitting of the classifier), the ROC curves and the permutation importance of each feature
and each feature group (the drop in a fold's window AUC when that column, or every column
of the group with one shuffle, is permuted within the fold's test windows; mean over folds
and repeats).

Features (:data:`FEATURE_GROUPS`), by finite differences of the positions at the rate
observed: velocity, acceleration and jerk (sd, median and 90th percentile of the absolute
value, spectral centroid, the fraction of the power above 3 Hz), the position's spread,
rhythm (velocity zero-crossing rate, dominant frequency of the position) and the relation
to the neighbours' mean (largest lagged cross-correlation within +-1 s and its lag, mean
phase difference and phase locking by the Hilbert transform, RMS distance). The relation
group is apart from the own-motion groups: in shadow mode the neighbours follow the target
and not the CP, a difference that comes from the protocol itself.

:func:`observer_test` runs every comparison of one CP against its target, at the game's
33 Hz and on positions resampled to about 13 Hz (a person recording's rate: linear
interpolation of the positions at the instants of the slower clock, as a recorder samples
them; no extra low-pass filter), with two sanity rows: the target against itself on other
seeds (its even trials against its odd trials; about 0.5) and the same with a small known
white noise added to the positions of one half (power: it must be detected).

Examples
--------
>>> rng = np.random.default_rng(0)
>>> t = np.arange(600) * 0.03
>>> x = 0.3 * np.sin(2 * np.pi * 0.8 * t + rng.uniform(0, 6, (8, 1)))
>>> trials = ObservedTrials(x, x)
>>> window_features(trials.x[:1], trials.neighbours[:1], FS, 4.0).shape
(4, 27)
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cyberplayer.core.constants import DT
from cyberplayer.core.errors import CyberplayerError

FloatArray = NDArray[np.float64]

#: The game's sampling rate, Hz (one sample per 0.03 s step).
FS = 1.0 / DT
#: The rate of a person recording (the reference data), Hz: the second figure.
PERSON_FS = 13.0

#: Feature names by group, in column order. ``relation`` is the relation to the
#: neighbours' mean; the others are the player's own motion.
FEATURE_GROUPS: dict[str, tuple[str, ...]] = {
    "position": ("pos_sd", "pos_range"),
    "velocity": (
        "vel_sd",
        "vel_abs_p50",
        "vel_abs_p90",
        "vel_centroid_hz",
        "vel_power_above_3hz",
    ),
    "acceleration": (
        "acc_sd",
        "acc_abs_p50",
        "acc_abs_p90",
        "acc_centroid_hz",
        "acc_power_above_3hz",
    ),
    "jerk": (
        "jerk_sd",
        "jerk_abs_p50",
        "jerk_abs_p90",
        "jerk_centroid_hz",
        "jerk_power_above_3hz",
    ),
    "rhythm": ("vel_zero_crossing_hz", "dominant_hz"),
    "relation": (
        "xcorr_max",
        "xcorr_lag_s",
        "phase_diff",
        "phase_locking",
        "rms_to_neighbours",
        "vel_corr",
    ),
}
FEATURES: tuple[str, ...] = tuple(f for names in FEATURE_GROUPS.values() for f in names)
#: The groups of the player's own motion (everything but the relation to the group).
OWN_MOTION = ("position", "velocity", "acceleration", "jerk", "rhythm")
#: Named feature sets of the comparisons of :func:`observer_test`.
FEATURE_SETS: dict[str, tuple[str, ...]] = {
    "all": tuple(FEATURE_GROUPS),
    "no_acc_jerk": ("position", "velocity", "rhythm", "relation"),
    "own_motion": OWN_MOTION,
    "relation": ("relation",),
}

_MAX_LAG_S = 1.0
_HIGH_HZ = 3.0


@dataclass(frozen=True)
class ObservedTrials:
    """Positions of one player over trials and its neighbours' mean, as an observer sees.

    ``x`` and ``neighbours`` are (trials, samples) at the game's rate :data:`FS`
    (``ValidationResult.cp_x`` / ``cp_neighbour_mean`` for the CP, the target's row of
    ``vt_x`` / ``neighbour_mean`` for the target: :func:`from_validation`).
    """

    x: FloatArray
    neighbours: FloatArray

    def __post_init__(self) -> None:
        x, nb = np.asarray(self.x, dtype=np.float64), np.asarray(self.neighbours, np.float64)
        if x.ndim != 2 or x.shape != nb.shape:
            raise CyberplayerError(
                f"positions and neighbours' mean must be (trials, samples) arrays of one "
                f"shape, got {x.shape} and {nb.shape}"
            )
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "neighbours", nb)

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def take(self, idx: NDArray[np.intp] | slice) -> ObservedTrials:
        return ObservedTrials(self.x[idx], self.neighbours[idx])


def from_validation(res: Any) -> tuple[ObservedTrials, ObservedTrials]:
    """The CP's and the target's trials of a
    :class:`~cyberplayer.evaluation.validation.ValidationResult` (either mode: in closed
    loop the CP's neighbours react to it, the target's row is the shadow world's)."""
    cp = ObservedTrials(res.cp_x, res.cp_neighbour_mean)
    target = ObservedTrials(res.vt_x[:, res.target], res.neighbour_mean)
    return cp, target


def resample(x: FloatArray, fs_to: float, fs_from: float = FS) -> FloatArray:
    """Positions (..., samples) at ``fs_from`` sampled at ``fs_to`` by linear interpolation
    (the instants ``k / fs_to`` within the trial; what a slower recorder sees)."""
    x = np.asarray(x, dtype=np.float64)
    if fs_to == fs_from:
        return x
    t_from = np.arange(x.shape[-1]) / fs_from
    t_to = np.arange(int(np.floor(t_from[-1] * fs_to)) + 1) / fs_to
    flat = x.reshape(-1, x.shape[-1])
    out = np.stack([np.interp(t_to, t_from, row) for row in flat])
    return out.reshape(*x.shape[:-1], t_to.size)


def _windows(x: FloatArray, n: int) -> FloatArray:
    """(trials, samples) -> (trials, windows, n), non-overlapping, the tail dropped."""
    w = x.shape[1] // n
    return x[:, : w * n].reshape(x.shape[0], w, n)


def _spectral(sig: FloatArray, fs: float) -> tuple[FloatArray, FloatArray]:
    """Spectral centroid (Hz) and fraction of power above :data:`_HIGH_HZ` of each row."""
    n = sig.shape[-1]
    centred = (sig - sig.mean(axis=-1, keepdims=True)) * np.hanning(n)
    power = np.abs(np.fft.rfft(centred, axis=-1)) ** 2
    f = np.fft.rfftfreq(n, 1.0 / fs)
    total = power.sum(axis=-1)
    safe = np.where(total > 0, total, 1.0)
    centroid = np.where(total > 0, (power * f).sum(axis=-1) / safe, np.nan)
    high = np.where(total > 0, power[..., f > _HIGH_HZ].sum(axis=-1) / safe, np.nan)
    return centroid, high


def _dispersion(sig: FloatArray, fs: float) -> list[FloatArray]:
    """sd, median and 90th percentile of |sig|, spectral centroid, high-frequency power."""
    a = np.abs(sig)
    centroid, high = _spectral(sig, fs)
    return [
        sig.std(axis=-1),
        np.median(a, axis=-1),
        np.percentile(a, 90, axis=-1),
        centroid,
        high,
    ]


def _corr(a: FloatArray, b: FloatArray) -> FloatArray:
    a = a - a.mean(axis=-1, keepdims=True)
    b = b - b.mean(axis=-1, keepdims=True)
    den = np.sqrt((a * a).sum(axis=-1) * (b * b).sum(axis=-1))
    return np.where(den > 0, (a * b).sum(axis=-1) / np.where(den > 0, den, 1.0), np.nan)


def _relation(x: FloatArray, nb: FloatArray, v: FloatArray, vnb: FloatArray, fs: float) -> list:
    """Cross-correlation peak and lag, phase difference and locking, RMS, velocity corr."""
    from scipy.signal import hilbert

    n = x.shape[-1]
    max_lag = min(round(_MAX_LAG_S * fs), n // 2)
    lags = np.arange(-max_lag, max_lag + 1)
    # Positive lag: the player follows the neighbours (x(t) resembles nb(t - lag)).
    xc = np.stack(
        [
            _corr(x[..., lag:], nb[..., : n - lag])
            if lag >= 0
            else _corr(x[..., :lag], nb[..., -lag:])
            for lag in lags
        ],
        axis=-1,
    )
    finite = np.isfinite(xc).any(axis=-1)
    best = np.argmax(np.where(np.isfinite(xc), xc, -np.inf), axis=-1)
    xc_max = np.where(finite, np.take_along_axis(xc, best[..., None], -1)[..., 0], np.nan)
    xc_lag = np.where(finite, lags[best] / fs, np.nan)
    hx = hilbert(x - x.mean(axis=-1, keepdims=True), axis=-1)
    hn = hilbert(nb - nb.mean(axis=-1, keepdims=True), axis=-1)
    prod = hx * np.conj(hn)
    mag = np.abs(prod)
    unit = np.where(mag > 0, prod / np.where(mag > 0, mag, 1.0), 0.0)
    mean = unit.mean(axis=-1)
    rms = np.sqrt(((x - nb) ** 2).mean(axis=-1))
    return [xc_max, xc_lag, np.angle(mean), np.abs(mean), rms, _corr(v, vnb)]


def window_features(
    x: FloatArray, neighbours: FloatArray, fs: float = FS, window_s: float = 4.0
) -> FloatArray:
    """The :data:`FEATURES` of every window: (trials * windows, features), trial-major.

    ``x`` and ``neighbours`` are (trials, samples) at ``fs``; windows of ``window_s`` s
    (``round(window_s * fs)`` samples) do not overlap and the tail of a trial is dropped.
    Velocity, acceleration and jerk are first, second and third finite differences times
    ``fs`` (the trial's, then cut, so each window has the same number of samples).
    """
    x = np.asarray(x, dtype=np.float64)
    nb = np.asarray(neighbours, dtype=np.float64)
    n = round(window_s * fs)
    if n < 8 or x.shape[1] < n + 3:
        raise CyberplayerError(
            f"windows of {window_s} s at {fs:.3g} Hz need trials of at least {n + 3} "
            f"samples and windows of at least 8; got {x.shape[1]} and {n}"
        )
    # Samples 3.. so that position, velocity, acceleration and jerk are aligned.
    v = np.diff(x, axis=1) * fs
    a = np.diff(v, axis=1) * fs
    j = np.diff(a, axis=1) * fs
    vnb = np.diff(nb, axis=1) * fs
    s = slice(3, None)
    X, NB = _windows(x[:, s], n), _windows(nb[:, s], n)
    V, A, J = _windows(v[:, 2:], n), _windows(a[:, 1:], n), _windows(j, n)
    VNB = _windows(vnb[:, 2:], n)
    centred = X - X.mean(axis=-1, keepdims=True)
    zero_cross = (np.diff(np.signbit(V), axis=-1) != 0).sum(axis=-1) / (n / fs)
    pad = 4 * n
    spec = np.abs(np.fft.rfft(centred * np.hanning(n), n=pad, axis=-1))
    f = np.fft.rfftfreq(pad, 1.0 / fs)
    dominant = f[1:][np.argmax(spec[..., 1:], axis=-1)]
    cols = [
        X.std(axis=-1),
        X.max(axis=-1) - X.min(axis=-1),
        *_dispersion(V, fs),
        *_dispersion(A, fs),
        *_dispersion(J, fs),
        zero_cross,
        dominant,
        *_relation(X, NB, V, VNB, fs),
    ]
    out = np.stack(cols, axis=-1)
    assert out.shape[-1] == len(FEATURES)
    return out.reshape(-1, len(FEATURES))


def columns(feature_set: str | Sequence[str]) -> NDArray[np.intp]:
    """Column indices of :data:`FEATURES` in a named set of :data:`FEATURE_SETS` or a list
    of groups of :data:`FEATURE_GROUPS`."""
    groups = FEATURE_SETS[feature_set] if isinstance(feature_set, str) else tuple(feature_set)
    if isinstance(feature_set, str) and feature_set not in FEATURE_SETS:
        raise CyberplayerError(f"unknown feature set {feature_set!r}")
    for g in groups:
        if g not in FEATURE_GROUPS:
            raise CyberplayerError(
                f"unknown feature group {g!r}; choose from {', '.join(FEATURE_GROUPS)}"
            )
    names = {f for g in groups for f in FEATURE_GROUPS[g]}
    return np.array([k for k, f in enumerate(FEATURES) if f in names], dtype=np.intp)


@dataclass(frozen=True)
class ObserverConfig:
    """Options of the observer test.

    ``window_s`` s windows; ``rates`` the sampling rates observed (the game's and a person
    recording's); ``n_splits`` grouped folds; ``n_boot`` bootstrap replicates of the 90%
    intervals; ``n_repeats`` permutations per feature per fold; ``noise_sd`` the sd of the
    white position noise of the power row; ``max_iter`` boosting iterations; ``seed`` the
    root of every random choice (folds, classifier, bootstrap, permutations, noise).
    """

    window_s: float = 4.0
    rates: tuple[float, ...] = (FS, PERSON_FS)
    n_splits: int = 5
    n_boot: int = 1000
    n_repeats: int = 3
    noise_sd: float = 0.001
    max_iter: int = 100
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.window_s > 0:
            raise CyberplayerError(f"the observer's window must be > 0 s, got {self.window_s}")
        if self.n_splits < 2:
            raise CyberplayerError(f"the observer needs >= 2 folds, got {self.n_splits}")
        if not self.noise_sd >= 0:
            raise CyberplayerError(f"noise_sd must be >= 0, got {self.noise_sd}")


@dataclass
class ObserverRow:
    """One comparison: class 1 (the CP, or the other half) against class 0 (the target).

    AUC 0.5: the observer cannot tell them apart; 1: always can. ``*_ci``: 90% bootstrap
    interval over trials. ``importance`` / ``group_importance``: mean drop of the window
    AUC when a feature / a group is permuted (only the groups of ``feature_set``).
    ``roc``: ``{"window": (fpr, tpr), "trial": (fpr, tpr)}``.
    """

    name: str
    rate_hz: float
    feature_set: str
    n_trials: tuple[int, int]
    n_windows: int
    window_auc: float
    window_ci: tuple[float, float]
    trial_auc: float
    trial_ci: tuple[float, float]
    importance: dict[str, float] = field(default_factory=dict)
    group_importance: dict[str, float] = field(default_factory=dict)
    roc: dict[str, tuple[list[float], list[float]]] = field(default_factory=dict)

    def as_dict(self, roc: bool = False) -> dict[str, Any]:
        """JSON-ready (the ROC curves only if ``roc``)."""
        d = asdict(self)
        if not roc:
            d.pop("roc")
        return d


@dataclass
class ObserverResult:
    """Every comparison of :func:`observer_test`, by ``"{name}@{rate}"``."""

    config: ObserverConfig
    rows: dict[str, ObserverRow]
    wall_time_s: float = 0.0

    def row(self, name: str, rate_hz: float = FS) -> ObserverRow:
        return self.rows[_key(name, rate_hz)]

    def as_dict(self) -> dict[str, Any]:
        return {
            "config": asdict(self.config),
            "classifier": "sklearn HistGradientBoostingClassifier",
            "folds": "StratifiedGroupKFold by trial",
            "resampling": "linear interpolation of the positions",
            "feature_groups": {k: list(v) for k, v in FEATURE_GROUPS.items()},
            "feature_sets": {k: list(v) for k, v in FEATURE_SETS.items()},
            "rows": {k: r.as_dict() for k, r in self.rows.items()},
            "wall_time_s": self.wall_time_s,
        }


def _key(name: str, rate_hz: float) -> str:
    return f"{name}@{rate_hz:.0f}Hz"


def _classifier(seed: int, max_iter: int) -> Any:
    from sklearn.ensemble import HistGradientBoostingClassifier

    return HistGradientBoostingClassifier(
        max_iter=max_iter, early_stopping=False, random_state=seed
    )


def weighted_auc(
    y: NDArray[np.int64], s: FloatArray, weights: FloatArray | None = None
) -> FloatArray:
    """The ROC AUC of scores ``s`` for labels ``y`` (1 positive) under each row of
    ``weights`` (m, n) (default: one row of ones), ties counted one half: the weighted
    Mann-Whitney statistic, all rows at once (the bootstrap's replicates).

    >>> float(weighted_auc(np.array([1, 1, 0, 0]), np.array([0.9, 0.4, 0.5, 0.1]))[0])
    0.75
    """
    y = np.asarray(y)
    s = np.asarray(s, dtype=np.float64)
    W = np.ones((1, s.size)) if weights is None else np.atleast_2d(weights).astype(np.float64)
    order = np.argsort(s, kind="stable")
    s_sorted = s[order]
    starts = np.flatnonzero(np.r_[True, s_sorted[1:] != s_sorted[:-1]])
    pos = y[order] == 1
    Ws = W[:, order]
    pos_g = np.add.reduceat(np.where(pos, Ws, 0.0), starts, axis=1)
    neg_g = np.add.reduceat(np.where(pos, 0.0, Ws), starts, axis=1)
    below = np.cumsum(neg_g, axis=1) - neg_g
    num = (pos_g * (below + 0.5 * neg_g)).sum(axis=1)
    den = pos_g.sum(axis=1) * neg_g.sum(axis=1)
    return np.where(den > 0, num / np.where(den > 0, den, 1.0), np.nan)


def _auc(y: NDArray[np.int64], s: FloatArray) -> float:
    return float(weighted_auc(y, s)[0])


def compare(
    positive: FloatArray,
    negative: FloatArray,
    *,
    windows_per_trial: int,
    name: str,
    rate_hz: float,
    feature_set: str,
    config: ObserverConfig,
    seed: int,
    importance: bool = True,
) -> ObserverRow:
    """Cross-validate the observer on window features (positive: class 1) and report.

    ``positive`` and ``negative`` are :func:`window_features` outputs (trial-major,
    ``windows_per_trial`` rows per trial). ``seed`` seeds folds, classifier, bootstrap and
    permutations (one :class:`numpy.random.SeedSequence`).
    """
    from sklearn.metrics import roc_curve
    from sklearn.model_selection import StratifiedGroupKFold
    from threadpoolctl import threadpool_limits

    cols = columns(feature_set)
    X = np.concatenate([positive, negative])[:, cols]
    w = windows_per_trial
    n_pos, n_neg = positive.shape[0] // w, negative.shape[0] // w
    if min(n_pos, n_neg) < config.n_splits:
        raise CyberplayerError(
            f"the observer needs at least {config.n_splits} trials per class "
            f"(one per fold), got {n_pos} and {n_neg}"
        )
    y = np.concatenate([np.ones(n_pos * w, np.int64), np.zeros(n_neg * w, np.int64)])
    groups = np.repeat(np.arange(n_pos + n_neg), w)
    ss = np.random.SeedSequence([seed])
    fold_seed, clf_seed, boot_seed, perm_seed = (int(s.generate_state(1)[0]) for s in ss.spawn(4))
    folds = StratifiedGroupKFold(config.n_splits, shuffle=True, random_state=fold_seed % 2**31)
    scores = np.empty(y.size)
    names = [FEATURES[k] for k in cols]
    group_names = FEATURE_SETS[feature_set]
    drops = {f: 0.0 for f in names}
    gdrops = {g: 0.0 for g in group_names}
    perm_rng = np.random.default_rng(perm_seed)
    n_folds = 0
    with threadpool_limits(1):
        for train, test in folds.split(X, y, groups):
            clf = _classifier(clf_seed % 2**31, config.max_iter).fit(X[train], y[train])
            s = clf.predict_proba(X[test])[:, 1]
            scores[test] = s
            n_folds += 1
            if not importance or len(np.unique(y[test])) < 2:
                continue
            base = _auc(y[test], s)
            targets = [([k], f) for k, f in enumerate(names)]
            targets += [
                ([names.index(f) for f in FEATURE_GROUPS[g]], "group:" + g) for g in group_names
            ]
            for idx, label in targets:
                drop = 0.0
                for _ in range(config.n_repeats):
                    Xp = X[test].copy()
                    Xp[:, idx] = Xp[perm_rng.permutation(len(test))][:, idx]
                    drop += base - _auc(y[test], clf.predict_proba(Xp)[:, 1])
                if label.startswith("group:"):
                    gdrops[label[6:]] += drop / config.n_repeats
                else:
                    drops[label] += drop / config.n_repeats
    trial_scores = scores.reshape(-1, w).mean(axis=1)
    y_trial = np.concatenate([np.ones(n_pos, np.int64), np.zeros(n_neg, np.int64)])
    # Bootstrap over trials, within each class; the out-of-fold scores kept.
    rng = np.random.default_rng(boot_seed)
    mult = np.concatenate(
        [
            _counts(rng.integers(0, n_pos, (config.n_boot, n_pos)), n_pos),
            _counts(rng.integers(0, n_neg, (config.n_boot, n_neg)), n_neg),
        ],
        axis=1,
    )
    wa = weighted_auc(y, scores, np.repeat(mult, w, axis=1))
    ta = weighted_auc(y_trial, trial_scores, mult)
    fpr, tpr, _ = roc_curve(y, scores)
    tfpr, ttpr, _ = roc_curve(y_trial, trial_scores)
    return ObserverRow(
        name=name,
        rate_hz=float(rate_hz),
        feature_set=feature_set,
        n_trials=(n_pos, n_neg),
        n_windows=int(y.size),
        window_auc=_auc(y, scores),
        window_ci=(float(np.percentile(wa, 5)), float(np.percentile(wa, 95))),
        trial_auc=_auc(y_trial, trial_scores),
        trial_ci=(float(np.percentile(ta, 5)), float(np.percentile(ta, 95))),
        importance={f: d / max(n_folds, 1) for f, d in drops.items()} if importance else {},
        group_importance={g: d / max(n_folds, 1) for g, d in gdrops.items()} if importance else {},
        roc={"window": (fpr.tolist(), tpr.tolist()), "trial": (tfpr.tolist(), ttpr.tolist())},
    )


def _counts(draws: NDArray[np.int64], n: int) -> FloatArray:
    """(replicates, draws) of indices in 0..n-1 -> how often each index is drawn."""
    m = draws.shape[0]
    flat = (draws + n * np.arange(m)[:, None]).ravel()
    return np.bincount(flat, minlength=m * n).reshape(m, n).astype(np.float64)


#: The comparisons of :func:`observer_test`: (row name, feature set, permutation importance).
CP_ROWS: tuple[tuple[str, str, bool], ...] = (
    ("cp", "all", True),
    ("cp_no_acc_jerk", "no_acc_jerk", False),
    ("cp_own_motion", "own_motion", False),
    ("cp_relation", "relation", False),
)
SANITY_ROWS = ("self", "noise")
ROWS: tuple[str, ...] = (*(r[0] for r in CP_ROWS), *SANITY_ROWS)


def observer_test(
    cp: ObservedTrials,
    target: ObservedTrials,
    config: ObserverConfig | None = None,
    *,
    rows: Sequence[str] | None = None,
) -> ObserverResult:
    """Can an observer of the positions tell ``cp`` from ``target``? Every comparison.

    Parameters
    ----------
    cp, target : ObservedTrials
        The CP's and the target's trials at the game's rate (:func:`from_validation`).
    config : ObserverConfig
    rows : sequence of str, optional
        Which comparisons (default all): ``cp`` (all features, with permutation
        importance), ``cp_no_acc_jerk``, ``cp_own_motion``, ``cp_relation`` (the feature
        sets of :data:`FEATURE_SETS`), and the sanity rows ``self`` (the target's even
        trials against its odd ones: other seeds, about 0.5) and ``noise`` (the same with
        white noise of sd ``config.noise_sd`` added to the odd trials' positions: must be
        detected). Each is run at every rate of ``config.rates``.

    Returns
    -------
    ObserverResult
        ``result.row("cp", FS).window_auc`` etc.
    """
    cfg = config or ObserverConfig()
    wanted = tuple(rows) if rows is not None else ROWS
    if bad := [r for r in wanted if r not in ROWS]:
        raise CyberplayerError(f"unknown observer row {bad[0]!r}; choose from {', '.join(ROWS)}")
    start = time.perf_counter()
    ss = np.random.SeedSequence([cfg.seed, 31])
    noise_rng = np.random.default_rng(ss.spawn(1)[0])
    odd = target.take(slice(1, None, 2))
    noisy_odd = ObservedTrials(
        odd.x + noise_rng.normal(0.0, cfg.noise_sd, odd.x.shape), odd.neighbours
    )
    out: dict[str, ObserverRow] = {}
    for r_index, rate in enumerate(cfg.rates):

        def feats(tr: ObservedTrials, fs: float = rate) -> FloatArray:
            return window_features(
                resample(tr.x, fs), resample(tr.neighbours, fs), fs, cfg.window_s
            )

        n_window = round(cfg.window_s * rate)
        w = (resample(target.x[:1], rate).shape[1] - 3) // n_window
        f_cp, f_target = feats(cp), feats(target)
        f_even = f_target.reshape(len(target), w, -1)[::2].reshape(-1, len(FEATURES))
        f_odd = f_target.reshape(len(target), w, -1)[1::2].reshape(-1, len(FEATURES))
        jobs: list[tuple[str, FloatArray, FloatArray, str, bool]] = [
            (name, f_cp, f_target, fset, imp) for name, fset, imp in CP_ROWS if name in wanted
        ]
        if "self" in wanted:
            jobs.append(("self", f_odd, f_even, "all", False))
        if "noise" in wanted:
            jobs.append(("noise", feats(noisy_odd), f_even, "all", False))
        for name, pos, neg, fset, imp in jobs:
            out[_key(name, rate)] = compare(
                pos,
                neg,
                windows_per_trial=w,
                name=name,
                rate_hz=rate,
                feature_set=fset,
                config=cfg,
                seed=int(
                    np.random.SeedSequence([cfg.seed, r_index, ROWS.index(name)]).generate_state(1)[
                        0
                    ]
                ),
                importance=imp,
            )
    return ObserverResult(cfg, out, time.perf_counter() - start)
