"""Training configuration of the cyber player: :class:`TrainingConfig`, made of one part per
concern, their valid ranges and the named presets (:data:`PRESETS`, :func:`preset`,
:func:`parse_overrides`).

A training run is

* a **game** (:class:`GameConfig`): the group, graph, trial length and coupling mode of the
  training trials, the target VT and its neighbours' signatures, what the CP sees (its
  neighbour slots, its own signature input and the leads) and can do (its actions), and
  the reward;
* a **learner** (:class:`LearnerConfig`): the network and its input scaling, the optimiser,
  the replay buffer, exploration and when to stop;
* an **algorithm** (:attr:`TrainingConfig.algorithm`, :data:`ALGORITHMS`) with its own
  options: ``"imitation"`` (:class:`ImitationOptions`: every update regresses the
  Q-network to the target VT's control law at the states the CP visits,
  :mod:`cyberplayer.learn.imitation`; the project's method, which emulates VT4) or
  ``"dqn"`` (:class:`DQNOptions`: deep Q-learning on the paper's reward, Eq. 1-2).

Model files and checkpoints store the configuration as one flat dictionary
(:meth:`TrainingConfig.to_dict`; its keys are the ``--set`` keys), which
:meth:`TrainingConfig.from_dict` reads back, files of earlier versions included.

Every field has a stated valid range or set of choices, checked before any work starts.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

from cyberplayer.core.constants import MODES, n_steps
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game.group import Group
from cyberplayer.game.presets import GROUPS
from cyberplayer.learn.numpy_learner import LOSSES, OPTIMIZERS
from cyberplayer.learn.preset_names import (  # the presets' names, help and default
    DEFAULT_PRESET as DEFAULT_PRESET,
)
from cyberplayer.learn.preset_names import PRESET_ALGORITHMS, RENAMED_PRESETS
from cyberplayer.learn.preset_names import PRESET_HELP as PRESET_HELP
from cyberplayer.learn.qnet import HIDDEN
from cyberplayer.policy.actuation import DECODINGS, MAX_JERK_LIMIT, MAX_TAU_S, Actuation

#: Choices of :attr:`GameConfig.anticipation`.
ANTICIPATION = ("fixed", "calibrated")
#: Choices of :attr:`GameConfig.action_range`.
ACTION_RANGES = ("fixed", "target")
#: Choices of :attr:`TrainingConfig.algorithm`, with what each does in one line.
ALGORITHMS: dict[str, str] = {
    "imitation": "imitation of the target VT's control law at the states the CP visits",
    "dqn": "deep Q-learning on the paper's reward",
}


@dataclass(frozen=True)
class GameConfig:
    """The training trials, the target and what the CP sees and does.

    Attributes
    ----------
    max_neighbours : int
        Neighbour slots ``N`` of the observation (``4N`` inputs).
    group : str
        VT group preset of the training trials (paper: ``training`` = VT1..VT4), or a
        members list, target last (``"1*2,2*2,3*2,5*3,6*3,7*3,4"``: 16 players).
    topology : str
        Graph of the training trials (paper: ``random``, new per trial).
    trial_s : float
        Trial length, s (paper: 15 s = 510 samples).
    mode : str
        Coupling of the training trials (:data:`cyberplayer.envs.mirror_game.MODES`):
        ``"shadow"`` (the paper: nobody observes the CP) or ``"closed_loop"`` (the CP in the
        target's seat, observed by the target's neighbours, as when people play with it;
        the reward reference is then the shadow target; ``target_lead`` must be 0 and
        ``"calibrated"`` anticipation leaves the leads as given).
    reward_weights : tuple
        ``(a, b, eta)`` of paper Eq. 1.
    target_signature : str
        A signature file (fitted ``.npz``, ``.csv`` recording, ...; see
        :func:`cyberplayer.game.signature.load`) for the target VT instead of its built-in
        signature: a CP that emulates a VT built from a person's recording.
    target_vt : str
        A fitted VT (``cyberplayer fit-vt``'s ``vt.json``, or its folder) for the target:
        its parameters and its signature replace the target's
        (:func:`cyberplayer.game.fitted_vt.load_vt`); ``train --target vt.json`` sets it.
        ``target_signature`` is then its signature file unless given (what a
        signature-driven CP draws and the model's metadata name). The model's metadata
        records its parameters (``"target_vt"``).
    group_signatures : str
        Person-derived VTs among the CP's neighbours: ``"VTk=FILE;VTj=FILE2"`` gives every
        member VTk of the group (not the target, the last member) the signature of FILE
        (any file :func:`cyberplayer.game.signature.load` reads); ``"#i=FILE"`` gives it to the
        i-th member alone (1-based), so that each member can be another person. Entries
        apply in order, a later one winning. Validate and assess such a CP with the same
        ``--signature VTk=FILE`` / ``--signature '#i=FILE'`` options.
    groups : str
        Training over mixed groups (empty: every trial in ``group``):
        ``"MEMBERS@GAIN;MEMBERS@GAIN;..."``, members lists or group presets, each with the
        target (the target of ``group``) last, ``@GAIN`` the imitated law's signature weight
        in that group (without it, ``imitation_signature_gain``). Each training trial plays
        one of them, drawn uniformly by :func:`cyberplayer.learn.dqn.trial_group` from the
        training seed and the trial alone; ``max_neighbours`` must give every neighbour of
        the largest a slot. ``group`` stays the group of the lead and action-scale
        calibrations (docs/lab/group-size.md, "One CP for groups of 4, 7 and 16").
    target_degrees : str
        How a training trial's random graph sets the target's number of neighbours
        (:data:`cyberplayer.envs.mirror_game.TARGET_DEGREES`): ``"graph"`` (default: as the
        topology draws it, as validation does) or ``"uniform"`` (uniform on 1..N, the
        target's edges redrawn: a CP with many slots then sees few and many neighbours as
        often as the middle counts; docs/method.md, "Finding: group size").
    signature_input : bool
        Beyond the paper: give the CP its own motor-signature velocity as one extra input
        (during training the signature of a detached copy of the target, see
        :data:`cyberplayer.envs.mirror_game.CP_SIGNATURES`; an independent draw from the
        target's signature model in validation and play), so that it can carry the
        target's individual variability instead of only the group's mean response.
    signature_lead : int
        The signature input is the CP's signature velocity this many samples ahead (its
        own intended motion, known in advance).
    target_lead : int
        Reward against the target's state this many samples ahead (anticipation; 0 in
        the paper).
    anticipation : str
        ``"fixed"``: use ``target_lead`` and ``signature_lead`` as given; ``"calibrated"``:
        set both to the lead :func:`cyberplayer.learn.anticipation.calibrate_lead`
        measures for this target and group (recorded in the model's metadata; only for a
        signature-driven CP in shadow mode, else as ``"fixed"``). Setting either lead in
        :func:`preset` overrides implies ``"fixed"``.
    action_scale : float
        The CP's nine accelerations are ``action_scale`` times the paper's
        (:func:`cyberplayer.policy.action_set`; 1: the paper's, at most 4 units/s^2).
    action_range : str
        ``"fixed"``: use ``action_scale`` as given; ``"target"``: set it from the target's
        accelerations in simulation, so that the largest action covers their 99th
        percentile (:func:`cyberplayer.learn.action_range.calibrate_action_scale`; 1
        for the built-in VTs and the slow movers, about 2-3 for a fast mover; recorded
        in the model's metadata). Setting ``action_scale`` in :func:`preset` overrides
        implies ``"fixed"``.
    actuation : str
        How the network's outputs become the CP's commanded acceleration
        (:data:`cyberplayer.policy.actuation.DECODINGS`): ``"set"`` (the paper's: the best
        of nine accelerations) or ``"continuous"`` (the vertex of the parabola through
        the nine outputs: the imitated acceleration itself; needs imitation).
    actuator_tau : float
        Time constant, s, of a first-order lag between the commanded and the applied
        acceleration (0: none, the paper's).
    actuator_order : int
        Lag stages in cascade, each of time constant ``actuator_tau`` (1 or 2).
    actuator_random_tau, actuator_random_order : float, int
        A random action's deviation from the decoded command passes through this many
        lags of this time constant, s (0: the paper's, the random action replaces the
        step's command; :class:`cyberplayer.policy.actuation.Commands`).
    actuator_jerk : float
        Largest change of the applied acceleration per second, units/s^3 (0: no limit,
        the paper's). :mod:`cyberplayer.policy.actuation`; recorded in the model's
        metadata (``"actuation"``) and played by everything that plays the model.
    """

    max_neighbours: int = 3
    group: str = "training"
    topology: str = "random"
    trial_s: float = 15.0
    mode: str = "shadow"
    reward_weights: tuple[float, float, float] = (0.7, 0.3, 1e-4)
    target_signature: str = ""
    target_vt: str = ""
    group_signatures: str = ""
    groups: str = ""
    target_degrees: str = "graph"
    signature_input: bool = False
    signature_lead: int = 0
    target_lead: int = 0
    anticipation: str = "fixed"
    action_scale: float = 1.0
    action_range: str = "fixed"
    actuation: str = "set"
    actuator_tau: float = 0.0
    actuator_jerk: float = 0.0
    actuator_order: int = 1
    actuator_random_tau: float = 0.0
    actuator_random_order: int = 1

    def __post_init__(self) -> None:
        _check_part(self, "")
        if not isinstance(self.target_vt, str):
            raise CyberplayerError(f"target_vt must be a vt.json file, got {self.target_vt!r}")
        if self.target_vt and not self.target_signature:
            # the fitted VT's signature is the target's: what a signature-driven CP draws
            from cyberplayer.game.fitted_vt import read_vt

            object.__setattr__(self, "target_signature", str(read_vt(self.target_vt)[2]))
        if not isinstance(self.group, str):
            raise CyberplayerError(
                f"group must be a group preset or a members list, got {self.group!r}"
            )
        if "," not in self.group and self.group not in GROUPS:
            raise CyberplayerError(
                f"unknown group {self.group!r}; choose one of "
                f"{', '.join(GROUPS)}, or give a members list such as "
                f"5,6,7,4"
            )
        self.training_group()  # one-line error naming a bad member or signature entry
        self.training_groups()  # ... and of every entry of ``groups``
        weights = tuple(self.reward_weights)
        if len(weights) != 3 or not all(_is_number(w) and 0 <= w < 1e6 for w in weights):
            raise CyberplayerError(
                f"reward_weights must be three numbers in [0, 1e6) (a, b, "
                f"eta), got {self.reward_weights!r}"
            )
        from cyberplayer.game.graphs import RANDOM_TOPOLOGIES

        if self.target_degrees != "graph" and self.topology not in RANDOM_TOPOLOGIES:
            raise CyberplayerError(
                f"target_degrees={self.target_degrees!r} needs a random "
                f"topology, not {self.topology!r}"
            )
        if self.mode == "closed_loop" and self.target_lead:
            raise CyberplayerError(
                f"target_lead must be 0 in closed_loop mode (the future "
                f"depends on the CP), got {self.target_lead}"
            )
        samples = n_steps(self.trial_s)
        for name in ("target_lead", "signature_lead"):
            if getattr(self, name) >= samples:
                raise CyberplayerError(
                    f"{name} must be below the trial's {samples} samples, got {getattr(self, name)}"
                )

    def resolved_actuation(self) -> Actuation:
        """The CP's actuation (:class:`cyberplayer.policy.actuation.Actuation`)."""
        return Actuation(
            self.actuation,
            self.actuator_tau,
            self.actuator_jerk,
            self.actuator_order,
            self.actuator_random_tau,
            self.actuator_random_order,
        )

    def training_group(self) -> Group:
        """The group of the training trials: ``group`` parsed with ``topology``, the
        neighbours' ``group_signatures``, the ``target_signature`` and the ``target_vt``
        (the one place the text becomes a :class:`~cyberplayer.game.group.Group`); a
        one-line error for a bad member, a malformed entry, a key that is not among the
        target's neighbours, or a missing file."""
        return Group.parse(
            self.group,
            topology=self.topology,
            neighbour_signatures=self.group_signatures,
            target_signature=self.target_signature,
            target_vt=self.target_vt,
        )

    def training_groups(self, gain: float = 1.0) -> list[tuple[Group, float]]:
        """The groups of the training trials with each one's signature gain (``groups``
        parsed; without it ``[(training_group(), gain)]``): a one-line error for a bad
        entry, a group whose last member is not the target, a group with more neighbours
        than ``max_neighbours`` or ``groups`` with ``group_signatures``."""
        home = self.training_group()
        if not isinstance(self.groups, str):
            raise CyberplayerError(
                f"groups must be text such as 5,6,7,4@1.02;all@0.98, got {self.groups!r}"
            )
        if not self.groups.strip():
            return [(home, gain)]
        if self.group_signatures:
            raise CyberplayerError("groups does not go with group_signatures (one group's people)")
        out: list[tuple[Group, float]] = []
        for entry in self.groups.split(";"):
            text, sep, g = (
                entry.strip().rpartition("@") if "@" in entry else (entry.strip(), "", "")
            )
            if not text:
                raise CyberplayerError(f"groups: empty entry in {self.groups!r}")
            try:
                value = float(g) if sep else gain
            except ValueError:
                value = math.nan
            if not (math.isfinite(value) and 0 < value <= 10):
                raise CyberplayerError(
                    f"groups entry {entry.strip()!r}: the gain after '@' must be a number "
                    "in (0, 10]"
                )
            group = Group.parse(
                text, topology=self.topology, target_signature=self.target_signature
            )
            if group.target_vt != home.target_vt:
                raise CyberplayerError(
                    f"groups entry {text!r} does not end with the target VT{home.target_vt} "
                    f"(the last member of group {self.group!r})"
                )
            if len(group) - 1 > self.max_neighbours:
                raise CyberplayerError(
                    f"groups entry {text!r} has {len(group)} players: max_neighbours="
                    f"{self.max_neighbours} is too small, it needs at least {len(group) - 1}"
                )
            out.append((group, value))
        return out

    def group_signature_files(self) -> dict[str, str]:
        """``group_signatures`` as {key: file} in the order given (``"VTk"``: every copy of
        VT k; ``"#i"``: the i-th member alone), checked as :meth:`training_group` does."""
        return self.training_group().neighbour_signature_files()


@dataclass(frozen=True)
class LearnerConfig:
    """The network, the optimiser, the replay buffer, exploration and stopping (used by
    either algorithm).

    Attributes
    ----------
    hidden : tuple of int
        Hidden layer sizes.
    input_scaling : str
        ``"unit"`` (min-max from [0, 1] to [-1, 1], like the published network) or
        ``"physical"`` (positions from [-0.5, 0.5], velocities from [-2, 2], errors from
        twice those ranges, to [-1, 1]).
    optimizer : str
        ``"sgd"`` (with momentum) or ``"adam"``.
    lr : float
        Learning rate as the optimiser's own convention defines it (MATLAB's for the
        ``paper`` preset, see ``matlab_momentum``).
    momentum : float
        SGD momentum.
    matlab_momentum : bool
        Interpret ``lr``/``momentum`` as MATLAB ``traingdm`` (``dX = mc dX + lr (1 - mc) g``),
        i.e. a PyTorch-style learning rate of ``lr (1 - mc)``.
    buffer_size : int
        Replay capacity, transitions.
    batch_size : int
        Mini-batch size.
    learning_starts : int
        Transitions collected before the first update.
    epsilon_start, epsilon_decay, epsilon_min : float
        Exploration: epsilon multiplied by ``epsilon_decay`` after every trial.
    max_trials : int
        Trial cap.
    min_trials : int
        No stop before this many trials.
    stop_rms_gap : float
        ``epsilon`` of the termination criterion (track units).
    stop_window : int
        Trials averaged by the termination criterion.
    checkpoint_every : int
        Trials between checkpoints (100: about 6 s of training; a checkpoint of a full
        replay buffer is 25 MB). It changes no result, and a resumed run may use another.
    """

    hidden: tuple[int, ...] = field(default=HIDDEN)
    input_scaling: str = "physical"
    optimizer: str = "adam"
    lr: float = 1e-4
    momentum: float = 0.0
    matlab_momentum: bool = False
    buffer_size: int = 200_000
    batch_size: int = 32
    learning_starts: int = 1000
    epsilon_start: float = 1.0
    epsilon_decay: float = 0.9
    epsilon_min: float = 0.1
    max_trials: int = 1500
    min_trials: int = 300
    stop_rms_gap: float = 0.005
    stop_window: int = 20
    checkpoint_every: int = 100

    def __post_init__(self) -> None:
        _check_part(self, "")
        hidden = tuple(self.hidden)
        if not 1 <= len(hidden) <= 8 or not all(_is_int(h) and 1 <= h <= 4096 for h in hidden):
            raise CyberplayerError(
                f"hidden must be 1 to 8 layer sizes in 1..4096, got {self.hidden!r}"
            )
        if not self.epsilon_min <= self.epsilon_start:
            raise CyberplayerError(
                f"epsilon_min ({self.epsilon_min}) must not exceed "
                f"epsilon_start ({self.epsilon_start})"
            )
        if self.batch_size > self.buffer_size:
            raise CyberplayerError(
                f"batch_size ({self.batch_size}) must not exceed buffer_size ({self.buffer_size})"
            )

    @property
    def torch_lr(self) -> float:
        """Learning rate in PyTorch's convention."""
        return self.lr * (1.0 - self.momentum) if self.matlab_momentum else self.lr


@dataclass(frozen=True)
class ImitationOptions:
    """Options of imitation (:mod:`cyberplayer.learn.imitation`); flat keys
    ``imitation_<name>``. Anything but the defaults needs imitation (algorithm
    ``"imitation"``, or a Q-learning run's warm start, ``trials > 0``).

    Attributes
    ----------
    trials : int
        With algorithm ``"dqn"``: the first this many trials imitate (a warm start before
        Q-learning; 0: none). With ``"imitation"`` every trial imitates and this is 0 (an
        older file's count of at least ``max_trials`` reads as 0).
    lead : int
        The imitated law anticipates: it sees the signature this many samples ahead (0:
        the target's own law; shadow mode needs a lead, docs/method.md). The CP's
        ``signature_lead`` must equal it.
    extrapolation : float
        ... and the neighbours' mean position extrapolated this many samples ahead
        (-1: as ``lead``).
    signature_gain : float
        The imitated law's signature weight ``theta_s`` is the target's times this
        (1: the target's own law).
    hold : str
        The acceleration the imitated law holds over a step
        (:data:`cyberplayer.learn.vt_player.HOLDS`): ``"start"`` (its value at the start)
        or ``"matched"`` (the constant acceleration that ends the CP's step nearest the
        VT's state; needed for fast movers).
    smoothness : float
        Weight of the smoothness term added to the imitation loss: the mean squared
        difference, in (units/s^2)^2, of the accelerations the network decodes at the two
        consecutive states of each replayed transition (the ``"regression"`` decoding's
        linear map of the outputs, :func:`cyberplayer.learn.numpy_learner.smoothness_term`).
        0: none (the imitation loss alone).
    """

    trials: int = 0
    lead: int = 0
    extrapolation: float = -1.0
    signature_gain: float = 1.0
    hold: str = "start"
    smoothness: float = 0.0

    def __post_init__(self) -> None:
        _check_part(self, "imitation_")

    def is_neutral(self) -> bool:
        """Whether every option but ``trials`` is at its default (the target's own law)."""
        base = ImitationOptions(trials=self.trials)
        return self == base


@dataclass(frozen=True)
class DQNOptions:
    """Options of deep Q-learning only (unused by imitation).

    Attributes
    ----------
    gamma : float
        Discount factor.
    loss : str
        ``"mse"``, ``"huber"`` or ``"mse_all"`` (see :mod:`cyberplayer.learn.numpy_learner`).
    double_dqn : bool
        Double-DQN targets.
    target_update : int
        Env steps between target-network refreshes.
    """

    gamma: float = 0.95
    loss: str = "huber"
    double_dqn: bool = True
    target_update: int = 150

    def __post_init__(self) -> None:
        _check_part(self, "")


#: The parts of :class:`TrainingConfig`: attribute -> (class, prefix of its flat keys).
_PARTS: dict[str, tuple[type, str]] = {
    "game": (GameConfig, ""),
    "learner": (LearnerConfig, ""),
    "imitation": (ImitationOptions, "imitation_"),
    "dqn": (DQNOptions, ""),
}

#: The flat keys of earlier versions that were deleted (their experiments failed,
#: docs/lab/experiments.md and docs/lab/group-size.md) -> their neutral value: a file that sets
#: one to it loads, any other value is refused.
DELETED_KEYS: dict[str, Any] = {
    # The CP's training signature as the target's own draw: it leaks the group's
    # reaction to the CP and failed the gate (docs/lab/experiments.md, "Shadow mode: knobs
    # beyond the lead, and a shared signature draw").
    "signature_training": "detached",
    # One imitated extrapolation per neighbour count: no better on fresh seeds
    # (docs/lab/group-size.md, "The extrapolation per neighbour count, trained").
    "imitation_extrapolation_by_count": "",
}


@dataclass(frozen=True)
class TrainingConfig:
    """One training run (every resolved value is written to the model's metadata).

    Attributes
    ----------
    preset : str
        Name of the preset this configuration came from.
    algorithm : str
        ``"imitation"`` or ``"dqn"`` (:data:`ALGORITHMS`).
    game, learner, imitation, dqn
        The parts (:class:`GameConfig`, :class:`LearnerConfig`, :class:`ImitationOptions`,
        :class:`DQNOptions`).
    """

    preset: str = "base"
    algorithm: str = "dqn"
    game: GameConfig = field(default_factory=GameConfig)
    learner: LearnerConfig = field(default_factory=LearnerConfig)
    imitation: ImitationOptions = field(default_factory=ImitationOptions)
    dqn: DQNOptions = field(default_factory=DQNOptions)

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise CyberplayerError(
                f"unknown algorithm {self.algorithm!r}; choose one of {', '.join(ALGORITHMS)}"
            )
        if not isinstance(self.preset, str):
            raise CyberplayerError(f"preset must be a name, got {self.preset!r}")
        trials, cap = self.imitation.trials, self.learner.max_trials
        if self.algorithm == "imitation" and trials:
            raise CyberplayerError(
                f"imitation_trials ({trials}) is a Q-learning warm start: with "
                "algorithm=imitation every trial imitates"
            )
        if self.algorithm == "dqn" and trials >= cap:
            raise CyberplayerError(
                f"imitation_trials ({trials}) >= max_trials ({cap}): every trial would "
                "imitate; set algorithm=imitation"
            )
        if self.game.resolved_actuation().plays_commands and self.algorithm != "imitation":
            raise CyberplayerError(
                "actuation=continuous and actuator_random_tau need algorithm=imitation "
                "(Q-learning values the nine actions, not the commanded acceleration)"
            )
        if not self.imitates and not self.imitation.is_neutral():
            raise CyberplayerError(
                "imitation_lead, imitation_extrapolation, imitation_signature_gain, "
                "imitation_smoothness and imitation_hold need imitation "
                "(algorithm=imitation, or imitation_trials > 0)"
            )
        if not self.imitates and "@" in self.game.groups:
            raise CyberplayerError(
                "the gains of groups (@GAIN) need imitation (algorithm=imitation, or "
                "imitation_trials > 0)"
            )

    @property
    def imitates(self) -> bool:
        """Whether any trial learns by imitation."""
        return self.algorithm == "imitation" or self.imitation.trials > 0

    def imitation_trials(self) -> int:
        """How many trials, from the first, learn by imitation."""
        return self.learner.max_trials if self.algorithm == "imitation" else self.imitation.trials

    def training_group(self) -> Group:
        """The group of the training trials (:meth:`GameConfig.training_group`)."""
        return self.game.training_group()

    def training_groups(self) -> list[tuple[Group, float]]:
        """The groups of the training trials, each with the imitated law's signature gain
        there (:meth:`GameConfig.training_groups`; ``imitation_signature_gain`` where
        ``groups`` gives none)."""
        return self.game.training_groups(self.imitation.signature_gain)

    def describe(self) -> str:
        """The algorithm in words (a Q-learning run's imitation warm start included)."""
        return describe_algorithm(self.algorithm, self.imitation.trials)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready flat dictionary (the ``--set`` keys; :meth:`from_dict` reads it).
        ``imitation_trials`` is the resolved count (``max_trials`` with algorithm
        imitation)."""
        return {**self._flat(), "imitation_trials": self.imitation_trials()}

    def _flat(self) -> dict[str, Any]:
        """Flat keys, each as its field holds it."""
        d: dict[str, Any] = {"preset": self.preset, "algorithm": self.algorithm}
        for key, (part, name) in FLAT_KEYS.items():
            value = getattr(getattr(self, part), name)
            d[key] = list(value) if isinstance(value, tuple) else value
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> TrainingConfig:
        """A configuration from flat keys (:meth:`to_dict`, a model's or checkpoint's
        ``config``, of this version or an earlier one); a missing key takes its default.

        Without ``algorithm`` (files of earlier versions) it is ``"imitation"`` when
        imitation covers every trial (``imitation_trials >= max_trials``), else ``"dqn"``.
        A deleted key (:data:`DELETED_KEYS`) is accepted at its neutral value only;
        unknown keys are an error.
        """
        d = dict(d)
        for key, neutral in DELETED_KEYS.items():
            value = d.pop(key, neutral)
            if value != neutral:
                raise CyberplayerError(
                    f"{key}={value!r} is no longer supported (the option was removed after "
                    f"its experiment failed; only {neutral!r} loads)"
                )
        unknown = set(d) - set(FLAT_KEYS) - {"preset", "algorithm"}
        if unknown:
            raise CyberplayerError(f"unknown configuration keys: {', '.join(sorted(unknown))}")
        learner_cap = d.get("max_trials", LearnerConfig.max_trials)
        trials = d.get("imitation_trials", 0)
        if "algorithm" not in d:
            covers = _is_int(trials) and _is_int(learner_cap) and 0 < learner_cap <= trials
            d["algorithm"] = "imitation" if covers else "dqn"
        if d["algorithm"] == "imitation" and _is_int(trials) and _is_int(learner_cap):
            if trials >= learner_cap:
                d["imitation_trials"] = 0  # every trial imitates
        parts: dict[str, Any] = {}
        for part, (part_cls, prefix) in _PARTS.items():
            kwargs = {}
            for f in fields(part_cls):
                if prefix + f.name in d:
                    value = d[prefix + f.name]
                    kwargs[f.name] = tuple(value) if isinstance(value, list) else value
            parts[part] = part_cls(**kwargs)
        top = {k: d[k] for k in ("preset", "algorithm") if k in d}
        return cls(**top, **parts)

    def replace(self, **flat: Any) -> TrainingConfig:
        """A copy with flat keys changed (as ``--set`` names them)."""
        return TrainingConfig.from_dict({**self._flat(), **flat})


def describe_algorithm(algorithm: str, warm_start: int = 0) -> str:
    """The algorithm in words (``warm_start``: a Q-learning run's imitation trials)."""
    text = ALGORITHMS.get(algorithm, f"unknown algorithm {algorithm!r}")
    if algorithm == "dqn" and warm_start:
        text += f", after {warm_start} trials of imitation"
    return text


def model_algorithm(metadata: Mapping[str, Any]) -> tuple[str, str] | None:
    """``(algorithm, in words)`` of a model trained by cyberplayer, from its metadata (the
    ``config`` it records; models of earlier versions included), or None (another model:
    a MATLAB network, a plug-in)."""
    config = metadata.get("config")
    if not isinstance(config, Mapping) or metadata.get("format") != "cyberplayer-dqn":
        return None
    algorithm = config.get("algorithm")
    trials, cap = config.get("imitation_trials", 0), config.get("max_trials", 0)
    if not isinstance(trials, int) or not isinstance(cap, int):
        return None
    if algorithm is None:
        algorithm = "imitation" if 0 < cap <= trials else "dqn"
    warm = trials if algorithm == "dqn" else 0
    return str(algorithm), describe_algorithm(str(algorithm), warm)


def _check_part(obj: Any, prefix: str) -> None:
    """Every field of one part in its range or choices (one line naming the flat key)."""
    choices = _choices()
    for f in fields(obj):
        name, value = prefix + f.name, getattr(obj, f.name)
        if name in choices and value not in choices[name]:
            raise CyberplayerError(
                f"unknown {name} {value!r}; choose one of {', '.join(map(str, choices[name]))}"
            )
        if name in _RANGES:
            lo, hi, kind = _RANGES[name]
            _check_range(name, value, lo, hi, kind)


#: Valid range of every numeric field (flat key): (low, high, kind), bounds included;
#: kind "int" (a whole number), "float" (finite) or "open" (finite, bounds excluded).
_RANGES: dict[str, tuple[float, float, str]] = {
    "max_neighbours": (1, 256, "int"),
    "trial_s": (1.0, 600.0, "float"),
    "buffer_size": (1, 10_000_000, "int"),
    "batch_size": (1, 4096, "int"),
    "target_update": (1, 10_000_000, "int"),
    "gamma": (0.0, 1.0, "open"),
    "lr": (0.0, 1e6, "open"),
    "momentum": (0.0, 0.999, "float"),
    "epsilon_start": (0.0, 1.0, "float"),
    "epsilon_decay": (1e-6, 1.0, "float"),
    "epsilon_min": (0.0, 1.0, "float"),
    "learning_starts": (0, 100_000_000, "int"),
    "max_trials": (1, 1_000_000, "int"),
    "min_trials": (0, 1_000_000, "int"),
    "stop_rms_gap": (0.0, 1.0, "float"),
    "stop_window": (1, 10_000, "int"),
    "checkpoint_every": (1, 1_000_000, "int"),
    "signature_lead": (0, 20_000, "int"),
    "target_lead": (0, 20_000, "int"),
    "imitation_trials": (0, 1_000_000, "int"),
    "imitation_lead": (0, 200, "int"),
    "imitation_extrapolation": (-1.0, 200.0, "float"),
    "imitation_signature_gain": (0.0, 10.0, "float"),
    "imitation_smoothness": (0.0, 1000.0, "float"),
    "action_scale": (0.25, 16.0, "float"),
    "actuator_tau": (0.0, MAX_TAU_S, "float"),
    "actuator_jerk": (0.0, MAX_JERK_LIMIT, "float"),
    "actuator_order": (1, 2, "int"),
    "actuator_random_tau": (0.0, MAX_TAU_S, "float"),
    "actuator_random_order": (1, 2, "int"),
}


def _choices() -> dict[str, tuple[Any, ...]]:
    from cyberplayer.envs.mirror_game import TARGET_DEGREES
    from cyberplayer.game.graphs import TOPOLOGIES
    from cyberplayer.learn.vt_player import HOLDS

    return {
        "anticipation": tuple(ANTICIPATION),
        "action_range": tuple(ACTION_RANGES),
        "actuation": DECODINGS,
        "mode": MODES,
        "optimizer": tuple(OPTIMIZERS),
        "loss": tuple(LOSSES),
        "input_scaling": ("unit", "physical"),
        "topology": tuple(t for t in TOPOLOGIES if t != "custom"),
        "imitation_hold": HOLDS,
        "target_degrees": TARGET_DEGREES,
        "matlab_momentum": (True, False),
        "double_dqn": (True, False),
        "signature_input": (True, False),
    }


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _check_range(name: str, value: Any, lo: float, hi: float, kind: str) -> None:
    ok = _is_int(value) if kind == "int" else _is_number(value)
    if ok:
        ok = lo < value < hi if kind == "open" else lo <= value <= hi
    if not ok:
        what = "a whole number" if kind == "int" else "a number"
        span = f"({lo:g}, {hi:g})" if kind == "open" else f"[{lo:g}, {hi:g}]"
        raise CyberplayerError(f"{name} must be {what} in {span}, got {value!r}")


#: Every flat key of a part -> (part, field name), in :meth:`TrainingConfig.to_dict` order.
FLAT_KEYS: dict[str, tuple[str, str]] = {
    prefix + f.name: (part, f.name) for part, (cls, prefix) in _PARTS.items() for f in fields(cls)
}


def _config(preset_name: str, **flat: Any) -> TrainingConfig:
    algorithm = PRESET_ALGORITHMS[preset_name]
    return TrainingConfig.from_dict({"preset": preset_name, "algorithm": algorithm, **flat})


PRESETS: dict[str, TrainingConfig] = {
    # A CP for closed loop (the CP in VT4's seat, its neighbours following it, as in play
    # with people), learnt by imitation of VT4's control law at the states it visits
    # (learn/imitation.py); no anticipation lead. docs/method.md, "Finding: imitation, not
    # Q-learning", for why (Q-learning in closed loop gives a CP more coordinated than VT4).
    # The signature weight x1.02 centres K and RMS on VT4's (chosen on development seeds,
    # same section); with x1 the CP was about 0.09 sd more correlated than VT4.
    # The default method, shipped as pretrained_cp_closed_loop.pt (seed 0).
    "closed_loop": _config(
        "closed_loop",
        mode="closed_loop",
        signature_input=True,
        imitation_signature_gain=1.02,
        max_trials=300,
        min_trials=300,
    ),
    # A CP for shadow mode (the paper's validation protocol) learnt by imitation of an
    # anticipating version of VT4's law: signature seen 4 samples ahead, the neighbours'
    # mean extrapolated 4.5 samples ahead, signature weight x0.925 (calibrated for VT4 on
    # calibration seeds, docs/lab/experiments.md, "Shadow mode: an anticipating law to
    # imitate"). In shadow mode nobody
    # follows the CP, so VT4's own law would lag VT4. Shipped as pretrained_cp.pt.
    "shadow": _config(
        "shadow",
        signature_input=True,
        signature_lead=4,
        target_lead=4,
        imitation_lead=4,
        imitation_extrapolation=4.5,
        imitation_signature_gain=0.925,
        max_trials=300,
        min_trials=300,
    ),
    # The paper's deep Q-learning with the original's hyper-parameters (docs/original.md).
    "paper": _config(
        "paper",
        optimizer="sgd",
        lr=0.1,
        momentum=0.95,
        matlab_momentum=True,
        loss="mse_all",
        double_dqn=False,
        input_scaling="unit",
        learning_starts=32,
        max_trials=1500,
    ),
    # Deep Q-learning beyond the paper (the `default` preset until version 0.2): the CP
    # carries its own draw of the target's motor signature and learns from a detached
    # copy of the target with that signature, rewarded against the copy's state a few
    # samples ahead (anticipation: in shadow mode nobody follows the CP, while the
    # target's neighbours follow the target), the signature seen as far ahead. The lead is
    # calibrated per target (learn/anticipation.py): 6 samples = 0.18 s for the built-in
    # VT4. It passed the gate on the paper's validation seed but is not equivalent to VT4
    # on fresh seeds (docs/method.md, "Finding: imitation, not Q-learning"). `cyberplayer
    # emulate` trains it.
    "dqn_signature": _config(
        "dqn_signature",
        signature_input=True,
        signature_lead=6,
        target_lead=6,
        anticipation="calibrated",
        max_trials=1000,
        min_trials=1000,
    ),
}


def resolve_preset_name(name: str) -> str:
    """``name``, or the preset an old name now means (a ``DeprecationWarning``); a
    one-line error for an unknown name."""
    if name in RENAMED_PRESETS:
        new = RENAMED_PRESETS[name]
        warnings.warn(
            f"training preset {name!r} is now called {new!r}",
            DeprecationWarning,
            stacklevel=3,
        )
        return new
    if name not in PRESETS:
        raise CyberplayerError(
            f"unknown training preset {name!r}; choose one of {', '.join(PRESETS)}"
        )
    return name


def preset(name: str, **overrides: Any) -> TrainingConfig:
    """A named preset, with flat-key overrides (as ``--set`` names them)."""
    name = resolve_preset_name(name)
    if ("target_lead" in overrides or "signature_lead" in overrides) and (
        "anticipation" not in overrides
    ):
        overrides = {**overrides, "anticipation": "fixed"}  # an explicit lead is meant
    if "action_scale" in overrides and "action_range" not in overrides:
        overrides = {**overrides, "action_range": "fixed"}  # an explicit scale is meant
    if "preset" in overrides:
        raise CyberplayerError("preset is the preset's name, not an override")
    return PRESETS[name].replace(**overrides)


def DQNConfig(**flat: Any) -> TrainingConfig:
    """Deprecated: the flat configuration of version 0.1; use :class:`TrainingConfig`
    (``TrainingConfig.from_dict(flat)`` takes the same keyword names)."""
    warnings.warn(
        "DQNConfig is deprecated; use TrainingConfig.from_dict", DeprecationWarning, stacklevel=2
    )
    return TrainingConfig.from_dict(flat)


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``KEY=VALUE`` strings (``--set``) -> typed flat overrides (:data:`FLAT_KEYS` and
    ``algorithm``)."""
    defaults = TrainingConfig().to_dict()
    keys = [k for k in defaults if k != "preset"]
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or key not in keys:
            raise CyberplayerError(
                f"--set {item!r}: expected KEY=VALUE with KEY one of {', '.join(keys)}"
            )
        default = defaults[key]
        try:
            if isinstance(default, bool):
                if text.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(text)
                value: Any = text.lower() in ("true", "1")
            elif isinstance(default, int):
                value = int(text)
            elif isinstance(default, float):
                value = float(text)
            elif isinstance(default, list):
                value = tuple(type(default[0])(v) for v in text.split(","))
            else:
                value = text
        except ValueError:
            raise CyberplayerError(f"--set {item!r}: {text!r} is not a valid {key}") from None
        out[key] = value
    return out
