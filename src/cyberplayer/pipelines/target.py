"""``cyberplayer train --target``: a CP for any target in any group, calibrated and proved.

:func:`train_target` runs, per mode (``closed_loop``, ``shadow`` or both):

1. **calibration** (:mod:`cyberplayer.pipelines.calibration`): the constants of the law
   the CP imitates (closed loop: the signature gain; shadow: the extrapolation, the leads
   and the gain) chosen without training on calibration seeds
   (:func:`~cyberplayer.pipelines.calibration.calibration_seed`), every candidate written
   to ``calibration.csv``; the action scale is set from the target
   (``action_range = "target"``);
2. **training** of the CP by imitation with those constants, in the target's seat of
   ``group`` with ``len(group) - 1`` neighbour slots (the preset of the mode for
   everything else; no value tuned for one target is used);
3. **assessment** on fresh seeds (:func:`~cyberplayer.pipelines.calibration.assessment_seed`,
   never the calibration's) in the mode, beside the target's own law played as the CP
   (:class:`cyberplayer.learn.vt_player.VirtualTrainerPlayer`: the gate's baseline), and
   ``report.md``, whose first sentence is the verdict: equivalent or not (two one-sided
   tests at +-0.2 target sd on all five paper metrics).

The model's metadata records ``target``, ``group``, ``mode`` and ``calibration``, so that
``validate`` and ``assess --model`` play it in its own group and mode unless told
otherwise. The whole ``--out`` is written atomically: a run that fails leaves nothing.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.pipelines.calibration import (
    CALIBRATION_BLOCKS,
    CALIBRATION_TRIALS,
    REFINE_BLOCKS_FACTOR,
    STATISTIC,
    Calibration,
    assessment_seed,
    calibrate,
    calibration_seed,
    check_seed_ranges,
    law_overrides,
    policy_evaluator,
    proxy_evaluator,
    refinement,
)
from cyberplayer.pipelines.workflows import run_assess, say, train

if TYPE_CHECKING:
    from cyberplayer.evaluation.assessment import AssessConfig, ModeAssessment
    from cyberplayer.game.presets import VirtualTrainerSpec
    from cyberplayer.learn.config import TrainingConfig
    from cyberplayer.policy import MLPPolicy

#: ``--mode`` choices of ``train --target``.
TARGET_MODES = ("closed_loop", "shadow", "both")
#: Final assessment blocks (``--blocks``) of 60 trials of 60 s, and the margin.
TARGET_BLOCKS = 10
MARGIN = 0.2
#: The paper's groups of four (section 4.1) by the VT they hold: the default group of a
#: target VTk (the target moved to the last seat; VT4: the validation group).
PAPER_GROUP_OF = {1: "training", 2: "training", 3: "training", 4: "validation"}
PAPER_GROUP_OF.update({5: "validation", 6: "validation", 7: "validation"})
#: A signature, recording or fitted-VT target plays VT4's seat (a signature: with VT4's
#: parameters; a fitted VT: with its own).
FILE_TARGET_VT = 4
#: ``--group-sizes``: the sizes one CP can be trained over and assessed in, each the
#: paper's group of that size holding the target (:func:`size_members`).
GROUP_SIZES = (4, 7, 16)
#: Training trials per group size of a mixed-size CP (the preset's 300 for one group).
TRIALS_PER_SIZE = 300


@dataclass(frozen=True)
class Target:
    """Whom the CP emulates: a paper VT, VT4's law with a signature from a file, or a
    fitted VT (``fit-vt``'s ``vt.json``: its parameters and its signature) in VT4's seat."""

    text: str
    vt: int
    signature: str = ""
    fitted: str = ""  # the vt.json of a fitted VT (``signature`` is then its signature)
    fitted_name: str = ""

    @property
    def name(self) -> str:
        if self.fitted:
            return self.fitted_name
        return f"VT{self.vt}" if not self.signature else Path(self.signature).name

    @property
    def inputs(self) -> list[str]:
        """The files the target is read from (never overwritten by ``--out``)."""
        return [f for f in (self.signature, self.fitted) if f]


def parse_target(text: str) -> Target:
    """``VTk`` (k in 1..7), a fitted VT (``fit-vt``'s ``vt.json`` or its folder, every
    value checked), or a signature file (``.npz``, a recording; ``FILE@K``: the
    recording K of a struct ``.mat``): a one-line error for anything else."""
    from cyberplayer.game.fitted_vt import is_vt_file, read_vt
    from cyberplayer.game.presets import parse_vt

    t = text.strip()
    if t.upper().startswith("VT") and "." not in t and not Path(t).is_dir():
        return Target(text, parse_vt(t))
    if is_vt_file(t):
        vt_path, _, sig, name = read_vt(t)
        return Target(text, FILE_TARGET_VT, str(sig), str(vt_path), name)
    path = t.rsplit("@", 1)[0] if "@" in t else t
    if not Path(path).is_file():
        raise CyberplayerError(
            f"unknown target {text!r}: give VT1..VT7, a fit-vt vt.json, or a signature or "
            "recording file"
        )
    return Target(text, FILE_TARGET_VT, t)


def target_members(target: Target, group: str | None) -> str:
    """The members list of the target's group, the target last (its seat is the CP's).

    ``group`` None: the paper's group of four holding the target (:data:`PAPER_GROUP_OF`).
    A group given must hold the target (VT4's seat for a file target)."""
    from cyberplayer.game.group import Group

    text = group if group else PAPER_GROUP_OF[target.vt]
    members = list(Group.parse(text).members)
    if target.vt not in members:
        seat = f"{target.name} (in VT{target.vt}'s seat)" if target.signature else target.name
        raise CyberplayerError(
            f"the target {seat} is not in the group {','.join(map(str, members))}"
        )
    # The target's seat: its last copy in the list moves to the end.
    i = len(members) - 1 - members[::-1].index(target.vt)
    members.append(members.pop(i))
    return ",".join(map(str, members))


def parse_group_sizes(text: str) -> tuple[int, ...]:
    """``--group-sizes 4,7,16``: sizes of :data:`GROUP_SIZES`, at least two, no repeat
    (one line for anything else)."""
    sizes: list[int] = []
    for word in text.split(","):
        w = word.strip()
        if not w.isdigit() or int(w) not in GROUP_SIZES:
            raise CyberplayerError(
                f"unknown group size {w!r} in --group-sizes {text!r}; choose from "
                f"{', '.join(map(str, GROUP_SIZES))}"
            )
        if int(w) in sizes:
            raise CyberplayerError(f"--group-sizes {text!r} names {w} twice")
        sizes.append(int(w))
    if len(sizes) < 2:
        raise CyberplayerError(
            f"--group-sizes {text!r}: give two sizes or more (one size is --group)"
        )
    return tuple(sizes)


def size_members(target: Target, size: int) -> str:
    """The paper's group of ``size`` players holding the target, the target last: 4, its
    group of four (:data:`PAPER_GROUP_OF`); 7, the seven VTs; 16, the six others twice
    (the first three) or three times (the last three), as in docs/lab/group-size.md
    (VT4: ``1*2,2*2,3*2,5*3,6*3,7*3,4``)."""
    if size == 4:
        return target_members(target, None)
    if size == 7:
        return target_members(target, "all")
    if size == 16:
        others = [k for k in range(1, 8) if k != target.vt]
        runs = [f"{k}*2" for k in others[:3]] + [f"{k}*3" for k in others[3:]]
        return target_members(target, ",".join([*runs, str(target.vt)]))
    raise CyberplayerError(
        f"unknown group size {size}; choose from {', '.join(map(str, GROUP_SIZES))}"
    )


def target_config(
    mode: str, target: Target, members: str, overrides: dict[str, Any] | None = None
) -> TrainingConfig:
    """The training configuration of ``mode`` for ``target`` in ``members`` before the
    calibration: the mode's preset with the target's own law (gain 1, no extrapolation),
    the action scale from the target and one slot per neighbour."""
    from cyberplayer.game.group import Group
    from cyberplayer.learn.dqn import preset

    n = len(Group.parse(members).members)
    base: dict[str, Any] = {
        "group": members,
        "target_signature": target.signature,
        **({"target_vt": target.fitted} if target.fitted else {}),
        "max_neighbours": n - 1,
        "action_range": "target",
        "imitation_signature_gain": 1.0,
    }
    if mode == "shadow":
        base.update(
            imitation_lead=0,
            imitation_extrapolation=0.0,
            signature_lead=0,
            target_lead=0,
            anticipation="fixed",
        )
    over = dict(overrides or {})
    for key in over:
        if key.startswith("imitation_") or key in (
            "signature_lead",
            "target_lead",
            "group",
            "groups",
        ):
            raise CyberplayerError(
                f"--set {key} is calibrated (or set by --target/--group) on the --target path"
            )
    return preset(mode, **base, **over)


class CalibrationFailed(CyberplayerError):
    """Every calibration candidate failed (what was tried is kept)."""

    def __init__(self, calibration: Calibration, mode: str):
        self.calibration = calibration
        self.mode = mode
        first = calibration.candidates[0].failed if calibration.candidates else "none tried"
        super().__init__(f"every {mode} calibration candidate failed ({first})")


def write_calibration(out: Path, cal: Calibration) -> None:
    """``calibration.csv`` (every candidate and its figures) and ``calibration.json``."""
    from cyberplayer.io.files import atomic_write_text, csv_text, write_json

    rows = [c.row() for c in [*cal.candidates, *cal.trained]]
    columns = list(dict.fromkeys(k for r in rows for k in r))
    table = [{c: r.get(c, "") for c in columns} for r in rows]
    atomic_write_text(out / "calibration.csv", csv_text(table, columns))
    write_json(out / "calibration.json", cal.to_dict())


@dataclass
class ModeRun:
    """One mode's calibration, training and assessment, and the time of each stage."""

    mode: str
    out: Path
    calibration: Calibration
    cp: ModeAssessment
    law: ModeAssessment
    times: dict[str, float] = field(default_factory=dict)
    #: The group it was assessed in (target last).
    members: str = ""

    @property
    def equivalent(self) -> bool:
        return self.cp.all_equivalent

    @property
    def largest_bound(self) -> float:
        return max(max(abs(b) for b in e.ci90_sd) for e in self.cp.equivalence.values())


@dataclass
class TargetRun:
    """What :func:`train_target` did, per mode."""

    out: Path
    target: Target
    members: str
    runs: dict[str, ModeRun]
    wall_s: float


def train_target(
    target_text: str,
    out: str | Path,
    *,
    group: str | None = None,
    mode: str = "closed_loop",
    seed: int = 0,
    blocks: int = TARGET_BLOCKS,
    calibration_blocks: int = CALIBRATION_BLOCKS,
    overrides: dict[str, Any] | None = None,
    workers: int = 2,
    force: bool = False,
    progress: bool | None = None,
    argv: Sequence[str] | None = None,
    trials: int = CALIBRATION_TRIALS,
    duration_s: float = 60.0,
    group_sizes: Sequence[int] | None = None,
) -> TargetRun:
    """Calibrate, train and assess a CP for ``target_text`` (module docstring).

    ``group_sizes`` (``--group-sizes 4,7,16``, closed loop only): one CP with a slot for
    every neighbour of the largest group, trained over the paper's groups of those sizes
    (:func:`size_members`; the ``groups`` training key), the gain calibrated per size and
    the CP assessed in every size (:func:`_mixed_sizes`).

    ``mode="both"`` writes ``out/closed_loop/`` and ``out/shadow/``, each a complete
    training folder; one mode writes ``out/`` itself. Every problem with the input (an
    unknown target, a target not in the group, a bad signature file, ``blocks`` < 1) is
    one :class:`CyberplayerError` line before any work. ``trials`` and ``duration_s``: of
    every calibration and assessment block (60 trials of 60 s; less only for tests)."""
    from cyberplayer.io.files import atomic_output_dir, atomic_write_text

    if mode not in TARGET_MODES:
        raise CyberplayerError(f"unknown mode {mode!r}; choose one of {', '.join(TARGET_MODES)}")
    for flag, value in (("--blocks", blocks), ("--calibration-blocks", calibration_blocks)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise CyberplayerError(f"{flag} must be a whole number >= 1, got {value!r}")
    check_seed_ranges(seed, REFINE_BLOCKS_FACTOR * calibration_blocks * trials, blocks * trials)
    target = parse_target(target_text)
    if group_sizes is not None:
        if mode != "closed_loop":
            raise CyberplayerError(
                "--group-sizes trains a closed-loop CP only (shadow-mode CPs for groups of 7 "
                "and 16 are blocked, docs/lab/group-size.md)"
            )
        if group is not None:
            raise CyberplayerError("--group-sizes does not go with --group")
        sizes = {n: size_members(target, n) for n in group_sizes}
        bases = _size_configs(target, sizes, overrides)
        members = sizes[group_sizes[0]]
    else:
        members = target_members(target, group)
    modes = ("closed_loop", "shadow") if mode == "both" else (mode,)
    configs = {m: target_config(m, target, members, overrides) for m in modes}
    _check_target_fits(configs[modes[0]])
    out = Path(out)
    start = time.perf_counter()
    runs: dict[str, ModeRun] = {}
    try:
        with atomic_output_dir(out, force=force, inputs=target.inputs) as tmp:
            if group_sizes is not None:
                runs = _mixed_sizes(
                    bases,
                    sizes,
                    tmp,
                    out,
                    target=target,
                    seed=seed,
                    blocks=blocks,
                    calibration_blocks=calibration_blocks,
                    workers=workers,
                    progress=progress,
                    argv=argv,
                    trials=trials,
                    duration_s=duration_s,
                    overrides=overrides,
                )
            for m in modes if group_sizes is None else ():
                where = tmp / m if mode == "both" else tmp
                runs[m] = _one_mode(
                    configs[m],
                    where,
                    target=target,
                    members=members,
                    seed=seed,
                    blocks=blocks,
                    calibration_blocks=calibration_blocks,
                    workers=workers,
                    progress=progress,
                    argv=argv,
                    trials=trials,
                    duration_s=duration_s,
                )
                runs[m].out = out / m if mode == "both" else out
            if mode == "both":
                atomic_write_text(tmp / "report.md", _both_report(target, members, runs, trials))
    except CalibrationFailed as exc:
        # Nothing trained: --out holds what the calibration found, and says so.
        with atomic_output_dir(out, force=force, inputs=target.inputs) as tmp:
            where = tmp / exc.mode if mode == "both" else tmp
            where.mkdir(parents=True, exist_ok=True)
            write_calibration(where, exc.calibration)
            atomic_write_text(
                tmp / "report.md",
                f"No CP: {exc}. Every candidate tried is in `calibration.csv`.\n",
            )
        shown = out / exc.mode if mode == "both" else out
        raise CyberplayerError(
            f"{exc}; no CP was trained; the candidates are in {shown / 'calibration.csv'}"
        ) from None
    return TargetRun(out, target, members, runs, time.perf_counter() - start)


def _size_configs(
    target: Target, sizes: dict[int, str], overrides: dict[str, Any] | None
) -> dict[int, TrainingConfig]:
    """The closed-loop configuration of each size before its calibration (its own
    ``size - 1`` slots: the proxy's law reads every neighbour, and ghosts change nothing);
    the mixed training's configuration is checked now (a ``max_neighbours`` too small
    for the largest group is one line before any work)."""
    over = dict(overrides or {})
    over.pop("max_neighbours", None)
    bases = {n: target_config("closed_loop", target, m, over) for n, m in sizes.items()}
    _mixed_config(bases, sizes, {n: 1.0 for n in sizes}, overrides)
    return bases


def _mixed_config(
    bases: dict[int, TrainingConfig],
    sizes: dict[int, str],
    gains: dict[int, float],
    overrides: dict[str, Any] | None,
) -> TrainingConfig:
    """The training configuration over the sizes' groups (``groups``, each with its
    calibrated gain): the first size's group the home group, a slot for every neighbour
    of the largest and :data:`TRIALS_PER_SIZE` trials per size (unless ``overrides`` set
    ``max_neighbours`` or ``max_trials``)."""
    over = overrides or {}
    first = next(iter(sizes))
    slots = over.get("max_neighbours", max(sizes) - 1)
    trials = over.get("max_trials", TRIALS_PER_SIZE * len(sizes))
    groups = ";".join(f"{sizes[n]}@{gains[n]:g}" for n in sizes)
    return bases[first].replace(
        groups=groups, max_neighbours=slots, max_trials=trials, min_trials=trials
    )


def _mixed_sizes(
    bases: dict[int, TrainingConfig],
    sizes: dict[int, str],
    out: Path,
    shown: Path,
    *,
    target: Target,
    seed: int,
    blocks: int,
    calibration_blocks: int,
    workers: int,
    progress: bool | None,
    argv: Sequence[str] | None,
    trials: int,
    duration_s: float,
    overrides: dict[str, Any] | None,
) -> dict[str, ModeRun]:
    """One closed-loop CP for every size of ``sizes`` ({players: members}): the gain
    calibrated per size by the proxy (``calibration/N/``), one training over the groups
    with those gains (the ``groups`` key of the one training path), and the assessment of
    the CP and of the target's own law in every size (``assess/N/``, ``assess_law/N/``);
    ``report.md`` and ``verdict.json`` per size and in all. The action scale and the
    model's home group are the first size's."""
    from cyberplayer.io.files import atomic_write_text, write_json
    from cyberplayer.learn.dqn import training_members

    cals = {
        n: _calibrate_law(
            bases[n],
            m,
            target=target,
            seed=seed,
            calibration_blocks=calibration_blocks,
            workers=workers,
            trials=trials,
            duration_s=duration_s,
        )
        for n, m in sizes.items()
    }
    gains = {n: float(c.best.constants["gain"]) for n, c in cals.items()}
    config = _mixed_config(bases, sizes, gains, overrides)
    t1 = time.perf_counter()
    train(config, out, seed=seed, progress=progress, argv=argv)
    training_s = time.perf_counter() - t1
    for n, cal in cals.items():
        (out / "calibration" / str(n)).mkdir(parents=True, exist_ok=True)
        write_calibration(out / "calibration" / str(n), cal)
    first = next(iter(sizes))
    info = {
        "target": {"text": target.text, "name": target.name, "vt": target.vt},
        "group": sizes[first],
        "group_sizes": {str(n): m for n, m in sizes.items()},
        "mode": "closed_loop",
        "calibration": {str(n): c.to_dict() for n, c in cals.items()},
    }
    policy = _record_target(out, info)
    runs: dict[str, ModeRun] = {}
    verdicts = {}
    for n, members in sizes.items():
        t2 = time.perf_counter()
        acfg = _assess_config(
            members, "closed_loop", seed=seed, blocks=blocks, trials=trials, duration_s=duration_s
        )
        vts = training_members(bases[n])
        cp, law = _assess_cp_and_law(
            policy, out, str(n), acfg, vts, workers=workers, progress=progress, argv=argv
        )
        times = {
            "calibration_s": cals[n].wall_s,
            "training_s": training_s,
            "assessment_s": time.perf_counter() - t2,
        }
        run = ModeRun("closed_loop", shown, cals[n], cp, law, times, members)
        runs[f"{n} players"] = run
        verdicts[str(n)] = _verdict_json(run, target, members, seed, acfg)
        say(
            f"{n} players: {'equivalent' if run.equivalent else 'NOT equivalent'} to "
            f"{target.name} (largest |90% CI bound| {run.largest_bound:.2f} sd); gate "
            f"{cp.gate_pass_fraction:.0%} (the target's law: {law.gate_pass_fraction:.0%})"
        )
    every = all(r.equivalent for r in runs.values())
    write_json(
        out / "verdict.json",
        {"target": target.name, "equivalent_in_every_size": every, "sizes": verdicts},
    )
    atomic_write_text(out / "report.md", _sizes_report(runs, target, sizes, blocks, trials, seed))
    return runs


def _check_target_fits(config: TrainingConfig) -> None:
    """A signature the training cannot use is one line now, not after the calibration."""
    from cyberplayer.learn.dqn import training_members

    training_members(config)


def _calibrate_law(
    base: TrainingConfig,
    members: str,
    *,
    target: Target,
    seed: int,
    calibration_blocks: int,
    workers: int,
    trials: int,
    duration_s: float,
    evaluate: Any = None,
) -> Calibration:
    """The imitated law's constants for ``base`` in ``members`` by the proxy
    (:func:`~cyberplayer.pipelines.calibration.calibrate`; ``evaluate``: the proxy's
    evaluator when the caller holds it, else :func:`_proxy`'s); :class:`CalibrationFailed`
    when every candidate fails."""

    mode = base.game.mode
    t0 = time.perf_counter()
    say(
        f"{mode}: calibrating the imitated law for {target.name} in {members} "
        f"({calibration_blocks} blocks per candidate from seed {calibration_seed(seed)})"
    )
    if evaluate is None:
        evaluate = _proxy(
            base,
            members,
            seed=seed,
            calibration_blocks=calibration_blocks,
            workers=workers,
            trials=trials,
            duration_s=duration_s,
        )
    cal = calibrate(mode, evaluate, say=say)
    cal.seed, cal.blocks, cal.trials = calibration_seed(seed), calibration_blocks, trials
    cal.wall_s = time.perf_counter() - t0
    if cal.all_failed:
        raise CalibrationFailed(cal, mode)
    say(f"{mode}: the proxy's choice {_words(cal.best.constants)}")
    return cal


def _proxy(
    base: TrainingConfig,
    members: str,
    *,
    seed: int,
    calibration_blocks: int,
    workers: int,
    trials: int,
    duration_s: float,
) -> Any:
    """The proxy's evaluator of candidates for ``base`` in ``members`` (the calibration's
    and the refinement's Jacobian)."""
    from cyberplayer.learn.dqn import training_members

    return proxy_evaluator(
        base,
        training_members(base),
        seed=seed,
        blocks=calibration_blocks,
        trials=trials,
        duration_s=duration_s,
        workers=workers,
        group=members,
    )


def _record_target(out: Path, info: dict[str, Any]) -> MLPPolicy:
    """``info`` (whom the model emulates, where, how it was set) added to the metadata of
    ``out/model.pt`` and to ``out/meta.json``; the model as saved."""
    from cyberplayer.io.files import write_json
    from cyberplayer.learn.model_io import load_policy, save_model
    from cyberplayer.policy import MLPPolicy

    policy = load_policy(out / "model.pt")
    if not isinstance(policy, MLPPolicy):  # train writes one; anything else is a bug
        raise CyberplayerError(f"{out / 'model.pt'} is not a trained network")
    save_model(out / "model.pt", policy, {**policy.metadata, **info})
    meta_path = out / "meta.json"
    meta = json.loads(meta_path.read_text(encoding="utf-8"))
    write_json(meta_path, {**meta, **info})
    policy = load_policy(out / "model.pt")
    assert isinstance(policy, MLPPolicy)
    return policy


def _assess_config(
    members: str, mode: str, *, seed: int, blocks: int, trials: int, duration_s: float
) -> AssessConfig:
    """The final assessment's blocks (fresh seeds, :func:`assessment_seed`) in ``members``."""
    from cyberplayer.evaluation.assessment import AssessConfig

    return AssessConfig(
        blocks=blocks,
        trials=trials,
        duration_s=duration_s,
        seed=assessment_seed(seed),
        modes=(mode,),
        group=members,
    )


def _assess_cp_and_law(
    policy: MLPPolicy,
    out: Path,
    sub: str,
    acfg: AssessConfig,
    vts: Sequence[VirtualTrainerSpec],
    *,
    workers: int,
    progress: bool | None,
    argv: Sequence[str] | None,
) -> tuple[ModeAssessment, ModeAssessment]:
    """The CP (``out/assess/SUB``) and the target's own law played as the CP (the gate's
    baseline, ``out/assess_law/SUB``) on the same fresh trials with ``vts``."""
    from cyberplayer.learn.vt_player import VirtualTrainerPlayer

    mode = acfg.modes[0]
    say(f"{mode}: assessing the CP on {acfg.blocks} fresh blocks from seed {acfg.seed}")
    cp = run_assess(
        policy,
        out / "assess" / sub,
        acfg,
        members=vts,
        source=str(out / "model.pt"),
        workers=workers,
        progress=progress is not False,
        argv=argv,
    ).modes[mode]
    # The law reads every real neighbour (ghosts change nothing): a slot per neighbour of
    # this group, so that a CP with more slots (over mixed sizes) has its baseline here.
    slots = min(policy.max_neighbours, len(vts) - 1)
    law_player = VirtualTrainerPlayer(vts[-1].params, slots, name="target-law")
    law = run_assess(
        law_player,
        out / "assess_law" / sub,
        acfg,
        members=vts,
        source="the target's own law",
        workers=workers,
        progress=progress is not False,
        argv=argv,
    ).modes[mode]
    return cp, law


def _verdict_json(
    run: ModeRun, target: Target, members: str, seed: int, acfg: AssessConfig
) -> dict[str, Any]:
    """``verdict.json`` of one assessed group."""
    return {
        "target": target.name,
        "group": members,
        "mode": run.mode,
        "seed": seed,
        "equivalent": run.equivalent,
        "largest_abs_bound_sd": run.largest_bound,
        "gate_pass_fraction": run.cp.gate_pass_fraction,
        "law_gate_pass_fraction": run.law.gate_pass_fraction,
        "assessment_seed": acfg.seed,
        "blocks": acfg.blocks,
        "calibration_seed": run.calibration.seed,
        "chosen": run.calibration.chosen.constants,
        "chosen_kind": run.calibration.chosen.kind,
        "proxy_choice": run.calibration.best.constants,
        "times_s": {k: round(v, 1) for k, v in run.times.items()},
        "equivalence": {
            k: {"diff_sd": e.diff_sd, "ci90_sd": list(e.ci90_sd), "equivalent": e.equivalent}
            for k, e in run.cp.equivalence.items()
        },
    }


def _one_mode(
    base: TrainingConfig,
    out: Path,
    *,
    target: Target,
    members: str,
    seed: int,
    blocks: int,
    calibration_blocks: int,
    workers: int,
    progress: bool | None,
    argv: Sequence[str] | None,
    trials: int,
    duration_s: float,
) -> ModeRun:
    from cyberplayer.io.files import atomic_write_text, write_codebook, write_json
    from cyberplayer.learn.dqn import training_members

    mode = base.game.mode
    vts = training_members(base)
    times: dict[str, float] = {}
    # One proxy evaluator: the calibration's candidates and the refinement's Jacobian.
    evaluate = _proxy(
        base,
        members,
        seed=seed,
        calibration_blocks=calibration_blocks,
        workers=workers,
        trials=trials,
        duration_s=duration_s,
    )
    cal = _calibrate_law(
        base,
        members,
        target=target,
        seed=seed,
        calibration_blocks=calibration_blocks,
        workers=workers,
        trials=trials,
        duration_s=duration_s,
        evaluate=evaluate,
    )
    times["calibration_s"] = cal.wall_s
    t1 = time.perf_counter()
    _train_and_refine(
        base,
        cal,
        evaluate,
        out,
        vts,
        members=members,
        seed=seed,
        calibration_blocks=calibration_blocks,
        trials=trials,
        duration_s=duration_s,
        workers=workers,
        progress=progress,
        argv=argv,
        times=times,
    )
    times["training_s"] = time.perf_counter() - t1 - times["refinement_s"]
    write_calibration(out, cal)
    # The model records whom it emulates, in which group and mode, and how it was set.
    info = {
        "target": {
            "text": target.text,
            "name": target.name,
            "vt": target.vt,
            **({"fitted_vt": target.fitted} if target.fitted else {}),
        },
        "group": members,
        "mode": mode,
        "calibration": cal.to_dict(),
    }
    policy = _record_target(out, info)
    t2 = time.perf_counter()
    acfg = _assess_config(
        members, mode, seed=seed, blocks=blocks, trials=trials, duration_s=duration_s
    )
    cp, law = _assess_cp_and_law(
        policy, out, "", acfg, vts, workers=workers, progress=progress, argv=argv
    )
    times["assessment_s"] = time.perf_counter() - t2
    run = ModeRun(mode, out, cal, cp, law, times, members)
    write_codebook(out)  # calibration.csv beside the training's tables
    atomic_write_text(out / "report.md", _report(run, target, members, acfg, seed))
    write_json(out / "verdict.json", _verdict_json(run, target, members, seed, acfg))
    say(
        f"{mode}: {'equivalent' if run.equivalent else 'NOT equivalent'} to {target.name} "
        f"(largest |90% CI bound| {run.largest_bound:.2f} sd); gate {cp.gate_pass_fraction:.0%}"
        f" (the target's law: {law.gate_pass_fraction:.0%}); "
        + ", ".join(f"{k} {v:.0f} s" for k, v in times.items())
    )
    return run


def _words(constants: dict[str, float]) -> str:
    return ", ".join(f"{k} {v:g}" for k, v in constants.items())


def _train_and_refine(
    base: TrainingConfig,
    cal: Calibration,
    evaluate: Any,
    out: Path,
    vts: Sequence[Any],
    *,
    members: str,
    seed: int,
    calibration_blocks: int,
    trials: int,
    duration_s: float,
    workers: int,
    progress: bool | None,
    argv: Sequence[str] | None,
    times: dict[str, float],
) -> None:
    """Train at the proxy's choice, assess that CP on the calibration blocks and, when it
    is off (:func:`~cyberplayer.pipelines.calibration.refinement`), train once more at
    the corrected constants; the trained CP kept (``cal.chosen``) has its training
    folder's files in ``out``, the other's in ``out/rejected_training/``.
    ``times["refinement_s"]``: the trained CPs' calibration blocks and the second
    training."""
    import shutil

    from cyberplayer.learn.model_io import load_policy

    play_blocks = REFINE_BLOCKS_FACTOR * calibration_blocks
    play = policy_evaluator(
        base.game.mode,
        vts,
        seed=seed,
        blocks=play_blocks,
        trials=trials,
        duration_s=duration_s,
        workers=workers,
        group=members,
        kind="trained",
    )
    mode = base.game.mode
    folders: list[Path] = []
    refine_s = 0.0
    constants: dict[str, float] | None = dict(cal.best.constants)
    while constants is not None and len(folders) < 2:
        where = out / "trainings" / str(len(folders) + 1)
        t = time.perf_counter()
        train(
            base.replace(**law_overrides(constants, mode)),
            where,
            seed=seed,
            progress=progress,
            argv=argv,
        )
        if folders:
            refine_s += time.perf_counter() - t
        folders.append(where)
        t = time.perf_counter()
        got = play(load_policy(where / "model.pt"), constants)
        cal.trained.append(got)
        say(
            f"{mode}: the CP trained at {_words(constants)} on {play_blocks} calibration blocks: "
            + ", ".join(f"{STATISTIC[k]} {got.statistic(STATISTIC[k]):+.2f}" for k in cal.searched)
            + f" (largest |CI bound| {got.score:.2f} sd)"
        )
        constants = refinement(cal, got, evaluate) if len(folders) == 1 else None
        if constants is not None:
            say(f"{mode}: refining: a second training at {_words(constants)}")
        refine_s += time.perf_counter() - t
    kept = folders[cal.trained.index(cal.chosen)]
    for item in sorted(kept.iterdir()):
        item.replace(out / item.name)
    kept.rmdir()
    for other in folders:
        if other != kept:
            other.replace(out / "rejected_training")
    shutil.rmtree(out / "trainings")
    times["refinement_s"] = refine_s


_NAMES = {
    "phase_error": "phase error",
    "rms": "RMS",
    "time_lag": "lag",
    "max_xcov": "K",
    "group_sync": "group sync",
}


def _verdict(run: ModeRun, target: Target, blocks: int, trials: int) -> str:
    words = "closed-loop" if run.mode == "closed_loop" else "shadow-mode"
    yes = "is equivalent" if run.equivalent else "is **not** equivalent"
    return (
        f"The {words} CP {yes} to {target.name} (two one-sided tests at +-{MARGIN:g} "
        f"{target.name} sd on all five paper metrics, {blocks} fresh blocks of {trials} trials): "
        f"largest |90% CI bound| {run.largest_bound:.2f} sd; the paper's gate passes in "
        f"{run.cp.gate_pass_fraction:.0%} of blocks, the target's own law's in "
        f"{run.law.gate_pass_fraction:.0%} (a baseline, not a proof)."
    )


def _report(run: ModeRun, target: Target, members: str, acfg: AssessConfig, seed: int) -> str:
    cal = run.calibration
    lines = [_verdict(run, target, acfg.blocks, acfg.trials), ""]
    lines += [
        f"# {target.name} in {members}, {run.mode}, training seed {seed}",
        "",
        "| metric | CP - target (sd) | 90% CI | equivalent | target's law (sd) |",
        "| --- | --- | --- | --- | --- |",
    ]
    for k, e in run.cp.equivalence.items():
        le = run.law.equivalence[k]
        lines.append(
            f"| {_NAMES.get(k, k)} | {e.diff_sd:+.2f} | [{e.ci90_sd[0]:+.2f}, "
            f"{e.ci90_sd[1]:+.2f}] | {'yes' if e.equivalent else 'no'} | {le.diff_sd:+.2f} "
            f"[{le.ci90_sd[0]:+.2f}, {le.ci90_sd[1]:+.2f}] |"
        )
    trained = "; ".join(
        f"{_words(c.constants)}: largest |90% CI bound| {c.score:.2f} sd"
        + (" (kept)" if c is cal.chosen else "")
        for c in cal.trained
    )
    lines += [
        "",
        f"- Assessment: {acfg.blocks} blocks of {acfg.trials} trials of {acfg.duration_s:g} s from "
        f"seed {acfg.seed} "
        "(`assess/`; the target's own law as the CP on the same trials: `assess_law/`).",
        f"- Calibration (`calibration.csv`): {len(cal.candidates)} candidates of the imitated "
        f"law played as the CP without training, {cal.blocks} blocks each from seed "
        f"{cal.seed} (never the assessment's); the proxy chose {_words(cal.best.constants)} "
        f"(largest |90% CI bound| {cal.best.score:.2f} sd on the calibration blocks).",
        f"- Trained CPs on {REFINE_BLOCKS_FACTOR * cal.blocks} calibration blocks (the "
        f"candidates' {cal.blocks} first; {len(cal.trained)} CPs): {trained}"
        + (
            "; the other's training folder is `rejected_training/`."
            if len(cal.trained) > 1
            else "."
        ),
        "- Time per stage: " + ", ".join(f"{k[:-2]} {v:.0f} s" for k, v in run.times.items()) + ".",
        "",
    ]
    return "\n".join(lines)


def _sizes_report(
    runs: dict[str, ModeRun],
    target: Target,
    sizes: dict[int, str],
    blocks: int,
    trials: int,
    seed: int,
) -> str:
    """``report.md`` of a CP over mixed sizes: the verdict in every size, then the table."""
    fails = [k for k, r in runs.items() if not r.equivalent]
    names = ", ".join(map(str, sizes))
    if not fails:
        head = (
            f"The closed-loop CP is equivalent to {target.name} in every group size ({names}; "
            f"two one-sided tests at +-{MARGIN:g} {target.name} sd on all five paper metrics, "
            f"{blocks} fresh blocks of {trials} trials in each)."
        )
    else:
        head = (
            f"The closed-loop CP is **not** equivalent to {target.name} in every group size: "
            f"not in {', '.join(fails)} (two one-sided tests at +-{MARGIN:g} {target.name} sd "
            f"on all five paper metrics, {blocks} fresh blocks of {trials} trials in each)."
        )
    lines = [
        head,
        "",
        f"# {target.name}, one CP over the group sizes {names}, training seed {seed}",
    ]
    lines += [
        "",
        "| players | group | gain | equivalent (largest bound) | gate (law) | "
        + " | ".join(_NAMES.values())
        + " |",
        "| --- | --- | --- | --- | --- | " + " | ".join("---" for _ in _NAMES) + " |",
    ]
    for r, n in zip(runs.values(), sizes, strict=True):
        cells = [
            f"{e.diff_sd:+.2f} [{e.ci90_sd[0]:+.2f}, {e.ci90_sd[1]:+.2f}]"
            + ("" if e.equivalent else "*")
            for e in r.cp.equivalence.values()
        ]
        lines.append(
            f"| {n} | {r.members} | {r.calibration.best.constants['gain']:g} | "
            f"{'yes' if r.equivalent else 'no'} ({r.largest_bound:.2f}) | "
            f"{r.cp.gate_pass_fraction:.0%} ({r.law.gate_pass_fraction:.0%}) | "
            + " | ".join(cells)
            + " |"
        )
    first = next(iter(runs.values()))
    lines += [
        "",
        "CP - target in target sd, 90% CI (`*` outside the margin). Calibration per size: "
        "`calibration/N/`; assessment: `assess/N/`, the target's own law on the same trials: "
        "`assess_law/N/`. Training: "
        f"{first.times['training_s']:.0f} s.",
        "",
    ]
    return "\n".join(lines)


def _both_report(target: Target, members: str, runs: dict[str, ModeRun], trials: int) -> str:
    lines = [" ".join(_verdict(r, target, len(r.cp.blocks), trials) for r in runs.values()), ""]
    lines += [f"Both modes for {target.name} in {members}: `closed_loop/`, `shadow/`."]
    for m, r in runs.items():
        t = ", ".join(f"{k[:-2]} {v:.0f} s" for k, v in r.times.items())
        lines.append(f"- {m}: {t}; see `{m}/report.md`.")
    return "\n".join(lines) + "\n"
