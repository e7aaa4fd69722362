"""Probe (not a package feature): can a person's VT parameters be fitted from their
recording? docs/lab/experiments.md, "VT parameters from a recording", has the answer so
far (not yet: every fit ends on a grid edge)::

    python examples/vt_fit_probe.py ../shared/reference-data/mirrorgame/reference2.mat 4

What was tried:

The paper's VTs were each "ad-hoc parameterised" to emulate the person whose recordings
trained their Markov chain. :func:`fit_vt_params` does this by simulation. The VT carries
the person's signature and plays in a group (the target's seat of the validation group,
random graphs). Its parameters are chosen so that its kinematics in the group match the
person's recording. Five features are matched (:func:`kinematic_features`): position sd,
velocity sd, median and 90th percentile of the speed, and the mean frequency of the
position spectrum. The objective is the sum of their squared relative errors.

What the design assumed the data identify:

- ``theta_s`` (with ``theta_p = 1 - theta_v - theta_s``, the paper's constraint) sets how
  much of the person's own motion survives the group's pull. Every velocity feature grows
  with it from about 0.15 on, so it is identified there. Below about 0.15 the group's pull
  dominates and the features hardly change.
- ``omega`` (the HKB stiffness) changes the position sd by a few per cent over
  [0.1, 2] and nothing else: the optimal control dominates the HKB term. It is reported,
  and marked not identified unless the objective's profile says otherwise.
- ``theta_v`` is kept at 0.05, the paper's value for every VT: the features do not
  separate it from ``theta_p``.

Every candidate plays the same seeded trials (common random numbers), so the objective is
a smooth function of the parameters and the fit is repeatable.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cyberplayer.core.constants import DT
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game.optimal_control import VTParams

#: Matched features, in the order of :func:`kinematic_features`.
FEATURES: tuple[str, ...] = (
    "position_sd",
    "velocity_sd",
    "speed_median",
    "speed_q90",
    "frequency_hz",
)
#: theta_v of every fitted VT (the paper's value).
THETA_V = 0.05
#: Search grids: omega (coarse, log-spaced) and theta_s (theta_p = 1 - THETA_V - theta_s).
OMEGA_GRID: tuple[float, ...] = (0.1, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0)
THETA_S_GRID: tuple[float, ...] = tuple(float(v) for v in np.round(np.linspace(0.02, 0.92, 16), 3))
#: A parameter is identified when moving it away from the fit by more than its window
#: (other parameter re-optimised) raises the objective by more than this (a 10% error in
#: one feature).
IDENTIFIED_RISE = 0.01
WINDOWS = {"omega": 0.5, "theta_s": 0.1}  # omega: relative (x0.5 / x1.5); theta_s: absolute
#: Low-pass cut-off of the positions before the features (Hz).
SMOOTH_HZ = 2.0
#: Shortest recording the fit accepts (s), and the smallest position sd (track units).
MIN_DURATION_S = 10.0
MIN_POSITION_SD = 0.01


def kinematic_features(x: ArrayLike, dt: float = DT) -> dict[str, float]:
    """The five matched features of positions ``x`` (..., samples).

    The positions are first low-passed (zero-phase 4th-order Butterworth at
    :data:`SMOOTH_HZ`) and the velocity is their central difference: a recording's finite
    differences carry sensor noise that a VT's velocity does not, and the same filter on
    both makes them comparable. Leading dimensions are pooled (trials). The frequency is
    the power-weighted mean frequency of the Welch spectrum of the centred position
    (segments of 512 samples, or the whole series if shorter).

    Examples
    --------
    >>> t = np.arange(2000) * DT
    >>> f = kinematic_features(0.1 * np.sin(2 * np.pi * 0.5 * t))
    >>> round(f["position_sd"], 3), round(f["velocity_sd"], 3)
    (0.071, 0.222)
    >>> abs(f["frequency_hz"] - 0.5) < 0.05
    True
    """
    from scipy.signal import butter, sosfiltfilt, welch

    xa = np.asarray(x, dtype=np.float64)
    sos = butter(4, SMOOTH_HZ, fs=1.0 / dt, output="sos")
    xa = sosfiltfilt(sos, xa, axis=-1)
    va = np.gradient(xa, dt, axis=-1)
    xc = xa - xa.mean(axis=-1, keepdims=True)
    f, P = welch(xc, fs=1.0 / dt, nperseg=min(512, xa.shape[-1]), axis=-1)
    P = P.reshape(-1, P.shape[-1]).mean(axis=0)
    speed = np.abs(va)
    return {
        "position_sd": float(xc.std()),
        "velocity_sd": float(va.std()),
        "speed_median": float(np.median(speed)),
        "speed_q90": float(np.quantile(speed, 0.9)),
        "frequency_hz": float((f * P).sum() / P.sum()),
    }


def _objective(vt: dict[str, float], person: dict[str, float]) -> float:
    return float(sum(((vt[k] - person[k]) / person[k]) ** 2 for k in FEATURES))


@dataclass(frozen=True)
class VTFit:
    """Result of :func:`fit_vt_params`.

    Attributes
    ----------
    params : VTParams
        The fitted VT (scalars).
    person, vt : dict
        The person's features and the fitted VT's in the group (:data:`FEATURES`).
    objective : float
        Sum of squared relative feature errors at the fit.
    identified : dict
        Per fitted parameter, whether the data identify it (module docstring).
    at_bound : tuple of str
        Parameters that ended on an edge of their grid (the person is beyond what a VT in
        this group reaches).
    profile : dict
        Per parameter, its grid and the objective minimised over the other parameter.
    n_trials, duration_s, seed, group : as given to the fit.
    """

    params: VTParams
    person: dict[str, float]
    vt: dict[str, float]
    objective: float
    identified: dict[str, bool]
    at_bound: tuple[str, ...]
    profile: dict[str, dict[str, list[float]]]
    n_trials: int
    duration_s: float
    seed: int
    group: str


def _check_recordings(recordings: Sequence[Any]) -> None:
    if not recordings:
        raise CyberplayerError("give at least one recording to fit VT parameters")
    for r in recordings:
        seconds = len(r.position) * DT
        if seconds < MIN_DURATION_S:
            raise CyberplayerError(
                f"recording {r.name!r} lasts {seconds:.1f} s; fitting VT parameters needs "
                f"at least {MIN_DURATION_S:g} s"
            )
        if not np.isfinite(r.position).all() or float(np.std(r.position)) < MIN_POSITION_SD:
            raise CyberplayerError(
                f"recording {r.name!r} barely moves (position sd {float(np.std(r.position)):.4f}"
                f" < {MIN_POSITION_SD}); its VT parameters cannot be fitted"
            )


def fit_vt_params(
    recordings: Sequence[Any],
    signature: Any,
    *,
    group: str = "validation",
    n_trials: int = 20,
    duration_s: float = 60.0,
    seed: int = 0,
    progress: bool | None = False,
) -> VTFit:
    """Fit ``omega`` and ``theta_s`` of the VT that carries ``signature`` (module docstring).

    Parameters
    ----------
    recordings : sequence of :class:`cyberplayer.game.signature.fit.Recording`
        The person's recordings (pooled).
    signature : Signature
        The person's fitted signature, carried by the VT.
    group : str
        The group preset whose target seat the VT takes.
    n_trials, duration_s, seed :
        The simulated trials every candidate plays (the same for all).

    Returns
    -------
    VTFit
    """
    from tqdm.auto import tqdm

    from cyberplayer.game import presets
    from cyberplayer.game.simulation import simulate

    _check_recordings(recordings)
    feats = [kinematic_features(r.position) for r in recordings]
    weights = np.array([len(r.position) for r in recordings], dtype=np.float64)
    person = {k: float(np.average([f[k] for f in feats], weights=weights)) for k in FEATURES}
    members = presets.group(group)
    base = replace(members[-1], signature=signature)

    def features(omega: float, theta_s: float) -> dict[str, float]:
        p = replace(
            base.params,
            omega=omega,
            theta_s=theta_s,
            theta_v=THETA_V,
            theta_p=1.0 - THETA_V - theta_s,
        )
        res = simulate(
            [*members[:-1], replace(base, params=p)],
            n_trials=n_trials,
            duration_s=duration_s,
            seed=seed,
        )
        return kinematic_features(res.x[:, -1])

    grid = np.full((len(OMEGA_GRID), len(THETA_S_GRID)), np.inf)
    with tqdm(
        total=grid.size,
        desc="fitting VT",
        unit="VT",
        leave=False,
        disable=not progress if progress is not None else None,
    ) as bar:
        for i, om in enumerate(OMEGA_GRID):
            for j, ts in enumerate(THETA_S_GRID):
                grid[i, j] = _objective(features(om, ts), person)
                bar.update(1)
    i, j = np.unravel_index(int(np.argmin(grid)), grid.shape)
    omega, theta_s = OMEGA_GRID[i], THETA_S_GRID[j]
    # Refine theta_s between its grid neighbours (parabola through three points).
    if 0 < j < len(THETA_S_GRID) - 1:
        a, b, c = grid[i, j - 1], grid[i, j], grid[i, j + 1]
        h = THETA_S_GRID[j + 1] - THETA_S_GRID[j]
        denom = a - 2 * b + c
        if denom > 0:
            theta_s = float(
                np.clip(
                    theta_s + 0.5 * h * (a - c) / denom, THETA_S_GRID[j - 1], THETA_S_GRID[j + 1]
                )
            )
    vt = features(omega, theta_s)
    best = _objective(vt, person)
    prof_om = grid.min(axis=1)
    prof_ts = grid.min(axis=0)
    lo, hi = omega * (1 - WINDOWS["omega"]), omega * (1 + WINDOWS["omega"])
    om_far = [k for k, v in enumerate(OMEGA_GRID) if v < lo or v > hi]
    ts_far = [k for k, v in enumerate(THETA_S_GRID) if abs(v - theta_s) > WINDOWS["theta_s"]]
    identified = {
        "omega": bool(om_far) and float(prof_om[om_far].min()) > best + IDENTIFIED_RISE,
        "theta_s": bool(ts_far) and float(prof_ts[ts_far].min()) > best + IDENTIFIED_RISE,
    }
    at_bound = tuple(
        name
        for name, k, n in (("omega", i, len(OMEGA_GRID)), ("theta_s", j, len(THETA_S_GRID)))
        if k in (0, n - 1)
    )
    params = replace(
        base.params,
        omega=float(omega),
        theta_s=float(theta_s),
        theta_v=THETA_V,
        theta_p=1.0 - THETA_V - float(theta_s),
    )
    finite = [float(v) if math.isfinite(v) else None for v in prof_om]
    return VTFit(
        params=params,
        person=person,
        vt=vt,
        objective=best,
        identified=identified,
        at_bound=at_bound,
        profile={
            "omega": {"grid": list(OMEGA_GRID), "objective": finite},  # type: ignore[dict-item]
            "theta_s": {"grid": list(THETA_S_GRID), "objective": [float(v) for v in prof_ts]},
        },
        n_trials=n_trials,
        duration_s=duration_s,
        seed=seed,
        group=group,
    )


def describe_fit(fit: VTFit) -> str:
    """One line: the fitted parameters, what is identified, the feature errors."""
    p = fit.params
    ident = ", ".join(
        f"{k} {'identified' if v else 'not identified'}" for k, v in fit.identified.items()
    )
    errs = ", ".join(f"{k} {100 * (fit.vt[k] / fit.person[k] - 1):+.0f}%" for k in FEATURES)
    bound = f"; at the grid edge: {', '.join(fit.at_bound)}" if fit.at_bound else ""
    return (
        f"omega {p.omega:.3g}, theta_p {p.theta_p:.3g}, theta_s {p.theta_s:.3g}, "
        f"theta_v {p.theta_v:.3g} ({ident}); VT vs person: {errs}{bound}"
    )


def main() -> None:
    import sys

    from cyberplayer.game.signature.fit import fit_signature, read_recordings

    path, index = sys.argv[1], int(sys.argv[2])
    recordings = read_recordings(path, index=index)
    signature = fit_signature(recordings, seed=0, name=f"rec{index}").signature
    fit = fit_vt_params(recordings, signature, progress=None)
    print(f"{path}@{index}: {describe_fit(fit)}")
    for name in ("theta_s", "omega"):
        prof = fit.profile[name]
        print(
            f"  profile over {name}:",
            " ".join(
                f"{g:g}:{v:.3f}" for g, v in zip(prof["grid"], prof["objective"], strict=True)
            ),
        )


if __name__ == "__main__":
    main()
