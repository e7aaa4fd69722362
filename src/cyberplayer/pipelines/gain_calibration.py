"""The closed-loop CP's signature weight, chosen per person on calibration blocks.

The closed-loop CP imitates its VT's optimal-control law with the signature weight
``theta_s`` times ``imitation_signature_gain`` (:class:`cyberplayer.learn.config.ImitationOptions`).
The CP quantises that law to nine held accelerations and plays 10 % random actions, so the
law that makes it move like the VT is not quite the VT's own: for VT4 the gain 1.02 centres
it, and for a person's VT the right gain differs (docs/lab/experiments.md, "A CP for a
fast mover", section 5). :func:`calibrate_gain` trains the CP at up to three gains with the same
training seed and keeps the one whose CP is nearest its VT on calibration blocks that the
assessment never plays (seeds ``seed +`` :data:`GAIN_SEED_OFFSET`):

1. the configuration's own gain ``g0``;
2. one step of :data:`GAIN_STEP` in the direction the first CP asks for: a CP that is
   further from its neighbours than the VT (RMS high) and less coordinated (K low) needs a
   lower weight on its own signature, and the reverse (the *imbalance* RMS - K, in VT sd);
3. the secant root of the imbalance through the first two, kept within two steps of them
   and within :data:`GAIN_RANGE`.

The score of a candidate is the largest |bound| of the 90 % confidence intervals of the five
paper metrics (CP - VT in the VT's between-trial sd, :mod:`cyberplayer.evaluation.assessment`); the
lowest score wins, a tie going to the earlier candidate.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cyberplayer.game.presets import VirtualTrainerSpec
    from cyberplayer.learn.config import TrainingConfig

#: Offset of the calibration blocks' first seed from the emulation seed: apart from the
#: validation (seed + 0..59), the selection (+100,000) and the assessment (+1,000,000).
GAIN_SEED_OFFSET = 2_000_000
#: Calibration blocks of 60 trials per candidate (``--quick``: one block of fewer trials).
GAIN_BLOCKS = 5
#: The second candidate's distance from the first, and where the gain may go.
GAIN_STEP = 0.03
GAIN_RANGE = (0.85, 1.15)
#: The metrics of the imbalance that sets the direction: RMS up and K down ask for less
#: signature weight.
IMBALANCE = ("rms", "max_xcov")


@dataclass(frozen=True)
class GainCandidate:
    """One candidate gain and its CP's calibration figures (CP - VT, VT sd units)."""

    gain: float
    diff_sd: dict[str, float]
    bound: dict[str, float]
    gate_pass_fraction: float

    @property
    def score(self) -> float:
        """The largest |bound| of the five 90 % intervals (lower is nearer the VT)."""
        return max(self.bound.values())

    @property
    def imbalance(self) -> float:
        """RMS - K difference: > 0 asks for a lower gain."""
        return self.diff_sd[IMBALANCE[0]] - self.diff_sd[IMBALANCE[1]]

    def to_dict(self) -> dict[str, Any]:
        return {
            "gain": self.gain,
            "score": self.score,
            "imbalance": self.imbalance,
            "gate_pass_fraction": self.gate_pass_fraction,
            "diff_sd": self.diff_sd,
            "max_abs_bound": self.bound,
        }


def next_gain(first: GainCandidate, second: GainCandidate | None = None) -> float:
    """The next gain to try after ``first`` (and ``second``); see the module's steps.

    >>> a = GainCandidate(1.02, {"rms": 0.25, "max_xcov": -0.15}, {"rms": 0.3}, 0.0)
    >>> next_gain(a)
    0.99
    >>> b = GainCandidate(0.99, {"rms": 0.05, "max_xcov": -0.05}, {"rms": 0.1}, 0.6)
    >>> next_gain(a, b)  # the imbalance 0.4 -> 0.1: its root at 0.98
    0.98
    """
    lo, hi = GAIN_RANGE
    g0, u0 = first.gain, first.imbalance
    if second is None:
        step = -GAIN_STEP if u0 > 0 else GAIN_STEP
        return _round(min(hi, max(lo, g0 + step)))
    g1, u1 = second.gain, second.imbalance
    if g1 == g0:
        return g0
    slope = (u1 - u0) / (g1 - g0)
    if slope > 0 and math.isfinite(slope):  # the expected sign (less gain, less RMS): the root
        g = g0 - u0 / slope
    else:  # noise reversed it: one more step beyond the better of the two
        g = g1 + (g1 - g0) if second.score < first.score else g0 - (g1 - g0)
    span = 2 * GAIN_STEP
    g = min(max(g0, g1) + span, max(min(g0, g1) - span, g))
    return _round(min(hi, max(lo, g)))


def _round(g: float) -> float:
    """Gains on a grid of 0.005 (candidate folders are named by them)."""
    return round(round(g / 0.005) * 0.005, 3)


def calibrate_gain(
    config: TrainingConfig,
    out: Path,
    members: Sequence[VirtualTrainerSpec],
    *,
    seed: int,
    blocks: int = GAIN_BLOCKS,
    trials: int = 60,
    candidates: int = 3,
    train: Callable[..., Any],
    progress: bool | None = None,
) -> tuple[float, Path, list[GainCandidate]]:
    """Train the CP at up to ``candidates`` gains and keep the nearest its VT in its mode.

    Every candidate trains into ``out/gain-G/`` (same training ``seed``; ``train`` is
    :func:`cyberplayer.pipelines.workflows.train`) and is assessed in the configuration's mode
    (``config.game.mode``) on ``blocks`` blocks of ``trials`` trials from ``seed +``
    :data:`GAIN_SEED_OFFSET`, its figures kept
    in ``out/gain-G/calibration.json`` so that a resumed run retrains nothing.
    ``out/calibration.json`` lists every candidate and the choice. Returns the chosen gain,
    its folder and the candidates in the order tried.
    """
    from cyberplayer.io.files import write_json

    tried: list[GainCandidate] = []
    gain = config.imitation.signature_gain
    while len(tried) < max(1, candidates):
        tried.append(
            _candidate(
                config,
                gain,
                out,
                members,
                seed=seed,
                blocks=blocks,
                trials=trials,
                train=train,
                progress=progress,
            )
        )
        gain = next_gain(*tried[:2])
        if any(c.gain == gain for c in tried):  # pinned at the range's edge: nothing new
            break
    best = min(tried, key=lambda c: c.score)  # min keeps the first of equal scores
    write_json(
        out / "calibration.json",
        {
            "chosen": best.gain,
            "seed": seed + GAIN_SEED_OFFSET,
            "blocks": blocks,
            "trials": trials,
            "rule": "lowest largest |90% CI bound| of the five metrics",
            "candidates": [c.to_dict() for c in tried],
        },
    )
    return best.gain, _folder(out, best.gain), tried


def _folder(out: Path, gain: float) -> Path:
    return out / f"gain-{gain:.3f}"


def _candidate(
    config: TrainingConfig,
    gain: float,
    out: Path,
    members: Sequence[VirtualTrainerSpec],
    *,
    seed: int,
    blocks: int,
    trials: int,
    train: Callable[..., Any],
    progress: bool | None,
) -> GainCandidate:
    from threadpoolctl import threadpool_limits

    from cyberplayer.evaluation.assessment import AssessConfig, assess
    from cyberplayer.io.files import write_json
    from cyberplayer.learn.model_io import load_policy
    from cyberplayer.pipelines.workflows import say

    where = _folder(out, gain)
    done = where / "calibration.json"
    if done.is_file():
        d = json.loads(done.read_text(encoding="utf-8"))
        return GainCandidate(d["gain"], d["diff_sd"], d["max_abs_bound"], d["gate_pass_fraction"])
    if not (where / "model.pt").is_file():
        say(f"{config.game.mode} CP with signature gain {gain:.3f}")
        train(
            config.replace(imitation_signature_gain=gain),
            where,
            seed=seed,
            resume=(where / "checkpoint.npz").is_file(),
            force=True,
            progress=progress,
        )
    cfg = AssessConfig(
        blocks=blocks, trials=trials, seed=seed + GAIN_SEED_OFFSET, modes=(config.game.mode,)
    )
    with threadpool_limits(1):
        res = assess(load_policy(where / "model.pt"), cfg, members=members).modes[config.game.mode]
    cand = GainCandidate(
        gain,
        {k: float(e.diff_sd) for k, e in res.equivalence.items()},
        {k: float(max(abs(b) for b in e.ci90_sd)) for k, e in res.equivalence.items()},
        float(res.gate_pass_fraction),
    )
    say(
        f"gain {gain:.3f}: largest |CI bound| {cand.score:.2f} sd, imbalance "
        f"{cand.imbalance:+.2f} (calibration blocks)"
    )
    write_json(done, cand.to_dict())
    return cand
