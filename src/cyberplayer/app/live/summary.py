"""Figures of a finished live trial: group synchronisation and, per player, RMS, lag and K.

A human seat played by its stand-in VT for part of the trial (a disconnect) is summarised
over the longest stretch the person played it (``samples_used``); the samples the VT
played are reported apart (``stand_in``) and never mixed into the person's figures.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cyberplayer.core.constants import DT
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game.graphs import neighbour_mean_matrix

#: Samples of the participant's feedback plot (their motion against the group's).
FEEDBACK_POINTS = 200


def longest_run(mask: NDArray[np.bool_]) -> tuple[int, int]:
    """``(start, stop)`` of the longest run of True in ``mask`` (``(0, 0)`` if none).

    >>> longest_run(np.array([True, False, True, True, False]))
    (2, 4)
    """
    best, start = (0, 0), None
    for k, value in enumerate([*mask.tolist(), False]):
        if value and start is None:
            start = k
        elif not value and start is not None:
            if k - start > best[1] - best[0]:
                best = (start, k)
            start = None
    return best


def explain(lag_s: float | None, rms: float | None, sync: float | None) -> list[str]:
    """One plain-language line per figure, for the participant's end-of-trial screen.

    >>> explain(-0.2, 0.05, 0.9)[1]
    'Your lag: -0.20 s. Negative: you moved after the others (you followed them by 0.20 s).'
    """
    lines = []
    if sync is not None:
        lines.append(
            f"Group synchronisation: {sync:.2f} (1 = everyone moved in perfect step, "
            "0 = no common rhythm)."
        )
    if lag_s is not None:
        if abs(lag_s) < 0.015:
            lines.append(
                f"Your lag: {lag_s:.2f} s. About zero: you moved at the same time as the others."
            )
        elif lag_s < 0:
            lines.append(
                f"Your lag: {lag_s:.2f} s. Negative: you moved after the others (you "
                f"followed them by {-lag_s:.2f} s)."
            )
        else:
            lines.append(
                f"Your lag: +{lag_s:.2f} s. Positive: you moved before the others "
                f"(you led them by {lag_s:.2f} s)."
            )
    if rms is not None:
        lines.append(
            f"Your distance to the others: {rms:.3f} track units on average (RMS; "
            "0 = always on the same spot)."
        )
    return lines


def trial_summary(
    x: NDArray[np.float64],
    graph: NDArray[np.bool_],
    names: list[str],
    kinds: list[str],
    stand_in: NDArray[np.bool_] | None = None,
) -> dict[str, Any]:
    """Metrics of one finished trial: group synchronisation and, per player, RMS, lag, K.

    Parameters
    ----------
    x : ndarray, shape (players, samples)
    graph : ndarray of bool, shape (players, players)
    names, kinds : list of str
    stand_in : ndarray of bool, shape (players, samples), optional
        True where a human seat was played by its stand-in VT.

    Returns
    -------
    dict
        Each player is compared with the mean position of its neighbours. A metric that
        cannot be computed (too short a trial, a player that did not move) is ``None``
        with the reason in ``notes``.
    """
    from cyberplayer.analysis.metrics import (
        cross_covariance,
        group_synchronization_from_positions,
        rms_error,
    )

    if stand_in is None:
        stand_in = np.zeros(x.shape, dtype=bool)
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        return _trial_summary(
            x,
            graph,
            names,
            kinds,
            stand_in,
            cross_covariance,
            group_synchronization_from_positions,
            rms_error,
        )


def _figures(entry, ref, xi, name, notes, cross_covariance, rms_error):
    entry["rms"] = float(rms_error(xi, ref)) if xi.size else None
    try:
        xc = cross_covariance(ref, xi)
        entry["lag_s"] = None if not np.isfinite(xc.lag_s) else float(xc.lag_s)
        entry["K"] = None if not np.isfinite(xc.K) else float(xc.K)
    except CyberplayerError as exc:
        entry["lag_s"] = entry["K"] = None
        notes.append(f"{name} lag/K: {exc}")


def _trial_summary(x, graph, names, kinds, stand_in, cross_covariance, group_sync, rms_error):
    notes: list[str] = []
    out: dict[str, Any] = {"n_samples": int(x.shape[1]), "duration_s": x.shape[1] * DT}
    try:
        rho_t, rho = group_sync(x)
        out["group_synchronization"] = float(rho)
        out["group_synchronization_t"] = rho_t[:: max(1, len(rho_t) // 200)].round(4).tolist()
    except (CyberplayerError, ValueError, FloatingPointError) as exc:
        out["group_synchronization"] = None
        notes.append(f"group synchronisation: {exc}")
    W = neighbour_mean_matrix(graph)
    players = []
    for i, name in enumerate(names):
        ref = W[i] @ x
        entry: dict[str, Any] = {"seat": i, "name": name, "kind": kinds[i]}
        vt = stand_in[i]
        if kinds[i] == "human" and vt.any():
            a, b = longest_run(~vt)
            entry["samples_used"] = [a, b]
            n_vt = int(vt.sum())
            entry["stand_in"] = {"samples": n_vt, "seconds": round(n_vt * DT, 3)}
            notes.append(
                f"{name}: played by the stand-in VT for {vt.sum() * DT:.2f} s; the "
                f"figures use samples {a}..{b - 1}, played by the person"
            )
            _figures(entry, ref[a:b], x[i, a:b], name, notes, cross_covariance, rms_error)
        else:
            _figures(entry, ref, x[i], name, notes, cross_covariance, rms_error)
        players.append(entry)
    out["players"] = players
    out["notes"] = notes
    return out


def feedback(
    summary: dict[str, Any], x: NDArray[np.float64], seat: int, graph: NDArray[np.bool_]
) -> dict[str, Any]:
    """The participant's end-of-trial message: figures, lines in words and a small plot.

    ``plot`` holds at most :data:`FEEDBACK_POINTS` samples of the seat's position (``you``)
    and of its neighbours' mean (``group``), with their times ``t`` (s).
    """
    own = next((p for p in summary.get("players", []) if p["seat"] == seat), None)
    step = max(1, x.shape[1] // FEEDBACK_POINTS)
    ref = neighbour_mean_matrix(graph)[seat] @ x
    sync = summary.get("group_synchronization")
    return {
        "trial": summary.get("trial"),
        "group_synchronization": sync,
        "you": own,
        "lines": explain(own and own.get("lag_s"), own and own.get("rms"), sync),
        "plot": {
            "t": (np.arange(0, x.shape[1], step) * DT).round(3).tolist(),
            "you": x[seat, ::step].round(4).tolist(),
            "group": ref[::step].round(4).tolist(),
        },
    }
