"""Every figure: one colour per role (the CP, its target, a person, the others), and a
legend that lists exactly what is drawn."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.collections import PathCollection
from matplotlib.colors import to_hex
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from cyberplayer.evaluation import plots
from cyberplayer.evaluation.plots import CP_COLOUR, PERSON_COLOUR, TARGET_COLOUR


@pytest.fixture
def figures(monkeypatch: pytest.MonkeyPatch) -> list[Figure]:
    """The figures the plotting functions save (each goes through ``plots._save``)."""
    saved: list[Figure] = []
    real = plots._save

    def spy(fig: Figure, path: Any) -> Path:
        saved.append(fig)
        return real(fig, path)

    monkeypatch.setattr(plots, "_save", spy)
    return saved


def _draws_something(handle: Any) -> bool:
    if isinstance(handle, Line2D):
        return len(handle.get_xdata()) >= 2
    if isinstance(handle, PathCollection):
        return len(handle.get_offsets()) >= 1
    if isinstance(handle, Patch):
        return True
    if hasattr(handle, "patches"):  # a histogram's BarContainer
        return len(handle.patches) > 0
    return hasattr(handle, "lines")  # an errorbar container


def _check_legends(fig: Figure) -> dict[str, Any]:
    """Each axes' legend names exactly its labelled artists, each of which draws
    something; returns label -> handle."""
    out: dict[str, Any] = {}
    for ax in fig.axes:
        handles, labels = ax.get_legend_handles_labels()
        legend = ax.get_legend()
        shown = [t.get_text() for t in legend.get_texts()] if legend is not None else []
        assert shown == labels, (shown, labels)
        for h, label in zip(handles, labels, strict=True):
            assert _draws_something(h), f"legend entry {label!r} draws nothing"
            out[label] = h
    return out


def _colour(handle: Any) -> str:
    if isinstance(handle, Line2D):
        return to_hex(handle.get_color())
    if isinstance(handle, PathCollection):
        return to_hex(handle.get_facecolor()[0])
    patch = handle.patches[0] if hasattr(handle, "patches") else handle
    face = patch.get_facecolor()
    return to_hex(face if face[3] > 0 else patch.get_edgecolor(), keep_alpha=False)


def test_player_colours_by_role() -> None:
    assert plots.player_colours(["VT5", "CP", "person A", "VT4"], target=3) == [
        plots.OTHER_COLOURS[0],
        CP_COLOUR,
        PERSON_COLOUR,
        TARGET_COLOUR,
    ]


def test_trial_colours_the_cp_and_the_target(tmp_path: Path, figures: list[Figure]) -> None:
    t = np.arange(300) * 0.03
    x = 0.4 * np.sin(t + np.arange(5)[:, None])
    labels = ["CP", "VT5", "VT6", "VT7", "VT4"]
    graph = np.ones((5, 5)) - np.eye(5)
    plots.plot_trial(
        t, x, labels, tmp_path / "a.png", highlight="CP", target=4, neighbour_mean=x[1], graph=graph
    )
    drawn = _check_legends(figures[-1])
    assert set(drawn) == {*labels, "neighbour mean"}
    assert _colour(drawn["CP"]) == to_hex(CP_COLOUR)
    assert _colour(drawn["VT4"]) == to_hex(TARGET_COLOUR)
    others = {_colour(drawn[k]) for k in ("VT5", "VT6", "VT7")}
    assert len(others) == 3 and not others & {to_hex(CP_COLOUR), to_hex(TARGET_COLOUR)}
    # A simulation's figure has no CP: the highlighted VT4 is the target, in the same colour.
    plots.plot_trial(t, x[1:], labels[1:], tmp_path / "b.png", highlight="VT4")
    assert _colour(_check_legends(figures[-1])["VT4"]) == to_hex(TARGET_COLOUR)


@pytest.mark.parametrize("trials", [1, 3, 40])
def test_training_curve_legend_lists_only_what_is_drawn(
    tmp_path: Path, figures: list[Figure], trials: int
) -> None:
    rng = np.random.default_rng(0)
    vt = [list(rng.uniform(0.1, 0.2, 2)) for _ in range(trials)]
    cp = [list(rng.uniform(0.1, 0.3, 2)) for _ in range(trials)]
    plots.plot_training_curve(vt, cp, tmp_path / "c.png", window=20)
    drawn = _check_legends(figures[-1])
    averages = [k for k in drawn if "moving average" in k]
    assert len(averages) == (0 if trials == 1 else 2)
    assert _colour(drawn["CP vs neighbour"]) == to_hex(CP_COLOUR)
    assert _colour(drawn["VT vs neighbour"]) == to_hex(TARGET_COLOUR)


def test_velocity_colours(tmp_path: Path, figures: list[Figure]) -> None:
    rng = np.random.default_rng(1)
    plots.plot_velocity_distributions(
        rng.normal(size=500),
        rng.normal(size=500),
        tmp_path / "v.png",
        labels=("CP, closed loop", "VT"),
        more={"person (recording)": rng.normal(size=500), "CP, shadow mode": rng.normal(size=500)},
    )
    drawn = _check_legends(figures[-1])
    assert _colour(drawn["CP, closed loop"]) == to_hex(CP_COLOUR)
    assert _colour(drawn["VT"]) == to_hex(TARGET_COLOUR)
    assert _colour(drawn["person (recording)"]) == to_hex(PERSON_COLOUR)
    assert _colour(drawn["CP, shadow mode"]) not in {to_hex(CP_COLOUR), to_hex(TARGET_COLOUR)}


def test_equivalence_rows_have_no_units_on_an_sd_axis(
    tmp_path: Path, figures: list[Figure]
) -> None:
    iv = {"phase_error": (0.05, -0.1, 0.15), "time_lag": (0.3, 0.1, 0.5)}
    plots.plot_equivalence({"shadow": iv, "closed_loop": iv}, 0.2, tmp_path / "e.png")
    fig = figures[-1]
    _check_legends(fig)
    rows = [t.get_text() for t in fig.axes[0].get_yticklabels()]
    assert rows and not any("(rad)" in r or "(s)" in r for r in rows), rows
    assert "relative phase error (shadow)" in rows


def test_distance_matrix_numbers_are_legible(tmp_path: Path, figures: list[Figure]) -> None:
    m = np.abs(np.subtract.outer(np.arange(18.0), np.arange(18.0))) / 18
    plots.plot_distance_matrix(m, [f"p{k}" for k in range(18)], tmp_path / "d.png")
    texts = [t for t in figures[-1].axes[0].texts]
    assert len(texts) == 18 * 18
    assert min(t.get_fontsize() for t in texts) >= 7
