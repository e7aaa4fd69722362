"""Inputs are sacred: no ``--out`` (with or without ``--force``) replaces a command's input
or an earlier run that a refused or failed run was meant to replace.

Each case snapshots the whole folder (every path, file bytes, file kinds), runs the command
in-process and checks the snapshot is unchanged after a one-line ``error:`` with status 2.
A property layer (Hypothesis) draws random input/output overlaps.
"""

from __future__ import annotations

import math
import os
import stat
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.io.files import check_output, claimed_output_dir


def snapshot(root: Path) -> dict[str, object]:
    """Every path under ``root``: its kind and, for a regular file, its bytes."""
    out: dict[str, object] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath, name)
            mode = os.lstat(p).st_mode
            rel = str(p.relative_to(root))
            if stat.S_ISLNK(mode):
                out[rel] = ("link", os.readlink(p))
            elif stat.S_ISREG(mode):
                out[rel] = ("file", p.read_bytes())
            else:
                out[rel] = ("kind", stat.S_IFMT(mode))
    return out


def _tree(tmp: Path) -> None:
    d = tmp / "D"
    d.mkdir()
    (d / "rec.csv").write_text(
        "t,x\n" + "".join(f"{i * 0.03:.2f},{0.3 * math.sin(0.1 * i):.4f}\n" for i in range(400))
    )
    (d / "sig.npz").write_bytes(b"PK\x03\x04 a signature")
    (d / "s.toml").write_text('[grid]\nseeds = [0]\ntargets = ["builtin"]\n[assess]\nblocks = 1\n')
    (d / "sim.toml").write_text("seed = 1\n")
    (d / "keep.txt").write_text("an earlier run's file\n")
    run = tmp / "RUN"
    run.mkdir()
    (run / "model.pt").write_bytes(b"PK\x03\x04 a model")
    (run / "meta.json").write_text("{}\n")
    old = tmp / "OLD"
    old.mkdir()
    (old / "model.pt").write_bytes(b"PK\x03\x04 an earlier run")
    os.symlink(d, tmp / "link")
    os.link(d / "rec.csv", tmp / "hard.csv")
    os.mkfifo(tmp / "fifo")


DATA_LOSS = [
    (
        ["train", "--force", "--set", "target_signature={tmp}/D/sig.npz", "--out", "{tmp}/D"],
        "holds",
    ),
    (["validate", "--model", "{tmp}/RUN/model.pt", "--out", "{tmp}/RUN", "--force"], "holds"),
    (["validate", "--model", "{tmp}/D/sig.npz", "--out", "{tmp}/link", "--force"], "holds"),
    (["emulate", "{tmp}/D/rec.csv", "--out", "{tmp}/D", "--force"], "holds"),
    (["sweep", "{tmp}/D/s.toml", "--out", "{tmp}/D", "--force"], "holds"),
    (["signature", "fit", "{tmp}/D/rec.csv", "--out", "{tmp}/D/rec.csv", "--force"], "is the"),
    (["signature", "fit", "{tmp}/D/rec.csv", "--out", "{tmp}/hard.csv", "--force"], "is the"),
    (["signature", "fit", "{tmp}/D/rec.csv", "--out", "{tmp}/fifo", "--force"], "regular"),
    (["export", "{tmp}/RUN/model.pt", "--out", "{tmp}/RUN/model.pt", "--force"], "is the"),
    # export's second output (found by tests/test_properties.py: it replaced the model)
    (
        [
            *("export", "{tmp}/RUN/model.pt", "--signature-samples", "{tmp}/RUN/model.pt"),
            *("--out", "{tmp}/m.pt", "--force"),
        ],
        "another --signature-samples",
    ),
    (["simulate", "--config", "{tmp}/D/sim.toml", "--out", "{tmp}/D", "--force"], "holds"),
    (["simulate", "--matlab-signatures", "{tmp}/D", "--out", "{tmp}/D/sub"], "lies inside"),
    # A bad option with --force: the earlier run in OLD stays.
    (
        ["train", "--force", "--set", "target_signature={tmp}/missing.npz", "--out", "{tmp}/OLD"],
        "not found",
    ),
    (["simulate", "--config", "{tmp}/fifo", "--out", "{tmp}/X"], "not a regular file"),
    (
        ["simulate", "--topology", "custom", "--adjacency", "{tmp}/fifo", "--out", "{tmp}/X"],
        "not a regular file",
    ),
    (["simulate", "--config", "/dev/zero", "--out", "{tmp}/X"], "not a regular file"),
    (["simulate", "--members", "4*²", "--out", "{tmp}/X"], "positive integer"),
    (["simulate", "--members", "4*99999999999999999999", "--out", "{tmp}/X"], "below 10**9"),
    (["simulate", "--members", "VT²,4", "--out", "{tmp}/X"], "unknown virtual trainer"),
    (["simulate", "--signature", "#²={tmp}/D/rec.csv", "--out", "{tmp}/X"], "not in the group"),
]


@pytest.mark.parametrize(
    ("argv", "words"),
    DATA_LOSS,
    ids=[" ".join(a[:2]) + f"#{i}" for i, (a, _) in enumerate(DATA_LOSS)],
)
def test_no_input_or_earlier_run_is_lost(cli, tmp_path, argv, words) -> None:  # type: ignore[no-untyped-def]
    _tree(tmp_path)
    before = snapshot(tmp_path)
    r = cli(*(a.replace("{tmp}", str(tmp_path)) for a in argv))
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and lines[0].startswith("error: ") and words in lines[0], r.stderr
    assert snapshot(tmp_path) == before


@pytest.mark.skipif(os.geteuid() != 0, reason="mknod needs root")
def test_a_device_node_is_never_replaced(cli, tmp_path) -> None:  # type: ignore[no-untyped-def]
    _tree(tmp_path)
    os.mknod(tmp_path / "fakenull", 0o644 | stat.S_IFCHR, os.makedev(1, 3))
    before = snapshot(tmp_path)
    r = cli(
        "signature",
        "fit",
        str(tmp_path / "D/rec.csv"),
        "--out",
        str(tmp_path / "fakenull"),
        "--force",
    )
    assert r.returncode == 2 and "not a regular file" in r.stderr, r.stderr
    assert snapshot(tmp_path) == before


def test_force_replaces_only_when_the_new_run_finishes(tmp_path) -> None:
    old = tmp_path / "OLD"
    old.mkdir()
    (old / "a").write_text("old")
    with pytest.raises(RuntimeError), claimed_output_dir(old, force=True) as work:
        assert work != old.resolve()
        (work / "b").write_text("new")
        raise RuntimeError("the new run fails")
    assert snapshot(tmp_path) == {"OLD": ("kind", stat.S_IFDIR), "OLD/a": ("file", b"old")}
    with claimed_output_dir(old, force=True) as work:
        (work / "b").write_text("new")
    assert snapshot(tmp_path) == {"OLD": ("kind", stat.S_IFDIR), "OLD/b": ("file", b"new")}


def test_out_dot_and_root(tmp_path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.chdir(tmp_path)
    assert check_output(".", folder=True) == tmp_path
    with pytest.raises(CyberplayerError, match="filesystem root"):
        check_output("/", folder=True)


def test_a_line_break_in_a_name_is_escaped(tmp_path) -> None:
    (tmp_path / "a\nb").write_text("x")
    with pytest.raises(CyberplayerError) as err:
        check_output(tmp_path / "a\nb", [tmp_path / "a\nb"], folder=False)
    assert "\n" not in str(err.value) and "a\\nb" in str(err.value)


# -- property layer: random overlaps of --out and the inputs ------------------------------

_NAMES = ["D", "D/rec.csv", "D/sig.npz", "D/sub", "D/sub/deep.csv", "RUN", "RUN/model.pt", "E"]
_FILES = ["D/rec.csv", "D/sig.npz", "D/sub/deep.csv", "RUN/model.pt"]


def _property_tree(tmp: Path) -> None:
    for name in _FILES:
        (tmp / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp / name).write_bytes(name.encode())
    (tmp / "E").mkdir()
    os.symlink(tmp / "D", tmp / "to_D")
    os.symlink(tmp / "D" / "sub", tmp / "to_sub")


_OUTS = [*_NAMES, "to_D", "to_sub", "to_D/sub", "to_sub/x", "new", "E/new", "D/new"]


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    inputs=st.lists(st.sampled_from([*_FILES, "D/sub", "D"]), min_size=1, max_size=3),
    out=st.sampled_from(_OUTS),
    fail=st.booleans(),
)
def test_property_force_never_touches_an_input(tmp_path_factory, inputs, out, fail) -> None:  # type: ignore[no-untyped-def]
    tmp = tmp_path_factory.mktemp("prop")
    _property_tree(tmp)
    before = snapshot(tmp)
    protected = {
        k: v for k, v in before.items() if any(k == i or k.startswith(i + "/") for i in inputs)
    }
    try:
        with claimed_output_dir(tmp / out, force=True, inputs=[tmp / i for i in inputs]) as work:
            work.mkdir(parents=True, exist_ok=True)
            (work / "result").write_text("new run")
            if fail:
                raise RuntimeError("the run fails")
    except CyberplayerError:
        assert snapshot(tmp) == before  # refused: nothing touched
        return
    except RuntimeError:  # failed: everything there before is still there, unchanged
        after = snapshot(tmp)
        assert {k: after.get(k) for k in before} == before
        return
    after = snapshot(tmp)
    for k, v in protected.items():  # the inputs, byte for byte
        assert after.get(k) == v, k
    assert (tmp / out / "result").read_text() == "new run"


def test_resume_removes_the_partial_file_a_kill_left(tmp_path) -> None:
    from cyberplayer.io.files import remove_partials

    ck = tmp_path / "checkpoint.npz"
    ck.write_bytes(b"the checkpoint")
    (tmp_path / ".checkpoint.npz.ab12.partial").write_bytes(b"")  # cut by kill -9
    (tmp_path / ".other.npz.cd34.partial").write_bytes(b"")  # another file's: kept
    assert remove_partials(ck) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        ".other.npz.cd34.partial",
        "checkpoint.npz",
    ]


def test_a_killed_runs_partial_is_removed_and_a_live_ones_kept(tmp_path) -> None:
    import subprocess
    import sys

    from cyberplayer.io.files import atomic_output_dir, remove_stale_partials

    out = tmp_path / "run"
    # a process that dies inside its build (os._exit: no clean-up runs, as with kill -9)
    code = (
        "import os, sys\n"
        "from cyberplayer.io.files import atomic_output_dir\n"
        "with atomic_output_dir(sys.argv[1], force=False) as tmp:\n"
        "    (tmp / 'half').write_text('x')\n"
        "    os._exit(9)\n"
    )
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[1] / "src")}
    assert subprocess.run([sys.executable, "-c", code, str(out)], env=env).returncode == 9
    (dead,) = tmp_path.glob(".run.*.partial")
    legacy = tmp_path / ".run.ab12cd.partial"  # no owner in its name: never touched
    legacy.mkdir()
    with atomic_output_dir(out, force=False) as tmp:
        (live,) = (p for p in tmp_path.glob(".run.*.partial") if p not in (dead, legacy))
        assert live == tmp and not dead.exists()  # the leftover went, this build stays
        assert remove_stale_partials(out) == 0 and tmp.is_dir()
        (tmp / "result").write_text("done")
    assert sorted(p.name for p in tmp_path.iterdir()) == [legacy.name, "run"]
    assert (out / "result").read_text() == "done"
