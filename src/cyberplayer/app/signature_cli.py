"""The ``cyberplayer signature`` sub-command: ``fit`` and ``compare``.

``cyberplayer signature fit INPUT... --out MODEL``
    Learn a Markov-chain signature (:func:`~cyberplayer.game.signature.fit.fit_signature`)
    from one or more recordings of the same person and write it as a ``.npz`` readable
    by :func:`cyberplayer.game.signature.load` (so ``cyberplayer simulate --signature MODEL``
    uses it).
``cyberplayer signature compare A B ... --out DIR``
    Distances between the velocity (and optionally other kinematic) distributions of
    recordings and/or models: ``distances.csv``, a ``distances.png`` heat map and
    ``meta.json``.

Inputs are named ``FILE`` or ``FILE@SEL``: ``SEL`` is the 0-based recording index of a
struct-array ``.mat`` or the agent (seat number or name) of a ``trajectories.csv``;
``--index`` / ``--agent`` give a default for every input. Bad input raises
:class:`~cyberplayer.core.errors.CyberplayerError` (the main command prints ``error: ...`` and
exits with status 2) before anything is written; outputs appear atomically.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cyberplayer.app.argtypes import non_negative_int, positive_float, positive_int, seed32
from cyberplayer.app.commands import command_help
from cyberplayer.core.errors import CyberplayerError

if TYPE_CHECKING:
    from cyberplayer.game.signature.inputs import read_inputs, save_signature

__all__ = ["add_signature_parser", "read_inputs", "save_signature"]


def __getattr__(name: str) -> Any:
    """``read_inputs`` and ``save_signature`` of :mod:`cyberplayer.game.signature.inputs`,
    imported on first use (the parser is built without the signature code)."""
    if name in ("read_inputs", "save_signature"):
        from cyberplayer.game.signature import inputs

        return getattr(inputs, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


_nonneg_int = non_negative_int
_pos_int = positive_int
_pos_float = positive_float


def add_signature_parser(
    subparsers: Any, parser_class: type[argparse.ArgumentParser] | None = None
) -> None:
    """Add the ``signature`` sub-command (``fit``, ``compare``) to ``subparsers``.

    Parameters
    ----------
    subparsers
        The object returned by ``ArgumentParser.add_subparsers``.
    parser_class
        Parser class of the nested sub-commands (default: the main CLI's one-line-error
        parser, :class:`~cyberplayer.app.parsing.Parser`).
    """
    if parser_class is None:
        from cyberplayer.app.parsing import Parser

        parser_class = Parser
    from cyberplayer.game.names import FEATURES

    sig = subparsers.add_parser(
        "signature",
        help=command_help("signature"),
        description="Motor signatures from recordings: 'fit' learns a Markov-chain model of a "
        "person's velocity from their recordings; 'compare' measures the distances between the "
        "velocity distributions of recordings and models.",
    )
    sub = sig.add_subparsers(dest="signature_command", required=True, parser_class=parser_class)
    _add_fit_parser(sub)
    _add_compare_parser(sub, FEATURES)


def _add_fit_parser(sub: Any) -> None:
    fit = sub.add_parser(
        "fit",
        help="learn a Markov-chain signature (STFT codebook + discrete HMM) from recordings",
        description="Learn a Markov-chain signature from one or more recordings of the same "
        "person. INPUT: CSV with t,x[,v]; a trajectories.csv (cyberplayer simulate or a live "
        "game; FILE@AGENT or --agent); a mirror-game struct .mat (FILE@K or --index K); a "
        "recorded-signature .npz. Time stamps must be uniform and increasing (other steps "
        "than 0.03 s are resampled); NaN, positions outside [-0.5, 0.5] and recordings "
        "shorter than one 60-sample frame are refused.",
    )
    fit.add_argument("inputs", nargs="+", metavar="INPUT", help="recording file(s)")
    fit.add_argument("--out", required=True, type=Path, metavar="MODEL", help="output .npz")
    fit.add_argument(
        "--index",
        type=_nonneg_int,
        default=None,
        metavar="K",
        help="recording of a struct-array .mat, 0-based (default 0)",
    )
    fit.add_argument(
        "--agent",
        default=None,
        metavar="A",
        help="seat number (0-based) or name of the agent of a trajectories.csv",
    )
    fit.add_argument(
        "--states",
        type=_pos_int,
        default=None,
        metavar="S",
        help="hidden states (default: chosen by held-out likelihood)",
    )
    fit.add_argument(
        "--codewords",
        type=_pos_int,
        default=None,
        metavar="K",
        help="codebook size (default: chosen by held-out likelihood)",
    )
    fit.add_argument(
        "--no-equalise",
        dest="equalise",
        action="store_false",
        help="skip the spectral equalisation that gives generated motion the recordings' "
        "power spectrum (the plain codebook fit)",
    )
    fit.add_argument("--seed", type=seed32, default=0, help="k-means / Baum-Welch seed")
    fit.add_argument("--name", default=None, help="name stored in the model")
    fit.add_argument("--force", action="store_true", help="replace an existing MODEL")
    fit.set_defaults(func=_cmd_fit)


def _add_compare_parser(sub: Any, features: Any) -> None:
    cmp_ = sub.add_parser(
        "compare",
        help="distances between the velocity distributions of recordings and/or models",
        description="1-D Wasserstein distances between kinematic feature distributions of "
        "recordings and/or signature models (models generate --duration seconds). Writes "
        "distances.csv (long form: feature, a, b, distance, for every pair and feature), "
        "a distances.png heat map (the first feature) and meta.json to --out DIR.",
    )
    cmp_.add_argument(
        "inputs", nargs="+", metavar="ITEM", help="recording or model file, FILE or FILE@SEL"
    )
    cmp_.add_argument("--out", required=True, type=Path, metavar="DIR", help="output folder")
    cmp_.add_argument(
        "--feature",
        action="append",
        default=None,
        choices=features,
        help="kinematic feature (repeatable; default velocity)",
    )
    cmp_.add_argument(
        "--duration",
        type=_pos_float,
        default=180.0,
        help="seconds generated per model (default %(default)s)",
    )
    cmp_.add_argument(
        "--index",
        type=_nonneg_int,
        default=None,
        metavar="K",
        help="default recording index of struct-array .mat files",
    )
    cmp_.add_argument(
        "--agent", default=None, metavar="A", help="default agent of trajectories.csv files"
    )
    cmp_.add_argument("--seed", type=_nonneg_int, default=0, help="seed of generated motion")
    cmp_.add_argument("--force", action="store_true", help="replace an existing DIR")
    cmp_.set_defaults(func=_cmd_compare)


# -- helpers ----------------------------------------------------------------------------


# -- commands ---------------------------------------------------------------------------


def _cmd_fit(args: argparse.Namespace) -> int:
    from cyberplayer.game.signature.fit import fit_signature
    from cyberplayer.game.signature.inputs import read_inputs, save_signature, split_spec
    from cyberplayer.io.files import check_output, require_writable

    files = [split_spec(spec)[0] for spec in args.inputs]
    check_output(args.out, files, folder=False)
    require_writable(args.out.parent)
    recordings = read_inputs(args.inputs, args.index, args.agent)
    t0 = time.perf_counter()
    name = args.name or args.out.stem
    res = fit_signature(
        recordings,
        n_states=args.states,
        n_codewords=args.codewords,
        seed=args.seed,
        name=name,
        equalise=args.equalise,
    )
    save_signature(res.signature, args.out, args.force, files)
    print(
        f"fitted {name!r}: {len(recordings)} recording(s), {res.n_frames} frames, "
        f"{res.n_codewords} codewords, {res.n_states} states, "
        f"log-likelihood {res.log_likelihood:.3f}/frame, {time.perf_counter() - t0:.1f} s "
        f"-> {args.out}"
    )
    return 0


def _compare_item(spec: str, index: int | None, agent: str | None) -> Any:
    """A model (Signature) or a Recording (trials concatenated) for ``spec``."""
    import numpy as np

    from cyberplayer.game import signature as sigmod
    from cyberplayer.game.signature import _io
    from cyberplayer.game.signature.fit import Recording
    from cyberplayer.game.signature.inputs import read_input, split_spec

    path, sel = split_spec(spec)
    if path.is_file() and sel is None:
        if _io.is_npz(path) and _io.npz_kind(path) != "recorded":
            return sigmod.load(path)
        if path.suffix.lower() == ".mat" and "trained_MM" in _io.read_mat(path):
            return sigmod.load(path)
    recs = read_input(spec, index, agent)
    if len(recs) == 1:
        return recs[0]
    return Recording(
        spec,
        np.concatenate([r.position for r in recs]),
        np.concatenate([r.velocity for r in recs]),
    )


def _cmd_compare(args: argparse.Namespace) -> int:
    from cyberplayer.evaluation.plots import plot_distance_matrix
    from cyberplayer.game.signature.fit import Recording, compare_signatures
    from cyberplayer.game.signature.inputs import check_defaults
    from cyberplayer.io.files import atomic_output_dir, provenance, write_json, write_table

    if len(args.inputs) < 2:
        raise CyberplayerError("compare needs at least two recordings or models")
    check_defaults(args.inputs, args.index, args.agent)
    features = list(dict.fromkeys(args.feature or ["velocity"]))
    items = [_compare_item(s, args.index, args.agent) for s in args.inputs]
    labels: list[str] = []
    for spec in args.inputs:
        base = Path(spec).name or spec
        label = base if base not in labels else f"{base}#{len(labels)}"
        labels.append(label)
    mats = compare_signatures(items, features=features, duration_s=args.duration, seed=args.seed)
    with atomic_output_dir(args.out, force=args.force) as tmp:
        rows = [["feature", "a", "b", "distance"]]  # long form: one row per pair
        for f in features:
            for a, row in zip(labels, mats[f], strict=True):
                rows += [[f, a, b, f"{d:.6g}"] for b, d in zip(labels, row, strict=True)]
        write_table(tmp / "distances.csv", rows)
        plot_distance_matrix(
            mats[features[0]],
            labels,
            tmp / "distances.png",
            title=f"{features[0]} distribution distance (1-D Wasserstein)",
        )
        write_json(
            tmp / "meta.json",
            {
                "command": "signature compare",
                "inputs": list(args.inputs),
                "labels": labels,
                "kinds": ["recording" if isinstance(i, Recording) else "model" for i in items],
                "features": features,
                "distance": "1-D Wasserstein",
                "duration_s": args.duration,
                "seed": args.seed,
                "distances": {f: mats[f] for f in features},
                "provenance": provenance(),
            },
        )
    print(f"compared {len(items)} signatures ({', '.join(features)}) -> {args.out}")
    return 0
