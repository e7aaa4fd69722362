"""Training of the cyber player: :class:`DQNTrainer` runs either algorithm of a
:class:`~cyberplayer.learn.config.TrainingConfig` (paper sections 3.2 and 4.1).

The CP plays 15 s trials of the mirror game in a group of virtual trainers (VT1..VT4, a
new random graph per trial), in *shadow* mode (it observes the target VT4's neighbours,
nobody observes it; the paper) or in *closed loop* (in VT4's seat). After every step one
mini-batch from the replay buffer updates the network:

``algorithm = "imitation"`` (the default preset, ``closed_loop``; and ``shadow``)
    Every output of the Q-network regresses to a score of VT4's own optimal acceleration
    at the visited state (:mod:`cyberplayer.learn.imitation`), so that the greedy action
    is the one nearest VT4's: the CP learns the target's control law, not a reward.
``algorithm = "dqn"`` (presets ``paper`` and ``dqn_signature``)
    Deep Q-learning on the paper's reward (Eq. 1 with a = 0.7, b = 0.3, eta = 1e-4; Eq. 2);
    the target network is refreshed every 150 steps; epsilon is multiplied by 0.9 after
    every trial down to 0.1. ``paper`` has the original's hyper-parameters
    (docs/original.md); ``dqn_signature`` adds the CP's own signature input and an
    anticipation lead calibrated per target (:mod:`cyberplayer.learn.anticipation`).

Training stops at the paper's termination criterion, ``|RMS_TP,i - RMS_CP,i| <= epsilon``
for every real neighbour ``i`` of the target, here averaged over a moving window of
trials (see :meth:`DQNTrainer.converged`), or at a trial cap. Presets:
:data:`cyberplayer.learn.config.PRESETS`; what each gives: docs/method.md.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.envs.mirror_game import VectorMirrorGame
from cyberplayer.game.fitted_vt import fitted_vt_record
from cyberplayer.io.files import sha256_file
from cyberplayer.learn.action_range import ActionCalibration, calibrate_action_scale
from cyberplayer.learn.anticipation import LeadCalibration, calibrate_lead
from cyberplayer.learn.config import (  # noqa: F401  (re-exported: the configuration lives there)
    ANTICIPATION,
    PRESETS,
    DQNConfig,
    TrainingConfig,
    parse_overrides,
    preset,
)
from cyberplayer.learn.imitation import expert_scores
from cyberplayer.learn.numpy_learner import FastQLearner, UpdateStats
from cyberplayer.learn.qnet import init_params, layer_sizes
from cyberplayer.learn.replay import ReplayBuffer
from cyberplayer.learn.vt_player import VirtualTrainerPlayer
from cyberplayer.policy import ACTIONS, MinMaxScaling, MLPPolicy, action_set
from cyberplayer.policy import observation as observation_mod
from cyberplayer.policy.actuation import regression_row

if TYPE_CHECKING:
    from cyberplayer.game.group import Group
    from cyberplayer.game.optimal_control import VTParams
    from cyberplayer.game.presets import VirtualTrainerSpec


class TrainingDiverged(CyberplayerError):
    """Q-values became NaN or exploded; the last good checkpoint is kept."""


def input_scaling(kind: str, max_neighbours: int, signature_inputs: int = 0) -> MinMaxScaling:
    """The observation scaling ``kind`` of a preset (``"unit"`` or ``"physical"``), for ``N``
    neighbour slots: :func:`cyberplayer.policy.observation.scaling_range` to [-1, 1]."""
    return MinMaxScaling.from_range(
        *observation_mod.scaling_range(kind, max_neighbours, signature_inputs)
    )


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
    #: Index of the trial's group in ``groups`` (-1: one training group, not written).
    group: int = -1

    def row(self, n_slots: int) -> dict[str, Any]:
        """Flat dictionary for CSV (missing neighbour slots as empty)."""
        d: dict[str, Any] = {
            k: getattr(self, k)
            for k in (
                "trial",
                "epsilon",
                "steps",
                "total_steps",
                "mean_reward",
                "mean_loss",
                "max_abs_q",
                "n_neighbours",
            )
        }
        for i in range(n_slots):
            d[f"rms_vt_{i + 1}"] = self.rms_vt[i] if i < len(self.rms_vt) else ""
            d[f"rms_cp_{i + 1}"] = self.rms_cp[i] if i < len(self.rms_cp) else ""
        d.update(
            rms_gap=self.rms_gap,
            rms_gap_max=self.rms_gap_max,
            moving_gap=self.moving_gap,
            steps_per_s=self.steps_per_s,
            wall_s=self.wall_s,
        )
        if self.group >= 0:
            d["group"] = self.group
        return d


_CALIBRATIONS: dict[tuple[Any, ...], LeadCalibration] = {}
_ACTION_CALIBRATIONS: dict[tuple[Any, ...], ActionCalibration] = {}


def needs_lead_calibration(config: TrainingConfig) -> bool:
    """Whether training with ``config`` measures its anticipation lead first."""
    return (
        config.game.anticipation == "calibrated"
        and config.game.signature_input
        and config.game.mode == "shadow"
    )


def training_members(config: TrainingConfig) -> list[VirtualTrainerSpec]:
    """The training group of ``config`` (:meth:`TrainingConfig.training_group`) as VTs,
    target last, carrying ``target_signature`` if set and the neighbours'
    ``group_signatures``."""
    return config.training_group().vt_specs()


def lead_calibration(config: TrainingConfig, progress: bool | None = False) -> LeadCalibration:
    """The calibrated anticipation lead for ``config``'s target and group (memoised).

    Depends on the group, topology, neighbour slots and target signature (its file's
    content), not on the training seed. ``progress``: a bar while it is measured.
    """
    key = (
        config.game.group,
        config.game.topology,
        config.game.max_neighbours,
        _signatures_key(config),
    )
    if key not in _CALIBRATIONS:
        _CALIBRATIONS[key] = calibrate_lead(
            training_members(config),
            topology=config.game.topology,
            max_neighbours=config.game.max_neighbours,
            progress=progress,
        )
    return _CALIBRATIONS[key]


def action_calibration(config: TrainingConfig) -> ActionCalibration:
    """The action scale for ``config``'s target and group (memoised; ``action_range =
    "target"``). Depends on the group, topology and target signature (its file's
    content), not on the training seed."""
    key = (config.game.group, config.game.topology, _signatures_key(config))
    if key not in _ACTION_CALIBRATIONS:
        _ACTION_CALIBRATIONS[key] = calibrate_action_scale(
            training_members(config), topology=config.game.topology
        )
    return _ACTION_CALIBRATIONS[key]


def _signatures_key(config: TrainingConfig) -> tuple[str, ...]:
    """The contents of the target's and each named neighbour's signature file (memo keys:
    the same file on another VT is another group)."""
    target = sha256_file(config.game.target_signature) if config.game.target_signature else ""
    fitted = fitted_vt_record(config.game.target_vt) if config.game.target_vt else None
    return (
        target,
        *((f"vt:{fitted['sha256']}:{fitted['signature_sha256']}",) if fitted else ()),
        *(f"{k}:{sha256_file(f)}" for k, f in config.game.group_signature_files().items()),
    )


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
    h.update(
        json.dumps({k: v for k, v in header.items() if k != "sha256"}, sort_keys=True).encode()
    )
    return h.hexdigest()


def _read_checkpoint(path: Path) -> tuple[dict[str, NDArray[Any]], dict[str, Any]]:
    """A checkpoint's arrays and header, its integrity checked (one line if not)."""
    from cyberplayer.io.arrays import load_npz

    try:
        data = load_npz(path)  # every entry's header checked before it is read
        header = json.loads(str(data.pop("header")))
    except CyberplayerError as exc:
        raise CyberplayerError(f"not a readable training checkpoint: {exc}") from None
    except (ValueError, KeyError) as exc:
        raise CyberplayerError(f"{path}: not a readable training checkpoint ({exc})") from None
    if not isinstance(header, dict) or header.get("format") != "cyberplayer-dqn-checkpoint":
        raise CyberplayerError(f"{path}: not a cyberplayer training checkpoint")
    if "sha256" not in header or _checkpoint_hash(data, header) != header["sha256"]:
        raise CyberplayerError(f"{path}: checkpoint is corrupted (content hash mismatch)")
    _check_header_fields(path, header)
    return data, header


#: The fields of a checkpoint's header and the JSON types each must have.
_HEADER_FIELDS: dict[str, tuple[type, ...]] = {
    "config": (dict,),
    "seed": (int,),
    "trial": (int,),
    "total_steps": (int,),
    "epsilon": (int, float),
    "wall_s": (int, float),
    "rng": (dict,),
    "logs": (list,),
}


def _check_header_fields(path: Path, header: dict[str, Any]) -> None:
    """Each field of :data:`_HEADER_FIELDS` present with its type (a bool is no number),
    the seed in NumPy's range and every log a mapping (one line if not)."""
    for key, kinds in _HEADER_FIELDS.items():
        if key not in header:
            raise CyberplayerError(f"{path}: checkpoint has no {key!r} field")
        value = header[key]
        if isinstance(value, bool) or not isinstance(value, kinds):
            want = " or ".join(k.__name__ for k in kinds)
            raise CyberplayerError(
                f"{path}: checkpoint field {key!r} must be a {want}, got {type(value).__name__}"
            )
    if not 0 <= header["seed"] < 2**63:
        raise CyberplayerError(f"{path}: checkpoint seed {header['seed']} is out of range")
    if not all(isinstance(lg, dict) for lg in header["logs"]):
        raise CyberplayerError(f"{path}: checkpoint field 'logs' must hold one mapping per trial")


def imitated_expert(
    config: TrainingConfig, params: VTParams, signature_gain: float | None = None
) -> VirtualTrainerPlayer:
    """The control law imitation trials learn from, for a target with ``params``: the
    target's own, or its anticipating version (``config``'s ``imitation_*`` fields;
    ``signature_gain``: a group's own gain instead of ``imitation_signature_gain``)."""
    gain = config.imitation.signature_gain if signature_gain is None else signature_gain
    return VirtualTrainerPlayer(
        replace(params, theta_s=params.theta_s * gain),
        config.game.max_neighbours,
        lead=config.imitation.lead,
        extrapolation=(
            None if config.imitation.extrapolation < 0 else config.imitation.extrapolation
        ),
        hold=config.imitation.hold,
    )


def trial_seed(seed: int, trial: int) -> int:
    """Environment seed of training trial ``trial`` (independent of any other state)."""
    return int(np.random.SeedSequence([seed, trial]).generate_state(1)[0])


#: The last word of the entropy of a trial's group draw (:func:`trial_group`), so that the
#: draw is independent of the trial's environment seed (:func:`trial_seed`).
GROUP_DRAW = 1


def trial_group(seed: int, trial: int, n_groups: int) -> int:
    """Which of ``n_groups`` training groups (``groups``) trial ``trial`` plays: uniform,
    from its own generator of ``(seed, trial)`` alone (the same on resume, and independent
    of every other draw); 0 for one group."""
    if n_groups <= 1:
        return 0
    rng = np.random.default_rng(np.random.SeedSequence([seed, trial, GROUP_DRAW]))
    return int(rng.integers(n_groups))


class DQNTrainer:
    """Trains a cyber player by imitation or deep Q-learning (``config.algorithm``).

    Parameters
    ----------
    config : TrainingConfig
    seed : int
        Root seed: network initialisation, exploration, replay sampling and trials.
    """

    def __init__(self, config: TrainingConfig, seed: int = 0, backend: str = "numpy"):
        self.config = config
        self.backend = backend
        self.seed = int(seed)
        N = config.game.max_neighbours
        self.signature_inputs = observation_mod.signature_inputs(config.game.signature_input)
        self.n_inputs = observation_mod.observation_size(N, self.signature_inputs)
        self.sizes = layer_sizes(self.n_inputs, len(ACTIONS), config.learner.hidden)
        root = np.random.SeedSequence(self.seed)
        init_ss, self._rng_ss = root.spawn(2)
        self.rng = np.random.default_rng(self._rng_ss)
        self.scaling = input_scaling(config.learner.input_scaling, N, self.signature_inputs)
        if backend not in ("numpy", "torch"):
            raise CyberplayerError(f"unknown backend {backend!r}; choose numpy or torch")
        learner_cls: Any = FastQLearner
        if backend == "torch":
            from cyberplayer.learn.torch_learner import TorchQLearner

            learner_cls = TorchQLearner
        self.learner = learner_cls(
            self.sizes,
            init_params(self.sizes, np.random.default_rng(init_ss)),
            gamma=config.dqn.gamma,
            lr=config.learner.torch_lr,
            optimizer=config.learner.optimizer,
            momentum=config.learner.momentum,
            loss=config.dqn.loss,
            double_dqn=config.dqn.double_dqn,
            in_offset=self.scaling.xoffset,
            in_gain=self.scaling.gain,
            in_ymin=self.scaling.ymin,
        )
        self.buffer = ReplayBuffer(config.learner.buffer_size, self.n_inputs)
        #: The leads in use (``config``'s, or the calibrated one) and the calibration.
        self.calibration: LeadCalibration | None = None
        self.target_lead, self.signature_lead = config.game.target_lead, config.game.signature_lead
        # The calibration measures the lag of the detached copy the CP learns from.
        if needs_lead_calibration(config):
            self.calibration = lead_calibration(config)
            self.target_lead = self.signature_lead = self.calibration.lead
        if config.imitates and backend != "numpy":
            raise CyberplayerError("imitation needs the numpy backend")
        if config.imitates and not (
            config.game.signature_input and self.signature_lead == config.imitation.lead
        ):
            raise CyberplayerError(
                "imitation needs signature_input=true and a signature "
                f"lead of imitation_lead = {config.imitation.lead} (got "
                f"{self.signature_lead})"
            )
        #: The CP's accelerations (``config.game.action_scale`` times the paper's, or the
        #: scale calibrated for the target) and that calibration.
        self.action_calibration: ActionCalibration | None = None
        scale = config.game.action_scale
        if config.game.action_range == "target":
            self.action_calibration = action_calibration(config)
            scale = self.action_calibration.scale
        self.actions = action_set(scale)
        # the decoding's weights of the outputs (imitation's smoothness term), once
        self._smooth_row = (
            np.asarray(regression_row(self.actions)[:-1])
            if config.imitation.smoothness > 0.0
            else None
        )
        #: How the network's outputs move the CP (recorded in the metadata).
        self.actuation = config.game.resolved_actuation()
        self._commands = self.actuation.commands(self.actions, 1)
        #: The training groups (``groups``, or ``group`` alone) with each one's imitated
        #: signature gain, a game and an imitated law per group, and for a replayed sample
        #: the group it was played in (its law's targets are that group's).
        self.groups = config.training_groups()
        self.games = [self._make_game(g) for g, _ in self.groups]
        self.experts = [
            self._make_expert(game, gain)
            for game, (_, gain) in zip(self.games, self.groups, strict=True)
        ]
        self.game, self.expert = self.games[0], self.experts[0]
        self.sample_group = (
            np.zeros(config.learner.buffer_size, np.int8) if len(self.groups) > 1 else None
        )
        self.epsilon = config.learner.epsilon_start
        #: Q-learning steps as one compiled call each (see :meth:`_one_call_steps`).
        self.one_call_steps = True
        self.trial = 0
        self.total_steps = 0
        self.logs: list[TrialLog] = []
        self.wall_s = 0.0

    def _make_game(self, group: Group | None = None) -> VectorMirrorGame:
        """The one-trial training game of ``config`` (its target signature, mode, leads) in
        ``group`` (default: the training group)."""
        config = self.config
        return VectorMirrorGame(
            1,
            max_neighbours=config.game.max_neighbours,
            group=config.training_group() if group is None else group,
            duration_s=config.game.trial_s,
            mode=config.game.mode,
            reward_weights=config.game.reward_weights,
            cp_signature="detached" if config.game.signature_input else None,
            cp_signature_lead=self.signature_lead,
            target_lead=self.target_lead,
            actions=self.actions,
            target_degrees=config.game.target_degrees,
            actuation=self.actuation,
        )

    def _make_expert(
        self, game: VectorMirrorGame, signature_gain: float | None = None
    ) -> VirtualTrainerPlayer:
        """The control law imitation trials in ``game`` learn from: the target's, or its
        anticipating version (``imitation_*`` fields; ``signature_gain``: the group's)."""
        return imitated_expert(self.config, game.members[game.target].params, signature_gain)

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
            max_neighbours=self.config.game.max_neighbours,
            actions=self.actions,
            input_scaling=self.scaling,
            name=f"cyberplayer-dqn-{self.config.preset}",
            metadata=self.metadata(),
            signature_inputs=self.signature_inputs,
        )

    def metadata(self) -> dict[str, Any]:
        """Model metadata (written with the model)."""
        from cyberplayer.core.version import __version__

        return {
            "format": "cyberplayer-dqn",
            "format_version": 1,
            "cyberplayer_version": __version__,
            "max_neighbours": self.config.game.max_neighbours,
            "signature_inputs": self.signature_inputs,
            "signature_lead": self.signature_lead,
            "target_lead": self.target_lead,
            **({"lead_calibration": self.calibration.to_dict()} if self.calibration else {}),
            "actions": self.actions.tolist(),
            **({} if self.actuation.is_set else {"actuation": self.actuation.to_dict()}),
            **(
                {"action_calibration": self.action_calibration.to_dict()}
                if self.action_calibration
                else {}
            ),
            **(
                {
                    "trained_groups": [
                        {"members": grp.label, "players": len(grp), "signature_gain": gain}
                        for grp, gain in self.groups
                    ]
                }
                if len(self.groups) > 1
                else {}
            ),
            "layer_sizes": self.sizes,
            "activation": "tanh",
            "input_scaling": self.scaling.to_dict(),
            "preset": self.config.preset,
            "algorithm": self.config.algorithm,
            "algorithm_description": self.config.describe(),
            "config": self.config.to_dict(),
            "seed": self.seed,
            "trials": self.trial,
            "total_steps": self.total_steps,
            "train_wall_s": round(self.wall_s, 3),
            **(
                {"target_signature_sha256": sha256_file(self.config.game.target_signature)}
                if self.config.game.target_signature
                else {}
            ),
            **(
                {"target_vt": fitted_vt_record(self.config.game.target_vt)}
                if self.config.game.target_vt
                else {}
            ),
            **(
                {
                    "group_signatures_sha256": {
                        k: sha256_file(f)
                        for k, f in self.config.game.group_signature_files().items()
                    }
                }
                if self.config.game.group_signatures
                else {}
            ),
        }

    # ----------------------------------------------------------------- training
    def run_trial(self) -> TrialLog:
        """Play and learn one training trial; returns its log row."""
        cfg = self.config
        t0 = time.perf_counter()
        g = trial_group(self.seed, self.trial, len(self.groups))
        self.game, self.expert = self.games[g], self.experts[g]
        game, learner, buf, rng = self.game, self.learner, self.buffer, self.rng
        obs, _ = game.reset(seed=trial_seed(self.seed, self.trial))
        idx, mask = game.target_neighbours
        m = int(mask[0].sum())
        n_samples = game.n_samples
        cp_x = np.zeros(n_samples)
        vt_x = np.zeros((n_samples, len(game.members)))
        target = game.target
        act_idx = np.zeros(1, np.int64)
        rewards = losses = max_q = 0.0
        n_updates = k = 0
        eps = self.epsilon
        imitating = self.trial < cfg.imitation_trials()
        fast = self._one_call_steps(imitating)
        learn_from = max(cfg.learner.learning_starts, cfg.learner.batch_size)
        greedy_next = -1  # the one-call step's greedy action for the next observation
        commands = self._commands if self.actuation.plays_commands else None
        if commands is not None:
            commands.reset()
        for _ in range(game.steps_left):
            if commands is not None:
                # The same draws as below; the command mixes them as the actuation says.
                q = learner.q_values(obs[:1].astype(np.float32))
                explore = rng.random() < eps
                drawn = int(rng.integers(len(ACTIONS))) if explore else -1
                a = drawn if explore else int(np.argmax(q[0]))
                u = commands.mix(
                    commands.decode(q), np.array([explore]), self.actions[[max(drawn, 0)]]
                )
                next_obs, reward = game.step_accelerations(u)
            else:
                if rng.random() < eps:
                    a = int(rng.integers(len(ACTIONS)))
                elif greedy_next >= 0:
                    a = greedy_next
                else:
                    a = learner.greedy_action(obs[0])
                act_idx[0] = a
                next_obs, reward = game.step_unchecked(act_idx)
            k += 1
            x_cp, x_vt = game.positions()
            cp_x[k] = x_cp[0]
            vt_x[k] = x_vt[0]
            r = float(reward[0])
            rewards += r
            self.total_steps += 1
            if fast:
                st, greedy_next = learner.replay_step(
                    buf, (obs[0], a, r, next_obs[0]), rng, cfg.learner.batch_size, learn_from
                )
                if st is not None:
                    self._check(st, k)
            else:
                if self.sample_group is not None:
                    self.sample_group[buf.pos] = g
                buf.add(obs[0], a, r, next_obs[0])
                st = self._learn(imitating, k) if len(buf) >= learn_from else None
            obs = next_obs
            if st is not None:
                losses += st.loss
                max_q = max(max_q, st.max_abs_q)
                n_updates += 1
            if self.total_steps % cfg.dqn.target_update == 0:
                learner.sync_target()
        # Paper's termination quantities: RMS of the target VT and of the CP against each
        # of the target's real neighbours over the trial.
        nbs = idx[0, :m]
        rms_vt = [float(np.sqrt(np.mean((vt_x[:, target] - vt_x[:, j]) ** 2))) for j in nbs]
        rms_cp = [float(np.sqrt(np.mean((cp_x - vt_x[:, j]) ** 2))) for j in nbs]
        # Signed: positive while the CP is further from the neighbours than the target VT.
        diffs = [c - v for v, c in zip(rms_vt, rms_cp, strict=True)]
        gap = float(np.mean(diffs))
        window = [lg.rms_gap for lg in self.logs[-(cfg.learner.stop_window - 1) :]] + [gap]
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
            group=g if len(self.groups) > 1 else -1,
        )
        self.logs.append(log)
        self.trial += 1
        self.epsilon = max(cfg.learner.epsilon_min, eps * cfg.learner.epsilon_decay)
        return log

    def _learn(self, imitating: bool, k: int) -> UpdateStats:
        """One update from a replay mini-batch (imitation or Q-learning); divergence raises."""
        idx = self.buffer.indices(self.config.learner.batch_size, self.rng)
        if imitating:
            b = self.buffer.take(idx)
            smoothness = self.config.imitation.smoothness
            if smoothness > 0.0:
                # obs and next_obs of a transition: consecutive states of one trial.
                st = self.learner.regression_update(
                    b.obs,
                    self.imitation_targets(idx, b.obs),
                    b.next_obs,
                    smoothness,
                    self._smooth_row,
                )
            else:
                st = self.learner.regression_update(b.obs, self.imitation_targets(idx, b.obs))
        else:
            st = self.learner.update_from(self.buffer, idx)
        self._check(st, k)
        return st

    def imitation_targets(
        self, idx: NDArray[np.integer], obs: NDArray[np.floating]
    ) -> NDArray[np.float32]:
        """The imitation targets of the replayed samples ``idx`` (observations ``obs``):
        each from the law of the group it was played in (one group: the expert's)."""
        if self.sample_group is None:
            return expert_scores(self.expert, obs, self.actions)
        which = self.sample_group[idx]
        scores = np.empty((len(idx), len(self.actions)), np.float32)
        for j in np.unique(which):
            rows = which == j
            scores[rows] = expert_scores(self.experts[j], obs[rows], self.actions)
        return scores

    def _check(self, st: UpdateStats, k: int) -> None:
        """Raise :class:`TrainingDiverged` on a non-finite or exploding update."""
        if not (math.isfinite(st.loss) and math.isfinite(st.max_abs_q)) or st.max_abs_q > 1e4:
            raise TrainingDiverged(
                f"training diverged at trial {self.trial} (step {k}): loss "
                f"{st.loss:.3g}, max |Q| {st.max_abs_q:.3g}"
            )

    def _one_call_steps(self, imitating: bool) -> bool:
        """Whether a trial's Q-learning steps run as one compiled call each
        (:meth:`FastQLearner.replay_step`: the buffer's add, the replay draw, the update and
        the next greedy action, the same results as one by one; ``one_call_steps = False``
        gives the step by step path, which tests compare it with)."""
        return (
            self.one_call_steps
            and self.backend == "numpy"
            and not imitating
            and self.learner.kernel == "fused"
            and type(self.rng.bit_generator) is np.random.PCG64
        )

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
        if self.trial < max(cfg.learner.min_trials, cfg.learner.stop_window) or not self.logs:
            return False
        return (
            abs(self.logs[-1].moving_gap) <= cfg.learner.stop_rms_gap
            and self.epsilon <= cfg.learner.epsilon_min
        )

    def train(
        self,
        *,
        on_trial: Callable[[TrialLog], None] | None = None,
        checkpoint: Callable[[DQNTrainer], None] | None = None,
        max_trials: int | None = None,
    ) -> str:
        """Train until the termination criterion or the trial cap; returns why it stopped."""
        cap = self.config.learner.max_trials if max_trials is None else max_trials
        while self.trial < cap:
            log = self.run_trial()
            if on_trial is not None:
                on_trial(log)
            done = self.converged()
            if checkpoint is not None and (
                done or self.trial % self.config.learner.checkpoint_every == 0
            ):
                checkpoint(self)
            if done:
                return "converged"
        if checkpoint is not None and self.trial % self.config.learner.checkpoint_every:
            checkpoint(self)  # the last state, so that a larger cap can resume from it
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
        if self.sample_group is not None:
            arrays["sample_group"] = self.sample_group.copy()
        header["sha256"] = _checkpoint_hash(arrays, header)
        arrays["header"] = np.array(json.dumps(header))
        return arrays

    def save_checkpoint(self, path: str | Path) -> None:
        """Write the state atomically (temporary file, then rename)."""
        from cyberplayer.io.files import atomic_path

        with atomic_path(path) as tmp, tmp.open("wb") as fh:
            np.savez(fh, **self.state())

    @classmethod
    def from_checkpoint(
        cls,
        path: str | Path,
        config: TrainingConfig | None = None,
        *,
        max_trials: int | None = None,
    ) -> DQNTrainer:
        """Continue a run exactly where its checkpoint left it.

        ``config``, when given, must equal the checkpoint's but for ``max_trials`` and
        ``checkpoint_every`` (a checkpoint from another preset or configuration is
        refused). The trial cap is the checkpoint's unless ``max_trials`` (or ``config``)
        gives another, to extend a run; the checkpoint cadence, which changes no result,
        is ``config``'s when given.
        """
        path = Path(path)
        data, header = _read_checkpoint(path)
        saved = TrainingConfig.from_dict(header["config"])
        # The trial cap may change on resume (to extend a run); nothing else may.
        if max_trials is not None or config is not None:
            cap = max_trials if max_trials is not None else config.learner.max_trials  # type: ignore[union-attr]
            if cap < int(header["trial"]):
                raise CyberplayerError(
                    f"{path}: the run is at trial {header['trial']}, beyond the cap of {cap} trials"
                )
            saved = saved.replace(max_trials=cap)
        if config is not None:
            config = config.replace(max_trials=saved.learner.max_trials)
            saved = saved.replace(checkpoint_every=config.learner.checkpoint_every)
        if config is not None and config != saved:
            mine, theirs = saved.to_dict(), config.to_dict()
            diff = [
                f"{k}: checkpoint {mine[k]!r} vs {theirs[k]!r}"
                for k in mine
                if mine[k] != theirs[k]
            ]
            raise CyberplayerError(
                f"{path}: checkpoint is from another configuration ({'; '.join(diff)})"
            )
        tr = cls(saved, seed=int(header["seed"]))
        try:
            tr.learner.load_state(
                {k.removeprefix("learner_"): v for k, v in data.items() if k.startswith("learner_")}
            )
            tr.buffer.load_state(
                {k.removeprefix("replay_"): v for k, v in data.items() if k.startswith("replay_")}
            )
            if tr.sample_group is not None:
                tr.sample_group[:] = data["sample_group"]
            tr.rng.bit_generator.state = header["rng"]
            tr.trial = int(header["trial"])
            tr.total_steps = int(header["total_steps"])
            tr.epsilon = float(header["epsilon"])
            tr.wall_s = float(header["wall_s"])
            tr.logs = [TrialLog(**lg) for lg in header["logs"]]
        except (KeyError, TypeError, ValueError) as exc:
            raise CyberplayerError(f"{path}: checkpoint is incomplete ({exc!r})") from None
        if not (
            0 <= tr.trial <= saved.learner.max_trials
            and len(tr.logs) == tr.trial
            and 0.0 <= tr.epsilon <= 1.0
            and tr.total_steps >= 0
        ):
            raise CyberplayerError(
                f"{path}: checkpoint state is inconsistent (trial {tr.trial}, epsilon {tr.epsilon})"
            )
        return tr
