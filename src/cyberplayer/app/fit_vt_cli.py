"""The ``cyberplayer fit-vt`` command: a participant's VT from a group recording."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any


def add_fit_vt_parser(
    subparsers: Any, parser_class: type[argparse.ArgumentParser] | None = None
) -> None:
    """Add ``fit-vt`` to ``subparsers``; its ``func`` returns the exit status."""
    del parser_class
    from cyberplayer.app.argtypes import non_negative_int
    from cyberplayer.app.commands import command_help

    p = subparsers.add_parser(
        "fit-vt",
        help=command_help("fit-vt"),
        description="Fit one participant's virtual trainer from a serve recording (a room "
        "folder), a simulate output, or a plain-text log of one trial (a line per sample: "
        "the time in s, then every player's position in m; any sampling, resampled to the "
        "game's 0.03 s; every player sees every other, the others modelled by VT4): the "
        "motor signature from the trials they played alone (visibility none; else from "
        "every trial), and omega, theta_p, theta_s, "
        "theta_v from the trials in which they saw others, by the synthetic likelihood of "
        "closed-loop replays of the recorded group (docs/method.md). Each parameter gets "
        "a 90 percent interval and is flagged when the data do not identify it. Writes vt.json, "
        "signature.npz, candidates.csv and profile.png to --out. The fitted VT plays "
        "wherever a VT is named: train --target OUT/vt.json, simulate/validate/assess "
        "--vt '#i=OUT/vt.json', serve --vt-seat OUT/vt.json (OUT alone means OUT/vt.json).",
    )
    p.add_argument(
        "recording", type=Path, metavar="RECORDING", help="recording folder, or a text log"
    )
    p.add_argument(
        "--participant",
        required=True,
        help="participant id (serve), agent name or seat number",
    )
    p.add_argument("--out", type=Path, required=True, help="output folder (must not exist)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="root seed (default 0)")
    p.add_argument("--force", action="store_true", help="replace an existing --out")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=_cmd_fit_vt)


def _cmd_fit_vt(args: argparse.Namespace) -> int:
    from cyberplayer.pipelines.vt_fitting import fit_participant

    result = fit_participant(
        args.recording,
        args.participant,
        args.out,
        seed=args.seed,
        force=args.force,
        progress=False if args.no_progress else None,
    )
    for k in ("omega", "theta_p", "theta_s", "theta_v"):
        p = result[k]
        lo, hi = p["ci90"]
        flag = "" if p["identified"] else "  (not identified by these data)"
        print(f"{k}: {p['estimate']:.3f} [90% {lo:.3f}, {hi:.3f}]{flag}")
    print(f"signature from {result['signature_from']}; wrote {args.out}/vt.json")
    return 0
