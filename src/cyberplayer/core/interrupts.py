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
  moment later, outside that callback (:func:`_unraisable`). Other code can swallow it
  without a word: a library's bare ``except:``, or C code that clears any error of the
  Python code it calls (a dictionary lookup clears one raised in a key's ``__hash__``).
  So each interruption is watched (:func:`_watch`) until the code that ends the command
  takes it (:func:`acknowledge`): while it is not being handled and the main thread keeps
  working, it is taken as swallowed and delivered again.

:func:`worker_signals` is the other side: what a worker process of the command does with
the signals (the driver stops it).
"""

from __future__ import annotations

import _thread
import sys
import time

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
#: An interruption that is not being handled for this long (wall clock) while the main
#: thread used :data:`UNSEEN_CPU_S` of processor time is taken as swallowed; after
#: :data:`UNSEEN_MAX_S` (the main thread waiting meanwhile) too.
UNSEEN_S = 1.0
UNSEEN_CPU_S = 0.05
UNSEEN_MAX_S = 5.0
_POLL_S = 0.005

_SIGNALS = (signal.SIGTERM, signal.SIGINT)


class _State:
    fired = False  # an interruption was raised; later signals are ignored
    taken = False  # the code that ends the command has it (acknowledge)
    generation = 0  # the interruptions raised so far (a watcher watches one)
    previous_hook: Any = None  # sys.unraisablehook before ours


def _interrupt(signum: int, frame: object) -> None:
    if _State.fired:
        return
    _State.fired, _State.taken = True, False
    _State.generation += 1
    try:
        _thread.start_new_thread(_watch, (_State.generation, _thread.get_ident()))
    except RuntimeError:  # no new thread now (the interpreter is ending): unwatched
        pass
    raise KeyboardInterrupt


def acknowledge() -> None:
    """The interruption reached the code that ends the command (it prints the line and
    sets the status): it is no longer watched."""
    _State.taken = True


def _handling(main_thread: int) -> bool:
    """Whether the main thread is handling a :class:`KeyboardInterrupt` now (inside an
    ``except`` or ``finally`` block or a context manager's exit: a clean-up)."""
    current: Any = sys._current_exceptions().get(main_thread)
    if isinstance(current, tuple):  # Python 3.11: (type, value, traceback)
        current = current[1]
    return isinstance(current, KeyboardInterrupt)


def _watch(generation: int, main_thread: int) -> None:
    """Watch interruption number ``generation`` until it is taken (:func:`acknowledge`),
    replaced, or the handlers are no longer ours; while it is handled (a clean-up runs),
    the clock starts again. Unhandled for :data:`UNSEEN_S` while the main thread computes
    (or :data:`UNSEEN_MAX_S` in all), it was swallowed: deliver it again."""
    cpu_clock = getattr(time, "pthread_getcpuclockid", None)  # not on macOS
    clock = cpu_clock(main_thread) if cpu_clock is not None else None

    def current() -> bool:
        return _State.generation == generation and _State.fired and not _State.taken

    def cpu_time(wall: float) -> float:  # without the thread's clock: as if it computes
        return time.clock_gettime(clock) if clock is not None else wall

    since = time.monotonic()
    cpu_since = cpu_time(since)
    while current() and installed():
        time.sleep(_POLL_S)
        now = time.monotonic()
        cpu = cpu_time(now)
        if _handling(main_thread):
            since, cpu_since = now, cpu
        elif (now - since >= UNSEEN_S and cpu - cpu_since >= UNSEEN_CPU_S) or (
            now - since >= UNSEEN_MAX_S
        ):
            if current() and installed():
                _State.fired = False
                signal.pthread_kill(main_thread, signal.SIGTERM)
            return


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
    _State.taken = True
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
