"""Rooms that run an experiment protocol (:mod:`cyberplayer.app.live.protocol`), many per server.

A :class:`StudyRoom` plays its protocol's trials in the room's order, driven by the
experimenter's commands:

``next``
    start the next planned trial (refused before every human seat is connected and, with
    a consent text, has agreed to it; during a trial or a break; after the end);
``repeat``
    play the last trial's condition again (it is added, not replacing the one recorded);
``abort``
    stop the trial under way; it is recorded with ``"aborted": true`` and stays next;
``end``
    end the protocol early (no more trials).

Before the first trial participants see the instructions and the consent text; after a
block with a break they see a break screen with its countdown; at the end a closing
screen. Every trial's summary names its block, condition and place in the protocol.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from cyberplayer.app.live.game import LiveGame
from cyberplayer.app.live.protocol import Protocol, Trial, describe, model_path
from cyberplayer.app.live.room import Room, close_ws
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.policy import Policy

COMMANDS = ("next", "repeat", "abort", "end")
#: Close code of a seat whose participant withdrew or was dropped (a stand-in plays it).
CLOSE_RELEASED = 4002


class PolicyCache:
    """Cyber player policies by model path, each loaded once for every room."""

    def __init__(self) -> None:
        self._cache: dict[Path | None, Policy] = {}

    def get(self, path: Path | None) -> Policy:
        if path not in self._cache:
            from cyberplayer.learn.model_io import load_policy
            from cyberplayer.policy.pretrained import pretrained_policy_path

            self._cache[path] = load_policy(path or pretrained_policy_path("closed_loop"))
        return self._cache[path]


class StudyRoom(Room):
    """A room playing ``protocol``'s plan for room ``index``."""

    def __init__(
        self, protocol: Protocol, index: int, record: Path | None, policies: PolicyCache, **kw: Any
    ) -> None:
        self.protocol = protocol
        self.index = index
        self.plan: list[Trial] = protocol.plan(index)
        self.pos = 0  # the next planned trial
        self.current: Trial | None = None
        self.played: list[Trial] = []
        self.stage = "consent" if protocol.consent or protocol.instructions else "ready"
        self.consented: set[int] = set()
        self.break_until = 0.0
        self._aborting = False
        self._policies = policies
        self.resumed = 0
        # An online study's room: filled by the lobby, its trials started by the server.
        self.online = protocol.study is not None
        self.online_free = self.online
        self.released: set[int] = set()  # seats given up to a stand-in VT for good
        self.forgetting: set[str] = set()  # ids whose data are deleted after this trial
        self._redacting: set[str] = set()  # ids to take out of the recording's files
        config = protocol.config(index, record, **kw)
        super().__init__(config, policies.get(config.model) if config.cp else None)
        self.resumed = self._resume()
        if self.resumed:  # its group is gone: an online study seats no new one here
            self.online_free = False
        if self.resumed and self.recorder is not None:
            self.recorder.write_meta(self.meta())

    def _resume(self) -> int:
        """After a restart on the same folder: skip the trials earlier sessions completed.

        Returns the number of planned trials skipped (0 for a new recording).
        """
        if self.recorder is None or self.recorder.session == 0:
            return 0
        from cyberplayer.app.live.record import session_name

        done = -1
        for k in range(self.recorder.session):
            path = self.recorder.dir / session_name("summary.json", k)
            try:
                trials = json.loads(path.read_text())["trials"]
            except (OSError, ValueError, KeyError, TypeError):
                continue  # a session killed before its first trial ended
            for t in trials:
                proto = t.get("protocol") if isinstance(t, dict) else None
                if isinstance(proto, dict) and not proto.get("aborted"):
                    done = max(done, int(proto.get("position", -1)))
        self.pos = min(done + 1, len(self.plan))
        return self.pos

    # ------------------------------------------------------------ state

    def protocol_state(self) -> dict[str, Any]:
        nxt = self.plan[self.pos] if self.pos < len(self.plan) else None
        return {
            "name": self.protocol.name,
            "stage": self.stage,
            "position": self.pos,
            "total": len(self.plan),
            "played": len(self.played),
            "current": None if self.current is None else _trial(self.current),
            "next": None if nxt is None else _trial(nxt),
            "break_left_s": round(max(0.0, self.break_until - time.monotonic()), 1),
            "consented": sorted(self.consented),
            "resumed_at": self.resumed,
        }

    def commands(self) -> tuple[str, ...]:
        return (*COMMANDS, "start")

    def command_states(self) -> dict[str, bool]:
        return {c: self._refusal(c) is None for c in COMMANDS}

    def visible(self, seat: int) -> list[int]:
        vis = "neighbours" if self.current is None else self.current.condition.visibility
        if vis == "all":
            return [i for i in range(self.game.n) if i != seat]
        return [] if vis == "none" else list(self.game.neighbours[seat])

    def welcome_extra(self, seat: int) -> dict[str, Any]:
        return {
            "instructions": self.protocol.instructions,
            "consent": self.protocol.consent,
            "consented": seat in self.consented,
            "stage": self.stage,
        }

    def consent(self, seat: int) -> None:
        super().consent(seat)
        self.consented.add(seat)
        if self.recorder is not None:  # on disk at once: a restarted room can read it
            self.recorder.write_meta(self.meta())

    def restore_consents(self) -> list[int]:
        """After a restart on the same folder (a worker process that crashed): the seats
        whose participant agreed to the consent text in an earlier session of this room
        count as agreed (a ``consent_restored`` event each); returns those seats."""
        if self.recorder is None or self.recorder.session == 0 or not self.protocol.consent:
            return []
        from cyberplayer.app.live.record import session_name

        agreed: set[str] = set()
        for k in range(self.recorder.session):
            try:
                meta = json.loads((self.recorder.dir / session_name("meta.json", k)).read_text())
                events = list(meta["connections"])
            except (OSError, ValueError, KeyError, TypeError):
                continue
            for e in events:
                if isinstance(e, dict) and e.get("event") in ("consent", "consent_restored"):
                    agreed.add(str(e.get("participant")))
        seats = [
            s
            for s in self.game.humans
            if self.participant.get(s) in agreed and s not in self.consented
        ]
        for s in seats:
            self.consented.add(s)
            self._event("consent_restored", s)
        if seats:
            self.recorder.write_meta(self.meta())
        return seats

    # ------------------------------------------------------------ online studies

    def fill(self, seats: dict[int, str]) -> None:
        """The lobby seats these participants (seat -> id; they agreed to the consent text
        on the study's page); the human seats left are played by stand-in VTs."""
        self.online_free = False
        for seat in self.game.humans:
            if seat in seats:
                self.participant[seat] = self.pids[seat] = seats[seat]
                self.consent(seat)
            else:  # nobody came for it: no participant id in the recording
                self.participant[seat] = ""
                self.release(seat)
        if self.recorder is not None:
            self.recorder.write_meta(self.meta())

    def release(self, seat: int) -> None:
        """From now on seat ``seat`` is played by its stand-in VT (its person withdrew, was
        dropped or never came); its connection, if any, is closed."""
        self.released.add(seat)
        self._event("released", seat)
        client = self.players.get(seat)
        if client is not None:
            self.detach(seat, client)
            client.push(None)
            asyncio.get_running_loop().create_task(close_ws(client.ws, CLOSE_RELEASED, "released"))

    def forget(self, pid: str) -> None:
        """Delete participant ``pid``'s data from the room (``on_withdraw = "delete"``): at
        once between trials, else when the recording of the trial under way is closed
        (:meth:`_finish_trial`), never while a trial is being written. The rewrite of the
        recording runs in a thread (:meth:`_after_trial`); no trial starts before it is
        done (it holds the room as a trial's summary does)."""
        self.forgetting.add(pid)
        if self.phase in ("countdown", "running") or self._summary_task is not None:
            return  # the trial's end does it
        self._forget_in_memory()
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:  # no server loop (a script, a test): at once
            asyncio.run(self._after_trial())
            return

        async def rewrite() -> None:
            try:
                await self._after_trial()
            finally:
                self._summary_task = None

        self._summary_task = loop.create_task(rewrite())

    def _forget_in_memory(self) -> set[int]:
        """Blank the participants of ``forgetting`` everywhere the room keeps them: the
        seat maps, the connection events, the trials' summaries (their player entries keep
        seat, name and kind only). Returns their seats; their ids wait in ``_redacting``
        for the recording's rewrite."""
        gone, self.forgetting = self.forgetting, set()
        seats = {k for k, v in self.participant.items() if v and v in gone}
        if not gone:
            return seats
        self._redacting |= gone
        for table in (self.pids, self.participant):
            for k, v in table.items():
                if v in gone:
                    table[k] = ""
        for e in self.events:
            if e.get("participant") in gone:
                e["participant"] = ""
        for s in self.summaries:
            people = s.get("participants") or {}
            for k, v in people.items():
                if v in gone:
                    people[k] = ""
            for i, p in enumerate(s.get("players", [])):
                if p.get("participant") in gone:
                    s["players"][i] = _deleted(p)
        return seats

    async def _after_trial(self) -> None:
        """The recording's rewrite without the forgotten participants (in a thread:
        :meth:`Recorder.redact` reads and writes the session's whole CSV, 0.6 s for ten
        45-s trials of six players), then ``summary.json`` and ``meta.json`` again."""
        gone, self._redacting = self._redacting, set()
        if not gone or self.recorder is None:
            return
        await asyncio.to_thread(self.recorder.redact, gone)
        if self.summaries:
            self.recorder.write_summary(
                {
                    "trials": self.summaries,
                    "names": self.names,
                    "participants": self.participant_report(),
                }
            )
        self.recorder.write_meta(self.meta())
        self._check_recorder()

    def check_seat(self, room: str, seat: str | None, token: str | None) -> int | None:
        k = super().check_seat(room, seat, token)
        return None if k in self.released else k

    def play_path(self, seat: int) -> str:
        """The participant page of ``seat`` (a path: the study's host and scheme apply)."""
        url = self.join_urls()[seat]
        return url[url.index("/play/") :]

    def tick(self, now: float) -> None:
        super().tick(now)
        if self.online and not self.online_free and self.stage != "finished":
            if self.released >= set(self.game.humans) and self._refusal("end") is None:
                self.command("end")  # every person has left: no trials for stand-ins only
            elif self._refusal("next") is None:
                self.command("next")
            elif self.pos >= len(self.plan) and self._refusal("end") is None:
                self.command("end")

    def meta(self) -> dict[str, Any]:
        out = super().meta()
        if hasattr(self, "plan"):
            out["protocol"] = describe(self.protocol)
            out["plan"] = [_trial(t) for t in self.plan]
            out["resumed_at"] = self.resumed
        return out

    # ------------------------------------------------------------ commands

    def _refusal(self, kind: str) -> str | None:
        if self.stage == "finished":
            return "the protocol has ended"
        running = self.phase in ("countdown", "running") or self._summary_task is not None
        if kind == "abort":
            return None if self.phase in ("countdown", "running") else "no trial to abort"
        if kind == "end":
            return None if not running else "abort the trial under way first"
        if kind == "repeat" and not self.played:
            return "no trial to repeat yet"
        if kind == "next" and self.pos >= len(self.plan):
            return "every planned trial was played (end, or repeat the last)"
        base = self.can_start()
        if base is not None:
            return base
        if self.stage == "break" and time.monotonic() < self.break_until:
            return "the break is not over"
        if self.online_free:
            return "the lobby has not filled the room yet"
        present = [i for i in self.game.humans if i not in self.released]
        missing = [i for i in present if not self.game.connected[i]]
        if missing:
            return f"seat(s) {missing} not connected"
        if self.protocol.consent and (unsigned := set(present) - self.consented):
            return f"seat(s) {sorted(unsigned)} have not agreed to the consent text"
        return None

    def command(self, kind: str) -> str | None:
        kind = "next" if kind == "start" else kind
        refused = self._refusal(kind)
        if refused is not None:
            return refused
        if kind == "abort":
            if self.phase == "countdown":
                self.phase, self.current = ("ended" if self.played else "waiting"), None
                self.stage = "ready"
            else:
                self._aborting = True
                self._end_trial()
        elif kind == "end":
            self._finish_protocol()
        else:
            trial = self.plan[self.pos] if kind == "next" else self.played[-1]
            self._begin(trial)
        return None

    def _begin(self, trial: Trial) -> None:
        c = trial.condition
        model = model_path(c.cp_model or self.protocol.cp_model)
        config = replace(
            self.config,
            topology=c.topology,
            duration_s=c.duration_s,
            model=model,
            seed=self.config.seed + len(self.played) + 1,
        )
        old = self.game
        game = LiveGame(config, self._policies.get(model) if config.cp else None)
        game.connected[:], game.latest[:], game.stats = old.connected, old.latest, old.stats
        game.x[game.humans] = old.x[old.humans]
        game.trial = old.trial + (1 if self.started_trials else 0)
        game.warm_up()
        self.game, self.current, self.stage = game, trial, "trial"
        self._countdown()

    def trial_labels(self) -> dict[str, str]:
        """The running trial's block name and condition (:meth:`Condition.label`)."""
        if self.current is None:
            return super().trial_labels()
        return {"block": self.current.block, "condition": self.current.condition.label()}

    def _finish_protocol(self) -> None:
        self.stage = "finished"
        msg = json.dumps({"type": "finished", "text": "The study is over. Thank you!"})
        for c in list(self.players.values()):
            c.push(msg)

    def _finish_trial(
        self, summary: dict[str, Any], trial: int, stopped: str | None, graph: Any, x: Any
    ) -> None:
        current = self.current
        aborted, self._aborting = self._aborting, False
        if current is not None:
            summary["protocol"] = {
                **_trial(current),
                "room": self.id,
                "aborted": aborted,
                "position": self.pos,
            }
            if not aborted:
                self.played.append(current)
                if self.pos < len(self.plan) and current is self.plan[self.pos]:
                    self.pos += 1
        if aborted:
            summary.setdefault("notes", []).append("aborted by the experimenter")
        # The trial's samples are all written: the withdrawals to delete are taken out of
        # memory now, this trial's summary included, before its files are written; the
        # recording's rewrite follows in _after_trial, before the next trial may start.
        gone = self._forget_in_memory()  # the recording's rewrite: in _after_trial
        for i, p in enumerate(summary.get("players", [])):
            if p.get("kind") == "human" and p.get("seat") in gone:
                summary["players"][i] = _deleted(p)
        super()._finish_trial(summary, trial, stopped, graph, x)
        self.current = None
        if self.pos >= len(self.plan):
            self.stage = "ready"
        elif current is not None and current.last_of_block and current.break_s > 0 and not aborted:
            self.stage = "break"
            self.break_until = time.monotonic() + current.break_s
            msg = json.dumps({"type": "break", "seconds": current.break_s})
            for c in list(self.players.values()):
                c.push(msg)
        else:
            self.stage = "ready"


def _deleted(player: dict[str, Any]) -> dict[str, Any]:
    """A summary's player entry whose participant's data were deleted: seat, name, kind."""
    return {**{k: player[k] for k in ("seat", "name", "kind") if k in player}, "deleted": True}


def _trial(t: Trial) -> dict[str, Any]:
    return {"block": t.block, "block_index": t.block_index, **t.condition.describe()}


def study_rooms(
    protocol: Protocol,
    record: Path | None,
    *,
    indices: Sequence[int] | None = None,
    policies: PolicyCache | None = None,
    **kw: Any,
) -> list[StudyRoom]:
    """One :class:`StudyRoom` per room of ``protocol`` (or per room of ``indices``, the
    rooms' places in the protocol: a worker process's share), sharing loaded policies.

    ``record`` is the study's recording folder (each room records in ``record/<room>``).
    """
    policies = PolicyCache() if policies is None else policies
    if protocol.cp:  # load every model now: not in the event loop when a trial starts
        for i in range(len(protocol.rooms)):
            for t in protocol.plan(i):
                policies.get(model_path(t.condition.cp_model or protocol.cp_model))
    which = range(len(protocol.rooms)) if indices is None else indices
    try:
        return [StudyRoom(protocol, i, record, policies, **kw) for i in which]
    except OSError as exc:
        raise CyberplayerError(f"cannot start the study: {exc}") from None
