"""Deep-Q training of the cyber player (paper sections 3.2 and 4.1).

The CP plays 15 s trials of the mirror game in a group of virtual trainers (VT1..VT4, a
new random graph per trial) in *shadow* mode: it observes the target VT4's neighbours and
is rewarded for moving like VT4 (paper Eq. 1 with a = 0.7, b = 0.3, eta = 1e-4). After every
step one mini-batch from the replay buffer updates the network (Eq. 2); the target network
is refreshed every 150 steps; epsilon is multiplied by 0.9 after every trial down to 0.1.

Training stops at the paper's termination criterion, ``|RMS_TP,i - RMS_CP,i| <= epsilon``
for every real neighbour ``i`` of the target, here averaged over a moving window of
trials (see :meth:`DQNTrainer.converged`), or at a trial cap.

Presets (:data:`PRESETS`):

``paper``
    The original's hyper-parameters (docs/original.md): buffer 200,000, batch 32, target
    refresh 150 steps, discount 0.95, gradient descent with momentum, learning rate 0.1
    and momentum 0.95 with MATLAB's ``traingdm`` semantics, MATLAB's ``mse`` over all
    nine outputs, min-max input scaling fitted to [0, 1] as in the published network.
``default``
    Same algorithm and network; Adam (lr 1e-4), Huber loss on the taken action, double
    DQN, inputs scaled by their physical ranges, a fixed budget of 1000 trials, and a
    *signature-driven* CP (beyond the paper): one extra input, the CP's own draw of the
    target's motor signature seen a few samples ahead, learnt against a detached copy of
    the target carrying that signature, with the reward taken as far ahead (the lead is
    calibrated per target, :mod:`cyberplayer.agents.anticipation`: 0.18 s for the
    built-in VT4, 0.03-0.09 s for slow human movers). A CP of the
    paper's architecture, trained well, coordinates *better* than the target (it cannot
    see the target's signature-driven deviations); this one is statistically
    indistinguishable from it (README, docs/experiments.md).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..constants import n_steps
from ..envs.mirror_game import MODES, VectorMirrorGame
from ..errors import CyberplayerError
from ..files import sha256_file
from ..policy import ACTIONS, MinMaxScaling, MLPPolicy, observation_size
from .anticipation import LeadCalibration, calibrate_lead
from .imitation import expert_scores
from .numpy_learner import LOSSES, OPTIMIZERS, FastQLearner
from .qnet import HIDDEN, init_params, layer_sizes
from .replay import ReplayBuffer
from .vt_player import VirtualTrainerPlayer


class TrainingDiverged(CyberplayerError):
    """Q-values became NaN or exploded; the last good checkpoint is kept."""


#: Choices of :attr:`DQNConfig.anticipation`.
ANTICIPATION = ("fixed", "calibrated")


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
        VT group preset of the training trials (paper: ``training`` = VT1..VT4).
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
        ``"mse"``, ``"huber"`` or ``"mse_all"`` (see :mod:`cyberplayer.agents.numpy_learner`).
    double_dqn : bool
        Double-DQN targets.
    input_scaling : str
        ``"unit"`` (min-max from [0, 1] to [-1, 1], like the published network) or
        ``"physical"`` (positions from [-0.5, 0.5], velocities from [-2, 2], errors from
        twice those ranges, to [-1, 1]).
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
        Trials between checkpoints.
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
        set both to the lead :func:`cyberplayer.agents.anticipation.calibrate_lead`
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
        control law at the states the CP visits (:mod:`cyberplayer.agents.imitation`)
        instead of by Q-learning; needs ``signature_input``, with the signature lead equal
        to ``imitation_lead``.
    imitation_lead : int
        The imitated law anticipates: it sees the signature this many samples ahead (0:
        the target's own law; shadow mode needs a lead, see docs/experiments.md).
    imitation_extrapolation : float
        ... and the neighbours' mean position extrapolated this many samples ahead
        (-1: as ``imitation_lead``).
    imitation_signature_gain : float
        The imitated law's signature weight ``theta_s`` is the target's times this
        (1: the target's own law).
    target_signature : str
        A signature file (fitted ``.npz``, ``.csv`` recording, ...; see
        :func:`cyberplayer.signature.load`) for the target VT instead of its built-in
        signature: a CP that emulates a VT built from a person's recording.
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
    checkpoint_every: int = 25
    reward_weights: tuple[float, float, float] = (0.7, 0.3, 1e-4)
    hidden: tuple[int, ...] = field(default=HIDDEN)
    signature_input: bool = False
    signature_lead: int = 0
    signature_training: str = "detached"
    target_signature: str = ""
    target_lead: int = 0
    anticipation: str = "fixed"
    mode: str = "shadow"
    imitation_trials: int = 0
    imitation_lead: int = 0
    imitation_extrapolation: float = -1.0
    imitation_signature_gain: float = 1.0

    def __post_init__(self) -> None:
        # Every field is checked here, before any work starts: one line naming the field,
        # its value and its valid range (the table is _RANGES, the choices _CHOICES).
        for name, choices in _choices().items():
            if getattr(self, name) not in choices:
                raise CyberplayerError(f"unknown {name} {getattr(self, name)!r}; choose one of "
                                       f"{', '.join(map(str, choices))}")  # fmt: skip
        for name, (lo, hi, kind) in _RANGES.items():
            _check_range(name, getattr(self, name), lo, hi, kind)
        if not self.epsilon_min <= self.epsilon_start:
            raise CyberplayerError(f"epsilon_min ({self.epsilon_min}) must not exceed "
                                   f"epsilon_start ({self.epsilon_start})")  # fmt: skip
        if self.batch_size > self.buffer_size:
            raise CyberplayerError(f"batch_size ({self.batch_size}) must not exceed buffer_size "
                                   f"({self.buffer_size})")  # fmt: skip
        weights = tuple(self.reward_weights)
        if len(weights) != 3 or not all(_is_number(w) and 0 <= w < 1e6 for w in weights):
            raise CyberplayerError(f"reward_weights must be three numbers in [0, 1e6) (a, b, "
                                   f"eta), got {self.reward_weights!r}")  # fmt: skip
        hidden = tuple(self.hidden)
        if not 1 <= len(hidden) <= 8 or not all(_is_int(h) and 1 <= h <= 4096 for h in hidden):
            raise CyberplayerError(f"hidden must be 1 to 8 layer sizes in 1..4096, got "
                                   f"{self.hidden!r}")  # fmt: skip
        if not self.imitation_trials and (
            self.imitation_lead != 0
            or self.imitation_signature_gain != 1.0
            or self.imitation_extrapolation != -1.0
        ):
            raise CyberplayerError(
                "imitation_lead, imitation_extrapolation and imitation_signature_gain need "
                "imitation_trials > 0"
            )
        if self.mode == "closed_loop" and self.target_lead:
            raise CyberplayerError(f"target_lead must be 0 in closed_loop mode (the future "
                                   f"depends on the CP), got {self.target_lead}")  # fmt: skip
        samples = n_steps(self.trial_s)
        for name in ("target_lead", "signature_lead"):
            if getattr(self, name) >= samples:
                raise CyberplayerError(f"{name} must be below the trial's {samples} samples, "
                                       f"got {getattr(self, name)}")  # fmt: skip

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
}


def _choices() -> dict[str, tuple[Any, ...]]:
    from ..graphs import TOPOLOGIES
    from ..presets import GROUPS

    return {
        "anticipation": tuple(ANTICIPATION),
        "mode": MODES,
        "optimizer": tuple(OPTIMIZERS),
        "loss": tuple(LOSSES),
        "input_scaling": ("unit", "physical"),
        "group": tuple(GROUPS),
        "topology": tuple(t for t in TOPOLOGIES if t != "custom"),
        "signature_training": ("detached", "target"),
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
    # the built-in VT4. See docs/experiments.md for what this changes in validation.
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
    # calibration seeds, docs/experiments.md, "Towards equivalence"). In shadow mode nobody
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
    # (agents/imitation.py); no anticipation lead. docs/experiments.md, "Towards
    # equivalence", for why (Q-learning in closed loop gives a CP more coordinated than VT4).
    "closed_loop": DQNConfig(
        preset="closed_loop",
        mode="closed_loop",
        signature_input=True,
        imitation_trials=300,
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


def input_scaling(kind: str, max_neighbours: int, signature_inputs: int = 0) -> MinMaxScaling:
    """The observation scaling of a preset, for ``N`` neighbour slots.

    ``"unit"`` maps [0, 1] to [-1, 1] for every input (the published network's stored
    settings look fitted to random data in [0, 1], docs/original.md); ``"physical"`` maps each
    input's natural range to [-1, 1]: positions [-0.5, 0.5], velocities [-2, 2], position
    errors [-1, 1], velocity errors [-4, 4].
    """
    n = observation_size(max_neighbours) + signature_inputs
    if kind == "unit":
        return MinMaxScaling.from_range(np.zeros(n), np.ones(n))
    half = np.tile([0.5, 2.0], max_neighbours)
    span = np.concatenate([half, 2 * half, np.full(signature_inputs, 2.0)])
    return MinMaxScaling.from_range(-span, span)


@dataclass
class TrialLog:
    """One row of ``training.csv``."""

    trial: int
    epsilon: float
    steps: int
    total_steps: int
    mean_reward: float
    mean_loss: float
    max_abs_q: float
    n_neighbours: int
    rms_vt: list[float]
    rms_cp: list[float]
    rms_gap: float
    rms_gap_max: float
    moving_gap: float
    steps_per_s: float
    wall_s: float

    def row(self, n_slots: int) -> dict[str, Any]:
        """Flat dictionary for CSV (missing neighbour slots as empty)."""
        d: dict[str, Any] = {
            k: getattr(self, k)
            for k in ("trial", "epsilon", "steps", "total_steps", "mean_reward", "mean_loss",
                      "max_abs_q", "n_neighbours")
        }  # fmt: skip
        for i in range(n_slots):
            d[f"rms_vt_{i + 1}"] = self.rms_vt[i] if i < len(self.rms_vt) else ""
            d[f"rms_cp_{i + 1}"] = self.rms_cp[i] if i < len(self.rms_cp) else ""
        d.update(rms_gap=self.rms_gap, rms_gap_max=self.rms_gap_max, moving_gap=self.moving_gap,
                 steps_per_s=self.steps_per_s, wall_s=self.wall_s)  # fmt: skip
        return d


_CALIBRATIONS: dict[tuple[Any, ...], LeadCalibration] = {}


def lead_calibration(config: DQNConfig) -> LeadCalibration:
    """The calibrated anticipation lead for ``config``'s target and group (memoised).

    Depends on the group, topology, neighbour slots and target signature (its file's
    content), not on the training seed.
    """
    from .. import presets
    from ..signature import load as load_signature

    sig_key = sha256_file(config.target_signature) if config.target_signature else ""
    key = (config.group, config.topology, config.max_neighbours, sig_key)
    if key not in _CALIBRATIONS:
        members = presets.group(config.group)
        if config.target_signature:
            members[-1] = replace(members[-1], signature=load_signature(config.target_signature))
        _CALIBRATIONS[key] = calibrate_lead(
            members, topology=config.topology, max_neighbours=config.max_neighbours
        )
    return _CALIBRATIONS[key]


def _checkpoint_hash(arrays: dict[str, NDArray[Any]], header: dict[str, Any]) -> str:
    """SHA-256 of a checkpoint's arrays (name, dtype, shape, bytes) and header (without the
    hash itself), stored in the header and checked on resume."""
    import hashlib

    h = hashlib.sha256()
    for k in sorted(arrays):
        if k == "header":
            continue
        a = np.ascontiguousarray(arrays[k])
        h.update(f"{k}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    h.update(json.dumps({k: v for k, v in header.items() if k != "sha256"},
                        sort_keys=True).encode())  # fmt: skip
    return h.hexdigest()


def _read_checkpoint(path: Path) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
    """A checkpoint's arrays and header, its integrity checked (one line if not)."""
    import zipfile

    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        header = json.loads(str(data.pop("header")))
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        raise CyberplayerError(f"{path}: not a readable training checkpoint ({exc})") from None
    if not isinstance(header, dict) or header.get("format") != "cyberplayer-dqn-checkpoint":
        raise CyberplayerError(f"{path}: not a cyberplayer training checkpoint")
    if "sha256" not in header or _checkpoint_hash(data, header) != header["sha256"]:
        raise CyberplayerError(f"{path}: checkpoint is corrupted (content hash mismatch)")
    return data, header


def trial_seed(seed: int, trial: int) -> int:
    """Environment seed of training trial ``trial`` (independent of any other state)."""
    return int(np.random.SeedSequence([seed, trial]).generate_state(1)[0])


class DQNTrainer:
    """Trains a cyber player with deep Q-learning.

    Parameters
    ----------
    config : DQNConfig
    seed : int
        Root seed: network initialisation, exploration, replay sampling and trials.
    """

    def __init__(self, config: DQNConfig, seed: int = 0, backend: str = "numpy"):
        self.config = config
        self.backend = backend
        self.seed = int(seed)
        N = config.max_neighbours
        self.signature_inputs = 1 if config.signature_input else 0
        self.n_inputs = observation_size(N) + self.signature_inputs
        self.sizes = layer_sizes(self.n_inputs, len(ACTIONS), config.hidden)
        root = np.random.SeedSequence(self.seed)
        init_ss, self._rng_ss = root.spawn(2)
        self.rng = np.random.default_rng(self._rng_ss)
        self.scaling = input_scaling(config.input_scaling, N, self.signature_inputs)
        if backend not in ("numpy", "torch"):
            raise CyberplayerError(f"unknown backend {backend!r}; choose numpy or torch")
        learner_cls: Any = FastQLearner
        if backend == "torch":
            from .torch_learner import TorchQLearner

            learner_cls = TorchQLearner
        self.learner = learner_cls(
            self.sizes,
            init_params(self.sizes, np.random.default_rng(init_ss)),
            gamma=config.gamma,
            lr=config.torch_lr,
            optimizer=config.optimizer,
            momentum=config.momentum,
            loss=config.loss,
            double_dqn=config.double_dqn,
            in_offset=self.scaling.xoffset,
            in_gain=self.scaling.gain,
            in_ymin=self.scaling.ymin,
        )
        self.buffer = ReplayBuffer(config.buffer_size, self.n_inputs)
        #: The leads in use (``config``'s, or the calibrated one) and the calibration.
        self.calibration: LeadCalibration | None = None
        self.target_lead, self.signature_lead = config.target_lead, config.signature_lead
        # The calibration measures the lag of the detached copy the CP learns from.
        if (
            config.anticipation == "calibrated"
            and config.signature_input
            and config.signature_training == "detached"
            and config.mode == "shadow"
        ):
            self.calibration = lead_calibration(config)
            self.target_lead = self.signature_lead = self.calibration.lead
        if config.imitation_trials and backend != "numpy":
            raise CyberplayerError("imitation_trials need the numpy backend")
        if config.imitation_trials and not (
            config.signature_input and self.signature_lead == config.imitation_lead
        ):
            raise CyberplayerError("imitation_trials need signature_input=true and a signature "
                                   f"lead of imitation_lead = {config.imitation_lead} (got "
                                   f"{self.signature_lead})")  # fmt: skip
        members = None
        if config.target_signature:
            from .. import presets
            from ..signature import load as load_signature

            members = presets.group(config.group)
            sig = load_signature(config.target_signature)
            members[-1] = replace(members[-1], signature=sig)
        self.game = VectorMirrorGame(
            1,
            max_neighbours=N,
            group=None if members is not None else config.group,
            members=members,
            topology=config.topology,
            duration_s=config.trial_s,
            mode=config.mode,
            reward_weights=config.reward_weights,
            cp_signature=config.signature_training if config.signature_input else None,
            cp_signature_lead=self.signature_lead,
            target_lead=self.target_lead,
        )
        #: The target's control law, for imitation trials.
        target_params = self.game.members[self.game.target].params
        self.expert = VirtualTrainerPlayer(
            replace(target_params,
                    theta_s=target_params.theta_s * config.imitation_signature_gain),
            N, lead=config.imitation_lead,
            extrapolation=(None if config.imitation_extrapolation < 0
                           else config.imitation_extrapolation),
        )  # fmt: skip
        self.epsilon = config.epsilon_start
        self.trial = 0
        self.total_steps = 0
        self.logs: list[TrialLog] = []
        self.wall_s = 0.0

    # ----------------------------------------------------------------- policy
    def policy(self) -> MLPPolicy:
        """The current greedy network as a :class:`~cyberplayer.policy.MLPPolicy`."""
        if self.backend == "torch":
            arrays = self.learner.flat_params()
        else:
            arrays = self.learner.online.copy_arrays()
        return MLPPolicy(
            weights=[a.astype(np.float64) for a in arrays[0::2]],
            biases=[a.astype(np.float64) for a in arrays[1::2]],
            max_neighbours=self.config.max_neighbours,
            input_scaling=self.scaling,
            name=f"cyberplayer-dqn-{self.config.preset}",
            metadata=self.metadata(),
            signature_inputs=self.signature_inputs,
        )

    def metadata(self) -> dict[str, Any]:
        """Model metadata (written with the model)."""
        from .. import __version__

        return {
            "format": "cyberplayer-dqn",
            "format_version": 1,
            "cyberplayer_version": __version__,
            "max_neighbours": self.config.max_neighbours,
            "signature_inputs": self.signature_inputs,
            "signature_lead": self.signature_lead,
            "target_lead": self.target_lead,
            **({"lead_calibration": self.calibration.to_dict()} if self.calibration else {}),
            "actions": ACTIONS.tolist(),
            "layer_sizes": self.sizes,
            "activation": "tanh",
            "input_scaling": self.scaling.to_dict(),
            "preset": self.config.preset,
            "config": self.config.to_dict(),
            "seed": self.seed,
            "trials": self.trial,
            "total_steps": self.total_steps,
            "train_wall_s": round(self.wall_s, 3),
            **(
                {"target_signature_sha256": sha256_file(self.config.target_signature)}
                if self.config.target_signature
                else {}
            ),
        }

    # ----------------------------------------------------------------- training
    def run_trial(self) -> TrialLog:
        """Play and learn one training trial; returns its log row."""
        cfg = self.config
        t0 = time.perf_counter()
        game, learner, buf, rng = self.game, self.learner, self.buffer, self.rng
        obs, _ = game.reset(seed=trial_seed(self.seed, self.trial))
        idx, mask = game.target_neighbours
        m = int(mask[0].sum())
        n_samples = game.n_samples
        cp_x = np.zeros(n_samples)
        vt_x = np.zeros((n_samples, len(game.members)))
        target = game.target
        act_idx = np.zeros(1, np.int64)
        rewards = 0.0
        losses = 0.0
        n_updates = 0
        max_q = 0.0
        eps = self.epsilon
        imitating = self.trial < cfg.imitation_trials
        k = 0
        while game.steps_left > 0:
            if rng.random() < eps:
                a = int(rng.integers(len(ACTIONS)))
            else:
                a = int(np.argmax(learner.q_values(obs)[0]))
            act_idx[0] = a
            next_obs, reward = game.step_unchecked(act_idx)
            k += 1
            x_cp, x_vt = game.positions()
            cp_x[k] = x_cp[0]
            vt_x[k] = x_vt[0]
            buf.add(obs[0], a, float(reward[0]), next_obs[0])
            rewards += float(reward[0])
            obs = next_obs
            self.total_steps += 1
            if len(buf) >= max(cfg.learning_starts, cfg.batch_size):
                b = buf.sample(cfg.batch_size, rng)
                if imitating:
                    st = learner.regression_update(b.obs, expert_scores(self.expert, b.obs))
                else:
                    st = learner.update(b.obs, b.action, b.reward, b.next_obs, b.bootstrap)
                if (
                    not (math.isfinite(st.loss) and math.isfinite(st.max_abs_q))
                    or st.max_abs_q > 1e4
                ):
                    raise TrainingDiverged(
                        f"training diverged at trial {self.trial} (step {k}): loss {st.loss:.3g}, "
                        f"max |Q| {st.max_abs_q:.3g}"
                    )
                losses += st.loss
                max_q = max(max_q, st.max_abs_q)
                n_updates += 1
            if self.total_steps % cfg.target_update == 0:
                learner.sync_target()
        # Paper's termination quantities: RMS of the target VT and of the CP against each
        # of the target's real neighbours over the trial.
        nbs = idx[0, :m]
        rms_vt = [float(np.sqrt(np.mean((vt_x[:, target] - vt_x[:, j]) ** 2))) for j in nbs]
        rms_cp = [float(np.sqrt(np.mean((cp_x - vt_x[:, j]) ** 2))) for j in nbs]
        # Signed: positive while the CP is further from the neighbours than the target VT.
        diffs = [c - v for v, c in zip(rms_vt, rms_cp, strict=True)]
        gap = float(np.mean(diffs))
        window = [lg.rms_gap for lg in self.logs[-(cfg.stop_window - 1) :]] + [gap]
        dt = time.perf_counter() - t0
        self.wall_s += dt
        log = TrialLog(
            trial=self.trial,
            epsilon=eps,
            steps=k,
            total_steps=self.total_steps,
            mean_reward=rewards / max(k, 1),
            mean_loss=losses / max(n_updates, 1),
            max_abs_q=max_q,
            n_neighbours=m,
            rms_vt=rms_vt,
            rms_cp=rms_cp,
            rms_gap=gap,
            rms_gap_max=float(max(abs(d) for d in diffs)),
            moving_gap=float(np.mean(window)),
            steps_per_s=k / dt,
            wall_s=self.wall_s,
        )
        self.logs.append(log)
        self.trial += 1
        self.epsilon = max(cfg.epsilon_min, eps * cfg.epsilon_decay)
        return log

    def converged(self) -> bool:
        """Termination criterion of paper section 3.2, on a moving window.

        The paper stops when ``|RMS_TP,i - RMS_CP,i| <= epsilon`` for every real neighbour
        ``i``: the CP is as close to each neighbour as the target is, no closer and no
        further (it emulates the target; it does not outperform it). Neighbours change with
        every random graph and one trial's RMS is noisy, so the criterion is applied to the
        mean over the last ``stop_window`` trials of the per-trial mean over neighbours of
        ``RMS_CP,i - RMS_TP,i``; exploration must have reached its floor.
        """
        cfg = self.config
        if self.trial < max(cfg.min_trials, cfg.stop_window) or not self.logs:
            return False
        return abs(self.logs[-1].moving_gap) <= cfg.stop_rms_gap and self.epsilon <= cfg.epsilon_min

    def train(
        self,
        *,
        on_trial: Callable[[TrialLog], None] | None = None,
        checkpoint: Callable[[DQNTrainer], None] | None = None,
        max_trials: int | None = None,
    ) -> str:
        """Train until the termination criterion or the trial cap; returns why it stopped."""
        cap = self.config.max_trials if max_trials is None else max_trials
        while self.trial < cap:
            log = self.run_trial()
            if on_trial is not None:
                on_trial(log)
            done = self.converged()
            if checkpoint is not None and (done or self.trial % self.config.checkpoint_every == 0):
                checkpoint(self)
            if done:
                return "converged"
        return "trial cap"

    # ----------------------------------------------------------------- state
    def state(self) -> dict[str, Any]:
        """Everything needed to continue exactly: arrays and a JSON-able header."""
        if self.backend != "numpy":
            raise CyberplayerError("checkpoints are implemented for the numpy backend only")
        header = {
            "format": "cyberplayer-dqn-checkpoint",
            "format_version": 1,
            "config": self.config.to_dict(),
            "seed": self.seed,
            "trial": self.trial,
            "total_steps": self.total_steps,
            "epsilon": self.epsilon,
            "wall_s": self.wall_s,
            "rng": self.rng.bit_generator.state,
            "logs": [asdict(lg) for lg in self.logs],
        }
        arrays: dict[str, NDArray[Any]] = {}
        for k, v in self.learner.state().items():
            arrays[f"learner_{k}"] = np.asarray(v)
        for k, v in self.buffer.state().items():
            arrays[f"replay_{k}"] = np.asarray(v)
        header["sha256"] = _checkpoint_hash(arrays, header)
        arrays["header"] = np.array(json.dumps(header))
        return arrays

    def save_checkpoint(self, path: str | Path) -> None:
        """Write the state atomically (temporary file, then rename)."""
        from ..files import atomic_path

        with atomic_path(path) as tmp, tmp.open("wb") as fh:
            np.savez(fh, **self.state())

    @classmethod
    def from_checkpoint(
        cls, path: str | Path, config: DQNConfig | None = None, *, max_trials: int | None = None
    ) -> DQNTrainer:
        """Continue a run exactly where its checkpoint left it.

        ``config``, when given, must equal the checkpoint's but for ``max_trials`` (a
        checkpoint from another preset or configuration is refused). The trial cap is the
        checkpoint's unless ``max_trials`` (or ``config``) gives another, to extend a run.
        """
        path = Path(path)
        data, header = _read_checkpoint(path)
        saved = DQNConfig.from_dict(header["config"])
        # The trial cap may change on resume (to extend a run); nothing else may.
        if max_trials is not None or config is not None:
            cap = max_trials if max_trials is not None else config.max_trials  # type: ignore[union-attr]
            if cap < int(header["trial"]):
                raise CyberplayerError(f"{path}: the run is at trial {header['trial']}, beyond "
                                       f"the cap of {cap} trials")  # fmt: skip
            saved = replace(saved, max_trials=cap)
        if config is not None:
            config = replace(config, max_trials=saved.max_trials)
        if config is not None and config != saved:
            diff = [
                f"{k}: checkpoint {getattr(saved, k)!r} vs {getattr(config, k)!r}"
                for k in (f.name for f in fields(DQNConfig))
                if getattr(saved, k) != getattr(config, k)
            ]
            raise CyberplayerError(
                f"{path}: checkpoint is from another configuration ({'; '.join(diff)})"
            )
        tr = cls(saved, seed=int(header["seed"]))
        try:
            tr.learner.load_state({k.removeprefix("learner_"): v for k, v in data.items()
                                   if k.startswith("learner_")})  # fmt: skip
            tr.buffer.load_state({k.removeprefix("replay_"): v for k, v in data.items()
                                  if k.startswith("replay_")})  # fmt: skip
            tr.rng.bit_generator.state = header["rng"]
            tr.trial = int(header["trial"])
            tr.total_steps = int(header["total_steps"])
            tr.epsilon = float(header["epsilon"])
            tr.wall_s = float(header["wall_s"])
            tr.logs = [TrialLog(**lg) for lg in header["logs"]]
        except (KeyError, TypeError, ValueError) as exc:
            raise CyberplayerError(f"{path}: checkpoint is incomplete ({exc!r})") from None
        if not (0 <= tr.trial <= saved.max_trials and len(tr.logs) == tr.trial
                and 0.0 <= tr.epsilon <= 1.0 and tr.total_steps >= 0):  # fmt: skip
            raise CyberplayerError(f"{path}: checkpoint state is inconsistent (trial "
                                   f"{tr.trial}, epsilon {tr.epsilon})")  # fmt: skip
        return tr
