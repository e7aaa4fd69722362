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
    from cyberplayer.app.argtypes import non_negative_int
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
        "seed, versions). Every participant is checked before any fit: a recording cut "
        "short, a participant who never saw anyone or one not in the recordings is "
        "refused, and nothing is written.",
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
        metavar="fit.KEY=N",
        help="the VT search's sizes: fit.replays, fit.first_design, fit.round_design, "
        "fit.rounds (default fit-vt's: 16, 40, 20, 3); repeatable",
    )
    p.add_argument("--seed", type=non_negative_int, default=0, help="root seed (default 0)")
    p.add_argument("--force", action="store_true", help="replace an existing --out")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_cmd_analyse)


def fit_budget(items: list[str]) -> dict[str, int]:
    """``fit.KEY=N`` items as the search's sizes."""
    from cyberplayer.pipelines.study import FIT_KEYS

    out: dict[str, int] = {}
    for item in items:
        key, eq, value = item.partition("=")
        name = key.strip().removeprefix("fit.")
        if not eq or not key.strip().startswith("fit.") or name not in FIT_KEYS:
            raise CyberplayerError(
                f"--set {item!r}: expected fit.KEY=N with KEY one of {', '.join(FIT_KEYS)}"
            )
        if not value.strip().isdigit() or int(value) < 1:
            raise CyberplayerError(f"--set {item!r}: N must be a whole number >= 1")
        out[name] = int(value)
    return out


def _cmd_analyse(args: argparse.Namespace) -> int:
    from cyberplayer.pipelines.study import analyse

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
        fit_budget=fit_budget(args.overrides),
        force=args.force,
        progress=False if args.no_progress else None,
    )
    for row in result["participants"]:
        print(
            f"{row['participant']} (room {row['room']}, seat {row['seat']}): "
            f"{row['group_trials']} group trial(s); {row['page']}"
        )
    print(f"wrote {args.out}/report.md")
    return 0
