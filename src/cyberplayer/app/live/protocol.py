"""Experiment protocol files (TOML) for ``cyberplayer serve --protocol FILE``.

A protocol names the rooms of a study (one group each), the seats of every room, and
blocks of trials with their conditions::

    name = "pilot"
    seed = 7                   # root seed: graphs, signatures, random orders
    labels = false             # true: participants see who the others are (unblinded)
    countdown = 3.0            # s before each trial
    instructions = "Move your dot with the mouse; try to move together with the others."
    consent = "I agree to take part; my movements are recorded under my participant id."

    [[rooms]]
    name = "group-a"
    participants = ["P01", "P02"]       # optional; otherwise generated

    [[seats]]
    kind = "human"                      # human, cp or vt
    [[seats]]
    kind = "cp"
    model = "closed_loop"               # closed_loop, shadow, or a model file
    [[seats]]
    kind = "vt"
    preset = 5                          # a paper VT, or: signature = "person.npz",
                                        # or: fitted = "fit/vt.json" (fit-vt's VT)

    [[blocks]]
    name = "main"
    order = "counterbalanced"           # fixed, counterbalanced or random
    repeat = 1                          # times each condition is played
    break = 30.0                        # s of break after the block
    conditions = [
        {topology = "complete", duration = 60.0},
        {topology = "ring", duration = 60.0, visibility = "all", cp_model = "shadow"},
    ]

Conditions: ``topology`` (as ``--topology``), ``duration`` (s), ``cp_model`` (the CP's
model in that condition; default the seat's), ``visibility`` (``neighbours``: a
participant sees the players they are connected to, the default; ``all``: every player;
``none``: only their own dot). Orders: ``fixed`` plays the conditions as written;
``counterbalanced`` rotates them by room (room ``r`` starts with condition ``r``: a Latin
square over as many rooms as conditions); ``random`` shuffles them per room from ``seed``.
Every key is checked: an unknown key, a value of the wrong type, a seat kind that does not
exist or a model file that is missing is refused in one line (exit 2).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cyberplayer.app.live.game import LiveConfig, check_participant_id
from cyberplayer.app.live.keys import Table as _Table
from cyberplayer.app.live.online import StudySpec, parse_study
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.core.limits import MAX_PROTOCOL_TRIALS, require_count
from cyberplayer.game.graphs import TOPOLOGIES

ORDERS = ("fixed", "counterbalanced", "random")
VISIBILITY = ("neighbours", "all", "none")
SEAT_KINDS = ("human", "cp", "vt")
#: Shipped CP models a protocol may name instead of a file.
SHIPPED_MODELS = ("closed_loop", "shadow")


@dataclass(frozen=True)
class Condition:
    """One trial's condition."""

    topology: str = "complete"
    duration_s: float = 60.0
    cp_model: str | None = None  # None: the CP seat's model
    visibility: str = "neighbours"

    def describe(self) -> dict[str, Any]:
        return {
            "topology": self.topology,
            "duration_s": self.duration_s,
            "cp_model": self.cp_model,
            "visibility": self.visibility,
        }

    def label(self) -> str:
        """The condition as one cell of a recording's ``condition`` column:
        ``topology=complete;duration_s=60;visibility=neighbours`` (``;cp_model=...`` when
        the condition names a model)."""
        return ";".join(
            f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}"
            for k, v in self.describe().items()
            if v is not None
        )


@dataclass(frozen=True)
class Block:
    name: str
    conditions: tuple[Condition, ...]
    order: str = "fixed"
    repeat: int = 1
    break_s: float = 0.0


@dataclass(frozen=True)
class Trial:
    """One planned trial: its block, its number in the protocol and its condition."""

    block: str
    block_index: int
    condition: Condition
    last_of_block: bool
    break_s: float


@dataclass(frozen=True)
class Protocol:
    """A parsed protocol file (see the module's documentation)."""

    path: Path
    name: str
    rooms: tuple[tuple[str, tuple[str, ...]], ...]  # (name, participant ids)
    humans: int
    cp: int
    vt_seats: tuple[str, ...]
    cp_model: str | None
    blocks: tuple[Block, ...]
    seed: int = 0
    labels: bool = False
    countdown_s: float = 3.0
    instructions: str = ""
    consent: str = ""
    study: StudySpec | None = None  # an online study ([study]: :mod:`.online`)

    def plan(self, room_index: int) -> list[Trial]:
        """The trials of room ``room_index`` in order (orders applied per block)."""
        out: list[Trial] = []
        for b, block in enumerate(self.blocks):
            conds = list(block.conditions)
            if block.order == "counterbalanced":
                r = room_index % len(conds)
                conds = conds[r:] + conds[:r]
            items = [c for _ in range(block.repeat) for c in conds]
            if block.order == "random":
                rng = np.random.default_rng(np.random.SeedSequence([self.seed, room_index, b]))
                items = [items[i] for i in rng.permutation(len(items))]
            for k, c in enumerate(items):
                out.append(Trial(block.name, b, c, k == len(items) - 1, block.break_s))
        return out

    def config(self, room_index: int, record: Path | None, **kw: Any) -> LiveConfig:
        """The :class:`LiveConfig` of room ``room_index`` (its first trial's condition)."""
        name, pids = self.rooms[room_index]
        first = self.plan(room_index)[0].condition
        return LiveConfig(
            humans=self.humans,
            cp=self.cp,
            vt=len(self.vt_seats),
            topology=first.topology,
            duration_s=first.duration_s,
            countdown_s=self.countdown_s,
            seed=int(np.random.SeedSequence([self.seed, room_index]).generate_state(1)[0]),
            model=model_path(first.cp_model or self.cp_model),
            room=name,
            labels=self.labels,
            participants=pids,
            vt_seats=self.vt_seats,
            auto_start=False,
            record=None if record is None else record / name,
            **kw,
        )


def model_path(name: str | None) -> Path | None:
    """A CP model name or file as a path (None: the shipped closed-loop CP)."""
    if name is None or name == "closed_loop":
        return None
    if name in SHIPPED_MODELS:
        from cyberplayer.policy.pretrained import pretrained_policy_path

        return pretrained_policy_path(name)
    return Path(name)


def _condition(data: Any, where: str, base: Path) -> Condition:
    t = _Table(data, where)
    topologies = tuple(x for x in TOPOLOGIES if x != "custom")
    cond = Condition(
        topology=t.choice("topology", topologies, "complete"),
        duration_s=t.number("duration", 60.0, positive=True),
        cp_model=_model(t.get("cp_model", str), base, where),
        visibility=t.choice("visibility", VISIBILITY, "neighbours"),
    )
    t.done()
    return cond


def _model(name: str | None, base: Path, where: str) -> str | None:
    if name is None or name in SHIPPED_MODELS:
        return name
    path = Path(name) if Path(name).is_absolute() else base / name
    if not path.is_file():
        raise CyberplayerError(f"{where}: model file {name!r} not found")
    return str(path)


def _seats(items: Any, where: str, base: Path) -> tuple[int, int, list[str], str | None]:
    if not isinstance(items, list) or not items:
        raise CyberplayerError(f"{where}: seats must be a list of tables ([[seats]])")
    humans = cp = 0
    vts: list[str] = []
    models: set[str | None] = set()
    for k, item in enumerate(items):
        t = _Table(item, f"{where}: seats[{k}]")
        kind = t.choice("kind", SEAT_KINDS, "")
        if kind == "human":
            humans += 1
        elif kind == "cp":
            cp += 1
            models.add(_model(t.get("model", str), base, t.where))
        else:
            preset, sig = t.get("preset", int), t.get("signature", str)
            fitted = t.get("fitted", str)
            t.done()
            if [preset, sig, fitted].count(None) != 2:
                raise CyberplayerError(
                    f"{t.where}: a vt seat needs preset = 1..7, signature = FILE or "
                    "fitted = VT.JSON (one of them)"
                )
            if sig is not None and not (base / sig).is_file() and not Path(sig).is_file():
                raise CyberplayerError(f"{t.where}: signature file {sig!r} not found")
            if fitted is not None:
                from cyberplayer.game.fitted_vt import read_vt

                path = base / fitted if (base / fitted).exists() else Path(fitted)
                vts.append(str(read_vt(path)[0]))  # every value checked now
            else:
                vts.append(str(preset) if sig is None else str(base / sig))
        t.done()
    if len(models) > 1:
        raise CyberplayerError(f"{where}: every cp seat of a room plays one model")
    order = [i["kind"] for i in items]
    if order != sorted(order, key=SEAT_KINDS.index):
        raise CyberplayerError(f"{where}: list the seats humans first, then cp, then vt")
    return humans, cp, vts, next(iter(models), None)


def _blocks(items: Any, where: str, base: Path) -> tuple[Block, ...]:
    if not isinstance(items, list) or not items:
        raise CyberplayerError(f"{where}: blocks must be a list of tables ([[blocks]])")
    out = []
    planned = 0  # trials of a room: each block's conditions times its repeat
    for k, item in enumerate(items):
        t = _Table(item, f"{where}: blocks[{k}]")
        conds = t.get("conditions", list, [])
        if not conds:
            raise CyberplayerError(f"{t.where}: conditions must be a list of one or more tables")
        repeat = t.get("repeat", int, 1)
        if repeat < 1:
            raise CyberplayerError(f"{t.where}: repeat = {repeat}: must be >= 1")
        planned += repeat * len(conds)
        require_count(planned, MAX_PROTOCOL_TRIALS, f"{t.where}: the trials planned so far")
        out.append(
            Block(
                name=t.get("name", str, f"block {k + 1}"),
                conditions=tuple(
                    _condition(c, f"{t.where}: conditions[{j}]", base) for j, c in enumerate(conds)
                ),
                order=t.choice("order", ORDERS, "fixed"),
                repeat=repeat,
                break_s=t.number("break", 0.0),
            )
        )
        t.done()
    return tuple(out)


def _rooms(items: Any, where: str, humans: int) -> tuple[tuple[str, tuple[str, ...]], ...]:
    if not isinstance(items, list) or not items:
        raise CyberplayerError(f"{where}: rooms must be a list of tables ([[rooms]])")
    out = []
    seen: dict[str, str] = {}  # participant id -> its room: one person, one seat
    for k, item in enumerate(items):
        t = _Table(item, f"{where}: rooms[{k}]")
        name = t.get("name", str, f"room{k + 1}")
        if not name.replace("-", "").replace("_", "").isalnum() or not name.isascii():
            raise CyberplayerError(f"{t.where}: name = {name!r}: letters, digits, '-', '_'")
        pids = t.get("participants", list, [])
        for pid in pids:
            check_participant_id(pid)
            if pid in seen:
                raise CyberplayerError(
                    f"{t.where}: participant {pid!r} is already seated in room {seen[pid]!r}"
                )
            seen[pid] = name
        if len(pids) > humans:
            raise CyberplayerError(f"{t.where}: {len(pids)} participants for {humans} human seats")
        out.append((name, tuple(pids)))
        t.done()
    if len({n for n, _ in out}) != len(out):
        raise CyberplayerError(f"{where}: room names must differ")
    return tuple(out)


def load_protocol(path: str | Path) -> Protocol:
    """Read and check a protocol file; one-line :class:`CyberplayerError` for any fault."""
    from cyberplayer.io.config_file import load_config

    p = Path(path)
    where = str(p)
    try:
        table = load_config(p)
    except CyberplayerError as exc:
        raise CyberplayerError(str(exc).replace("config file", "protocol file", 1)) from None
    t = _Table(table, where)
    base = p.parent
    humans, cp, vts, cp_model = _seats(t.get("seats", list), where, base)
    rooms = _rooms(t.get("rooms", list), where, humans)
    study = t.get("study", dict)
    seed = t.get("seed", int, 0)
    if seed < 0:
        raise CyberplayerError(f"{where}: seed = {seed}: must be >= 0")
    proto = Protocol(
        path=p,
        name=t.get("name", str, p.stem),
        rooms=rooms,
        humans=humans,
        cp=cp,
        vt_seats=tuple(vts),
        cp_model=cp_model,
        blocks=_blocks(t.get("blocks", list), where, base),
        seed=seed,
        labels=t.get("labels", bool, False),
        countdown_s=t.number("countdown", 3.0),
        instructions=t.get("instructions", str, ""),
        consent=t.get("consent", str, ""),
        study=None if study is None else parse_study(study, where, humans, list(rooms)),
    )
    t.done()
    for i in range(len(proto.rooms)):
        for trial in proto.plan(i):  # every condition makes a valid room
            c = trial.condition
            LiveConfig(
                humans=humans, cp=cp, vt=len(vts), topology=c.topology, duration_s=c.duration_s
            ).validate()
    return proto


def describe(proto: Protocol) -> dict[str, Any]:
    """JSON-ready protocol for ``meta.json``."""
    out: dict[str, Any] = {
        "file": str(proto.path),
        "name": proto.name,
        "seed": proto.seed,
        "labels": proto.labels,
        "instructions": proto.instructions,
        "consent": proto.consent,
        "blocks": [
            {
                "name": b.name,
                "order": b.order,
                "repeat": b.repeat,
                "break_s": b.break_s,
                "conditions": [c.describe() for c in b.conditions],
            }
            for b in proto.blocks
        ],
    }
    if proto.study is not None:
        out["study"] = proto.study.describe()
    return out
