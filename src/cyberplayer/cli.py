"""The ``cyberplayer`` command line.

Every sub-command is a thin shell over the library. Bad input gets one line on stderr,
``error: <what is wrong>``, and exit status 2; nothing is written to the output folder
unless the whole run succeeds.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, NoReturn

import numpy as np

from . import __version__
from .errors import CyberplayerError

if TYPE_CHECKING:
    from .presets import VirtualTrainerSpec
    from .signature import Signature

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"error: {self.prog}: {message}\n")


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not np.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {text}")
    return value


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
    from .io import atomic_output_dir, provenance, write_json, write_trajectories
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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
