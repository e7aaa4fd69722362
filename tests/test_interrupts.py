"""SIGTERM and Ctrl-C at any moment: exit 130, one line, no worker left, nothing partial.

The handlers themselves (:mod:`cyberplayer.core.interrupts`) are tested in this process;
the commands as real subprocesses in their own process group, whose members are read from
``/proc`` (psutil is not a dependency).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from cyberplayer.core import interrupts

needs_proc = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")


def test_one_interruption_however_many_signals() -> None:
    before = signal.getsignal(signal.SIGTERM)
    with interrupts.handled():
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1)  # the handler runs at the next bytecode
        # the clean-up of the first one is not interrupted by a second or a Ctrl-C
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)
    assert signal.getsignal(signal.SIGTERM) is before  # an in-process caller's handler back


class _SignalsWhenCollected:
    def __del__(self) -> None:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.05)  # the handler runs here, inside __del__, where it cannot propagate


def test_an_interruption_swallowed_by_a_finaliser_is_delivered_again(capfd) -> None:
    # As in a Numba compile, whose LLVM calls back into Python: Python would print
    # "Exception ignored ..." with a traceback and the run would carry on to exit 0.
    with interrupts.handled():
        started = time.monotonic()
        with pytest.raises(KeyboardInterrupt):
            _SignalsWhenCollected()  # collected at once
            time.sleep(2)
        assert time.monotonic() - started < 1
    err = capfd.readouterr().err
    assert "Traceback" not in err and "Exception ignored" not in err, err


def _compute(seconds: float) -> None:
    """The run carrying on: the main thread computing for ``seconds``."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        sum(range(1000))


@pytest.fixture
def quick_watch(monkeypatch):  # type: ignore[no-untyped-def]
    monkeypatch.setattr(interrupts, "UNSEEN_S", 0.3)
    monkeypatch.setattr(interrupts, "UNSEEN_MAX_S", 0.8)


def _signalled_and_swallowed() -> None:
    try:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(1)
    except BaseException:  # a library's bare except, swallowing it
        pass


@pytest.mark.parametrize("then", ["computes", "waits"])
def test_an_interruption_a_library_swallows_is_delivered_again(quick_watch, then) -> None:  # type: ignore[no-untyped-def]
    # A bare `except:`, or C code clearing an error of the Python code it called: nothing
    # is printed and the run would carry on to exit 0.
    with interrupts.handled():
        with pytest.raises(KeyboardInterrupt):
            _signalled_and_swallowed()
            started = time.monotonic()
            if then == "computes":
                _compute(10)
            else:
                time.sleep(10)
        elapsed = time.monotonic() - started
    # computing: after UNSEEN_S (0.3); waiting, the main thread's clock still: UNSEEN_MAX_S
    assert (0.25 < elapsed < 2) if then == "computes" else (0.75 < elapsed < 3), elapsed


def test_a_long_clean_up_is_not_interrupted_again(quick_watch) -> None:  # type: ignore[no-untyped-def]
    second = []
    with interrupts.handled():
        with pytest.raises(KeyboardInterrupt):
            try:
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(1)
            finally:  # the clean-up, four times UNSEEN_S
                try:
                    _compute(1.2)
                except KeyboardInterrupt:
                    second.append(True)
    assert not second


def test_an_interruption_taken_is_not_delivered_again(quick_watch) -> None:  # type: ignore[no-untyped-def]
    with interrupts.handled():
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1)
        except KeyboardInterrupt:
            interrupts.acknowledge()  # as the command's entry point does
        _compute(1.2)  # e.g. the interpreter's exit: nothing raised here


def _command() -> list[str]:
    return [sys.executable, "-m", "cyberplayer"]  # the code of this checkout


def _group(pgid: int) -> list[int]:
    """Live (not zombie) processes of process group ``pgid``."""
    alive = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        fields = stat.rpartition(")")[2].split()  # after "pid (comm)": state ppid pgrp ...
        if int(fields[2]) == pgid and fields[0] != "Z":
            alive.append(int(entry))
    return alive


def _start(argv: list[str]) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*_command(), *argv],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # a process group of its own, as a terminal's job
    )


def _stderr_lines(err: str) -> list[str]:
    """The lines of ``err`` but the first run's compile notice (core.jit, once per process)."""
    return [line for line in err.splitlines() if not line.startswith("compiling kernels")]


def _wait_for(condition, timeout: float = 90) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "the command did not start its work in time"
        time.sleep(0.05)


@needs_proc
@pytest.mark.parametrize(
    ("argv", "workers", "how"),
    [
        (["assess", "--blocks", "4", "--workers", "2", "--no-progress"], 2, "SIGTERM"),
        (["assess", "--blocks", "4", "--workers", "2", "--no-progress"], 2, "Ctrl-C twice"),
        (["validate"], 0, "SIGTERM"),
    ],
    ids=["assess-sigterm", "assess-ctrl-c-twice", "validate-sigterm"],
)
def test_interrupted_command_stops_its_workers_and_leaves_nothing(
    tmp_path, argv, workers, how
) -> None:
    out = tmp_path / "out"
    proc = _start([*argv, "--trials", "4", "--duration", "30", "--out", str(out)])
    try:
        # work started: the output folder is being built, the workers run blocks
        _wait_for(lambda: any(tmp_path.glob(".out.*.partial")) and len(_group(proc.pid)) > workers)
        time.sleep(1.0)
        if how == "SIGTERM":
            proc.send_signal(signal.SIGTERM)
        else:  # a terminal's Ctrl-C reaches the whole group, the workers too
            os.killpg(proc.pid, signal.SIGINT)
            time.sleep(0.1)
            os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert _stderr_lines(err) == ["interrupted"], err
    time.sleep(2.0)
    assert _group(proc.pid) == []  # no worker outlives the driver
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no .partial folder, no out


@needs_proc
def test_assess_workers_die_with_a_killed_driver(tmp_path) -> None:
    # SIGKILL cannot be handled: the workers go with the driver (Linux: PR_SET_PDEATHSIG)
    if not sys.platform.startswith("linux"):
        pytest.skip("PR_SET_PDEATHSIG is Linux's")
    argv = ["assess", "--blocks", "4", "--workers", "2", "--trials", "4", "--duration", "30"]
    proc = _start([*argv, "--no-progress", "--out", str(tmp_path / "out")])
    try:
        _wait_for(lambda: len(_group(proc.pid)) > 2)
        proc.kill()
        proc.wait()
        time.sleep(2.0)
        assert _group(proc.pid) == []
    finally:
        for pid in _group(proc.pid):
            os.kill(pid, signal.SIGKILL)


@pytest.mark.parametrize("delay_s", [0.3, 0.6, 1.2])
def test_sigterm_while_the_command_starts_is_an_interruption(tmp_path, delay_s) -> None:
    # Before the parser and the libraries are imported: 130 and one line, not a silent 143.
    proc = _start(["simulate", "--trials", "2", "--duration", "5", "--out", str(tmp_path / "o")])
    time.sleep(delay_s)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert _stderr_lines(err) == ["interrupted"], err
    assert list(tmp_path.iterdir()) == []


def test_training_stopped_before_its_first_checkpoint_leaves_no_folder(tmp_path) -> None:
    out = tmp_path / "run"
    argv = ["train", "--set", "checkpoint_every=100000", "--set", "anticipation=fixed"]
    proc = _start([*argv, "--no-progress", "--out", str(out)])
    try:
        _wait_for(out.is_dir)  # training started in its folder
        time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 130, err
    assert _stderr_lines(err) == ["interrupted; no checkpoint yet (nothing kept)"], err
    assert list(tmp_path.iterdir()) == []  # neither a half-written folder nor a .partial


def test_a_new_run_starts_in_a_folder_a_kill_left_with_a_checkpoints_partial(cli, tmp_path) -> None:  # type: ignore[no-untyped-def]
    # kill -9 while the first checkpoint was written: the folder holds its 0-byte temporary
    out = tmp_path / "run"
    out.mkdir()
    (out / ".checkpoint.npz.k3j2.partial").write_bytes(b"")
    argv = ["max_trials=1", "min_trials=0", "trial_s=2", "anticipation=fixed"]
    r = cli("train", "--no-progress", *[w for a in argv for w in ("--set", a)], "--out", out)
    assert r.returncode == 0, r.stderr
    assert not list(out.glob(".*.partial")) and (out / "checkpoint.npz").is_file()
    # anything else in the folder is an earlier run's: refused as before
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / ".checkpoint.npz.k3j2.partial").write_bytes(b"")
    (tmp_path / "other" / "notes.txt").write_text("mine")
    r = cli("train", "--no-progress", "--out", tmp_path / "other")
    assert r.returncode == 2 and "already exists" in r.stderr, r.stderr
    assert (tmp_path / "other" / ".checkpoint.npz.k3j2.partial").is_file()


_DRIVER = """
import subprocess, sys, time
from cyberplayer.core.reaper import reaped
with reaped(sys.argv[1]):
    child = subprocess.Popen(["sleep", "60"])
    time.sleep(0.8)  # the watcher records the child
    print(child.pid, flush=True)
    if sys.argv[2] == "die":
        time.sleep(60)  # killed here
print(child.pid, flush=True)
"""


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0] != "Z"
    except OSError:
        return False


@needs_proc
@pytest.mark.parametrize("how", ["killed", "finished"])
def test_what_a_killed_driver_started_is_reaped(tmp_path, how) -> None:
    # a private Ray's agents outlive a driver killed by SIGKILL (core.reaper): the same
    # with a child that would sleep a minute
    folder = tmp_path / "ray-temp"
    folder.mkdir()
    proc = subprocess.Popen(
        [sys.executable, "-c", _DRIVER, str(folder), "die" if how == "killed" else "live"],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    child = int(proc.stdout.readline())
    try:
        if how == "killed":
            proc.kill()
        proc.wait(timeout=10)
        deadline = time.monotonic() + 5
        while _alive(child) and how == "killed" and time.monotonic() < deadline:
            time.sleep(0.1)
        time.sleep(0.5)
        if how == "killed":
            assert not _alive(child) and not folder.exists()
        else:  # the block ended: nothing is killed, nothing removed
            assert _alive(child) and folder.is_dir()
    finally:
        if _alive(child):
            os.kill(child, signal.SIGKILL)
