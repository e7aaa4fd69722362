"""Errors that the command line reports as one line with exit status 2."""


class CyberplayerError(ValueError):
    """Bad user input: a file, an option or a value that cannot be used.

    The CLI prints ``error: <message>`` and exits with status 2; library callers get a
    ``ValueError`` subclass naming the bad value.
    """


class SolverError(RuntimeError):
    """The optimal-control boundary-value problem could not be solved to tolerance."""
