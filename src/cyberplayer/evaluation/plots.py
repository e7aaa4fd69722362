"""Figures of trials and graphs, written as PNG files.

Built on :class:`matplotlib.figure.Figure` directly, not on ``pyplot``: no global figure
state, no backend switching, nothing left open, safe in threads and on headless
machines (saving a PNG renders with Agg whatever backend is active).

Examples
--------
>>> import tempfile, pathlib
>>> t = np.arange(200) * 0.03
>>> x = 0.3 * np.sin(np.stack([t, t + 0.5]))
>>> with tempfile.TemporaryDirectory() as tmp:
...     out = plot_trial(t, x, ["CP", "VT5"], pathlib.Path(tmp) / "trial.png")
...     out.read_bytes()[:8] == b"\\x89PNG\\r\\n\\x1a\\n"
True
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator
from numpy.typing import ArrayLike, NDArray

from cyberplayer.core.constants import X_MAX, X_MIN

if TYPE_CHECKING:
    from cyberplayer.evaluation.observer import ObserverResult

__all__ = [
    "CP_COLOUR",
    "OTHER_COLOURS",
    "PERSON_COLOUR",
    "TARGET_COLOUR",
    "player_colours",
    "plot_distance_matrix",
    "plot_equivalence",
    "plot_graph",
    "plot_metric_boxplots",
    "plot_observer",
    "plot_sweep",
    "plot_training_curve",
    "plot_trial",
    "plot_velocity_distributions",
]

#: One colour per role, the same in every figure: the cyber player, the target it emulates
#: (the VT whose seat it takes), a person, and every other player by its place in the group.
#: The neighbours' mean is a dashed black line.
CP_COLOUR = "tab:red"
TARGET_COLOUR = "tab:blue"
PERSON_COLOUR = "tab:green"
OTHER_COLOURS = (
    "tab:orange",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
    "tab:gray",
)

#: Resolution of the saved figures, dots per inch.
DPI = 120
_WIDTH_IN = 9.0
_HEIGHT_IN = 3.6
_LINE_WIDTH = 1.2
_HIGHLIGHT_WIDTH = 2.6
#: Larger groups get legend entries only for the highlighted agent and the mean.
_MAX_LEGEND_AGENTS = 12


def _resolve_agent(highlight: int | str | None, labels: Sequence[str]) -> int | None:
    """Index of the highlighted agent, given as an index or a label."""
    if highlight is None:
        return None
    if isinstance(highlight, str):
        if highlight not in labels:
            raise ValueError(f"highlight {highlight!r} is not one of the labels {list(labels)}")
        return list(labels).index(highlight)
    if isinstance(highlight, bool) or not isinstance(highlight, int | np.integer):
        raise ValueError(f"highlight must be an agent index or label, got {highlight!r}")
    if not 0 <= highlight < len(labels):
        raise ValueError(f"highlight must be an agent in 0..{len(labels) - 1}, got {highlight}")
    return int(highlight)


def _check_labels(labels: Sequence[str], n: int, what: str) -> list[str]:
    if isinstance(labels, str):
        raise ValueError(f"labels must be a sequence of {n} strings, got the string {labels!r}")
    labels = [str(label) for label in labels]
    if len(labels) != n:
        raise ValueError(f"got {len(labels)} labels for {n} {what}")
    return labels


def _check_adjacency(A: ArrayLike) -> NDArray[np.bool_]:
    arr = np.asarray(A)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1]:
        raise ValueError(f"adjacency matrix must have shape (n, n), got shape {arr.shape}")
    return arr != 0


def player_colours(labels: Sequence[str], target: int | None = None) -> list[str]:
    """The colour of each player: :data:`CP_COLOUR` for a label starting with ``CP``,
    :data:`PERSON_COLOUR` for one starting with ``person``, :data:`TARGET_COLOUR` for the
    player at index ``target``, and :data:`OTHER_COLOURS` in turn for the others.

    >>> player_colours(["CP", "VT5", "VT6", "VT4"], target=3)
    ['tab:red', 'tab:orange', 'tab:purple', 'tab:blue']
    """
    out: list[str] = []
    others = 0
    for k, label in enumerate(labels):
        if label.startswith("CP"):
            out.append(CP_COLOUR)
        elif label.lower().startswith("person"):
            out.append(PERSON_COLOUR)
        elif k == target:
            out.append(TARGET_COLOUR)
        else:
            out.append(OTHER_COLOURS[others % len(OTHER_COLOURS)])
            others += 1
    return out


def _save(fig: Figure, path: str | os.PathLike[str]) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI, format="png")
    return out


def _draw_graph(
    ax: Axes,
    A: NDArray[np.bool_],
    labels: Sequence[str],
    highlight: int | None,
    colours: Sequence[str],
) -> None:
    """Nodes on a circle (node 0 at the top, clockwise), edges as straight lines."""
    n = A.shape[0]
    angle = np.pi / 2 - 2 * np.pi * np.arange(n) / n
    xy = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    for i, j in zip(*np.nonzero(np.triu(A | A.T, k=1)), strict=True):
        ax.plot(xy[[i, j], 0], xy[[i, j], 1], color="0.45", lw=1.0, zorder=1)
    size = [420 if k == highlight else 260 for k in range(n)]
    ax.scatter(xy[:, 0], xy[:, 1], s=size, c=colours, edgecolors="black", zorder=2)
    for k, label in enumerate(labels):
        ax.annotate(
            label,
            xy[k] * 1.38,
            ha="center",
            va="center",
            fontsize=8,
            fontweight="bold" if k == highlight else "normal",
        )
    ax.set_xlim(-1.6, 1.6)
    ax.set_ylim(-1.6, 1.6)
    ax.set_aspect("equal")
    ax.set_axis_off()


def plot_trial(
    t: ArrayLike,
    positions: ArrayLike,
    labels: Sequence[str],
    path: str | os.PathLike[str],
    *,
    title: str | None = None,
    highlight: int | str | None = None,
    target: int | str | None = None,
    neighbour_mean: ArrayLike | None = None,
    neighbour_mean_label: str = "neighbour mean",
    graph: ArrayLike | None = None,
) -> Path:
    """Plot every player's position over a trial, like Figure 3 of the paper.

    Parameters
    ----------
    t : array_like, shape (samples,)
        Time of each sample, seconds.
    positions : array_like, shape (agents, samples)
        Position of each player on the track.
    labels : sequence of str, length agents
        Legend entry of each player (``"CP"``, ``"VT5"``, ...). Groups of more than 12
        players list only the highlighted agent and the neighbour mean.
    path : str or path-like
        Where to write the PNG; missing parent directories are created.
    title : str, optional
        Figure title.
    highlight : int or str, optional
        Agent (index or label) drawn with a thicker line on top, e.g. the CP.
    target : int or str, optional
        The target VT (index or label), drawn in :data:`TARGET_COLOUR`; by default the
        highlighted agent unless that is the CP. Colours follow :func:`player_colours`.
    neighbour_mean : array_like, shape (samples,), optional
        Drawn as a dashed black line, e.g. the mean position of the highlighted
        agent's neighbours (the series the CP is compared against).
    neighbour_mean_label : str, default "neighbour mean"
        Legend entry of ``neighbour_mean``.
    graph : array_like, shape (agents, agents), optional
        Adjacency matrix of the trial, drawn in a small panel on the right.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        If the shapes disagree, ``t`` or ``positions`` is empty or not finite, or
        ``highlight`` names no agent.

    Notes
    -----
    The y-axis spans the track, [-0.5, 0.5] (docs/original.md, "Time, units, bounds"):
    positions are clipped to it, so nothing is hidden.
    """
    t_arr = np.asarray(t, dtype=float)
    x = np.asarray(positions, dtype=float)
    if t_arr.ndim != 1 or t_arr.size == 0:
        raise ValueError(f"t must have shape (samples,) with samples >= 1, got {t_arr.shape}")
    if x.ndim != 2:
        raise ValueError(f"positions must have shape (agents, samples), got shape {x.shape}")
    if x.shape[1] != t_arr.size:
        raise ValueError(
            f"positions has {x.shape[1]} samples per agent but t has {t_arr.size} "
            f"(positions must have shape (agents, samples) = (?, {t_arr.size}))"
        )
    if x.shape[0] == 0:
        raise ValueError("positions has no agents")
    if not (np.isfinite(t_arr).all() and np.isfinite(x).all()):
        raise ValueError("t and positions must be finite")
    names = _check_labels(labels, x.shape[0], "agents")
    focus = _resolve_agent(highlight, names)
    role = _resolve_agent(target, names)
    if role is None and focus is not None and not names[focus].startswith("CP"):
        role = focus
    colours = player_colours(names, role)
    mean = None
    if neighbour_mean is not None:
        mean = np.asarray(neighbour_mean, dtype=float)
        if mean.shape != t_arr.shape:
            raise ValueError(
                f"neighbour_mean must have shape (samples,) = {t_arr.shape}, got {mean.shape}"
            )
    adj = None
    if graph is not None:
        adj = _check_adjacency(graph)
        if adj.shape[0] != x.shape[0]:
            raise ValueError(f"graph has {adj.shape[0]} nodes but there are {x.shape[0]} agents")

    fig = Figure(figsize=(_WIDTH_IN + (2.4 if adj is not None else 0.0), _HEIGHT_IN))
    if adj is not None:
        grid = fig.add_gridspec(1, 2, width_ratios=[_WIDTH_IN, 2.4])
        ax = fig.add_subplot(grid[0, 0])
        _draw_graph(fig.add_subplot(grid[0, 1]), adj, names, focus, colours)
    else:
        ax = fig.add_subplot()
    show_all = len(names) <= _MAX_LEGEND_AGENTS
    for k, (label, row) in enumerate(zip(names, x, strict=True)):
        ax.plot(
            t_arr,
            row,
            color=colours[k],
            lw=_HIGHLIGHT_WIDTH if k == focus else _LINE_WIDTH,
            zorder=3 if k == focus else 2,
            label=label if show_all or k == focus else "_nolegend_",
        )
    if mean is not None:
        ax.plot(t_arr, mean, "k--", lw=1.4, zorder=4, label=neighbour_mean_label)
    ax.set_ylim(X_MIN, X_MAX)
    if t_arr.size > 1 and t_arr[-1] > t_arr[0]:
        ax.set_xlim(t_arr[0], t_arr[-1])
    ax.set_xlabel("time (s)")
    ax.set_ylabel("position")
    ax.grid(True, alpha=0.3)
    # Above the axes: inside, it would hide the turning points near the track ends.
    n_entries = len(ax.get_legend_handles_labels()[1])
    if n_entries:
        ax.legend(
            loc="lower right",
            bbox_to_anchor=(1.0, 1.0),
            ncol=min(n_entries, 6),
            fontsize=8,
            frameon=False,
        )
    if title is not None:
        # A figure title sits above the legend row instead of colliding with it.
        fig.suptitle(title, x=0.01, ha="left", fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_graph(
    A: ArrayLike,
    labels: Sequence[str],
    path: str | os.PathLike[str],
    *,
    title: str | None = None,
    highlight: int | str | None = None,
) -> Path:
    """Draw an interaction graph: nodes on a circle, edges as lines.

    Parameters
    ----------
    A : array_like, shape (n, n)
        Adjacency matrix (nonzero entries are edges).
    labels : sequence of str, length n
        Name of each node, in node order.
    path : str or path-like
        Where to write the PNG; missing parent directories are created.
    title : str, optional
        Figure title.
    highlight : int or str, optional
        Node (index or label) drawn larger, e.g. the target VT (in :data:`TARGET_COLOUR`
        unless it is the CP).

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        If ``A`` is not square or the labels do not match its size.
    """
    adj = _check_adjacency(A)
    if adj.shape[0] == 0:
        raise ValueError("graph has no nodes")
    names = _check_labels(labels, adj.shape[0], "nodes")
    focus = _resolve_agent(highlight, names)
    fig = Figure(figsize=(3.6, 3.6))
    ax = fig.add_subplot()
    _draw_graph(ax, adj, names, focus, player_colours(names, focus))
    if title is not None:
        ax.set_title(title)
    fig.tight_layout()
    return _save(fig, path)


def plot_training_curve(
    rms_vt: Sequence[Sequence[float]],
    rms_cp: Sequence[Sequence[float]],
    path: str | os.PathLike[str],
    *,
    title: str | None = None,
    window: int = 20,
) -> Path:
    """The training curve of paper Figure 2.

    For every training trial, the RMS position error between the target VT and each of
    its neighbours (blue) and between the CP and the same neighbour (red), with moving
    averages over ``window`` trials of their per-trial means.

    Parameters
    ----------
    rms_vt, rms_cp : sequence of sequences of float
        Per trial, one value per real neighbour of the target (lengths may vary).
    """
    if len(rms_vt) != len(rms_cp) or not len(rms_vt):
        raise ValueError("need the same, non-zero number of trials for the VT and the CP")
    fig = Figure(figsize=(_WIDTH_IN, _HEIGHT_IN))
    ax = fig.add_subplot(1, 1, 1)
    for vals, colour, label in (
        (rms_vt, TARGET_COLOUR, "VT vs neighbour"),
        (rms_cp, CP_COLOUR, "CP vs neighbour"),
    ):
        xs = [k for k, v in enumerate(vals) for _ in v]
        ys = [y for v in vals for y in v]
        ax.scatter(xs, ys, s=4, color=colour, alpha=0.35, linewidths=0, label=label)
        means = np.array([np.mean(v) if len(v) else np.nan for v in vals])
        # A short run still gets a curve: at most half its trials per average.
        w = max(1, min(window, (means.size + 1) // 2))
        kernel = np.ones(w) / w
        smooth = np.convolve(np.nan_to_num(means), kernel, mode="valid")
        if smooth.size < 2:  # a single point draws no line: no legend entry for it
            continue
        ax.plot(
            np.arange(w - 1, means.size),
            smooth,
            color=colour,
            lw=2,
            label=f"{label.split()[0]} mean ({w}-trial moving average)",
        )
    ax.set_xlabel("trial")
    ax.set_ylabel("RMS position error")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize=8, ncol=2)
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


_METRIC_LABELS = {
    "phase_error": "relative phase error (rad)",
    "rms": "RMS position error",
    "time_lag": "time lag (s)",
    "max_xcov": "max cross-covariance K",
    "group_sync": "group synchronisation (Eq. 5)",
    "dyadic_sync": "dyadic synchronisation",
    "velocity_emd": "velocity EMD to VT4",
}


def _metric_name(name: str) -> str:
    """A metric's name without its unit: for axes in target sd units."""
    return _METRIC_LABELS.get(name, name).split(" (")[0]


def plot_metric_boxplots(
    table: dict[str, dict[str, NDArray[np.float64]]],
    path: str | os.PathLike[str],
    *,
    names: Sequence[str] = ("phase_error", "rms", "time_lag", "max_xcov", "group_sync"),
    labels: tuple[str, str] = ("CP", "VT4"),
    p_values: dict[str, float | None] | None = None,
    title: str | None = None,
) -> Path:
    """Boxplots of per-trial metrics, CP against the target (paper Figure 4).

    Parameters
    ----------
    table : dict
        ``{"cp": {metric: (trials,)}, "target": {metric: (trials,)}}``.
    p_values : dict, optional
        Wilcoxon p per metric, printed above each panel.
    """
    fig = Figure(figsize=(2.3 * len(names), 3.4))
    for i, name in enumerate(names):
        ax = fig.add_subplot(1, len(names), i + 1)
        data = [np.asarray(table[k][name], float) for k in ("cp", "target")]
        data = [d[np.isfinite(d)] for d in data]
        ax.boxplot(data, tick_labels=list(labels), widths=0.6)
        ax.set_title(_METRIC_LABELS.get(name, name), fontsize=8)
        if p_values and p_values.get(name) is not None:
            ax.text(
                0.5,
                0.98,
                f"p = {p_values[name]:.3f}",
                transform=ax.transAxes,
                ha="center",
                va="top",
                fontsize=8,
            )
        ax.grid(alpha=0.3, axis="y")
        ax.tick_params(labelsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_velocity_distributions(
    v_cp: ArrayLike,
    v_target: ArrayLike,
    path: str | os.PathLike[str],
    *,
    labels: tuple[str, str] = ("CP", "VT4"),
    title: str | None = None,
    bins: int = 80,
    more: dict[str, ArrayLike] | None = None,
) -> Path:
    """Histograms (densities) of the CP's and the target's velocities over all trials;
    ``more``: further labelled series (a person's recording, another CP), drawn as lines."""
    a = np.asarray(v_cp, float).ravel()
    b = np.asarray(v_target, float).ravel()
    extra = {k: np.asarray(v, float).ravel() for k, v in (more or {}).items()}
    lim = float(np.percentile(np.abs(np.concatenate([a, b, *extra.values()])), 99.5)) or 1.0
    edges = np.linspace(-lim, lim, bins + 1).tolist()
    fig = Figure(figsize=(6.0, 3.6))
    ax = fig.add_subplot(1, 1, 1)
    ax.hist(b, bins=edges, density=True, alpha=0.5, color=TARGET_COLOUR, label=labels[1])
    ax.hist(a, bins=edges, density=True, histtype="step", lw=1.8, color=CP_COLOUR, label=labels[0])
    # The further series are neither the CP nor the target: a person, another CP.
    others = iter(OTHER_COLOURS)
    colours = [PERSON_COLOUR if k.lower().startswith("person") else next(others) for k in extra]
    for (label, v), color in zip(extra.items(), colours, strict=True):
        ax.hist(v, bins=edges, density=True, histtype="step", lw=1.4, color=color, label=label)
    ax.set_xlabel("velocity (units/s)")
    ax.set_ylabel("density")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    if title:
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, path)


def plot_equivalence(
    intervals: dict[str, dict[str, tuple[float, float, float]]],
    margin: float,
    path: str | os.PathLike[str],
    *,
    title: str | None = None,
) -> Path:
    """Forest plot: each metric's CP - target difference and 90% CI per mode, in sd units.

    Parameters
    ----------
    intervals : dict
        ``{mode: {metric: (difference, ci_low, ci_high)}}`` in target sd units.
    margin : float
        The equivalence margin, drawn as a shaded band ``(-margin, margin)``.
    """
    modes = list(intervals)
    metrics = list(next(iter(intervals.values()))) if modes else []
    fig = Figure(figsize=(7.2, 0.55 * len(metrics) * max(len(modes), 1) + 1.6))
    ax = fig.add_subplot(1, 1, 1)
    ax.axvspan(-margin, margin, color="tab:green", alpha=0.15, label=f"margin ±{margin:g} sd")
    ax.axvline(0.0, color="0.4", lw=0.8)
    colours = ("tab:blue", "tab:orange", "tab:purple", "tab:red")
    ticks, labels = [], []
    for i, name in enumerate(metrics):
        for j, mode in enumerate(modes):
            y = -(i * (len(modes) + 0.6) + j)
            d, lo, hi = intervals[mode][name]
            inside = -margin < lo and hi < margin
            ax.errorbar(
                [d],
                [y],
                xerr=[[d - lo], [hi - d]],
                fmt="o" if inside else "s",
                color=colours[j % len(colours)],
                capsize=3,
                label=mode if i == 0 else None,
            )
            ticks.append(y)
            labels.append(f"{_metric_name(name)} ({mode})")
    reach = max([margin, *(abs(v) for m in intervals.values() for t in m.values() for v in t)])
    ax.set_xlim(-1.15 * reach, 1.15 * reach)
    ax.xaxis.set_major_locator(MaxNLocator(7, symmetric=True))
    ax.set_yticks(ticks, labels, fontsize=7)
    ax.set_xlabel(
        "CP - target, in target between-trial sd (mean, 90% CI; circle: equivalent, square: not)",
        fontsize=8,
    )
    ax.grid(alpha=0.3, axis="x")
    ax.legend(fontsize=7, loc="best")
    if title:
        import textwrap

        ax.set_title("\n".join(textwrap.wrap(title, 70)), fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def plot_sweep(
    cells: Sequence[str],
    groups: Sequence[str],
    intervals: dict[str, dict[str, list[tuple[float, float, float] | None]]],
    margin: float,
    path: str | os.PathLike[str],
    *,
    title: str | None = None,
) -> Path:
    """Forest plots of a sweep: per mode and metric, every cell's difference and 90% CI.

    Parameters
    ----------
    cells, groups : sequence of str
        The cells' labels, and the group (target) of each; cells of a group are drawn
        together, groups separated by a line and named on the left.
    intervals : dict
        ``{mode: {metric: [(difference, ci_low, ci_high) or None per cell]}}`` in target
        sd units; None (a failed cell) leaves its row empty, marked "failed".
    margin : float
        The equivalence margin, drawn as a shaded band ``(-margin, margin)``.
    """
    modes = list(intervals)
    metrics = list(next(iter(intervals.values()))) if modes else []
    rank = {g: k for k, g in enumerate(dict.fromkeys(groups))}
    order = sorted(range(len(cells)), key=lambda i: (rank[groups[i]], i))
    n = len(cells)
    fig = Figure(figsize=(2.3 * max(len(metrics), 1) + 1.6, 0.32 * n * max(len(modes), 1) + 1.4))
    axes = fig.subplots(max(len(modes), 1), max(len(metrics), 1), squeeze=False, sharey=True)
    for r, mode in enumerate(modes):
        for c, name in enumerate(metrics):
            ax = axes[r][c]
            ax.axvspan(-margin, margin, color="tab:green", alpha=0.15)
            ax.axvline(0.0, color="0.4", lw=0.8)
            values = intervals[mode][name]
            for y, i in enumerate(order):
                iv = values[i]
                if iv is None:
                    ax.text(0.0, -y, "failed", ha="center", va="center", fontsize=6, color="0.5")
                    continue
                d, lo, hi = iv
                inside = -margin < lo and hi < margin
                ax.errorbar(
                    [d],
                    [-y],
                    xerr=[[d - lo], [hi - d]],
                    fmt="o" if inside else "s",
                    ms=3,
                    capsize=2,
                    color="tab:blue" if inside else "tab:red",
                )
            for y in range(1, n):
                if groups[order[y]] != groups[order[y - 1]]:
                    ax.axhline(-y + 0.5, color="0.6", lw=0.6)
            reach = max([margin, *(abs(v) for iv in values if iv is not None for v in iv)])
            ax.set_xlim(-1.15 * reach, 1.15 * reach)
            ax.xaxis.set_major_locator(MaxNLocator(5, symmetric=True))
            ax.tick_params(labelsize=6)
            ax.grid(alpha=0.3, axis="x")
            ax.set_title(f"{_metric_name(name)} ({mode})", fontsize=7)
        axes[r][0].set_yticks([-y for y in range(n)], [cells[i] for i in order], fontsize=6)
        axes[r][0].set_ylim(-n + 0.5, 0.5)
    fig.supxlabel(
        "CP - target, in target sd (mean, 90% CI; the band: ±margin; circle: "
        "equivalent, square: not)",
        fontsize=7,
    )
    if title:
        fig.suptitle(title, fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def plot_distance_matrix(
    matrix: ArrayLike,
    labels: Sequence[str],
    path: str | os.PathLike[str],
    *,
    title: str = "velocity distribution distance (1-D Wasserstein)",
) -> Path:
    """A heat map of a distance matrix (``signature compare``), each cell's value written
    in it for up to 20 items."""
    m = np.asarray(matrix, dtype=np.float64)
    n = m.shape[0]
    names = _check_labels(labels, n, "items")
    size = max(4.0, 0.45 * n + 2.0)
    fig = Figure(figsize=(size + 1.0, size))
    ax = fig.add_subplot()
    im = ax.imshow(m, cmap="viridis", origin="upper")
    ax.set_xticks(range(n), names, rotation=90, fontsize=8)
    ax.set_yticks(range(n), names, fontsize=8)
    if n <= 20:
        top = float(np.nanmax(m)) if m.size else 0.0
        for i in range(n):
            for j in range(n):
                ax.text(
                    j,
                    i,
                    f"{m[i, j]:.2f}",
                    ha="center",
                    va="center",
                    fontsize=8 if n <= 12 else 7,
                    color="w" if m[i, j] < 0.6 * top else "k",
                )
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return _save(fig, path)


def plot_vt_fit(fit: Any, path: str | os.PathLike[str]) -> Path:
    """A fitted VT's search: every candidate's synthetic log-likelihood against each
    parameter, the estimate and its 90 % interval (``fit``: a
    :class:`cyberplayer.game.vt_fit.VTFit`)."""
    names = ["omega", *fit.ratios] if fit.ratios else list(fit.parameters)
    fits = {**fit.parameters, **fit.ratios}
    fig = Figure(figsize=(3.2 * len(names), 3.2))
    axes = fig.subplots(1, len(names), sharey=True)
    ll = np.array([e["log_likelihood"] for e in fit.evaluated])
    keep = ll > np.nanmax(ll) - 40  # the candidates near the top
    for ax, k in zip(axes, names, strict=True):
        key = {"theta_s/theta_p": "rho_s", "theta_v/theta_p": "rho_v"}.get(k, k)
        vals = np.array([e[key] for e in fit.evaluated])
        ax.scatter(vals[keep], ll[keep], s=8, color="0.45", label="candidates")
        p = fits[k]
        ax.axvspan(*p.ci90, color=TARGET_COLOUR, alpha=0.15, label="90% interval")
        ax.axvline(p.estimate, color=TARGET_COLOUR, label="estimate")
        ax.set_xlabel(k if p.identified else f"{k} (not identified)")
    axes[0].set_ylabel("synthetic log-likelihood")
    axes[0].legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    return _save(fig, path)


def plot_observer(
    results: Mapping[str, ObserverResult],
    path: str | os.PathLike[str],
    *,
    title: str | None = None,
) -> Path:
    """The observer test per mode: window ROC curves (the CP against the target with all
    features at each rate in :data:`CP_COLOUR`, the target against itself in
    :data:`TARGET_COLOUR`, the noise row in grey) and the permutation importance of the
    feature groups and of the ten most important features (the CP row at the game's rate).

    ``results``: ``{mode: ObserverResult}`` (:func:`cyberplayer.evaluation.observer.observer_test`).
    """
    modes = list(results)
    fig = Figure(figsize=(4.2 * max(len(modes), 1), 7.4))
    for j, mode in enumerate(modes):
        res = results[mode]
        rates = res.config.rates
        ax = fig.add_subplot(2, len(modes), j + 1)
        ax.plot([0, 1], [0, 1], color="0.7", lw=0.8, ls=":")
        styles = ("-", "--", "-.", ":")
        for k, rate in enumerate(rates):
            for name, colour in (("cp", CP_COLOUR), ("self", TARGET_COLOUR), ("noise", "0.45")):
                key = f"{name}@{rate:.0f}Hz"
                if key not in res.rows:
                    continue
                row = res.rows[key]
                fpr, tpr = row.roc["window"]
                label = {"cp": "CP vs target", "self": "target vs itself", "noise": "+ noise"}
                ax.plot(
                    fpr,
                    tpr,
                    color=colour,
                    ls=styles[k % len(styles)],
                    lw=_LINE_WIDTH,
                    label=f"{label[name]}, {rate:.0f} Hz: {row.window_auc:.2f}",
                )
        ax.set_xlabel("false positive rate (target windows)", fontsize=8)
        ax.set_ylabel("true positive rate", fontsize=8)
        ax.set_title(f"{mode}: window ROC (AUC)", fontsize=9)
        ax.legend(fontsize=6, loc="lower right")
        ax.set_aspect("equal")
        bx = fig.add_subplot(2, len(modes), len(modes) + j + 1)
        main = res.rows.get(f"cp@{rates[0]:.0f}Hz")
        if main is not None and main.importance:
            groups = [(f"[{g}]", v) for g, v in main.group_importance.items()]
            top = sorted(main.importance.items(), key=lambda kv: -kv[1])[:10]
            bars = [*groups, *top]
            y = np.arange(len(bars))[::-1]
            colours = [TARGET_COLOUR if n.startswith("[") else CP_COLOUR for n, _ in bars]
            bx.barh(y, [v for _, v in bars], color=colours)
            bx.set_yticks(y, [n for n, _ in bars], fontsize=7)
            bx.axvline(0.0, color="0.4", lw=0.8)
        bx.set_xlabel("drop of the window AUC when permuted", fontsize=8)
        bx.set_title("importance: [groups], then the top features", fontsize=9)
        bx.grid(alpha=0.3, axis="x")
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return _save(fig, path)
