"""Experiment files: ``--config FILE.toml`` for every sub-command.

A configuration file holds the same keys as the command's flags, without the leading
dashes (``max-trials`` or ``max_trials``), with TOML values of the flag's kind::

    # train.toml: cyberplayer train --config train.toml
    preset = "closed_loop"
    seed = 3
    out = "runs/cl3"
    no-progress = true

    [set]                      # --set KEY=VALUE, one per key
    imitation_trials = 300

Flags given on the command line override the file. A repeatable flag (``--signature``,
``--allow-origin``) takes a list of strings; ``set`` takes a table or a list of
``"KEY=VALUE"`` strings; a switch (``--force``) takes ``true`` or ``false``. Paths are
relative to the current folder, as on the command line.

The options a command ran with (file and flags resolved) are recorded in its
``meta.json`` (``provenance.invocation.options``) as TOML-loadable values:
:func:`to_toml` of them is a configuration file that repeats the run.
"""

from __future__ import annotations

import argparse
import math
import sys
import tomllib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from cyberplayer.core.errors import CyberplayerError

#: Destinations that are not options of a run.
_SKIP = frozenset({"help", "config", "func", "command", "version"})


def _type(action: argparse.Action) -> Callable[[str], Any] | None:
    """The flag's conversion function (None: the text itself)."""
    return action.type if callable(action.type) else None


def _kind(action: argparse.Action) -> str:
    """The TOML kind a flag takes: ``bool``, ``int``, ``number``, ``string`` or ``list``."""
    if isinstance(action, argparse._StoreTrueAction | argparse._StoreFalseAction):
        return "bool"
    if isinstance(action, argparse._AppendAction) or action.nargs in ("+", "*"):
        return "list"
    convert = _type(action)
    if convert is None:
        return "string"
    try:
        probe = convert("1")
    except (argparse.ArgumentTypeError, ValueError, TypeError):
        return "string"
    if isinstance(probe, bool):
        return "bool"
    if isinstance(probe, int):
        return "int"
    if isinstance(probe, float):
        return "number"
    return "string"


def _options(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    """The parser's configurable actions by destination."""
    return {a.dest: a for a in parser._actions if a.dest not in _SKIP and a.dest != "==SUPPRESS=="}


def _deprecated_spelling(parser: argparse.ArgumentParser, key: str) -> argparse.Action | None:
    """The action of an old flag name kept for one version (an action with a ``new``
    spelling, e.g. ``--preset`` for ``--group`` in simulate), with one ``warning:`` line on
    stderr naming the new key; None when ``key`` is no such flag."""
    flag = "--" + key.replace("_", "-")
    for action in parser._actions:
        new = getattr(action, "new", None)
        if new is not None and flag in action.option_strings:
            print(
                f"warning: {key} is deprecated here; use {new.lstrip('-')} (the old key goes "
                "in the next version)",
                file=sys.stderr,
            )
            return action
    return None


def set_value_text(value: Any, what: str) -> str:
    """A TOML value of a ``set`` table as ``--set`` text: a boolean as ``true``/``false``,
    a number or string as written, a flat list joined by commas. A list of lists or a
    table has no ``--set`` spelling and is refused (not flattened), ``what`` naming it.

    >>> set_value_text([1, 2.5, True], "x")
    '1,2.5,true'
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float | str):
        return str(value)
    if isinstance(value, list | tuple) and not any(
        isinstance(v, list | tuple | Mapping) for v in value
    ):
        return ",".join(set_value_text(v, what) for v in value)
    raise CyberplayerError(f"{what}: {value!r} is not a number, text or flat list")


def _convert(action: argparse.Action, key: str, value: Any, where: str) -> Any:
    """A TOML value for ``action`` -> what argparse would have stored, or an error."""
    kind = _kind(action)
    what = f"{where}: {key} = {value!r}"
    if kind == "bool":
        if not isinstance(value, bool):
            raise CyberplayerError(f"{what}: expected true or false")
        return value if isinstance(action, argparse._StoreTrueAction) else not value
    if kind == "list":
        if action.dest == "set" and isinstance(value, Mapping):
            items = [f"{k}={set_value_text(v, f'{where}: set.{k}')}" for k, v in value.items()]
        elif isinstance(value, str):
            items = [value]
        elif isinstance(value, list) and all(isinstance(v, str) for v in value):
            items = list(value)
        else:
            expected = "a list of strings"
            if action.dest == "set":
                expected = "a table or " + expected
            raise CyberplayerError(f"{what}: expected {expected}")
        conv = _type(action) or str
        try:
            return [conv(v) for v in items]
        except (argparse.ArgumentTypeError, ValueError, TypeError) as exc:
            raise CyberplayerError(f"{what}: {exc}") from None
    if kind == "int" and (isinstance(value, bool) or not isinstance(value, int)):
        raise CyberplayerError(f"{what}: expected a whole number")
    if kind == "number" and (isinstance(value, bool) or not isinstance(value, int | float)):
        raise CyberplayerError(f"{what}: expected a number")
    if kind == "string" and not isinstance(value, str):
        raise CyberplayerError(f"{what}: expected a string")
    convert = _type(action)
    try:
        out = convert(str(value)) if convert is not None else value
    except (argparse.ArgumentTypeError, ValueError, TypeError) as exc:
        raise CyberplayerError(f"{what}: {exc}") from None
    if action.choices is not None and out not in action.choices:
        choices = ", ".join(str(c) for c in action.choices)
        raise CyberplayerError(f"{what}: choose one of {choices}")
    return out


#: Largest TOML file read (a config or spec is a few KiB; an endless file is refused).
MAX_TOML_BYTES = 16 << 20


def read_toml(path: str | Path, what: str = "config file") -> tuple[dict[str, Any], str]:
    """The table of a TOML file and its text, or a one-line error naming it as ``what``."""
    from cyberplayer.io.files import check_input_file

    p = check_input_file(path, what, max_bytes=MAX_TOML_BYTES)
    try:
        text = p.read_bytes().decode("utf-8")
        return tomllib.loads(text), text
    except FileNotFoundError:
        raise CyberplayerError(f"{what} {str(p)!r} not found") from None
    except IsADirectoryError:
        raise CyberplayerError(f"{what} {str(p)!r} is a folder") from None
    except UnicodeDecodeError:
        raise CyberplayerError(f"{what} {str(p)!r} is not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise CyberplayerError(f"{what} {str(p)!r} is not valid TOML: {exc}") from None


def load_config(path: str | Path) -> dict[str, Any]:
    """The table of a TOML configuration file, or a one-line error."""
    return read_toml(path)[0]


def apply_config(
    parser: argparse.ArgumentParser, table: Mapping[str, Any], where: str, command: str
) -> None:
    """Make the values of ``table`` the defaults of ``parser``'s flags (flags override).

    Raises
    ------
    CyberplayerError
        For a key that is not a flag of ``command`` or a value of the wrong kind.
    """
    actions = _options(parser)
    defaults: dict[str, Any] = {}
    for raw_key, value in table.items():
        dest = raw_key.replace("-", "_")
        action = actions.get(dest) or _deprecated_spelling(parser, raw_key)
        if action is not None:
            dest = action.dest
        if action is None:
            known = ", ".join(sorted(k.replace("_", "-") for k in actions))
            raise CyberplayerError(
                f"{where}: {raw_key!r} is not an option of cyberplayer {command} (options: {known})"
            )
        defaults[dest] = _convert(action, raw_key, value, where)
        action.required = False  # given by the file
    parser.set_defaults(**defaults)


def _toml_value(value: Any) -> Any:
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, tuple | list):
        return [_toml_value(v) for v in value]
    return value


def resolved_options(parser: argparse.ArgumentParser, args: argparse.Namespace) -> dict[str, Any]:
    """The options a command runs with, as TOML-loadable values (``None`` left out).

    Switches appear as ``true``/``false`` under their flag's name; ``--no-X`` switches
    keep their own name. The result, written by :func:`to_toml`, is a configuration file
    for :func:`apply_config` that repeats the run.
    """
    out: dict[str, Any] = {}
    for dest, action in _options(parser).items():
        value = getattr(args, dest, None)
        if value is None or (isinstance(value, float) and not math.isfinite(value)):
            continue
        if isinstance(action, argparse._StoreFalseAction):
            value = not value
        name = action.option_strings[-1].lstrip("-") if action.option_strings else dest
        out[name] = _toml_value(value)
    return out


def _toml_scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        escaped = "".join(
            {"\\": "\\\\", '"': '\\"', "\n": "\\n", "\t": "\\t", "\r": "\\r"}.get(c, c)
            if c >= " " or c in "\n\t\r"
            else f"\\u{ord(c):04x}"
            for c in value
        )
        return f'"{escaped}"'
    if isinstance(value, Sequence):
        return "[" + ", ".join(_toml_scalar(v) for v in value) + "]"
    raise CyberplayerError(f"cannot write {value!r} as TOML")


#: Options that say where a run writes or whether it may replace or continue an earlier
#: one: :func:`to_toml` leaves them out, so that a file made from a run's recorded options
#: repeats the run in a new place (given with ``--out``) and never appends to or replaces
#: the first run's folders.
RUN_PLACES = ("out", "tensorboard", "force", "resume")


def to_toml(options: Mapping[str, Any], *, keep_places: bool = False) -> str:
    """A flat TOML document of ``options`` (strings, numbers, booleans, lists of them),
    without the :data:`RUN_PLACES` unless ``keep_places``."""
    lines = []
    for key, value in options.items():
        if not keep_places and key.replace("_", "-") in RUN_PLACES:
            continue
        bare = key.replace("-", "").replace("_", "").isalnum()
        lines.append(f"{key if bare else _toml_scalar(key)} = {_toml_scalar(value)}")
    return "\n".join(lines) + "\n"


def split_config_argument(argv: Sequence[str]) -> tuple[list[str], str | None]:
    """``argv`` without ``--config FILE`` / ``--config=FILE``, and FILE (or None)."""
    rest: list[str] = []
    path: str | None = None
    it = iter(argv)
    for item in it:
        if item == "--":
            rest.append(item)
            rest.extend(it)
            break
        if item == "--config":
            nxt = next(it, None)
            if nxt is None:
                raise CyberplayerError("--config needs a FILE.toml")
            path = nxt
        elif item.startswith("--config="):
            path = item.partition("=")[2]
        else:
            rest.append(item)
    return rest, path
