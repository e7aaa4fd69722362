"""The constants of a CP's imitated law, calibrated for its target, group and mode.

A CP trained by imitation (:mod:`cyberplayer.learn.imitation`) moves like the law it
imitates rounded to its nine held accelerations, with the validation's 10 % random
actions. The law that makes it move like its target is not quite the target's own, and
the right constants depend on the target, the group and the mode:

* closed loop: the signature gain ``imitation_signature_gain`` (``theta_s`` times it);
* shadow mode: the extrapolation ``imitation_extrapolation`` of the neighbours' mean (the
  lag), the signature gain (the RMS/K balance) and the signature lead, which is
  ``floor(extrapolation)`` (it hardly matters: docs/lab/experiments.md, "Shadow mode: an
  anticipating law to imitate").

:func:`calibrate` chooses them without training: each candidate is the law the CP would
imitate, played as the CP (:class:`cyberplayer.learn.imitation.ImitatedLaw`, the training
configuration's actions and hold), assessed in the mode on :data:`CALIBRATION_BLOCKS`
blocks of calibration seeds (``seed +`` :data:`CALIBRATION_SEED_OFFSET`, never the
assessment's, :func:`assessment_seed`). The search is a root search of the statistics
each constant sets (CP - target, in target sd):

* gain: the imbalance RMS - K (a CP further from its neighbours and less coordinated than
  its target needs less signature weight), by the secant of
  :func:`cyberplayer.pipelines.gain_calibration.next_gain`'s rule;
* extrapolation and gain together (shadow): the lag and the imbalance, by Newton steps on
  a Jacobian measured once by one step of each constant and updated by Broyden's rule,
  each step kept within two steps of the constants and within their ranges.

Every candidate is kept with its figures (``calibration.csv``); the chosen one has the
lowest largest |90 % CI bound| of the five paper metrics, a tie going to the earlier.

The proxy is not the trained network: a network that imitates the law moves a little
differently from it (in closed loop about 0.02 of gain; in shadow mode up to 0.2 sd of
RMS). So the command then *refines* on the trained CP itself (:func:`refinement`): the
CP trained at the proxy's choice is assessed on :data:`REFINE_BLOCKS_FACTOR` times as many
calibration blocks (the candidates' own first: the statistics of 3 blocks of 60 trials
have a standard error near 0.1 target sd, and every candidate shares it, as they all play
the same blocks); if a statistic is off by more than :data:`TRAINED_TOLERANCE`, one
Newton step from the trained CP's statistics, with the Jacobian of the proxy's
candidates (a least-squares plane through them, measured by one more step of a constant
where they do not span it), gives the constants of a second training, and the trained
CP with the lower largest |90 % CI bound| on those blocks is kept. Both trained CPs are
rows of ``calibration.csv`` (``kind`` ``trained``); the assessment's seeds are never
played.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from cyberplayer.core.errors import CyberplayerError

if TYPE_CHECKING:
    from cyberplayer.game.presets import VirtualTrainerSpec
    from cyberplayer.learn.config import TrainingConfig
    from cyberplayer.policy import Policy

#: First calibration seed's offset from the training seed's range (see
#: :func:`calibration_seed`); the final assessment's is :data:`ASSESSMENT_SEED_OFFSET`.
CALIBRATION_SEED_OFFSET = 50_000_000
ASSESSMENT_SEED_OFFSET = 100_000_000
#: Each training seed's own range of calibration and assessment seeds.
SEED_STRIDE = 1_000_000
#: Calibration blocks of 60 trials per candidate and the most candidates per search.
CALIBRATION_BLOCKS = 3
CALIBRATION_TRIALS = 60
MAX_CANDIDATES = 8
#: The constants searched, their first value (neutral: the target's own law, or a lead
#: of a few samples), their step and their range.
START = {"gain": 1.0, "extrapolation": 3.0}
STEP = {"gain": 0.03, "extrapolation": 1.0}
RANGE = {"gain": (0.7, 1.3), "extrapolation": (0.0, 12.0)}
#: The statistic each constant sets (CP - target in target sd, 0 wanted), with its
#: expected sign: more gain, more imbalance; more extrapolation, more lag (the CP leads).
STATISTIC = {"gain": "imbalance", "extrapolation": "time_lag"}
#: Search tolerance: a candidate whose statistics are all within it ends the search.
TOLERANCE = 0.03
#: A trained CP whose statistics are all within this on the calibration blocks is kept
#: without a second training (the trained CP's figures have the noise of a training
#: seed on top of the blocks').
TRAINED_TOLERANCE = 0.05
#: The refinement's Newton step, at most this many of each constant's steps.
REFINE_STEPS = 3
#: A trained CP plays this many times a candidate's calibration blocks.
REFINE_BLOCKS_FACTOR = 3


def calibration_seed(seed: int) -> int:
    """First seed of the calibration blocks of training seed ``seed``."""
    return CALIBRATION_SEED_OFFSET + seed * SEED_STRIDE


def assessment_seed(seed: int) -> int:
    """First seed of the final assessment's blocks of training seed ``seed``."""
    return ASSESSMENT_SEED_OFFSET + seed * SEED_STRIDE


def check_seed_ranges(seed: int, calibration_trials: int, assessment_trials: int) -> None:
    """Refuse a run whose calibration and assessment trials could meet (one line)."""
    for what, n in (("calibration", calibration_trials), ("assessment", assessment_trials)):
        if n > SEED_STRIDE:
            raise CyberplayerError(
                f"the {what} plays {n} trials, more than the {SEED_STRIDE} seeds of its range"
            )
    if seed >= (ASSESSMENT_SEED_OFFSET - CALIBRATION_SEED_OFFSET) // SEED_STRIDE:
        raise CyberplayerError(f"--seed must be below 50 with --target, got {seed}")


@dataclass(frozen=True)
class Candidate:
    """One candidate set of constants and its figures on the calibration blocks."""

    constants: dict[str, float]
    diff_sd: dict[str, float]
    bound: dict[str, float]
    gate_pass_fraction: float
    failed: str = ""
    #: ``proxy`` (the imitated law, no training) or ``trained`` (a CP trained with the
    #: constants, on the same calibration blocks).
    kind: str = "proxy"

    @property
    def score(self) -> float:
        """The largest |bound| of the five 90 % intervals (lower is nearer the target)."""
        return max(self.bound.values()) if self.bound and not self.failed else math.inf

    def statistic(self, name: str) -> float:
        """``imbalance`` (RMS - K) or a metric's difference, target sd."""
        if name == "imbalance":
            return self.diff_sd["rms"] - self.diff_sd["max_xcov"]
        return self.diff_sd[name]

    def row(self) -> dict[str, Any]:
        """One row of ``calibration.csv``."""
        row: dict[str, Any] = {"kind": self.kind}
        row.update({k: round(v, 4) for k, v in self.constants.items()})
        row["score"] = round(self.score, 4) if math.isfinite(self.score) else ""
        row["gate_pass_fraction"] = round(self.gate_pass_fraction, 4)
        for k, v in self.diff_sd.items():
            row[f"{k}_diff_sd"] = round(v, 4)
        for k, v in self.bound.items():
            row[f"{k}_max_abs_bound"] = round(v, 4)
        row["failed"] = self.failed
        return row


@dataclass
class Calibration:
    """What :func:`calibrate` did: the candidates in the order tried and the choice."""

    mode: str
    searched: tuple[str, ...]
    candidates: list[Candidate] = field(default_factory=list)
    seed: int = 0
    blocks: int = CALIBRATION_BLOCKS
    trials: int = CALIBRATION_TRIALS
    wall_s: float = 0.0

    #: The trained CPs' figures on the calibration blocks (:func:`refinement`), in order.
    trained: list[Candidate] = field(default_factory=list)

    @property
    def best(self) -> Candidate:
        """The proxy's best candidate."""
        return min(self.candidates, key=lambda c: c.score)

    @property
    def chosen(self) -> Candidate:
        """The trained CP kept (the lower score, a tie to the first), or before any
        training the proxy's best."""
        return min(self.trained, key=lambda c: c.score) if self.trained else self.best

    @property
    def all_failed(self) -> bool:
        return all(c.failed for c in self.candidates)

    def overrides(self) -> dict[str, Any]:
        """The chosen constants as training-configuration keys."""
        return law_overrides(self.chosen.constants, self.mode)

    def to_dict(self) -> dict[str, Any]:
        chosen = self.chosen
        return {
            "mode": self.mode,
            "searched": list(self.searched),
            "chosen": chosen.constants,
            "chosen_kind": chosen.kind,
            "chosen_overrides": self.overrides(),
            "chosen_score": chosen.score if math.isfinite(chosen.score) else None,
            "proxy_best": self.best.constants,
            "seed": self.seed,
            "blocks": self.blocks,
            "trials": self.trials,
            "proxy": "the imitated law rounded to the CP's actions, with the validation's "
            "random actions (no training)",
            "rule": "lowest largest |90% CI bound| of the five metrics; then, of the "
            "trained CPs on the same blocks, the lower",
            "trained_tolerance": TRAINED_TOLERANCE,
            "wall_s": round(self.wall_s, 3),
            "candidates": [c.row() for c in self.candidates],
            "trained": [c.row() for c in self.trained],
        }


def law_overrides(constants: dict[str, float], mode: str) -> dict[str, Any]:
    """Training-configuration keys of a candidate's constants (shadow: the leads are
    ``floor(extrapolation)``)."""
    over: dict[str, Any] = {"imitation_signature_gain": float(constants["gain"])}
    if mode == "shadow":
        lr = float(constants["extrapolation"])
        lead = math.floor(lr)
        over.update(
            imitation_extrapolation=lr,
            imitation_lead=lead,
            signature_lead=lead,
            target_lead=lead,
            anticipation="fixed",
        )
    return over


def proxy_policy(config: TrainingConfig) -> Policy:
    """The CP a perfect imitation with ``config`` would be (its target's law with the
    configuration's constants, rounded to its actions)."""
    from cyberplayer.learn.dqn import action_calibration, imitated_expert, training_members
    from cyberplayer.learn.imitation import ImitatedLaw
    from cyberplayer.policy import action_set

    target = training_members(config)[-1]
    scale = config.game.action_scale
    if config.game.action_range == "target":
        scale = action_calibration(config).scale
    return ImitatedLaw(imitated_expert(config, target.params), action_set(scale))


Evaluate = Callable[[dict[str, float]], Candidate]


def proxy_evaluator(
    config: TrainingConfig,
    members: Sequence[VirtualTrainerSpec],
    *,
    seed: int,
    blocks: int = CALIBRATION_BLOCKS,
    trials: int = CALIBRATION_TRIALS,
    duration_s: float = 60.0,
    workers: int = 2,
    group: str = "validation",
) -> Evaluate:
    """Candidates' figures: the proxy of ``config`` with the candidate's constants,
    assessed in ``config.game.mode`` on ``blocks`` blocks from ``calibration_seed(seed)``
    with ``members`` (target last)."""
    mode = config.game.mode
    play = policy_evaluator(
        mode,
        members,
        seed=seed,
        blocks=blocks,
        trials=trials,
        duration_s=duration_s,
        workers=workers,
        group=group,
    )

    def evaluate(constants: dict[str, float]) -> Candidate:
        return play(proxy_policy(config.replace(**law_overrides(constants, mode))), constants)

    return evaluate


#: A player's figures on the calibration blocks: (player, its constants) -> Candidate.
EvaluatePolicy = Callable[["Policy", dict[str, float]], Candidate]


def policy_evaluator(
    mode: str,
    members: Sequence[VirtualTrainerSpec],
    *,
    seed: int,
    blocks: int = CALIBRATION_BLOCKS,
    trials: int = CALIBRATION_TRIALS,
    duration_s: float = 60.0,
    workers: int = 2,
    group: str = "validation",
    kind: str = "proxy",
) -> EvaluatePolicy:
    """Any player assessed in ``mode`` on the calibration blocks of training seed ``seed``
    (``blocks`` from :func:`calibration_seed`) with ``members`` (target last)."""
    from cyberplayer.evaluation.assessment import AssessConfig, assess

    acfg = AssessConfig(
        blocks=blocks,
        trials=trials,
        duration_s=duration_s,
        seed=calibration_seed(seed),
        modes=(mode,),
        group=group,
    )

    def evaluate(policy: Policy, constants: dict[str, float]) -> Candidate:
        res = assess(policy, acfg, members=members, workers=workers).modes[mode]
        return candidate_from(constants, res, kind)

    return evaluate


def candidate_from(constants: dict[str, float], res: Any, kind: str = "proxy") -> Candidate:
    """A :class:`Candidate` from a mode's assessment (``ModeAssessment``)."""
    diff = {k: float(e.diff_sd) for k, e in res.equivalence.items()}
    bound = {k: float(max(abs(b) for b in e.ci90_sd)) for k, e in res.equivalence.items()}
    failed = "" if all(np.isfinite(list(diff.values()))) else "non-finite figures"
    return Candidate(dict(constants), diff, bound, float(res.gate_pass_fraction), failed, kind)


def trained_close_enough(cal: Calibration, trained: Candidate) -> bool:
    """A trained CP whose searched statistics are all within :data:`TRAINED_TOLERANCE`."""
    return not trained.failed and all(
        abs(trained.statistic(STATISTIC[k])) <= TRAINED_TOLERANCE for k in cal.searched
    )


def refinement(cal: Calibration, trained: Candidate, evaluate: Evaluate) -> dict[str, float] | None:
    """The constants of the second training (module docstring), or None when there is
    nothing to change (the trained CP close enough, failed, or the step rounding to the
    same constants). ``evaluate`` (the proxy's) measures the Jacobian where the
    candidates do not span it; what it plays is added to ``cal.candidates``."""
    names = cal.searched
    if trained.failed or trained_close_enough(cal, trained):
        return None
    x0 = np.array([trained.constants[k] for k in names])
    f_t = np.array([trained.statistic(STATISTIC[k]) for k in names])
    J = _jacobian(cal, x0, evaluate)
    if J is None:
        return None
    try:
        dx = -np.linalg.solve(J, f_t)
    except np.linalg.LinAlgError:
        return None
    steps = np.array([STEP[k] for k in names])
    if not np.all(np.isfinite(dx)):
        return None
    dx = np.clip(dx, -REFINE_STEPS * steps, REFINE_STEPS * steps)
    x = {k: _round(k, v) for k, v in zip(names, x0 + dx, strict=True)}
    return None if all(x[k] == trained.constants[k] for k in names) else x


def _jacobian(cal: Calibration, x0: np.ndarray, evaluate: Evaluate) -> np.ndarray | None:
    """d statistics / d constants of the proxy near ``x0``: a least-squares plane through
    the non-failed candidates, after one more candidate a step from ``x0`` along each
    constant the candidates do not vary (added to ``cal.candidates``)."""
    names = cal.searched
    stats = [STATISTIC[k] for k in names]

    def usable() -> list[Candidate]:
        return [c for c in cal.candidates if not c.failed]

    for i, k in enumerate(names):
        if len({round(c.constants[k], 6) for c in usable()}) < 2:
            x = {n: float(v) for n, v in zip(names, x0, strict=True)}
            x[k] = _round(k, x[k] + STEP[k])
            if x[k] == x0[i]:
                x[k] = _round(k, x[k] - STEP[k])
            try:
                cal.candidates.append(evaluate(x))
            except CyberplayerError as exc:
                cal.candidates.append(Candidate(x, {}, {}, 0.0, failed=str(exc)))
    points = usable()
    X = np.array([[c.constants[k] for k in names] for c in points]) - x0
    F = np.array([[c.statistic(s) for s in stats] for c in points])
    A = np.hstack([np.ones((len(points), 1)), X])
    if len(points) < len(names) + 1 or np.linalg.matrix_rank(A) < len(names) + 1:
        return None
    coef, *_ = np.linalg.lstsq(A, F, rcond=None)
    return np.asarray(coef[1:].T)


def _round(name: str, x: float) -> float:
    """Constants on a grid (gain 0.005, extrapolation 0.25) within their range."""
    lo, hi = RANGE[name]
    grid = 0.005 if name == "gain" else 0.25
    return round(min(hi, max(lo, round(x / grid) * grid)), 4)


def calibrate(
    mode: str,
    evaluate: Evaluate,
    *,
    max_candidates: int | None = None,
    say: Callable[[str], None] | None = None,
) -> Calibration:
    """Search the constants of ``mode`` (module docstring) with ``evaluate``.

    Returns every candidate tried; :attr:`Calibration.best` is the choice. A candidate
    whose evaluation raises :class:`CyberplayerError` is kept as failed and the search
    goes on from the others; if every one fails the result says so
    (:attr:`Calibration.all_failed`)."""
    if max_candidates is None:
        max_candidates = MAX_CANDIDATES
    names: tuple[str, ...] = ("gain",) if mode == "closed_loop" else ("extrapolation", "gain")
    cal = Calibration(mode=mode, searched=names)
    seen: dict[tuple[float, ...], Candidate] = {}

    def run(x: dict[str, float]) -> Candidate:
        x = {k: _round(k, v) for k, v in x.items()}
        key = tuple(x[k] for k in names)
        if key in seen:
            return seen[key]
        try:
            c = evaluate(x)
        except CyberplayerError as exc:
            c = Candidate(x, {}, {}, 0.0, failed=str(exc))
        seen[key] = c
        cal.candidates.append(c)
        if say is not None:
            words = ", ".join(f"{k} {v:g}" for k, v in x.items())
            if c.failed:
                say(f"calibration candidate {words}: failed ({c.failed})")
            else:
                stats = ", ".join(f"{STATISTIC[k]} {c.statistic(STATISTIC[k]):+.2f}" for k in names)
                say(f"calibration candidate {words}: largest |CI bound| {c.score:.2f} sd, {stats}")
        return c

    def done(c: Candidate) -> bool:
        return not c.failed and all(abs(c.statistic(STATISTIC[k])) <= TOLERANCE for k in names)

    x0 = dict(START) if mode == "shadow" else {"gain": START["gain"]}
    c0 = run(x0)
    if c0.failed or done(c0):
        return cal
    if len(names) == 1:
        _secant(run, c0, max_candidates, done)
    else:
        _broyden(run, c0, names, max_candidates, done)
    return cal


def _secant(
    run: Callable[[dict[str, float]], Candidate],
    c0: Candidate,
    max_candidates: int,
    done: Callable[[Candidate], bool],
) -> None:
    """The gain's root search: one step against the imbalance's sign, then secants
    through the last two (noise reversing the slope: one step beyond the better one)."""
    name, stat = "gain", "imbalance"
    step = STEP[name]
    a = c0
    b = run({name: a.constants[name] + (-step if a.statistic(stat) > 0 else step)})
    n = 2
    while n < max_candidates and not b.failed and not done(b):
        ga, gb = a.constants[name], b.constants[name]
        ua, ub = a.statistic(stat), b.statistic(stat)
        slope = (ub - ua) / (gb - ga) if gb != ga else math.nan
        if slope > 0 and math.isfinite(slope):
            g = gb - ub / slope
        else:
            g = gb + (gb - ga) if b.score < a.score else ga - (gb - ga)
        g = min(max(ga, gb) + 2 * step, max(min(ga, gb) - 2 * step, g))
        c = run({name: g})
        n += 1
        if c.constants[name] in (ga, gb):  # the grid or the range: nothing new
            break
        a, b = b, c


def _broyden(
    run: Callable[[dict[str, float]], Candidate],
    c0: Candidate,
    names: tuple[str, ...],
    max_candidates: int,
    done: Callable[[Candidate], bool],
) -> None:
    """Newton steps on the statistics of ``names`` (Jacobian from one step of each, then
    Broyden updates)."""
    stats = [STATISTIC[k] for k in names]
    steps = np.array([STEP[k] for k in names])

    def vec(c: Candidate) -> tuple[np.ndarray, np.ndarray]:
        return np.array([c.constants[k] for k in names]), np.array([c.statistic(s) for s in stats])

    x, f = vec(c0)
    J = np.zeros((len(names), len(names)))
    for i in range(len(names)):
        xi = x.copy()
        xi[i] += steps[i] if f[i] < 0 else -steps[i]  # towards the root
        ci = run(dict(zip(names, xi, strict=True)))
        if ci.failed:
            return
        xi, fi = vec(ci)
        J[:, i] = (fi - f) / (xi[i] - x[i]) if xi[i] != x[i] else 0.0
        if done(ci):
            return
    n = 1 + len(names)
    best_x, best_f = x, f
    while n < max_candidates:
        try:
            dx = -np.linalg.solve(J, best_f)
        except np.linalg.LinAlgError:
            return
        if not np.all(np.isfinite(dx)):
            return
        dx = np.clip(dx, -2 * steps, 2 * steps)
        c = run(dict(zip(names, best_x + dx, strict=True)))
        n += 1
        if c.failed or done(c):
            return
        xn, fn = vec(c)
        dxa = xn - best_x
        if not np.any(dxa):
            return
        J = J + np.outer((fn - best_f) - J @ dxa, dxa) / float(dxa @ dxa)
        if np.sum(fn**2) < np.sum(best_f**2):
            best_x, best_f = xn, fn
