"""Batch-1 latency of the shipped CP's Q-values: NumPy policy, TorchScript, ONNX Runtime.

The shipped shadow-mode CP (13 -> 100 -> 50 -> 50 -> 9) is exported with ``cyberplayer
export`` (float64 and float32, input scaling inside) and each runtime computes the
Q-values of one observation, NumPy array in, NumPy array out, on one thread (PyTorch
``set_num_threads(1)``, ONNX Runtime one intra- and inter-op thread, one BLAS thread).
Reported: the median over many calls in microseconds, the runtimes interleaved call by
call so that a slower stretch of the machine hits all alike; ``*_speedup_vs_numpy`` is
the NumPy policy's median over the runtime's (above 1: faster than NumPy), measured in
the same run; ``*_max_abs_error`` the largest ``|Q - q_values|`` on 257 random
observations.

    .venv/bin/python -c "from benchmarks.bench_export import run; print(run(quick=True))"
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from threadpoolctl import threadpool_limits

import cyberplayer
from cyberplayer.learn.export import export_model, random_observations


def _runners(folder: Path, policy: Any) -> dict[str, Callable[[np.ndarray], np.ndarray]]:
    """name -> function of a float64 observation batch giving its Q-values."""
    import onnxruntime

    model = cyberplayer.pretrained_policy_path()
    opts = onnxruntime.SessionOptions()
    opts.intra_op_num_threads = opts.inter_op_num_threads = 1
    runners: dict[str, Callable[[np.ndarray], np.ndarray]] = {"numpy": policy.q_values}
    for dtype in ("float64", "float32"):
        ts = export_model(model, folder / f"cp_{dtype}.pt", "torchscript", dtype=dtype).path
        onnx = export_model(model, folder / f"cp_{dtype}.onnx", "onnx", dtype=dtype).path
        module = torch.jit.load(str(ts))
        sess = onnxruntime.InferenceSession(str(onnx), opts, providers=["CPUExecutionProvider"])

        def torchscript(obs: np.ndarray, m: Any = module, dt: str = dtype) -> np.ndarray:
            with torch.inference_mode():
                out: np.ndarray = m(torch.from_numpy(obs.astype(dt, copy=False))).numpy()
            return out

        def ort(obs: np.ndarray, s: Any = sess, dt: str = dtype) -> np.ndarray:
            out: np.ndarray = s.run(None, {"obs": obs.astype(dt, copy=False)})[0]
            return out

        runners[f"torchscript_{dtype}"] = torchscript
        runners[f"onnxruntime_{dtype}"] = ort
    return runners


def run(quick: bool = False) -> dict[str, float]:
    torch.set_num_threads(1)
    reps = 500 if quick else 20_000
    policy = cyberplayer.load_policy(cyberplayer.pretrained_policy_path())
    rng = np.random.default_rng(0)
    out: dict[str, float] = {}
    with threadpool_limits(1), tempfile.TemporaryDirectory() as tmp:
        runners = _runners(Path(tmp), policy)
        check = random_observations(policy, 257, rng)
        ref = policy.q_values(check)
        obs = random_observations(policy, 1, rng)
        for f in runners.values():  # warm-up (first calls allocate and optimise)
            for _ in range(50):
                f(obs)
        times = {name: np.empty(reps) for name in runners}
        for k in range(reps):
            for name, f in runners.items():
                t0 = time.perf_counter()
                f(obs)
                times[name][k] = time.perf_counter() - t0
        median = {name: float(np.median(t) * 1e6) for name, t in times.items()}
        for name, f in runners.items():
            out[f"export_latency_us_{name}"] = median[name]
            if name != "numpy":
                out[f"export_{name}_speedup_vs_numpy"] = median["numpy"] / median[name]
                out[f"export_{name}_max_abs_error"] = float(np.abs(f(check) - ref).max())
    return out
