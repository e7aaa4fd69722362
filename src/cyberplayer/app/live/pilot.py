"""``cyberplayer pilot``: run a study protocol with synthetic participants, no people.

The protocol's rooms are served as ``cyberplayer serve --protocol`` would serve them (the
same server, on 127.0.0.1 and a free port); every human seat is played over its real
WebSocket by a :class:`~cyberplayer.app.live.synthetic.SyntheticParticipant` (a hidden
VT), and every room by an automatic experimenter that starts each planned trial as soon as
the room allows. The recordings are the server's own (``--out/<room>/``), as a study with
people would leave them; ``--out/pilot.json`` adds what the server is never told: each
participant's hidden VT and client timing, with the resolved options and versions.

An online study (a protocol with ``[study]``, :mod:`.online`) is piloted through its study
link: one synthetic participant per human seat arrives, agrees, answers the forms
(:func:`synthetic_answers`), waits in the lobby, plays the seat it is given and reaches its
outcome, which ``pilot.json`` records with its room and seat.

Participants are given as a comma-separated list, cycled over the human seats in room
order: a paper VT (``VT4``), or a signature file (VT4's parameters with that signature),
each optionally followed by ``:field=value`` overrides of its parameters
(``VT4:theta_p=0.4:theta_s=0.3``).
"""

from __future__ import annotations

import argparse
import asyncio
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cyberplayer.core.errors import CyberplayerError

if TYPE_CHECKING:  # the command's parser imports this module: nothing heavy at import
    from cyberplayer.app.live.synthetic import ParticipantLog, SyntheticParticipant
    from cyberplayer.game.presets import VirtualTrainerSpec

#: The VT parameters a participant spec may override.
PARAMETERS = ("omega", "theta_p", "theta_s", "theta_v")


def parse_participant(text: str) -> VirtualTrainerSpec:
    """One participant's hidden VT: ``VTk`` or ``FILE``, then ``:field=value`` overrides."""
    from cyberplayer.app.live.game import vt_spec

    head, *overrides = text.strip().split(":")
    if not head:
        raise CyberplayerError(f"participant {text!r}: expected VT1..VT7 or a signature file")
    spec = vt_spec(head)
    values: dict[str, float] = {}
    for item in overrides:
        key, eq, value = item.partition("=")
        key = key.strip()
        if key not in PARAMETERS or not eq:
            raise CyberplayerError(
                f"participant {text!r}: expected field=value with field one of "
                f"{', '.join(PARAMETERS)}, got {item!r}"
            )
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not math.isfinite(number) or number < 0:
            raise CyberplayerError(f"participant {text!r}: {key} must be a number >= 0")
        values[key] = number
    if not values:
        return spec
    try:
        params = replace(spec.params, **values)
    except ValueError as exc:
        raise CyberplayerError(f"participant {text!r}: {exc}") from None
    name = spec.name + "".join(f"-{k}{v:g}" for k, v in values.items())
    return replace(spec, name=name, params=params)


def parse_participants(text: str) -> list[VirtualTrainerSpec]:
    """The comma-separated list of ``--participants``."""
    items = [t for t in (s.strip() for s in text.split(",")) if t]
    if not items:
        raise CyberplayerError("--participants: give at least one participant (e.g. VT4)")
    return [parse_participant(t) for t in items]


@dataclass(frozen=True)
class PilotRun:
    """A finished pilot: the recording folder and each seat's client log."""

    out: Path
    seats: list[dict[str, Any]]
    logs: list[ParticipantLog]
    experimenter: dict[str, list[dict[str, Any]]]

    @property
    def complete(self) -> bool:
        """Every synthetic participant saw the protocol's end."""
        return all(log.finished for log in self.logs)


def pilot(
    protocol_path: str | Path,
    participants: list[VirtualTrainerSpec],
    out: str | Path,
    *,
    delay_s: float = 0.15,
    send_hz: float = 60.0,
    jitter_s: float = 0.002,
    consent_s: float = 0.5,
    seed: int = 0,
    force: bool = False,
    timeout_s: float | None = None,
) -> PilotRun:
    """Run ``protocol_path`` with ``participants`` (cycled over the human seats).

    Writes the server's recording of every room to ``out/<room>/`` and ``out/pilot.json``.
    ``timeout_s`` (default: the plan's length plus a margin) stops a pilot that hangs.
    """
    from cyberplayer.app.live.guard import ServerThread
    from cyberplayer.app.live.protocol import load_protocol
    from cyberplayer.app.live.server import create_app
    from cyberplayer.app.live.study import study_rooms
    from cyberplayer.io.files import claimed_output_dir, provenance, write_json

    protocol = load_protocol(protocol_path)
    specs = _seat_specs(participants, delay_s, send_hz, jitter_s, consent_s, seed)
    with claimed_output_dir(out, force=force, inputs=[protocol_path]) as folder:
        rooms = study_rooms(protocol, folder)
        app = create_app(rooms)
        srv = ServerThread(app)  # binds a free port: the join links name it
        seats: list[tuple[str, SyntheticParticipant, dict[str, Any]]] = []
        for room in rooms:
            for seat, url in sorted(room.join_urls().items()):
                spec = replace(specs[len(seats) % len(specs)], seed=seed + len(seats))
                info = {"room": room.id, "seat": seat, "participant": room.pids[seat]}
                seats.append((url, spec, info))
        if not seats:
            srv.sock.close()
            raise CyberplayerError(f"{protocol_path}: the protocol has no human seat to pilot")
        budget = timeout_s if timeout_s is not None else _plan_seconds(rooms) * 2 + 60
        if protocol.study is not None:  # an online study: everyone through the study link
            budget += protocol.study.timeout_s
            with srv:
                logs, finals = asyncio.run(_run_online(srv.url, protocol.study, seats, budget))
            replies: dict[str, list[dict[str, Any]]] = {}
            lobby = app.state.lobby
            for (_, _, info), final in zip(seats, finals, strict=True):
                e = lobby.by_pid.get(final.get("participant", info["participant"]))
                info.update(
                    participant=e.pid if e else info["participant"],
                    room=e.room if e else None,
                    seat=e.seat if e else None,
                    outcome=final.get("outcome"),
                )
        else:
            with srv:
                logs, replies = asyncio.run(_run(srv, rooms, seats, budget))
        meta = {
            "protocol": str(protocol_path),
            "seed": seed,
            "options": {
                "delay_s": delay_s,
                "send_hz": send_hz,
                "jitter_s": jitter_s,
                "consent_s": consent_s,
            },
            "participants": [
                {**info, **spec.describe(), "finished": log.finished, "trials": len(log.trials)}
                for (_, spec, info), log in zip(seats, logs, strict=True)
            ],
            "provenance": provenance(),
        }
        write_json(Path(folder) / "pilot.json", meta)
        missing = [
            i["participant"] for (_, _, i), log in zip(seats, logs, strict=True) if not log.finished
        ]
        if missing:
            raise CyberplayerError(
                f"the pilot did not finish within {budget:.0f} s for {', '.join(missing)}"
            )
    return PilotRun(Path(out), [i for *_, i in seats], logs, replies)


def _seat_specs(
    vts: list[VirtualTrainerSpec],
    delay_s: float,
    send_hz: float,
    jitter_s: float,
    consent_s: float,
    seed: int,
) -> list[SyntheticParticipant]:
    from cyberplayer.app.live.synthetic import SyntheticParticipant

    return [
        SyntheticParticipant(
            vt, delay_s=delay_s, send_hz=send_hz, jitter_s=jitter_s, consent_s=consent_s, seed=seed
        )
        for vt in vts
    ]


def _plan_seconds(rooms: list[Any]) -> float:
    """The longest room's planned trials, countdowns and breaks, s."""
    longest = 0.0
    for room in rooms:
        plan = room.plan
        total = sum(t.condition.duration_s + room.protocol.countdown_s for t in plan)
        total += sum(b.break_s for b in room.protocol.blocks)
        longest = max(longest, total)
    return longest


def synthetic_answers(study: Any) -> dict[str, Any]:
    """A synthetic participant's answers to an online study's forms: a choice's first
    option, a Likert scale's middle point, a fixed text."""
    out: dict[str, Any] = {}
    for q in (*study.pre, *study.post):
        if q.type == "choice":
            out[q.name] = q.options[0]
        elif q.type == "likert":
            out[q.name] = (q.points + 1) // 2
        else:
            out[q.name] = "synthetic participant"
    return out


async def _run_online(
    base: str,
    study: Any,
    seats: list[tuple[str, SyntheticParticipant, dict[str, Any]]],
    budget: float,
) -> tuple[list[ParticipantLog], list[dict[str, Any]]]:
    """Every seat's synthetic participant through the study link, arriving in seat order;
    their play logs and their pages' final views (outcome, code, participant id). With an
    ``id_param``, each gets the participant id of the seat it was given."""
    from cyberplayer.app.live.synthetic import ParticipantLog, join_study

    answers = synthetic_answers(study)

    async def one(k: int, spec: SyntheticParticipant, pid: str) -> Any:
        await asyncio.sleep(0.1 * k)  # arrivals in order
        params = {p: pid if p == study.id_param else "pilot" for p in study.url_params}
        return await join_study(base, params, spec, answers=answers, timeout_s=budget)

    got = await asyncio.gather(
        *(one(k, spec, info["participant"]) for k, (_, spec, info) in enumerate(seats)),
        return_exceptions=True,
    )
    logs = [
        g.play if not isinstance(g, BaseException) and g.play else ParticipantLog() for g in got
    ]
    return logs, [{} if isinstance(g, BaseException) else g.final for g in got]


async def _run(
    srv: Any, rooms: list[Any], seats: list[tuple[str, SyntheticParticipant, Any]], budget: float
) -> tuple[list[ParticipantLog], dict[str, list[dict[str, Any]]]]:
    from cyberplayer.app.live.synthetic import ParticipantLog, play_participant, run_experimenter

    host = f"ws://{srv.host}:{srv.port}"
    experimenters = {
        room.id: asyncio.create_task(
            run_experimenter(
                f"{host}/ws/{room.id}/experimenter?token={room.experimenter_token}",
                timeout_s=budget,
            )
        )
        for room in rooms
    }
    players = [play_participant(url, spec, timeout_s=budget) for url, spec, _ in seats]
    try:
        logs = await asyncio.gather(*players)
    except TimeoutError:
        logs = [ParticipantLog() for _ in seats]
    replies: dict[str, list[dict[str, Any]]] = {}
    for name, task in experimenters.items():
        try:
            replies[name] = await asyncio.wait_for(task, 10)
        except TimeoutError:
            replies[name] = []
    return list(logs), replies


# ------------------------------------------------------------------------------ the command


def add_pilot_parser(
    subparsers: Any, parser_class: type[argparse.ArgumentParser] | None = None
) -> None:
    """Add ``pilot`` to ``subparsers``; its ``func`` returns the exit status."""
    del parser_class
    from cyberplayer.app.argtypes import non_negative_int
    from cyberplayer.app.commands import command_help

    p = subparsers.add_parser(
        "pilot",
        help=command_help("pilot"),
        description="Serve PROTOCOL.toml as serve --protocol does and play every human seat "
        "over its WebSocket with a synthetic participant: a hidden virtual trainer that "
        "sees the dots the participant page shows, with a perceptual delay, and sends its "
        "position at its own rate; an automatic experimenter starts each planned trial "
        "(an online study, a protocol with [study], goes through its study link instead: "
        "consent, lobby, forms with fixed answers, codes; outcomes in pilot.json). "
        "Writes the server's recordings to --out/<room>/ and the hidden VTs to "
        "--out/pilot.json. Runs in real time (a 60 s trial takes 60 s).",
    )
    p.add_argument("protocol", metavar="PROTOCOL.toml", help="the study protocol")
    p.add_argument(
        "--participants",
        default="VT4",
        help="hidden VTs, comma-separated, cycled over the human seats: VTk or a signature "
        "file, each with optional :field=value overrides of omega, theta_p, theta_s, "
        "theta_v (default VT4; e.g. VT4:theta_p=0.4,VT6)",
    )
    p.add_argument("--out", type=Path, required=True, help="recording folder (must not exist)")
    p.add_argument("--delay", type=float, default=150.0, help="perceptual delay, ms (default 150)")
    p.add_argument(
        "--send-rate", type=float, default=60.0, help="positions sent per second (default 60)"
    )
    p.add_argument(
        "--jitter", type=float, default=2.0, help="sd of the send interval's jitter, ms (default 2)"
    )
    p.add_argument("--seed", type=non_negative_int, default=0, help="client seed (default 0)")
    p.add_argument("--force", action="store_true", help="replace an existing --out")
    p.set_defaults(func=_cmd_pilot)


def _cmd_pilot(args: argparse.Namespace) -> int:
    participants = parse_participants(args.participants)
    run = pilot(
        args.protocol,
        participants,
        args.out,
        delay_s=args.delay / 1000,
        send_hz=args.send_rate,
        jitter_s=args.jitter / 1000,
        seed=args.seed,
        force=args.force,
    )
    for seat, log in zip(run.seats, run.logs, strict=True):
        print(
            f"room {seat['room']} seat {seat['seat']} ({seat['participant']}): "
            f"{len(log.trials)} trials, {log.sent} positions sent"
        )
    print(f"recordings and pilot.json in {run.out}")
    return 0
