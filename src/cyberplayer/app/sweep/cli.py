"""``cyberplayer sweep``: the command line of :func:`cyberplayer.app.sweep.run_sweep`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from cyberplayer.app.argtypes import positive_int
from cyberplayer.app.commands import command_help
from cyberplayer.core import interrupts


def add_sweep_parser(sub: Any) -> None:
    """``cyberplayer sweep``."""
    p = sub.add_parser(
        "sweep",
        help=command_help("sweep"),
        description="Runs every cell of the grid of SPEC (training seeds x targets, the "
        "built-in VT4 or a person's recording, x named overrides x every combination of "
        "the [grid.set] axes' values (training, assess.* and emulate.* keys), or the points "
        "of a [search]) as a Ray task: train (or "
        "emulate for a recording), then assess. Each cell's folder --out/cells/ID is what "
        "those commands write. Writes results.csv (one row per cell), results.png, "
        "report.md, spec.toml and meta.json to --out. Without --address a private Ray runs "
        "on this machine; a cell that fails is recorded and the sweep goes on; --resume "
        "continues an interrupted sweep. With a [search] the cells are Ray Tune trials under "
        "an early-stopping scheduler (asha), its files in --out/tune.",
    )
    p.add_argument(
        "spec",
        type=Path,
        metavar="SPEC.toml",
        help="the sweep specification ([grid], [grid.set], [search], [train], [emulate], "
        "[assess]; "
        "examples/sweep.toml)",
    )
    p.add_argument("--out", type=Path, required=True, help="output folder (must not exist)")
    p.add_argument(
        "--address",
        default=None,
        metavar="ADDRESS",
        help="join a running Ray cluster: auto (the one started on this machine "
        "with ray start), HOST:PORT (the head's port) or ray://HOST:PORT (default: "
        "a private Ray on this machine)",
    )
    p.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        metavar="N",
        help="cells run at once (default: this machine's cores, or every CPU of "
        "the cluster; the results do not depend on it)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the sweep in --out: cells done or failed on their own "
        "input are kept (delete --out/cells/ID to run one again), the others run "
        "again, an interrupted training from its checkpoint",
    )
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    p.add_argument("--no-progress", action="store_true", help="hide the progress")
    p.set_defaults(func=_cmd_sweep)


def _cmd_sweep(args: argparse.Namespace) -> int:
    from cyberplayer.app.sweep import run_sweep

    try:
        res = run_sweep(
            args.spec,
            args.out,
            address=args.address,
            workers=args.workers,
            resume=args.resume,
            force=args.force,
            progress=False if args.no_progress else None,
            argv=sys.argv[1:],
        )
    except KeyboardInterrupt:
        interrupts.acknowledge()
        print(
            f"interrupted; continue with: cyberplayer sweep {args.spec} --out {args.out} --resume",
            file=sys.stderr,
        )
        return 130
    n, bad, stopped = len(res.rows), res.failed, len(res.stopped)
    halted = f", {stopped} stopped early" if stopped else ""
    print(
        f"swept {n} cells ({res.ran} run now, {n - len(bad) - stopped} done{halted}, "
        f"{len(bad)} failed) in {res.wall_s:.1f} s on {res.where} -> {res.out / 'results.csv'}"
    )
    for r in bad:
        print(f"failed: {r['cell']}: {r['error'] or r['status']}")
    return 0
