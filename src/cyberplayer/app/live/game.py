"""The live game's state and its 0.03 s step: pure logic, no I/O (a clock only times CP decisions).

A :class:`LiveGame` holds the seats of one room (humans first, then cyber players, then
virtual trainers), the interaction graph and every player's state. :meth:`LiveGame.step`
advances the whole group by one sample, synchronously (every new state is computed from
the current states of all, as in :mod:`cyberplayer.game.simulation`):

* a connected human seat takes the latest position the person sent (held when nothing
  new arrived); its velocity is estimated from the position change over the tick,
  smoothed by an exponential moving average (:data:`VELOCITY_SMOOTHING`) and bounded by
  :data:`MAX_HUMAN_SPEED`;
* a disconnected human seat is played by a virtual trainer (:data:`TAKEOVER_VT`) that
  starts from the seat's current state, until the person reconnects;
* cyber players observe their neighbours (:func:`cyberplayer.game.engine.observe`) and
  move by one RK4 step of the HKB oscillator with the chosen acceleration (the target
  VT4's parameters);
* virtual trainers take one optimal-control step towards their neighbours driven by
  their motor signature; a VT whose control problem has no solution in a step (extreme
  human motion) holds its position for that step (counted).

The VTs and CPs are moved by the group engine, :func:`cyberplayer.game.engine.step`, as in
simulation, training and validation.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from cyberplayer.app.live.summary import trial_summary as trial_summary
from cyberplayer.core.constants import DT, X_MAX, X_MIN, n_steps
from cyberplayer.core.errors import CyberplayerError, is_decimal
from cyberplayer.game import engine
from cyberplayer.game.graphs import (
    TOPOLOGIES,
    make_topology,
    neighbour_lists,
    neighbour_mean_matrix,
)
from cyberplayer.game.optimal_control import VTParams
from cyberplayer.game.presets import GROUPS, TARGET_VT, VirtualTrainerSpec, paper_vt, parse_vt
from cyberplayer.io.files import check_format
from cyberplayer.learn.model_io import trained_target_signature
from cyberplayer.policy import ACTIONS, Policy
from cyberplayer.policy.actuation import actuation_of

FloatArray = NDArray[np.float64]

#: Paper VT that plays a human seat while its person is disconnected.
TAKEOVER_VT = TARGET_VT
#: Weight of the newest finite-difference velocity in a human's velocity estimate.
VELOCITY_SMOOTHING = 0.5
#: Bound of a human's estimated velocity, units/s (the CP's input scaling covers +-2).
MAX_HUMAN_SPEED = 2.0
#: Virtual trainers given to VT seats, in turn (the validation group, target last).
VT_ORDER: tuple[int, ...] = GROUPS["validation"]
#: Most players in one room (humans + cyber players + virtual trainers).
MAX_SEATS = 64
#: Most memory a room may need for one trial (its estimate, :func:`room_bytes`), bytes.
MAX_ROOM_BYTES = 2 * 2**30


def room_bytes(players: int, samples: int) -> int:
    """Estimated memory of a room's trial: signatures, history, summary copies (bytes)."""
    return samples * (players * 8 * 8 + 128) + players * players * 64


@dataclass(frozen=True)
class LiveConfig:
    """Options of one live room (the ``cyberplayer serve`` command line).

    Attributes
    ----------
    humans, cp, vt : int
        Number of seats of each kind; seats are numbered humans first, then CPs, then VTs.
    topology : str
        One of :data:`cyberplayer.game.graphs.TOPOLOGIES` except ``custom``; random ones draw a
        new graph for every trial.
    duration_s : float
        Trial length; the trial has :func:`cyberplayer.core.constants.n_steps` samples.
    countdown_s : float
        Countdown before each trial starts.
    seed : int
        Root seed (graphs, signatures).
    model : path or None
        CP policy file; ``None`` is the pretrained CP.
    record : path or None
        Recording folder.
    record_format : {"csv", "parquet"}
        File format of the recorded trajectories (:class:`cyberplayer.app.live.record.Recorder`).
    host, port : str, int
        Where the server listens (used to print join URLs).
    room : str or None
        Room name in the URLs; ``None`` draws a random one.
    auto_start : bool
        Start the first trial's countdown as soon as every human seat is connected.
    allow_origins : tuple of str
        Web origins (``http://host:port``) besides the server's own whose pages may open
        its WebSockets (``serve --allow-origin``).
    labels : bool
        Show participants who the other players are (their names, which tell a CP or a VT
        from a person). Off by default: the participants are blinded, every other dot
        looks alike and their frames carry no kind or name.
    participants : tuple of str
        Participant ids of the human seats, in order (seats beyond get generated ids);
        written into the recording and carried by the join links.
    vt_seats : tuple of str
        What each VT seat plays, in order: a paper VT (``"5"``, ``"VT5"``), a fitted VT
        (``fit-vt``'s ``vt.json`` or its folder: its parameters and its signature) or a
        motor signature file (VT4's control parameters with that signature); empty: the
        VTs of :data:`VT_ORDER` in turn.
    tls : bool
        The server speaks HTTPS itself (``serve --tls-cert/--tls-key``): its printed links
        say ``https://``.
    """

    humans: int = 2
    cp: int = 1
    vt: int = 1
    topology: str = "complete"
    duration_s: float = 60.0
    countdown_s: float = 3.0
    seed: int = 0
    model: Path | None = None
    record: Path | None = None
    record_format: str = "csv"
    host: str = "127.0.0.1"
    port: int = 8000
    room: str | None = None
    auto_start: bool = True
    allow_origins: tuple[str, ...] = ()
    labels: bool = False
    participants: tuple[str, ...] = ()
    vt_seats: tuple[str, ...] = ()
    tls: bool = False

    def validate(self) -> None:
        """Raise :class:`CyberplayerError` for an unusable configuration."""
        for name in ("humans", "cp", "vt"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise CyberplayerError(f"--{name} must be a whole number >= 0, got {value!r}")
            if value > MAX_SEATS:
                raise CyberplayerError(f"--{name} must be at most {MAX_SEATS}, got {value}")
        players = self.humans + self.cp + self.vt
        if players < 2:
            raise CyberplayerError("a group needs at least two players in all")
        if players > MAX_SEATS:
            raise CyberplayerError(f"a room has at most {MAX_SEATS} players in all, got {players}")
        if self.topology not in TOPOLOGIES or self.topology == "custom":
            options = ", ".join(t for t in TOPOLOGIES if t != "custom")
            raise CyberplayerError(f"unknown topology {self.topology!r}; choose one of {options}")
        if not (math.isfinite(self.duration_s) and self.duration_s > 0):
            raise CyberplayerError(f"--duration must be a positive number, got {self.duration_s}")
        need = room_bytes(players, n_steps(self.duration_s))
        if need > MAX_ROOM_BYTES:
            raise CyberplayerError(
                f"{players} players with trials of {self.duration_s:g} s would need about "
                f"{need / 2**30:.1f} GiB of memory (at most {MAX_ROOM_BYTES // 2**30} GiB): "
                "use shorter trials or fewer players"
            )
        if not (math.isfinite(self.countdown_s) and self.countdown_s >= 0):
            raise CyberplayerError(f"countdown must be >= 0 s, got {self.countdown_s}")
        if not 0 <= self.port <= 65535:
            raise CyberplayerError(f"--port must be in 0..65535, got {self.port}")
        check_format(self.record_format)
        if self.vt_seats and len(self.vt_seats) != self.vt:
            raise CyberplayerError(f"{len(self.vt_seats)} VT seat specs for {self.vt} VT seats")
        for text in self.vt_seats:
            vt_spec(text)  # a bad seat spec is one line before the server starts
        for pid in self.participants:
            check_participant_id(pid)
        if len(set(self.participants)) != len(self.participants):
            raise CyberplayerError(f"participant ids must differ, got {list(self.participants)}")


def check_participant_id(pid: object) -> str:
    """``pid`` if it is a usable participant id (1-64 letters, digits, ``-``, ``_``, ``.``).

    >>> check_participant_id("P-017")
    'P-017'
    """
    if (
        not isinstance(pid, str)
        or not 0 < len(pid) <= 64
        or not pid.isascii()
        or not pid.replace("-", "").replace("_", "").replace(".", "").isalnum()
    ):
        raise CyberplayerError(
            f"a participant id must be 1-64 letters, digits, '-', '_' or '.', got {pid!r}"
        )
    return pid


def _check_lead(policy: Policy) -> None:
    try:
        lead = policy.signature_lead
    except (TypeError, ValueError, OverflowError):
        lead = -1
    if lead < 0 or lead > 20_000:
        raise CyberplayerError(
            f"the model's signature_lead ({policy.metadata.get('signature_lead')!r} in its "
            "metadata) must be a whole number of samples in 0..20000"
        )


@dataclass(frozen=True)
class Seat:
    """One player of the room."""

    index: int
    kind: str  # "human", "cp" or "vt"
    name: str
    vt: VirtualTrainerSpec  # the VT of a VT seat, the stand-in of a human seat, the CP's HKB


def make_seats(config: LiveConfig) -> list[Seat]:
    """Seats of the room: humans ``H0..``, cyber players ``CP0..``, VTs from :data:`VT_ORDER`."""
    seats: list[Seat] = []
    for h in range(config.humans):
        seats.append(Seat(len(seats), "human", f"H{h}", paper_vt(TAKEOVER_VT)))
    for c in range(config.cp):
        seats.append(Seat(len(seats), "cp", f"CP{c}", paper_vt(TARGET_VT)))
    used: dict[str, int] = {}
    for k in range(config.vt):
        default = VT_ORDER[k % len(VT_ORDER)]
        spec = vt_spec(config.vt_seats[k]) if config.vt_seats else paper_vt(default)
        used[spec.name] = used.get(spec.name, 0) + 1
        suffix = "" if used[spec.name] == 1 else f"_{used[spec.name]}"
        seats.append(Seat(len(seats), "vt", f"{spec.name}{suffix}", spec))
    return seats


def vt_spec(text: str) -> VirtualTrainerSpec:
    """The VT of a VT seat spec: a paper VT (``"5"``, ``"VT5"``), a fitted VT (a
    ``vt.json`` or its folder, :func:`cyberplayer.game.fitted_vt.load_vt`) or a signature
    file.

    A signature file gets VT4's control parameters; its VT is named after the file
    (``VT-<stem>``). A fitted VT is named after its participant (``VT-<id>``).
    """
    stripped = text.strip().upper().removeprefix("VT")
    if is_decimal(stripped):
        return paper_vt(parse_vt(text))
    from cyberplayer.game.fitted_vt import is_vt_file, load_vt

    if is_vt_file(text):
        return cast(VirtualTrainerSpec, load_vt(text))
    from cyberplayer.game.signature import load as load_signature

    path = Path(text)
    if not path.is_file():
        raise CyberplayerError(f"VT signature file {text!r} not found")
    base = paper_vt(TARGET_VT)
    return VirtualTrainerSpec(f"VT-{path.stem}", base.params, load_signature(path), base.role)


@dataclass
class InputStats:
    """What a human seat's client sent, for the recording."""

    messages: int = 0
    malformed: int = 0
    clipped: int = 0
    oversized: int = 0
    throttled: int = 0
    connects: int = 0
    disconnects: int = 0
    dropped_frames: int = 0  # frames to the client dropped because it did not keep up

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


def parse_position(payload: Any) -> tuple[float | None, bool]:
    """Validate a decoded client message ``{"x": <float>}``.

    Returns ``(x, clipped)``: ``x`` is ``None`` when the message is malformed (not an
    object, no ``x``, not a finite number); otherwise clipped to the track, with
    ``clipped`` telling whether it had to be.

    >>> parse_position({"x": 0.2}), parse_position({"x": 3}), parse_position({"x": "a"})
    ((0.2, False), (0.5, True), (None, False))
    """
    if not isinstance(payload, dict) or "x" not in payload:
        return None, False
    x = payload["x"]
    if isinstance(x, bool) or not isinstance(x, int | float):
        return None, False
    try:
        x = float(x)
    except OverflowError:  # an integer of hundreds of digits
        return None, False
    if not math.isfinite(x):
        return None, False
    clipped = min(max(x, X_MIN), X_MAX)
    return clipped, clipped != x


class LiveGame:
    """State of one room: seats, graph, positions; steps the group by one sample.

    Parameters
    ----------
    config : LiveConfig
    policy : Policy or None
        The cyber players' policy (needed when ``config.cp > 0``).
    """

    def __init__(self, config: LiveConfig, policy: Policy | None = None) -> None:
        config.validate()
        if config.cp and policy is None:
            raise CyberplayerError("cyber player seats need a policy")
        self.config = config
        self.policy = policy
        if policy is not None:
            _check_lead(policy)
        # The signature a signature-driven CP was trained to emulate (None: its seat's VT's).
        self._cp_source = (
            trained_target_signature(policy.metadata, config.model)
            if policy is not None and policy.signature_inputs > 0
            else None
        )
        self.seats = make_seats(config)
        self.n = len(self.seats)
        self.kinds = np.array([s.kind for s in self.seats])
        self._is_vt = self.kinds == "vt"
        self._is_human = self.kinds == "human"
        self.humans = [s.index for s in self.seats if s.kind == "human"]
        self.cps = np.array([s.index for s in self.seats if s.kind == "cp"], dtype=np.intp)
        self.params = VTParams.stack([s.vt.params for s in self.seats])
        self.n_samples = n_steps(config.duration_s)
        self._root = np.random.SeedSequence(config.seed)
        self.trial = -1
        self.k = 0
        self.x = np.zeros(self.n)
        self.v = np.zeros(self.n)
        self.connected = np.zeros(self.n, dtype=bool)
        self.latest = np.zeros(self.n)  # latest position each human sent
        self.stats = {i: InputStats() for i in self.humans}
        self.solver_failures = 0
        self.decision_s: deque[float] = deque(maxlen=100_000)  # CP decision per tick, s
        #: The CPs' actuation (the model's own) and its actuator, at rest every trial.
        self.actuation = actuation_of(policy)
        self.actuator = self.actuation.actuator(self.cps.size)
        self.commands = self.actuation.commands(
            ACTIONS if policy is None else policy.actions, self.cps.size
        )
        self.new_trial()

    # ----------------------------------------------------------------- set-up

    def new_trial(self) -> None:
        """Draw the next trial's graph and signatures; every non-human seat back to rest at 0.

        Humans keep their current position (they hold their own dot).
        """
        self.trial += 1
        g_seq, s_seq = self._root.spawn(1)[0].spawn(2)
        g_rng, s_rng = np.random.default_rng(g_seq), np.random.default_rng(s_seq)
        graph = make_topology(self.config.topology, self.n, rng=g_rng).astype(bool)
        self.graph = graph
        self.W = neighbour_mean_matrix(graph[None])  # (1, n, n)
        self.neighbours = neighbour_lists(graph)
        if self.policy is not None:
            slots = self.policy.max_neighbours
            for c in self.cps:
                if len(self.neighbours[c]) > slots:
                    raise CyberplayerError(
                        f"cyber player {self.seats[c].name} has {len(self.neighbours[c])} "
                        f"neighbours in this {self.config.topology} graph but the policy has "
                        f"only {slots} neighbour slots; use fewer players or another topology"
                    )
            pairs = [engine.neighbour_slots(graph, int(c), slots) for c in self.cps]
            if pairs:
                self._slots = (
                    np.concatenate([i for i, _ in pairs]),
                    np.concatenate([m for _, m in pairs]),
                )
        sigma = np.zeros((self.n, self.n_samples))
        for s in self.seats:
            if s.kind != "cp":
                _, vs = s.vt.signature.generate(self.config.duration_s, s_rng)
                sigma[s.index] = vs[: self.n_samples]
        self.sigma_v = sigma
        # A signature-driven CP (beyond the paper) carries its own draw of its target's
        # motor signature (VT4's, or the model it was trained against), seen ``lead``
        # samples ahead; drawn after the VTs' so their signatures do not change.
        self.cp_sigma: NDArray[np.float64] | None = None
        if self.cps.size and self.policy is not None and self.policy.signature_inputs > 0:
            draws = [
                (self._cp_source or self.seats[c].vt.signature).generate(
                    self.config.duration_s, s_rng
                )[1][: self.n_samples]
                for c in self.cps
            ]
            self.cp_sigma = engine.signature_ahead(np.stack(draws), self.policy.signature_lead)
        self.k = 0
        self.actuator.reset()
        for i in range(self.n):
            if self.seats[i].kind != "human":
                self.x[i] = 0.0
                self.v[i] = 0.0
            else:
                self.x[i] = self.latest[i]
                self.v[i] = 0.0

    # ------------------------------------------------------------------ inputs

    def set_input(self, seat: int, x: float) -> None:
        """The latest position a human seat's client sent (already validated)."""
        self.latest[seat] = x

    def set_connected(self, seat: int, connected: bool) -> None:
        """Mark a human seat connected (the person plays it) or not (a VT plays it)."""
        self.connected[seat] = connected
        if connected:
            # Resume from where the stand-in left the dot until the person moves.
            self.latest[seat] = self.x[seat]

    def controller(self, seat: int) -> str:
        """Who moves ``seat`` now: ``"human"``, ``"cp"`` or ``"vt"``."""
        kind = self.seats[seat].kind
        if kind == "human" and not self.connected[seat]:
            return "vt"
        return kind

    def controllers(self) -> list[str]:
        """:meth:`controller` of every seat, in seat order."""
        away = self.stand_in().tolist()
        return ["vt" if a else s.kind for s, a in zip(self.seats, away, strict=True)]

    def vt_rows(self) -> NDArray[np.bool_]:
        """Per seat: True where a VT moves it now (a VT seat, a human seat's stand-in)."""
        return self._is_vt | (self._is_human & ~self.connected)

    # ------------------------------------------------------------------- steps

    @property
    def done(self) -> bool:
        """True when the trial has all its samples."""
        return self.k >= self.n_samples - 1

    def hold(self) -> None:
        """Outside a trial: connected humans' dots follow their input, others stay."""
        for i in self.humans:
            if self.connected[i]:
                self.x[i] = self.latest[i]
                self.v[i] = 0.0

    def warm_up(self) -> None:
        """Run one step and undo it, so compiled kernels are ready before the first tick."""
        saved = (self.x.copy(), self.v.copy(), self.k, self.actuator.state.copy())
        self.step()
        self.x, self.v, self.k, self.actuator.state[:] = saved

    def step(self) -> None:
        """Advance every player from sample ``k`` to ``k + 1`` (synchronous update)."""
        if self.done:
            raise RuntimeError("the trial is over; call new_trial()")
        k = self.k
        x, v = self.x, self.v
        vt_rows = self.vt_rows()
        accel = None
        if self.cps.size:
            assert self.policy is not None
            c = self.cps
            idx, mask = self._slots
            sigma = None if self.cp_sigma is None else self.cp_sigma[:, min(k, self.n_samples - 1)]
            obs = engine.observe(x[c], v[c], x[idx], v[idx], mask, sigma)
            t0 = time.perf_counter()
            if self.actuation.plays_commands:
                accel = self.commands(self.policy.q_values(obs))  # greedy, as live play is
            else:
                accel = np.asarray(self.policy.actions)[self.policy.act(obs)]
            accel = self.actuator.apply(accel)
            self.decision_s.append(time.perf_counter() - t0)
        nxt = engine.step(
            x[None],
            v[None],
            self.W,
            self.sigma_v[None, :, k],
            self.params,
            vt=vt_rows,
            cp=self.cps,
            cp_accel=accel,
            on_failure="hold",
        )
        self.solver_failures += int(np.count_nonzero(nxt.failed))
        x_next, v_next = nxt.x[0], nxt.v[0]
        # Python floats: the same double arithmetic as NumPy's scalars, without their cost.
        connected, latest = self.connected.tolist(), self.latest.tolist()
        xl, vl = x.tolist(), v.tolist()
        for i in self.humans:
            if connected[i]:
                xi = latest[i]
                dv = (xi - xl[i]) / DT
                x_next[i] = xi
                v_new = VELOCITY_SMOOTHING * dv + (1 - VELOCITY_SMOOTHING) * vl[i]
                v_next[i] = min(max(v_new, -MAX_HUMAN_SPEED), MAX_HUMAN_SPEED)
        self.x, self.v = x_next, v_next
        self.k = k + 1

    def stand_in(self) -> NDArray[np.bool_]:
        """Per seat: True where a human seat is played by its stand-in VT now."""
        return self._is_human & ~self.connected

    def sample_sigma(self) -> FloatArray:
        """Signature velocity of every seat at the current sample (NaN where none is used)."""
        k = min(self.k, self.n_samples - 1)
        return np.where(self.vt_rows(), self.sigma_v[:, k], np.nan)

    def describe(self) -> dict[str, Any]:
        """JSON-ready description of the room for ``meta.json``."""
        return {
            "seats": [
                {
                    "seat": s.index,
                    "kind": s.kind,
                    "name": s.name,
                    **({"vt": s.vt.describe()} if s.kind != "cp" else {"hkb_of": s.vt.name}),
                }
                for s in self.seats
            ],
            "takeover_vt": f"VT{TAKEOVER_VT}",
            "velocity_smoothing": VELOCITY_SMOOTHING,
            "policy": None if self.policy is None else self.policy.describe(),
        }
