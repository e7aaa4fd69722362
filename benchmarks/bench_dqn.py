"""DQN training throughput and CP decision latency.

Throughput: environment steps per second *including* one batch-32 gradient update per
step, with the paper's network (4N=12 -> 100 -> 50 -> 50 -> 9, tanh) and hyper-parameters
(buffer 200,000, batch 32, target refresh 150, discount 0.95), on the same environment
(``cyberplayer/MirrorGame-v0``, shadow mode, 15 s trials, training group), one torch/BLAS
thread. Three implementations, measured in the same run:

- Stable-Baselines3's DQN (``stable-baselines3`` is in the ``dev`` extra, not a dependency);
- a plain PyTorch loop (this package's ``torch`` backend: QNetwork + torch.optim + autograd);
- this package's NumPy kernel (the update as ~70 NumPy operations, ``kernel="numpy"``);
- this package's default, the fused kernel (one compiled call per update, ``cyberplayer
  train``), also timed on the update alone against the NumPy kernel on the same batches.

Whole training: ``cyberplayer train --seed 0`` (the default preset: 1000 trials, 509,000
steps, lead calibration, checkpoints, model and curve written) in a fresh process, wall time
from start to exit (the issue's target: a CP in <= 60 s); skipped by ``--quick``.

Imitation: the median time of one imitation update (the closed-loop preset's network and
batch, regression of the nine outputs) without and with the ``imitation_smoothness``
term, which adds the forward pass at each transition's next state.

Latency: one greedy decision (``policy.act`` on a batch of one) for N = 1..256 neighbour
slots, to check the paper's O(N) claim.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from cyberplayer.learn import DQNTrainer, preset
from cyberplayer.learn.qnet import init_params, layer_sizes
from cyberplayer.policy import MLPPolicy


def _ours(backend: str, trials: int, kernel: str = "fused") -> float:
    cfg = preset("paper", learning_starts=32)
    tr = DQNTrainer(cfg, seed=0, backend=backend)
    if backend == "numpy":
        tr.learner.kernel = kernel
    tr.run_trial()  # warm-up (JIT, caches)
    t0 = time.perf_counter()
    steps0 = tr.total_steps
    for _ in range(trials):
        tr.run_trial()
    return (tr.total_steps - steps0) / (time.perf_counter() - t0)


def paper_sb3_dqn(env: Any) -> Any:
    """SB3's DQN with the paper's network and hyper-parameters (the baseline of the
    DQN benchmarks), on ``env`` (an env or a ``VecEnv``)."""
    from stable_baselines3 import DQN

    return DQN(
        "MlpPolicy",
        env,
        learning_rate=0.1 * (1 - 0.95),
        buffer_size=200_000,
        learning_starts=32,
        batch_size=32,
        gamma=0.95,
        train_freq=1,
        gradient_steps=1,
        target_update_interval=150,
        exploration_fraction=0.5,
        policy_kwargs={
            "net_arch": [100, 50, 50],
            "activation_fn": torch.nn.Tanh,
            "optimizer_class": torch.optim.SGD,
            "optimizer_kwargs": {"momentum": 0.95},
        },
        seed=0,
        device="cpu",
        verbose=0,
    )


def _sb3(steps: int) -> float | None:
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        return None
    import gymnasium as gym

    import cyberplayer  # noqa: F401  (registers the env)

    env = gym.make("cyberplayer/MirrorGame-v0", max_neighbours=3, mode="shadow")
    model = paper_sb3_dqn(env)
    model.learn(total_timesteps=600)  # warm-up
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - t0)


def _update_us(kernel: str, reps: int) -> float:
    """Median time of one batch-32 update (paper network and optimiser) on fixed batches."""
    from cyberplayer.learn.numpy_learner import FastQLearner

    cfg = preset("paper")
    sizes = layer_sizes(12, 9, cfg.learner.hidden)
    learner = FastQLearner(
        sizes,
        init_params(sizes, np.random.default_rng(0)),
        kernel=kernel,
        gamma=cfg.dqn.gamma,
        lr=cfg.learner.torch_lr,
        optimizer=cfg.learner.optimizer,
        momentum=cfg.learner.momentum,
        loss=cfg.dqn.loss,
    )
    rng = np.random.default_rng(1)
    obs = rng.normal(size=(16, 32, 12)).astype(np.float32)
    nxt = rng.normal(size=(16, 32, 12)).astype(np.float32)
    rew = rng.normal(size=(16, 32)).astype(np.float32)
    batches = [
        (obs[k], rng.integers(0, 9, 32), rew[k], nxt[k], np.ones(32, np.float32)) for k in range(16)
    ]
    learner.update(*batches[0])
    times = np.empty(reps)
    for k in range(reps):
        t0 = time.perf_counter()
        learner.update(*batches[k % 16])
        times[k] = time.perf_counter() - t0
    return float(np.median(times) * 1e6)


def _imitation_update_us(smoothness: float, reps: int) -> float:
    """Median time of one imitation update of the closed-loop preset's network and batch
    size, without (``smoothness`` 0) or with the smoothness term, on fixed batches."""
    from cyberplayer.policy import ACTIONS
    from cyberplayer.policy.actuation import regression_row

    cfg = preset("closed_loop")
    tr = DQNTrainer(cfg, seed=0)
    rng = np.random.default_rng(1)
    B, n_in = cfg.learner.batch_size, tr.n_inputs
    obs = rng.normal(0, 0.3, (16, B, n_in)).astype(np.float32)
    nxt = obs + rng.normal(0, 0.01, obs.shape).astype(np.float32)
    y = -rng.random((16, B, len(ACTIONS))).astype(np.float32)
    row = np.asarray(regression_row(ACTIONS)[:-1])
    tr.learner.regression_update(obs[0], y[0], nxt[0], smoothness, row)
    times = np.empty(reps)
    for k in range(reps):
        t0 = time.perf_counter()
        tr.learner.regression_update(obs[k % 16], y[k % 16], nxt[k % 16], smoothness, row)
        times[k] = time.perf_counter() - t0
    return float(np.median(times) * 1e6)


def _latency(n: int, reps: int) -> float:
    sizes = layer_sizes(4 * n, 9)
    arrays = init_params(sizes, np.random.default_rng(0))
    pol = MLPPolicy(
        weights=[a.astype(float) for a in arrays[0::2]],
        biases=[a.astype(float) for a in arrays[1::2]],
        max_neighbours=n,
    )
    obs = np.random.default_rng(1).normal(size=(1, 4 * n))
    pol.act(obs)
    times = np.empty(reps)
    for k in range(reps):
        t0 = time.perf_counter()
        pol.act(obs)
        times[k] = time.perf_counter() - t0
    return float(np.median(times) * 1e6)


def _whole_training_s() -> tuple[float, float]:
    """Wall time of ``cyberplayer train --seed 0`` in a fresh process, and its env steps/s
    over the trials alone (the last row of its ``training.csv``)."""
    import csv

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "cp"
        cmd = [
            sys.executable,
            "-m",
            "cyberplayer",
            "train",
            "--seed",
            "0",
            "--out",
            str(out),
            "--no-progress",
        ]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        wall = time.perf_counter() - t0
        with (out / "training.csv").open() as fh:
            last = list(csv.DictReader(fh))[-1]
    return wall, int(last["total_steps"]) / float(last["wall_s"])


def run(quick: bool = False) -> dict[str, float]:
    torch.set_num_threads(1)
    out: dict[str, float] = {}
    with threadpool_limits(1):
        sb3 = _sb3(1000 if quick else 5000)
        plain = _ours("torch", 1 if quick else 4)
        fast = _ours("numpy", 2 if quick else 10)
        unfused = _ours("numpy", 2 if quick else 10, kernel="numpy")
        update = {k: _update_us(k, 300 if quick else 3000) for k in ("fused", "numpy")}
        lat = {n: _latency(n, 300 if quick else 3000) for n in (1, 2, 4, 8, 16, 32, 64, 128, 256)}
        imitation = {w: _imitation_update_us(w, 300 if quick else 3000) for w in (0.0, 0.1)}
    out["dqn_numpy_env_steps_per_s"] = fast
    out["dqn_numpy_kernel_env_steps_per_s"] = unfused
    out["dqn_fused_vs_numpy_kernel"] = fast / unfused
    out["dqn_update_us_fused"] = update["fused"]
    out["dqn_update_us_numpy_kernel"] = update["numpy"]
    out["dqn_update_fused_vs_numpy_kernel_speedup"] = update["numpy"] / update["fused"]
    out["imitation_update_us"] = imitation[0.0]
    out["imitation_update_us_smoothness"] = imitation[0.1]
    out["imitation_smoothness_update_cost_ratio"] = imitation[0.1] / imitation[0.0]
    out["dqn_plain_torch_env_steps_per_s"] = plain
    out["dqn_numpy_vs_plain_torch"] = fast / plain
    if sb3 is not None:
        out["dqn_sb3_env_steps_per_s"] = sb3
        out["dqn_numpy_vs_sb3"] = fast / sb3
    if not quick:
        wall, steps_per_s = _whole_training_s()
        out["dqn_default_train_wall_s"] = wall
        out["dqn_default_train_env_steps_per_s"] = steps_per_s
    for n, us in lat.items():
        out[f"cp_decision_latency_us_N{n}"] = us
    out["cp_latency_ratio_N256_vs_N1"] = lat[256] / lat[1]
    return out
