"""A quick slice of ``benchmarks/bad_input_census.py`` run in CI: a few rows of its second-
round classes, in-process, each refused in one line with exit status 2 and its folder left
byte-identical (the census itself runs every row as the installed command)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _census() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "bad_input_census", ROOT / "benchmarks" / "bad_input_census.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("bad_input_census", module)
    spec.loader.exec_module(module)
    return module


C = _census()
#: The rows of the slice: cheap ones of each class but the memory one (its estimate
#: depends on the machine; tests/test_input_limits.py checks it at a fixed 4 GiB).
SLICE = [
    (kind, argv)
    for kind, argv in C.LIMITS
    if (kind != "memory" and argv[0] not in ("emulate", "train")) or argv[-1].endswith(".toml")
]


@pytest.fixture(scope="module")
def limit_files(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("census")
    C._limit_files(tmp)
    return tmp


@pytest.mark.parametrize(
    ("kind", "argv"), SLICE, ids=lambda v: v if isinstance(v, str) else " ".join(v)[:50]
)
def test_a_census_row_is_refused_cleanly(cli, limit_files, kind, argv) -> None:  # type: ignore[no-untyped-def]
    before = C.S.snapshot(limit_files)
    tail = [] if argv[0] == "serve" else ["--out", "{tmp}/out"]
    r = cli(*[a.replace("{tmp}", str(limit_files)) for a in [*argv, *tail]])
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert C.S.snapshot(limit_files) == before, "the case wrote, changed or removed files"


def test_the_slice_covers_every_class_but_memory() -> None:
    assert {k for k, _ in SLICE} == {k for k, _ in C.LIMITS} - {"memory"}
