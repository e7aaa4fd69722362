"""Online studies: one study link, a lobby that fills the protocol's rooms, recruitment ids,
completion codes, consent with a decline, withdrawal, pre- and post-study forms.

A protocol with a ``[study]`` section (:mod:`.protocol`) is served as an online study::

    [study]
    debrief = "Thank you! The study was about ..."
    on_withdraw = "mark"       # mark: a withdrawn participant's data kept, marked;
                               # delete: their samples, answers and ids deleted

    [study.lobby]
    timeout = 120.0            # s a participant waits at most in the lobby
    on_timeout = "leave"       # leave: sent away with the timed_out code;
                               # stand_in: the room starts, empty seats played by stand-in VTs
    min_group = 2              # stand_in only: people needed before stand-ins fill the rest
    assignment = "arrival"     # arrival order, or the name of a URL parameter whose value
                               # groups participants (e.g. a condition set by the platform)
    rooms_for = {A = ["group-a"], B = ["group-b"]}   # with a URL parameter: the rooms
                               # each value fills (other values: the rooms not named;
                               # default: any room)
    drop_after = 30.0          # s disconnected from the room before a person is dropped

    [study.recruitment]
    url_params = ["PROLIFIC_PID", "STUDY_ID", "SESSION_ID"]   # required in the study link
    id_param = "PROLIFIC_PID"  # its value is the participant id

    [study.outcomes.completed]         # also timed_out, withdrew, declined, dropped
    code = "C1A2B3"
    redirect = "https://app.prolific.com/submissions/complete?cc=C1A2B3"
                                       # {NAME}: the study link's URL parameter NAME
    message = "Thank you for taking part."
    redirect_after = 5.0               # s before the page follows the redirect by itself
                                       # (default: only a link)

    [[study.forms.post]]               # also [[study.forms.pre]]
    name = "effort"                    # the question's name in forms.csv
    type = "likert"                    # text, choice or likert
    prompt = "How hard did you try to move together?"
    points = 7                         # likert: 2..11 points (default 5)
    labels = ["not at all", "very hard"]
    [[study.forms.post]]
    name = "partner"
    type = "choice"
    prompt = "Was one of the others a computer?"
    options = ["yes", "no", "don't know"]

The group size is the protocol's human seats; the rooms are the protocol's ``[[rooms]]``,
filled in their order. Every key is checked at start (one line, exit 2).

A participant's way through the study (:class:`Entrant`): ``consent`` (instructions and
consent text, with *I agree* and *I decline*) -> ``pre`` (the pre-study form) -> ``lobby``
-> ``playing`` (the room's participant page, with a *withdraw* control) -> ``post`` (the
exit form) -> ``done``, with one outcome: ``completed``, ``timed_out`` (the lobby's
timeout), ``withdrew``, ``declined`` or ``dropped`` (disconnected from the room for longer
than ``drop_after`` seconds and not back). Data of people who withdraw or are dropped are
kept and marked by their outcome in ``participants.csv``; a stand-in VT plays their seat
from then on. With ``on_withdraw = "delete"`` the data of a person who withdraws are
deleted instead: their answers, their ``participants.csv`` row's values (one row stays:
outcome ``withdrew``, stage ``deleted``, nothing else) and, once the trial under way has
been recorded, their samples in the room's files (:meth:`StudyRoom.forget`).

The :class:`Lobby` holds every entrant and writes, in the recording's ``_study/`` folder,
``participants.csv`` (one row per participant: outcome, room, seat, times, the URL
parameters as ``param_<NAME>``), ``forms.csv`` (one row per answer), ``meta.json`` (the
study section, the seed, the versions) and ``columns.json``.
"""

from __future__ import annotations

import math
import re
import secrets
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any
from urllib.parse import urlsplit

from cyberplayer.app.live.keys import Table
from cyberplayer.core.errors import CyberplayerError

if TYPE_CHECKING:
    from cyberplayer.app.live.study import StudyRoom

#: A URL parameter's place in a redirect URL: ``{PROLIFIC_PID}``.
_PLACE = re.compile(r"\{(\w+)\}")
OUTCOMES = ("completed", "timed_out", "withdrew", "declined", "dropped")
FORM_TYPES = ("text", "choice", "likert")
ON_TIMEOUT = ("leave", "stand_in")
ON_WITHDRAW = ("mark", "delete")
#: The folder of the study's own tables inside the recording (a room may not take its name).
STUDY_DIR = "_study"
#: A participant disconnected from their room this long (s) is dropped; a stand-in plays on.
DROP_AFTER_S = 30.0
#: A participant in the lobby whose page has not asked for news this long (s) has left:
#: they are not seated (outcome ``dropped``).
LOBBY_GONE_S = 15.0
#: Longest text answer and longest URL parameter value (characters).
MAX_TEXT = 2000
MAX_PARAM = 200
#: Participants a study takes at most (arrivals beyond are turned away with a page).
MAX_ENTRANTS = 10_000

DEFAULT_MESSAGES = {
    "completed": "Thank you for taking part.",
    "timed_out": "Sorry: not enough participants arrived in time to form a group.",
    "withdrew": "You have withdrawn from the study.",
    "declined": "You declined to take part. Thank you for your time.",
    "dropped": "Your connection to the study was lost.",
}


@dataclass(frozen=True)
class Question:
    """One question of a form."""

    name: str
    type: str
    prompt: str
    options: tuple[str, ...] = ()
    points: int = 5
    labels: tuple[str, ...] = ()
    required: bool = True

    def describe(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "type": self.type,
            "prompt": self.prompt,
            "options": list(self.options),
            "points": self.points,
            "labels": list(self.labels),
            "required": self.required,
        }

    def check(self, value: Any) -> str:
        """The answer as recorded (text), or :class:`CyberplayerError` saying what is wrong."""
        if value is None or value == "":
            if self.required:
                raise CyberplayerError(f"{self.name}: an answer is needed")
            return ""
        if self.type == "text":
            if not isinstance(value, str) or len(value) > MAX_TEXT:
                raise CyberplayerError(f"{self.name}: a text of at most {MAX_TEXT} characters")
            return value
        if self.type == "choice":
            if value not in self.options:
                raise CyberplayerError(f"{self.name}: choose one of {', '.join(self.options)}")
            return str(value)
        ok = isinstance(value, int | str) and str(value).isdigit()
        if not ok or not 1 <= int(value) <= self.points:
            raise CyberplayerError(f"{self.name}: a whole number 1..{self.points}")
        return str(int(value))


@dataclass(frozen=True)
class Outcome:
    code: str = ""
    redirect: str = ""  # may hold {NAME}: the URL parameter NAME, URL-encoded
    message: str = ""
    redirect_after_s: float | None = None  # None: the page shows a link only

    def redirect_for(self, params: Mapping[str, str]) -> str:
        """The redirect URL with the participant's URL parameters in its ``{NAME}`` places."""
        from urllib.parse import quote

        return _PLACE.sub(lambda m: quote(params.get(m.group(1), ""), safe=""), self.redirect)


@dataclass(frozen=True)
class StudySpec:
    """The ``[study]`` section of a protocol (see the module's documentation)."""

    timeout_s: float = 120.0
    on_timeout: str = "leave"
    min_group: int = 1
    assignment: str = "arrival"
    rooms_for: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    drop_after_s: float = DROP_AFTER_S
    on_withdraw: str = "mark"
    url_params: tuple[str, ...] = ()
    id_param: str | None = None
    outcomes: Mapping[str, Outcome] = field(default_factory=dict)
    pre: tuple[Question, ...] = ()
    post: tuple[Question, ...] = ()
    debrief: str = ""

    def outcome(self, name: str) -> Outcome:
        found = self.outcomes.get(name, Outcome())
        return replace(found, message=found.message or DEFAULT_MESSAGES[name])

    def describe(self) -> dict[str, Any]:
        return {
            "lobby": {
                "timeout_s": self.timeout_s,
                "on_timeout": self.on_timeout,
                "min_group": self.min_group,
                "assignment": self.assignment,
                "rooms_for": {k: list(v) for k, v in self.rooms_for.items()},
                "drop_after_s": self.drop_after_s,
            },
            "recruitment": {"url_params": list(self.url_params), "id_param": self.id_param},
            "on_withdraw": self.on_withdraw,
            "outcomes": {k: vars(self.outcome(k)) for k in OUTCOMES},
            "forms": {
                "pre": [q.describe() for q in self.pre],
                "post": [q.describe() for q in self.post],
            },
            "debrief": self.debrief,
        }


def _name(value: Any, where: str) -> str:
    if not (isinstance(value, str) and value.isascii() and value.isidentifier()):
        raise CyberplayerError(f"{where}: {value!r}: a name of letters, digits and '_'")
    return value


def check_redirect(url: str, where: str) -> str:
    """``url`` if it is an http(s) URL with a host; else one line naming it."""
    parts = urlsplit(url)
    if parts.scheme not in ("http", "https") or not parts.netloc:
        raise CyberplayerError(f"{where}: redirect = {url!r}: an http:// or https:// URL")
    return url


def _rooms_for(table: dict[str, Any], where: str, names: list[str]) -> dict[str, tuple[str, ...]]:
    """``rooms_for``: a URL parameter's value -> the rooms it may fill (each room once)."""
    out: dict[str, tuple[str, ...]] = {}
    taken: dict[str, str] = {}
    for value, rooms in table.items():
        if not isinstance(rooms, list) or not rooms or not all(isinstance(r, str) for r in rooms):
            raise CyberplayerError(f"{where}: rooms_for.{value}: a list of room names")
        for r in rooms:
            if r not in names:
                raise CyberplayerError(f"{where}: rooms_for.{value}: no room named {r!r}")
            if r in taken:
                raise CyberplayerError(
                    f"{where}: rooms_for: room {r!r} is given to both {taken[r]!r} and {value!r}"
                )
            taken[r] = value
        out[value] = tuple(rooms)
    return out


def _questions(items: Any, where: str) -> tuple[Question, ...]:
    if not isinstance(items, list):
        raise CyberplayerError(f"{where}: a list of questions ([[{where.split(': ')[-1]}]])")
    out: list[Question] = []
    for k, item in enumerate(items):
        t = Table(item, f"{where}[{k}]")
        kind = t.choice("type", FORM_TYPES, "")
        name = _name(t.get("name", str, ""), f"{t.where}: name")
        prompt = t.get("prompt", str, "")
        if not prompt:
            raise CyberplayerError(f"{t.where}: prompt: the question's text is needed")
        options = tuple(t.get("options", list, []))
        if kind == "choice" and (len(options) < 2 or not all(isinstance(o, str) for o in options)):
            raise CyberplayerError(f"{t.where}: options: a choice needs two or more texts")
        if kind != "choice" and options:
            raise CyberplayerError(f"{t.where}: options are for type = 'choice' only")
        points = t.get("points", int, 5)
        if not 2 <= points <= 11:
            raise CyberplayerError(f"{t.where}: points = {points}: a Likert scale has 2..11")
        labels = tuple(t.get("labels", list, []))
        if labels and (len(labels) != 2 or not all(isinstance(x, str) for x in labels)):
            raise CyberplayerError(f"{t.where}: labels: two texts, the scale's two ends")
        out.append(
            Question(name, kind, prompt, options, points, labels, t.get("required", bool, True))
        )
        t.done()
    names = [q.name for q in out]
    if len(set(names)) != len(names):
        raise CyberplayerError(f"{where}: question names must differ")
    return tuple(out)


def parse_study(
    data: Any, where: str, humans: int, rooms: list[tuple[str, tuple[str, ...]]]
) -> StudySpec:
    """The ``[study]`` table of a protocol with ``humans`` human seats per room."""
    where = f"{where}: study"
    t = Table(data, where)
    if humans < 1:
        raise CyberplayerError(f"{where}: the seat plan has no human seat: a lobby can never fill")
    for name, pids in rooms:
        if name == STUDY_DIR:
            raise CyberplayerError(
                f"{where}: a room may not be named {STUDY_DIR!r} (the study's tables)"
            )
        if pids:
            raise CyberplayerError(
                f"{where}: room {name!r} lists participants: in an online study the ids come "
                "from the study link"
            )
    lobby = Table(t.get("lobby", dict, {}), f"{where}.lobby")
    timeout = lobby.number("timeout", 120.0, positive=True)
    on_timeout = lobby.choice("on_timeout", ON_TIMEOUT, "leave")
    min_group = lobby.get("min_group", int, 1)
    size = lobby.get("group_size", int, humans)
    assignment = lobby.get("assignment", str, "arrival")
    rooms_for = _rooms_for(lobby.get("rooms_for", dict, {}), lobby.where, [n for n, _ in rooms])
    drop_after = lobby.number("drop_after", DROP_AFTER_S, positive=True)
    lobby.done()
    if size != humans:
        raise CyberplayerError(
            f"{where}.lobby: group_size = {size} can never fill: the seat plan has {humans} "
            "human seat(s) per room"
        )
    if not 1 <= min_group <= humans:
        raise CyberplayerError(
            f"{where}.lobby: min_group = {min_group}: must be 1..{humans} (the human seats)"
        )
    if "min_group" in lobby.data and on_timeout != "stand_in":
        raise CyberplayerError(f"{where}.lobby: min_group goes with on_timeout = 'stand_in'")
    rec = Table(t.get("recruitment", dict, {}), f"{where}.recruitment")
    params = rec.get("url_params", list, [])
    for p in params:
        _name(p, f"{rec.where}: url_params")
    if len(set(params)) != len(params):
        raise CyberplayerError(f"{rec.where}: url_params must differ")
    id_param = rec.get("id_param", str)
    rec.done()
    if id_param is not None and id_param not in params:
        raise CyberplayerError(f"{rec.where}: id_param = {id_param!r} is not in url_params")
    if rooms_for and assignment == "arrival":
        raise CyberplayerError(f"{where}.lobby: rooms_for needs assignment = a URL parameter")
    if assignment != "arrival" and assignment not in params:
        raise CyberplayerError(
            f"{where}.lobby: assignment = {assignment!r}: 'arrival' or one of url_params "
            f"({', '.join(params) or 'none given'})"
        )
    outs = Table(t.get("outcomes", dict, {}), f"{where}.outcomes")
    outcomes: dict[str, Outcome] = {}
    for name in OUTCOMES:
        if name not in outs.data:
            outs.read.add(name)
            continue
        o = Table(outs.get(name, dict), f"{outs.where}.{name}")
        code = o.get("code", str, "")
        redirect = o.get("redirect", str, "")
        if redirect:
            check_redirect(redirect, o.where)
        for place in _PLACE.findall(redirect):
            if place not in params:
                raise CyberplayerError(f"{o.where}: redirect: {{{place}}} is not one of url_params")
        after = o.get("redirect_after", (int, float))
        if after is not None:
            if not redirect:
                raise CyberplayerError(f"{o.where}: redirect_after needs a redirect")
            after = o.number("redirect_after", 0.0)
        outcomes[name] = Outcome(code, redirect, o.get("message", str, ""), after)
        o.done()
    outs.done()
    forms = Table(t.get("forms", dict, {}), f"{where}.forms")
    pre = _questions(forms.get("pre", list, []), f"{where}.forms.pre")
    post = _questions(forms.get("post", list, []), f"{where}.forms.post")
    forms.done()
    on_withdraw = t.choice("on_withdraw", ON_WITHDRAW, "mark")
    spec = StudySpec(
        timeout_s=timeout,
        on_timeout=on_timeout,
        min_group=min_group,
        assignment=assignment,
        rooms_for=rooms_for,
        drop_after_s=drop_after,
        on_withdraw=on_withdraw,
        url_params=tuple(params),
        id_param=id_param,
        outcomes=outcomes,
        pre=pre,
        post=post,
        debrief=t.get("debrief", str, ""),
    )
    t.done()
    return spec


# ------------------------------------------------------------------ the lobby


@dataclass
class Entrant:
    """One participant of an online study, from the study link to their outcome."""

    pid: str
    token: str
    params: dict[str, str]
    arrived: float
    stage: str = "consent"  # consent, pre, lobby, playing, post, done
    outcome: str | None = None
    room: str | None = None
    seat: int | None = None
    waiting_since: float = math.nan
    consented: float = math.nan
    assigned: float = math.nan
    ended: float = math.nan
    away_since: float = math.nan  # disconnected from the room since (server time)
    seen: float = math.nan  # their page's last request (server time)
    answers: list[tuple[str, str, str, str, float]] = field(default_factory=list)
    key: str = ""  # the assignment's URL parameter value ("": by arrival)
    deleted: bool = False  # withdrew with on_withdraw = "delete": nothing of theirs recorded


class Lobby:
    """Every entrant of an online study; fills the rooms; records participants and forms.

    ``rooms`` are the study's rooms in the protocol's order; ``clock`` gives the server's
    time (Unix seconds); ``folder`` is where the study's tables go (None: not recorded).
    """

    def __init__(
        self,
        spec: StudySpec,
        rooms: list[StudyRoom],
        *,
        folder: Path | None = None,
        meta: dict[str, Any] | None = None,
        clock: Callable[[], float] = time.time,
        consent: bool = True,
    ) -> None:
        self.spec, self.rooms, self.clock = spec, rooms, clock
        self.asks_consent = consent
        self.humans = len(rooms[0].game.humans)
        self.entrants: dict[str, Entrant] = {}  # by token
        self.by_pid: dict[str, Entrant] = {}
        self.folder = folder
        self.session = 0
        self.error: str | None = None
        self._meta = meta or {}
        self.earlier: set[str] = set()  # ids of earlier sessions' participants
        if folder is not None:
            self._start_folder(folder)

    # ------------------------------------------------------------ the files

    def _start_folder(self, folder: Path) -> None:
        from cyberplayer.app.live.record import next_session, session_name
        from cyberplayer.io.files import provenance, write_json

        try:
            folder.mkdir(parents=True, exist_ok=True)
            self.session = next_session(folder)
            self.earlier = _earlier_ids(folder)
            write_json(
                folder / session_name("meta.json", self.session),
                {
                    "command": "serve --protocol (online study)",
                    "study": self.spec.describe(),
                    **self._meta,
                    "session": self.session,
                    "provenance": provenance(),
                },
            )
        except OSError as exc:
            raise CyberplayerError(f"cannot record the study in {str(folder)!r}: {exc}") from None
        self.save()

    def table_paths(self) -> tuple[Path, Path] | None:
        from cyberplayer.app.live.record import session_name

        if self.folder is None:
            return None
        return (
            self.folder / session_name("participants.csv", self.session),
            self.folder / session_name("forms.csv", self.session),
        )

    def participant_rows(self) -> tuple[list[str], list[list[str]]]:
        """``participants.csv``: its header and one row per participant, in arrival order."""
        params = [f"param_{p}" for p in self.spec.url_params if p != self.spec.id_param]
        head = [
            "participant",
            "outcome",
            "stage",
            "room",
            "seat",
            "arrived_unix",
            "consented_unix",
            "assigned_unix",
            "ended_unix",
            "lobby_wait_s",
            "completion_code",
            *params,
        ]
        rows = []
        for e in self.entrants.values():
            if e.deleted:  # one row saying so, with no identifying value
                code = self.spec.outcome("withdrew").code
                rows.append(["", "withdrew", "deleted", *[""] * 7, code, *[""] * len(params)])
                continue
            wait = e.assigned - e.waiting_since if math.isfinite(e.assigned) else math.nan
            if e.outcome == "timed_out":
                wait = e.ended - e.waiting_since
            rows.append(
                [
                    e.pid,
                    e.outcome or "",
                    e.stage,
                    e.room or "",
                    "" if e.seat is None else str(e.seat),
                    *(_t(v) for v in (e.arrived, e.consented, e.assigned, e.ended)),
                    "" if not math.isfinite(wait) else f"{wait:.3f}",
                    self.spec.outcome(e.outcome).code if e.outcome else "",
                    *(e.params.get(p[6:], "") for p in params),
                ]
            )
        return head, rows

    def save(self) -> None:
        """Write ``participants.csv``, ``forms.csv`` and ``columns.json`` (atomically)."""
        paths = self.table_paths()
        if paths is None:
            return
        from cyberplayer.io.files import atomic_write_text, csv_rows, write_codebook

        head, rows = self.participant_rows()
        forms = [["participant", "form", "question", "type", "answer", "answered_unix"]]
        for e in self.entrants.values():
            if not e.deleted:
                forms += [[e.pid, f, q, k, a, _t(at)] for f, q, k, a, at in e.answers]
        try:
            atomic_write_text(paths[0], csv_rows([head, *rows]))
            atomic_write_text(paths[1], csv_rows(forms))
            write_codebook(paths[0].parent)
            self.error = None
        except OSError as exc:  # the study goes on; the dashboard shows it
            self.error = str(exc)

    # ------------------------------------------------------------ arrivals

    def arrive(self, query: Mapping[str, str]) -> Entrant:
        """The entrant of a study link's ``query`` (the same person again: their entry).

        Raises :class:`CyberplayerError` (shown to the participant as one page) for a
        missing or bad parameter, or a full study.
        """
        from cyberplayer.app.live.game import check_participant_id

        missing = [p for p in self.spec.url_params if not query.get(p)]
        if missing:
            raise CyberplayerError(
                f"This study link is missing the parameter(s) {', '.join(missing)}. Please "
                "open the study from the link your recruitment platform gave you."
            )
        params: dict[str, str] = {}
        for p in self.spec.url_params:
            value = query[p]
            if len(value) > MAX_PARAM or not value.isprintable():
                raise CyberplayerError(f"The study link's parameter {p} is not valid.")
            params[p] = value
        if self.spec.id_param is not None:
            try:
                pid = check_participant_id(params[self.spec.id_param])
            except CyberplayerError:
                raise CyberplayerError(
                    f"The study link's {self.spec.id_param} is not a valid participant id."
                ) from None
            if pid in self.by_pid:
                return self.by_pid[pid]
            if pid in self.earlier:
                raise CyberplayerError("You have already taken part in this study. Thank you!")
        else:
            pid = f"W-{secrets.token_hex(4)}"
        if len(self.entrants) >= MAX_ENTRANTS:
            raise CyberplayerError("This study is full. Thank you for your interest.")
        key = "" if self.spec.assignment == "arrival" else params[self.spec.assignment]
        now = self.clock()
        e = Entrant(pid, secrets.token_urlsafe(16), params, now, seen=now, key=key)
        if not self.asks_consent:
            e.consented = now
            self._after_consent(e, now)
        self.entrants[e.token] = e
        self.by_pid[pid] = e
        self.save()
        return e

    def get(self, token: str) -> Entrant | None:
        found = self.entrants.get(token)
        if found is None:
            return None
        return found if secrets.compare_digest(found.token, token) else None

    # ------------------------------------------------------------ actions

    def _after_consent(self, e: Entrant, now: float) -> None:
        e.stage = "pre" if self.spec.pre else "lobby"
        if e.stage == "lobby":
            e.waiting_since = now

    def act(self, e: Entrant, action: str, body: Mapping[str, Any]) -> None:
        """A participant's action: consent, decline, pre, post (answers), withdraw.

        Raises :class:`CyberplayerError` when it does not apply now or an answer is bad.
        """
        now = self.clock()
        e.seen = now
        if action == "consent" and e.stage == "consent":
            e.consented = now
            self._after_consent(e, now)
        elif action == "decline" and e.stage == "consent":
            self._end(e, "declined", now)
        elif action in ("pre", "post") and e.stage == action:
            questions = self.spec.pre if action == "pre" else self.spec.post
            answers = body.get("answers")
            if not isinstance(answers, dict):
                raise CyberplayerError('expected {"answers": {question: answer, ...}}')
            checked = [(q, q.check(answers.get(q.name))) for q in questions]
            e.answers += [(action, q.name, q.type, a, now) for q, a in checked]
            if action == "pre":
                e.stage, e.waiting_since = "lobby", now
            else:
                self._end(e, "completed", now)
        elif action == "withdraw" and e.stage in ("pre", "lobby", "playing", "post"):
            if e.stage == "playing":
                self._release(e)
            self._end(e, "withdrew", now)
            if self.spec.on_withdraw == "delete":
                self._delete(e)
        else:
            raise CyberplayerError(f"{action!r} does not apply now (stage: {e.stage})")
        self.update()
        self.save()

    def _delete(self, e: Entrant) -> None:
        """``on_withdraw = "delete"``: ``e``'s answers go, their row in ``participants.csv``
        keeps only that someone withdrew, and their room deletes their samples when the
        trial under way has been recorded (:meth:`StudyRoom.forget`). Their entry stays in
        memory only, so that the same id opening the link again sees their final page."""
        e.deleted, e.answers = True, []
        room = self._room(e.room)
        if room is not None:
            room.forget(e.pid)

    def _end(self, e: Entrant, outcome: str, now: float) -> None:
        e.stage, e.outcome, e.ended = "done", outcome, now

    def _release(self, e: Entrant) -> None:
        room = self._room(e.room)
        if room is not None and e.seat is not None:
            room.release(e.seat)

    def _room(self, name: str | None) -> StudyRoom | None:
        return next((r for r in self.rooms if r.id == name), None)

    # ------------------------------------------------------------ the lobby's clock

    def update(self) -> bool:
        """Fill rooms, time out waiting entrants, drop the long-disconnected, move the
        players of finished rooms to the exit form. Returns True when anything changed."""
        now = self.clock()
        changed = self._finish_rooms(now) | self._drop(now)
        free = [r for r in self.rooms if r.online_free]
        for e in self.entrants.values():
            if e.stage == "lobby" and now - e.seen > LOBBY_GONE_S:
                self._end(e, "dropped", now)  # closed the lobby's page: not seated
                changed = True
        waiting = [e for e in self.entrants.values() if e.stage == "lobby"]
        by_key: dict[str, list[Entrant]] = {}
        for e in waiting:  # arrival order: dicts keep insertion order
            by_key.setdefault(e.key, []).append(e)
        for key, group in by_key.items():
            mine = [r for r in free if self._may_fill(key, r.id)]
            while mine and len(group) >= self.humans:
                room = mine.pop(0)
                free.remove(room)
                self._seat(room, group[: self.humans], now)
                del group[: self.humans]
                changed = True
            late = [e for e in group if now - e.waiting_since >= self.spec.timeout_s]
            if not late:
                continue
            if self.spec.on_timeout == "stand_in" and mine and len(group) >= self.spec.min_group:
                free.remove(mine[0])
                self._seat(mine[0], group, now)
            else:
                for e in late:
                    self._end(e, "timed_out", now)
            changed = True
        if changed:
            self.save()
        return changed

    def _may_fill(self, key: str, room: str) -> bool:
        """Whether participants of URL-parameter value ``key`` may fill ``room``: its own
        rooms in ``rooms_for``; a value not named there, the rooms no value is given."""
        given = self.spec.rooms_for
        if key in given:
            return room in given[key]
        return all(room not in rooms for rooms in given.values())

    def _seat(self, room: StudyRoom, group: list[Entrant], now: float) -> None:
        seats = list(room.game.humans)
        for e, seat in zip(group, seats, strict=False):
            e.stage, e.room, e.seat, e.assigned = "playing", room.id, seat, now
        room.fill({seat: e.pid for e, seat in zip(group, seats, strict=False)})

    def _finish_rooms(self, now: float) -> bool:
        changed = False
        for e in self.entrants.values():
            if e.stage != "playing":
                continue
            room = self._room(e.room)
            if room is not None and room.stage == "finished":
                if self.spec.post:
                    e.stage = "post"
                else:
                    self._end(e, "completed", now)
                changed = True
        return changed

    def _drop(self, now: float) -> bool:
        changed = False
        for e in self.entrants.values():
            room = self._room(e.room)
            if e.stage != "playing" or room is None or e.seat is None:
                continue
            if room.game.connected[e.seat]:
                e.away_since = math.nan
            elif not math.isfinite(e.away_since):
                e.away_since = now
            elif now - e.away_since >= self.spec.drop_after_s:
                room.release(e.seat)
                self._end(e, "dropped", now)
                changed = True
        return changed

    # ------------------------------------------------------------ views

    def view(self, e: Entrant, protocol_texts: Mapping[str, str]) -> dict[str, Any]:
        """What the participant's page shows now (JSON); their page is there now."""
        e.seen = self.clock()
        out: dict[str, Any] = {"stage": e.stage, "participant": e.pid}
        if e.stage == "consent":
            out.update(protocol_texts)
        elif e.stage in ("pre", "post"):
            questions = self.spec.pre if e.stage == "pre" else self.spec.post
            out["questions"] = [q.describe() for q in questions]
        elif e.stage == "lobby":
            here = sum(1 for x in self.entrants.values() if x.stage == "lobby" and x.key == e.key)
            out.update(
                waiting=here,
                group_size=self.humans,
                wait_left_s=round(
                    max(0.0, self.spec.timeout_s - (self.clock() - e.waiting_since)), 1
                ),
            )
        elif e.stage == "playing":
            room = self._room(e.room)
            assert room is not None and e.seat is not None
            out["play_url"] = room.play_path(e.seat) + f"&study={e.token}"
        else:
            assert e.outcome is not None
            o = self.spec.outcome(e.outcome)
            out.update(
                outcome=e.outcome,
                code=o.code,
                redirect=o.redirect_for(e.params),
                redirect_after_s=o.redirect_after_s,
                message=o.message,
            )
            if e.outcome in ("completed", "withdrew", "dropped"):
                out["debrief"] = self.spec.debrief
        return out

    def dashboard(self) -> dict[str, Any]:
        """The experimenter's overview: lobby, rooms, outcomes (JSON)."""
        now = self.clock()
        counts = {k: 0 for k in (*OUTCOMES, "in progress")}
        for e in self.entrants.values():
            counts[e.outcome or "in progress"] += 1
        return {
            "outcomes": counts,
            "error": self.error,
            "lobby": [
                {"participant": e.pid, "waited_s": round(now - e.waiting_since, 1), "key": e.key}
                for e in self.entrants.values()
                if e.stage == "lobby"
            ],
            "participants": [
                {
                    "participant": "" if e.deleted else e.pid,
                    "stage": e.stage,
                    "outcome": e.outcome,
                    "room": e.room,
                    "seat": e.seat,
                }
                for e in self.entrants.values()
            ],
            "rooms": [
                {
                    "room": r.id,
                    "free": r.online_free,
                    "stage": r.stage,
                    "position": r.pos,
                    "total": len(r.plan),
                    "phase": r.phase,
                    "seats": {
                        str(s): {
                            "participant": None if r.online_free else r.participant.get(s) or None,
                            "connected": bool(r.game.connected[s]),
                            "stand_in": s in r.released,
                        }
                        for s in r.game.humans
                    },
                }
                for r in self.rooms
            ],
        }


def _earlier_ids(folder: Path) -> set[str]:
    """The participant ids of the earlier sessions' ``participants*.csv`` in ``folder``."""
    import csv

    out: set[str] = set()
    for path in folder.glob("participants*.csv"):
        with path.open(newline="", encoding="utf-8") as f:
            out |= {row["participant"] for row in csv.DictReader(f) if row.get("participant")}
    return out


def _t(value: float) -> str:
    return f"{value:.3f}" if math.isfinite(value) else ""
