"""The ``cyberplayer serve`` sub-command (wired into :mod:`cyberplayer.app.cli` by the lead)."""

from __future__ import annotations

import argparse
import ipaddress
import math
from pathlib import Path
from typing import Any

from cyberplayer.app.argtypes import non_negative_int
from cyberplayer.app.commands import command_help
from cyberplayer.core.errors import CyberplayerError

#: Recording folder when ``--record`` is not given (relative to the current folder).
DEFAULT_RECORD = Path("cyberplayer-recordings")


def _count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def _shard(text: str) -> tuple[int, int]:
    k, slash, n = text.partition("/")
    if not (slash and k.isdigit() and n.isdigit() and int(k) < int(n) <= 10_000):
        raise argparse.ArgumentTypeError(f"expected K/N with 0 <= K < N, got {text!r}")
    return int(k), int(n)


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(f"must be a number >= 0, got {text}")
    return value


def add_serve_parser(
    subparsers: Any, parser_class: type[argparse.ArgumentParser] | None = None
) -> None:
    """Add ``serve`` to ``subparsers`` (an ``add_subparsers`` result); ``func`` returns int."""
    del parser_class  # the sub-parser class is set by add_subparsers(parser_class=...)
    p = subparsers.add_parser(
        "serve",
        help=command_help("serve"),
        description="Start a web server for one room of the multi-agent mirror game: human "
        "seats played in browsers, cyber players and virtual trainers on the server. Prints "
        "one join URL per human seat (with its secret token) and the experimenter URL.",
    )
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=_count, default=8000, help="port (default 8000; 0 = any)")
    p.add_argument("--humans", type=_count, default=2, help="human seats (default 2)")
    p.add_argument("--cp", type=_count, default=1, help="cyber players (default 1)")
    p.add_argument("--vt", type=_count, default=1, help="virtual trainers (default 1)")
    p.add_argument(
        "--vt-seat",
        action="append",
        default=[],
        metavar="VTk|vt.json|SIG",
        help="what a VT seat plays, one per seat in order (then --vt is their number): a "
        "paper VT (VT5), a fitted VT (the vt.json of fit-vt, or its folder: its parameters "
        "and signature) or a signature file (VT4's parameters); repeatable (default: VT5, "
        "VT6, VT7 in turn)",
    )
    from cyberplayer.game.names import TOPOLOGIES

    live_topologies = [t for t in TOPOLOGIES if t != "custom"]
    p.add_argument(
        "--topology",
        default="complete",
        choices=live_topologies,
        help="interaction graph (default complete)",
    )
    p.add_argument("--duration", type=_seconds, default=60.0, help="trial length, s (default 60)")
    p.add_argument("--countdown", type=_seconds, default=3.0, help="countdown, s (default 3)")
    p.add_argument("--seed", type=non_negative_int, default=0, help="root random seed (default 0)")
    p.add_argument(
        "--model",
        type=Path,
        default=None,
        help="CP policy (default: the shipped closed-loop CP, "
        "made for play where its neighbours follow it)",
    )
    p.add_argument("--room", default=None, help="room name in the URLs (default: random)")
    p.add_argument(
        "--record",
        type=Path,
        default=None,
        metavar="DIR",
        help=f"recording folder: new, empty, or of an earlier recording, continued "
        f"in new files (default {DEFAULT_RECORD})",
    )
    p.add_argument(
        "--no-record",
        action="store_true",
        help="record nothing (a trial run; the server says so at start)",
    )
    p.add_argument(
        "--labels",
        action="store_true",
        help="show participants who the others are (their names); default: "
        "blinded, every other dot looks alike",
    )
    p.add_argument(
        "--participant",
        action="append",
        default=[],
        metavar="ID",
        help="participant id of the next human seat, in seat order; repeatable "
        "(default: generated ids); carried by the join links and recorded",
    )
    from cyberplayer.io.files import TABLE_FORMATS

    p.add_argument(
        "--format",
        default="csv",
        choices=TABLE_FORMATS,
        help="file format of the recorded trajectories: csv (default), or parquet "
        "(trajectories.parquet rewritten after every trial; trajectories.csv, the "
        "crash-safe journal, removed when the server stops)",
    )
    p.add_argument(
        "--allow-origin",
        action="append",
        default=[],
        metavar="URL",
        help="also let pages of this origin (http://host:port) open the WebSockets; "
        "repeatable (default: only the server's own pages)",
    )
    p.add_argument(
        "--manual-start",
        action="store_true",
        help="the experimenter starts the first trial (default: it starts when "
        "every human seat is connected)",
    )
    p.add_argument(
        "--protocol",
        type=Path,
        default=None,
        metavar="FILE.toml",
        help="run an experiment protocol: its rooms (one group each, all on this "
        "server), seats, blocks of trials and texts; replaces --humans, --cp, --vt, "
        "--topology, --duration, --model, --room, --labels, --participant",
    )
    p.add_argument(
        "--password-file",
        type=Path,
        default=None,
        metavar="FILE",
        help="an online study (a protocol with [study]): the experimenter's password, on "
        "the file's first line (8 or more characters; kept only as its scrypt hash), for "
        "the login of the study dashboard; without it, the dashboard opens by its token link",
    )
    p.add_argument(
        "--tls-cert",
        type=Path,
        default=None,
        metavar="FILE.pem",
        help="serve HTTPS (and WSS) with this certificate chain (PEM), without a reverse "
        "proxy; needs --tls-key",
    )
    p.add_argument(
        "--tls-key",
        type=Path,
        default=None,
        metavar="FILE.pem",
        help="the private key (PEM) of --tls-cert",
    )
    p.add_argument(
        "--workers",
        type=_count,
        default=1,
        metavar="N",
        help="with --protocol: run its rooms in N worker processes (room i in worker i mod "
        "N) behind the one port, so the server uses N cores; a worker that dies is "
        "restarted on the same rooms, which continue from their recordings (default 1: "
        "one process)",
    )
    p.add_argument(
        "--shard",
        type=_shard,
        default=None,
        metavar="K/N",
        help="with --protocol: serve only its rooms i with i mod N = K (0 <= K < N), so that "
        "N servers, on this machine or others, share a study behind a router (python -m "
        "cyberplayer.app.live.proxy; docs/lab/online.md); default: every room",
    )
    p.set_defaults(func=_cmd_serve)


def config_from_args(args: argparse.Namespace) -> Any:
    from cyberplayer.app.live.game import LiveConfig
    from cyberplayer.app.live.guard import check_origin_url
    from cyberplayer.app.live.record import check_record_dir

    try:
        ipaddress.ip_address(args.host)
    except ValueError:
        if args.host != "localhost":
            raise CyberplayerError(f"--host must be an IP address, got {args.host!r}") from None
    if args.room is not None and not (args.room.replace("-", "").replace("_", "").isalnum()):
        raise CyberplayerError(f"--room must be letters, digits, '-' or '_', got {args.room!r}")
    if args.model is not None and not args.model.is_file():
        raise CyberplayerError(f"model file {str(args.model)!r} not found")
    record = None if args.no_record else (args.record or DEFAULT_RECORD)
    if args.no_record and args.record is not None:
        raise CyberplayerError("--record and --no-record do not go together")
    if record is not None:
        check_record_dir(record)
    elif args.format != "csv":
        raise CyberplayerError(f"--format {args.format} needs a recording (not --no-record)")
    if (args.tls_cert is None) != (args.tls_key is None):
        raise CyberplayerError("--tls-cert and --tls-key go together")
    tls = _check_tls(args.tls_cert, args.tls_key)
    if len(args.participant) > args.humans:
        raise CyberplayerError(
            f"{len(args.participant)} --participant ids for {args.humans} human seats"
        )
    config = LiveConfig(
        humans=args.humans,
        cp=args.cp,
        vt=len(args.vt_seat) or args.vt,
        vt_seats=tuple(args.vt_seat),
        topology=args.topology,
        duration_s=args.duration,
        countdown_s=args.countdown,
        seed=args.seed,
        model=args.model,
        record=record,
        record_format=args.format,
        host=args.host,
        port=args.port,
        room=args.room,
        auto_start=not args.manual_start,
        allow_origins=tuple(check_origin_url(o) for o in args.allow_origin),
        labels=args.labels,
        participants=tuple(args.participant),
        tls=tls,
    )
    config.validate()
    if args.duration <= 0:
        raise CyberplayerError("--duration must be positive")
    return config


def _check_tls(cert: Path | None, key: Path | None) -> bool:
    """Whether to serve HTTPS: the certificate and key load (one line naming the fault)."""
    if cert is None or key is None:
        return False
    import ssl

    for path, what in ((cert, "--tls-cert"), (key, "--tls-key")):
        if not path.is_file():
            raise CyberplayerError(f"{what} {str(path)!r}: file not found")
    try:
        ssl.create_default_context(ssl.Purpose.CLIENT_AUTH).load_cert_chain(cert, key)
    except (ssl.SSLError, OSError) as exc:
        raise CyberplayerError(
            f"--tls-cert/--tls-key: cannot load the certificate and key: {exc}"
        ) from None
    return True


def _cmd_serve(args: argparse.Namespace) -> int:
    import socket

    from cyberplayer.app.live.guard import LiveServer
    from cyberplayer.app.live.server import create_app, uvicorn_config

    config = config_from_args(args)
    protocol = None
    if args.protocol is not None:
        from cyberplayer.app.live.protocol import load_protocol

        protocol = load_protocol(args.protocol)
    password = None
    if args.password_file is not None:
        from cyberplayer.app.live.portal import read_password_file

        if protocol is None or protocol.study is None:
            raise CyberplayerError("--password-file needs --protocol with a [study] section")
        password = read_password_file(args.password_file)
    indices = None  # every room of the protocol
    if args.shard is not None:
        if protocol is None:
            raise CyberplayerError("--shard needs --protocol (its rooms are shared out)")
        if protocol.study is not None:
            raise CyberplayerError(
                "--shard with an online study ([study]) is not supported yet: its lobby "
                "must see every arrival"
            )
        k, n = args.shard
        indices = [i for i in range(len(protocol.rooms)) if i % n == k]
        if not indices:
            raise CyberplayerError(
                f"--shard {k}/{n}: the protocol has {len(protocol.rooms)} room(s), none for it"
            )
    if args.workers != 1:
        _check_workers(args, protocol, indices)
    sock = socket.socket(socket.AF_INET6 if ":" in config.host else socket.AF_INET)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((config.host, config.port))
    except OSError as exc:
        raise CyberplayerError(f"cannot listen on {config.host}:{config.port}: {exc}") from None
    from dataclasses import replace

    config = replace(config, port=sock.getsockname()[1])
    if args.workers > 1:
        return _serve_workers(args, config, protocol, sock, indices)
    if protocol is not None:
        from cyberplayer.app.live.study import study_rooms

        app = create_app(
            study_rooms(
                protocol,
                config.record,
                indices=indices,
                host=config.host,
                port=config.port,
                allow_origins=config.allow_origins,
                record_format=config.record_format,
                tls=config.tls,
            ),
            password=password,
        )
        config = app.state.room.config
    else:
        app = create_app(config)
    _print_rooms(app.state.rooms.values(), {})
    print(f"study overview: {app.state.room.base_url()}/study?token={app.state.study_token}")
    if app.state.lobby is not None:
        spec = app.state.lobby.spec
        query = "&".join(f"{p}={{{p}}}" for p in spec.url_params)
        base = app.state.room.base_url()
        link = f"{base}/join" + (f"?{query}" if query else "")
        print(f"STUDY LINK (give this one to participants): {link}")
        print("  (the lobby fills the rooms from it; the seat links above are not for people)")
        login = "password login" if password is not None else f"?token={app.state.study_token}"
        print(f"study dashboard: {base}/dashboard ({login}); data: {base}/download.zip")
    room = app.state.room
    if config.cp:
        from cyberplayer.policy.pretrained import pretrained_policy_path

        model = config.model if config.model is not None else pretrained_policy_path("closed_loop")
        print(f"cyber player: {model}")
    if room.recorder is not None:
        where = room.recorder.dir if protocol is None else f"{room.recorder.dir.parent}/<room>"
        print(
            f"recording to {where} (session {room.recorder.session}: {room.recorder.csv_path.name})"
        )
    else:
        print("NOT recording (--no-record)")
    print(f"participants: {'labelled' if config.labels else 'blinded'}")
    from cyberplayer.app.live.guard import ACCEPT_BATCH

    # Listen before the links are out: a link opened before the server's loop runs waits
    # in the backlog (uvicorn accepts it at start) instead of being refused.
    sock.listen(ACCEPT_BATCH)
    print("press Ctrl-C to stop", flush=True)
    tls = {}
    if config.tls:
        tls = {"ssl_certfile": str(args.tls_cert), "ssl_keyfile": str(args.tls_key)}
    server = LiveServer(uvicorn_config(app, config.host, config.port, **tls))
    server.run(sockets=[sock])
    if server.interrupted:  # the rooms are stopped, their recordings closed: 130, one line
        raise KeyboardInterrupt
    return 0


def _print_rooms(rooms: Any, resumed: dict[str, int]) -> None:
    """Every room's links, and where a resumed protocol continues (``resumed``: by room,
    else the room's own ``resumed``)."""
    for room in rooms:
        print(f"room {room.id}:")
        for seat, url in room.join_urls().items():
            print(f"  seat {seat} ({room.names[seat]}, participant {room.pids[seat]}): {url}")
        print(f"  experimenter: {room.experimenter_url()}")
        done = resumed.get(room.id, getattr(room, "resumed", 0))
        if done:
            print(
                f"  continuing the protocol at trial {done + 1} (earlier sessions completed {done})"
            )


def _check_workers(args: argparse.Namespace, protocol: Any, indices: list[int] | None) -> None:
    """``--workers N`` (N != 1) goes with a protocol of N rooms or more, no [study], no TLS."""
    if args.workers < 1:
        raise CyberplayerError("--workers must be 1 or more")
    if protocol is None:
        raise CyberplayerError("--workers needs --protocol (its rooms are spread over them)")
    if protocol.study is not None:
        raise CyberplayerError(
            "--workers with an online study ([study]) is not supported yet: its lobby runs "
            "in one process (use --workers 1)"
        )
    if args.tls_cert is not None:
        raise CyberplayerError(
            "--workers and --tls-cert do not go together yet: put an HTTPS reverse proxy in "
            "front (docs/cli.md, Online studies)"
        )
    rooms = len(protocol.rooms) if indices is None else len(indices)
    if args.workers > rooms:
        raise CyberplayerError(
            f"--workers {args.workers} for {rooms} room(s): at most one worker per room"
        )


def _serve_workers(
    args: argparse.Namespace, config: Any, protocol: Any, sock: Any, indices: list[int] | None
) -> int:
    from cyberplayer.app.live.study import study_rooms
    from cyberplayer.app.live.workers import serve_workers

    rooms = study_rooms(  # the parent's rooms: links and names only, never started
        protocol,
        None,
        indices=indices,
        host=config.host,
        port=config.port,
        allow_origins=config.allow_origins,
        record_format=config.record_format,
    )

    def announce(resumed: dict[str, int]) -> None:
        _print_rooms(rooms, resumed)
        if protocol.cp:
            print(f"cyber player: {rooms[0].config.model or 'the shipped closed-loop CP'}")
        if config.record is not None:
            print(f"recording to {config.record}/<room> (each room by its worker)")
        else:
            print("NOT recording (--no-record)")
        print(f"participants: {'labelled' if rooms[0].config.labels else 'blinded'}")
        print(f"{args.workers} worker processes")

    which = list(range(len(protocol.rooms))) if indices is None else indices
    if serve_workers(args.protocol, rooms, which, config, args.workers, sock, announce):
        raise KeyboardInterrupt
    return 0
