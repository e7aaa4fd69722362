"""Errors that the command line reports as one line with exit status 2."""


class CyberplayerError(ValueError):
    """Bad user input: a file, an option or a value that cannot be used.

    The CLI prints ``error: <message>`` and exits with status 2; library callers get a
    ``ValueError`` subclass naming the bad value.
    """


class SolverError(RuntimeError):
    """The optimal-control boundary-value problem could not be solved to tolerance."""


def is_decimal(text: str) -> bool:
    """True for a non-empty run of the ASCII digits 0-9: what ``int`` reads as a count or
    an index. ``str.isdigit`` also accepts ``'²'`` and other Unicode digits, which ``int``
    refuses with a traceback.

    >>> is_decimal("42"), is_decimal("4²"), is_decimal("")
    (True, False, False)
    """
    return text.isascii() and text.isdigit()


def one_line(text: str) -> str:
    """``text`` with every non-printable character escaped (a line break in a file name
    becomes ``\\n``, an undecodable byte ``\\udcff``): an error message stays one line.

    >>> one_line("bad\\nname")
    'bad\\\\nname'
    """
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
