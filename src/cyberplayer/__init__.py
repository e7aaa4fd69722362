"""cyberplayer: the multi-agent mirror game, virtual trainers and deep-Q cyber players.

Implements Lombardi, Liuzza & di Bernardo (2021), "Dynamic Input Deep Learning Control of
Artificial Avatars in a Multi-Agent Joint Motor Task", Front. Robot. AI 8:665301,
doi:10.3389/frobt.2021.665301.

Layers (imports point one way only)::

    hkb, trainer, signature, graphs      physics and signal models (NumPy/SciPy/Numba)
    simulate                             the group simulator
    envs                                 Gymnasium environment ``cyberplayer/MirrorGame-v0``
    policy, interop                      cyber-player policies (NumPy), the authors' network
    metrics, stats                       validation metrics and statistics (no learning code)
    io, plots, cli                       files, figures and the command line
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("cyberplayer")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

from . import envs  # noqa: F401  (registers cyberplayer/MirrorGame-v0 with Gymnasium)

__all__ = ["__version__"]
