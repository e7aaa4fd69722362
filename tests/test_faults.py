"""Faults of the machine: a full disk, a read-only disk and SIGTERM, for the writing commands.

Full and read-only disks are small tmpfs mounts the test makes and removes (root only;
skipped elsewhere). SIGTERM is sent to the real installed command, as ``timeout`` does.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest


@contextlib.contextmanager
def _tmpfs(where: Path, options: str) -> Iterator[Path]:
    where.mkdir(parents=True, exist_ok=True)
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)], capture_output=True, text=True
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", str(where)], check=False)


WRITERS = [
    ["simulate", "--trials", "30", "--duration", "60", "--no-progress"],
    ["validate", "--trials", "2", "--duration", "10"],
    [
        "assess",
        "--blocks",
        "1",
        "--trials",
        "2",
        "--duration",
        "10",
        "--workers",
        "1",
        "--no-progress",
    ],
    [
        "train",
        "--set",
        "max_trials=2",
        "--set",
        "min_trials=0",
        "--set",
        "trial_s=5",
        "--set",
        "anticipation=fixed",
        "--no-progress",
    ],
    [
        "emulate",
        "{rec}",
        "--quick",
        "--set",
        "max_trials=2",
        "--set",
        "min_trials=0",
        "--set",
        "trial_s=5",
        "--set",
        "anticipation=fixed",
        "--no-progress",
    ],
    ["signature", "fit", "{rec}"],
    [
        "reproduce",
        "--quick",
        "--set",
        "max_trials=2",
        "--set",
        "min_trials=0",
        "--set",
        "trial_s=5",
        "--set",
        "anticipation=fixed",
        "--no-progress",
    ],
]


def _args(argv: list[str], tmp: Path, out: Path) -> list[str]:
    """``argv`` with ``{rec}`` a 60 s recording made in ``tmp``, and the output option."""
    rec = tmp / "rec.csv"
    if not rec.is_file():
        t = np.arange(2000) * 0.03
        rows = "".join(f"{a:.2f},{0.3 * np.sin(2 * a) + 0.05 * np.sin(7 * a):.4f}\n" for a in t)
        rec.write_text("t,x\n" + rows)
    args = [a.replace("{rec}", str(rec)) for a in argv]
    if argv[0] == "signature":
        return [*args, "--out", str(out) + ".npz"]
    return [*args, "--out", str(out)]


@pytest.mark.parametrize("argv", WRITERS, ids=lambda a: a[0])
def test_a_full_disk_is_one_line_and_leaves_nothing_half_written(cli, tmp_path, argv) -> None:
    with _tmpfs(tmp_path / "disk", "size=64k") as disk:
        # Leave 2 KiB: less than any command's output, more than nothing.
        (disk / "filler").write_bytes(b"\0" * (62 * 1024))
        r = cli(*_args(argv, tmp_path, disk / "out"))
        lines = r.stderr.strip().splitlines()
        assert r.returncode != 0 and "Traceback" not in r.stderr, r.stderr
        assert lines and lines[-1].startswith("error: "), r.stderr
        left = sorted(p.name for p in disk.rglob("*") if p.name != "filler")
        if argv[0] in ("train", "emulate", "reproduce"):  # write as they go: nothing partial
            assert not [n for n in left if n.endswith((".partial", ".tmp"))], left
        else:
            assert left == [], left


@pytest.mark.parametrize("argv", WRITERS, ids=lambda a: a[0])
def test_a_read_only_disk_is_refused_up_front(cli, tmp_path, argv) -> None:
    with _tmpfs(tmp_path / "ro", "ro,size=64k") as disk:
        r = cli(*_args(argv, tmp_path, disk / "out"))
        assert r.returncode == 2, r.stderr
        assert r.stderr.strip().startswith("error: cannot write in") and "Read-only" in r.stderr


def _command() -> list[str]:
    script = Path(sys.executable).with_name("cyberplayer")
    return [str(script)] if script.is_file() else [sys.executable, "-m", "cyberplayer"]


@pytest.mark.parametrize(
    ("argv", "wait_for"),
    [
        (["simulate", "--trials", "400", "--duration", "60", "--no-progress"], None),
        (
            [
                "train",
                "--set",
                "checkpoint_every=1",
                "--set",
                "anticipation=fixed",
                "--no-progress",
            ],
            "checkpoint.npz",
        ),
    ],
    ids=["simulate", "train"],
)
def test_sigterm_leaves_no_temporary_files(tmp_path, argv, wait_for) -> None:
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [*_command(), *argv, "--out", str(out)],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        if wait_for is None and any(tmp_path.glob(".out.*.partial")):
            break
        if wait_for is not None and (out / wait_for).is_file():
            time.sleep(0.5)  # a few more checkpoints
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err and "Traceback" not in err
    hidden = [p.name for p in tmp_path.rglob(".*")]
    assert not [n for n in hidden if n.endswith((".partial", ".tmp"))], hidden
    if wait_for is None:
        assert not out.exists()
    else:  # the checkpoint left is complete: the run resumes from it
        r = subprocess.run(
            [
                *_command(),
                "train",
                "--resume",
                "--out",
                str(out),
                "--set",
                "max_trials=1",
                "--set",
                "min_trials=0",
                "--no-progress",
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert "Traceback" not in r.stderr, r.stderr


def test_numba_cache_falls_back_to_the_temporary_folder(tmp_path, monkeypatch) -> None:
    import cyberplayer

    writable = tmp_path / "pkg"
    writable.mkdir()
    # A writable package folder or an explicit NUMBA_CACHE_DIR: Numba is left alone.
    assert cyberplayer.numba_cache_dir(writable, tmp_path, {}) is None
    assert cyberplayer.numba_cache_dir(writable, tmp_path, {"NUMBA_CACHE_DIR": "/x"}) is None
    # Neither the package folder nor the home's cache writable: the temporary folder.
    monkeypatch.setattr(os, "access", lambda p, mode: False)
    where = cyberplayer.numba_cache_dir(writable, tmp_path / "home", {})
    assert where is not None and where.startswith(tempfile.gettempdir())
