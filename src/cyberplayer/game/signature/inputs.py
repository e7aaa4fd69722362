"""Recordings named on the command line (``FILE[@SEL]``: recording ``K`` of a struct-array
``.mat``, agent ``NAME`` of a trajectories table) and fitted signatures saved atomically."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from cyberplayer.core.errors import CyberplayerError, is_decimal


def split_spec(spec: str) -> tuple[Path, str | None]:
    """``FILE@SEL`` -> (FILE, SEL); a path that exists as written is taken whole."""
    if Path(spec).exists():
        return Path(spec), None
    path_text, at, sel = spec.rpartition("@")
    if at and path_text and sel:
        return Path(path_text), sel
    return Path(spec), None


def read_input(spec: str, index: int | None, agent: str | None) -> list[Any]:
    from cyberplayer.game.signature.fit import read_recordings

    path, sel = split_spec(spec)
    if not path.is_file():
        raise CyberplayerError(f"input file {str(path)!r} not found")
    is_mat = path.suffix.lower() == ".mat"
    if sel is not None:
        if is_mat:
            if not is_decimal(sel):
                raise CyberplayerError(f"{spec}: recording index must be a whole number >= 0")
            index, agent = int(sel), None
        else:
            agent, index = sel, None
    else:
        if not is_mat:
            index = None
        if path.suffix.lower() not in (".csv", ".txt", ".parquet"):
            agent = None
    return read_recordings(path, index=index, agent=agent)


def check_defaults(specs: list[str], index: int | None, agent: str | None) -> None:
    """Refuse ``--index`` / ``--agent`` that no input could use."""
    paths = [split_spec(s)[0] for s in specs]
    if index is not None and not any(p.suffix.lower() == ".mat" for p in paths):
        raise CyberplayerError(f"--index {index} needs a struct-array .mat input")
    if agent is not None and not any(
        p.suffix.lower() in (".csv", ".txt", ".parquet") for p in paths
    ):
        raise CyberplayerError(f"--agent {agent!r} needs a trajectories.csv input")


def read_inputs(specs: Sequence[str], index: int | None, agent: str | None) -> list[Any]:
    """The recordings named by ``FILE[@SEL]`` specs (``--index`` / ``--agent`` defaults)."""
    check_defaults(list(specs), index, agent)
    recordings = []
    for spec in specs:
        recordings.extend(read_input(spec, index, agent))
    return recordings


def save_signature(sig: Any, out: Path, force: bool, inputs: Sequence[str | Path] = ()) -> None:
    """Save a fitted signature atomically; refuse an existing ``out`` without ``force``,
    and an ``out`` that is one of ``inputs`` or a special file even with it
    (:func:`cyberplayer.io.files.check_output`)."""
    from cyberplayer.io.files import check_output

    check_output(out, inputs, folder=False)
    if out.exists() and not force:
        raise CyberplayerError(f"output {str(out)!r} already exists (use --force)")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CyberplayerError(f"cannot create {str(out.parent)!r}: {exc.strerror}") from None
    from cyberplayer.io.files import atomic_path

    with atomic_path(out) as tmp:
        sig.save(tmp)
