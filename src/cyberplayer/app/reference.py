"""The command reference, ``docs/cli.md``, generated from the command line's own parsers.

Every command and sub-sub-command of :func:`cyberplayer.app.main.build_parser` gets its
description, usage and a table of every option with its default and help, so the reference
cannot drift from the parsers. The hand-written parts (output files and their columns,
experiment files, exit statuses) live in ``docs/cli-notes/``: ``intro.md`` opens the
reference, ``COMMAND.md`` (``signature-fit.md`` for ``signature fit``) follows that
command's options, and ``outro.md`` closes it.

Regenerate with ``make docs``, or::

    python -m cyberplayer.app.reference --out docs/cli.md

``tests/test_cli_reference.py`` fails when the committed file differs from what this
module produces.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from cyberplayer.core.errors import CyberplayerError

#: Where the hand-written parts are, in a checkout of the repository (src/cyberplayer/app/).
NOTES_DIR = Path(__file__).resolve().parents[3] / "docs" / "cli-notes"

#: The width the usage lines are wrapped at (fixed: the file must not depend on the terminal).
WIDTH = 92

#: Notes that belong to no command: the reference's opening and closing parts.
FRAME_NOTES = ("intro", "outro")

REGENERATE = "make docs (python -m cyberplayer.app.reference --out docs/cli.md)"


def commands(parser: argparse.ArgumentParser) -> list[tuple[str, argparse.ArgumentParser]]:
    """Every (sub-)sub-command of ``parser`` as ``(name, parser)``, depth first in the order
    they were added; the top-level parser first, named ``""``."""
    out = [("", parser)]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out.extend((f"{name} {sub_name}".strip(), p) for sub_name, p in commands(sub))
    return out


def _sub_commands(parser: argparse.ArgumentParser) -> list[tuple[str, str]]:
    """``(name, one-line help)`` of the direct sub-commands of ``parser``."""
    return [
        (choice.dest, choice.help or "")
        for action in parser._actions
        if isinstance(action, argparse._SubParsersAction)
        for choice in action._choices_actions
    ]


def _cell(text: str) -> str:
    """``text`` as one line of Markdown (a table cell or a paragraph: no line break, no
    pipe, no emphasis, no HTML tag)."""
    text = " ".join(text.split())
    for char in ("\\", "|", "*", "<"):
        text = text.replace(char, "\\" + char)
    return text


def _default(action: argparse.Action) -> str:
    """The default of an option as the table shows it."""
    if action.required:
        return "required"
    default = action.default
    if action.nargs == 0:  # a switch: on or off
        if isinstance(default, bool):
            return "on" if default else "off"
        return ""
    if default is None or default is argparse.SUPPRESS:
        return ""
    if isinstance(default, list | tuple):
        return ", ".join(str(d) for d in default) or "none"
    return str(default)


def usage(parser: argparse.ArgumentParser) -> str:
    """The usage lines of ``parser``, wrapped at :data:`WIDTH`."""
    formatter = argparse.HelpFormatter(parser.prog, width=WIDTH)
    formatter.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups, "")
    return formatter.format_help().strip("\n")


def options_table(parser: argparse.ArgumentParser) -> list[str]:
    """The Markdown table of every option and argument of ``parser`` (none: no lines)."""
    formatter = argparse.HelpFormatter(parser.prog, width=WIDTH)
    rows = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction) or action.help == argparse.SUPPRESS:
            continue
        invocation = formatter._format_action_invocation(action)
        help_text = formatter._expand_help(action) if action.help else ""
        option = invocation.replace("|", "\\|")  # a pipe ends a table cell, even in code
        rows.append(f"| `{option}` | {_cell(_default(action))} | {_cell(help_text)} |")
    if not rows:
        return []
    return ["| option | default | meaning |", "| --- | --- | --- |", *rows]


def note_name(command: str) -> str:
    """The notes file of ``command``: ``signature fit`` -> ``signature-fit``."""
    return command.replace(" ", "-")


def _anchor(title: str) -> str:
    """GitHub's anchor of a heading ``title`` (lower case, spaces to dashes, no punctuation)."""
    kept = "".join(c for c in title.lower() if c.isalnum() or c in " -_")
    return kept.replace(" ", "-")


def read_notes(notes_dir: Path) -> dict[str, str]:
    """The hand-written parts: ``{name: text}`` of every ``*.md`` of ``notes_dir``."""
    if not notes_dir.is_dir():
        raise CyberplayerError(
            f"the notes folder {notes_dir} does not exist (the reference is generated in a "
            "checkout of the repository)"
        )
    return {
        p.stem: p.read_text(encoding="utf-8").strip("\n") for p in sorted(notes_dir.glob("*.md"))
    }


def render(
    parser: argparse.ArgumentParser | None = None, notes: dict[str, str] | None = None
) -> str:
    """The text of ``docs/cli.md``: the parser's commands (by default the ``cyberplayer``
    command's) with the notes (by default those of :data:`NOTES_DIR`)."""
    if parser is None:
        from cyberplayer.app.main import build_parser

        parser = build_parser()
    if notes is None:
        notes = read_notes(NOTES_DIR)
    found = commands(parser)
    names = {note_name(name) for name, _ in found if name}
    unknown = sorted(set(notes) - names - set(FRAME_NOTES))
    if unknown:
        raise CyberplayerError(
            f"notes for no command: {', '.join(n + '.md' for n in unknown)} "
            f"(a note is named after its command, e.g. signature-fit.md)"
        )
    prog = parser.prog
    lines = [
        f"<!-- Generated from the parsers of `{prog}` and docs/cli-notes/ by {REGENERATE}. "
        "Edit those, not this file. -->",
        "",
        "# Command reference",
        "",
    ]
    if "intro" in notes:
        lines += [notes["intro"], ""]
    lines += ["## Commands", "", "| command | what it does |", "| --- | --- |"]
    for name, _sub in found[1:]:
        title = f"{prog} {name}"
        what = parser.description if not name else _summary(found, name)
        lines.append(f"| [`{title}`](#{_anchor(title)}) | {_cell(what or '')} |")
    lines.append("")
    for name, sub in found:
        title = f"{prog} {name}".strip()
        level = "#" * (2 + max(0, name.count(" ")))
        lines += [f"{level} {title}", ""]
        if sub.description:
            lines += [_cell(sub.description), ""]
        lines += ["```", usage(sub), "```", ""]
        subs = _sub_commands(sub) if name else []  # the top level's: the table of commands
        if subs:
            lines += ["| sub-command | what it does |", "| --- | --- |"]
            lines += [f"| `{title} {n}` | {_cell(h)} |" for n, h in subs]
            lines.append("")
        table = options_table(sub)
        if table:
            lines += [*table, ""]
        if name and note_name(name) in notes:
            lines += [notes[note_name(name)], ""]
    if "outro" in notes:
        lines += [notes["outro"], ""]
    return "\n".join(lines).rstrip("\n") + "\n"


def _summary(found: list[tuple[str, argparse.ArgumentParser]], name: str) -> str:
    """The one-line help of command ``name`` as its parent parser lists it."""
    parent, _, last = name.rpartition(" ")
    helps = dict(_sub_commands(dict(found)[parent]))
    return helps.get(last, "")


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m cyberplayer.app.reference [--out FILE]``: print (or write atomically) the
    command reference; bad input is one ``error:`` line and exit status 2."""
    from cyberplayer.app.parsing import EXIT_USAGE, Parser
    from cyberplayer.io.files import atomic_write_text

    parser = Parser(
        prog="python -m cyberplayer.app.reference",
        description="Generate the command reference (docs/cli.md) from the parsers.",
    )
    parser.add_argument("--out", type=Path, default=None, help="write it here (default: stdout)")
    parser.add_argument(
        "--notes",
        type=Path,
        default=NOTES_DIR,
        help="the folder of the hand-written parts (default: docs/cli-notes of the checkout)",
    )
    args = parser.parse_args(argv)
    try:
        text = render(notes=read_notes(args.notes))
        if args.out is None:
            sys.stdout.write(text)
        else:
            if not args.out.parent.is_dir():
                raise CyberplayerError(f"the folder of --out {args.out} does not exist")
            atomic_write_text(args.out, text)
    except CyberplayerError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    return 0


if __name__ == "__main__":
    sys.exit(main())
