"""Shared fixtures: the read-only reference data beside the repository (may be absent), and
the ``cyberplayer`` command, run in-process (``cli``) or as the installed script
(``entry_point``), and a fitted signature of a synthetic person (``person_signature``)."""

import contextlib
import csv
import io
import json
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
REFDATA = SHARED / "reference-data"
MARKOV_DIR = REFDATA / "cyberplayer_dqn" / "MarkovChains"
EXAMPLE_TRIAL = REFDATA / "cyberplayer_dqn" / "example_results" / "example_trial.mat"


@pytest.fixture
def markov_dir() -> Path:
    """Folder of the authors' Markov-chain models; skips the test when absent."""
    if not (MARKOV_DIR / "codebook256.mat").is_file():
        pytest.skip("../shared reference data not available")
    return MARKOV_DIR


@pytest.fixture
def example_trial() -> Path:
    """The authors' recorded validation trial; skips the test when absent."""
    if not EXAMPLE_TRIAL.is_file():
        pytest.skip("../shared reference data not available")
    return EXAMPLE_TRIAL


@dataclass
class CliResult:
    """What a run of the ``cyberplayer`` command gave (as ``subprocess.CompletedProcess``)."""

    returncode: int
    stdout: str
    stderr: str


def run_cli(*args: object) -> CliResult:
    """Run ``cyberplayer ARGS...`` in this process: :func:`cyberplayer.app.cli.main`.

    The exit status is main's return value, or the code of a ``SystemExit`` (argparse errors,
    ``--help``); stdout and stderr are captured. ``sys.argv`` is the command's, as it would
    be in a real run (the commands record it in their metadata). An unexpected exception
    propagates, failing the test with its traceback (a subprocess would print it and exit 1).
    """
    from cyberplayer.app.main import main

    argv = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    saved_argv = sys.argv
    sys.argv = ["cyberplayer", *argv]
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                status = main(argv)
            except SystemExit as exc:
                code = exc.code
                status = code if isinstance(code, int) else (0 if code is None else 1)
                if isinstance(code, str):
                    print(code, file=sys.stderr)
    finally:
        sys.argv = saved_argv
    return CliResult(status, out.getvalue(), err.getvalue())


@pytest.fixture(scope="session")
def cli() -> Callable[..., CliResult]:
    """:func:`run_cli`: the ``cyberplayer`` command run in-process (no interpreter start-up)."""
    return run_cli


def run_entry_point(*args: object, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    """Run the installed ``cyberplayer`` console script in a subprocess (the real entry point)."""
    script = Path(sys.executable).with_name("cyberplayer")
    cmd = [str(script)] if script.is_file() else [sys.executable, "-m", "cyberplayer"]
    return subprocess.run([*cmd, *map(str, args)], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="session")
def entry_point() -> Callable[..., subprocess.CompletedProcess[str]]:
    """:func:`run_entry_point`: the installed ``cyberplayer`` command in a subprocess."""
    return run_entry_point


def write_person_signature(path: Path) -> Path:
    """A fitted signature of a synthetic 0.3 Hz mover, saved to ``path``."""
    import numpy as np

    from cyberplayer.game.signature.fit import fit_signature, read_recordings

    t = np.arange(0.0, 90.0, 0.03)
    x = 0.25 * np.sin(2 * np.pi * 0.3 * t + 0.3 * np.sin(0.2 * t))
    csv = path.with_suffix(".csv")
    csv.write_text("t,x\n" + "".join(f"{a:.4f},{b:.6f}\n" for a, b in zip(t, x, strict=True)))
    fit_signature(read_recordings(csv), seed=0, n_states=3, n_codewords=4).signature.save(path)
    return path


@pytest.fixture(scope="session")
def person_signature() -> Callable[[Path], Path]:
    """:func:`write_person_signature`: call it with the path to write."""
    return write_person_signature


@pytest.fixture(scope="session")
def pretrained():  # type: ignore[no-untyped-def]
    """The shipped shadow-mode cyber player."""
    import cyberplayer

    return cyberplayer.load_policy(cyberplayer.pretrained_policy_path())


def assert_codebook(folder: Path) -> dict[str, list[str]]:
    """``folder/columns.json`` names, in order, every column of every CSV and Parquet file
    of ``folder`` (read back from the files themselves), each with a unit, a definition
    and a type; every Parquet file carries the same entries in its schema metadata.
    Returns ``{file: columns}``."""
    import pyarrow.parquet as pq

    book = json.loads((folder / "columns.json").read_text(encoding="utf-8"))["files"]
    written: dict[str, list[str]] = {}
    for path in sorted(folder.iterdir()):
        if path.suffix == ".csv":
            with path.open(newline="", encoding="utf-8") as f:
                written[path.name] = next(csv.reader(f))
        elif path.suffix == ".parquet":
            schema = pq.read_schema(path)
            written[path.name] = list(schema.names)
            meta = json.loads(schema.metadata[b"cyberplayer.columns"])
            assert meta == book[path.name], path.name
    assert written, f"no table in {folder}"
    assert {name: [e["name"] for e in entries] for name, entries in book.items()} == written
    for name, entries in book.items():
        for e in entries:
            assert e["definition"] and e["type"] in ("int64", "float64", "string"), (name, e)
            assert isinstance(e["unit"], str), (name, e)
    return written


@pytest.fixture(scope="session")
def codebook() -> Callable[[Path], dict[str, list[str]]]:
    """:func:`assert_codebook`: an output folder's ``columns.json`` names every column."""
    return assert_codebook
