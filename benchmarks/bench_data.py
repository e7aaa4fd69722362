"""Trajectory files: read time of :func:`read_trajectories` against ``pandas.read_csv``, and
CSV against Parquet (size, write and read time) on a 60-trial x 60 s simulation (482,400
rows: the output of ``cyberplayer simulate --trials 60 --duration 60``).

Times are the median of several reads of a file in the page cache; the ratio
``read_trajectories / pandas.read_csv`` is what does not depend on the machine.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import pandas as pd

from cyberplayer.game import presets
from cyberplayer.game.simulation import simulate
from cyberplayer.io.files import read_trajectories, write_trajectories


def _median_s(readers: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """Median wall time of each reader, the readers taking turns (same machine load)."""
    times: dict[str, list[float]] = {name: [] for name in readers}
    for _ in range(repeats):
        for name, read in readers.items():
            t0 = time.perf_counter()
            read()
            times[name].append(time.perf_counter() - t0)
    return {name: statistics.median(ts) for name, ts in times.items()}


def run(quick: bool = False) -> dict[str, float]:
    trials = 6 if quick else 60
    res = simulate(presets.group("validation"), duration_s=60.0, n_trials=trials, seed=0)
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as d:
        paths = {}
        for fmt in ("csv", "parquet"):
            t0 = time.perf_counter()
            paths[fmt] = write_trajectories(
                Path(d) / "trajectories", res.t, res.x, res.v, res.names, res.sigma_v, fmt=fmt
            )
            out[f"data_write_{fmt}_{trials}x60s_s"] = time.perf_counter() - t0
        repeats = 5 if quick else 15
        for fmt, path in paths.items():
            read_trajectories(path)  # warm: the file in the page cache, the readers imported
            out[f"data_{fmt}_{trials}x60s_mb"] = path.stat().st_size / 1e6
        out.update(
            _median_s(
                {
                    "data_read_trajectories_csv_s": lambda: read_trajectories(paths["csv"]),
                    "data_pandas_read_csv_s": lambda: pd.read_csv(paths["csv"]),
                    "data_read_trajectories_parquet_s": lambda: read_trajectories(paths["parquet"]),
                    "data_pandas_read_parquet_s": lambda: pd.read_parquet(paths["parquet"]),
                },
                repeats,
            )
        )
    out["data_read_trajectories_vs_pandas_read_csv_ratio"] = (
        out["data_read_trajectories_csv_s"] / out["data_pandas_read_csv_s"]
    )
    out["data_parquet_vs_csv_size_ratio"] = (
        out[f"data_parquet_{trials}x60s_mb"] / out[f"data_csv_{trials}x60s_mb"]
    )
    out["data_parquet_vs_csv_read_ratio"] = (
        out["data_read_trajectories_parquet_s"] / out["data_read_trajectories_csv_s"]
    )
    return out
