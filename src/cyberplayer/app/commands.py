"""The table of the ``cyberplayer`` commands: each command's one-line help and the function
that adds its parser.

``cyberplayer --help`` lists the commands from this table alone, and a command builds
only its own parser (:func:`cyberplayer.app.main.build_parser`), so that the help and
``--version`` answer without importing PyTorch, SciPy or Numba. Each command's parser
takes its one-line help from here (:func:`command_help`): the help is written once.
"""

from __future__ import annotations

from typing import NamedTuple


class Command(NamedTuple):
    """One ``cyberplayer`` command: its one-line help and ``module:function``, the function
    that adds its parser to a sub-command action (``function(sub)``)."""

    help: str
    adder: str


#: Every command, in the order ``cyberplayer --help`` lists them.
COMMANDS: dict[str, Command] = {
    "simulate": Command(
        "simulate virtual trainers playing the group mirror game",
        "cyberplayer.app.cli:add_simulate_parser",
    ),
    "train": Command(
        "train a cyber player to move like a virtual trainer (imitation of its control "
        "law by default; deep Q-learning with --preset paper)",
        "cyberplayer.app.cli:add_train_parser",
    ),
    "validate": Command(
        "validate a cyber player against the VT it emulates (paper section 4.2)",
        "cyberplayer.app.cli:add_validate_parser",
    ),
    "assess": Command(
        "is the CP equivalent to the VT it emulates? many validations on "
        "disjoint seed blocks, equivalence tests over all their trials",
        "cyberplayer.app.cli:add_assess_parser",
    ),
    "reproduce": Command(
        "train a cyber player and validate it: the paper's section 4 with one command",
        "cyberplayer.app.cli:add_reproduce_parser",
    ),
    "emulate": Command(
        "a cyber player that moves like a person: fit, train, validate from recordings",
        "cyberplayer.app.cli:add_emulate_parser",
    ),
    "export": Command(
        "export a cyber player's Q-network to ONNX or TorchScript",
        "cyberplayer.app.cli:add_export_parser",
    ),
    "sweep": Command(
        "many cyber players at once: a grid of training seeds x targets x "
        "overrides x [grid.set] axes, each trained and assessed, on Ray (this machine or a "
        "cluster)",
        "cyberplayer.app.sweep.cli:add_sweep_parser",
    ),
    "signature": Command(
        "fit a motor-signature model to recordings, compare signatures",
        "cyberplayer.app.signature_cli:add_signature_parser",
    ),
    "serve": Command(
        "serve a live mirror game to people in web browsers",
        "cyberplayer.app.live.cli:add_serve_parser",
    ),
    "pilot": Command(
        "run a study protocol with synthetic participants (hidden VTs), no people",
        "cyberplayer.app.live.pilot:add_pilot_parser",
    ),
    "fit-vt": Command(
        "fit a participant's VT (signature and parameters) from a group recording",
        "cyberplayer.app.fit_vt_cli:add_fit_vt_parser",
    ),
    "study": Command(
        "a study's recordings per participant: 'analyse' fits each one's VT, measures "
        "their recorded play, writes a page each",
        "cyberplayer.app.study_cli:add_study_parser",
    ),
}


def command_help(name: str) -> str:
    """The one-line help of command ``name`` (as ``cyberplayer --help`` lists it)."""
    return COMMANDS[name].help
