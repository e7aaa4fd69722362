"""The ``cyberplayer`` command line.

Every sub-command is a thin shell over the library. Bad input gets one line on stderr,
``error: <what is wrong>``, and exit status 2; nothing is written to the output folder
unless the whole run succeeds.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

import numpy as np

from . import __version__
from .argtypes import non_negative_int, positive_float, positive_int
from .errors import CyberplayerError

if TYPE_CHECKING:
    from .policy import Policy
    from .presets import VirtualTrainerSpec
    from .signature import Signature

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"error: {self.prog}: {message}\n")


_positive_float = positive_float
_positive_int = positive_int


def _add_group_options(p: argparse.ArgumentParser) -> None:
    from .graphs import TOPOLOGIES
    from .presets import GROUPS, ROLES

    p.add_argument(
        "--preset",
        default="validation",
        help=f"group of paper VTs: {', '.join(sorted(GROUPS))} (default: validation = VT5, VT6, "
        "VT7, VT4)",
    )
    p.add_argument(
        "--members",
        default=None,
        help="explicit comma-separated VT list, e.g. 5,6,7,4 (overrides --preset)",
    )
    p.add_argument(
        "--role",
        default="joint_improviser",
        help=f"VT role: {', '.join(ROLES)} (default: %(default)s)",
    )
    p.add_argument(
        "--topology",
        default="random",
        help=f"interaction graph: {', '.join(TOPOLOGIES)} (default: random, a new graph per trial)",
    )
    p.add_argument(
        "--adjacency", type=Path, default=None, help="adjacency matrix file for --topology custom"
    )
    p.add_argument("--centre", type=int, default=None, help="centre node of a star (default 0)")
    p.add_argument("--p", type=float, default=None, help="edge probability for erdos-renyi")
    p.add_argument(
        "--matlab-signatures",
        type=Path,
        default=None,
        metavar="DIR",
        help="use the authors' Markov-chain models from DIR (trained_MM_player*.mat, "
        "codebook256.mat) instead of the built-in signatures",
    )
    p.add_argument(
        "--signature",
        action="append",
        default=[],
        metavar="[VTk=]FILE[@INDEX]",
        help="motor signature from a file for VTk (or for every VT without 'VTk='): a fitted "
        "model (.npz), a recording (.csv with t,x[,v]), an authors' trained_MM_playerK.mat, or "
        "a mirror-game struct .mat with @INDEX choosing the recording (0-based); repeatable",
    )


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="cyberplayer",
        description="Multi-agent mirror game with virtual trainers and cyber players "
        "(Lombardi, Liuzza, di Bernardo 2021).",
    )
    parser.add_argument("--version", action="version", version=f"cyberplayer {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sim = sub.add_parser(
        "simulate",
        help="simulate virtual trainers playing the group mirror game",
        description="Simulate a group of virtual trainers and write trajectories.csv, "
        "meta.json and trial.png to --out.",
    )
    _add_group_options(sim)
    sim.add_argument(
        "--duration", type=_positive_float, default=60.0, help="trial length, s (default 60)"
    )
    sim.add_argument("--trials", type=_positive_int, default=1, help="number of trials (default 1)")
    sim.add_argument("--seed", type=int, default=0, help="root random seed (default 0)")
    sim.add_argument("--out", type=Path, required=True, help="output folder (must not exist)")
    sim.add_argument("--force", action="store_true", help="replace --out if it exists")
    sim.add_argument(
        "--plot-trial", type=int, default=0, help="trial drawn in trial.png (default 0)"
    )
    sim.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    sim.set_defaults(func=_cmd_simulate)

    tr = sub.add_parser(
        "train",
        help="train a cyber player by deep Q-learning against virtual trainers",
        description="Train a cyber player (DQN) to move like the target VT4 while coordinating "
        "with its neighbours. Writes model.pt, training.csv, training_curve.png, meta.json and a "
        "checkpoint (checkpoint.npz) to --out; --resume continues an interrupted run exactly.",
    )
    tr.add_argument(
        "--preset", default="default", help="training preset: default or paper (default: default)"
    )
    tr.add_argument("--out", type=Path, required=True, help="output folder")
    tr.add_argument("--seed", type=int, default=0, help="root random seed (default 0)")
    tr.add_argument(
        "--max-trials", type=_positive_int, default=None, help="trial cap (default: the preset's)"
    )
    tr.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a configuration field, e.g. --set lr=3e-4 --set max_neighbours=4 "
        "(repeatable)",
    )
    tr.add_argument(
        "--snapshot-every",
        type=non_negative_int,
        default=0,
        metavar="N",
        help="also save the model every N trials to --out/snapshots/trial_NNNNN.pt (default: no)",
    )
    tr.add_argument("--resume", action="store_true", help="continue from --out/checkpoint.npz")
    tr.add_argument("--force", action="store_true", help="replace an existing --out")
    tr.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    tr.set_defaults(func=_cmd_train)

    va = sub.add_parser(
        "validate",
        help="validate a cyber player against the VT it emulates (paper section 4.2)",
        description="The paper's validation protocol: group VT5, VT6, VT7, VT4 (target VT4), a "
        "new random graph per trial, CP in shadow mode with 10%% random actions. Writes "
        "metrics.csv, summary.json, report.md, boxplots.png, sample_trial.png and "
        "velocity_distributions.png to --out.",
    )
    _add_group_options(va)
    va.add_argument(
        "--model",
        type=Path,
        default=None,
        help="model.pt of cyberplayer train (default: the pretrained CP shipped in the package)",
    )
    va.add_argument(
        "--matlab-qnet",
        type=Path,
        default=None,
        metavar="FILE",
        help="validate the authors' MATLAB network (Q_nn_1500trials.mat) instead",
    )
    va.add_argument("--trials", type=_positive_int, default=60, help="trials (default 60)")
    va.add_argument(
        "--duration", type=_positive_float, default=60.0, help="trial length, s (default 60)"
    )
    va.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    va.add_argument(
        "--mode", default="shadow", help="shadow (paper) or closed_loop (default shadow)"
    )
    va.add_argument(
        "--epsilon",
        type=float,
        default=0.1,
        help="probability of a random CP action (default 0.1, as the original)",
    )
    va.add_argument("--greedy", action="store_true", help="no random actions (same as --epsilon 0)")
    va.add_argument(
        "--max-neighbours",
        type=_positive_int,
        default=None,
        help="refuse a model made for another number of neighbour slots",
    )
    va.add_argument("--out", type=Path, required=True, help="output folder (must not exist)")
    va.add_argument("--force", action="store_true", help="replace --out if it exists")
    va.set_defaults(func=_cmd_validate)

    rp = sub.add_parser(
        "reproduce",
        help="train a cyber player and validate it: the paper's section 4 with one command",
        description="Train a CP with the default preset (--out/train), validate it with the "
        "paper's protocol (--out/validate) and write --out/report.md. --quick trains fewer "
        "trials and validates 20 trials, for a first look.",
    )
    rp.add_argument("--out", type=Path, required=True, help="output folder (must not exist)")
    rp.add_argument("--preset", default="default", help="training preset (default: default)")
    rp.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    rp.add_argument(
        "--quick", action="store_true", help="at most 400 training trials, 20 validation trials"
    )
    rp.add_argument("--force", action="store_true", help="replace --out if it exists")
    rp.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    rp.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="training configuration override, as for train (repeatable)")  # fmt: skip
    rp.set_defaults(func=_cmd_reproduce)

    em = sub.add_parser(
        "emulate",
        help="a cyber player that moves like a person: fit, train, validate from recordings",
        description="From one person's recordings to a validated CP: fit their motor "
        "signature (--out/signature.npz, as signature fit), train a CP to emulate VT4 "
        "carrying it (--out/train, default preset, anticipation lead calibrated for this "
        "VT), pick the training snapshot that does best on calibration trials "
        "(--out/model.pt, selection.csv), validate it against that VT with the paper's "
        "protocol on other trials (--out/validate) and write --out/report.md. Each step's "
        "files are written atomically; --resume continues an interrupted run from its last "
        "finished step or training checkpoint.",
    )
    em.add_argument(
        "inputs", nargs="+", metavar="INPUT", help="recording file(s), as for signature fit"
    )
    em.add_argument("--out", type=Path, required=True, help="output folder (must not exist)")
    em.add_argument("--index", type=non_negative_int, default=None, metavar="K",
                    help="recording of a struct-array .mat, 0-based")  # fmt: skip
    em.add_argument("--agent", default=None, metavar="A",
                    help="agent of a trajectories.csv (seat or name)")  # fmt: skip
    em.add_argument("--seed", type=non_negative_int, default=0, help="root seed (default 0)")
    em.add_argument(
        "--quick", action="store_true", help="at most 400 training trials, 20 validation trials"
    )
    em.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="training configuration override, as for train (repeatable)")  # fmt: skip
    em.add_argument(
        "--select",
        choices=("calibration", "last"),
        default="calibration",
        help="which CP to validate: the training snapshot that does best on calibration "
        "trials the final validation never sees (default), or the last one",
    )
    em.add_argument("--resume", action="store_true", help="continue an interrupted run")
    em.add_argument("--force", action="store_true", help="replace --out if it exists")
    em.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    em.set_defaults(func=_cmd_emulate)

    from .signature.cli import add_signature_parser

    add_signature_parser(sub, _Parser)

    from .live.cli import add_serve_parser

    add_serve_parser(sub, _Parser)
    return parser


def _resolve_group(args: argparse.Namespace) -> list[VirtualTrainerSpec]:
    from . import presets

    if args.role not in presets.ROLES:
        raise CyberplayerError(
            f"unknown role {args.role!r}; choose one of {', '.join(presets.ROLES)}"
        )
    if args.matlab_signatures is not None and not args.matlab_signatures.is_dir():
        raise CyberplayerError(f"signature folder {str(args.matlab_signatures)!r} not found")
    if args.members:
        ks = presets.parse_members(args.members)
    elif args.preset in presets.GROUPS:
        ks = presets.GROUPS[args.preset]
    else:
        presets.group(args.preset)  # raises the error naming the valid presets
    overrides = _parse_signature_specs(args.signature, ks)
    return [
        presets.paper_vt(
            k, role=args.role, matlab_dir=args.matlab_signatures, signature=overrides.get(k)
        )
        for k in ks
    ]


def _parse_signature_specs(specs: Sequence[str], members: Sequence[int]) -> dict[int, Signature]:
    """``[VTk=]FILE[@INDEX]`` options -> {VT number: signature} (all members without VTk=)."""
    from . import signature as sig
    from .presets import parse_vt

    out: dict[int, Signature] = {}
    for spec in specs:
        target, sep, rest = spec.partition("=")
        if not sep:
            target, rest = "", spec
        path_text, at, index_text = rest.rpartition("@")
        if not at or not index_text.isdigit():
            path_text, index = rest, None
        else:
            index = int(index_text)
        if target:
            k = parse_vt(target)
            if k not in members:
                raise CyberplayerError(f"--signature {spec!r}: VT{k} is not in the group")
            out[k] = sig.load(Path(path_text), index=index)
        else:
            out.update(dict.fromkeys(members, sig.load(Path(path_text), index=index)))
    return out


def _resolve_topology(args: argparse.Namespace, n: int) -> tuple[dict[str, object], object]:
    from . import graphs

    if args.topology not in graphs.TOPOLOGIES:
        raise CyberplayerError(
            f"unknown topology {args.topology!r}; choose one of {', '.join(graphs.TOPOLOGIES)}"
        )
    adjacency = None
    if args.topology == "custom":
        if args.adjacency is None:
            raise CyberplayerError("--topology custom needs --adjacency FILE")
        adjacency = graphs.load_adjacency(args.adjacency)
        if adjacency.shape[0] != n:
            raise CyberplayerError(
                f"adjacency matrix {str(args.adjacency)!r} has {adjacency.shape[0]} nodes but the "
                f"group has {n} players"
            )
    elif args.adjacency is not None:
        raise CyberplayerError("--adjacency is only used with --topology custom")
    opts: dict[str, object] = {}
    if args.centre is not None:
        opts["centre"] = args.centre
    if args.p is not None:
        opts["p"] = args.p
    # Validate the combination now, before any work or any file.
    graphs.Topology(name=args.topology, adjacency=adjacency, **opts)  # type: ignore[arg-type]
    return opts, adjacency


def _cmd_simulate(args: argparse.Namespace) -> int:
    from .files import atomic_output_dir, provenance, write_json, write_trajectories
    from .plots import plot_trial
    from .simulate import simulate

    agents = _resolve_group(args)
    opts, adjacency = _resolve_topology(args, len(agents))
    if not 0 <= args.plot_trial < args.trials:
        raise CyberplayerError(
            f"--plot-trial must be in 0..{args.trials - 1}, got {args.plot_trial}"
        )
    start = time.perf_counter()
    with atomic_output_dir(args.out, force=args.force) as tmp:
        result = simulate(
            agents,
            duration_s=args.duration,
            n_trials=args.trials,
            topology=args.topology,
            seed=args.seed,
            adjacency=adjacency,  # type: ignore[arg-type]
            topology_options=opts,
            progress=None if not args.no_progress else False,
        )
        write_trajectories(
            tmp / "trajectories.csv", result.t, result.x, result.v, result.names, result.sigma_v
        )
        k = args.plot_trial
        plot_trial(
            result.t,
            result.x[k],
            list(result.names),
            tmp / "trial.png",
            title=f"{', '.join(result.names)}: {args.topology} graph, trial {k}, seed {args.seed}",
            graph=result.graphs[k],
            highlight="VT4" if "VT4" in result.names else None,
        )
        meta = {
            "command": "simulate",
            "argv": sys.argv[1:],
            "config": result.config,
            "graphs": result.graphs.astype(int),
            "files": {"trajectories": "trajectories.csv", "plot": "trial.png"},
            "wall_time_s": round(time.perf_counter() - start, 3),
            "provenance": provenance(),
        }
        write_json(tmp / "meta.json", meta)
    print(
        f"simulated {args.trials} trial(s) of {args.duration:g} s with {', '.join(result.names)} "
        f"in {time.perf_counter() - start:.2f} s -> {args.out}"
    )
    return 0


def _parse_overrides(items: Sequence[str]) -> dict[str, object]:
    """``KEY=VALUE`` strings -> typed DQNConfig overrides."""
    import dataclasses

    from .agents.dqn import DQNConfig

    types = {f.name: f.type for f in dataclasses.fields(DQNConfig)}
    out: dict[str, object] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or key not in types or key == "preset":
            valid = ", ".join(k for k in types if k != "preset")
            raise CyberplayerError(f"--set {item!r}: expected KEY=VALUE with KEY one of {valid}")
        default = getattr(DQNConfig(), key)
        try:
            if isinstance(default, bool):
                if text.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(text)
                value: object = text.lower() in ("true", "1")
            elif isinstance(default, int):
                value = int(text)
            elif isinstance(default, float):
                value = float(text)
            elif isinstance(default, tuple):
                value = tuple(type(default[0])(v) for v in text.split(","))
            else:
                value = text
        except ValueError:
            raise CyberplayerError(f"--set {item!r}: {text!r} is not a valid {key}") from None
        out[key] = value
    return out


def _claim_output_dir(out: Path, *, force: bool) -> None:
    """Refuse an existing file or non-empty folder at ``out``; with ``force``, remove it."""
    import shutil

    if out.exists() and not out.is_dir():
        raise CyberplayerError(f"output path {str(out)!r} exists and is not a folder")
    if out.exists() and any(out.iterdir()):
        if not force:
            raise CyberplayerError(
                f"output folder {str(out)!r} already exists and is not empty "
                "(use --resume to continue it or --force to replace it)"
            )
        shutil.rmtree(out)


def _cmd_train(args: argparse.Namespace) -> int:
    from threadpoolctl import threadpool_limits
    from tqdm.auto import tqdm

    from .agents.dqn import DQNTrainer, TrainingDiverged, TrialLog, preset
    from .agents.model_io import save_model
    from .files import atomic_write_text, csv_text, provenance, write_json
    from .plots import plot_training_curve

    overrides = _parse_overrides(args.set)
    if args.max_trials is not None:
        overrides["max_trials"] = args.max_trials
    config = preset(args.preset, **overrides)
    out: Path = args.out
    ckpt = out / "checkpoint.npz"
    if args.resume:
        if not ckpt.is_file():
            raise CyberplayerError(f"nothing to resume: {str(ckpt)!r} not found")
        trainer = DQNTrainer.from_checkpoint(ckpt, config)
    else:
        _claim_output_dir(out, force=args.force)
        trainer = DQNTrainer(config, seed=args.seed)
    out.mkdir(parents=True, exist_ok=True)
    n_slots = config.max_neighbours

    def write_log() -> None:
        rows = [lg.row(n_slots) for lg in trainer.logs]
        if rows:
            atomic_write_text(out / "training.csv", csv_text(rows, list(rows[0])))

    def checkpoint(tr: DQNTrainer) -> None:
        tr.save_checkpoint(ckpt)
        write_log()

    if trainer.calibration is not None:
        from .constants import DT

        cal = trainer.calibration
        print(
            f"anticipation lead {_samples(cal.lead)} ({cal.lead * DT:.2f} s): the detached copy "
            f"of the target lags it by {cal.copy_delay:.2f} samples (calibrated)",
            file=sys.stderr,
        )
    bar = tqdm(total=config.max_trials, initial=trainer.trial, unit="trial", desc="training",
               disable=True if args.no_progress else None)  # fmt: skip

    def on_trial(lg: TrialLog) -> None:
        if args.snapshot_every and trainer.trial % args.snapshot_every == 0:
            snap = out / "snapshots" / f"trial_{trainer.trial:05d}.pt"
            snap.parent.mkdir(exist_ok=True)
            save_model(snap, trainer.policy(), {**trainer.metadata(), "snapshot": True})
        bar.update(1)
        bar.set_postfix(
            eps=f"{lg.epsilon:.2f}", gap=f"{lg.moving_gap:.3f}", steps_s=f"{lg.steps_per_s:.0f}"
        )

    start = time.perf_counter()
    try:
        with threadpool_limits(1):  # tiny matrices: one BLAS thread is fastest (benchmarks)
            reason = trainer.train(on_trial=on_trial, checkpoint=checkpoint)
    except TrainingDiverged as exc:
        bar.close()
        kept = f"; last good checkpoint kept at {ckpt}" if ckpt.is_file() else ""
        raise CyberplayerError(f"{exc}{kept}") from None
    except KeyboardInterrupt:
        bar.close()
        print(f"interrupted; continue with --resume (checkpoint: {ckpt})", file=sys.stderr)
        return 130
    bar.close()
    write_log()
    metadata = trainer.metadata()
    metadata["stop_reason"] = reason
    metadata["command"] = "cyberplayer " + " ".join(sys.argv[1:] or ["train"])
    save_model(out / "model.pt", trainer.policy(), metadata)
    plot_training_curve(
        [lg.rms_vt for lg in trainer.logs],
        [lg.rms_cp for lg in trainer.logs],
        out / "training_curve.png",
        title=f"DQN training ({config.preset} preset, seed {trainer.seed}): RMS vs each neighbour",
        window=config.stop_window,
    )
    steps_per_s = trainer.total_steps / trainer.wall_s if trainer.wall_s else float("nan")
    write_json(
        out / "meta.json",
        {
            "command": "train",
            "argv": sys.argv[1:],
            "config": config.to_dict(),
            "seed": trainer.seed,
            "stop_reason": reason,
            "target_lead": trainer.target_lead,
            "signature_lead": trainer.signature_lead,
            "lead_calibration": trainer.calibration.to_dict() if trainer.calibration else None,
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
    print(
        f"trained {trainer.trial} trials ({trainer.total_steps} steps, {steps_per_s:.0f} steps/s) "
        f"in {time.perf_counter() - start:.1f} s: {reason}; moving RMS gap "
        f"{trainer.logs[-1].moving_gap:.4f} -> {out / 'model.pt'}"
    )
    return 0


def _load_cp(args: argparse.Namespace) -> tuple[Policy, dict[str, object]]:
    """The policy named by --model / --matlab-qnet (default: the shipped pretrained CP)."""
    from . import load_policy, pretrained_policy_path

    if args.model is not None and args.matlab_qnet is not None:
        raise CyberplayerError("give either --model or --matlab-qnet, not both")
    if args.matlab_qnet is not None:
        if not args.matlab_qnet.is_file():
            raise CyberplayerError(f"MATLAB network {str(args.matlab_qnet)!r} not found")
        from .interop import load_matlab_qnet

        policy: Policy = load_matlab_qnet(args.matlab_qnet)
        source = str(args.matlab_qnet)
    else:
        path = args.model if args.model is not None else pretrained_policy_path()
        policy = load_policy(path, n_neighbours=args.max_neighbours)
        source = str(path)
    if args.max_neighbours is not None and policy.n_neighbours != args.max_neighbours:
        raise CyberplayerError(
            f"{source}: model has N = {policy.n_neighbours} neighbour slots, "
            f"not {args.max_neighbours}"
        )
    info = {k: v for k, v in policy.describe().items() if k not in ("weights", "biases")}
    info["source"] = source
    info.setdefault("name", getattr(policy, "name", "cp"))
    return policy, info


def _cmd_validate(args: argparse.Namespace) -> int:
    from .files import atomic_output_dir
    from .report import write_validation
    from .validation import ValidationConfig, validate

    policy, info = _load_cp(args)
    agents = _resolve_group(args)
    _resolve_topology(args, len(agents))  # the same checks as simulate
    cfg = ValidationConfig(
        n_trials=args.trials,
        duration_s=args.duration,
        seed=args.seed,
        epsilon=0.0 if args.greedy else args.epsilon,
        mode=args.mode,
        topology=args.topology,
        group=args.preset,
    )
    from threadpoolctl import threadpool_limits

    # One BLAS thread: two collapse when the other core is busy (and gain little here).
    with atomic_output_dir(args.out, force=args.force) as tmp, threadpool_limits(1):
        res = validate(policy, cfg, members=agents)
        write_validation(res, tmp, policy_info=info, extra={"argv": sys.argv[1:]})

    def mean(who: str, name: str) -> float:
        return float(np.nanmean(res.metrics[who][name]))

    n_bad = int(res.summary["rms"]["n_degenerate"])
    print(
        f"validated {info['name']} over {cfg.n_trials} trials of {cfg.duration_s:g} s in "
        f"{res.wall_time_s:.2f} s: RMS CP {mean('cp', 'rms'):.4f} vs "
        f"{res.names[res.target]} {mean('target', 'rms'):.4f}, K {mean('cp', 'max_xcov'):.3f}, "
        f"group sync {mean('cp', 'group_sync'):.3f}"
        + (f" ({n_bad} degenerate trials)" if n_bad else "")
        + f" -> {args.out}"
    )
    print(f"wall_time_s: {res.wall_time_s:.3f}")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    """Train, validate, report: every file of train and validate under one folder."""
    from .files import atomic_output_dir, atomic_write_text

    parser = _build_parser()
    start = time.perf_counter()
    with atomic_output_dir(args.out, force=args.force) as tmp:
        train_argv = ["train", "--preset", args.preset, "--out", str(tmp / "train"),
                      "--seed", str(args.seed)]  # fmt: skip
        if args.quick:
            train_argv += ["--max-trials", "400"]
        if args.no_progress:
            train_argv.append("--no-progress")
        for item in args.set:
            train_argv += ["--set", item]
        targs = parser.parse_args(train_argv)
        # The sub-commands name the temporary folder; show the final one instead.
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            status = targs.func(targs)
        print(buf.getvalue().replace(str(tmp), str(args.out)), end="", flush=True)
        if status != 0:
            raise CyberplayerError("training did not finish")
        val_argv = ["validate", "--model", str(tmp / "train" / "model.pt"), "--out",
                    str(tmp / "validate"), "--seed", str(args.seed),
                    "--trials", "20" if args.quick else "60"]  # fmt: skip
        vargs = parser.parse_args(val_argv)
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            vargs.func(vargs)
        print(buf.getvalue().replace(str(tmp), str(args.out)), end="", flush=True)
        report = (tmp / "validate" / "report.md").read_text(encoding="utf-8")
        meta = (tmp / "train" / "meta.json").read_text(encoding="utf-8")
        atomic_write_text(
            tmp / "report.md",
            "# cyberplayer reproduce\n\n"
            f"Training (`train/`, preset `{args.preset}`, seed {args.seed}"
            f"{', quick' if args.quick else ''}): see `train/training_curve.png` "
            "(paper Figure 2) and `train/meta.json`.\n\n"
            "```json\n" + meta + "```\n\n" + report.replace("# ", "## ", 1),
        )
    print(f"reproduced in {time.perf_counter() - start:.1f} s -> {args.out}/report.md")
    return 0


def _samples(n: object) -> str:
    """``"1 sample"``, ``"6 samples"``."""
    return f"{n} sample" if n == 1 else f"{n} samples"


#: Offset of the calibration trials' seed from the final validation's (no shared trials).
SELECTION_SEED_OFFSET = 100_000


def _emulate_select(
    args: argparse.Namespace, out: Path, signature: Path, train_dir: Path, cap: int, n_val: int
) -> None:
    """Pick the CP that ``emulate`` validates: a snapshot chosen on calibration trials.

    DQN policies keep changing from snapshot to snapshot (docs/experiments.md), so with
    ``--select calibration`` every snapshot of the second half of training is validated on
    trials the final validation never sees (seed + 100000) and the best is kept
    (:func:`cyberplayer.validation.select_snapshot`); ``--select last`` keeps the final one.
    Writes ``model.pt``, ``selection.csv`` and ``selection.json`` atomically.
    """
    import json
    from dataclasses import replace

    from threadpoolctl import threadpool_limits

    from . import presets
    from .files import atomic_write_bytes, atomic_write_text, csv_text, write_json
    from .signature import load as load_signature
    from .validation import PAPER_METRICS, ValidationConfig, select_snapshot

    final = train_dir / "model.pt"
    trials = int(json.loads((train_dir / "meta.json").read_text(encoding="utf-8"))["trials"])
    snaps = {int(p.stem.split("_")[1]): p for p in (train_dir / "snapshots").glob("trial_*.pt")}
    cands = {t: p for t, p in snaps.items() if t >= cap // 2 and t <= trials}
    cands[trials] = final  # the final model (== its snapshot when there is one)
    order = sorted(cands)
    seed = args.seed + SELECTION_SEED_OFFSET
    rows = []
    if args.select == "calibration" and len(order) > 1:
        members = presets.group("validation")
        members[-1] = replace(members[-1], signature=load_signature(signature))
        cfg = ValidationConfig(n_trials=n_val, seed=seed)
        with threadpool_limits(1):
            best, scores = select_snapshot([str(cands[t]) for t in order], cfg, members=members,
                                           progress=not args.no_progress)  # fmt: skip
        chosen_trial = order[best]
        rows = [
            {"trial": t, "n_pass": sc.n_pass, "n_checks": sc.n_checks, "min_p": sc.min_p,
             **{f"p_{k}": v for k, v in sc.p.items()}, "selected": int(i == best)}
            for i, (t, sc) in enumerate(zip(order, scores, strict=True))
        ]  # fmt: skip
        summary = (
            f"the snapshot of trial {chosen_trial} of {trials}, selected among {len(order)} "
            f"(trials {order[0]}-{order[-1]}) on calibration trials with seeds {seed}-"
            f"{seed + n_val - 1}, where it passes {scores[best].n_pass} of "
            f"{scores[best].n_checks} criteria (`selection.csv`)."
        )
    else:
        chosen_trial = trials
        summary = f"the final model of training (trial {trials})."
    columns = ["trial", "n_pass", "n_checks", "min_p", *(f"p_{k}" for k in PAPER_METRICS),
               "selected"]  # fmt: skip
    atomic_write_text(out / "selection.csv", csv_text(rows, columns))
    info = {"method": args.select, "trial": chosen_trial, "calibration_seed": seed,
            "n_candidates": len(order), "summary": summary}  # fmt: skip
    write_json(out / "selection.json", info)
    # Last: emulate takes an existing model.pt for a finished selection (--resume).
    atomic_write_bytes(out / "model.pt", cands[chosen_trial].read_bytes())
    print(f"selected: {summary}")


def _cmd_emulate(args: argparse.Namespace) -> int:
    """Fit a person's signature, train a CP to emulate a VT carrying it, validate it."""
    import json

    from .files import atomic_write_text, provenance, write_json

    out: Path = args.out
    if any(item.partition("=")[0].strip().replace("-", "_") == "target_signature"
           for item in args.set):  # fmt: skip
        raise CyberplayerError("--set target_signature: emulate fits the signature itself")
    if not args.resume:
        _claim_output_dir(out, force=args.force)
    elif not out.is_dir():
        raise CyberplayerError(f"nothing to resume: {str(out)!r} not found")
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    out = out.resolve()
    parser = _build_parser()
    start = time.perf_counter()

    def run(argv: list[str]) -> None:
        try:
            sub_args = parser.parse_args(argv)
            status = sub_args.func(sub_args)
        except (CyberplayerError, SystemExit):
            if created and not any(out.iterdir()):
                out.rmdir()  # refused before anything was written: leave nothing behind
            raise
        if status != 0:
            raise CyberplayerError(f"{argv[0]} did not finish (exit status {status})")

    model = out / "signature.npz"
    if not model.is_file():
        fit = ["signature", "fit", *args.inputs, "--out", str(model), "--seed", str(args.seed)]
        fit += ["--index", str(args.index)] if args.index is not None else []
        fit += ["--agent", args.agent] if args.agent is not None else []
        run(fit)
    from .agents.dqn import preset

    cap = 400 if args.quick else preset("default", **_parse_overrides(args.set)).max_trials
    every = max(1, cap // 20)
    train_dir = out / "train"
    if not (train_dir / "model.pt").is_file():
        train = ["train", "--out", str(train_dir), "--seed", str(args.seed),
                 "--set", f"target_signature={model}", "--snapshot-every", str(every)]  # fmt: skip
        if (train_dir / "checkpoint.npz").is_file():
            train.append("--resume")
        elif train_dir.exists():
            train.append("--force")
        train += ["--max-trials", "400"] if args.quick else []
        train += ["--no-progress"] if args.no_progress else []
        for item in args.set:
            train += ["--set", item]
        run(train)
    n_val = 20 if args.quick else 60
    chosen = out / "model.pt"
    if not chosen.is_file():
        _emulate_select(args, out, model, train_dir, cap, n_val)
    selection = json.loads((out / "selection.json").read_text(encoding="utf-8"))
    val_dir = out / "validate"
    if not (val_dir / "summary.json").is_file():
        run(["validate", "--model", str(chosen), "--signature",
             f"VT4={model}", "--out", str(val_dir), "--seed", str(args.seed),
             "--trials", str(n_val), "--force"])  # fmt: skip
    summary = json.loads((val_dir / "summary.json").read_text(encoding="utf-8"))
    meta = json.loads((train_dir / "meta.json").read_text(encoding="utf-8"))
    checks = summary.get("acceptance", {})
    passed = bool(checks) and all(checks.values())
    cal = meta.get("lead_calibration") or {}
    lead = meta.get("target_lead")
    calibrated = (
        f", calibrated: the detached copy lags the VT by {cal['copy_delay']:.2f} samples"
        if cal
        else ""
    )
    lines = [
        "# cyberplayer emulate",
        "",
        f"Recordings: {', '.join(f'`{i}`' for i in args.inputs)}"
        + (f" (index {args.index})" if args.index is not None else "")
        + (f" (agent {args.agent})" if args.agent is not None else ""),
        "",
        "- `signature.npz`: the fitted motor signature (`cyberplayer signature fit`).",
        f"- `train/`: the CP (seed {args.seed}, {meta.get('trials')} trials, anticipation lead "
        f"{_samples(lead)}" + calibrated + ").",
        f"- `model.pt`: {selection['summary']}",
        f"- `validate/`: the paper's protocol against VT4 carrying this signature: "
        f"**{'passes' if passed else 'does not pass'}** the validation criteria.",
        "",
        "| check | result |",
        "| --- | --- |",
        *(f"| {k} | {'pass' if v else 'FAIL'} |" for k, v in checks.items()),
        "",
        (val_dir / "report.md").read_text(encoding="utf-8").replace("# ", "## ", 1),
    ]
    atomic_write_text(out / "report.md", "\n".join(lines) + "\n")
    write_json(
        out / "meta.json",
        {
            "command": "emulate",
            "argv": sys.argv[1:],
            "inputs": list(args.inputs),
            "index": args.index,
            "agent": args.agent,
            "seed": args.seed,
            "quick": args.quick,
            "set": list(args.set),
            "target_lead": lead,
            "lead_calibration": cal or None,
            "selection": selection,
            "passes": passed,
            "acceptance": checks,
            "files": {
                "signature": "signature.npz",
                "train": "train/",
                "model": "model.pt",
                "selection": "selection.csv",
                "validate": "validate/",
                "report": "report.md",
            },
            "provenance": provenance(),
        },
    )
    verdict = "passes" if passed else "does not pass"
    print(
        f"emulated in {time.perf_counter() - start:.1f} s: the CP {verdict} the validation "
        f"criteria against the person's VT -> {out / 'report.md'}"
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``cyberplayer`` command; returns the exit status."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except CyberplayerError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into e.g. `head`: not an error of the run
        sys.stderr.close()
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
