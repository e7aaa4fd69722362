"""SIGTERM and Ctrl-C as one interruption of a command: status 130, one line, no traceback.

The command line's rule (``cyberplayer.app.main``): SIGTERM (``timeout``, ``kill``) and
SIGINT both raise :class:`KeyboardInterrupt` in the main thread, so that every temporary
folder and file is removed on the way out, worker processes included. Three things make
that hold "at any moment":

- **Installed first.** :func:`handled` is the first thing the command does, before the
  parser and the libraries are imported (a SIGTERM then is an interruption like any other).
  Only the interpreter's own start-up, before any of the package's code runs (a few
  hundredths of a second), keeps the default action (exit -15/143, nothing written).
- **Once.** A second signal while the first one's clean-up runs (a double Ctrl-C, a
  ``timeout`` that signals twice) is ignored: a clean-up interrupted half-way would leave
  the very files it removes, and print a traceback. Once the command's status is known,
  signals are ignored to the process's end (:func:`ignore_from_now`).
- **Not lost.** An exception raised inside a finaliser or a C callback (Numba's compiler
  calls LLVM, which calls back into Python) cannot propagate: Python prints "Exception
  ignored" with a traceback and carries on. The interruption is then delivered again a
  moment later, outside that callback (:func:`_unraisable`).

:func:`worker_signals` is the other side: what a worker process of the command does with
the signals (the driver stops it).
"""

from __future__ import annotations

import sys

# Neither typing, contextlib nor signal's enum wrappers (the C module they wrap): this
# module is imported before the handlers are installed, by every command, and its import
# time is a window without them (signal's enum import alone took half of it).
TYPE_CHECKING = False
if TYPE_CHECKING:
    import signal
    from types import TracebackType
    from typing import Any
else:
    import _signal as signal

#: Seconds after a swallowed interruption before it is delivered again.
REDELIVER_AFTER_S = 0.05

_SIGNALS = (signal.SIGTERM, signal.SIGINT)


class _State:
    fired = False  # an interruption was raised; later signals are ignored
    previous_hook: Any = None  # sys.unraisablehook before ours


def _interrupt(signum: int, frame: object) -> None:
    if _State.fired:
        return
    _State.fired = True
    raise KeyboardInterrupt


def _unraisable(hook_args: Any) -> None:
    """``sys.unraisablehook``: our interruption, swallowed where exceptions cannot
    propagate, is raised again from the main thread's next step; anything else is shown
    as Python would."""
    if isinstance(hook_args.exc_value, KeyboardInterrupt) and _State.fired:
        import threading

        _State.fired = False
        timer = threading.Timer(REDELIVER_AFTER_S, _redeliver, (threading.main_thread().ident,))
        timer.daemon = True
        timer.start()
        return
    (_State.previous_hook or sys.__unraisablehook__)(hook_args)


def _redeliver(main_thread: int) -> None:
    """A real SIGTERM to the main thread (it also wakes it from a sleep or a wait), if the
    handlers are still ours (an in-process caller's block may have ended meanwhile)."""
    if installed() and not _State.fired:
        signal.pthread_kill(main_thread, signal.SIGTERM)


def install() -> bool:
    """Make SIGTERM and SIGINT raise one :class:`KeyboardInterrupt` (and no more) in this
    process from now on. False off the main thread, where signals cannot be handled
    (nothing changed then)."""
    try:
        for sig in _SIGNALS:
            signal.signal(sig, _interrupt)
    except ValueError:  # not the main thread (an in-process caller's thread)
        return False
    _State.fired = False
    if sys.unraisablehook is not _unraisable:
        _State.previous_hook = sys.unraisablehook
        sys.unraisablehook = _unraisable
    return True


def ignore_from_now() -> None:
    """Ignore SIGTERM and SIGINT for the rest of the process: the command's last step,
    once its status is known. Python's finalisation resets the handlers it installed to
    the default action (a Ctrl-C then would kill the process by SIGINT, status -2, after
    "interrupted" was printed); an ignored signal stays ignored."""
    try:
        for sig in _SIGNALS:
            signal.signal(sig, signal.SIG_IGN)
    except ValueError:  # not the main thread
        pass


def installed() -> bool:
    """Whether :func:`install`'s handlers are the ones in place."""
    return all(signal.getsignal(sig) is _interrupt for sig in _SIGNALS)


class handled:  # a class as a lower-case name: used as ``with interrupts.handled():``
    """:func:`install` for the block; the handlers before it are put back afterwards,
    unless they were already these (the command's entry point keeps them to the end)."""

    def __enter__(self) -> None:
        self._saved: dict[Any, Any] | None = None
        if installed():
            _State.fired = False
            return
        saved = {sig: signal.getsignal(sig) for sig in _SIGNALS}
        hook = sys.unraisablehook
        if install():
            self._saved, self._hook = saved, hook

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._saved is not None:
            for sig, handler in self._saved.items():
                signal.signal(sig, handler)
            sys.unraisablehook = self._hook


def worker_signals(driver: int | None = None) -> None:
    """Signals in a worker process of a command (the initializer of its process pool);
    ``driver``: the process id of the process that started it.

    Ctrl-C reaches the terminal's whole process group: it is the driver's to handle (it
    stops its workers), so a worker ignores SIGINT; SIGTERM, which the driver sends to
    stop it, ends it at once. On Linux the worker also receives SIGKILL when the driver
    dies, even by SIGKILL (``PR_SET_PDEATHSIG``), so that no worker outlives it.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _State.fired = False
    if _State.previous_hook is not None:
        sys.unraisablehook = _State.previous_hook
    if sys.platform.startswith("linux"):
        import ctypes
        import os

        try:
            libc = ctypes.CDLL(None, use_errno=True)
            pr_set_pdeathsig = 1
            libc.prctl(pr_set_pdeathsig, signal.SIGKILL)
        except (OSError, AttributeError):  # no prctl here: the driver's clean-up alone
            return
        if driver is not None and os.getppid() != driver:  # it died before that call
            os._exit(1)
