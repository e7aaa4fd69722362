"""``cyberplayer sweep`` and ``assess --address`` on Ray: same numbers whatever the workers,
the nodes, a killed worker or an interrupted run.

Budgets are tiny (2-trial trainings of 3 s trials, 2 assessment blocks of 4 trials of
10.5 s): the numbers mean nothing, their equality does. The grid is 2 seeds x 2 targets:
the built-in VT4 and a recording with NaN, whose cells fail on their own input. The
cluster tests start a Ray head and a worker node with ``ray start`` in their own process
groups and a private temporary folder, and kill exactly those groups afterwards (never
``ray stop``, which would stop every Ray on the machine); they skip when Ray cannot start
here.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

pytest.importorskip("ray")

SPEC = """\
[grid]
seeds = [0, 1]
targets = ["builtin", {{file = "{nan}", name = "broken"}}]

[train.set]
trial_s = 3
learning_starts = 64
buffer_size = 5000
max_trials = 2
anticipation = "fixed"
checkpoint_every = 1

[assess]
blocks = 2
trials = 4
duration = 10.5
seed = 0
"""
BUILTIN_CELLS = ["builtin-base-s0", "builtin-base-s1"]


def test_the_spec_expands_its_grid_into_checked_cells(tmp_path: Path) -> None:
    from cyberplayer.app.sweep import load_spec
    from cyberplayer.core.errors import CyberplayerError

    (tmp_path / "p.csv").write_text("t,x\n0,0\n")
    base = """[grid]\nseeds = [10, 2]\ntargets = ["builtin", "{p}@3"]
[grid.overrides.slow]\nset = {{lr = 1e-4, gamma = 0.9}}
[grid.overrides.fast]\nset = {{lr = 3e-4}}
[train]\nset = {{lr = 5e-4, max_trials = 7}}
[assess]\nblocks = 3\nmodes = "closed_loop"
"""
    path = tmp_path / "s.toml"
    path.write_text(base.format(p=tmp_path / "p.csv"))
    spec = load_spec(path)
    ids = [c.id for c in spec.cells]
    assert ids == sorted(ids) and len(ids) == 8 and "p-3-fast-s02" in ids  # seeds padded
    assert spec.targets == ("builtin", "p-3")
    cell = next(c for c in spec.cells if c.id == "builtin-slow-s10")
    assert cell.set_items == ("lr=0.0001", "max_trials=7", "gamma=0.9")  # override wins
    assert cell.train_config().learner.lr == 1e-4 and cell.train_config().learner.max_trials == 7
    rec = next(c for c in spec.cells if c.id == "p-3-fast-s02").target
    assert (rec.stage, rec.index, rec.file) == ("emulate", 3, str(tmp_path / "p.csv"))
    assert spec.assess.blocks == 3 and spec.assess.modes == ("closed_loop",)
    for change, words in [
        (
            ("[grid.overrides.fast]", '[grid.overrides.fast]\npreset = "shadow"'),
            "emulate trains with the dqn_signature preset",
        ),
        (("gamma = 0.9", "gamma = 2"), "gamma"),
        (("seeds = [10, 2]", "seeds = [2, 2]"), "repeats a seed"),
        (('"{p}@3"', '"{p}@3", "{p}@3"'), "two targets are named 'p-3'"),
        (("[grid.overrides.fast]", "[grid.overrides.'a b']"), "letters, digits"),
        (("blocks = 3", "blocks = 0"), "blocks"),
        (("[assess]", "[valid]\n[assess]"), "unknown key 'valid'"),
    ]:
        path.write_text(base.replace(*change).format(p=tmp_path / "p.csv"))
        with pytest.raises(CyberplayerError, match=words):
            load_spec(path)


GRID_SET = """\
[grid]
seeds = [0]
targets = ["builtin"]

[grid.set]
lr = [1e-4, 3e-4, 1e-3]
gamma = [0.9, 0.95, 0.99]

[train.set]
trial_s = 3
learning_starts = 64
buffer_size = 5000
max_trials = 2
anticipation = "fixed"

[assess]
blocks = 1
trials = 4
duration = 10.5
seed = 0
modes = "closed_loop"
"""


def test_grid_set_axes_are_a_product_named_from_their_values(tmp_path: Path) -> None:
    from cyberplayer.app.sweep import load_spec
    from cyberplayer.core.errors import CyberplayerError

    path = tmp_path / "s.toml"
    path.write_text(GRID_SET)
    cells = load_spec(path).cells
    assert len(cells) == 9
    cell = next(c for c in cells if c.id == "builtin-lr0.0003_gamma0.99-s0")
    assert cell.override == "lr0.0003_gamma0.99"
    config = cell.train_config()
    assert (config.learner.lr, config.dqn.gamma, config.learner.max_trials) == (3e-4, 0.99, 2)
    pairs = {(c.train_config().learner.lr, c.train_config().dqn.gamma) for c in cells}
    assert pairs == {(lr, g) for lr in (1e-4, 3e-4, 1e-3) for g in (0.9, 0.95, 0.99)}
    # with named overrides: their product, the axis's value winning over the override's
    path.write_text(
        GRID_SET.replace(
            "[grid.set]",
            "[grid.overrides.a]\nset = {lr = 5e-4, batch_size = 16}\n"
            "[grid.overrides.b]\n[grid.set]",
        )
    )
    cells = load_spec(path).cells
    assert len(cells) == 18
    cell = next(c for c in cells if c.id == "builtin-a_lr0.001_gamma0.9-s0")
    assert (cell.train_config().learner.lr, cell.train_config().learner.batch_size) == (1e-3, 16)
    for change, words in [
        (("gamma = [0.9, 0.95, 0.99]", "gamma = []"), "non-empty list"),
        (("gamma = [0.9, 0.95, 0.99]", "gamma = [0.9, 0.9]"), "repeats a value"),
        (("gamma = [0.9, 0.95, 0.99]", "gamma = [0.9, 2]"), "cell builtin-lr0.0001_gamma2-s0"),
        (("gamma = [0.9, 0.95, 0.99]", "gama = [0.9]"), "gama"),
    ]:
        path.write_text(GRID_SET.replace(*change))
        with pytest.raises(CyberplayerError, match=words):
            load_spec(path)


def test_axes_over_assessment_and_emulation_keys_set_each_cell(tmp_path: Path) -> None:
    """``assess.KEY`` and ``emulate.KEY`` axes (TOML dotted or quoted keys) and a named
    override's ``assess``/``emulate`` tables set the cells' own stages; the training
    axes stay in ``set``; what cannot vary per cell is one line naming it."""
    from cyberplayer.app.sweep import load_spec
    from cyberplayer.core.errors import CyberplayerError

    (tmp_path / "p.csv").write_text("t,x\n" + "".join(f"{i / 13:.4f},0\n" for i in range(40)))
    axes = (
        '[grid.set]\nlr = [1e-4, 3e-4]\nassess.epsilon = [0.0, 0.05]\n"emulate.select" = '
        '["calibration", "last"]\n'
    )
    path = tmp_path / "s.toml"
    path.write_text(
        GRID_SET.replace("[grid.set]\nlr = [1e-4, 3e-4, 1e-3]\ngamma = [0.9, 0.95, 0.99]\n", axes)
    )
    spec = load_spec(path)
    assert spec.axes == ("train.lr", "assess.epsilon", "emulate.select")
    assert spec.varied == ("epsilon",) and len(spec.cells) == 8
    cell = next(
        c for c in spec.cells if c.id == "builtin-lr0.0003_assess.epsilon0.05_emulate.selectlast-s0"
    )
    assert (cell.assess.epsilon, cell.select, cell.train_config().learner.lr) == (
        0.05,
        "last",
        3e-4,
    )
    assert (cell.assess.blocks, cell.assess.duration_s) == (1, 10.5)  # the [assess] rest
    assert dict(cell.axes) == {"train.lr": 3e-4, "assess.epsilon": 0.05, "emulate.select": "last"}
    assert not any("epsilon" in item for c in spec.cells for item in c.set_items)
    # a named override's own stages, and an axis winning over it
    path.write_text(
        GRID_SET.replace(
            "[grid.set]\nlr = [1e-4, 3e-4, 1e-3]\ngamma = [0.9, 0.95, 0.99]\n",
            "[grid.overrides.long]\nassess = {blocks = 3, margin = 0.3}\n"
            "emulate = {quick = true}\n[grid.overrides.short]\n"
            "[grid.set]\nassess.seed = [5, 7]\n",
        )
    )
    cells = {c.id: c for c in load_spec(path).cells}
    long7 = cells["builtin-long_assess.seed7-s0"]
    assert (long7.assess.blocks, long7.assess.margin, long7.assess.seed, long7.quick) == (
        3,
        0.3,
        7,
        True,
    )
    short5 = cells["builtin-short_assess.seed5-s0"]
    assert (short5.assess.blocks, short5.assess.margin, short5.assess.seed, short5.quick) == (
        1,
        0.2,
        5,
        False,
    )
    for text, words in [
        ('assess.modes = ["shadow"]', "'assess.modes' cannot vary per cell .the sweep's modes"),
        ("assess.blocks = [0, 2]", r"builtin-assess.blocks0-s0: assess.blocks must be a whole"),
        ("assess.epsilon = [true]", "assess.epsilon must be a number"),
        ('assess.random_actions = ["big"]', "assess.random_actions must be one of paper, own"),
        ("assess.topology = ['ring']", "'assess.topology' cannot vary per cell"),
        ('emulate.select = ["best"]', "emulate.select must be calibration or last"),
        ("tests.lr = [1]", "'tests.lr' is not a training key, train.KEY, assess.KEY"),
        ("lr = [1e-4]\ntrain.lr = [1e-3]", "names train.lr twice"),
    ]:
        path.write_text(
            GRID_SET.replace("gamma = [0.9, 0.95, 0.99]", "").replace(
                "lr = [1e-4, 3e-4, 1e-3]", text
            )
        )
        with pytest.raises(CyberplayerError, match=words):
            load_spec(path)
    path.write_text(
        GRID_SET.replace(
            "[grid.set]", "[grid.overrides.a]\nassess = {modes = 'shadow'}\n[grid.set]"
        )
    )
    with pytest.raises(CyberplayerError, match=r"unknown key 'grid\.overrides\.a\.assess\.modes'"):
        load_spec(path)


#: The 3 x 3 sweep that runs: a training axis times an assessment axis.
GRID_RUN = GRID_SET.replace("gamma = [0.9, 0.95, 0.99]", "assess.epsilon = [0.0, 0.05, 0.1]")


def test_a_grid_set_sweep_runs_and_resumes(tmp_path: Path, cli, codebook, monkeypatch) -> None:
    home = tmp_path / "home"  # where Ray would write ~/.ray/auth_token
    home.mkdir()
    monkeypatch.setenv("HOME", str(home))
    spec = tmp_path / "grid.toml"
    spec.write_text(GRID_RUN)
    out = tmp_path / "out"
    r = cli("sweep", spec, "--out", out, "--workers", "2", "--no-progress")
    if r.returncode != 0 and "cannot start a local Ray" in r.stderr:
        pytest.skip(f"Ray cannot start here: {r.stderr.strip()}")
    assert r.returncode == 0, r.stderr
    assert "swept 9 cells (9 run now, " in r.stdout
    rows = _rows(out)
    assert [r["override"] for r in rows] == sorted(r["override"] for r in rows)
    for lr in ("0.0001", "0.0003", "0.001"):
        for eps in ("0.0", "0.05", "0.1"):
            row = next(r for r in rows if r["cell"] == f"builtin-lr{lr}_assess.epsilon{eps}-s0")
            assert f"lr={lr}" in row["set"] and "epsilon" not in row["set"]
            assert float(row["train.lr"]) == float(lr) and float(row["assess.epsilon"]) == float(
                eps
            )
            # 2-trial CPs: a cell may fail its assessment (too few usable trials), recorded
            assert row["status"] == "done" or "at least 2 needed" in row["error"], row
            if row["status"] == "done":  # the cell's assessment played its own epsilon
                summary = json.loads(
                    (out / "cells" / row["cell"] / "assess" / "summary.json").read_text()
                )
                assert summary["config"]["epsilon"] == float(eps)
    done = [r["cell"] for r in rows if r["status"] == "done"]
    assert len(done) >= 5
    book = codebook(out)["results.csv"]
    assert "closed_loop_rms_diff_sd" in book and {"train.lr", "assess.epsilon"} <= set(book)
    # an interrupted sweep: one cell's folder gone; resume runs that one alone, same rows
    shutil.rmtree(out / "cells" / done[0])
    r = cli("sweep", spec, "--out", out, "--resume", "--no-progress")
    assert r.returncode == 0, r.stderr
    assert "swept 9 cells (1 run now, " in r.stdout
    assert _rows(out) == rows
    assert not (home / ".ray").exists()  # Ray's token stayed in its temporary folder


def test_a_private_rays_token_is_in_its_temporary_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from cyberplayer.core import cluster

    for name in cluster._TOKEN_VARS:
        monkeypatch.delenv(name, raising=False)
    saved = cluster._private_token(str(tmp_path))
    token = tmp_path / "auth_token"
    assert os.environ["RAY_AUTH_TOKEN_PATH"] == str(token)
    assert len(token.read_text()) == 64 and token.stat().st_mode & 0o777 == 0o600
    cluster._restore_env(saved)
    assert not any(name in os.environ for name in cluster._TOKEN_VARS)
    (tmp_path / "again").mkdir()
    again = cluster._private_token(str(tmp_path / "again"))  # the next session: its own
    assert len((tmp_path / "again" / "auth_token").read_text()) == 64
    cluster._restore_env(again)
    monkeypatch.setenv("RAY_AUTH_TOKEN", "given")  # the user's token is left alone
    assert cluster._private_token(str(tmp_path / "other")) == {}
    assert os.environ["RAY_AUTH_TOKEN"] == "given" and "RAY_AUTH_TOKEN_PATH" not in os.environ


def _rows(out: Path) -> list[dict[str, str]]:
    """``results.csv`` without the one column that differs between runs (wall time)."""
    with (out / "results.csv").open(newline="") as fh:
        return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(fh)]


@pytest.fixture(scope="module")
def spec(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("spec")
    (tmp / "nan.csv").write_text("t,x\n" + "".join(f"{i * 0.03:.2f},nan\n" for i in range(50)))
    path = tmp / "sweep.toml"
    path.write_text(SPEC.format(nan=tmp / "nan.csv"))
    return path


@pytest.fixture(scope="module")
def local_runs(spec: Path, tmp_path_factory: pytest.TempPathFactory, cli) -> dict[int, Path]:  # type: ignore[no-untyped-def]
    """The sweep on a private Ray with 1 and with 2 workers (CLI, in-process)."""
    outs = {}
    for workers in (1, 2):
        out = tmp_path_factory.mktemp("local") / f"w{workers}"
        r = cli("sweep", spec, "--out", out, "--workers", workers, "--no-progress")
        if r.returncode != 0 and "cannot start a local Ray" in r.stderr:
            pytest.skip(f"Ray cannot start here: {r.stderr.strip()}")
        assert r.returncode == 0, r.stderr
        outs[workers] = out
    return outs


def test_results_do_not_depend_on_the_number_of_workers(
    local_runs: dict[int, Path], codebook
) -> None:
    one, two = _rows(local_runs[1]), _rows(local_runs[2])
    assert one == two
    assert [r["cell"] for r in one] == sorted(r["cell"] for r in one) and len(one) == 4
    done = [r for r in one if r["status"] == "done"]
    assert [r["cell"] for r in done] == BUILTIN_CELLS
    for r in done:  # verdicts and effect sizes per mode and metric
        assert r["trials"] == "2" and r["stage"] == "train"
        for mode in ("shadow", "closed_loop"):
            lo, d, hi = (float(r[f"{mode}_rms_{k}"]) for k in ("ci_lo", "diff_sd", "ci_hi"))
            assert lo <= d <= hi and r[f"{mode}_rms_equivalent"] in ("0", "1")
    for r in one:  # a cell failing on its own input is recorded; the sweep goes on
        if r["target"] == "broken":
            assert r["status"] == "failed" and "nan.csv" in r["error"] and "NaN" in r["error"]
    out = local_runs[2]
    for name in ("results.png", "report.md", "spec.toml", "meta.json"):
        assert (out / name).is_file(), name
    assert list(codebook(out)) == ["results.csv"]  # columns.json: every column defined
    cell = out / "cells" / BUILTIN_CELLS[0]  # each stage's folder its own
    assert list(codebook(cell / "train")) == ["training.csv"]
    assert set(codebook(cell / "assess")) == {
        "summary.csv",
        "comparison.csv",
        "blocks.csv",
        "trials.csv",
    }
    meta = json.loads((out / "meta.json").read_text())
    assert meta["done"] == 2 and meta["failed"] == 2 and meta["runs"][0]["ray"]["cpus"] == 2
    assert meta["provenance"]["invocation"]["command"] == "sweep"
    report = (out / "report.md").read_text()
    assert "builtin-base-s1" in report and "NaN or infinite value" in report


def test_a_cell_folder_is_what_train_and_assess_write(local_runs, cli, tmp_path) -> None:
    import numpy as np

    import cyberplayer

    cell = local_runs[2] / "cells" / "builtin-base-s0"
    meta = json.loads((cell / "train" / "meta.json").read_text())
    argv = meta["argv"]  # the single command that repeats the cell's training
    assert argv[0] == "train" and meta["provenance"]["invocation"]["command"] == "train"
    assert cli(*argv[:-1], tmp_path / "train").returncode == 0
    a = cyberplayer.load_policy(cell / "train" / "model.pt")
    b = cyberplayer.load_policy(tmp_path / "train" / "model.pt")
    obs = np.random.default_rng(0).uniform(-0.5, 0.5, (20, 13))
    np.testing.assert_array_equal(a.q_values(obs), b.q_values(obs))
    summary = json.loads((cell / "assess" / "summary.json").read_text())
    assert summary["argv"][:3] == ["assess", "--model", str(cell / "train" / "model.pt")]
    r = cli(*summary["argv"][:-1], tmp_path / "assess")
    assert r.returncode == 0, r.stderr
    again = json.loads((tmp_path / "assess" / "summary.json").read_text())
    assert again["modes"] == summary["modes"]


def test_a_recording_target_runs_emulate_then_assess_with_its_signature(tmp_path) -> None:
    # In-process (the function every Ray task runs), on a synthetic recording.
    import numpy as np

    from cyberplayer.app.sweep import load_spec
    from cyberplayer.app.sweep.cell import run_cell_task
    from cyberplayer.app.sweep.results import cell_row

    t = np.arange(2000) * 0.03
    rows = "".join(f"{a:.2f},{0.3 * np.sin(2 * a) + 0.05 * np.sin(5.3 * a):.4f}\n" for a in t)
    (tmp_path / "person.csv").write_text("t,x\n" + rows)
    text = SPEC.split("[train.set]")[1].replace("[assess]", '[emulate]\nselect = "last"\n[assess]')
    spec_file = tmp_path / "s.toml"
    spec_file.write_text(
        f'[grid]\nseeds = [0]\ntargets = ["{tmp_path}/person.csv"]\n[train.set]{text}'
    )
    (cell,) = load_spec(spec_file).cells
    record = run_cell_task(cell, str(tmp_path))
    assert record["status"] == "done", record
    folder = tmp_path / "cells" / "person-base-s0"
    for name in ("signature.npz", "model.pt", "selection.csv", "validate", "report.md"):
        assert (folder / "emulate" / name).exists(), name
    summary = json.loads((folder / "assess" / "summary.json").read_text())
    assert f"VT4={folder / 'emulate' / 'signature.npz'}" in summary["argv"]
    row = cell_row(cell, tmp_path)
    assert row["stage"] == "emulate" and row["trials"] == 2
    assert isinstance(row["closed_loop_rms_diff_sd"], float)


def test_resume_with_every_cell_finished_starts_nothing(local_runs, tmp_path, cli) -> None:
    out = tmp_path / "copy"
    shutil.copytree(local_runs[2], out)
    before = {p: p.stat().st_mtime_ns for p in out.glob("cells/*/cell.json")}
    r = cli("sweep", out / "spec.toml", "--out", out, "--resume", "--no-progress")
    assert r.returncode == 0, r.stderr
    assert "0 run now, 2 done, 2 failed" in r.stdout
    assert _rows(out) == _rows(local_runs[2])
    # Done cells and cells failed on their own input are finished: nothing ran again.
    assert {p: p.stat().st_mtime_ns for p in out.glob("cells/*/cell.json")} == before
    runs = json.loads((out / "meta.json").read_text())["runs"]
    assert len(runs) == 2 and runs[1]["cells_run"] == 0 and runs[1]["ray"] is None
    # A different spec is refused: a resumed sweep is the sweep it started as.
    other = tmp_path / "other.toml"
    other.write_text((out / "spec.toml").read_text().replace("seeds = [0, 1]", "seeds = [0]"))
    r = cli("sweep", other, "--out", out, "--resume")
    assert r.returncode == 2 and "differs from" in r.stderr


# ----------------------------------------------------------------- a cluster of two nodes


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _members(groups: list[int]) -> list[int]:
    """Live (not zombie) processes of the process groups ``groups`` (Linux ``/proc``)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rpartition(")")[2].split()
        except OSError:
            continue
        if fields and fields[0] != "Z" and int(fields[2]) in groups:
            found.append(int(stat.parent.name))
    return found


def _stop_groups(groups: list[int]) -> None:
    """Stop the process groups this test started: SIGTERM, then SIGKILL what is left."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for g in groups:
            try:
                os.killpg(g, sig)
            except ProcessLookupError:
                continue
        deadline = time.monotonic() + 2
        while time.monotonic() < deadline and _members(groups):
            time.sleep(0.1)


@pytest.fixture(scope="module")
def cluster() -> Iterator[str]:
    """A Ray head (no CPUs) and a worker node (2 CPUs) on this machine: their address."""
    ray = Path(sys.executable).with_name("ray")
    if not ray.is_file():
        pytest.skip("the ray command is not installed")
    tmp = tempfile.mkdtemp(prefix="cpray-")  # short: Ray's socket paths must fit 107 bytes
    port = _free_port()
    head = [
        ray,
        "start",
        "--head",
        f"--port={port}",
        "--node-ip-address=127.0.0.1",
        "--num-cpus=0",
        "--include-dashboard=false",
        f"--temp-dir={tmp}",
        f"--ray-client-server-port={_free_port()}",
        "--disable-usage-stats",
    ]
    worker = [ray, "start", f"--address=127.0.0.1:{port}", "--num-cpus=2", "--disable-usage-stats"]
    groups: list[int] = []
    # Ray's nodes authenticate with the machine's token (~/.ray/auth_token), which a bare
    # ray.init() creates when missing but ray start does not: make sure it exists.
    subprocess.run(
        [ray, "get-auth-token", "--generate"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        timeout=120,
        check=False,
    )
    try:
        for cmd in (head, worker):
            with open(Path(tmp) / "start.log", "ab") as log:
                p = subprocess.Popen(
                    cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True
                )
            groups.append(p.pid)
            try:
                status = p.wait(timeout=120)
            except subprocess.TimeoutExpired:
                status = -1
            if status != 0:
                tail = (Path(tmp) / "start.log").read_text(errors="replace").strip()
                pytest.skip(f"ray cannot start here: {tail.splitlines()[-1:] or status}")
        yield f"127.0.0.1:{port}"
    finally:
        _stop_groups(groups)
        shutil.rmtree(tmp, ignore_errors=True)


def test_a_killed_worker_is_retried_and_the_results_are_the_same(
    cluster: str, spec: Path, local_runs: dict[int, Path], tmp_path: Path
) -> None:
    out = tmp_path / "cluster"
    script = Path(sys.executable).with_name("cyberplayer")
    proc = subprocess.Popen(
        [script, "sweep", spec, "--out", out, "--address", cluster, "--no-progress"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    killed = None
    try:
        deadline = time.monotonic() + 120
        while killed is None and proc.poll() is None and time.monotonic() < deadline:
            for name in BUILTIN_CELLS:  # the first training that has checkpointed
                cell = out / "cells" / name
                marker = cell / ".running"
                if (cell / "train" / "checkpoint.npz").is_file() and marker.is_file():
                    pid = json.loads(marker.read_text())["pid"]
                    os.kill(pid, signal.SIGKILL)  # the Ray worker process running the cell
                    killed = name
                    break
            time.sleep(0.01)
        stdout, stderr = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert killed is not None, "no cell was caught mid-run"
    assert proc.returncode == 0, stderr
    assert "2 done, 2 failed" in stdout
    record = json.loads((out / "cells" / killed / "cell.json").read_text())
    assert record["status"] == "done" and record["attempt"] == 2, record
    assert _rows(out) == _rows(local_runs[2])


def test_assess_blocks_as_ray_tasks_give_the_sequential_numbers(cluster, cli, tmp_path) -> None:
    args = [
        "assess",
        "--blocks",
        "3",
        "--trials",
        "3",
        "--duration",
        "12",
        "--seed",
        "40",
        "--modes",
        "closed_loop",
        "--no-progress",
    ]
    seq = cli(*args, "--workers", "1", "--out", tmp_path / "seq")
    par = cli(*args, "--address", cluster, "--out", tmp_path / "ray")
    assert seq.returncode == 0 and par.returncode == 0, par.stderr
    a, b = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("seq", "ray"))
    assert a["modes"] == b["modes"] and b["address"] == cluster
    for name in ("blocks.csv", "trials.csv"):
        assert (tmp_path / "seq" / name).read_text() == (tmp_path / "ray" / name).read_text()


def test_resume_continues_an_interrupted_training(cluster, local_runs, tmp_path, cli) -> None:
    from cyberplayer.learn.dqn import parse_overrides, preset
    from cyberplayer.pipelines.workflows import train

    out = tmp_path / "copy"
    shutil.copytree(local_runs[2], out)
    cell = out / "cells" / "builtin-base-s1"
    # Interrupted after its first trial: a checkpoint, no model, no assessment, no record.
    shutil.rmtree(cell / "train")
    shutil.rmtree(cell / "assess")
    (cell / "cell.json").unlink()
    items = json.loads((local_runs[2] / "meta.json").read_text())["cells"]
    assert "builtin-base-s1" in items
    over = parse_overrides(
        [
            "trial_s=3",
            "learning_starts=64",
            "buffer_size=5000",
            "anticipation=fixed",
            "checkpoint_every=1",
        ]
    )
    train(preset("dqn_signature", **over, max_trials=1), cell / "train", seed=1, progress=False)
    (cell / "train" / "model.pt").unlink()
    (cell / "train" / "meta.json").unlink()
    r = cli(
        "sweep", out / "spec.toml", "--out", out, "--resume", "--address", cluster, "--no-progress"
    )
    assert r.returncode == 0, r.stderr
    meta = json.loads((cell / "train" / "meta.json").read_text())
    assert "--resume" in meta["argv"] and meta["trials"] == 2
    assert _rows(out) == _rows(local_runs[2])


def test_an_axis_over_the_random_actions_magnitudes(tmp_path: Path) -> None:
    from cyberplayer.app.sweep import load_spec

    path = tmp_path / "s.toml"
    path.write_text(
        GRID_SET.replace(
            "[grid.set]\nlr = [1e-4, 3e-4, 1e-3]\ngamma = [0.9, 0.95, 0.99]\n",
            '[grid.set]\nassess.random_actions = ["paper", "own"]\n',
        )
    )
    spec = load_spec(path)
    assert spec.axes == ("assess.random_actions",)
    cells = {c.id: c.assess.random_actions for c in spec.cells}
    assert cells == {
        "builtin-assess.random_actionspaper-s0": "paper",
        "builtin-assess.random_actionsown-s0": "own",
    }
