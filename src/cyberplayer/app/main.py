"""The ``cyberplayer`` command: every sub-command's parser, and the one place where errors
become exit statuses (2: bad input, one ``error:`` line; 1: a fault of the machine during
the run; 130: interrupted, SIGTERM included)."""

from __future__ import annotations

import sys

# Nothing else at import (not even typing): the signal handlers come first (main), then
# everything else.
from cyberplayer.core import interrupts

TYPE_CHECKING = False
if TYPE_CHECKING:
    import argparse
    from collections.abc import Sequence

#: ``build_parser(command=ALL)``: the parser of every command (the command reference's).
ALL = "*"


def build_parser(command: str | None = ALL) -> argparse.ArgumentParser:
    """The ``cyberplayer`` parser: by default with every sub-command's parser.

    With ``command`` a command's name, only that command's parser is built (its modules
    imported); every other command is listed by its one-line help alone
    (:data:`cyberplayer.app.commands.COMMANDS`). With None, no command's parser is built:
    enough for ``--help``, ``--version`` and the error of an unknown command.
    """
    import importlib

    from cyberplayer.app.commands import COMMANDS
    from cyberplayer.app.parsing import Parser, add_config_option
    from cyberplayer.core.version import __version__

    parser = Parser(
        prog="cyberplayer",
        description="Multi-agent mirror game with virtual trainers and cyber players "
        "(Lombardi, Liuzza, di Bernardo 2021).",
    )
    parser.add_argument("--version", action="version", version=f"cyberplayer {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for name, entry in COMMANDS.items():
        if command == ALL or command == name:
            module, _, function = entry.adder.partition(":")
            getattr(importlib.import_module(module), function)(sub)
        else:
            sub.add_parser(name, help=entry.help)
    add_config_option(parser)
    return parser


def chosen_command(argv: Sequence[str]) -> str | None:
    """The command ``argv`` names (its first word that is not an option, ``--config FILE``
    aside), if it is one (:data:`~cyberplayer.app.commands.COMMANDS`); None otherwise."""
    from cyberplayer.app.commands import COMMANDS
    from cyberplayer.io.config_file import split_config_argument

    rest = split_config_argument(argv)[0]
    word = next((token for token in rest if not token.startswith("-")), None)
    return word if word in COMMANDS else None


def _parse(argv: Sequence[str]) -> argparse.Namespace:
    """Parse ``argv`` with the parser of the command it names alone (``--config``
    applied, the options recorded)."""
    from cyberplayer.app.parsing import parse

    return parse(build_parser(chosen_command(argv)), argv)


#: Options naming one input file or folder.
_INPUT_OPTIONS = (
    *("model", "matlab_qnet", "matlab_signatures", "adjacency", "spec", "protocol", "target"),
)
#: Options naming a file or folder the command writes (export's samples beside --out).
_OUTPUT_OPTIONS = ("out", "record", "signature_samples")
#: ``--set`` fields naming input files (``group_signatures``: ``KEY=FILE;...``).
_INPUT_FIELDS = ("target_signature", "target_vt", "group_signatures")


def command_inputs(args: argparse.Namespace, config_file: str | None = None) -> list[str]:
    """Every existing file or folder the parsed command reads: its file options, its
    positional inputs, ``--signature`` files (``[KEY=]FILE[@SEL]``), ``--vt`` and
    ``--vt-seat`` files, the files its
    ``--set`` values name, its ``--config`` file. A text that could be read two ways
    (``a=b.npz``) gives both readings; only paths that exist are kept."""
    import os

    texts: list[str] = [config_file or ""]
    texts += [str(getattr(args, name, None) or "") for name in _INPUT_OPTIONS]
    fitted = getattr(args, "vt", None)  # --vt of the group options (serve's: a count)
    for spec in [
        *(getattr(args, "inputs", None) or []),
        *(getattr(args, "signature", []) or []),
        *(fitted if isinstance(fitted, list) else []),
        *(getattr(args, "vt_seat", None) or []),
    ]:
        for part in (spec, spec.partition("=")[2]):
            texts += [part, part.rpartition("@")[0]]
    for item in getattr(args, "set", []) or []:
        key, _, value = item.partition("=")
        if key.strip() in _INPUT_FIELDS:
            for entry in value.strip().strip("'\"").split(";"):
                texts += [entry.strip(), entry.partition("=")[2].strip()]
    return list(dict.fromkeys(t for t in texts if t and os.path.lexists(t)))


def _protect(args: argparse.Namespace, argv: Sequence[str]) -> None:
    """Record the command's inputs (no output helper replaces them) and refuse an
    ``--out`` that is, holds or lies inside one before anything runs."""
    from cyberplayer.io.config_file import split_config_argument
    from cyberplayer.io.files import check_output, protect_inputs

    inputs = command_inputs(args, split_config_argument(argv)[1])
    protect_inputs(inputs)
    for name in _OUTPUT_OPTIONS:
        if getattr(args, name, None) is not None and not getattr(args, "resume", False):
            check_output(getattr(args, name), folder=None, option="--" + name.replace("_", "-"))


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``cyberplayer`` command; returns the exit status.

    First thing, SIGTERM and Ctrl-C become one interruption (:mod:`cyberplayer.core.interrupts`):
    one during the imports that follow is reported like one during the run (130, one line),
    not by the default silent 143. Called as the command (``argv`` None) the handlers stay
    to the process's end; an in-process caller's (``argv`` given) are put back on return.
    """
    try:
        try:
            if argv is None:
                interrupts.install()
            with interrupts.handled():
                return _main(list(sys.argv[1:] if argv is None else argv))
        except KeyboardInterrupt:  # from the first instant the handlers are in place
            interrupts.acknowledge()
            print("interrupted", file=sys.stderr)
            if argv is None:
                # The clean-up is done and the status known: end here. The interpreter's
                # own finalisation, after an interruption in an import or a compile, could
                # still end the process by SIGINT (status -2).
                interrupts.ignore_from_now()
                sys.stdout.flush()
                sys.stderr.flush()
                import os

                os._exit(130)
            return 130
    finally:
        if argv is None:  # the status is known: the interpreter's exit is not interrupted
            interrupts.ignore_from_now()


def _main(argv: list[str]) -> int:
    """:func:`main` after the signal handlers: errors become exit statuses."""
    from cyberplayer.app.parsing import EXIT_USAGE
    from cyberplayer.core.errors import CyberplayerError, SolverError, one_line
    from cyberplayer.core.jit import compile_notice
    from cyberplayer.io.files import protect_inputs, record_invocation

    try:
        args = _parse(argv)
        _protect(args, argv)
        with compile_notice():  # one line before a first run's Numba compile
            return int(args.func(args))
    except CyberplayerError as exc:
        print(f"error: {one_line(str(exc))}", file=sys.stderr)
        return EXIT_USAGE
    except SolverError as exc:  # parameters or a signature beyond what the solver handles
        print(f"error: {one_line(str(exc))}; the run did not complete", file=sys.stderr)
        return 1
    except BrokenPipeError:  # output piped into e.g. `head`: not an error of the run
        sys.stderr.close()
        return 0
    except OSError as exc:  # a fault of the machine during the run (disk full, I/O error)
        where = f" ({exc.filename})" if exc.filename else ""
        what = one_line(f"{exc.strerror or exc}{where}")
        print(
            f"error: {what}; the run did not complete (its partial "
            "output was removed; a training run keeps its last checkpoint)",
            file=sys.stderr,
        )
        return 1
    finally:
        record_invocation(None)
        protect_inputs(None)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
