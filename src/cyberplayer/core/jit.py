"""One line on stderr before the first kernel Numba compiles in a process.

The game's kernels (``@numba.njit(cache=True)``) compile on their first call and are cached
on disk; a first run of a command compiles for tens of seconds, a later run loads them from
the cache at once. Within :func:`compile_notice` (the command line runs every command in
it), :data:`NOTICE` is printed once, before the first compile that the cache does not
spare, and nothing when every kernel comes from the cache. It imports nothing: when Numba
is not imported yet, the notice is set up the moment it is.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator
from typing import Any, TextIO

#: The line printed before the first cold compile.
NOTICE = (
    "compiling kernels (first run only: later runs load them from Numba's cache; this "
    "takes up to a minute)"
)


@contextlib.contextmanager
def compile_notice(stream: TextIO | None = None) -> Iterator[None]:
    """Within the block, print :data:`NOTICE` on ``stream`` (default: stderr at the time)
    once, before the first compile of a Numba kernel that is not loaded from Numba's
    cache; after it, nothing is listening any more."""
    listeners: list[Any] = []

    def listen() -> None:
        from numba.core import event

        class Notice(event.Listener):
            said = False

            def on_start(self, ev: Any) -> None:
                if not self.said:
                    self.said = True
                    print(NOTICE, file=stream or sys.stderr, flush=True)

            def on_end(self, ev: Any) -> None:
                pass

        listeners.append(Notice())
        event.register("numba:compile", listeners[-1])

    finder = None
    if "numba" in sys.modules:
        listen()
    else:
        finder = _AfterImport("numba", listen)
        sys.meta_path.insert(0, finder)
    try:
        yield
    finally:
        if finder in sys.meta_path:
            sys.meta_path.remove(finder)
        if listeners:
            from numba.core import event

            event.unregister("numba:compile", listeners[0])


class _AfterImport:
    """A finder that runs ``then()`` right after module ``name`` is imported (once), and
    finds nothing itself: the module is found and loaded as without it."""

    def __init__(self, name: str, then: Callable[[], None]) -> None:
        self.name, self.then = name, then

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> Any:
        if fullname != self.name:
            return None
        import importlib.util

        if self in sys.meta_path:
            sys.meta_path.remove(self)
        spec = importlib.util.find_spec(fullname)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        exec_module = spec.loader.exec_module

        def exec_then(module: Any) -> None:
            exec_module(module)
            self.then()

        spec.loader.exec_module = exec_then  # type: ignore[method-assign]
        return spec
