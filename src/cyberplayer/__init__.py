"""cyberplayer: the multi-agent mirror game, virtual trainers and deep-Q cyber players.

Implements Lombardi, Liuzza & di Bernardo (2021), "Dynamic Input Deep Learning Control of
Artificial Avatars in a Multi-Agent Joint Motor Task", Front. Robot. AI 8:665301,
doi:10.3389/frobt.2021.665301.

The main verbs are available at the top level and imported on first use, so
``import cyberplayer`` stays fast::

    import cyberplayer
    res = cyberplayer.simulate(cyberplayer.group("validation"), n_trials=2, duration_s=15)
    cp = cyberplayer.load_policy(cyberplayer.pretrained_policy_path())
    out = cyberplayer.validate(cp, cyberplayer.ValidationConfig(n_trials=10))

``import cyberplayer`` also registers the Gymnasium environment
``cyberplayer/MirrorGame-v0`` (as soon as Gymnasium is imported, without importing the
environment), with its batched ``vector_entry_point`` for ``gymnasium.make_vec``. The
layers and what each module owns: ``docs/architecture.md``.
"""

from __future__ import annotations

import importlib
import sys

# Neither typing nor pathlib at run time: a command's signal handlers are installed after
# this module runs (cyberplayer.core.interrupts), and its first hundredths of a second count.
TYPE_CHECKING = False
if TYPE_CHECKING:
    from pathlib import Path
    from typing import Any


def numba_cache_dir(package_dir: Path, home: Path, env: dict[str, str]) -> str | None:
    """Where Numba should cache the compiled kernels, if not where it would by itself.

    Numba caches beside the sources, else under ``~/.cache``; when neither is writable
    (a read-only install and a home that is not writable) every ``cache=True`` function
    fails at import. Then the cache goes to the temporary folder. None: leave Numba be.
    """
    import os
    from pathlib import Path

    if env.get("NUMBA_CACHE_DIR") or os.access(package_dir, os.W_OK):
        return None
    cache_home = Path(env.get("XDG_CACHE_HOME") or home / ".cache")
    probe = cache_home
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if os.access(probe, os.W_OK):
        return None
    import tempfile

    return str(Path(tempfile.gettempdir()) / f"cyberplayer-numba-{os.getuid()}")


def _set_numba_cache() -> None:
    import os

    # The usual case without pathlib (a command's first hundredths of a second count:
    # its signal handlers are installed after this, cyberplayer.core.interrupts).
    if os.environ.get("NUMBA_CACHE_DIR") or os.access(os.path.dirname(__file__), os.W_OK):
        return
    from pathlib import Path

    where = numba_cache_dir(Path(__file__).parent, Path.home(), dict(os.environ))
    if where is not None:
        os.environ["NUMBA_CACHE_DIR"] = where


_set_numba_cache()

from cyberplayer import _compat  # noqa: E402
from cyberplayer.core.version import __version__  # noqa: E402

_compat.install()

if TYPE_CHECKING:
    from cyberplayer.core.errors import CyberplayerError, SolverError
    from cyberplayer.envs import ENV_ID, MirrorGameEnv, VectorMirrorGame
    from cyberplayer.evaluation.validation import ValidationConfig, ValidationResult, validate
    from cyberplayer.game.engine import step
    from cyberplayer.game.group import Group
    from cyberplayer.game.optimal_control import VTParams, optimal_control_step
    from cyberplayer.game.presets import VirtualTrainerSpec, group, paper_vt
    from cyberplayer.game.simulation import SimulationResult, simulate
    from cyberplayer.learn.config import TrainingConfig
    from cyberplayer.learn.dqn import DQNConfig, DQNTrainer
    from cyberplayer.learn.model_io import load_policy
    from cyberplayer.pipelines.emulation import emulate
    from cyberplayer.pipelines.workflows import reproduce, train
    from cyberplayer.policy import MLPPolicy, Policy

#: Public name -> module that defines it (imported on first access).
_LAZY: dict[str, str] = {
    "simulate": "game.simulation",
    "SimulationResult": "game.simulation",
    "validate": "evaluation.validation",
    "ValidationConfig": "evaluation.validation",
    "ValidationResult": "evaluation.validation",
    "train": "pipelines.workflows",
    "reproduce": "pipelines.workflows",
    "emulate": "pipelines.emulation",
    "DQNConfig": "learn.dqn",
    "TrainingConfig": "learn.config",
    "DQNTrainer": "learn.dqn",
    "load_policy": "learn.model_io",
    "Policy": "policy",
    "MLPPolicy": "policy",
    "VTParams": "game.optimal_control",
    "optimal_control_step": "game.optimal_control",
    "step": "game.engine",
    "VirtualTrainerSpec": "game.presets",
    "paper_vt": "game.presets",
    "group": "game.presets",
    "Group": "game.group",
    "MirrorGameEnv": "envs",
    "VectorMirrorGame": "envs",
    "ENV_ID": "envs",
    "pretrained_policy_path": "policy.pretrained",
    "PRETRAINED": "policy.pretrained",
    "CyberplayerError": "core.errors",
    "SolverError": "core.errors",
}

__all__ = [
    "ENV_ID",
    "CyberplayerError",
    "DQNConfig",
    "DQNTrainer",
    "Group",
    "MLPPolicy",
    "MirrorGameEnv",
    "Policy",
    "SimulationResult",
    "SolverError",
    "TrainingConfig",
    "VTParams",
    "ValidationConfig",
    "ValidationResult",
    "VectorMirrorGame",
    "VirtualTrainerSpec",
    "__version__",
    "emulate",
    "group",
    "load_policy",
    "optimal_control_step",
    "paper_vt",
    "pretrained_policy_path",
    "reproduce",
    "simulate",
    "step",
    "train",
    "validate",
]


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'cyberplayer' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


# ------------------------------------------------------------ Gymnasium registration

_ENV_ID = "cyberplayer/MirrorGame-v0"


def _register_env() -> None:
    gymnasium = sys.modules["gymnasium"]
    if _ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=_ENV_ID,
            entry_point="cyberplayer.envs.mirror_game:MirrorGameEnv",
            vector_entry_point="cyberplayer.envs.vector:MirrorGameVectorEnv",
        )


class _RegisterWhenImported:
    """Import hook: register the environment right after Gymnasium finishes importing."""

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> Any:
        if fullname != "gymnasium":
            return None
        from importlib.machinery import PathFinder

        spec = PathFinder.find_spec(fullname, path)
        if spec is None or spec.loader is None:
            return None
        loader = spec.loader
        exec_module = loader.exec_module

        def exec_and_register(module: Any) -> None:
            exec_module(module)
            sys.meta_path[:] = [f for f in sys.meta_path if f is not self]
            _register_env()

        loader.exec_module = exec_and_register  # type: ignore[method-assign]
        return spec


if "gymnasium" in sys.modules:
    _register_env()
elif not any(isinstance(f, _RegisterWhenImported) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterWhenImported())
