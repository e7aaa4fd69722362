"""The web side of an online study (:mod:`.online`): the study link, the participant's
pages, the experimenter's login, dashboard and data download.

Routes
------
``GET  /join?<url params>``       the study link: a new entrant (or the same person's
                                  entry again), redirected to their own page; a missing or
                                  bad parameter gets one page saying which
``GET  /p/<token>``               the participant's page (``static/online.html``): consent,
                                  forms, lobby, then the room's participant page, the code
``GET  /api/p/<token>``           what that page shows now (JSON)
``POST /api/p/<token>/<action>``  consent, decline, pre, post (``{"answers": {...}}``),
                                  withdraw
``GET  /dashboard``               the experimenter's page (login form without a session)
``POST /api/login``               ``{"password": ...}``: a session cookie (``HttpOnly``,
                                  ``SameSite=Strict``) when it matches
``GET  /api/dashboard``           lobby, rooms, outcomes (session or ``?token=`` of the study)
``GET  /download.zip``            every file of the recording: the rooms' trajectories,
                                  summaries and meta data, ``_study/participants.csv``,
                                  ``_study/forms.csv``, every ``columns.json``

The password is never kept: only its scrypt hash (:class:`Access`).
"""

from __future__ import annotations

import asyncio
import hashlib
import hmac
import html
import io
import json
import os
import secrets
import zipfile
from pathlib import Path
from typing import Any

from starlette.requests import Request
from starlette.responses import (
    HTMLResponse,
    JSONResponse,
    PlainTextResponse,
    RedirectResponse,
    Response,
)
from starlette.routing import Route

from cyberplayer.app.live.online import Lobby
from cyberplayer.app.live.web import HEADERS, page, refused
from cyberplayer.core.errors import CyberplayerError

#: The experimenter's session cookie.
COOKIE = "cyberplayer_session"
#: scrypt's cost parameters (RFC 7914: n = 2**14, r = 8, p = 1, about 16 MiB, ~50 ms).
_SCRYPT = {"n": 2**14, "r": 8, "p": 1}
#: Seconds a wrong password waits before its answer (slows guessing).
WRONG_PASSWORD_DELAY_S = 0.5
#: Largest request body a participant's action may send (bytes).
MAX_BODY = 64 * 1024


class Access:
    """Who is the experimenter: the study token, or a session opened with the password.

    ``password`` is hashed at once (scrypt, a random salt) and not kept.
    """

    def __init__(self, token: str, password: str | None = None) -> None:
        self.token = token
        self.salt = os.urandom(16)
        self._hash = None if password is None else self._scrypt(password)
        self.sessions: set[str] = set()

    def _scrypt(self, password: str) -> bytes:
        return hashlib.scrypt(password.encode("utf-8"), salt=self.salt, **_SCRYPT)

    @property
    def has_password(self) -> bool:
        return self._hash is not None

    def login(self, password: str) -> str | None:
        """A new session id when ``password`` is the study's, else None."""
        if self._hash is None or not hmac.compare_digest(self._scrypt(password), self._hash):
            return None
        session = secrets.token_urlsafe(24)
        self.sessions.add(session)
        return session

    def allowed(self, request: Request) -> bool:
        token = request.query_params.get("token")
        if token is not None and secrets.compare_digest(token.encode(), self.token.encode()):
            return True
        session = request.cookies.get(COOKIE)
        return session is not None and any(
            secrets.compare_digest(session.encode(), s.encode()) for s in self.sessions
        )


def read_password_file(path: Path) -> str:
    """The experimenter's password: the first line of ``path`` (8 characters or more)."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CyberplayerError(f"--password-file {str(path)!r}: cannot read it ({exc})") from None
    password = text.splitlines()[0].strip() if text.strip() else ""
    if len(password) < 8:
        raise CyberplayerError(
            f"--password-file {str(path)!r}: the password on its first line must have 8 "
            "or more characters"
        )
    return password


async def _json_body(request: Request) -> dict[str, Any]:
    """The request's JSON object (empty body: ``{}``); :class:`CyberplayerError` for a body
    over :data:`MAX_BODY`, not JSON, too deeply nested, or not an object."""
    raw = b""
    async for chunk in request.stream():
        raw += chunk
        if len(raw) > MAX_BODY:
            raise CyberplayerError("request too large")
    try:
        body = json.loads(raw) if raw.strip() else {}
    except (ValueError, RecursionError):
        raise CyberplayerError("expected a JSON object") from None
    if not isinstance(body, dict):
        raise CyberplayerError("expected a JSON object")
    return body


def _message_page(title: str, text: str, status: int) -> HTMLResponse:
    body = (
        '<!doctype html><html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{html.escape(title)}</title></head>"
        '<body style="font-family:system-ui,sans-serif;max-width:40em;margin:2em auto">'
        f'<h1>{html.escape(title)}</h1><p id="message">{html.escape(text)}</p></body></html>'
    )
    return HTMLResponse(body, status_code=status, headers=HEADERS)


def _lobby(request: Request) -> Lobby:
    lobby: Lobby = request.app.state.lobby
    return lobby


async def _join(request: Request) -> Response:
    if (bad := refused(request)) is not None:
        return bad
    lobby = _lobby(request)
    try:
        entrant = lobby.arrive(request.query_params)
    except CyberplayerError as exc:
        return _message_page("This link does not work", str(exc), 400)
    return RedirectResponse(f"/p/{entrant.token}", status_code=303, headers=HEADERS)


async def _participant_page(request: Request) -> Response:
    if (bad := refused(request)) is not None:
        return bad
    if _lobby(request).get(request.path_params["token"]) is None:
        return _message_page("Unknown link", "Please open the study from your study link.", 404)
    return HTMLResponse(page("online.html"), headers=HEADERS)


def _texts(request: Request) -> dict[str, str]:
    room = next(iter(request.app.state.rooms.values()))
    return {"instructions": room.protocol.instructions, "consent": room.protocol.consent}


async def _participant_state(request: Request) -> Response:
    if (bad := refused(request)) is not None:
        return bad
    lobby = _lobby(request)
    entrant = lobby.get(request.path_params["token"])
    if entrant is None:
        return JSONResponse({"error": "unknown participant"}, status_code=404)
    lobby.update()
    return JSONResponse(lobby.view(entrant, _texts(request)), headers=HEADERS)


async def _participant_action(request: Request) -> Response:
    if (bad := refused(request)) is not None:
        return bad
    lobby = _lobby(request)
    entrant = lobby.get(request.path_params["token"])
    if entrant is None:
        return JSONResponse({"error": "unknown participant"}, status_code=404)
    try:
        body = await _json_body(request)
        lobby.act(entrant, request.path_params["action"], body)
    except CyberplayerError as exc:
        return JSONResponse({"error": str(exc)}, status_code=400)
    return JSONResponse(lobby.view(entrant, _texts(request)), headers=HEADERS)


async def _dashboard_page(request: Request) -> Response:
    if (bad := refused(request)) is not None:
        return bad
    return HTMLResponse(page("dashboard.html"), headers=HEADERS)


async def _login(request: Request) -> Response:
    if (bad := refused(request)) is not None:
        return bad
    access: Access = request.app.state.access
    try:
        password = (await _json_body(request)).get("password")
    except CyberplayerError:
        password = None
    if not access.has_password:
        return JSONResponse({"error": "no password was set (use the token link)"}, status_code=403)
    session = None
    if isinstance(password, str) and len(password) <= 1024:
        session = await asyncio.to_thread(access.login, password)
    if session is None:
        await asyncio.sleep(WRONG_PASSWORD_DELAY_S)
        return JSONResponse({"error": "wrong password"}, status_code=403)
    response = JSONResponse({"ok": True})
    origins = next(iter(request.app.state.rooms.values())).config.allow_origins
    response.set_cookie(  # Secure over HTTPS, also when a proxy in front speaks it
        COOKIE,
        session,
        httponly=True,
        samesite="strict",
        secure=request.url.scheme == "https" or any(o.startswith("https:") for o in origins),
    )
    return response


def _experimenter_refused(request: Request) -> Response | None:
    if (bad := refused(request)) is not None:
        return bad
    access: Access = request.app.state.access
    return None if access.allowed(request) else PlainTextResponse("forbidden", status_code=403)


async def _dashboard(request: Request) -> Response:
    if (bad := _experimenter_refused(request)) is not None:
        return bad
    lobby = _lobby(request)
    lobby.update()
    return JSONResponse(lobby.dashboard(), headers=HEADERS)


def study_zip(folder: Path) -> bytes:
    """Every file under the recording ``folder`` as a ZIP (paths relative to it); files
    being written at that instant are taken as they are, temporary ones left out."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for path in sorted(folder.rglob("*")):
            if path.is_file() and not any(p.startswith(".") for p in path.parts):
                z.write(path, path.relative_to(folder).as_posix())
    return buf.getvalue()


async def _download(request: Request) -> Response:
    if (bad := _experimenter_refused(request)) is not None:
        return bad
    lobby = _lobby(request)
    if lobby.folder is None:
        return PlainTextResponse("not recording (--no-record): nothing to download", 404)
    lobby.save()
    data = await asyncio.to_thread(study_zip, lobby.folder.parent)
    return Response(
        data,
        media_type="application/zip",
        headers={**HEADERS, "Content-Disposition": 'attachment; filename="study.zip"'},
    )


def routes() -> list[Route]:
    """The routes of an online study (added by :func:`.server.create_app`)."""
    return [
        Route("/join", _join),
        Route("/p/{token}", _participant_page),
        Route("/api/p/{token}", _participant_state),
        Route("/api/p/{token}/{action}", _participant_action, methods=["POST"]),
        Route("/dashboard", _dashboard_page),
        Route("/api/login", _login, methods=["POST"]),
        Route("/api/dashboard", _dashboard),
        Route("/download.zip", _download),
    ]


def study_lobby(rooms: list[Any], record: Path | None) -> Lobby:
    """The lobby of an online study's rooms (all of one protocol), recording in
    ``record/_study`` (None: not recorded)."""
    from cyberplayer.app.live.online import STUDY_DIR
    from cyberplayer.app.live.protocol import describe

    proto = rooms[0].protocol
    assert proto.study is not None
    return Lobby(
        proto.study,
        rooms,
        folder=None if record is None else record / STUDY_DIR,
        meta={"protocol": describe(proto), "seed": proto.seed},
        consent=bool(proto.consent or proto.instructions),
    )
