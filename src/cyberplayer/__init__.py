"""cyberplayer: the multi-agent mirror game, virtual trainers and deep-Q cyber players.

Implements Lombardi, Liuzza & di Bernardo (2021), "Dynamic Input Deep Learning Control of
Artificial Avatars in a Multi-Agent Joint Motor Task", Front. Robot. AI 8:665301,
doi:10.3389/frobt.2021.665301.

Layers (imports point one way only)::

    hkb, optimal_control, signature, graphs    physics and signal models (NumPy/SciPy/Numba)
    simulate                             the group simulator
    envs                                 Gymnasium environment ``cyberplayer/MirrorGame-v0``
    policy, interop                      cyber-player policies (NumPy), the authors' network
    metrics, stats                       validation metrics and statistics (no learning code)
    io, plots, cli                       files, figures and the command line
"""

import os
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

try:
    __version__ = version("cyberplayer")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

from . import envs  # noqa: F401  (registers cyberplayer/MirrorGame-v0 with Gymnasium)
from .policy import Policy


def load_policy(path: str | os.PathLike[str], *, n_neighbours: int | None = None) -> Policy:
    """Load a cyber-player policy: a ``model.pt`` of ``cyberplayer train`` or a MATLAB ``.mat``.

    See :func:`cyberplayer.agents.model_io.load_policy` (PyTorch is imported only here).
    """
    from .agents.model_io import load_policy as _load

    return _load(Path(path), n_neighbours=n_neighbours)


def pretrained_policy_path() -> Path:
    """Path of the pretrained cyber player shipped in the package."""
    return Path(__file__).with_name("data") / "pretrained_cp.pt"


__all__ = ["__version__", "load_policy", "pretrained_policy_path"]
