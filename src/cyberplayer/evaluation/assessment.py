"""Assessment: is a cyber player *equivalent* to the VT it emulates?

A single 60-trial validation with five non-significant p-values does not show that a CP
moves like its target: the test may simply lack the power to see the difference. The
assessment runs ``blocks`` validations of the paper's protocol on disjoint seed blocks
(block ``j`` plays trials ``seed + j * trials ... seed + (j + 1) * trials - 1``), in each
requested mode, and reports:

* per block, the paper's gate (:func:`cyberplayer.evaluation.validation.acceptance`: five paired
  Wilcoxon p > 0.05, CP RMS <= 0.075, K >= 0.85, group synchronisation >= 0.75), and the
  fraction of blocks that pass it;
* pooled over every paired trial of every block, for each of the paper's five metrics, the
  mean CP - target difference in units of the target's between-trial sd, its 90% confidence
  interval and an equivalence verdict at ``margin`` sd (two one-sided tests at alpha 0.05,
  :func:`cyberplayer.analysis.stats.equivalence_test`).

With ``observer_blocks`` > 0 the first that many blocks keep every trial's positions (the
CP's and the target's, and their neighbours' means) and each mode reports the observer test
over them (:func:`cyberplayer.evaluation.observer.observer_test`, seeded by ``seed``).

Blocks are independent validations, so the result does not depend on ``workers``.
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing as mp
import os
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cyberplayer.analysis.stats import Equivalence, equivalence_test
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.core.interrupts import worker_signals
from cyberplayer.envs.mirror_game import MODES
from cyberplayer.evaluation.observer import (
    ObservedTrials,
    ObserverConfig,
    ObserverResult,
    from_validation,
    observer_test,
)
from cyberplayer.evaluation.validation import (
    PAPER_METRICS,
    ValidationConfig,
    acceptance,
    validate_modes,
)
from cyberplayer.game.group import Group
from cyberplayer.game.presets import VirtualTrainerSpec
from cyberplayer.policy import Policy

FloatArray = NDArray[np.float64]

#: What each block keeps of a validation: per-trial metrics (CP and target), the summary.
_KEEP = (*PAPER_METRICS, "dyadic_sync", "velocity_emd", "degenerate")


@dataclass(frozen=True)
class AssessConfig:
    """Options of an assessment (:func:`assess`).

    ``blocks`` validations of ``trials`` trials of ``duration_s`` s per mode; block ``j``
    uses the validation seed ``seed + j * trials``. ``margin`` is the equivalence margin in
    target standard deviations. ``observer_blocks``: the first that many blocks feed the
    observer test (0: none; 1: 60 trials per mode at the default ``trials``). The rest is
    as :class:`cyberplayer.evaluation.validation.ValidationConfig`.
    """

    blocks: int = 20
    trials: int = 60
    duration_s: float = 60.0
    seed: int = 0
    modes: tuple[str, ...] = MODES
    margin: float = 0.2
    epsilon: float = 0.1
    random_actions: str = "paper"
    topology: str = "random"
    group: str = "validation"
    adjacency: tuple[tuple[bool, ...], ...] | None = None
    centre: int | None = None
    p: float | None = None
    observer_blocks: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.blocks, bool) or not isinstance(self.blocks, int) or self.blocks < 1:
            raise CyberplayerError(f"blocks must be an integer >= 1, got {self.blocks!r}")
        if not (isinstance(self.margin, int | float) and math.isfinite(self.margin)):
            raise CyberplayerError(f"the margin must be a finite number > 0, got {self.margin!r}")
        if self.margin <= 0:
            raise CyberplayerError(f"the margin must be > 0 (target sd units), got {self.margin}")
        if not self.modes:
            raise CyberplayerError("give at least one mode")
        for mode in self.modes:
            if mode not in MODES:
                raise CyberplayerError(f"unknown mode {mode!r}; choose from {', '.join(MODES)}")
        if len(set(self.modes)) != len(self.modes):
            raise CyberplayerError(f"a mode is given twice: {', '.join(self.modes)}")
        if self.seed < 0:
            raise CyberplayerError(f"the seed must be >= 0, got {self.seed}")
        if not 0 <= self.observer_blocks <= self.blocks:
            raise CyberplayerError(
                f"observer_blocks must be in 0..{self.blocks} (the blocks), "
                f"got {self.observer_blocks}"
            )
        self.block_config(0)  # the validation's own checks (trials, duration, epsilon)

    def to_group(self) -> Group:
        """The group every block validates when no members are given
        (:meth:`ValidationConfig.to_group`)."""
        return self.block_config(0).to_group()

    def block_config(self, j: int) -> ValidationConfig:
        """The validation of block ``j`` (its mode is set per run)."""
        return ValidationConfig(
            n_trials=self.trials,
            duration_s=self.duration_s,
            seed=self.seed + j * self.trials,
            epsilon=self.epsilon,
            random_actions=self.random_actions,
            topology=self.topology,
            group=self.group,
            adjacency=self.adjacency,
            centre=self.centre,
            p=self.p,
        )


@dataclass
class Block:
    """One block of one mode: its seed, the gate's checks, p-values and per-trial metrics;
    ``observed``: the CP's and the target's trials for the observer test, or None."""

    index: int
    seed: int
    checks: dict[str, bool]
    p: dict[str, float | None]
    cp_mean: dict[str, float]
    metrics: dict[str, dict[str, FloatArray]]
    observed: tuple[ObservedTrials, ObservedTrials] | None = None

    @property
    def passed(self) -> bool:
        return all(self.checks.values())


@dataclass
class ModeAssessment:
    """Every block of one mode and the pooled equivalence tests."""

    mode: str
    blocks: list[Block]
    equivalence: dict[str, Equivalence]

    @property
    def gate_pass_fraction(self) -> float:
        return sum(b.passed for b in self.blocks) / len(self.blocks)

    @property
    def all_equivalent(self) -> bool:
        return all(e.equivalent for e in self.equivalence.values())

    def pooled(self, who: str, name: str) -> FloatArray:
        """``who`` ("cp" or "target") values of metric ``name`` over every usable trial."""
        return np.concatenate([_usable(b.metrics)[who][name] for b in self.blocks])

    def by_neighbour_count(self, min_trials: int = 10) -> dict[int, dict[str, Equivalence]]:
        """The paired differences of each paper metric over the usable trials in which the
        target had ``c`` neighbours, per count ``c`` with at least ``min_trials`` of them
        (each in that subset's target sd, as :func:`equivalence_test` scales them): how
        the CP does with few neighbours and with many."""
        counts = self.pooled("target", "n_neighbours")
        out: dict[int, dict[str, Equivalence]] = {}
        for c in sorted({int(x) for x in counts}):
            sel = counts == c
            if sel.sum() < max(min_trials, 2):
                continue
            try:
                out[c] = {
                    name: equivalence_test(
                        self.pooled("cp", name)[sel],
                        self.pooled("target", name)[sel],
                        self.equivalence[name].margin,
                    )
                    for name in PAPER_METRICS
                }
            except CyberplayerError:  # a subset in which the target never varies
                continue
        return out


@dataclass
class AssessResult:
    """What :func:`assess` returns."""

    config: AssessConfig
    target_name: str
    modes: dict[str, ModeAssessment] = field(default_factory=dict)
    observer: dict[str, ObserverResult] = field(default_factory=dict)
    wall_time_s: float = 0.0


def _usable(metrics: dict[str, dict[str, FloatArray]]) -> dict[str, dict[str, FloatArray]]:
    """Per-trial metrics without degenerate or non-finite pairs (paper metrics)."""
    ok = (metrics["cp"]["degenerate"] == 0) & (metrics["target"]["degenerate"] == 0)
    for name in PAPER_METRICS:
        ok &= np.isfinite(metrics["cp"][name]) & np.isfinite(metrics["target"][name])
    return {who: {k: v[ok] for k, v in m.items()} for who, m in metrics.items()}


def _run_block(
    args: tuple[
        Policy | Mapping[str, Policy], AssessConfig, Sequence[VirtualTrainerSpec] | None, int
    ],
) -> tuple[str, dict[str, Block]]:
    """Validate block ``j`` in every mode (one shadow world shared by the modes)."""
    from threadpoolctl import threadpool_limits

    policy, cfg, members, j = args
    vcfg = cfg.block_config(j)
    with threadpool_limits(1):
        results = validate_modes(policy, vcfg, cfg.modes, members=members)
    out = {}
    name = ""
    for mode, res in results.items():
        name = res.names[res.target]
        s = res.summary
        counts = np.array([len(nb) for nb in res.neighbours], dtype=np.float64)
        out[mode] = Block(
            index=j,
            seed=vcfg.seed,
            checks=acceptance(s),
            p={k: s[k]["p"] for k in PAPER_METRICS},
            cp_mean={k: float(np.nanmean(res.metrics["cp"][k])) for k in PAPER_METRICS},
            metrics={
                who: {**{k: res.metrics[who][k] for k in _KEEP}, "n_neighbours": counts}
                for who in ("cp", "target")
            },
            observed=from_validation(res) if j < cfg.observer_blocks else None,
        )
    return name, out


def _run_shared_block(
    shared: tuple[Policy | Mapping[str, Policy], AssessConfig, Sequence[VirtualTrainerSpec] | None],
    j: int,
) -> tuple[str, dict[str, Block]]:
    """:func:`_run_block` as a Ray task (:func:`cyberplayer.core.cluster.map_ordered`)."""
    return _run_block((*shared, j))


def _stop_workers(pool: ProcessPoolExecutor, wait_s: float = 2.0) -> None:
    """Stop ``pool``'s workers now, on the driver's way out (an error, Ctrl-C, SIGTERM):
    ``shutdown`` alone would wait for the blocks they are validating (tens of seconds)."""
    # The executor has no public handle on its processes before Python 3.14
    # (terminate_workers); its ``_processes`` maps their pids to them.
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        with contextlib.suppress(Exception):
            process.terminate()
    deadline = time.monotonic() + wait_s
    for process in processes:
        process.join(max(0.0, deadline - time.monotonic()))
        if process.is_alive():
            process.kill()
            process.join(1.0)


def _context() -> Any:
    """Fork where the platform has it (workers inherit the compiled kernels), else spawn."""
    methods = mp.get_all_start_methods()
    return mp.get_context("fork" if "fork" in methods else "spawn")


def assess(
    policy: Policy | Mapping[str, Policy],
    config: AssessConfig | None = None,
    *,
    members: Sequence[VirtualTrainerSpec] | None = None,
    workers: int = 1,
    on_block: Callable[[int], None] | None = None,
    address: str | None = None,
    observer: ObserverConfig | None = None,
) -> AssessResult:
    """Assess ``policy`` over ``config.blocks`` seed blocks in each of ``config.modes``.

    Parameters
    ----------
    policy : Policy or {mode: Policy}
        One CP for every mode, or a CP per mode.
    config : AssessConfig
    members : sequence of VirtualTrainerSpec, optional
        The group (target last); default: ``config.group``.
    workers : int
        Processes validating blocks at once (the result does not depend on it).
        Ignored with ``address``.
    on_block : callable, optional
        Called with the number of blocks done after each block (progress).
    address : str, optional
        A Ray cluster (``"auto"``, ``"HOST:PORT"``, ``"ray://HOST:PORT"``) that validates
        the blocks as tasks, one CPU each (:mod:`cyberplayer.core.cluster`); same result.
    observer : ObserverConfig, optional
        The observer test of the first ``config.observer_blocks`` blocks (default:
        :class:`~cyberplayer.evaluation.observer.ObserverConfig` seeded by ``config.seed``).
    """
    cfg = config or AssessConfig()
    obs_cfg = observer or ObserverConfig(seed=cfg.seed)
    if cfg.observer_blocks:
        obs_cfg.check_trials(cfg.observer_blocks * cfg.trials)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise CyberplayerError(f"workers must be an integer >= 1, got {workers!r}")
    start = time.perf_counter()
    jobs = [(policy, cfg, members, j) for j in range(cfg.blocks)]
    done: list[tuple[str, dict[str, Block]]] = []
    if address is not None:
        from cyberplayer.core.cluster import map_ordered, ray_session

        with ray_session(address):
            done = map_ordered(
                _run_shared_block, (policy, cfg, members), range(cfg.blocks), on_done=on_block
            )
    elif workers == 1 or cfg.blocks == 1:
        for job in jobs:
            done.append(_run_block(job))
            if on_block:
                on_block(len(done))
    else:
        n = min(workers, cfg.blocks)
        pool = ProcessPoolExecutor(
            n, mp_context=_context(), initializer=worker_signals, initargs=(os.getpid(),)
        )
        try:
            for item in pool.map(_run_block, jobs):
                done.append(item)
                if on_block:
                    on_block(len(done))
        except BaseException:
            _stop_workers(pool)
            raise
        pool.shutdown()
    result = AssessResult(config=cfg, target_name=done[0][0])
    for mode in cfg.modes:
        blocks = [blocks_by_mode[mode] for _, blocks_by_mode in done]
        result.modes[mode] = _pool(mode, blocks, cfg.margin)
        if cfg.observer_blocks:
            result.observer[mode] = _observe(blocks[: cfg.observer_blocks], obs_cfg)
    result.wall_time_s = time.perf_counter() - start
    return result


def _observe(blocks: list[Block], config: ObserverConfig) -> ObserverResult:
    """The observer test over the trials kept by ``blocks``."""
    kept = [b.observed for b in blocks if b.observed is not None]
    cp, target = (
        ObservedTrials(
            np.concatenate([k[who].x for k in kept]),
            np.concatenate([k[who].neighbours for k in kept]),
        )
        for who in (0, 1)
    )
    return observer_test(cp, target, config)


def _pool(mode: str, blocks: list[Block], margin: float) -> ModeAssessment:
    """The equivalence tests over every usable paired trial of ``blocks``."""
    ma = ModeAssessment(mode=mode, blocks=blocks, equivalence={})
    for name in PAPER_METRICS:
        ma.equivalence[name] = equivalence_test(
            ma.pooled("cp", name), ma.pooled("target", name), margin
        )
    return ma
