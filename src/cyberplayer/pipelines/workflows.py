"""The pipelines behind the commands, as library functions that write their folders.

Each function does one command's work, writes its output folder (atomically, or as it
goes with atomic files and checkpoints for the long ones) and returns a result object;
the command line (:mod:`cyberplayer.app.cli`) only parses arguments, calls them and prints.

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

import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cyberplayer.core.errors import CyberplayerError

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from cyberplayer.evaluation.assessment import AssessConfig, AssessResult
    from cyberplayer.evaluation.observer import ObserverConfig
    from cyberplayer.evaluation.validation import ValidationConfig, ValidationResult
    from cyberplayer.game.presets import VirtualTrainerSpec
    from cyberplayer.game.simulation import SimulationResult
    from cyberplayer.learn.config import TrainingConfig
    from cyberplayer.learn.dqn import DQNTrainer, TrialLog
    from cyberplayer.policy import Policy

#: Training-trial cap and validation trials of ``--quick`` runs.
QUICK_TRIALS = 400
#: Players drawn in a simulation's trial.png (the first ones of a larger group).
PLOTTED_PLAYERS = 16
QUICK_VALIDATION_TRIALS = 20
#: Assessment blocks of ``reproduce``, and of ``reproduce --quick``; trials per block.
ASSESS_BLOCKS = 20
QUICK_ASSESS_BLOCKS = 4
ASSESS_TRIALS = 60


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
    from cyberplayer.evaluation.plots import plot_trial as draw_trial
    from cyberplayer.game.simulation import simulate
    from cyberplayer.io.files import (
        atomic_output_dir,
        check_format,
        provenance,
        write_json,
        write_table,
        write_trajectories,
    )

    check_format(fmt)
    if not 0 <= plot_trial < n_trials:
        raise CyberplayerError(f"--plot-trial must be in 0..{n_trials - 1}, got {plot_trial}")
    start = time.perf_counter()
    with atomic_output_dir(out, force=force) as tmp:
        result = simulate(
            members,
            duration_s=duration_s,
            n_trials=n_trials,
            topology=topology,
            seed=seed,
            adjacency=adjacency,
            topology_options=topology_options,
            progress=progress,
        )
        data = write_trajectories(
            tmp / "trajectories.csv",
            result.t,
            result.x,
            result.v,
            result.names,
            result.sigma_v,
            fmt=fmt,
        )
        k = plot_trial
        shown = min(len(result.names), PLOTTED_PLAYERS)
        names = (
            ", ".join(result.names)
            if shown == len(result.names)
            else (f"{shown} of {len(result.names)} players")
        )
        draw_trial(
            result.t,
            result.x[k, :shown],
            list(result.names[:shown]),
            tmp / "trial.png",
            title=f"{names}: {topology} graph, trial {k}, seed {seed}",
            graph=None if result.is_sparse else result.graphs[k],
            highlight="VT4" if "VT4" in result.names[:shown] else None,
        )
        files = {"trajectories": data.name, "plot": "trial.png"}
        if isinstance(result.graphs, tuple):  # sparse: one row per edge, not matrices in JSON
            from cyberplayer.game.sparse_graphs import degree_summary, edge_rows

            edges = ((str(k), str(i), str(j)) for k, i, j in edge_rows(result.graphs))
            graph_file = write_table(
                tmp / "graphs.csv",
                [("trial", "i", "j"), *edges],
                fmt=fmt,
                types=dict.fromkeys(("trial", "i", "j"), "int64"),
            )
            files["graphs"] = graph_file.name
            graphs_meta: object = {
                "file": graph_file.name,
                "degree": degree_summary(result.graphs),
                "edges": [int(A.nnz // 2) for A in result.graphs],
            }
        else:
            graphs_meta = result.graphs.astype(int)
        write_json(
            tmp / "meta.json",
            {
                "command": "simulate",
                "argv": list(argv or []),
                "config": result.config,
                "graphs": graphs_meta,
                "files": files,
                "wall_time_s": round(time.perf_counter() - start, 3),
                "provenance": provenance(),
            },
        )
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
    config: TrainingConfig | None,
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
    on_trial: Callable[[TrialLog], None] | None = None,
) -> TrainRun:
    """Train a cyber player into ``out`` (``cyberplayer train``).

    ``on_trial`` is called with each trial's ``training.csv`` row as it finishes (a sweep's
    search reports it to its early-stopping scheduler).

    ``tensorboard``: a folder that receives every numeric column of ``training.csv`` per
    trial as TensorBoard scalars (``train/<column>``, step = trial); on resume the events
    after the checkpoint's trial are dropped, so the curves continue exactly.

    Writes ``model.pt``, ``training.csv``, ``training_curve.png``, ``meta.json`` and an
    atomic ``checkpoint.npz`` every ``config.learner.checkpoint_every`` trials; ``resume``
    continues from that checkpoint bit for bit. ``snapshot_every`` also saves the model
    every N trials (``snapshots/trial_NNNNN.pt``). On resume ``config`` may be None (the
    checkpoint's, with the trial cap ``max_trials`` if given); a config given must equal it.
    """
    from cyberplayer.io.files import check_input_file, claimed_output_dir, remove_partials
    from cyberplayer.learn.dqn import DQNTrainer

    out = Path(out)
    ckpt = out / "checkpoint.npz"
    if tensorboard is not None:
        _check_tensorboard(Path(tensorboard))
    if resume:
        if not ckpt.is_file():
            raise CyberplayerError(f"nothing to resume: {str(ckpt)!r} not found")
        remove_partials(ckpt)  # a checkpoint cut by kill -9 left its temporary file
        trainer = DQNTrainer.from_checkpoint(ckpt, config, max_trials=max_trials)
        return _train_in(trainer, out, True, snapshot_every, progress, tensorboard, argv, on_trial)
    if config is None:
        raise CyberplayerError("a new training run needs a configuration")
    if config.game.target_signature:
        check_input_file(config.game.target_signature, "target_signature file")
    inputs = [config.game.target_signature, *config.game.group_signature_files().values()]
    if out.is_dir() and all(_stale_checkpoint(p, ckpt) for p in out.iterdir()):
        remove_partials(ckpt)  # a run killed while writing its first checkpoint: start anew
    # Stopped before its first checkpoint, a new run leaves nothing (resumable or absent).
    with claimed_output_dir(out, force=force, inputs=inputs, resume_point=ckpt.name) as work:
        from cyberplayer.learn.dqn import lead_calibration, needs_lead_calibration

        if needs_lead_calibration(config):  # memoised: here with a bar, then the trainer's
            lead_calibration(config, progress=progress)
        trainer = DQNTrainer(config, seed=seed)
        # Built beside an earlier run (--force): a failed run leaves no checkpoint of its own.
        keeps = work.resolve() == out.resolve()
        run = _train_in(trainer, work, keeps, snapshot_every, progress, tensorboard, argv, on_trial)
    run.out = out
    return run


def _stale_checkpoint(path: Path, ckpt: Path) -> bool:
    """Whether ``path`` is a temporary file of ``ckpt`` (``io.files.atomic_path``'s)."""
    return path.is_file() and path.name.startswith(f".{ckpt.name}.") and path.suffix == ".partial"


def _check_tensorboard(path: Path) -> None:
    """Refuse a ``--tensorboard`` folder that cannot be written, before any work."""
    from cyberplayer.io.files import require_writable, shown_path

    if path.exists() and not path.is_dir():
        raise CyberplayerError(f"--tensorboard {shown_path(path)} is a file, not a folder")
    require_writable(path)


def _train_in(
    trainer: DQNTrainer,
    out: Path,
    keeps_checkpoint: bool,
    snapshot_every: int,
    progress: bool | None,
    tensorboard: str | Path | None,
    argv: Sequence[str] | None,
    report: Callable[[TrialLog], None] | None = None,
) -> TrainRun:
    """Run ``trainer`` writing its files into ``out`` (:func:`train`)."""
    from threadpoolctl import threadpool_limits

    from cyberplayer.core.progress import bar as progress_bar
    from cyberplayer.io.files import atomic_write_text, csv_text
    from cyberplayer.learn.dqn import TrainingDiverged
    from cyberplayer.learn.model_io import save_model

    ckpt = out / "checkpoint.npz"
    config = trainer.config
    out.mkdir(parents=True, exist_ok=True)

    def write_log() -> None:
        rows = [lg.row(config.game.max_neighbours) for lg in trainer.logs]
        if rows:
            atomic_write_text(out / "training.csv", csv_text(rows, list(rows[0])))

    def checkpoint(tr: DQNTrainer) -> None:
        tr.save_checkpoint(ckpt)
        write_log()

    if trainer.calibration is not None:
        from cyberplayer.core.constants import DT

        cal = trainer.calibration
        say(
            f"anticipation lead {_samples(cal.lead)} ({cal.lead * DT:.2f} s): the detached copy "
            f"of the target lags it by {cal.copy_delay:.2f} samples (calibrated)"
        )
    board = _tensorboard_writer(tensorboard, trainer.trial)
    bar = progress_bar(
        config.learner.max_trials, "training", "trial", progress, initial=trainer.trial
    )

    def on_trial(lg: TrialLog) -> None:
        if board is not None:
            for key, value in lg.row(config.game.max_neighbours).items():
                if key != "trial" and isinstance(value, int | float):
                    board.add_scalar(f"train/{key}", value, lg.trial)  # training.csv's trial
        if snapshot_every and trainer.trial % snapshot_every == 0:
            snap = out / "snapshots" / f"trial_{trainer.trial:05d}.pt"
            snap.parent.mkdir(exist_ok=True)
            save_model(snap, trainer.policy(), {**trainer.metadata(), "snapshot": True})
        bar.update(1)
        bar.set_postfix(
            eps=f"{lg.epsilon:.2f}", gap=f"{lg.moving_gap:.3f}", steps_s=f"{lg.steps_per_s:.0f}"
        )
        if report is not None:
            report(lg)

    start = time.perf_counter()
    try:
        with threadpool_limits(1):  # tiny matrices: one BLAS thread is fastest (benchmarks)
            reason = trainer.train(on_trial=on_trial, checkpoint=checkpoint)
    except TrainingDiverged as exc:
        kept = (
            f"; last good checkpoint kept at {ckpt}"
            if keeps_checkpoint and ckpt.is_file()
            else ("" if keeps_checkpoint else "; the earlier run in --out is unchanged")
        )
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

    from cyberplayer.io.files import require_writable

    path = Path(folder)
    require_writable(path)
    path.mkdir(parents=True, exist_ok=True)
    # purge_step drops events of trials after the checkpoint that a resumed run replays.
    # The suffix keeps a resumed run (maybe within the same second) from overwriting a file.
    return SummaryWriter(
        str(path),
        purge_step=trial + 1 if trial else None,
        flush_secs=10,
        filename_suffix=f".{os.getpid()}.from{trial}",
    )


def _write_training_results(
    trainer: DQNTrainer, out: Path, reason: str, argv: Sequence[str] | None
) -> None:
    """``model.pt``, ``training_curve.png`` and ``meta.json`` of a finished training."""
    from cyberplayer.evaluation.plots import plot_training_curve
    from cyberplayer.io.files import provenance, write_json
    from cyberplayer.learn.model_io import save_model

    config = trainer.config
    metadata = trainer.metadata()
    metadata["stop_reason"] = reason
    metadata["command"] = "cyberplayer " + " ".join(list(argv or []) or ["train"])
    save_model(out / "model.pt", trainer.policy(), metadata)
    plot_training_curve(
        [lg.rms_vt for lg in trainer.logs],
        [lg.rms_cp for lg in trainer.logs],
        out / "training_curve.png",
        title=f"training by {config.algorithm} ({config.preset} preset, seed {trainer.seed}): "
        "RMS vs each neighbour",
        window=config.learner.stop_window,
    )
    steps_per_s = trainer.total_steps / trainer.wall_s if trainer.wall_s else float("nan")
    write_json(
        out / "meta.json",
        {
            "command": "train",
            "argv": list(argv or []),
            "algorithm": config.algorithm,
            "algorithm_description": config.describe(),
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
            "files": {
                "model": "model.pt",
                "log": "training.csv",
                "curve": "training_curve.png",
                "checkpoint": "checkpoint.npz",
            },
            "provenance": provenance(),
        },
    )


# --------------------------------------------------------------------------- validate


def policy_info(policy: Policy, source: str) -> dict[str, Any]:
    """What ``summary.json`` records about the validated policy (no weights): its
    description, where it came from, the SHA-256 of that file when it is one (the shipped
    CPs included), so that a result names exactly the model that made it, and the
    algorithm that trained it when cyberplayer did (``algorithm``, in words
    ``algorithm_description``)."""
    from cyberplayer.io.files import sha256_file
    from cyberplayer.learn.config import model_algorithm

    info = {k: v for k, v in policy.describe().items() if k not in ("weights", "biases")}
    info["source"] = source
    path = Path(source) if source else None
    info["source_sha256"] = sha256_file(path) if path is not None and path.is_file() else None
    info.setdefault("name", getattr(policy, "name", "cp"))
    found = model_algorithm(policy.metadata)
    if found is not None:
        info["algorithm"], info["algorithm_description"] = found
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
    observer: ObserverConfig | None = None,
) -> ValidationResult:
    """Validate ``policy`` and write ``metrics.csv``, ``summary.json``, ``summary.csv``,
    ``report.md``, figures.

    ``progress``: a bar on stderr (None: only on a terminal). ``fmt="parquet"``: the tables
    as ``metrics.parquet`` and ``summary.parquet``. ``observer``: also run the observer test
    on these trials (``res.observer``; ``observer.png``, a section of ``report.md`` and an
    entry of ``summary.json``)."""
    from threadpoolctl import threadpool_limits

    from cyberplayer.evaluation.report import write_validation
    from cyberplayer.evaluation.validation import ValidationConfig, validate
    from cyberplayer.io.files import atomic_output_dir, check_format

    check_format(fmt)
    if observer is not None:
        observer.check_trials((config or ValidationConfig()).n_trials)
    # One BLAS thread: two collapse when the other core is busy (and gain little here).
    with atomic_output_dir(out, force=force) as tmp, threadpool_limits(1):
        res = validate(policy, config, members=members, progress=progress)
        if observer is not None:
            from cyberplayer.evaluation.observer import from_validation, observer_test

            res.observer = observer_test(*from_validation(res), observer)
        write_validation(
            res,
            tmp,
            policy_info=policy_info(policy, source),
            extra={"argv": list(argv or []), "players": players_record(members, res.config)},
            fmt=fmt,
        )
    return res


def players_record(
    members: Sequence[VirtualTrainerSpec] | None, config: ValidationConfig | AssessConfig
) -> list[dict[str, Any]]:
    """What ``summary.json`` records of the virtual trainers a validation or an
    assessment played, target last: each one's name, role, every parameter and its
    signature (a fitted VT's own values, not only its name)."""
    specs = members if members is not None else config.to_group().vt_specs()
    return [spec.describe() for spec in specs]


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
    processes (same numbers; :func:`cyberplayer.evaluation.assessment.assess`).

    Files: ``summary.json``, ``blocks.csv``, ``trials.csv``, ``report.md`` and
    ``equivalence.png`` (:func:`cyberplayer.evaluation.report.write_assessment`).
    """
    from cyberplayer.core.progress import bar as progress_bar
    from cyberplayer.evaluation.assessment import AssessConfig, assess
    from cyberplayer.evaluation.report import write_assessment
    from cyberplayer.evaluation.validation import per_mode
    from cyberplayer.io.files import atomic_output_dir

    cfg = config or AssessConfig()
    policies = per_mode(policy, cfg.modes, "CP")
    sources = per_mode(source, cfg.modes, "source")
    with atomic_output_dir(out, force=force) as tmp:
        bar = progress_bar(cfg.blocks, "assessing", "block", None if progress else False)
        with bar:
            res = assess(
                policies,
                cfg,
                members=members,
                workers=workers,
                on_block=lambda k: bar.update(k - bar.n),
                address=address,
            )
        info = {m: policy_info(policies[m], sources[m]) for m in cfg.modes}
        run = {"workers": workers} if address is None else {"workers": None, "address": address}
        played = {"players": players_record(members, cfg)}
        extra = {"argv": list(argv or []), **run, **played}
        write_assessment(res, tmp, policy_info=info, extra=extra)
    return res


# -------------------------------------------------------------------------- reproduce


@dataclass
class ReproduceRun:
    """What :func:`reproduce` did: the training, the validation and the report's path."""

    training: TrainRun
    validation: ValidationResult
    report: Path
    wall_s: float


def reproduce_config(
    preset: str | None, overrides: Mapping[str, Any] | None, quick: bool
) -> TrainingConfig:
    """The training configuration of ``reproduce``: the preset (default: the default
    method) with the overrides; ``--quick`` caps the trials at :data:`QUICK_TRIALS` unless
    the user set ``max_trials`` (their value wins) or the preset's budget is smaller."""
    from cyberplayer.learn.config import DEFAULT_PRESET
    from cyberplayer.learn.dqn import preset as dqn_preset

    over = dict(overrides or {})
    config = dqn_preset(preset or DEFAULT_PRESET, **over)
    if quick and "max_trials" not in over and config.learner.max_trials > QUICK_TRIALS:
        config = config.replace(max_trials=QUICK_TRIALS)
    return config


def reproduce(
    out: str | Path,
    *,
    preset: str | None = None,
    seed: int = 0,
    quick: bool = False,
    overrides: dict[str, Any] | None = None,
    force: bool = False,
    progress: bool | None = None,
) -> ReproduceRun:
    """Train a CP (``out/train``; ``preset`` None: the default method), validate it in its
    own mode (``out/validate``) and assess its equivalence to VT4 (``out/assess``), the
    shipped CP of that mode beside it on the same trials (``out/validate_shipped``,
    ``out/assess_shipped``); write ``out/report.md``. ``quick``: at most
    :data:`QUICK_TRIALS` training trials, :data:`QUICK_VALIDATION_TRIALS` validation
    trials and :data:`QUICK_ASSESS_BLOCKS` assessment blocks."""
    from cyberplayer.evaluation.assessment import AssessConfig
    from cyberplayer.evaluation.report import reproduce_markdown
    from cyberplayer.evaluation.validation import ValidationConfig
    from cyberplayer.io.files import atomic_output_dir, atomic_write_text
    from cyberplayer.learn.model_io import load_policy
    from cyberplayer.policy.pretrained import pretrained_policy_path

    out = Path(out)
    config = reproduce_config(preset, overrides, quick)
    full_budget = reproduce_config(preset, overrides, False).learner.max_trials
    inputs = [config.game.target_signature, *config.game.group_signature_files().values()]
    mode = config.game.mode
    start = time.perf_counter()
    with atomic_output_dir(out, force=force, inputs=inputs) as tmp:
        run = train(config, tmp / "train", seed=seed, progress=progress)
        shipped_path = pretrained_policy_path(mode)  # what a full training gives
        policies = {
            "": load_policy(tmp / "train" / "model.pt"),
            "_shipped": load_policy(shipped_path),
        }
        sources = {"": str(out / "train" / "model.pt"), "_shipped": str(shipped_path)}
        val_cfg = ValidationConfig(
            n_trials=QUICK_VALIDATION_TRIALS if quick else 60, seed=seed, mode=mode
        )
        acfg = AssessConfig(
            blocks=QUICK_ASSESS_BLOCKS if quick else ASSESS_BLOCKS,
            trials=ASSESS_TRIALS,
            seed=seed,
            modes=(mode,),
        )
        validations = {
            k: run_validate(p, tmp / f"validate{k}", val_cfg, source=sources[k], progress=progress)
            for k, p in policies.items()
        }
        assessments = {
            k: run_assess(
                p, tmp / f"assess{k}", acfg, source=sources[k], progress=progress is not False
            ).modes[mode]
            for k, p in policies.items()
        }
        tr = run.trainer
        budget = (
            f"capped at {QUICK_TRIALS} trials by `--quick`; the full run trains {full_budget}"
            if tr.trial < full_budget and quick
            else "the full budget"
        )
        training = (
            f"Preset `{config.preset}` ({config.describe()}), seed {seed}, {tr.trial} trials "
            f"({budget}), {run.wall_s:.0f} s; it stopped because: {run.stop_reason}."
        )
        meta = (tmp / "train" / "meta.json").read_text(encoding="utf-8")
        atomic_write_text(
            tmp / "report.md",
            reproduce_markdown(
                validations[""],
                validations["_shipped"],
                assessments[""],
                assessments["_shipped"],
                training=training,
                shipped_name=shipped_path.name,
                quick=quick,
                train_meta=meta,
                assess_config=acfg,
            ),
        )
    run.out = out / "train"
    return ReproduceRun(run, validations[""], out / "report.md", time.perf_counter() - start)


# ---------------------------------------------------------------------------- emulate
