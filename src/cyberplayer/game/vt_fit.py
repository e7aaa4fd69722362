"""A person's virtual trainer from their recorded group play: synthetic-likelihood fit.

The data of one participant are trials in which they saw others: their own position
``y(t)`` and the mean position ``m(t)`` of the dots they saw, every 0.03 s. The model is a
VT (paper Eq. 4) with parameters ``omega, theta_p, theta_s, theta_v`` and a motor
signature (fitted beforehand, from the trials they played alone). Its exact likelihood is
out of reach: what the person meant to do at each instant (the draw of their signature) is
never observed, so it would have to be integrated out along every trial. The fit is
therefore *simulation-based*, by the synthetic likelihood of Wood (2010):

1. **Replays.** For a candidate ``theta`` the recorded group plays every recorded trial
   again, in closed loop: the participant's seat is the candidate VT, every other seat the
   VT that models it (a VT seat its own VT, a CP its target VT, another person their
   fitted VT or, until one is fitted, VT4), on the trial's graph, with what each person
   saw (visibility), ``R`` times with independent draws of every signature. The same draws
   serve every candidate (common random numbers), so the criterion is smooth in
   ``theta``. Replaying the recorded neighbours' motion as given (open loop) is not an
   option: they followed the participant, so a VT that plays against their recorded
   motion lags them where the participant led (measured: a replay of the true VT is
   0.26 s later and 25 % further from its neighbours than the recording it replays).
2. **Statistics.** Each trial gives :data:`STATISTICS`, of the positions low-pass
   filtered at :data:`FILTER_HZ` (a live recording holds each seat's last received
   position at every tick, and that hold error is about half of the raw velocity's sd):
   the RMS distance to ``m``, the maximum normalised cross-covariance ``K`` with ``m``
   and its lag, the sd of the position and of the velocity, and of the velocity against
   the seen mean velocity the maximum cross-covariance, its lag and the RMS difference; a
   replay's statistics are their means over the trials, as are the data's. (The
   velocity's zero-crossing rate was one; it measured the signature model's fine
   structure more than the person, and was dropped: ``docs/lab/fit-vt.md``.)
3. **Likelihood.** The replays' statistics have a mean ``mu(theta)`` and a covariance
   ``S(theta)``; the synthetic log-likelihood of the data is the Gaussian one,
   ``l(theta) = -1/2 (s - mu)' S^-1 (s - mu) - 1/2 log det S``.
4. **Search**, over :data:`SEARCH`: ``omega`` and the weights *relative to* ``theta_p``,
   ``rho_s = theta_s / theta_p`` and ``rho_v = theta_v / theta_p``, with ``theta_p`` held
   at the seat's value. The overall scale of the three weights is not identified: the
   effort weight ``eta`` (1e-4) is so small beside them that multiplying all three by 0.5,
   2 or 4 leaves the replays' statistics unchanged (measured: synthetic log-likelihoods
   24.2, 23.5 and 23.8 against 24.5 at the hidden VT), so only their ratios can be fitted
   and a VT with the fitted ratios plays like one with the true scale. A space-filling
   design over the box :data:`BOUNDS` (log scale for ``omega`` and ``rho_s``), then
   rounds of a quadratic model of ``l`` fitted to the points nearest the best, each round
   evaluating a design around the model's maximum.
5. **Uncertainty.** The last quadratic's curvature gives the covariance of the estimate
   (``-H^-1``, the observed information of the synthetic likelihood); a parameter's 90 %
   interval is the estimate +- 1.645 sd, in the fitted scale. A parameter is called
   *identified* when the curvature in its direction is negative and its interval is
   narrower than half of its search range and inside it; otherwise the data do not pin it
   down, and the estimate is reported but flagged. ``theta_p`` (held) is never identified,
   nor are ``theta_s`` and ``theta_v`` themselves: their ratios to ``theta_p`` are what
   a fit can identify (:attr:`VTFit.ratios`).

6. **Delay and misfit.** People see the others late; the replays give the participant
   and the other people a perceptual delay, profiled over :data:`DELAY_GRID_S`
   (:func:`fit_vt`). At the estimate a misfit test asks whether the replays could have
   given the data at all; when they could not, nothing is called identified.

Everything random comes from one generator; the replays are vectorised over candidates,
replays and trials (one group each) in :func:`cyberplayer.game.engine.play_vts`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cyberplayer.core.constants import DT
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game.optimal_control import VTParams
from cyberplayer.game.signature.base import Signature

FloatArray = NDArray[np.float64]

#: The VT parameters a fit reports.
PARAMETERS = ("omega", "theta_p", "theta_s", "theta_v")
#: What the search fits, and its box (``rho_v`` on a linear scale, the others on a log
#: scale): omega and the weights relative to theta_p.
SEARCH = ("omega", "rho_s", "rho_v")
BOUNDS: dict[str, tuple[float, float]] = {
    "omega": (0.1, 3.0),
    "rho_s": (0.02, 2.0),
    "rho_v": (0.0, 1.0),
}
_LOG = ("omega", "rho_s")
#: The per-trial statistics of the synthetic likelihood.
STATISTICS = (
    "rms",
    "K",
    "lag_s",
    "position_sd",
    "velocity_sd",
    "velocity_K",
    "velocity_lag_s",
    "velocity_rms",
)
#: Replays per candidate; points of the first design and of each later round; rounds.
REPLAYS = 16
FIRST_DESIGN = 40
ROUND_DESIGN = 20
ROUNDS = 3
#: Cut-off (Hz) of the zero-phase low-pass filter (2nd-order Butterworth) applied to the
#: positions before any statistic, in the data and the replays alike. A live recording
#: holds each seat's last received position at every server tick, so its sample-to-sample
#: steps carry a hold error of up to one send interval; at 60 Hz sends and 0.4 units/s
#: that is 0.007 units a sample, about half of the recorded velocity's sd. Mirror-game
#: motion lies below 2 Hz.
FILTER_HZ = 2.0
#: Perceptual delays (s) over which a fit profiles the people's delay, a step apart.
DELAY_GRID_S = tuple(round(k * DT, 2) for k in range(13))
#: Significance of the misfit test (see :func:`fit_vt`).
MISFIT_ALPHA = 0.001
#: Shortest trial that gives the statistics (the cross-covariance window is 2 x 1.5 s).
MIN_TRIAL_S = 6.0
#: z of a two-sided 90 % interval.
_Z90 = 1.6448536269514722


@dataclass(frozen=True)
class GroupTrial:
    """One recorded trial of a group, from the participant's seat (every 0.03 s).

    ``positions`` (n, L) holds every seat's recorded position, ``W`` (n, n) the trial's
    row-normalised neighbour matrix, each person's row what they saw (zero for a person
    who saw nobody), and ``seat`` the participant's row.
    """

    positions: FloatArray
    W: FloatArray
    seat: int

    def __post_init__(self) -> None:
        x, W = np.asarray(self.positions, np.float64), np.asarray(self.W, np.float64)
        if x.ndim != 2 or W.shape != (x.shape[0], x.shape[0]) or not 0 <= self.seat < x.shape[0]:
            raise CyberplayerError("a group trial needs positions (n, L), W (n, n) and a seat < n")
        if not (np.isfinite(x).all() and np.isfinite(W).all()):
            raise CyberplayerError("a group trial holds a position that is not a number")
        if x.shape[1] * DT < MIN_TRIAL_S:
            raise CyberplayerError(
                f"a group trial of {x.shape[1] * DT:.2f} s is too short to fit a VT "
                f"(at least {MIN_TRIAL_S:g} s)"
            )
        if not W[self.seat].any():
            raise CyberplayerError("in a group trial the participant must see someone")
        object.__setattr__(self, "positions", x)
        object.__setattr__(self, "W", W)

    @property
    def own(self) -> FloatArray:
        return self.positions[self.seat]

    @property
    def seen(self) -> FloatArray:
        """The mean position of the dots the participant saw."""
        return self.W[self.seat] @ self.positions


@dataclass(frozen=True)
class ParameterFit:
    """One parameter's estimate, 90 % interval and whether the data identify it."""

    estimate: float
    ci90: tuple[float, float]
    identified: bool

    def to_dict(self) -> dict[str, Any]:
        return {"estimate": self.estimate, "ci90": list(self.ci90), "identified": self.identified}


@dataclass
class VTFit:
    """The result of :func:`fit_vt`."""

    parameters: dict[str, ParameterFit]
    log_likelihood: float
    observed: dict[str, float]
    evaluated: list[dict[str, float]] = field(default_factory=list)  # every candidate
    base: VTParams | None = None
    #: What the data identify of the weights: their ratios to theta_p.
    ratios: dict[str, ParameterFit] = field(default_factory=dict)
    #: The people's perceptual delay the replays used (s), and the profile it came from:
    #: synthetic log-likelihood per delay of :data:`DELAY_GRID_S` at the estimate.
    delay_s: float = 0.0
    delay_profile: dict[float, float] = field(default_factory=dict)
    #: The misfit test at the estimate: the data's prediction statistic against the
    #: replays' spread (``f``, its ``p`` under F(p, R - p)), and whether it failed.
    misfit: dict[str, Any] = field(default_factory=dict)

    @property
    def params(self) -> VTParams:
        """The fitted VT's parameters (the others as in ``base``)."""
        est = {k: p.estimate for k, p in self.parameters.items()}
        if self.base is None:
            return VTParams(**est)
        from dataclasses import replace

        return replace(self.base, **est)

    def to_dict(self) -> dict[str, Any]:
        """The four parameters, and the ratios of the weights under ``"ratios"``."""
        out: dict[str, Any] = {k: p.to_dict() for k, p in self.parameters.items()}
        out["ratios"] = {k: p.to_dict() for k, p in self.ratios.items()}
        out["delay_s"] = self.delay_s
        out["delay_profile"] = {f"{d:g}": ll for d, ll in self.delay_profile.items()}
        out["misfit"] = self.misfit
        return out


# ------------------------------------------------------------------------------ statistics


def _low_pass(x: FloatArray) -> FloatArray:
    """``x`` (..., L) through the zero-phase low-pass filter of :data:`FILTER_HZ`."""
    from scipy.signal import butter, sosfiltfilt

    return np.asarray(sosfiltfilt(butter(2, FILTER_HZ, fs=1 / DT, output="sos"), x, axis=-1))


def trial_statistics(own: FloatArray, seen: FloatArray) -> FloatArray:
    """:data:`STATISTICS` of trials: ``own``, ``seen`` of shape (..., L) -> (..., 8), of
    the positions low-pass filtered at :data:`FILTER_HZ`."""
    from cyberplayer.analysis.metrics import cross_covariance

    own, seen = _low_pass(np.asarray(own, np.float64)), _low_pass(np.asarray(seen, np.float64))
    rms = np.sqrt(np.mean((own - seen) ** 2, axis=-1))
    cc = cross_covariance(seen, own)
    v = np.diff(own, axis=-1) / DT
    seen_v = np.diff(seen, axis=-1) / DT
    ccv = cross_covariance(seen_v, v)
    return np.stack(
        [
            rms,
            np.asarray(cc.K, np.float64),
            np.asarray(cc.lag_s, np.float64),
            own.std(axis=-1),
            v.std(axis=-1),
            np.asarray(ccv.K, np.float64),
            np.asarray(ccv.lag_s, np.float64),
            np.sqrt(np.mean((v - seen_v) ** 2, axis=-1)),
        ],
        axis=-1,
    )


# ------------------------------------------------------------------------------- replays


class Replays:
    """The recorded trials, ready to be replayed in closed loop by many candidates at once.

    ``members`` are the VTs that model the seats (the participant's seat gives the
    parameters that are not fitted, and its signature is ``signature``). ``people`` are
    the seats played by people besides the participant's: they and the participant see
    the others ``delay`` steps late (:attr:`delay`, set between evaluations; 0 at first).
    """

    def __init__(
        self,
        trials: Sequence[GroupTrial],
        members: Sequence[Any],
        signature: Signature,
        rng: np.random.Generator,
        replays: int = REPLAYS,
        people: Sequence[int] = (),
    ) -> None:
        if not trials:
            raise CyberplayerError("no trial in which the participant saw others: nothing to fit")
        n = trials[0].positions.shape[0]
        if any(t.positions.shape[0] != n or t.seat != trials[0].seat for t in trials):
            raise CyberplayerError("the group trials of one fit must have the same seats")
        if len(members) != n:
            raise CyberplayerError(f"{len(members)} seat models for a group of {n}")
        self.trials, self.R, self.n, self.seat = list(trials), int(replays), n, trials[0].seat
        self.people = sorted({self.seat, *(int(i) for i in people)})
        self.delay = 0
        self.L = min(t.positions.shape[1] for t in self.trials)
        T = len(self.trials)
        self.base = members[self.seat].params
        from cyberplayer.game.simulation import stack_params

        self.others = stack_params(list(members))  # fields (n,)
        self.W = np.stack([t.W for t in self.trials])  # (T, n, n)
        sig = np.empty((self.R, T, n, self.L))  # common random numbers: one set for all
        for r in range(self.R):
            for j in range(T):
                for i, m in enumerate(members):
                    source = signature if i == self.seat else m.signature
                    _, v = source.generate((self.L + 1) * DT, rng)
                    sig[r, j, i] = v[: self.L]
        self.sigma = sig
        own = np.stack([t.own[: self.L] for t in self.trials])
        seen = np.stack([t.seen[: self.L] for t in self.trials])
        self.observed = trial_statistics(own, seen).mean(axis=0)

    def thetas(self, search: FloatArray) -> FloatArray:
        """VT parameters (C, 4) of search points (C, 3): theta_p the seat's."""
        theta_p = float(np.asarray(self.base.theta_p))
        omega, rho_s, rho_v = search[:, 0], search[:, 1], search[:, 2]
        return np.stack([omega, np.full_like(omega, theta_p), rho_s * theta_p, rho_v * theta_p], 1)

    def simulate(self, thetas: FloatArray) -> FloatArray:
        """Replay statistics of candidates ``thetas`` (C, 4, as :data:`PARAMETERS`):
        shape (C, R, len(STATISTICS))."""
        from cyberplayer.game.engine import play_vts

        C, R, T, n, L = thetas.shape[0], self.R, len(self.trials), self.n, self.L
        B = C * R * T
        fields = {}
        for name in VTParams.names():
            col = np.broadcast_to(np.asarray(getattr(self.others, name), np.float64), (C, n)).copy()
            if name in PARAMETERS:
                col[:, self.seat] = thetas[:, PARAMETERS.index(name)]
            fields[name] = np.broadcast_to(col[:, None, None, :], (C, R, T, n)).reshape(B, n)
        W = np.broadcast_to(self.W, (C, R, T, n, n)).reshape(B, n, n)
        sig = np.broadcast_to(self.sigma, (C, R, T, n, L)).reshape(B, n, L)
        delays = np.zeros(n, np.int64)
        delays[self.people] = self.delay
        X, _ = play_vts(W, sig, VTParams(**fields), L, delay_steps=delays)
        own = X[:, self.seat]
        seen = np.einsum("bj,bjl->bl", W[:, self.seat], X)
        stats = trial_statistics(own, seen)  # (B, len(STATISTICS))
        return stats.reshape(C, R, T, -1).mean(axis=2)

    def log_likelihood(self, stats: FloatArray) -> FloatArray:
        """Synthetic log-likelihood of the data per candidate, from ``stats``
        (C, R, len(STATISTICS))."""
        mu = stats.mean(axis=1)
        dev = stats - mu[:, None, :]
        cov = np.einsum("cri,crj->cij", dev, dev) / (stats.shape[1] - 1)
        scale = np.maximum(np.abs(self.observed), 1e-3)
        ridge = np.eye(cov.shape[-1]) * (1e-4 * scale**2)[None, :]
        cov = cov + ridge
        d = self.observed[None, :] - mu
        sol = np.linalg.solve(cov, d[..., None])[..., 0]
        _, logdet = np.linalg.slogdet(cov)
        return -0.5 * np.einsum("ci,ci->c", d, sol) - 0.5 * logdet


# ------------------------------------------------------------------------------- search


def _to_unit(theta: FloatArray) -> FloatArray:
    """Parameters -> the search scale (log for :data:`_LOG`), each bound box to [0, 1]."""
    u = np.empty_like(theta)
    for i, k in enumerate(SEARCH):
        lo, hi = BOUNDS[k]
        if k in _LOG:
            u[..., i] = (np.log(theta[..., i]) - math.log(lo)) / (math.log(hi) - math.log(lo))
        else:
            u[..., i] = (theta[..., i] - lo) / (hi - lo)
    return u


def _from_unit(u: FloatArray) -> FloatArray:
    theta = np.empty_like(u)
    for i, k in enumerate(SEARCH):
        lo, hi = BOUNDS[k]
        if k in _LOG:
            theta[..., i] = np.exp(math.log(lo) + u[..., i] * (math.log(hi) - math.log(lo)))
        else:
            theta[..., i] = lo + u[..., i] * (hi - lo)
    return theta


def _design(n: int, rng: np.random.Generator, centre: FloatArray | None, half: float) -> FloatArray:
    """A Latin hypercube of ``n`` points in the unit box (or around ``centre``, +-half)."""
    d = len(SEARCH)
    cells = np.stack([rng.permutation(n) for _ in range(d)], axis=1)
    u = (cells + rng.random((n, d))) / n
    if centre is None:
        return u
    return np.clip(centre + (2 * u - 1) * half, 0.0, 1.0)


def _quadratic_features(u: FloatArray) -> FloatArray:
    d = u.shape[1]
    cols = [np.ones(len(u))] + [u[:, i] for i in range(d)]
    cols += [u[:, i] * u[:, j] for i in range(d) for j in range(i, d)]
    return np.stack(cols, axis=1)


def _fit_quadratic(u: FloatArray, ll: FloatArray) -> tuple[FloatArray, FloatArray, float]:
    """Least-squares quadratic ``l(u) = c + g'u + u'Au/2``: (g, H, c)."""
    d = u.shape[1]
    coef, *_ = np.linalg.lstsq(_quadratic_features(u), ll, rcond=None)
    c, g = coef[0], np.asarray(coef[1 : 1 + d], np.float64)
    H = np.zeros((d, d))
    idx = 1 + d
    for i in range(d):
        for j in range(i, d):
            if i == j:
                H[i, i] = 2 * coef[idx]
            else:
                H[i, j] = H[j, i] = coef[idx]
            idx += 1
    return g, H, float(c)


def fit_vt(
    trials: Sequence[GroupTrial],
    members: Sequence[Any],
    signature: Signature,
    *,
    rng: np.random.Generator,
    replays: int = REPLAYS,
    first_design: int = FIRST_DESIGN,
    round_design: int = ROUND_DESIGN,
    rounds: int = ROUNDS,
    people: Sequence[int] = (),
    delay_s: float | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> VTFit:
    """Fit ``omega, theta_p, theta_s, theta_v`` to a participant's group trials.

    ``members`` (VirtualTrainerSpec per seat) model the group's seats; the participant's
    gives the parameters that are not fitted (eta and the HKB coefficients).
    ``signature`` is the participant's (fitted from their solo trials). ``people``: the
    other seats played by people. See the module docstring for the estimator; besides it:

    - **Delay.** People see the others late (perception, and a live server's network and
      tick). With ``delay_s`` None it is profiled: the synthetic log-likelihood at the
      seat's own parameters over :data:`DELAY_GRID_S`, the best one used by the search,
      profiled again at the estimate, and the search done once more if that moved it.
    - **Misfit.** At the estimate the data's statistics are tested against the replays'
      (the prediction statistic ``T^2 R/(R+1)``, scaled to F(p, R - p)); if the model
      cannot have produced them (p < :data:`MISFIT_ALPHA`) no parameter is called
      identified, since the curvature of a misfitting likelihood says nothing of the
      parameters' uncertainty.
    """
    rep = Replays(trials, members, signature, rng, replays, people)
    profiles = 2 * len(DELAY_GRID_S) if delay_s is None else 1  # or the one final play
    total = first_design + rounds * round_design + profiles
    done = [0]

    def evaluate_thetas(thetas: FloatArray) -> tuple[FloatArray, FloatArray]:
        stats = rep.simulate(thetas)
        done[0] += len(thetas)
        if progress is not None:
            progress(done[0], total)
        return stats, rep.log_likelihood(stats)

    stats_at: dict[float, FloatArray] = {}  # the last profile's replay statistics

    def profile(theta: FloatArray) -> dict[float, float]:
        out = {}
        for d in DELAY_GRID_S:
            rep.delay = round(d / DT)
            stats, ll = evaluate_thetas(theta[None, :])
            stats_at[d], out[d] = stats[0], float(ll[0])
        return out

    base = np.array([float(np.asarray(getattr(rep.base, k))) for k in PARAMETERS])
    if delay_s is None:
        first = profile(base)
        delay = max(first, key=lambda d: first[d])
    else:
        delay, first = float(delay_s), {}
    for attempt in range(2):
        rep.delay = round(delay / DT)
        U, L, estimate, H = _search(rep, rng, first_design, round_design, rounds, evaluate_thetas)
        point = _from_unit(estimate[None, :])[0]
        theta_hat = rep.thetas(point[None, :])[0]
        if delay_s is not None:
            at_estimate: dict[float, float] = {}
            break
        at_estimate = profile(theta_hat)
        best = max(at_estimate, key=lambda d: at_estimate[d])
        if best == delay or attempt == 1:
            break
        total += first_design + rounds * round_design + len(DELAY_GRID_S)
        delay = best
    rep.delay = round(delay / DT)
    if not at_estimate:  # a given delay: the estimate was not profiled
        stats_at[delay] = evaluate_thetas(theta_hat[None, :])[0][0]
    misfit = _misfit(stats_at[delay], rep.observed)
    cov_u = _covariance(H)
    search: dict[str, ParameterFit] = {}
    for i, k in enumerate(SEARCH):
        var = cov_u[i, i]
        sd = math.sqrt(var) if np.isfinite(var) and var > 0 else math.inf
        lo_u, hi_u = estimate[i] - _Z90 * sd, estimate[i] + _Z90 * sd
        identified = bool(H[i, i] < 0 and 2 * _Z90 * sd < 0.5 and lo_u > 0 and hi_u < 1)
        identified = identified and not misfit["failed"]
        ends = np.clip(np.array([[lo_u] * len(SEARCH), [hi_u] * len(SEARCH)]), 0.0, 1.0)
        ci = _from_unit(ends)[:, i]
        search[k] = ParameterFit(float(point[i]), (float(ci[0]), float(ci[1])), identified)
    theta_p = float(np.asarray(rep.base.theta_p))

    def scaled(fit: ParameterFit) -> ParameterFit:
        lo, hi = fit.ci90
        return ParameterFit(fit.estimate * theta_p, (lo * theta_p, hi * theta_p), False)

    fits = {
        "omega": search["omega"],
        "theta_p": ParameterFit(theta_p, (theta_p, theta_p), False),
        "theta_s": scaled(search["rho_s"]),
        "theta_v": scaled(search["rho_v"]),
    }
    thetas = rep.thetas(_from_unit(U))
    evaluated = [
        {
            **dict(zip(SEARCH, map(float, u), strict=True)),
            **dict(zip(PARAMETERS, map(float, t), strict=True)),
            "log_likelihood": float(ll),
        }
        for u, t, ll in zip(_from_unit(U), thetas, L, strict=True)
    ]
    observed = dict(zip(STATISTICS, map(float, rep.observed), strict=True))
    ratios = {"theta_s/theta_p": search["rho_s"], "theta_v/theta_p": search["rho_v"]}
    return VTFit(
        fits,
        float(np.max(L)),
        observed,
        evaluated,
        rep.base,
        ratios,
        delay_s=float(delay),
        delay_profile=at_estimate or first,
        misfit=misfit,
    )


def _search(
    rep: Replays,
    rng: np.random.Generator,
    first_design: int,
    round_design: int,
    rounds: int,
    evaluate_thetas: Callable[[FloatArray], tuple[FloatArray, FloatArray]],
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The space-filling design and the quadratic rounds at ``rep``'s delay: every
    finite candidate (unit scale) and its log-likelihood, the estimate and the Hessian."""
    us: list[FloatArray] = []
    lls: list[FloatArray] = []

    def evaluate(u: FloatArray) -> None:
        us.append(u)
        lls.append(evaluate_thetas(rep.thetas(_from_unit(u)))[1])

    def local_model() -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """The finite candidates so far, the best, and the quadratic fitted near it."""
        U, L = np.concatenate(us), np.concatenate(lls)
        ok = np.isfinite(L)
        U, L = U[ok], L[ok]
        best = U[np.argmax(L)]
        near = np.argsort(np.linalg.norm(U - best, axis=1))[: max(30, 2 * _n_quad())]
        g, H, _ = _fit_quadratic(U[near], L[near])
        return U, L, best, g, H

    evaluate(_design(first_design, rng, None, 0.5))
    half = 0.25
    for _ in range(rounds):
        _, _, best, g, H = local_model()
        centre = best
        if np.all(np.linalg.eigvalsh(H) < 0):
            centre = np.clip(np.linalg.solve(-H, g), 0.0, 1.0)
        evaluate(_design(round_design, rng, centre, half))
        half *= 0.6
    U, L, best, g, H = local_model()
    estimate = best
    if np.all(np.linalg.eigvalsh(H) < 0):
        peak: FloatArray = np.asarray(np.linalg.solve(-H, g), np.float64)
        if np.all((peak >= 0) & (peak <= 1)):
            estimate = peak
    return U, L, estimate, H


def _misfit(stats: FloatArray, observed: FloatArray) -> dict[str, Any]:
    """Could replays with statistics ``stats`` (R, p) have given ``observed`` (p,)?

    The prediction statistic of a new draw from the replays' normal distribution,
    ``T^2 = R/(R+1) d' S^-1 d``, scaled by ``(R - p) / (p (R - 1))``, is F(p, R - p).
    """
    from scipy.stats import f as f_dist

    R, p = stats.shape
    if R <= p:
        return {"f": math.nan, "p": math.nan, "failed": False, "worst": ""}
    mu = stats.mean(axis=0)
    cov = np.cov(stats, rowvar=False)
    d = observed - mu
    try:
        t2 = float(d @ np.linalg.solve(cov, d)) * R / (R + 1)
    except np.linalg.LinAlgError:
        return {"f": math.nan, "p": math.nan, "failed": False, "worst": ""}
    fval = t2 * (R - p) / (p * (R - 1))
    pval = float(f_dist.sf(fval, p, R - p))
    z = d / np.sqrt(np.diag(cov))
    worst = STATISTICS[int(np.argmax(np.abs(z)))]
    return {"f": fval, "p": pval, "failed": bool(pval < MISFIT_ALPHA), "worst": worst}


def _n_quad() -> int:
    d = len(SEARCH)
    return 1 + d + d * (d + 1) // 2


def _covariance(H: FloatArray) -> FloatArray:
    """``-H^-1`` where ``H`` is negative definite; infinite variances where it is not."""
    try:
        w, V = np.linalg.eigh(-H)
    except np.linalg.LinAlgError:
        return np.full(H.shape, math.inf)
    if np.any(w <= 0):  # flat or upward directions: no information there
        w = np.where(w > 0, w, 1e-12)
    return (V / w) @ V.T
