"""Figures: valid PNG files of sensible size, and clear errors for bad input."""

from __future__ import annotations

import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cyberplayer.core.constants import DT
from cyberplayer.evaluation.plots import DPI, plot_graph, plot_trial
from cyberplayer.game.graphs import complete, from_adjacency, ring

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def png_size(file: Path) -> tuple[int, int]:
    """Width and height from the IHDR chunk, after checking the signature."""
    data = file.read_bytes()
    assert data[:8] == PNG_MAGIC
    assert data[12:16] == b"IHDR"
    width, height = struct.unpack(">II", data[16:24])
    return width, height


@pytest.fixture
def trial() -> tuple[np.ndarray, np.ndarray, list[str]]:
    t = np.arange(2010) * DT
    phase = np.array([0.0, 0.4, 0.9, 1.3])[:, None]
    x = np.clip(0.45 * np.sin(2 * np.pi * 0.25 * t + phase), -0.5, 0.5)
    return t, x, ["CP", "VT5", "VT6", "VT7"]


def test_plot_trial_writes_a_png(tmp_path: Path, trial) -> None:
    t, x, labels = trial
    out = plot_trial(t, x, labels, tmp_path / "trial.png", title="validation trial 1")
    assert out == tmp_path / "trial.png"
    width, height = png_size(out)
    assert (width, height) == pytest.approx((9.0 * DPI, 3.6 * DPI), abs=2)
    assert 10_000 < out.stat().st_size < 2_000_000


def test_plot_trial_with_highlight_mean_and_graph(tmp_path: Path, trial) -> None:
    t, x, labels = trial
    A = from_adjacency([[0, 1, 1, 0], [1, 0, 0, 1], [1, 0, 0, 0], [0, 1, 0, 0]])
    out = plot_trial(
        t,
        x,
        labels,
        str(tmp_path / "sub" / "dir" / "trial.png"),
        highlight="CP",
        neighbour_mean=x[[1, 2]].mean(axis=0),
        graph=A,
    )
    width, height = png_size(out)
    assert width > 9.0 * DPI and height == pytest.approx(3.6 * DPI, abs=2)
    plain = plot_trial(t, x, labels, tmp_path / "plain.png")
    assert out.read_bytes() != plain.read_bytes()


def test_plot_trial_highlight_by_index(tmp_path: Path, trial) -> None:
    t, x, labels = trial
    png_size(plot_trial(t, x, labels, tmp_path / "a.png", highlight=3))


def test_plot_trial_single_sample_and_single_agent(tmp_path: Path) -> None:
    png_size(plot_trial([0.0], [[0.1]], ["VT4"], tmp_path / "one.png"))


def test_plot_trial_large_group(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    t = np.arange(300) * DT
    x = np.clip(np.cumsum(rng.normal(0, 0.02, size=(100, 300)), axis=1), -0.5, 0.5)
    labels = [f"P{k}" for k in range(100)]
    out = plot_trial(t, x, labels, tmp_path / "big.png", highlight=5, neighbour_mean=x.mean(0))
    assert png_size(out) == pytest.approx((9.0 * DPI, 3.6 * DPI), abs=2)
    png_size(plot_trial(t, x, labels, tmp_path / "nolegend.png"))


def test_plot_trial_is_reproducible(tmp_path: Path, trial) -> None:
    t, x, labels = trial
    a = plot_trial(t, x, labels, tmp_path / "a.png").read_bytes()
    b = plot_trial(t, x, labels, tmp_path / "b.png").read_bytes()
    assert a == b


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"t": np.zeros((2, 10))}, r"t must have shape \(samples,\)"),
        ({"t": np.zeros(0), "positions": np.zeros((4, 0))}, r"t must have shape"),
        ({"positions": np.zeros(10)}, r"positions must have shape \(agents, samples\)"),
        ({"positions": np.zeros((4, 10, 1))}, r"positions must have shape"),
        ({"positions": np.zeros((10, 4))}, r"positions has 4 samples per agent but t has 10"),
        ({"positions": np.zeros((0, 10))}, "no agents"),
        ({"labels": ["a", "b"]}, "got 2 labels for 4 agents"),
        ({"labels": "abcd"}, "sequence of 4 strings"),
        ({"neighbour_mean": np.zeros(9)}, r"neighbour_mean must have shape \(samples,\)"),
        ({"neighbour_mean": np.zeros((1, 10))}, "neighbour_mean must have shape"),
        ({"highlight": 4}, r"highlight must be an agent in 0\.\.3, got 4"),
        ({"highlight": "VT9"}, "'VT9' is not one of the labels"),
        ({"highlight": 1.0}, "highlight must be an agent index or label"),
        ({"graph": np.zeros((3, 4))}, r"adjacency matrix must have shape \(n, n\)"),
        ({"graph": complete(3)}, "graph has 3 nodes but there are 4 agents"),
        ({"positions": np.full((4, 10), np.nan)}, "must be finite"),
    ],
)
def test_plot_trial_rejects(tmp_path: Path, change: dict, message: str) -> None:
    kwargs = {
        "t": np.arange(10) * DT,
        "positions": np.zeros((4, 10)),
        "labels": ["CP", "VT5", "VT6", "VT7"],
        "path": tmp_path / "bad.png",
    }
    kwargs.update(change)
    with pytest.raises(ValueError, match=message):
        plot_trial(**kwargs)
    assert not (tmp_path / "bad.png").exists()


def test_plot_graph(tmp_path: Path) -> None:
    out = plot_graph(ring(4), ["VT5", "VT6", "VT7", "VT4"], tmp_path / "g.png", highlight="VT4")
    width, height = png_size(out)
    assert width == height == pytest.approx(3.6 * DPI, abs=2)
    assert out.stat().st_size > 5_000
    big = plot_graph(complete(100), [str(k) for k in range(100)], tmp_path / "big.png", title="K")
    png_size(big)


@pytest.mark.parametrize(
    ("A", "labels", "message"),
    [
        (np.zeros(4), ["a"] * 4, "must have shape"),
        (np.zeros((2, 3)), ["a"] * 2, "must have shape"),
        (np.zeros((0, 0)), [], "no nodes"),
        (ring(4), ["a", "b", "c"], "got 3 labels for 4 nodes"),
    ],
)
def test_plot_graph_rejects(tmp_path: Path, A: np.ndarray, labels: list[str], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        plot_graph(A, labels, tmp_path / "bad.png")


def test_importing_plots_leaves_pyplot_alone() -> None:
    code = "import sys, cyberplayer.evaluation.plots; print('matplotlib.pyplot' in sys.modules)"
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    )
    assert result.stdout.strip() == "False"
