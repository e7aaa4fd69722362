"""The command line's parser class and the parse step every command goes through:
``--config FILE.toml`` applied first (flags override it), then the options recorded as the
running command's provenance."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import NoReturn

from cyberplayer.core.errors import CyberplayerError, one_line

EXIT_USAGE = 2


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"error: {self.prog}: {one_line(message)}\n")


def add_config_option(parser: argparse.ArgumentParser) -> None:
    """``--config FILE.toml`` in the help of every (sub-)sub-command that runs something."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                if any(isinstance(a, argparse._SubParsersAction) for a in sub._actions):
                    add_config_option(sub)
                else:
                    sub.add_argument(
                        "--config",
                        metavar="FILE.toml",
                        default=None,
                        help="options from a TOML file: the same keys as the flags, e.g. "
                        "seed = 3 (flags given here override it)",
                    )


def command_parser(
    parser: argparse.ArgumentParser, tokens: Sequence[str]
) -> tuple[str, argparse.ArgumentParser] | None:
    """The (sub-)sub-command named by ``tokens`` and its parser, e.g. ``signature fit``."""
    names: list[str] = []
    current = parser
    for token in tokens:
        if token.startswith("-"):
            continue
        subs = [a for a in current._actions if isinstance(a, argparse._SubParsersAction)]
        if not subs or token not in subs[0].choices:
            break
        names.append(token)
        current = subs[0].choices[token]
    return (" ".join(names), current) if names else None


def parse(parser: argparse.ArgumentParser, argv: Sequence[str]) -> argparse.Namespace:
    """Parse ``argv``, ``--config FILE.toml`` first (flags override it); record the options."""
    from cyberplayer.io.config_file import (
        apply_config,
        load_config,
        resolved_options,
        split_config_argument,
    )
    from cyberplayer.io.files import record_invocation

    rest, config_path = split_config_argument(argv)
    found = command_parser(parser, rest)
    if config_path is not None:
        if found is None:
            raise CyberplayerError(
                "--config goes after a command, e.g. cyberplayer train --config train.toml"
            )
        apply_config(found[1], load_config(config_path), config_path, found[0])
    args = parser.parse_args(rest)
    if found is not None:
        record_invocation(found[0], resolved_options(found[1], args), config_path, list(argv))
    return args
