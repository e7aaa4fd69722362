"""Training configuration of the cyber player: :class:`DQNConfig`, its valid ranges and
the named presets (:data:`PRESETS`, :func:`preset`, :func:`parse_overrides`).

Every field has a stated valid range or set of choices, checked in one place
(``DQNConfig.__post_init__``) before any work starts.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from cyberplayer.core.constants import MODES, n_steps
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game.group import Group
from cyberplayer.game.presets import GROUPS
from cyberplayer.learn.numpy_learner import LOSSES, OPTIMIZERS
from cyberplayer.learn.qnet import HIDDEN
from cyberplayer.policy.observation import INPUT_SCALINGS

#: Choices of :attr:`DQNConfig.anticipation`.
ANTICIPATION = ("fixed", "calibrated")
#: Choices of :attr:`DQNConfig.action_range`.
ACTION_RANGES = ("fixed", "target")


@dataclass(frozen=True)
class DQNConfig:
    """Hyper-parameters of one training run (every field is written to the model's metadata).

    Attributes
    ----------
    preset : str
        Name of the preset this configuration came from.
    max_neighbours : int
        Neighbour slots ``N`` of the observation (``4N`` inputs).
    group : str
        VT group preset of the training trials (paper: ``training`` = VT1..VT4), or a
        members list, target last (``"1*2,2*2,3*2,5*3,6*3,7*3,4"``: 16 players).
    topology : str
        Graph of the training trials (paper: ``random``, new per trial).
    trial_s : float
        Trial length, s (paper: 15 s = 510 samples).
    buffer_size : int
        Replay capacity, transitions.
    batch_size : int
        Mini-batch size.
    target_update : int
        Env steps between target-network refreshes.
    gamma : float
        Discount factor.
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
    loss : str
        ``"mse"``, ``"huber"`` or ``"mse_all"`` (see :mod:`cyberplayer.learn.numpy_learner`).
    double_dqn : bool
        Double-DQN targets.
    input_scaling : str
        ``"unit"`` (min-max from [0, 1] to [-1, 1], like the published network) or
        ``"physical"`` (each input's range to [-1, 1]); the table of
        :mod:`cyberplayer.policy.observation`.
    epsilon_start, epsilon_decay, epsilon_min : float
        Exploration: epsilon multiplied by ``epsilon_decay`` after every trial.
    learning_starts : int
        Transitions collected before the first update.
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
    reward_weights : tuple
        ``(a, b, eta)`` of paper Eq. 1.
    signature_input : bool
        Beyond the paper: give the CP its own motor-signature velocity as one extra input
        (the target's own signature during training; an independent draw from the
        target's signature model in validation and play), so that it can carry the
        target's individual variability instead of only the group's mean response.
    signature_lead : int
        The signature input is the CP's signature velocity this many samples ahead (its
        own intended motion, known in advance).
    signature_training : str
        Source of the CP's signature during training: ``"detached"`` (default; see
        :data:`cyberplayer.envs.mirror_game.CP_SIGNATURES`) or ``"target"``.
    target_lead : int
        Reward against the target's state this many samples ahead (anticipation; 0 in
        the paper).
    anticipation : str
        ``"fixed"``: use ``target_lead`` and ``signature_lead`` as given; ``"calibrated"``:
        set both to the lead :func:`cyberplayer.learn.anticipation.calibrate_lead`
        measures for this target and group (recorded in the model's metadata; only for a
        signature-driven CP learning from a detached copy, else as ``"fixed"``). Setting
        either lead in :func:`preset` overrides implies ``"fixed"``.
    mode : str
        Coupling of the training trials (:data:`cyberplayer.envs.mirror_game.MODES`):
        ``"shadow"`` (the paper: nobody observes the CP) or ``"closed_loop"`` (the CP in the
        target's seat, observed by the target's neighbours, as when people play with it;
        the reward reference is then the shadow target; ``target_lead`` must be 0 and
        ``"calibrated"`` anticipation leaves the leads as given).
    imitation_trials : int
        Beyond the paper: the first this many trials learn by imitation of the target VT's
        control law at the states the CP visits (:mod:`cyberplayer.learn.imitation`)
        instead of by Q-learning; needs ``signature_input``, with the signature lead equal
        to ``imitation_lead``.
    imitation_lead : int
        The imitated law anticipates: it sees the signature this many samples ahead (0:
        the target's own law; shadow mode needs a lead, see docs/method.md, "Finding:
        the shadow-mode bound").
    imitation_extrapolation : float
        ... and the neighbours' mean position extrapolated this many samples ahead
        (-1: as ``imitation_lead``).
    imitation_extrapolation_by_count : str
        ... or one extrapolation per number of the target's real neighbours, 1 to
        ``max_neighbours``, comma-separated (e.g. ``"1.5,2.8,5.2,5.7,7.5,6.5"`` for six
        slots; empty: ``imitation_extrapolation`` for every count).
    imitation_signature_gain : float
        The imitated law's signature weight ``theta_s`` is the target's times this
        (1: the target's own law).
    imitation_hold : str
        The acceleration the imitated law holds over a step
        (:data:`cyberplayer.learn.vt_player.HOLDS`): ``"start"`` (its value at the start)
        or ``"matched"`` (the constant acceleration that ends the CP's step nearest the
        VT's state; needed for fast movers).
    target_degrees : str
        How a training trial's random graph sets the target's number of neighbours
        (:data:`cyberplayer.envs.mirror_game.TARGET_DEGREES`): ``"graph"`` (default: as the
        topology draws it, as validation does) or ``"uniform"`` (uniform on 1..N, the
        target's edges redrawn: a CP with many slots then sees few and many neighbours as
        often as the middle counts; docs/method.md, "Finding: group size").
    target_signature : str
        A signature file (fitted ``.npz``, ``.csv`` recording, ...; see
        :func:`cyberplayer.game.signature.load`) for the target VT instead of its built-in
        signature: a CP that emulates a VT built from a person's recording.
    group_signatures : str
        Person-derived VTs among the CP's neighbours: ``"VTk=FILE;VTj=FILE2"`` gives every
        member VTk of the group (not the target, the last member) the signature of FILE
        (any file :func:`cyberplayer.game.signature.load` reads); ``"#i=FILE"`` gives it to the
        i-th member alone (1-based), so that each member can be another person. Entries
        apply in order, a later one winning. Validate and assess such a CP with the same
        ``--signature VTk=FILE`` / ``--signature '#i=FILE'`` options.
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
    """

    preset: str = "default"
    max_neighbours: int = 3
    group: str = "training"
    topology: str = "random"
    trial_s: float = 15.0
    buffer_size: int = 200_000
    batch_size: int = 32
    target_update: int = 150
    gamma: float = 0.95
    optimizer: str = "adam"
    lr: float = 1e-4
    momentum: float = 0.0
    matlab_momentum: bool = False
    loss: str = "huber"
    double_dqn: bool = True
    input_scaling: str = "physical"
    epsilon_start: float = 1.0
    epsilon_decay: float = 0.9
    epsilon_min: float = 0.1
    learning_starts: int = 1000
    max_trials: int = 1500
    min_trials: int = 300
    stop_rms_gap: float = 0.005
    stop_window: int = 20
    checkpoint_every: int = 100
    reward_weights: tuple[float, float, float] = (0.7, 0.3, 1e-4)
    hidden: tuple[int, ...] = field(default=HIDDEN)
    signature_input: bool = False
    signature_lead: int = 0
    signature_training: str = "detached"
    target_signature: str = ""
    group_signatures: str = ""
    target_lead: int = 0
    anticipation: str = "fixed"
    mode: str = "shadow"
    imitation_trials: int = 0
    imitation_lead: int = 0
    imitation_extrapolation: float = -1.0
    imitation_extrapolation_by_count: str = ""
    imitation_signature_gain: float = 1.0
    imitation_hold: str = "start"
    target_degrees: str = "graph"
    action_scale: float = 1.0
    action_range: str = "fixed"

    def __post_init__(self) -> None:
        # Every field is checked here, before any work starts: one line naming the field,
        # its value and its valid range (the table is _RANGES, the choices _CHOICES).
        for name, choices in _choices().items():
            if getattr(self, name) not in choices:
                raise CyberplayerError(
                    f"unknown {name} {getattr(self, name)!r}; choose one of "
                    f"{', '.join(map(str, choices))}"
                )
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
        for name, (lo, hi, kind) in _RANGES.items():
            _check_range(name, getattr(self, name), lo, hi, kind)
        if not self.epsilon_min <= self.epsilon_start:
            raise CyberplayerError(
                f"epsilon_min ({self.epsilon_min}) must not exceed "
                f"epsilon_start ({self.epsilon_start})"
            )
        if self.batch_size > self.buffer_size:
            raise CyberplayerError(
                f"batch_size ({self.batch_size}) must not exceed buffer_size ({self.buffer_size})"
            )
        weights = tuple(self.reward_weights)
        if len(weights) != 3 or not all(_is_number(w) and 0 <= w < 1e6 for w in weights):
            raise CyberplayerError(
                f"reward_weights must be three numbers in [0, 1e6) (a, b, "
                f"eta), got {self.reward_weights!r}"
            )
        hidden = tuple(self.hidden)
        if not 1 <= len(hidden) <= 8 or not all(_is_int(h) and 1 <= h <= 4096 for h in hidden):
            raise CyberplayerError(
                f"hidden must be 1 to 8 layer sizes in 1..4096, got {self.hidden!r}"
            )
        if not self.imitation_trials and (
            self.imitation_lead != 0
            or self.imitation_signature_gain != 1.0
            or self.imitation_extrapolation != -1.0
            or self.imitation_extrapolation_by_count
            or self.imitation_hold != "start"
        ):
            raise CyberplayerError(
                "imitation_lead, imitation_extrapolation(_by_count), imitation_signature_gain "
                "and imitation_hold need imitation_trials > 0"
            )
        self.imitation_extrapolations()  # one-line error for a malformed list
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

    def imitation_extrapolations(self) -> tuple[float, ...] | None:
        """``imitation_extrapolation_by_count`` as numbers (None when empty); a one-line
        error unless it holds ``max_neighbours`` numbers in [0, 200]."""
        text = self.imitation_extrapolation_by_count
        if not isinstance(text, str):
            raise CyberplayerError(
                f"imitation_extrapolation_by_count must be text such as '1.5,2.8,5.2', got {text!r}"
            )
        if not text.strip():
            return None
        try:
            values = tuple(float(t) for t in text.split(","))
        except ValueError:
            values = ()
        if len(values) != self.max_neighbours or not all(0 <= x <= 200 for x in values):
            raise CyberplayerError(
                f"imitation_extrapolation_by_count must be "
                f"{self.max_neighbours} comma-separated numbers in [0, 200] "
                f"(one per neighbour count), got {text!r}"
            )
        return values

    def training_group(self) -> Group:
        """The group of the training trials: ``group`` parsed with ``topology``, the
        neighbours' ``group_signatures`` and the ``target_signature`` (the one place the
        text becomes a :class:`~cyberplayer.game.group.Group`); a one-line error for a bad
        member, a malformed entry, a key that is not among the target's neighbours, or a
        missing file."""
        return Group.parse(
            self.group,
            topology=self.topology,
            neighbour_signatures=self.group_signatures,
            target_signature=self.target_signature,
        )

    def group_signature_files(self) -> dict[str, str]:
        """``group_signatures`` as {key: file} in the order given (``"VTk"``: every copy of
        VT k; ``"#i"``: the i-th member alone), checked as :meth:`training_group` does."""
        return self.training_group().neighbour_signature_files()

    @property
    def torch_lr(self) -> float:
        """Learning rate in PyTorch's convention."""
        return self.lr * (1.0 - self.momentum) if self.matlab_momentum else self.lr

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary."""
        d = asdict(self)
        d["reward_weights"] = list(self.reward_weights)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DQNConfig:
        """Inverse of :meth:`to_dict` (unknown keys are an error)."""
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise CyberplayerError(f"unknown configuration keys: {', '.join(sorted(unknown))}")
        d = dict(d)
        if "reward_weights" in d:
            d["reward_weights"] = tuple(d["reward_weights"])
        if "hidden" in d:
            d["hidden"] = tuple(d["hidden"])
        return cls(**d)


#: Valid range of every numeric field of DQNConfig: (low, high, kind), bounds included;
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
    "action_scale": (0.25, 16.0, "float"),
}


def _choices() -> dict[str, tuple[Any, ...]]:
    from cyberplayer.envs.mirror_game import TARGET_DEGREES
    from cyberplayer.game.graphs import TOPOLOGIES
    from cyberplayer.learn.vt_player import HOLDS

    return {
        "anticipation": tuple(ANTICIPATION),
        "action_range": tuple(ACTION_RANGES),
        "mode": MODES,
        "optimizer": tuple(OPTIMIZERS),
        "loss": tuple(LOSSES),
        "input_scaling": INPUT_SCALINGS,
        "topology": tuple(t for t in TOPOLOGIES if t != "custom"),
        "signature_training": ("detached", "target"),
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


PRESETS: dict[str, DQNConfig] = {
    "paper": DQNConfig(
        preset="paper",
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
    # Beyond the paper: the CP carries its own draw of the target's motor signature and
    # learns from a detached copy of the target with that signature, rewarded against the
    # copy's state a few samples ahead (anticipation: in shadow mode nobody follows the CP,
    # while the target's neighbours follow the target), the signature seen as far ahead.
    # The lead is calibrated per target (agents/anticipation.py): 6 samples = 0.18 s for
    # the built-in VT4. See docs/method.md, "How a CP is made", for what this changes.
    "default": DQNConfig(
        preset="default",
        signature_input=True,
        signature_lead=6,
        target_lead=6,
        anticipation="calibrated",
        max_trials=1000,
        min_trials=1000,
    ),
    # A CP for shadow mode (the paper's validation protocol) learnt by imitation of an
    # anticipating version of VT4's law: signature seen 4 samples ahead, the neighbours'
    # mean extrapolated 4.5 samples ahead, signature weight x0.925 (calibrated for VT4 on
    # calibration seeds, docs/lab/experiments.md, "Shadow mode: an anticipating law to
    # imitate"). In shadow mode nobody
    # follows the CP, so VT4's own law would lag VT4.
    "shadow": DQNConfig(
        preset="shadow",
        signature_input=True,
        signature_lead=4,
        target_lead=4,
        imitation_trials=300,
        imitation_lead=4,
        imitation_extrapolation=4.5,
        imitation_signature_gain=0.925,
        max_trials=300,
        min_trials=300,
    ),
    # A CP for closed loop (the CP in VT4's seat, its neighbours following it, as in play
    # with people), learnt by imitation of VT4's control law at the states it visits
    # (agents/imitation.py); no anticipation lead. docs/method.md, "Finding: imitation, not
    # Q-learning", for why (Q-learning in closed loop gives a CP more coordinated than VT4).
    # The signature weight x1.02 centres K and RMS on VT4's (chosen on development seeds,
    # same section); with x1 the CP was about 0.09 sd more correlated than VT4.
    "closed_loop": DQNConfig(
        preset="closed_loop",
        mode="closed_loop",
        signature_input=True,
        imitation_trials=300,
        imitation_signature_gain=1.02,
        max_trials=300,
        min_trials=300,
    ),
}


def preset(name: str, **overrides: Any) -> DQNConfig:
    """A named preset, with field overrides."""
    if name not in PRESETS:
        raise CyberplayerError(
            f"unknown training preset {name!r}; choose one of {', '.join(PRESETS)}"
        )
    if ("target_lead" in overrides or "signature_lead" in overrides) and (
        "anticipation" not in overrides
    ):
        overrides = {**overrides, "anticipation": "fixed"}  # an explicit lead is meant
    if "action_scale" in overrides and "action_range" not in overrides:
        overrides = {**overrides, "action_range": "fixed"}  # an explicit scale is meant
    try:
        return replace(PRESETS[name], **overrides)
    except TypeError as exc:
        raise CyberplayerError(str(exc)) from None


def parse_overrides(items: Sequence[str]) -> dict[str, Any]:
    """``KEY=VALUE`` strings (``--set``) -> typed :class:`DQNConfig` overrides."""
    types = {f.name: f.type for f in fields(DQNConfig)}
    defaults = DQNConfig()
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or key not in types or key == "preset":
            valid = ", ".join(k for k in types if k != "preset")
            raise CyberplayerError(f"--set {item!r}: expected KEY=VALUE with KEY one of {valid}")
        default = getattr(defaults, key)
        try:
            if isinstance(default, bool):
                if text.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(text)
                value: Any = text.lower() in ("true", "1")
            elif isinstance(default, int):
                value = int(text)
            elif isinstance(default, float):
                value = float(text)
            elif isinstance(default, tuple):
                value = tuple(type(default[0])(v) for v in text.split(","))
            else:
                value = text
        except ValueError:
            raise CyberplayerError(f"--set {item!r}: {text!r} is not a valid {key}") from None
        out[key] = value
    return out
