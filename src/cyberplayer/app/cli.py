"""The ``cyberplayer`` command line.

Every sub-command parses its arguments and calls a library function of
:mod:`cyberplayer.pipelines.workflows` (or :mod:`cyberplayer.app.signature_cli`,
:mod:`cyberplayer.app.live.cli`), then prints a one-line summary. Bad input gets one line on
stderr, ``error: <what is wrong>``, and exit status 2; nothing is written to the output
folder unless the whole run succeeds.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cyberplayer.app.argtypes import (
    DeprecatedFlag,
    duration,
    non_negative_int,
    positive_float,
    positive_int,
    training_preset,
)
from cyberplayer.app.commands import command_help
from cyberplayer.app.parsing import Parser, add_config_option
from cyberplayer.core import interrupts
from cyberplayer.core.constants import MODES, RANDOM_ACTIONS
from cyberplayer.core.errors import CyberplayerError

if TYPE_CHECKING:
    from cyberplayer.game.group import Group
    from cyberplayer.game.presets import VirtualTrainerSpec
    from cyberplayer.policy import Policy

# ------------------------------------------------------------------- shared options


def _add_group_options(p: argparse.ArgumentParser) -> None:
    from cyberplayer.game.names import GROUPS, ROLES, TOPOLOGIES

    # --preset: this flag's name until 0.2 (now a training preset's flag), kept for one
    # version. Added first, so that --group is the flag configuration files name.
    p.add_argument(
        "--preset",
        dest="group",
        action=DeprecatedFlag,
        new="--group",
        default=argparse.SUPPRESS,  # the default is --group's
        help=argparse.SUPPRESS,
    )
    p.add_argument(
        "--group",
        default="validation",
        help=f"group of paper VTs: {', '.join(sorted(GROUPS))} (default: validation "
        "= VT5, VT6, VT7, VT4)",
    )
    p.add_argument(
        "--members",
        default=None,
        help="explicit comma-separated VT list, e.g. 5,6,7,4; VTk*N is N copies, "
        "e.g. 1*500,4*500 (overrides --group)",
    )
    p.add_argument(
        "--role", default="joint_improviser", choices=ROLES, help="VT role (default: %(default)s)"
    )
    p.add_argument(
        "--topology",
        default="random",
        choices=TOPOLOGIES,
        help="interaction graph (default: random, a new graph per trial)",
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
        metavar="[VTk=|#i=]FILE[@INDEX]",
        help="motor signature from a file for every copy of VTk, for the i-th "
        "member alone with '#i=' (1-based), or for every VT without either: "
        "a fitted model (.npz), a recording (.csv with t,x[,v]), an authors' "
        "trained_MM_playerK.mat, or a mirror-game struct .mat with @INDEX choosing "
        "the recording (0-based); repeatable",
    )
    p.add_argument(
        "--vt",
        action="append",
        default=[],
        metavar="VTk=|#i=FILE",
        help="a fitted VT (the vt.json that fit-vt writes, or its folder) for every copy "
        "of VTk, or for the i-th member alone with '#i=' (1-based): its parameters and its "
        "signature (beside the file) replace the member's, after any --signature; "
        "repeatable",
    )


def _add_out(p: argparse.ArgumentParser, what: str = "output folder (must not exist)") -> None:
    p.add_argument("--out", type=Path, required=True, help=what)
    p.add_argument("--force", action="store_true", help="replace --out if it exists")


def _add_set(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a training configuration field, e.g. --set lr=3e-4 --set "
        "max_neighbours=4 --set algorithm=dqn (repeatable)",
    )


def _add_format(p: argparse.ArgumentParser, tables: str) -> None:
    from cyberplayer.io.files import TABLE_FORMATS

    p.add_argument(
        "--format",
        default="csv",
        choices=TABLE_FORMATS,
        help=f"file format of {tables}: csv, or parquet (the same columns and "
        "types, smaller and faster to read) (default csv)",
    )


def _progress(args: argparse.Namespace) -> bool | None:
    """``--no-progress`` -> False; otherwise None (a bar only on a terminal)."""
    return False if getattr(args, "no_progress", False) else None


def group_from_args(args: argparse.Namespace) -> Group:
    """The one :class:`~cyberplayer.game.group.Group` of a command's group options
    (``--preset`` / ``--members`` / ``--role`` / ``--topology`` / ``--adjacency`` /
    ``--centre`` / ``--p`` / ``--signature`` / ``--matlab-signatures``), checked before any
    work."""
    from cyberplayer.game.group import Group

    return Group.from_options(vars(args))


def resolve_group(args: argparse.Namespace) -> list[VirtualTrainerSpec]:
    """The VTs named by the group options (:func:`group_from_args`), signatures loaded."""
    return group_from_args(args).vt_specs()


def resolve_topology(args: argparse.Namespace, n: int) -> tuple[dict[str, object], Any]:
    """``--topology`` and its options, checked before any work: (options, adjacency).

    Deprecated: use ``group_from_args(args).topology_options()``."""
    group = group_from_args(args)
    if len(group) != n:
        raise CyberplayerError(f"the group has {len(group)} players, not {n}")
    return group.topology_options()


# ---------------------------------------------------------------------- simulate


def add_simulate_parser(sub: Any) -> None:
    """``cyberplayer simulate``."""
    p = sub.add_parser(
        "simulate",
        help=command_help("simulate"),
        description="Simulate a group of virtual trainers and write "
        "trajectories.csv, meta.json and trial.png to --out.",
    )
    _add_group_options(p)
    p.add_argument("--duration", type=duration, default=60.0, help="trial length, s (default 60)")
    p.add_argument("--trials", type=positive_int, default=1, help="number of trials (default 1)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="root random seed (default 0)")
    _add_out(p)
    _add_format(p, "the trajectories (trajectories.csv or .parquet)")
    p.add_argument("--plot-trial", type=int, default=0, help="trial drawn in trial.png (default 0)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_cmd_simulate)


def _group_words(names: Sequence[str], *, listed: int = 8) -> str:
    """``VT5, VT6, VT7, VT4`` for a small group; ``1000 players (143 VT1, 143 VT2, ...)``
    for a large one (a one-line summary never prints every member)."""
    if len(names) <= listed:
        return ", ".join(names)
    from collections import Counter

    counts = ", ".join(f"{c} {name}" for name, c in Counter(names).most_common())
    return f"{len(names)} players ({counts})"


def _cmd_simulate(args: argparse.Namespace) -> int:
    import time

    from cyberplayer.pipelines.workflows import run_simulate

    group = group_from_args(args)
    members = group.vt_specs()
    opts, adjacency = group.topology_options()
    start = time.perf_counter()
    res = run_simulate(
        members,
        args.out,
        duration_s=args.duration,
        n_trials=args.trials,
        topology=args.topology,
        seed=args.seed,
        adjacency=adjacency,
        topology_options=opts,
        plot_trial=args.plot_trial,
        force=args.force,
        progress=_progress(args),
        fmt=args.format,
        argv=sys.argv[1:],
    )
    print(
        f"simulated {args.trials} trial(s) of {args.duration:g} s with {_group_words(res.names)}"
        f" in {time.perf_counter() - start:.2f} s -> {args.out}"
    )
    return 0


# ------------------------------------------------------------------------- train


def _wrapped(text: str) -> str:
    """A description for a parser whose epilog is laid out by hand (raw formatting)."""
    import textwrap

    return textwrap.fill(text, 88)


def _presets_epilog() -> str:
    """The training presets, one paragraph each, for ``train --help``."""
    import textwrap

    from cyberplayer.learn.preset_names import PRESET_ALGORITHMS, PRESET_HELP

    lines = ["training presets (--preset; algorithm in brackets):"]
    for name, text in PRESET_HELP.items():
        head = f"  {name} [{PRESET_ALGORITHMS[name]}]: "
        lines += textwrap.wrap(text, 88, initial_indent=head, subsequent_indent="    ")
    return "\n".join(lines)


def _add_training_preset(p: argparse.ArgumentParser) -> None:
    from cyberplayer.learn.preset_names import DEFAULT_PRESET, PRESET_ALGORITHMS

    p.add_argument(
        "--preset",
        type=training_preset,
        default=DEFAULT_PRESET,
        help=f"training preset: {', '.join(PRESET_ALGORITHMS)} (default: {DEFAULT_PRESET}; "
        "see below)",
    )


def add_train_parser(sub: Any) -> None:
    """``cyberplayer train``."""
    p = sub.add_parser(
        "train",
        help=command_help("train"),
        description=_wrapped(
            "Train a cyber player (a Q-network) to move like the target VT4 while "
            "coordinating with its neighbours. The default learns by imitation of VT4's "
            "control law at the states the CP visits (algorithm imitation, preset "
            "closed_loop); the paper's deep Q-learning is --preset paper (algorithm dqn). "
            "The model's metadata records the algorithm. Writes model.pt, training.csv, "
            "training_curve.png, meta.json and a checkpoint (checkpoint.npz) to --out; "
            "--resume continues an interrupted run exactly."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=_presets_epilog(),
    )
    _add_training_preset(p)
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--seed", type=non_negative_int, default=0, help="root random seed (default 0)")
    p.add_argument(
        "--max-trials", type=positive_int, default=None, help="trial cap (default: the preset's)"
    )
    _add_set(p)
    p.add_argument(
        "--snapshot-every",
        type=non_negative_int,
        default=0,
        metavar="N",
        help="also save the model every N trials to --out/snapshots/trial_NNNNN.pt (default: no)",
    )
    p.add_argument("--resume", action="store_true", help="continue from --out/checkpoint.npz")
    p.add_argument("--force", action="store_true", help="replace an existing --out")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.add_argument(
        "--tensorboard",
        type=Path,
        default=None,
        metavar="DIR",
        help="also write the per-trial figures of training.csv as TensorBoard "
        "scalars to DIR (tensorboard --logdir DIR)",
    )
    t = p.add_argument_group(
        "a CP for any target (--target: calibrate, train, assess; --preset is then the mode's)"
    )
    t.add_argument(
        "--target",
        default=None,
        metavar="VTk|vt.json|SIG.npz|FILE[@K]",
        help="whom the CP emulates: a paper VT (VT1..VT7), a fitted VT (the vt.json of "
        "fit-vt, or its folder: its parameters and signature, in VT4's seat), or VT4's law "
        "with the signature of a fitted .npz or a recording; the run calibrates the imitated law's "
        "constants on calibration seeds (calibration.csv), trains, assesses the CP on "
        "fresh seeds beside the target's own law and writes report.md (its first "
        "sentence: equivalent or not)",
    )
    t.add_argument(
        "--group",
        default=None,
        metavar="MEMBERS",
        help="with --target: the group it trains and is assessed in, a members list or "
        "group preset holding the target (the CP takes its seat); default: the paper's "
        "group of four holding the target (VT1-VT3: training = 1,2,3,4; VT4-VT7 and "
        "files: validation = 5,6,7,4)",
    )
    t.add_argument(
        "--group-sizes",
        default=None,
        metavar="4,7,16",
        help="with --target, closed loop: one CP with a slot for every neighbour of the "
        "largest size, trained over the paper's groups of these sizes (4: the group of "
        "four; 7: all seven VTs; 16: the six others twice or three times), the gain "
        "calibrated per size, assessed in every size (--out/assess/N/)",
    )
    t.add_argument(
        "--mode",
        default=None,
        choices=("closed_loop", "shadow", "both"),
        help="with --target: closed_loop (the CP in the target's seat, as with people), "
        "shadow (the paper's protocol) or both (--out/closed_loop/ and --out/shadow/) "
        "(default closed_loop)",
    )
    t.add_argument(
        "--blocks",
        type=int,
        default=None,
        help="with --target: assessment blocks of 60 trials on fresh seeds (default 10)",
    )
    t.add_argument(
        "--calibration-blocks",
        type=int,
        default=None,
        help="with --target: calibration blocks per candidate (default 3)",
    )
    t.add_argument(
        "--workers",
        type=positive_int,
        default=2,
        help="with --target: processes of the calibration and assessment (default 2; "
        "the result does not depend on it)",
    )
    p.set_defaults(func=_cmd_train, preset=None)  # None: the default preset, or --target's


def _cmd_train_target(args: argparse.Namespace) -> int:
    from cyberplayer.learn.dqn import parse_overrides
    from cyberplayer.pipelines.calibration import CALIBRATION_BLOCKS
    from cyberplayer.pipelines.target import TARGET_BLOCKS, parse_group_sizes, train_target

    for flag in ("resume", "snapshot_every", "tensorboard", "max_trials"):
        if getattr(args, flag):
            raise CyberplayerError(f"--{flag.replace('_', '-')} does not go with --target")
    if args.preset is not None:
        raise CyberplayerError("--preset does not go with --target (use --mode)")
    run = train_target(
        args.target,
        args.out,
        group=args.group,
        mode=args.mode or "closed_loop",
        seed=args.seed,
        blocks=TARGET_BLOCKS if args.blocks is None else args.blocks,
        calibration_blocks=(
            CALIBRATION_BLOCKS if args.calibration_blocks is None else args.calibration_blocks
        ),
        overrides=parse_overrides(args.set),
        workers=args.workers,
        force=args.force,
        progress=_progress(args),
        argv=sys.argv[1:],
        group_sizes=None if args.group_sizes is None else parse_group_sizes(args.group_sizes),
    )
    for mode, r in run.runs.items():
        print(
            f"{mode}: {'equivalent' if r.equivalent else 'NOT equivalent'} to "
            f"{run.target.name} in {r.members or run.members} (largest |90% CI bound| "
            f"{r.largest_bound:.2f} sd), gate {r.cp.gate_pass_fraction:.0%} vs the target's "
            f"law {r.law.gate_pass_fraction:.0%} -> {r.out / 'report.md'}"
        )
    print(f"wall_time_s: {run.wall_s:.1f}")
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from cyberplayer.learn.config import DEFAULT_PRESET
    from cyberplayer.learn.dqn import parse_overrides, preset
    from cyberplayer.pipelines.workflows import train

    if args.target is not None:
        return _cmd_train_target(args)
    for flag in ("group", "group_sizes", "mode", "blocks", "calibration_blocks"):
        if getattr(args, flag) is not None:
            raise CyberplayerError(f"--{flag.replace('_', '-')} needs --target")
    args.preset = args.preset or DEFAULT_PRESET

    overrides = parse_overrides(args.set)
    if args.max_trials is not None:
        overrides["max_trials"] = args.max_trials
    # On --resume the checkpoint's configuration (and trial cap) holds unless --set is given.
    config = None if args.resume and not args.set else preset(args.preset, **overrides)
    try:
        run = train(
            config,
            args.out,
            seed=args.seed,
            resume=args.resume,
            force=args.force,
            max_trials=args.max_trials,
            snapshot_every=args.snapshot_every,
            progress=_progress(args),
            tensorboard=args.tensorboard,
            argv=sys.argv[1:],
        )
    except KeyboardInterrupt:
        interrupts.acknowledge()
        ck = args.out / "checkpoint.npz"
        msg = (
            f"continue with --resume (checkpoint: {ck})"
            if ck.is_file()
            else "no checkpoint yet (nothing kept)"
        )
        print(f"interrupted; {msg}", file=sys.stderr)
        return 130
    tr = run.trainer
    print(
        f"trained {tr.trial} trials ({tr.total_steps} steps, {run.steps_per_s:.0f} steps/s) "
        f"in {run.wall_s:.1f} s: {run.stop_reason}; moving RMS gap "
        f"{tr.logs[-1].moving_gap:.4f} -> {args.out / 'model.pt'}"
    )
    return 0


# ---------------------------------------------------------------------- validate


def add_validate_parser(sub: Any) -> None:
    """``cyberplayer validate``."""
    p = sub.add_parser(
        "validate",
        help=command_help("validate"),
        description="The paper's validation protocol: group VT5, VT6, VT7, VT4 (target VT4), a "
        "new random graph per trial, CP in shadow mode with 10% random actions. Writes "
        "metrics.csv, summary.json, summary.csv and comparison.csv (its figures as tidy "
        "tables), report.md, "
        "boxplots.png, sample_trial.png and velocity_distributions.png to --out.",
    )
    _add_group_options(p)
    _add_cp_options(p, "the shipped CP made for --mode")
    p.add_argument("--trials", type=positive_int, default=60, help="trials (default 60)")
    p.add_argument("--duration", type=duration, default=60.0, help="trial length, s (default 60)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="root seed (default 0)")
    p.add_argument(
        "--mode",
        default=None,
        choices=MODES,
        help="shadow (the paper's protocol) or closed_loop (the CP in VT4's seat, as "
        "in play with people); without --model the shipped CP made for that mode is "
        "validated (default shadow, or the mode a --model of train --target was made for)",
    )
    p.add_argument(
        "--epsilon",
        type=float,
        default=0.1,
        help="probability of a random CP action (default 0.1, as the original)",
    )
    p.add_argument("--greedy", action="store_true", help="no random actions (same as --epsilon 0)")
    _add_random_actions(p)
    p.add_argument(
        "--observer",
        action="store_true",
        help="also run the observer test on these trials: can a classifier tell the CP's "
        "positions from the target's (window and trial AUC with 90%% CI at 33 and 13 Hz, "
        "sanity rows; observer.png, report.md, summary.json)",
    )
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    _add_out(p)
    _add_format(p, "the tables (metrics and summary, .csv or .parquet)")
    p.set_defaults(func=_cmd_validate, group=None)  # None: validation, or a model's own


def _add_random_actions(p: argparse.ArgumentParser) -> None:
    """``--random-actions paper|own``: the magnitudes of the CP's random actions."""
    p.add_argument(
        "--random-actions",
        choices=RANDOM_ACTIONS,
        default="paper",
        help="magnitudes of the random actions: paper (default; the paper's nine "
        "accelerations, -4..4 units/s^2, whatever the CP's action scale) or own (the CP's "
        "own action set, action_scale times the paper's); identical for a CP of scale 1",
    )


def _add_cp_options(p: argparse.ArgumentParser, default: str) -> None:
    """``--model``, ``--matlab-qnet``, ``--policy`` and ``--max-neighbours`` (read by
    :func:`load_cp`)."""
    p.add_argument(
        "--model",
        type=Path,
        default=None,
        help=f"model.pt of cyberplayer train (default: {default})",
    )
    p.add_argument(
        "--matlab-qnet",
        type=Path,
        default=None,
        metavar="FILE",
        help="the authors' MATLAB network (Q_nn_1500trials.mat) instead",
    )
    p.add_argument(
        "--policy",
        default=None,
        metavar="MODULE:ATTR",
        help="any cyber player instead: an object implementing "
        "cyberplayer.policy.Policy, or a zero-argument factory of one, in a module "
        "importable from here, e.g. sb3_policy:make_policy",
    )
    p.add_argument(
        "--max-neighbours",
        type=positive_int,
        default=None,
        help="refuse a model made for another number of neighbour slots",
    )
    _add_trust_unhashed(p)


def _add_trust_unhashed(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--trust-unhashed",
        action="store_true",
        help="load a model.pt without a content hash (written before version 0.3); "
        "refused otherwise, since such a file could hold any weights",
    )


def load_cp(args: argparse.Namespace, mode: str = "shadow") -> tuple[Policy, str]:
    """The policy named by --model / --matlab-qnet / --policy (default: the shipped CP for
    ``mode``)."""
    from cyberplayer.learn.model_io import load_policy
    from cyberplayer.policy.pretrained import pretrained_policy_path

    if args.model is not None and args.matlab_qnet is not None:
        raise CyberplayerError("give either --model or --matlab-qnet, not both")
    if args.policy is not None:
        if args.model is not None or args.matlab_qnet is not None:
            raise CyberplayerError("give either --policy or --model/--matlab-qnet, not both")
        from cyberplayer.policy import policy_from_spec

        policy: Policy = policy_from_spec(args.policy)
        source = args.policy
        # assess sends the policy to worker processes or Ray tasks
        if getattr(args, "workers", 1) > 1 or getattr(args, "address", None):
            import pickle

            try:
                pickle.dumps(policy)
            except Exception as exc:
                why = f"{type(exc).__name__}: {exc}".splitlines()[0]
                raise CyberplayerError(
                    f"{source}: the policy cannot be sent to worker "
                    f"processes ({why}); use --workers 1"
                ) from None
    elif args.matlab_qnet is not None:
        if not args.matlab_qnet.is_file():
            raise CyberplayerError(f"MATLAB network {str(args.matlab_qnet)!r} not found")
        from cyberplayer.policy.interop import load_matlab_qnet

        policy = load_matlab_qnet(args.matlab_qnet)
        source = str(args.matlab_qnet)
    else:
        path = args.model if args.model is not None else pretrained_policy_path(mode)
        policy = load_policy(path, trust_unhashed=args.trust_unhashed)
        source = str(path)
    if args.max_neighbours is not None and policy.max_neighbours != args.max_neighbours:
        raise CyberplayerError(
            f"{source}: model has N = {policy.max_neighbours} neighbour "
            f"slots, not {args.max_neighbours}"
        )
    return policy, source


def _own_modes(
    args: argparse.Namespace, policy: Policy | None, default: tuple[str, ...]
) -> tuple[str, ...]:
    """The mode a ``train --target`` model was made for (its metadata's ``mode``), when
    ``--model`` names one; else ``default``."""
    mode = (policy.metadata or {}).get("mode") if policy is not None else None
    return (mode,) if args.model is not None and mode in MODES else default


def _own_group(args: argparse.Namespace, policy: Policy) -> None:
    """Without ``--group``/``--members``, a ``--model`` of ``train --target`` plays in its
    own group (its metadata's ``group``), its target carrying the signature it was trained
    with unless ``--signature`` is given, and the fitted VT it was trained to emulate
    (``config.target_vt``) unless ``--vt`` is given; both looked for beside the model
    when their recorded paths are gone (a folder moved or written atomically)."""
    from cyberplayer.learn.model_io import trained_signature_file, trained_target_vt

    meta = policy.metadata or {}
    own = meta.get("group")
    if args.model is None or not isinstance(own, str) or args.members or args.group:
        return
    args.members = own
    signature = (meta.get("config") or {}).get("target_signature")
    found = trained_signature_file(meta, args.model) if signature else None
    signature = str(found) if found is not None else signature  # a moved folder's own
    if signature and not args.signature:
        args.signature = [f"#{len(own.split(','))}={signature}"]
    fitted = trained_target_vt(meta, args.model)
    if fitted and not getattr(args, "vt", None):
        args.vt = [f"#{len(own.split(','))}={fitted}"]


def _cmd_validate(args: argparse.Namespace) -> int:
    import numpy as np

    from cyberplayer.evaluation.observer import ObserverConfig
    from cyberplayer.evaluation.validation import ValidationConfig
    from cyberplayer.pipelines.workflows import run_validate

    policy, source = load_cp(args, args.mode or "shadow")
    args.mode = args.mode or _own_modes(args, policy, ("shadow",))[0]
    _own_group(args, policy)
    args.group = args.group or "validation"
    group = group_from_args(args)
    members = group.vt_specs()
    cfg = ValidationConfig(
        n_trials=args.trials,
        duration_s=args.duration,
        seed=args.seed,
        epsilon=0.0 if args.greedy else args.epsilon,
        random_actions=args.random_actions,
        mode=args.mode,
        group=args.members or args.group,
        **group.graph_options(),
    )
    res = run_validate(
        policy,
        args.out,
        cfg,
        members=members,
        source=source,
        force=args.force,
        progress=_progress(args),
        fmt=args.format,
        argv=sys.argv[1:],
        observer=ObserverConfig(seed=args.seed) if args.observer else None,
    )

    def mean(who: str, name: str) -> float:
        return float(np.nanmean(res.metrics[who][name]))

    n_bad = int(res.summary["rms"]["n_degenerate"])
    name = getattr(policy, "name", "cp")
    print(
        f"validated {name} ({source}) in {cfg.mode} mode over {cfg.n_trials} trials of "
        f"{cfg.duration_s:g} s in "
        f"{res.wall_time_s:.2f} s: RMS CP {mean('cp', 'rms'):.4f} vs "
        f"{res.names[res.target]} {mean('target', 'rms'):.4f}, K {mean('cp', 'max_xcov'):.3f}, "
        f"group sync {mean('cp', 'group_sync'):.3f}"
        + (f" ({n_bad} degenerate trials)" if n_bad else "")
        + f" -> {args.out}"
    )
    if res.observer is not None:
        print(_observer_line(cfg.mode, res.observer))
    print(f"wall_time_s: {res.wall_time_s:.3f}")
    return 0


def _observer_line(mode: str, res: Any) -> str:
    """One line of the observer test: the CP's window AUC with its CI at each rate."""
    cells = []
    for rate in res.config.rates:
        r = res.rows[f"cp@{rate:.0f}Hz"]
        cells.append(
            f"{rate:.0f} Hz {r.window_auc:.2f} [{r.window_ci[0]:.2f}, {r.window_ci[1]:.2f}]"
        )
    self_row = res.rows[f"self@{res.config.rates[0]:.0f}Hz"]
    return (
        f"{mode}: observer window AUC "
        + ", ".join(cells)
        + f" (target vs itself {self_row.window_auc:.2f}; {res.wall_time_s:.1f} s)"
    )


# ------------------------------------------------------------------------ assess


def add_assess_parser(sub: Any) -> None:
    """``cyberplayer assess``."""
    p = sub.add_parser(
        "assess",
        help=command_help("assess"),
        description="Runs --blocks validations of the paper's protocol (--trials trials each, "
        "block j on seeds SEED + j * TRIALS) per mode; per block the paper's gate, pooled over "
        "every paired trial the mean CP - target difference of each paper metric in target sd "
        "units with its 90% CI and an equivalence verdict (two one-sided tests against "
        "+-MARGIN sd). Without --model each mode assesses the shipped CP made for it. Writes "
        "summary.json, summary.csv, comparison.csv, blocks.csv, trials.csv, report.md and "
        "equivalence.png to "
        "--out.",
    )
    _add_group_options(p)
    _add_cp_options(p, "the shipped CP of each mode; a model given is used in every mode")
    p.add_argument("--blocks", type=positive_int, default=20, help="seed blocks (default 20)")
    p.add_argument("--trials", type=positive_int, default=60, help="trials per block (default 60)")
    p.add_argument("--duration", type=duration, default=60.0, help="trial length, s (default 60)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="first seed (default 0)")
    p.add_argument(
        "--modes",
        default=None,
        help="comma-separated modes (default: shadow,closed_loop, or the mode a --model of "
        "train --target was made for)",
    )
    p.add_argument(
        "--margin",
        type=positive_float,
        default=0.2,
        help="equivalence margin, target sd units (default 0.2)",
    )
    p.add_argument(
        "--epsilon", type=float, default=0.1, help="probability of a random CP action (default 0.1)"
    )
    _add_random_actions(p)
    p.add_argument(
        "--workers",
        type=positive_int,
        default=2,
        help="processes (default 2; the result does not depend on it)",
    )
    p.add_argument(
        "--address",
        default=None,
        metavar="ADDRESS",
        help="validate the blocks as tasks of a running Ray cluster instead of "
        "--workers processes: auto (the one started on this machine with ray "
        "start), HOST:PORT or ray://HOST:PORT; same result",
    )
    p.add_argument(
        "--observer",
        type=non_negative_int,
        nargs="?",
        const=1,
        default=0,
        metavar="BLOCKS",
        help="also run the observer test per mode on the trials of the first BLOCKS blocks "
        "(default without the flag: 0, none; --observer alone: 1 block): can a classifier "
        "tell the CP's positions from the target's (window and trial AUC with 90%% CI at 33 "
        "and 13 Hz, sanity rows; observer.png, report.md, summary.json)",
    )
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    _add_out(p)
    p.set_defaults(func=_cmd_assess, group=None)  # None: validation, or a model's own


def _cmd_assess(args: argparse.Namespace) -> int:
    from cyberplayer.evaluation.assessment import AssessConfig
    from cyberplayer.pipelines.workflows import run_assess

    if args.modes is None:
        first = load_cp(args)[0] if args.model is not None else None
        modes = _own_modes(args, first, MODES)
        if first is not None:
            _own_group(args, first)
    else:
        modes = tuple(m.strip() for m in args.modes.split(",") if m.strip())
        if args.model is not None:
            _own_group(args, load_cp(args)[0])
    args.group = args.group or "validation"
    group = group_from_args(args)
    members = group.vt_specs()
    cfg = AssessConfig(
        blocks=args.blocks,
        trials=args.trials,
        duration_s=args.duration,
        seed=args.seed,
        modes=modes,
        margin=args.margin,
        epsilon=args.epsilon,
        random_actions=args.random_actions,
        group=args.members or args.group,
        observer_blocks=args.observer,
        **group.graph_options(),
    )
    loaded = {m: load_cp(args, m) for m in cfg.modes}
    # The group-size rules are validate's (docs/lab/group-size.md), applied by every block: a
    # group of at least N + 1, random graphs redrawn until the target has at most N
    # neighbours, a fixed graph with more refused.
    res = run_assess(
        {m: p for m, (p, _) in loaded.items()},
        args.out,
        cfg,
        members=members,
        source={m: s for m, (_, s) in loaded.items()},
        workers=args.workers,
        force=args.force,
        progress=not args.no_progress,
        argv=sys.argv[1:],
        address=args.address,
    )
    for mode, ma in res.modes.items():
        eq = ", ".join(
            f"{k} {e.diff_sd:+.2f} [{e.ci90_sd[0]:+.2f}, {e.ci90_sd[1]:+.2f}]"
            f"{'' if e.equivalent else '*'}"
            for k, e in ma.equivalence.items()
        )
        print(
            f"{mode} ({loaded[mode][1]}): gate {ma.gate_pass_fraction:.0%} of "
            f"{len(ma.blocks)} blocks; equivalent {'yes' if ma.all_equivalent else 'NO'} "
            f"(CP - {res.target_name} in sd, 90% CI, * outside +-{cfg.margin:g}): {eq}"
        )
        if mode in res.observer:
            print(_observer_line(mode, res.observer[mode]))
    print(f"wall_time_s: {res.wall_time_s:.3f} -> {args.out}")
    return 0


# --------------------------------------------------------------------- reproduce


def add_reproduce_parser(sub: Any) -> None:
    """``cyberplayer reproduce``."""
    p = sub.add_parser(
        "reproduce",
        help=command_help("reproduce"),
        description=_wrapped(
            "Train a CP with the default method (--out/train: imitation of VT4's law, "
            "closed loop), validate it with the paper's protocol in its mode "
            "(--out/validate), assess its equivalence to VT4 (--out/assess) beside the "
            "shipped CP's (--out/*_shipped) and write --out/report.md. --quick trains at "
            "most 400 trials, validates 20 trials and assesses 4 blocks, for a first look."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=_presets_epilog(),
    )
    _add_out(p)
    _add_training_preset(p)
    p.add_argument("--seed", type=non_negative_int, default=0, help="root seed (default 0)")
    p.add_argument(
        "--quick",
        action="store_true",
        help="at most 400 training trials, 20 validation trials, 4 assessment blocks",
    )
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    _add_set(p)
    p.set_defaults(func=_cmd_reproduce)


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from cyberplayer.learn.dqn import parse_overrides
    from cyberplayer.pipelines.workflows import reproduce

    run = reproduce(
        args.out,
        preset=args.preset,
        seed=args.seed,
        quick=args.quick,
        overrides=parse_overrides(args.set),
        force=args.force,
        progress=_progress(args),
    )
    tr = run.training.trainer
    print(
        f"trained {tr.trial} trials in {run.training.wall_s:.1f} s: "
        f"{run.training.stop_reason} -> {args.out / 'train' / 'model.pt'}"
    )
    print(f"validated over {run.validation.config.n_trials} trials -> {args.out / 'validate'}")
    print(f"reproduced in {run.wall_s:.1f} s -> {run.report}")
    return 0


# ----------------------------------------------------------------------- emulate


def add_emulate_parser(sub: Any) -> None:
    """``cyberplayer emulate``."""
    p = sub.add_parser(
        "emulate",
        help=command_help("emulate"),
        description="From one person's recordings to a validated CP: fit their motor "
        "signature (--out/signature.npz, as signature fit), train a CP to emulate VT4 "
        "carrying it (--out/train, the dqn_signature preset, anticipation lead calibrated "
        "for this VT), pick the training snapshot that does best on calibration trials "
        "(--out/model.pt, selection.csv), validate it against that VT with the paper's "
        "protocol on other trials (--out/validate), train a closed-loop CP (--out/closed_loop; "
        "its signature gain chosen among up to three on calibration blocks, --out/gain), "
        "assess both against that VT on 20 blocks of 60 trials nobody chose on (--out/assess: "
        "gate in >= 60% of blocks, all five metrics equivalent within +-0.2 sd), draw "
        "--out/velocity.png and write --out/report.md. Each step's "
        "files are written atomically; --resume continues an interrupted run from its last "
        "finished step or training checkpoint.",
    )
    p.add_argument(
        "inputs", nargs="+", metavar="INPUT", help="recording file(s), as for signature fit"
    )
    p.add_argument("--out", type=Path, required=True, help="output folder (must not exist)")
    p.add_argument(
        "--index",
        type=non_negative_int,
        default=None,
        metavar="K",
        help="recording of a struct-array .mat, 0-based",
    )
    p.add_argument(
        "--agent", default=None, metavar="A", help="agent of a trajectories.csv (seat or name)"
    )
    p.add_argument("--seed", type=non_negative_int, default=0, help="root seed (default 0)")
    p.add_argument(
        "--quick",
        action="store_true",
        help="at most 400 training trials, 20 validation trials, 4 assessment blocks",
    )
    _add_set(p)
    p.add_argument(
        "--select",
        choices=("calibration", "last"),
        default="calibration",
        help="which CP to validate: the training snapshot that does best on "
        "calibration trials the final validation never sees (default), or the last "
        "one",
    )
    p.add_argument(
        "--blocks",
        type=positive_int,
        default=None,
        help="assessment blocks per mode (default 20; --quick: 2)",
    )
    p.add_argument(
        "--shadow-only",
        action="store_true",
        help="stop after the shadow CP's validation: no closed-loop CP, no "
        "assessment (what a sweep cell runs before its own assess stage)",
    )
    p.add_argument(
        "--no-gain-calibration",
        action="store_true",
        help="train the closed-loop CP at the preset's signature gain instead of "
        "choosing it on calibration blocks (also implied by --set "
        "imitation_signature_gain=G)",
    )
    p.add_argument(
        "--gain-blocks",
        type=positive_int,
        default=None,
        help="calibration blocks of 60 trials per candidate gain (default 5; --quick: 1)",
    )
    p.add_argument("--resume", action="store_true", help="continue an interrupted run")
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    p.set_defaults(func=_cmd_emulate)


def _cmd_emulate(args: argparse.Namespace) -> int:
    from cyberplayer.learn.dqn import parse_overrides
    from cyberplayer.pipelines.emulation import emulate

    run = emulate(
        args.inputs,
        args.out,
        index=args.index,
        agent=args.agent,
        seed=args.seed,
        quick=args.quick,
        overrides=parse_overrides(args.set),
        select=args.select,
        resume=args.resume,
        force=args.force,
        progress=_progress(args),
        argv=sys.argv[1:],
        blocks=args.blocks,
        closed_loop=not args.shadow_only,
        gain_calibration=not args.no_gain_calibration,
        gain_blocks=args.gain_blocks,
    )
    verdict = "passes" if run.passed else "does not pass"
    holds = ", ".join(f"{m} {'yes' if ok else 'no'}" for m, ok in run.holds.items())
    also = f"; the emulation criteria hold ({holds})" if holds else ""
    print(
        f"emulated in {run.wall_s:.1f} s: the CP {verdict} the validation criteria against "
        f"the person's VT{also} -> {run.out / 'report.md'}"
    )
    return 0


# ------------------------------------------------------------------------ export


def add_export_parser(sub: Any) -> None:
    """``cyberplayer export``."""
    p = sub.add_parser(
        "export",
        help=command_help("export"),
        description="Writes the Q-function of MODEL (a model.pt of cyberplayer train, or the "
        "authors' .mat network) with its input scaling folded in: input 'obs' (batch, 4N "
        "[+ 1]) raw observations, output 'q' (batch, 9) Q-values, any batch size. The file "
        "records the model's content hash, the actions and the input names. For a browser "
        "(ONNX Runtime Web): --format onnx --dtype float32 --signature-samples FILE "
        "(docs/browser.md).",
    )
    p.add_argument("model", type=Path, metavar="MODEL", help="model.pt (or .mat) to export")
    p.add_argument(
        "--format",
        default="onnx",
        choices=("onnx", "torchscript"),
        help="onnx (any ONNX runtime) or torchscript (torch.jit.load); default onnx",
    )
    p.add_argument(
        "--dtype",
        default="float64",
        choices=("float64", "float32"),
        help="precision of weights and input (default float64: the Q-values of "
        "the NumPy policy to ~1e-15; float32: to ~3e-5, the same greedy actions, and the "
        "one ONNX Runtime Web runs: the browser route, docs/browser.md)",
    )
    p.add_argument("--out", type=Path, required=True, metavar="FILE", help="file to write")
    p.add_argument(
        "--force", action="store_true", help="replace --out (and --signature-samples) if it exists"
    )
    p.add_argument(
        "--signature-samples",
        type=Path,
        metavar="FILE",
        help="also write precomputed draws of the CP's signature input (its target's "
        "velocity series, units/s, every 0.03 s) as JSON, for a client that cannot draw "
        "them (docs/browser.md); only for a CP with a signature input",
    )
    p.add_argument(
        "--signature-from",
        type=Path,
        metavar="SIGFILE",
        help="signature file to draw from (as signature fit writes; default: the signature "
        "the CP was trained to emulate, else the built-in signature of the target VT4)",
    )
    p.add_argument(
        "--signature-trials",
        type=positive_int,
        default=8,
        metavar="K",
        help="number of draws in --signature-samples (default 8)",
    )
    p.add_argument(
        "--signature-duration",
        type=positive_float,
        default=60.0,
        metavar="SECONDS",
        help="length of each draw (default 60 s: 2010 samples)",
    )
    p.add_argument("--seed", type=non_negative_int, default=0, help="seed of the draws (default 0)")
    _add_trust_unhashed(p)
    p.set_defaults(func=_cmd_export)


def _signature_samples_for(args: argparse.Namespace) -> dict[str, Any]:
    """The ``--signature-samples`` document, every check done before anything is written."""
    from cyberplayer.io.files import check_output
    from cyberplayer.learn.model_io import load_policy
    from cyberplayer.learn.signature_samples import signature_samples

    path: Path = args.signature_samples
    inputs = [args.model, args.signature_from]
    check_output(path, inputs, folder=False, option="--signature-samples")  # no device node
    if path.resolve() == Path(args.out).resolve():
        raise CyberplayerError("--signature-samples must name another file than --out")
    if path.is_dir() or (path.exists() and not args.force):
        raise CyberplayerError(
            f"output {str(path)!r} already exists"
            + (" and is a folder" if path.is_dir() else " (use --force to replace it)")
        )
    policy = load_policy(args.model, trust_unhashed=args.trust_unhashed)
    if not policy.signature_inputs:
        raise CyberplayerError(
            f"{args.model}: this CP has no signature input, so --signature-samples has "
            "nothing to give it"
        )
    if args.signature_from is not None:
        from cyberplayer.game.signature import load

        signature = load(args.signature_from)
    else:  # the signature the CP was trained to emulate, else the built-in VT4's
        from cyberplayer.game.presets import TARGET_VT, paper_vt
        from cyberplayer.learn.model_io import trained_target_signature

        metadata = getattr(policy, "metadata", {})
        trained = trained_target_signature(metadata, args.model)
        signature = trained if trained is not None else paper_vt(TARGET_VT).signature
    return signature_samples(
        signature, args.signature_trials, args.signature_duration, args.seed, policy.signature_lead
    )


def _cmd_export(args: argparse.Namespace) -> int:
    from cyberplayer.io.files import require_writable
    from cyberplayer.learn.export import export_model

    samples = None
    if args.signature_samples is not None:
        require_writable(args.signature_samples.parent)
        samples = _signature_samples_for(args)
    elif args.signature_from is not None:
        raise CyberplayerError("--signature-from needs --signature-samples FILE")
    res = export_model(
        args.model,
        args.out,
        args.format,
        dtype=args.dtype,
        force=args.force,
        trust_unhashed=args.trust_unhashed,
    )
    err = (
        "not checked (onnxruntime not installed)"
        if res.max_abs_error is None
        else (f"max |Q - q_values| {res.max_abs_error:.1e} on 1000 random observations")
    )
    print(f"exported {args.model} as {args.format} ({args.dtype}; {err}) -> {args.out}")
    if samples is not None:
        from cyberplayer.learn.signature_samples import write_signature_samples

        path: Path = args.signature_samples
        path.parent.mkdir(parents=True, exist_ok=True)
        write_signature_samples(path, samples)
        n = len(samples["velocity"])
        print(
            f"signature samples: {n} draws of {samples['signature']}, "
            f"{samples['duration_s']:g} s each, lead {samples['lead']} -> {path}"
        )
    return 0


# ---------------------------------------------------------------------- the parser


def add_commands(sub: Any) -> None:
    """The single commands (each runs one pipeline; the commands of this module in
    :data:`~cyberplayer.app.commands.COMMANDS`, in its order) on a sub-command action."""
    from cyberplayer.app.commands import COMMANDS

    for entry in COMMANDS.values():
        module, _, function = entry.adder.partition(":")
        if module == __name__:
            globals()[function](sub)


def commands_parser() -> argparse.ArgumentParser:
    """A parser of the single commands alone, for a sweep cell to record the command each
    of its stages runs exactly as ``cyberplayer`` would parse it."""
    parser = Parser(prog="cyberplayer")
    add_commands(parser.add_subparsers(dest="command", required=True, parser_class=Parser))
    add_config_option(parser)
    return parser
