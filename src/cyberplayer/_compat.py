"""Deprecated module paths of version 0.1 (the flat layout), for one version.

``import cyberplayer.engine`` (now ``cyberplayer.game.engine``) and the like still work:
an import hook gives the new module under its old name, with a ``DeprecationWarning``.
Model files and checkpoints written by 0.1 that name a class by its old path load the
same way. The layers and their folders: ``docs/architecture.md``.
"""

from __future__ import annotations

import importlib
import sys
import warnings

# typing is not imported at run time: this module is imported by every command before its
# signal handlers are installed (cyberplayer.core.interrupts), so its import time counts.
TYPE_CHECKING = False
if TYPE_CHECKING:
    from types import ModuleType
    from typing import Any

#: Old module path -> the module that now holds it.
OLD_PATHS: dict[str, str] = {
    "cyberplayer.agents": "cyberplayer.learn",
    "cyberplayer.agents.action_range": "cyberplayer.learn.action_range",
    "cyberplayer.agents.anticipation": "cyberplayer.learn.anticipation",
    "cyberplayer.agents.config": "cyberplayer.learn.config",
    "cyberplayer.agents.dqn": "cyberplayer.learn.dqn",
    "cyberplayer.agents.export": "cyberplayer.learn.export",
    "cyberplayer.agents.fast_random": "cyberplayer.learn.fast_random",
    "cyberplayer.agents.fused_learner": "cyberplayer.learn.fused_learner",
    "cyberplayer.agents.imitation": "cyberplayer.learn.imitation",
    "cyberplayer.agents.model_io": "cyberplayer.learn.model_io",
    "cyberplayer.agents.numpy_learner": "cyberplayer.learn.numpy_learner",
    "cyberplayer.agents.qnet": "cyberplayer.learn.qnet",
    "cyberplayer.agents.replay": "cyberplayer.learn.replay",
    "cyberplayer.agents.torch_learner": "cyberplayer.learn.torch_learner",
    "cyberplayer.agents.vt_player": "cyberplayer.learn.vt_player",
    "cyberplayer.argtypes": "cyberplayer.app.argtypes",
    "cyberplayer.assessment": "cyberplayer.evaluation.assessment",
    "cyberplayer.cli": "cyberplayer.app.main",
    "cyberplayer.cluster": "cyberplayer.core.cluster",
    "cyberplayer.config_file": "cyberplayer.io.config_file",
    "cyberplayer.constants": "cyberplayer.core.constants",
    "cyberplayer.csv_numbers": "cyberplayer.io.csv_numbers",
    "cyberplayer.emulation": "cyberplayer.pipelines.emulation",
    "cyberplayer.engine": "cyberplayer.game.engine",
    "cyberplayer.errors": "cyberplayer.core.errors",
    "cyberplayer.files": "cyberplayer.io.files",
    "cyberplayer.gain_calibration": "cyberplayer.pipelines.gain_calibration",
    "cyberplayer.graphs": "cyberplayer.game.graphs",
    "cyberplayer.hkb": "cyberplayer.game.hkb",
    "cyberplayer.interop": "cyberplayer.policy.interop",
    "cyberplayer.limits": "cyberplayer.core.limits",
    "cyberplayer.live": "cyberplayer.app.live",
    "cyberplayer.live.cli": "cyberplayer.app.live.cli",
    "cyberplayer.live.game": "cyberplayer.app.live.game",
    "cyberplayer.live.guard": "cyberplayer.app.live.guard",
    "cyberplayer.live.protocol": "cyberplayer.app.live.protocol",
    "cyberplayer.live.record": "cyberplayer.app.live.record",
    "cyberplayer.live.room": "cyberplayer.app.live.room",
    "cyberplayer.live.server": "cyberplayer.app.live.server",
    "cyberplayer.live.study": "cyberplayer.app.live.study",
    "cyberplayer.live.summary": "cyberplayer.app.live.summary",
    "cyberplayer.live.timing": "cyberplayer.app.live.timing",
    "cyberplayer.metrics": "cyberplayer.analysis.metrics",
    "cyberplayer.optimal_control": "cyberplayer.game.optimal_control",
    "cyberplayer.plots": "cyberplayer.evaluation.plots",
    "cyberplayer.presets": "cyberplayer.game.presets",
    "cyberplayer.progress": "cyberplayer.core.progress",
    "cyberplayer.report": "cyberplayer.evaluation.report",
    "cyberplayer.signature": "cyberplayer.game.signature",
    "cyberplayer.signature._dsp": "cyberplayer.game.signature._dsp",
    "cyberplayer.signature._io": "cyberplayer.game.signature._io",
    "cyberplayer.signature.base": "cyberplayer.game.signature.base",
    "cyberplayer.signature.builtin": "cyberplayer.game.signature.builtin",
    "cyberplayer.signature.cli": "cyberplayer.app.signature_cli",
    "cyberplayer.signature.fit": "cyberplayer.game.signature.fit",
    "cyberplayer.signature.markov": "cyberplayer.game.signature.markov",
    "cyberplayer.signature.recorded": "cyberplayer.game.signature.recorded",
    "cyberplayer.simulation": "cyberplayer.game.simulation",
    "cyberplayer.sparse_graphs": "cyberplayer.game.sparse_graphs",
    "cyberplayer.stats": "cyberplayer.analysis.stats",
    "cyberplayer.sweep": "cyberplayer.app.sweep",
    "cyberplayer.sweep.cell": "cyberplayer.app.sweep.cell",
    "cyberplayer.sweep.cli": "cyberplayer.app.sweep.cli",
    "cyberplayer.sweep.results": "cyberplayer.app.sweep.results",
    "cyberplayer.sweep.run": "cyberplayer.app.sweep.run",
    "cyberplayer.sweep.spec": "cyberplayer.app.sweep.spec",
    "cyberplayer.validation": "cyberplayer.evaluation.validation",
    "cyberplayer.workflows": "cyberplayer.pipelines.workflows",
}


# The loader and the finder are plain classes with the methods the import system calls
# (not subclasses of importlib.abc's, whose import costs every command's start a few
# hundredths of a second).
class _Alias:
    def __init__(self, target: str) -> None:
        self.target = target

    def create_module(self, spec: Any) -> ModuleType:
        module = importlib.import_module(self.target)
        self.spec = module.__spec__
        return module

    def exec_module(self, module: ModuleType) -> None:
        # The import system has set the alias's spec on the module: give it back its own.
        module.__spec__ = self.spec


class _OldPaths:
    """Finds the modules of :data:`OLD_PATHS` under their old names."""

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> Any:
        new = OLD_PATHS.get(fullname)
        if new is None:
            return None
        import importlib.util

        warnings.warn(f"{fullname} is deprecated; import {new}", DeprecationWarning, stacklevel=2)
        loader: Any = _Alias(new)  # a loader by its methods (create_module, exec_module)
        return importlib.util.spec_from_loader(fullname, loader)


def install() -> None:
    """Put the hook first on ``sys.meta_path``, once: before the path finder, which would
    otherwise load ``cyberplayer.agents.dqn`` a second time from the new folder."""
    if not any(isinstance(f, _OldPaths) for f in sys.meta_path):
        sys.meta_path.insert(0, _OldPaths())
