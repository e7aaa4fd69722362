"""Clean-up after a process killed without its own (``kill -9``, the OOM killer).

A process that cannot handle its death (SIGKILL) cannot stop what it started. A private
Ray is such a case: its raylet and GCS die with the driver (Ray's fate sharing), but the
agents the raylet started (``ray::DashboardAgent``, ``ray::RuntimeEnvAgent``) outlive it
by one or two minutes, and its temporary folder stays. :func:`reaped` starts a small
watcher process for a block: while the block runs, the watcher records the process's
descendants (from ``/proc``, with their start times, so that a reused pid is never
taken for one of them); when the process's end of a pipe closes without a last "done"
(it died), the watcher kills those still alive and removes the block's folder. Linux
only (``/proc``); elsewhere the block runs without a watcher.

``python -m cyberplayer.core.reaper PID FOLDER`` is the watcher itself (stdin: the pipe).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
from collections.abc import Iterator

#: Seconds between two records of the descendants.
POLL_S = 0.5
_DONE = b"done"


def _stat(pid: int) -> tuple[str, int, str] | None:
    """(state, parent pid, start time) of ``pid``, None when it is gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            text = f.read().decode(errors="replace")
    except OSError:
        return None
    fields = text.rpartition(")")[2].split()  # after "pid (name)": state ppid ... starttime
    return fields[0], int(fields[1]), fields[19]


def descendants(root: int) -> dict[int, str]:
    """The processes below ``root`` now: pid -> start time."""
    children: dict[int, list[int]] = {}
    starts: dict[int, str] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit() and (st := _stat(int(entry))) is not None:
            children.setdefault(st[1], []).append(int(entry))
            starts[int(entry)] = st[2]
    out: dict[int, str] = {}
    todo = [root]
    while todo:
        for child in children.get(todo.pop(), []):
            if child not in out:
                out[child] = starts[child]
                todo.append(child)
    return out


def watch(driver: int, folder: str | None, fd: int = 0) -> bool:
    """Record ``driver``'s descendants until ``fd`` closes; if it closed without
    :data:`_DONE`, kill the recorded ones still alive and remove ``folder``. Returns
    whether it reaped."""
    import select
    import shutil

    seen: dict[int, str] = {}
    received = b""
    while True:
        seen.update(descendants(driver))
        seen.pop(os.getpid(), None)
        ready, _, _ = select.select([fd], [], [], POLL_S)
        if ready:
            chunk = os.read(fd, 64)
            if not chunk:
                break
            received += chunk
    if received.endswith(_DONE):
        return False
    for pid, start in seen.items():
        st = _stat(pid)
        if st is not None and st[2] == start and st[0] != "Z":
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
    if folder:
        shutil.rmtree(folder, ignore_errors=True)
    return True


@contextlib.contextmanager
def reaped(folder: str | None = None) -> Iterator[None]:
    """Run the block with a watcher (module docstring) that, if this process dies
    without finishing the block, kills the processes it started and removes ``folder``."""
    if not os.path.isdir("/proc/self"):
        yield
        return
    import subprocess

    read, write = os.pipe()
    try:
        watcher = subprocess.Popen(
            [sys.executable, "-m", "cyberplayer.core.reaper", str(os.getpid()), folder or ""],
            stdin=read,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,  # a terminal's Ctrl-C is the driver's, not the watcher's
        )
    except OSError:  # no watcher: the block runs as it would without one
        os.close(read)
        os.close(write)
        yield
        return
    os.close(read)
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.write(write, _DONE)
        os.close(write)
        try:
            watcher.wait(timeout=5)
        except subprocess.TimeoutExpired:
            watcher.kill()
            watcher.wait()


if __name__ == "__main__":
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    watch(int(sys.argv[1]), sys.argv[2] or None)
