"""The training presets by name: each one's algorithm and its line of ``train --help``,
the default and the old names. No configuration here (:data:`cyberplayer.learn.config.PRESETS`
builds each preset's :class:`~cyberplayer.learn.config.TrainingConfig`): the command line
reads this module to offer the presets without importing the learning code."""

from __future__ import annotations

#: Every training preset -> its algorithm (``imitation`` or ``dqn``), in the order
#: :data:`~cyberplayer.learn.config.PRESETS` lists them.
PRESET_ALGORITHMS: dict[str, str] = {
    "closed_loop": "imitation",
    "shadow": "imitation",
    "paper": "dqn",
    "dqn_signature": "dqn",
}

#: The preset ``train`` uses when none is named: the method that emulates VT4.
DEFAULT_PRESET = "closed_loop"

#: Old preset names -> their preset now (accepted for one version, with a warning).
RENAMED_PRESETS: dict[str, str] = {"default": "dqn_signature"}

#: One line per training preset, for ``train --help``.
PRESET_HELP: dict[str, str] = {
    "closed_loop": "the default: imitation of VT4's control law in closed loop, the CP in "
    "VT4's seat (live play with people); equivalent to VT4 (within 0.2 sd on all five "
    "metrics) on fresh seeds (docs/method.md)",
    "shadow": "imitation of VT4's anticipating law for shadow mode (the paper's validation "
    "protocol, nobody follows the CP)",
    "paper": "the paper's deep Q-learning and hyper-parameters; it does not emulate VT4 on "
    "unseen trials (lag, K and group synchronisation differ from VT4's, p < .005 over 60 "
    "validation trials, docs/method.md)",
    "dqn_signature": "deep Q-learning with the CP's own signature input and a calibrated "
    "anticipation lead (called default before 0.2; emulate uses it)",
}
