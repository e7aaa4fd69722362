"""Validation of a cyber player against the VT it emulates (paper section 4.2).

Protocol (paper and docs/original.md): the validation group VT5, VT6, VT7, VT4 plays 60
trials of 60 s, a new random graph per trial; the CP runs in *shadow* mode (it observes
VT4's neighbours, nobody observes it) and still takes a random action with probability
0.1, as the original did. For every trial, the CP and VT4 are each compared with the mean
position of VT4's neighbours: relative phase error, RMS error, time lag and maximum
cross-covariance K, group synchronisation (Eq. 5, the player with the three others), the
dyadic index that the paper's reported numbers are (docs/original.md) and, beyond the paper,
the distance between the velocity distributions of the CP and VT4.

For that last metric the *target* row compares VT4 in trial k with VT4 in trial k + 1
(cyclically): VT4's own trial-to-trial variability, the yardstick the CP's distance to VT4
is tested against.

In ``closed_loop`` mode the CP takes VT4's seat (its neighbours react to it); the VT4 row
then comes from the same trials (same graphs and signatures) played by VT4 itself.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cyberplayer.analysis import metrics as M
from cyberplayer.analysis.stats import equivalence_test, paired_wilcoxon, power_analysis
from cyberplayer.core.constants import DT, RANDOM_ACTIONS, n_steps
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.core.limits import require_memory
from cyberplayer.envs.mirror_game import MODES, VectorMirrorGame
from cyberplayer.evaluation.observer import ObserverResult
from cyberplayer.game.engine import neighbour_mean_series
from cyberplayer.game.graphs import neighbour_mean_matrix
from cyberplayer.game.group import Group
from cyberplayer.game.presets import VirtualTrainerSpec
from cyberplayer.learn.vt_player import VirtualTrainerPlayer
from cyberplayer.policy import Policy
from cyberplayer.policy.actions import ACTIONS
from cyberplayer.policy.actuation import actuation_of

FloatArray = NDArray[np.float64]

#: Metric names of ``summary.json`` (the first five are the paper's).
METRICS: tuple[str, ...] = (
    "phase_error",
    "rms",
    "time_lag",
    "max_xcov",
    "group_sync",
    "dyadic_sync",
    "velocity_emd",
)
PAPER_METRICS = METRICS[:5]

#: Paper section 4.2 (60 trials of 60 s): mean, sd for CP and VT4, and W, p, effect size.
PAPER_RESULTS: dict[str, dict[str, Any]] = {
    "phase_error": {
        "cp": (-5.127e-4, 0.032),
        "target": (-2.506e-4, 0.023),
        "W": 732,
        "p": 0.753,
        "effect_size": -0.049,
    },
    "rms": {
        "cp": (0.062, 0.018),
        "target": (0.054, 0.006),
        "W": 606,
        "p": 0.171,
        "effect_size": -0.213,
    },
    "time_lag": {
        "cp": (-0.021, 0.031),
        "target": (-0.034, 0.051),
        "W": 469.5,
        "p": 0.096,
        "effect_size": -0.264,
    },
    "max_xcov": {
        "cp": (0.881, 0.064),
        "target": (0.887, 0.024),
        "W": 801,
        "p": 0.798,
        "effect_size": -0.040,
    },
    "group_sync": {
        "cp": (0.821, 0.086),
        "target": (0.804, 0.046),
        "W": 593,
        "p": 0.139,
        "effect_size": -0.230,
    },
}

#: Equivalence margin of the CP-target comparison, in units of the target's between-trial
#: standard deviation (see :func:`cyberplayer.analysis.stats.equivalence_test`).
EQUIVALENCE_MARGIN = 0.2

#: The minimum trial length: the 1.5 s cross-covariance window and a few oscillations.
MIN_DURATION_S = 10.0


@dataclass(frozen=True)
class ValidationConfig:
    """Options of a validation run.

    Attributes
    ----------
    n_trials : int
        Trials (paper: 60).
    duration_s : float
        Trial length, s (paper: 60).
    seed : int
        Root seed of graphs and signatures (trial ``k`` uses seed ``seed + k``) and of the
        CP's random actions.
    epsilon : float
        Probability of a random CP action (the original: 0.1; 0 for greedy, as in live
        play).
    random_actions : str
        Magnitudes of the random actions: ``"paper"`` (default; the paper's nine
        accelerations, ``ACTIONS``, whatever the CP's action scale) or ``"own"`` (the CP's
        own set, ``action_scale`` times the paper's). The same draws either way (which
        steps, which of the nine); for a CP of action scale 1 the two are identical. A
        paper-magnitude action outside a scaled CP's set is applied as the acceleration
        itself (the engine takes an acceleration value).
    mode : str
        ``"shadow"`` (paper) or ``"closed_loop"``.
    topology : str
        Graph per trial (paper: ``random``).
    group : str
        VT group preset (paper: ``validation``), unless explicit members are given.
    adjacency, centre, p
        The graph of ``topology="custom"`` (rows of booleans), a star's centre, the edge
        probability of ``erdos_renyi`` (see :mod:`cyberplayer.game.graphs`).
    """

    n_trials: int = 60
    duration_s: float = 60.0
    seed: int = 0
    epsilon: float = 0.1
    random_actions: str = "paper"
    mode: str = "shadow"
    topology: str = "random"
    group: str = "validation"
    adjacency: tuple[tuple[bool, ...], ...] | None = None
    centre: int | None = None
    p: float | None = None

    def __post_init__(self) -> None:
        if self.n_trials < 2:
            raise CyberplayerError(f"validation needs at least 2 trials, got {self.n_trials}")
        if not self.duration_s >= MIN_DURATION_S:
            raise CyberplayerError(
                f"trials of {self.duration_s} s are too short for the lag and phase estimates "
                f"(at least {MIN_DURATION_S:g} s)"
            )
        if not 0.0 <= self.epsilon <= 1.0:
            raise CyberplayerError(f"epsilon must be in [0, 1], got {self.epsilon}")
        if self.random_actions not in RANDOM_ACTIONS:
            raise CyberplayerError(
                f"unknown random actions {self.random_actions!r}; choose one of "
                f"{', '.join(RANDOM_ACTIONS)}"
            )
        if self.mode not in MODES:
            raise CyberplayerError(f"unknown mode {self.mode!r}; choose one of {', '.join(MODES)}")

    def to_group(self) -> Group:
        """``group`` with ``topology``, ``adjacency``, ``centre`` and ``p`` as a
        :class:`~cyberplayer.game.group.Group` (the group validated when no members are
        given)."""
        return Group.parse(
            self.group,
            topology=self.topology,
            adjacency=self.adjacency,
            centre=self.centre,
            p=self.p,
        )


@dataclass
class ValidationResult:
    """Trajectories, per-trial metrics and statistics of a validation run.

    Attributes
    ----------
    t : ndarray (samples,)
    cp_x, cp_v : ndarray (trials, samples)
        The CP's position and velocity.
    vt_x, vt_v : ndarray (trials, players, samples)
        The VTs' (shadow world: VT4 playing); in closed loop also ``cl_vt_x``.
    graphs : ndarray of bool (trials, players, players)
    neighbours : list of tuple of int
        VT4's neighbours per trial.
    metrics : dict
        ``{"cp": {name: (trials,)}, "target": {...}}`` plus ``degenerate`` flags.
    summary : dict
        Per metric: cp and target mean/sd/n, W, p, effect size (``summary.json``).
    observer : ObserverResult or None
        The observer test of these trials, when it was asked for
        (:func:`cyberplayer.evaluation.observer.observer_test`; ``validate --observer``).
    """

    config: ValidationConfig
    names: tuple[str, ...]
    target: int
    t: FloatArray
    cp_x: FloatArray
    cp_v: FloatArray
    vt_x: FloatArray
    vt_v: FloatArray
    graphs: NDArray[np.bool_]
    neighbours: list[tuple[int, ...]]
    neighbour_mean: FloatArray
    cp_neighbour_mean: FloatArray
    metrics: dict[str, dict[str, FloatArray]] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    wall_time_s: float = 0.0
    observer: ObserverResult | None = None


def _play(
    policy: Policy,
    cfg: ValidationConfig,
    members: Sequence[VirtualTrainerSpec] | None,
    mode: str,
    bar: Any = None,
) -> tuple[VectorMirrorGame, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Run all trials at once; returns CP x, v (B, S), VT x, v (B, n, S), neighbour mean.

    ``bar`` (a tqdm bar) advances by one per step."""
    if members is None:
        members = cfg.to_group().vt_specs()
    n_players = len(members)
    samples = n_steps(cfg.duration_s)
    # The shadow world (x, v, slots and references per sample) and the recorded states.
    require_memory(
        8.0 * cfg.n_trials * samples * (6 * n_players + 12),
        f"validating {cfg.n_trials} trials of {samples} samples",
    )
    game = VectorMirrorGame(
        cfg.n_trials,
        max_neighbours=policy.max_neighbours,
        members=members,
        topology=cfg.topology,
        adjacency=None if cfg.adjacency is None else np.array(cfg.adjacency, dtype=bool),
        centre=cfg.centre,
        p=cfg.p,
        duration_s=cfg.duration_s,
        mode=mode,
        # A signature-driven CP carries its own draw of the target's motor signature.
        cp_signature="independent" if policy.signature_inputs else None,
        cp_signature_lead=policy.signature_lead,
        actions=policy.actions,
        actuation=actuation_of(policy),
    )
    obs, _ = game.reset(seed=cfg.seed)
    B, S, n = cfg.n_trials, game.n_samples, len(game.members)
    cp_x = np.zeros((B, S))
    cp_v = np.zeros((B, S))
    vt_x = np.zeros((B, n, S))
    vt_v = np.zeros((B, n, S))
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, 1]))
    act = game.actuation
    own = np.asarray(policy.actions, dtype=np.float64)
    paper = cfg.random_actions == "paper" and cfg.epsilon > 0 and not np.array_equal(own, ACTIONS)
    # A scaled CP's random actions at the paper's magnitudes: commanded accelerations (the
    # same draws as epsilon_greedy's), since they need not be in the CP's own set.
    commands = (
        act.commands(own, B, random_actions=ACTIONS if paper else None)
        if act.plays_commands or paper
        else None
    )
    k = 0
    while game.steps_left > 0:
        if isinstance(policy, VirtualTrainerPlayer):  # moves by accelerations, no epsilon
            obs, _ = game.step_accelerations(policy.accelerations(obs))
        elif commands is not None:
            u = commands(policy.q_values(obs), rng if cfg.epsilon > 0 else None, cfg.epsilon)
            obs, _ = game.step_accelerations(u)
        else:
            a = policy.act(obs, rng=rng if cfg.epsilon > 0 else None, epsilon=cfg.epsilon)
            obs, _ = game.step_unchecked(np.asarray(a, dtype=np.int64))
        k += 1
        x, X = game.positions()
        v, V = game.velocities()
        cp_x[:, k], vt_x[:, :, k] = x, X
        cp_v[:, k], vt_v[:, :, k] = v, V
        if bar is not None:
            bar.update(1)
    W = neighbour_mean_matrix(game.graphs)[:, game.target, :]
    return game, cp_x, cp_v, vt_x, vt_v, neighbour_mean_series(W, vt_x)


def validate(
    policy: Policy,
    config: ValidationConfig | None = None,
    *,
    members: Sequence[VirtualTrainerSpec] | None = None,
    progress: bool | None = False,
) -> ValidationResult:
    """Validate ``policy`` against the target VT with the paper's protocol.

    Parameters
    ----------
    policy : Policy
        A trained CP (``cyberplayer.load_policy``) or the authors' network.
    config : ValidationConfig
    members : sequence of VirtualTrainerSpec, optional
        The group (target last); default: ``config.group``.

    Returns
    -------
    ValidationResult
    """
    cfg = config or ValidationConfig()
    return validate_modes(policy, cfg, (cfg.mode,), members=members, progress=progress)[cfg.mode]


def smallest_group(cp: Policy) -> int:
    """The fewest players ``cp`` is validated among: its slots + 1, or, for a CP trained
    over mixed groups (its metadata's ``trained_groups``), the smallest of them, whose
    absent neighbours it met as ghosts in training."""
    slots = int(getattr(cp, "max_neighbours", 0) or 0)
    metadata = getattr(cp, "metadata", None)
    trained = metadata.get("trained_groups") if isinstance(metadata, Mapping) else None
    if isinstance(trained, list) and trained:
        sizes = [t.get("players") for t in trained if isinstance(t, Mapping)]
        whole = [n for n in sizes if isinstance(n, int) and n >= 2]
        if whole and len(whole) == len(trained):
            return min(min(whole), slots + 1)
    return slots + 1


def validate_modes(
    policy: Policy | Mapping[str, Policy],
    config: ValidationConfig,
    modes: Sequence[str],
    *,
    members: Sequence[VirtualTrainerSpec] | None = None,
    progress: bool | None = False,
) -> dict[str, ValidationResult]:
    """:func:`validate` in each of ``modes`` on the same trials (``config.mode`` ignored).

    ``policy`` is one CP for every mode or ``{mode: CP}``. The shadow world (the VTs
    playing, the target in its seat) does not depend on the CP: it is played once and is
    the target's row in every mode; only a closed-loop CP needs a second play.
    """
    cfg = config
    for mode in modes:
        if mode not in MODES:
            raise CyberplayerError(f"unknown mode {mode!r}; choose one of {', '.join(MODES)}")
    from cyberplayer.core.progress import bar as progress_bar

    policies = per_mode(policy, modes, "CP")
    n_players = len(members) if members is not None else len(cfg.to_group())
    for cp in policies.values():
        slots = int(getattr(cp, "max_neighbours", 0) or 0)
        smallest = smallest_group(cp)
        if slots and n_players < smallest:
            trained = "" if smallest == slots + 1 else " (the smallest group it was trained in)"
            raise CyberplayerError(
                f"a cyber player with {slots} neighbour slots is validated in a group of at "
                f"least {smallest} players{trained} (the target and up to {slots} "
                f"neighbours); this group has {n_players}"
            )
    start = time.perf_counter()
    plays = 1 + ("closed_loop" in modes)
    bar = progress_bar(plays * (n_steps(cfg.duration_s) - 1), "validating", "step", progress)
    with bar:
        shadow_cp = policies.get("shadow", policies[modes[0]])
        game, cp_x, cp_v, vt_x, vt_v, nb_mean = _play(shadow_cp, cfg, members, "shadow", bar)
        t_cl = time.perf_counter()
        cl_play = (
            _play(policies["closed_loop"], cfg, members, "closed_loop", bar)
            if "closed_loop" in modes
            else None
        )
        t_cl = time.perf_counter() - t_cl
    tgt = game.target
    idx, mask = game.target_neighbours
    neighbours = [tuple(int(j) for j in idx[b, mask[b]]) for b in range(cfg.n_trials)]
    others = np.delete(vt_x, tgt, axis=1)
    # VT4's own yardstick for the velocity distributions: VT4 in the next trial (cyclic).
    m_vt = _table(
        M.trial_metrics(
            vt_x[:, tgt], vt_v[:, tgt], nb_mean, others, np.roll(vt_v[:, tgt], -1, axis=0)
        )
    )
    shared = time.perf_counter() - start - t_cl
    out = {}
    for mode in modes:
        t0 = time.perf_counter() - (t_cl if mode == "closed_loop" else 0.0)
        x, v, cp_nb_mean, cp_others = cp_x, cp_v, nb_mean, others
        if mode == "closed_loop":
            # The CP in VT4's seat, with the others reacting to it (its group); VT4's row
            # comes from the shadow world of the same seeds.
            assert cl_play is not None
            _, x, v, cl_x, _, cp_nb_mean = cl_play
            cp_others = np.delete(cl_x, tgt, axis=1)
        m_cp = _table(M.trial_metrics(x, v, cp_nb_mean, cp_others, vt_v[:, tgt]))
        res = ValidationResult(
            config=replace(cfg, mode=mode),
            names=tuple(m.name for m in game.members),
            target=tgt,
            t=np.arange(game.n_samples, dtype=np.float64) * DT,
            cp_x=x,
            cp_v=v,
            vt_x=vt_x,
            vt_v=vt_v,
            graphs=np.asarray(game.graphs).copy(),
            neighbours=neighbours,
            neighbour_mean=nb_mean,
            cp_neighbour_mean=cp_nb_mean,
            metrics={"cp": m_cp, "target": m_vt},
        )
        res.summary = summarize(res.metrics)
        res.wall_time_s = shared + time.perf_counter() - t0
        out[mode] = res
    return out


def per_mode(value: Any, modes: Sequence[str], what: str) -> dict[str, Any]:
    """``{mode: value}`` for each of ``modes``: ``value`` itself if it is a mapping (every
    mode must be in it), else the same value for every mode."""
    out = dict(value) if isinstance(value, Mapping) else dict.fromkeys(modes, value)
    if missing := [m for m in modes if m not in out]:
        raise CyberplayerError(f"no {what} given for mode {missing[0]!r}")
    return out


def _table(m: M.TrialMetrics) -> dict[str, FloatArray]:
    """Per-trial metrics by name (``degenerate`` as 0/1)."""
    return {
        "phase_error": np.asarray(m.relative_phase_error, float),
        "phase_error_plain": np.asarray(m.relative_phase_error_plain, float),
        "rms": np.asarray(m.rms_error, float),
        "time_lag": np.asarray(m.time_lag_s, float),
        "max_xcov": np.asarray(m.max_cross_covariance, float),
        "group_sync": np.asarray(m.group_synchronization, float),
        "dyadic_sync": np.asarray(m.dyadic_synchronization, float),
        "velocity_emd": np.asarray(m.velocity_emd, float),
        "degenerate": np.asarray(m.degenerate, bool).astype(float),
    }


def summarize(table: dict[str, dict[str, FloatArray]]) -> dict[str, Any]:
    """Per metric: CP and target mean/sd/n after outlier removal, W, p and effect size.

    Degenerate trials (either player without a well-defined phase) are left out of every
    test and counted in ``n_degenerate``.
    """
    bad = (table["cp"]["degenerate"] > 0) | (table["target"]["degenerate"] > 0)
    out: dict[str, Any] = {}
    for name in METRICS:
        cp = table["cp"][name][~bad]
        tg = table["target"][name][~bad]
        entry: dict[str, Any] = {"n_degenerate": int(bad.sum())}
        w = None
        if cp.size >= 2 and np.isfinite(cp).all() and np.isfinite(tg).all() and np.any(cp != tg):
            try:
                w = paired_wilcoxon(cp, tg)
            except CyberplayerError as exc:  # too few non-zero differences for the test
                entry["note"] = str(exc)
        if w is not None:
            with contextlib.suppress(CyberplayerError, ValueError, ZeroDivisionError):
                pa = power_analysis(cp, tg, power=0.9)
                # The paper chose its 60 trials by a power analysis at power 0.9.
                entry["power_0.9"] = {
                    "effect_size_dz": pa.effect_size,
                    "n_trials_needed": pa.n_trials,
                    "observed_power": pa.observed_power,
                }
            entry.update(
                cp=asdict(w.cp),
                target=asdict(w.target),
                cp_all=asdict(w.cp_all),
                target_all=asdict(w.target_all),
                W=w.W,
                p=w.p,
                effect_size=w.effect_size,
                r_z=w.r_z,
                z=w.z,
                n_pairs=w.n,
                method=w.method,
            )
        else:

            def plain(x: FloatArray) -> dict[str, Any]:
                return {"mean": float(np.mean(x)) if x.size else None, "sd": None, "n": int(x.size)}

            entry.update(cp=plain(cp), target=plain(tg), W=None, p=None, effect_size=None)
        if name in PAPER_METRICS:
            entry["equivalence"] = _equivalence(cp, tg)
        out[name] = entry
    return out


def _equivalence(cp: FloatArray, target: FloatArray) -> dict[str, Any] | None:
    """:func:`cyberplayer.analysis.stats.equivalence_test` at the default margin, or None."""
    ok = np.isfinite(cp) & np.isfinite(target)
    try:
        return equivalence_test(cp[ok], target[ok], EQUIVALENCE_MARGIN).as_dict()
    except CyberplayerError:  # fewer than 2 pairs, or a constant target
        return None


#: The paper's absolute bars: check name -> (metric, bound, sense), "max" = at most.
BARS: dict[str, tuple[str, float, str]] = {
    "cp_rms<=0.075": ("rms", 0.075, "max"),
    "cp_K>=0.85": ("max_xcov", 0.85, "min"),
    "cp_group_sync>=0.75": ("group_sync", 0.75, "min"),
}


def _mean(summary: dict[str, Any], who: str, name: str) -> float:
    value = summary[name][who]["mean"]
    return float("nan") if value is None else float(value)


def _meets(value: float, bound: float, sense: str) -> bool:
    return value <= bound if sense == "max" else value >= bound


def bars_waived(summary: dict[str, Any]) -> list[str]:
    """The absolute bars of :data:`BARS` that the *target* itself misses in this block.

    The paper's bars (CP RMS <= 0.075, K >= 0.85, group sync >= 0.75) are the level of a
    player of its group of four; VT4 clears them with room to spare. In larger groups the
    target itself is below them (a group of seven: K about 0.79, raw group sync about 0.65,
    docs/method.md, "Finding: group size"), and a CP that emulates the target cannot be
    asked to do better.
    Such a bar is waived: the CP is then judged against the target by the paired tests
    and the equivalence test alone.
    """
    return [
        name
        for name, (metric, bound, sense) in BARS.items()
        if not _meets(_mean(summary, "target", metric), bound, sense)
    ]


def acceptance(summary: dict[str, Any]) -> dict[str, bool]:
    """The validation criteria of this project (issue "validation"), each True/False.

    No significant CP-VT4 difference on the paper's five metrics (p > 0.05), CP RMS <= 0.075,
    CP K >= 0.85, CP group synchronisation >= 0.75. A bar that the target itself misses
    is waived (:func:`bars_waived`: larger groups) and counts as passed.
    """
    m = summary
    checks = {
        f"p>0.05:{k}": bool(m[k]["p"] is not None and m[k]["p"] > 0.05) for k in PAPER_METRICS
    }
    waived = bars_waived(m)
    for name, (metric, bound, sense) in BARS.items():
        checks[name] = name in waived or _meets(_mean(m, "cp", metric), bound, sense)
    return checks


@dataclass(frozen=True)
class SnapshotScore:
    """How well one training snapshot passes the criteria on calibration trials.

    ``n_pass`` of the :func:`acceptance` checks pass; ``min_p`` is the smallest of the five
    paper-metric p-values; ``p`` holds each of them.
    """

    path: str
    n_pass: int
    n_checks: int
    min_p: float
    p: dict[str, float]


def select_snapshot(
    paths: Sequence[str],
    config: ValidationConfig,
    *,
    members: Sequence[VirtualTrainerSpec] | None = None,
    progress: bool = False,
) -> tuple[int, list[SnapshotScore]]:
    """Validate each model on calibration trials; the best one's index and every score.

    Best: the most criteria passed, then the largest smallest p-value (the snapshot least
    distinguishable from the target), then the later snapshot. ``config.seed`` must give
    trials that the final validation does not use (its trials are ``seed .. seed + n - 1``).
    """
    from cyberplayer.learn.model_io import load_policy

    if not paths:
        raise CyberplayerError("no snapshot to select from")
    from cyberplayer.core.progress import bar as progress_bar

    scores = []
    shown = None if progress else False
    for path in progress_bar(len(paths), "selecting", "snapshot", shown, iterable=paths):
        res = validate(load_policy(path), config, members=members)
        checks = acceptance(res.summary)
        p = {k: float(res.summary[k]["p"] or 0.0) for k in PAPER_METRICS}
        n_pass = sum(checks.values())
        scores.append(SnapshotScore(str(path), n_pass, len(checks), min(p.values()), p))
    best = max(range(len(scores)), key=lambda i: (scores[i].n_pass, scores[i].min_p, i))
    return best, scores
