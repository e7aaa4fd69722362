"""The pipelines behind the commands, as library functions that write their folders.

Each function does one command's work, writes its output folder (atomically, or as it
goes with atomic files and checkpoints for the long ones) and returns a result object;
the command line (:mod:`cyberplayer.cli`) only parses arguments, calls them and prints.

:func:`run_simulate`
    ``cyberplayer simulate``: trajectories of a group of VTs.
:func:`train`
    ``cyberplayer train``: a cyber player by deep Q-learning, resumable.
:func:`run_validate`
    ``cyberplayer validate``: the paper's validation protocol.
:func:`run_assess`
    ``cyberplayer assess``: many validations on disjoint seed blocks and the equivalence
    tests over all their trials.
:func:`reproduce`
    ``cyberplayer reproduce``: train, validate, report.
:func:`emulate`
    ``cyberplayer emulate``: from a person's recordings to a validated CP (fit, train,
    snapshot selection on calibration trials, validation, report), resumable.

Messages about work in progress go to stderr (:func:`say`); progress bars appear on a
terminal unless ``progress=False``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .errors import CyberplayerError

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from .agents.dqn import DQNConfig, DQNTrainer
    from .assessment import AssessConfig, AssessResult
    from .policy import Policy
    from .presets import VirtualTrainerSpec
    from .simulation import SimulationResult
    from .validation import ValidationConfig, ValidationResult

#: Offset of the calibration trials' seed from the final validation's (no shared trials).
SELECTION_SEED_OFFSET = 100_000
#: Training-trial cap and validation trials of ``--quick`` runs.
QUICK_TRIALS = 400
#: Players drawn in a simulation's trial.png (the first ones of a larger group).
PLOTTED_PLAYERS = 16
QUICK_VALIDATION_TRIALS = 20
#: What ``emulate`` adds to the presets for a person: actions scaled to the person's VT
#: (both CPs), and the closed-loop CP's imitation of the law with the matched hold
#: (docs/experiments.md, "A CP for a fast mover").
SHADOW_EMULATION: dict[str, Any] = {"action_range": "target"}
CLOSED_LOOP_EMULATION: dict[str, Any] = {"action_range": "target", "imitation_hold": "matched"}
#: Offset of the assessment's first seed from the validation's; its blocks of 60 trials
#: never meet the validation's or the selection's trials.
ASSESS_SEED_OFFSET = 1_000_000
#: Assessment blocks of ``emulate`` (``--quick``: fewer), and the share of blocks that must
#: pass the paper's gate (the emulation criteria, with equivalence of all five metrics).
EMULATE_BLOCKS = 20
QUICK_BLOCKS = 2
GATE_FRACTION = 0.6


def say(message: str) -> None:
    """A message about work in progress (stderr, so stdout stays the results)."""
    print(message, file=sys.stderr, flush=True)


def _samples(n: object) -> str:
    """``"1 sample"``, ``"6 samples"``."""
    return f"{n} sample" if n == 1 else f"{n} samples"


# --------------------------------------------------------------------------- simulate


def run_simulate(
    members: Sequence[VirtualTrainerSpec],
    out: str | Path,
    *,
    duration_s: float = 60.0,
    n_trials: int = 1,
    topology: str = "random",
    seed: int = 0,
    adjacency: NDArray[np.bool_] | None = None,
    topology_options: dict[str, object] | None = None,
    plot_trial: int = 0,
    force: bool = False,
    progress: bool | None = None,
    fmt: str = "csv",
    argv: Sequence[str] | None = None,
) -> SimulationResult:
    """Simulate a group and write ``trajectories.csv`` (``.parquet`` with ``fmt="parquet"``),
    ``meta.json`` and ``trial.png``."""
    from .files import (
        atomic_output_dir,
        check_format,
        provenance,
        write_json,
        write_table,
        write_trajectories,
    )
    from .plots import plot_trial as draw_trial
    from .simulation import simulate

    check_format(fmt)
    if not 0 <= plot_trial < n_trials:
        raise CyberplayerError(f"--plot-trial must be in 0..{n_trials - 1}, got {plot_trial}")
    start = time.perf_counter()
    with atomic_output_dir(out, force=force) as tmp:
        result = simulate(members, duration_s=duration_s, n_trials=n_trials, topology=topology,
                          seed=seed, adjacency=adjacency, topology_options=topology_options,
                          progress=progress)  # fmt: skip
        data = write_trajectories(tmp / "trajectories.csv", result.t, result.x, result.v,
                                  result.names, result.sigma_v, fmt=fmt)  # fmt: skip
        k = plot_trial
        shown = min(len(result.names), PLOTTED_PLAYERS)
        names = ", ".join(result.names) if shown == len(result.names) else (
            f"{shown} of {len(result.names)} players")  # fmt: skip
        draw_trial(
            result.t, result.x[k, :shown], list(result.names[:shown]), tmp / "trial.png",
            title=f"{names}: {topology} graph, trial {k}, seed {seed}",
            graph=None if result.is_sparse else result.graphs[k],
            highlight="VT4" if "VT4" in result.names[:shown] else None,
        )  # fmt: skip
        files = {"trajectories": data.name, "plot": "trial.png"}
        if isinstance(result.graphs, tuple):  # sparse: one row per edge, not matrices in JSON
            from .sparse_graphs import degree_summary, edge_rows

            edges = ((str(k), str(i), str(j)) for k, i, j in edge_rows(result.graphs))
            graph_file = write_table(tmp / "graphs.csv", [("trial", "i", "j"), *edges], fmt=fmt,
                                     types=dict.fromkeys(("trial", "i", "j"), "int64"))  # fmt: skip
            files["graphs"] = graph_file.name
            graphs_meta: object = {"file": graph_file.name, "degree": degree_summary(result.graphs),
                                   "edges": [int(A.nnz // 2) for A in result.graphs]}  # fmt: skip
        else:
            graphs_meta = result.graphs.astype(int)
        write_json(tmp / "meta.json", {
            "command": "simulate",
            "argv": list(argv or []),
            "config": result.config,
            "graphs": graphs_meta,
            "files": files,
            "wall_time_s": round(time.perf_counter() - start, 3),
            "provenance": provenance(),
        })  # fmt: skip
    return result


# ------------------------------------------------------------------------------ train


@dataclass
class TrainRun:
    """What :func:`train` did: the trainer (logs, policy), why it stopped, where."""

    trainer: DQNTrainer
    stop_reason: str
    out: Path
    wall_s: float

    @property
    def steps_per_s(self) -> float:
        """Environment steps per second of training."""
        tr = self.trainer
        return tr.total_steps / tr.wall_s if tr.wall_s else float("nan")


def train(
    config: DQNConfig | None,
    out: str | Path,
    *,
    seed: int = 0,
    max_trials: int | None = None,
    resume: bool = False,
    force: bool = False,
    snapshot_every: int = 0,
    progress: bool | None = None,
    tensorboard: str | Path | None = None,
    argv: Sequence[str] | None = None,
) -> TrainRun:
    """Train a cyber player into ``out`` (``cyberplayer train``).

    ``tensorboard``: a folder that receives every numeric column of ``training.csv`` per
    trial as TensorBoard scalars (``train/<column>``, step = trial); on resume the events
    after the checkpoint's trial are dropped, so the curves continue exactly.

    Writes ``model.pt``, ``training.csv``, ``training_curve.png``, ``meta.json`` and an
    atomic ``checkpoint.npz`` every ``config.checkpoint_every`` trials; ``resume``
    continues from that checkpoint bit for bit. ``snapshot_every`` also saves the model
    every N trials (``snapshots/trial_NNNNN.pt``). On resume ``config`` may be None (the
    checkpoint's, with the trial cap ``max_trials`` if given); a config given must equal it.
    """
    from threadpoolctl import threadpool_limits

    from .agents.dqn import DQNTrainer, TrainingDiverged, TrialLog
    from .agents.model_io import save_model
    from .files import atomic_write_text, claim_output_dir, csv_text
    from .progress import bar as progress_bar

    out = Path(out)
    ckpt = out / "checkpoint.npz"
    if tensorboard is not None and Path(tensorboard).exists() and not Path(tensorboard).is_dir():
        raise CyberplayerError(f"--tensorboard {str(tensorboard)!r} is a file, not a folder")
    if resume:
        if not ckpt.is_file():
            raise CyberplayerError(f"nothing to resume: {str(ckpt)!r} not found")
        trainer = DQNTrainer.from_checkpoint(ckpt, config, max_trials=max_trials)
    else:
        if config is None:
            raise CyberplayerError("a new training run needs a configuration")
        claim_output_dir(out, force=force)
        from .agents.dqn import lead_calibration, needs_lead_calibration

        if needs_lead_calibration(config):  # memoised: here with a bar, then the trainer's
            lead_calibration(config, progress=progress)
        trainer = DQNTrainer(config, seed=seed)
    config = trainer.config
    out.mkdir(parents=True, exist_ok=True)

    def write_log() -> None:
        rows = [lg.row(config.max_neighbours) for lg in trainer.logs]
        if rows:
            atomic_write_text(out / "training.csv", csv_text(rows, list(rows[0])))

    def checkpoint(tr: DQNTrainer) -> None:
        tr.save_checkpoint(ckpt)
        write_log()

    if trainer.calibration is not None:
        from .constants import DT

        cal = trainer.calibration
        say(f"anticipation lead {_samples(cal.lead)} ({cal.lead * DT:.2f} s): the detached copy "
            f"of the target lags it by {cal.copy_delay:.2f} samples (calibrated)")  # fmt: skip
    board = _tensorboard_writer(tensorboard, trainer.trial)
    bar = progress_bar(config.max_trials, "training", "trial", progress, initial=trainer.trial)

    def on_trial(lg: TrialLog) -> None:
        if board is not None:
            for key, value in lg.row(config.max_neighbours).items():
                if key != "trial" and isinstance(value, int | float):
                    board.add_scalar(f"train/{key}", value, trainer.trial)
        if snapshot_every and trainer.trial % snapshot_every == 0:
            snap = out / "snapshots" / f"trial_{trainer.trial:05d}.pt"
            snap.parent.mkdir(exist_ok=True)
            save_model(snap, trainer.policy(), {**trainer.metadata(), "snapshot": True})
        bar.update(1)
        bar.set_postfix(eps=f"{lg.epsilon:.2f}", gap=f"{lg.moving_gap:.3f}",
                        steps_s=f"{lg.steps_per_s:.0f}")  # fmt: skip

    start = time.perf_counter()
    try:
        with threadpool_limits(1):  # tiny matrices: one BLAS thread is fastest (benchmarks)
            reason = trainer.train(on_trial=on_trial, checkpoint=checkpoint)
    except TrainingDiverged as exc:
        kept = f"; last good checkpoint kept at {ckpt}" if ckpt.is_file() else ""
        raise CyberplayerError(f"{exc}{kept}") from None
    finally:
        bar.close()
        if board is not None:
            board.close()
    write_log()
    _write_training_results(trainer, out, reason, argv)
    return TrainRun(trainer, reason, out, time.perf_counter() - start)


def _tensorboard_writer(folder: str | Path | None, trial: int) -> Any:
    """A TensorBoard event writer into ``folder`` (None: none), continuing after ``trial``."""
    if folder is None:
        return None
    from tensorboardX import SummaryWriter

    from .files import require_writable

    path = Path(folder)
    path.mkdir(parents=True, exist_ok=True)
    require_writable(path)
    # purge_step drops events of trials after the checkpoint that a resumed run replays.
    # The suffix keeps a resumed run (maybe within the same second) from overwriting a file.
    return SummaryWriter(str(path), purge_step=trial + 1 if trial else None, flush_secs=10,
                         filename_suffix=f".{os.getpid()}.from{trial}")  # fmt: skip


def _write_training_results(
    trainer: DQNTrainer, out: Path, reason: str, argv: Sequence[str] | None
) -> None:
    """``model.pt``, ``training_curve.png`` and ``meta.json`` of a finished training."""
    from .agents.model_io import save_model
    from .files import provenance, write_json
    from .plots import plot_training_curve

    config = trainer.config
    metadata = trainer.metadata()
    metadata["stop_reason"] = reason
    metadata["command"] = "cyberplayer " + " ".join(list(argv or []) or ["train"])
    save_model(out / "model.pt", trainer.policy(), metadata)
    plot_training_curve(
        [lg.rms_vt for lg in trainer.logs], [lg.rms_cp for lg in trainer.logs],
        out / "training_curve.png",
        title=f"DQN training ({config.preset} preset, seed {trainer.seed}): RMS vs each neighbour",
        window=config.stop_window,
    )  # fmt: skip
    steps_per_s = trainer.total_steps / trainer.wall_s if trainer.wall_s else float("nan")
    write_json(out / "meta.json", {
        "command": "train",
        "argv": list(argv or []),
        "config": config.to_dict(),
        "seed": trainer.seed,
        "stop_reason": reason,
        "target_lead": trainer.target_lead,
        "signature_lead": trainer.signature_lead,
        "lead_calibration": trainer.calibration.to_dict() if trainer.calibration else None,
        "actions": trainer.actions.tolist(),
        "action_calibration": (
            trainer.action_calibration.to_dict() if trainer.action_calibration else None
        ),
        "trials": trainer.trial,
        "total_steps": trainer.total_steps,
        "train_wall_s": round(trainer.wall_s, 3),
        "env_steps_per_s": round(steps_per_s, 1),
        "final_moving_rms_gap": trainer.logs[-1].moving_gap if trainer.logs else None,
        "files": {"model": "model.pt", "log": "training.csv", "curve": "training_curve.png",
                  "checkpoint": "checkpoint.npz"},
        "provenance": provenance(),
    })  # fmt: skip


# --------------------------------------------------------------------------- validate


def policy_info(policy: Policy, source: str) -> dict[str, Any]:
    """What ``summary.json`` records about the validated policy (no weights)."""
    info = {k: v for k, v in policy.describe().items() if k not in ("weights", "biases")}
    info["source"] = source
    info.setdefault("name", getattr(policy, "name", "cp"))
    return info


def run_validate(
    policy: Policy,
    out: str | Path,
    config: ValidationConfig | None = None,
    *,
    members: Sequence[VirtualTrainerSpec] | None = None,
    source: str = "",
    force: bool = False,
    progress: bool | None = False,
    fmt: str = "csv",
    argv: Sequence[str] | None = None,
) -> ValidationResult:
    """Validate ``policy`` and write ``metrics.csv``, ``summary.json``, ``summary.csv``,
    ``report.md``, figures.

    ``progress``: a bar on stderr (None: only on a terminal). ``fmt="parquet"``: the tables
    as ``metrics.parquet`` and ``summary.parquet``."""
    from threadpoolctl import threadpool_limits

    from .files import atomic_output_dir, check_format
    from .report import write_validation
    from .validation import validate

    check_format(fmt)
    # One BLAS thread: two collapse when the other core is busy (and gain little here).
    with atomic_output_dir(out, force=force) as tmp, threadpool_limits(1):
        res = validate(policy, config, members=members, progress=progress)
        write_validation(res, tmp, policy_info=policy_info(policy, source),
                         extra={"argv": list(argv or [])}, fmt=fmt)  # fmt: skip
    return res


# ----------------------------------------------------------------------------- assess


def run_assess(
    policy: Policy | Mapping[str, Policy],
    out: str | Path,
    config: AssessConfig | None = None,
    *,
    members: Sequence[VirtualTrainerSpec] | None = None,
    source: str | Mapping[str, str] = "",
    workers: int = 1,
    force: bool = False,
    progress: bool = True,
    argv: Sequence[str] | None = None,
    address: str | None = None,
) -> AssessResult:
    """Assess ``policy`` (one CP, or one per mode) and write the assessment folder.

    ``address``: a Ray cluster that validates the blocks as tasks instead of ``workers``
    processes (same numbers; :func:`cyberplayer.assessment.assess`).

    Files: ``summary.json``, ``blocks.csv``, ``trials.csv``, ``report.md`` and
    ``equivalence.png`` (:func:`cyberplayer.report.write_assessment`).
    """
    from .assessment import AssessConfig, assess
    from .files import atomic_output_dir
    from .progress import bar as progress_bar
    from .report import write_assessment
    from .validation import per_mode

    cfg = config or AssessConfig()
    policies = per_mode(policy, cfg.modes, "CP")
    sources = per_mode(source, cfg.modes, "source")
    with atomic_output_dir(out, force=force) as tmp:
        bar = progress_bar(cfg.blocks, "assessing", "block", None if progress else False)
        with bar:
            res = assess(policies, cfg, members=members, workers=workers,
                         on_block=lambda k: bar.update(k - bar.n), address=address)  # fmt: skip
        info = {m: policy_info(policies[m], sources[m]) for m in cfg.modes}
        run = {"workers": workers} if address is None else {"workers": None, "address": address}
        write_assessment(res, tmp, policy_info=info,
                         extra={"argv": list(argv or []), **run})  # fmt: skip
    return res


# -------------------------------------------------------------------------- reproduce


@dataclass
class ReproduceRun:
    """What :func:`reproduce` did: the training, the validation and the report's path."""

    training: TrainRun
    validation: ValidationResult
    report: Path
    wall_s: float


def reproduce(
    out: str | Path,
    *,
    preset: str = "default",
    seed: int = 0,
    quick: bool = False,
    overrides: dict[str, Any] | None = None,
    force: bool = False,
    progress: bool | None = None,
) -> ReproduceRun:
    """Train a CP (``out/train``), validate it (``out/validate``), write ``out/report.md``."""
    from . import pretrained_policy_path
    from .agents.dqn import preset as dqn_preset
    from .agents.model_io import load_policy
    from .files import atomic_output_dir, atomic_write_text
    from .report import reproduce_markdown
    from .validation import ValidationConfig

    out = Path(out)
    over = dict(overrides or {})
    if quick:
        over["max_trials"] = QUICK_TRIALS
    config = dqn_preset(preset, **over)
    start = time.perf_counter()
    with atomic_output_dir(out, force=force) as tmp:
        run = train(config, tmp / "train", seed=seed, progress=progress)
        policy = load_policy(tmp / "train" / "model.pt")
        n_val = QUICK_VALIDATION_TRIALS if quick else 60
        val_cfg = ValidationConfig(n_trials=n_val, seed=seed)
        res = run_validate(policy, tmp / "validate", val_cfg,
                           source=str(out / "train" / "model.pt"),
                           progress=progress)  # fmt: skip
        # The shipped shadow-mode CP on the same trials: what a full training gives.
        shipped_path = pretrained_policy_path("shadow")
        shipped = run_validate(load_policy(shipped_path), tmp / "validate_shipped", val_cfg,
                               source=str(shipped_path), progress=progress)  # fmt: skip
        tr = run.trainer
        budget = (f"capped at {QUICK_TRIALS} trials by `--quick`" if quick
                  else "the preset's full budget")  # fmt: skip
        training = (f"Preset `{preset}`, seed {seed}, {tr.trial} trials ({budget}), "
                    f"{run.wall_s:.0f} s; it stopped because: {run.stop_reason}.")  # fmt: skip
        meta = (tmp / "train" / "meta.json").read_text(encoding="utf-8")
        atomic_write_text(tmp / "report.md",
                          reproduce_markdown(res, shipped, training=training,
                                             shipped_name=shipped_path.name, quick=quick,
                                             train_meta=meta))  # fmt: skip
    run.out = out / "train"
    return ReproduceRun(run, res, out / "report.md", time.perf_counter() - start)


# ---------------------------------------------------------------------------- emulate


@dataclass
class EmulateRun:
    """What :func:`emulate` did; ``passed`` is the paper's gate on the final validation."""

    out: Path
    passed: bool
    acceptance: dict[str, bool]
    selection: dict[str, Any]
    wall_s: float
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def holds(self) -> dict[str, bool]:
        """Per mode, whether the emulation criteria hold (:func:`emulation_verdicts`)."""
        return dict(self.meta.get("holds", {}))


def select_emulation_model(
    out: Path,
    signature: Path,
    train_dir: Path,
    *,
    cap: int,
    n_val: int,
    seed: int,
    method: str = "calibration",
    progress: bool | None = None,
) -> dict[str, Any]:
    """Pick the CP that :func:`emulate` validates: a snapshot chosen on calibration trials.

    DQN policies keep changing from snapshot to snapshot (docs/experiments.md), so with
    ``method="calibration"`` every snapshot of the second half of training is validated on
    trials the final validation never sees (seed + :data:`SELECTION_SEED_OFFSET`) and the
    best is kept (:func:`cyberplayer.validation.select_snapshot`); ``"last"`` keeps the
    final one. Writes ``model.pt``, ``selection.csv`` and ``selection.json`` atomically and
    returns what ``selection.json`` holds.
    """
    from threadpoolctl import threadpool_limits

    from . import presets
    from .files import atomic_write_bytes, atomic_write_text, csv_text, write_json
    from .signature import load as load_signature
    from .validation import PAPER_METRICS, ValidationConfig, select_snapshot

    final = train_dir / "model.pt"
    trials = int(json.loads((train_dir / "meta.json").read_text(encoding="utf-8"))["trials"])
    snaps = {int(p.stem.split("_")[1]): p for p in (train_dir / "snapshots").glob("trial_*.pt")}
    cands = {t: p for t, p in snaps.items() if cap // 2 <= t <= trials}
    cands[trials] = final  # the final model (== its snapshot when there is one)
    order = sorted(cands)
    cal_seed = seed + SELECTION_SEED_OFFSET
    rows = []
    if method == "calibration" and len(order) > 1:
        members = presets.group("validation")
        members[-1] = replace(members[-1], signature=load_signature(signature))
        with threadpool_limits(1):
            best, scores = select_snapshot([str(cands[t]) for t in order],
                                           ValidationConfig(n_trials=n_val, seed=cal_seed),
                                           members=members,
                                           progress=progress is not False)  # fmt: skip
        chosen = order[best]
        rows = [
            {"trial": t, "n_pass": sc.n_pass, "n_checks": sc.n_checks, "min_p": sc.min_p,
             **{f"p_{k}": v for k, v in sc.p.items()}, "selected": int(i == best)}
            for i, (t, sc) in enumerate(zip(order, scores, strict=True))
        ]  # fmt: skip
        summary = (
            f"the snapshot of trial {chosen} of {trials}, selected among {len(order)} "
            f"(trials {order[0]}-{order[-1]}) on calibration trials with seeds {cal_seed}-"
            f"{cal_seed + n_val - 1}, where it passes {scores[best].n_pass} of "
            f"{scores[best].n_checks} criteria (`selection.csv`)."
        )
    else:
        chosen = trials
        summary = f"the final model of training (trial {trials})."
    columns = ["trial", "n_pass", "n_checks", "min_p", *(f"p_{k}" for k in PAPER_METRICS),
               "selected"]  # fmt: skip
    atomic_write_text(out / "selection.csv", csv_text(rows, columns))
    info = {"method": method, "trial": chosen, "calibration_seed": cal_seed,
            "n_candidates": len(order), "summary": summary}  # fmt: skip
    write_json(out / "selection.json", info)
    # Last: emulate takes an existing model.pt for a finished selection (resume).
    atomic_write_bytes(out / "model.pt", cands[chosen].read_bytes())
    say(f"selected: {summary}")
    return info


def emulate(
    inputs: Sequence[str],
    out: str | Path,
    *,
    index: int | None = None,
    agent: str | None = None,
    seed: int = 0,
    quick: bool = False,
    overrides: dict[str, Any] | None = None,
    select: str = "calibration",
    resume: bool = False,
    force: bool = False,
    progress: bool | None = None,
    argv: Sequence[str] | None = None,
    blocks: int | None = None,
    closed_loop: bool = True,
) -> EmulateRun:
    """From one person's recordings to a validated CP (``cyberplayer emulate``).

    Steps, each written atomically and skipped by ``resume`` when finished: fit the
    person's signature (``signature.npz``), train a CP to emulate VT4 carrying it
    (``train/``, the default preset with its calibrated anticipation lead, a snapshot
    every 1/20 of the trial cap), select the CP on calibration trials
    (:func:`select_emulation_model`), validate it on other trials (``validate/``), train
    the closed-loop CP (``closed_loop/``, the ``closed_loop`` preset), assess both
    against the person's VT on :data:`EMULATE_BLOCKS` blocks nobody chose on
    (``assess/``, :func:`emulation_verdicts`), draw the velocity distributions
    (``velocity.png``), and write ``report.md`` and ``meta.json``. Both CPs get actions
    scaled to the VT (:data:`SHADOW_EMULATION`, :data:`CLOSED_LOOP_EMULATION`); ``--set``
    overrides apply to both. ``closed_loop=False`` stops after the validation (no
    closed-loop CP, no assessment). A refused input leaves no folder behind.
    """
    from .agents.dqn import preset as dqn_preset
    from .files import claim_output_dir

    out = Path(out)
    over = dict(overrides or {})
    if "target_signature" in over:
        raise CyberplayerError("--set target_signature: emulate fits the signature itself")
    if select not in ("calibration", "last"):
        raise CyberplayerError(f"unknown selection {select!r}; choose calibration or last")
    if blocks is not None and (isinstance(blocks, bool) or not isinstance(blocks, int)
                               or not 1 <= blocks <= 1000):  # fmt: skip
        raise CyberplayerError(f"--blocks must be a whole number in 1..1000, got {blocks!r}")
    if not resume:
        claim_output_dir(out, force=force)
    elif not (out / "signature.npz").is_file():
        raise CyberplayerError(f"nothing to resume: {str(out)!r} holds no emulation run")
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    out = out.resolve()
    start = time.perf_counter()
    try:
        model = out / "signature.npz"
        if not model.is_file():
            fit_signature_file(inputs, model, index=index, agent=agent, seed=seed)
        cap = QUICK_TRIALS if quick else dqn_preset("default", **over).max_trials
        if quick:
            over["max_trials"] = QUICK_TRIALS
        config = dqn_preset("default", **{**SHADOW_EMULATION, **over}, target_signature=str(model))
        cl_over = {**CLOSED_LOOP_EMULATION, **over}
        if quick:
            cl_over.update(max_trials=min(QUICK_TRIALS, cl_over.get("max_trials", QUICK_TRIALS)))
        cl_over.setdefault("min_trials", min(dqn_preset("closed_loop").min_trials,
                                             cl_over.get("max_trials", 10**9)))  # fmt: skip
        cl_config = dqn_preset("closed_loop", **cl_over, target_signature=str(model))
    except BaseException:
        if created and not any(out.iterdir()):
            out.rmdir()  # refused before anything was written: leave nothing behind
        raise
    train_dir = out / "train"
    if not (train_dir / "model.pt").is_file():
        train(config, train_dir, seed=seed, resume=(train_dir / "checkpoint.npz").is_file(),
              force=True, snapshot_every=max(1, cap // 20), progress=progress)  # fmt: skip
    n_val = QUICK_VALIDATION_TRIALS if quick else 60
    chosen = out / "model.pt"
    if not chosen.is_file():
        select_emulation_model(out, model, train_dir, cap=cap, n_val=n_val, seed=seed,
                               method=select, progress=progress)  # fmt: skip
    selection = json.loads((out / "selection.json").read_text(encoding="utf-8"))
    val_dir = out / "validate"
    if not (val_dir / "summary.json").is_file():
        _validate_emulation(chosen, model, val_dir, seed=seed, n_val=n_val, progress=progress)
    if not closed_loop:  # the shadow CP alone (a sweep assesses it itself)
        run = _write_emulation_report(out, inputs, index, agent, seed, quick, over, selection,
                                      argv)  # fmt: skip
        run.wall_s = time.perf_counter() - start
        return run
    cl_dir = out / "closed_loop"
    if not (cl_dir / "model.pt").is_file():
        train(cl_config, cl_dir, seed=seed, resume=(cl_dir / "checkpoint.npz").is_file(),
              force=True, progress=progress)  # fmt: skip
    n_blocks = blocks or (QUICK_BLOCKS if quick else EMULATE_BLOCKS)
    as_dir = out / "assess"
    if not (as_dir / "summary.json").is_file():
        _assess_emulation(out, model, as_dir, seed=seed, blocks=n_blocks, trials=n_val,
                          progress=progress)  # fmt: skip
    if not (out / "velocity.png").is_file():
        _velocity_figure(inputs, index, agent, out, model, seed=seed)
    run = _write_emulation_report(out, inputs, index, agent, seed, quick, over, selection, argv)
    run.wall_s = time.perf_counter() - start
    return run


def emulation_verdicts(summary: dict[str, Any]) -> dict[str, dict[str, bool]]:
    """Per mode, the emulation criteria on an assessment's ``summary.json``: the paper's
    gate in at least :data:`GATE_FRACTION` of the blocks and each of the five metrics
    equivalent within the margin."""
    out: dict[str, dict[str, bool]] = {}
    for mode, s in summary["modes"].items():
        checks = {f"gate>={GATE_FRACTION:.0%}": s["gate_pass_fraction"] >= GATE_FRACTION}
        checks.update({f"equivalent:{k}": bool(e["equivalent"])
                       for k, e in s["equivalence"].items()})  # fmt: skip
        out[mode] = checks
    return out


def _emulation_members(signature: Path) -> list[VirtualTrainerSpec]:
    from . import presets
    from .signature import load as load_signature

    members = presets.group("validation")
    members[-1] = replace(members[-1], signature=load_signature(signature))
    return members


def _assess_emulation(
    out: Path, signature: Path, as_dir: Path, *, seed: int, blocks: int, trials: int,
    progress: bool | None,
) -> None:  # fmt: skip
    """Assess the shadow CP (``model.pt``) and the closed-loop CP (``closed_loop/``) on
    blocks the selection and the validation never saw (``assess/``)."""
    from .agents.model_io import load_policy
    from .assessment import AssessConfig

    models = {"shadow": out / "model.pt", "closed_loop": out / "closed_loop" / "model.pt"}
    run_assess({m: load_policy(p) for m, p in models.items()}, as_dir,
               AssessConfig(blocks=blocks, trials=trials, seed=seed + ASSESS_SEED_OFFSET),
               members=_emulation_members(signature),
               source={m: str(p) for m, p in models.items()}, force=True,
               progress=progress is not False)  # fmt: skip


def _velocity_figure(
    inputs: Sequence[str], index: int | None, agent: str | None, out: Path, signature: Path,
    *, seed: int,
) -> None:  # fmt: skip
    """``velocity.png`` and ``velocity.json``: the velocity distributions of the person,
    their VT and the two CPs (20 trials of the validation group, the assessment's first
    seeds) and the EMDs to the VT."""
    import numpy as np

    from .agents.model_io import load_policy
    from .files import write_json
    from .metrics import velocity_emd
    from .plots import plot_velocity_distributions
    from .signature.cli import read_inputs
    from .validation import ValidationConfig, validate_modes

    person = np.concatenate([r.velocity for r in read_inputs(list(inputs), index, agent)])
    cfg = ValidationConfig(n_trials=20, seed=seed + ASSESS_SEED_OFFSET)
    cps = {"shadow": load_policy(out / "model.pt"),
           "closed_loop": load_policy(out / "closed_loop" / "model.pt")}  # fmt: skip
    res = validate_modes(cps, cfg, tuple(cps), members=_emulation_members(signature))
    vt = res["shadow"].vt_v[:, res["shadow"].target].ravel()
    series = {"person (recording)": person, "CP, shadow mode": res["shadow"].cp_v.ravel(),
              "CP, closed loop": res["closed_loop"].cp_v.ravel()}  # fmt: skip
    emd = {k: float(velocity_emd(v, vt)) for k, v in series.items()}
    plot_velocity_distributions(
        series["CP, closed loop"],
        vt,
        out / "velocity.png",
        labels=("CP, closed loop", "VT"),
        more={k: series[k] for k in ("person (recording)", "CP, shadow mode")},
        title=f"velocity: the person, their VT and the CPs ({cfg.n_trials} trials)",
    )
    write_json(out / "velocity.json", {
        "emd_to_vt": emd, "n_trials": cfg.n_trials, "seed": cfg.seed,
        "sd": {"VT": float(np.std(vt)), **{k: float(np.std(v)) for k, v in series.items()}},
    })  # fmt: skip


def _emulation_lines(
    meta: dict[str, Any], cl_meta: dict[str, Any], assessed: dict[str, Any],
    velocity: dict[str, Any], verdicts: dict[str, dict[str, bool]], holds: dict[str, bool],
) -> list[str]:  # fmt: skip
    """The report's lines on the closed-loop CP, the assessment and the velocities."""
    return [
        f"- `closed_loop/`: the closed-loop CP (imitation of the VT's law, matched hold, "
        f"{cl_meta.get('trials')} trials).",
        f"- Actions: {_actions_words(meta)} (shadow CP), {_actions_words(cl_meta)} "
        "(closed-loop CP).",
        f"- `assess/`: {assessed['config']['blocks']} blocks of "
        f"{assessed['config']['trials']} trials per mode against the person's VT (seeds "
        f"from {assessed['config']['seed']}, apart from the selection's and the "
        f"validation's); the emulation **holds in shadow mode: "
        f"{'yes' if holds['shadow'] else 'no'}; in closed loop: "
        f"{'yes' if holds['closed_loop'] else 'no'}**.",
        "- `velocity.png`: velocity distributions of the person, their VT and both CPs; "
        "EMD to the VT: "
        + ", ".join(f"{k} {v:.3f}" for k, v in velocity["emd_to_vt"].items())
        + ".",
        "",
        "## Emulation criteria per mode",
        "",
        "| criterion | " + " | ".join(verdicts) + " |",
        "| --- | " + " | ".join("---" for _ in verdicts) + " |",
        *(
            f"| {c} | " + " | ".join(_cell(assessed, m, c, verdicts[m][c]) for m in verdicts) + " |"
            for c in next(iter(verdicts.values()))
        ),
        "",
    ]


def _actions_words(meta: dict[str, Any]) -> str:
    actions = meta.get("actions") or []
    top = f"largest {max(actions):g} units/s^2" if actions else "unknown"
    cal = meta.get("action_calibration")
    why = (f", scaled for the VT's 99th-percentile acceleration {cal['target_accel_q99']:.2f}"
           if cal else "")  # fmt: skip
    return f"the paper's nine x{(max(actions) / 4 if actions else 1):g} ({top}{why})"


def _cell(summary: dict[str, Any], mode: str, criterion: str, ok: bool) -> str:
    """One cell of the emulation table: pass/FAIL and the figure behind it."""
    s = summary["modes"][mode]
    if criterion.startswith("gate"):
        figure = f"{s['gate_pass_fraction']:.0%} of blocks"
    else:
        e = s["equivalence"][criterion.split(":", 1)[1]]
        lo, hi = e["ci90_sd"]
        figure = f"{e['diff_sd']:+.2f} [{lo:+.2f}, {hi:+.2f}] sd"
    return f"{'pass' if ok else 'FAIL'} ({figure})"


def fit_signature_file(
    inputs: Sequence[str],
    out: Path,
    *,
    index: int | None = None,
    agent: str | None = None,
    seed: int = 0,
    n_states: int | None = None,
    n_codewords: int | None = None,
    name: str | None = None,
    force: bool = False,
) -> Any:
    """Fit a motor signature to recordings (``signature fit``) and save it atomically."""
    from .signature.cli import read_inputs, save_signature
    from .signature.fit import fit_signature

    recordings = read_inputs(inputs, index, agent)
    res = fit_signature(recordings, n_states=n_states, n_codewords=n_codewords, seed=seed,
                        name=name or out.stem)  # fmt: skip
    save_signature(res.signature, out, force)
    return res


def _validate_emulation(
    model: Path, signature: Path, out: Path, *, seed: int, n_val: int, progress: bool | None
) -> None:
    from .agents.model_io import load_policy
    from .validation import ValidationConfig

    members = _emulation_members(signature)
    run_validate(load_policy(model), out, ValidationConfig(n_trials=n_val, seed=seed),
                 members=members, source=str(model), force=True,
                 progress=progress)  # fmt: skip


def _write_emulation_report(
    out: Path,
    inputs: Sequence[str],
    index: int | None,
    agent: str | None,
    seed: int,
    quick: bool,
    overrides: dict[str, Any],
    selection: dict[str, Any],
    argv: Sequence[str] | None,
) -> EmulateRun:
    from .files import atomic_write_text, provenance, write_json

    val_dir, train_dir = out / "validate", out / "train"
    summary = json.loads((val_dir / "summary.json").read_text(encoding="utf-8"))
    meta = json.loads((train_dir / "meta.json").read_text(encoding="utf-8"))
    full = (out / "assess" / "summary.json").is_file()
    lines_full: list[str] = []
    verdicts: dict[str, dict[str, bool]] = {}
    holds: dict[str, bool] = {}
    extra: dict[str, Any] = {}
    if full:
        cl_meta = json.loads((out / "closed_loop" / "meta.json").read_text(encoding="utf-8"))
        assessed = json.loads((out / "assess" / "summary.json").read_text(encoding="utf-8"))
        velocity = json.loads((out / "velocity.json").read_text(encoding="utf-8"))
        verdicts = emulation_verdicts(assessed)
        holds = {m: all(c.values()) for m, c in verdicts.items()}
        lines_full = _emulation_lines(meta, cl_meta, assessed, velocity, verdicts, holds)
        extra = {"emulation": verdicts, "holds": holds,
                 "actions": {"shadow": meta.get("actions"), "closed_loop": cl_meta.get("actions")},
                 "velocity_emd_to_vt": velocity["emd_to_vt"],
                 "files_more": {"closed_loop": "closed_loop/", "assess": "assess/",
                                "velocity": "velocity.png"}}  # fmt: skip
    checks = summary.get("acceptance", {})
    passed = bool(checks) and all(checks.values())
    cal = meta.get("lead_calibration") or {}
    lead = meta.get("target_lead")
    calibrated = (f", calibrated: the detached copy lags the VT by {cal['copy_delay']:.2f} "
                  "samples" if cal else "")  # fmt: skip
    lines = [
        "# cyberplayer emulate",
        "",
        f"Recordings: {', '.join(f'`{i}`' for i in inputs)}"
        + (f" (index {index})" if index is not None else "")
        + (f" (agent {agent})" if agent is not None else ""),
        "",
        "- `signature.npz`: the fitted motor signature (`cyberplayer signature fit`).",
        f"- `train/`: the CP (seed {seed}, {meta.get('trials')} trials, anticipation lead "
        f"{_samples(lead)}" + calibrated + ").",
        f"- `model.pt`: {selection['summary']}",
        f"- `validate/`: the paper's protocol against VT4 carrying this signature: "
        f"**{'passes' if passed else 'does not pass'}** the validation criteria.",
        *lines_full,
        "## Validation of the shadow CP (one block, the paper's gate)",
        "",
        "| check | result |",
        "| --- | --- |",
        *(f"| {k} | {'pass' if v else 'FAIL'} |" for k, v in checks.items()),
        "",
        (val_dir / "report.md").read_text(encoding="utf-8").replace("# ", "## ", 1),
    ]
    atomic_write_text(out / "report.md", "\n".join(lines) + "\n")
    info = {
        "command": "emulate", "argv": list(argv or []), "inputs": list(inputs), "index": index,
        "agent": agent, "seed": seed, "quick": quick,
        "set": [f"{k}={v}" for k, v in overrides.items() if k != "max_trials"],
        "target_lead": lead, "lead_calibration": cal or None, "selection": selection,
        "passes": passed, "acceptance": checks,
        "files": {"signature": "signature.npz", "train": "train/", "model": "model.pt",
                  "selection": "selection.csv", "validate": "validate/", "report": "report.md",
                  **extra.pop("files_more", {})},
        **extra,
        "provenance": provenance(),
    }  # fmt: skip
    write_json(out / "meta.json", info)
    return EmulateRun(out, passed, checks, selection, 0.0, info)
