"""The ``cyberplayer study`` command: ``analyse``, a study's recordings per participant."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from cyberplayer.core.errors import CyberplayerError


def add_study_parser(
    subparsers: Any, parser_class: type[argparse.ArgumentParser] | None = None
) -> None:
    """Add ``study`` (with ``analyse``) to ``subparsers``; its ``func`` returns the exit
    status."""
    if parser_class is None:
        from cyberplayer.app.parsing import Parser

        parser_class = Parser
    from cyberplayer.app.argtypes import non_negative_int, positive_int
    from cyberplayer.app.commands import command_help

    study = subparsers.add_parser(
        "study",
        help=command_help("study"),
        description="A study's recordings, per participant: 'analyse' fits each "
        "participant's VT and measures their recorded play.",
    )
    sub = study.add_subparsers(dest="study_command", required=True, parser_class=parser_class)
    p = sub.add_parser(
        "analyse",
        help="per participant: the fitted VT, the five metrics per recorded trial, a report",
        description="For every participant of RECORDINGS (serve room folders, or pilot "
        "folders holding them; --participants to choose): the signature and the VT, fitted "
        "as fit-vt fits them, in --out/participants/<id>/ (vt.json, signature.npz, "
        "candidates.csv, profile.png); the paper's five metrics of each group trial they "
        "played, their recorded motion against the recorded mean of the dots they saw, in "
        "--out/recorded_metrics.csv; a page per participant (participants/<id>/report.md: "
        "the VT with its 90 percent intervals, the metrics per condition, one trial as a "
        "figure) and --out/report.md, one row per participant, with study.json (options, "
        "seed, versions, time per stage). With --cp, also a closed-loop CP per participant "
        "(train --target on the fitted vt.json, in participants/<id>/cp/), its "
        "assessment against the fitted VT, and the CP played greedily in the participant's "
        "seat of each recorded group trial of at least 10 s against the recorded "
        "neighbours' VTs (cp_in_seat.csv: the five metrics, CP - recorded, with 90 "
        "percent intervals over the trials) on the pages. Every participant is checked "
        "before any fit: a recording cut short, a participant who never saw anyone or one "
        "not in the recordings is refused, and nothing is written.",
    )
    p.add_argument(
        "recordings",
        type=Path,
        nargs="+",
        metavar="RECORDINGS",
        help="serve room folders or pilot output folders",
    )
    p.add_argument("--out", type=Path, required=True, help="output folder (must not exist)")
    p.add_argument(
        "--participants",
        default=None,
        help="participant ids, comma-separated (default: every participant recorded)",
    )
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="the VT search's sizes: fit.replays, fit.first_design, fit.round_design, "
        "fit.rounds (default fit-vt's: 16, 40, 20, 3); with --cp, the sizes of train "
        "--target's calibration and assessment: cp.blocks, cp.calibration_blocks (default "
        "10 and train's), cp.trials, cp.duration (per block, default 60 and 60 s), "
        "cp.replays (the CP's plays in the participant's seat per recorded trial, default "
        "10), and any "
        "key of train's --set as train.KEY=VALUE; repeatable",
    )
    p.add_argument(
        "--cp",
        action="store_true",
        help="also train a closed-loop CP per participant (train --target on the fitted "
        "vt.json, in participants/<id>/cp/) and add its assessment against the fitted VT "
        "to the pages (slow at the default sizes: see --set)",
    )
    p.add_argument(
        "--workers",
        type=positive_int,
        default=1,
        help="processes fitting participants at once (default 1; the results do not depend on it)",
    )
    p.add_argument("--seed", type=non_negative_int, default=0, help="root seed (default 0)")
    p.add_argument("--force", action="store_true", help="replace an existing --out")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_cmd_analyse)


def split_sets(items: list[str]) -> tuple[dict[str, int], dict[str, float], list[str]]:
    """``--set`` items: the fit's sizes (``fit.KEY=N``), the CP's (``cp.KEY=N``) and
    ``train``'s own ``KEY=VALUE`` items (``train.KEY=VALUE``)."""
    from cyberplayer.pipelines.study import CP_KEYS, FIT_KEYS

    fit: dict[str, int] = {}
    cp: dict[str, float] = {}
    train: list[str] = []
    for item in items:
        key, eq, value = item.partition("=")
        scope, dot, name = key.strip().partition(".")
        if eq and dot and scope == "train":
            train.append(f"{name}={value}")
            continue
        keys = {"fit": FIT_KEYS, "cp": CP_KEYS}.get(scope, ())
        if not eq or not dot or name not in keys:
            raise CyberplayerError(
                f"--set {item!r}: expected fit.KEY=N (KEY one of {', '.join(FIT_KEYS)}), "
                f"cp.KEY=N (one of {', '.join(CP_KEYS)}) or train.KEY=VALUE"
            )
        try:
            number = float(value) if name == "duration" else int(value)
        except ValueError:
            number = 0
        if not number >= 1:
            raise CyberplayerError(f"--set {item!r}: N must be a number >= 1")
        if scope == "fit":
            fit[name] = int(number)
        else:
            cp[name] = number
    return fit, cp, train


def _cmd_analyse(args: argparse.Namespace) -> int:
    from cyberplayer.learn.config import parse_overrides
    from cyberplayer.pipelines.study import analyse

    fit, cp_sizes, train = split_sets(args.overrides)
    wanted = None
    if args.participants is not None:
        wanted = [p for p in (s.strip() for s in args.participants.split(",")) if p]
        if not wanted:
            raise CyberplayerError("--participants: give at least one participant id")
    result = analyse(
        args.recordings,
        args.out,
        participants=wanted,
        seed=args.seed,
        fit_budget=fit,
        cp=args.cp,
        cp_sizes=cp_sizes,
        train_overrides=parse_overrides(train) if train else None,
        workers=args.workers,
        force=args.force,
        progress=False if args.no_progress else None,
    )
    for row in result["participants"]:
        print(
            f"{row['participant']} (room {row['room']}, seat {row['seat']}): "
            f"{row['group_trials']} group trial(s); {row['page']}"
            + (
                ""
                if "cp_equivalent" not in row
                else f"; no CP ({row['cp_failed']})"
                if "cp_failed" in row
                else f"; CP {'' if row['cp_equivalent'] else 'not '}equivalent to the VT"
            )
        )
    print(f"wrote {args.out}/report.md")
    return 0
