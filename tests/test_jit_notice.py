"""The first run that compiles Numba kernels says so in one line on stderr, once; a run
whose kernels all come from Numba's cache says nothing (cyberplayer.core.jit)."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from cyberplayer.core.jit import NOTICE

KERNELS = """\
import numba


@numba.njit(cache=True)
def f(x):
    return x + 1


@numba.njit(cache=True)
def g(x):
    return x * 2


@numba.njit
def h(x):
    return x - 1
"""


def _run(folder: Path, body: str) -> str:
    """stderr of a fresh process that runs ``body`` beside the kernels of ``folder``."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(folder / "cache")}
    script = f"import sys\nsys.path.insert(0, {str(folder)!r})\n{body}"
    done = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True
    )
    assert done.stdout.split() == ["ok"]
    return done.stderr


def test_one_line_at_the_first_compile_none_from_the_cache(tmp_path: Path) -> None:
    (tmp_path / "kernels.py").write_text(KERNELS)
    # announced before Numba is imported (as the command line does), two kernels compiled
    first = "from cyberplayer.core.jit import compile_notice\nwith compile_notice():\n"
    first += "    import kernels\n    assert (kernels.f(1), kernels.g(2)) == (2, 4)\n"
    first += "print('ok')\n"
    assert _run(tmp_path, first) == NOTICE + "\n"
    assert list((tmp_path / "cache").rglob("*.nbi"))  # both now in the cache
    assert _run(tmp_path, first) == ""  # loaded from the cache: no word
    # Numba imported first: the cached kernel says nothing, an uncached one is compiled
    # and announced, once; after the block, a compile says nothing
    later = "import numba, kernels\nfrom cyberplayer.core.jit import compile_notice\n"
    later += "with compile_notice():\n    assert kernels.f(1) == 2\n"
    later += "    assert kernels.h(1) == 0 and kernels.h(1.5) == 0.5\n"
    later += "assert kernels.h(True) == 0\nprint('ok')\n"
    assert _run(tmp_path, later) == NOTICE + "\n"
    # announced before Numba is imported, the block left before: no word, no finder left
    after = "import sys\nfrom cyberplayer.core.jit import compile_notice\n"
    after += "with compile_notice():\n    pass\nimport kernels\nassert kernels.h(2) == 1\n"
    after += "assert not any('AfterImport' in type(f).__name__ for f in sys.meta_path)\n"
    after += "print('ok')\n"
    assert _run(tmp_path, after) == ""


def test_the_command_line_announces_before_it_runs_a_command(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from cyberplayer.app.main import main
    from cyberplayer.core import jit

    calls: list[str] = []

    @contextlib.contextmanager
    def notice() -> Iterator[None]:
        calls.append("announced")
        yield

    monkeypatch.setattr(jit, "compile_notice", notice)
    one = tmp_path / "one.csv"
    one.write_text("t,x\n0,0\n")
    # parsed, then announced, then run: compare refuses a single input
    assert main(["signature", "compare", str(one), "--out", str(tmp_path / "out")]) == 2
    assert calls == ["announced"]
    calls.clear()
    with pytest.raises(SystemExit):  # a help: nothing runs, nothing announced
        main(["simulate", "--help"])
    assert calls == []
