"""The property-based layer of the bad-input census (issue #29): per command, Hypothesis
generates option values, ``--config`` TOML files, the contents of input files and an
``--out`` that may be, hold, lie inside or link to an input or an earlier run, and every
case must keep the contract of the command line:

- exit status 0 and the command's complete output at ``--out`` (no temporary file left),
- or exit status 2, one ``error:`` line on stderr and nothing written;
- in both, every input of the command and every earlier run byte-identical (an earlier
  run, or another file of the user's, may be replaced only when it is the output named,
  with ``--force``).

Anything else fails the case: a traceback (it propagates from the in-process call), any
other status, a second line. CI runs a quick slice (a few examples per command,
derandomised: the same cases every run); ``benchmarks/property_census.py``
runs many more and prints the number of cases per command and outcome. ``sweep`` runs
with an ``--address`` where no Ray listens: its spec and ``--out`` are checked first, so
every case ends in a refusal without starting Ray (its runs are ``tests/test_sweep.py``'s).
"""

from __future__ import annotations

import itertools
import math
import os
import shutil
import stat
import sys
import tempfile
from collections import Counter, defaultdict
from collections.abc import Callable, Sequence
from pathlib import Path

import pytest

hypothesis = pytest.importorskip("hypothesis")

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))  # --import-mode=importlib
from conftest import run_cli  # noqa: E402
from test_inputs_sacred import snapshot  # noqa: E402

#: Examples per command in CI; ``CYBERPLAYER_PROPERTY_SCALE`` (the census) multiplies them.
CI_EXAMPLES = {
    "simulate": 10,
    "validate": 6,
    "train": 10,
    "signature fit": 15,
    "export": 12,
    "sweep": 25,
}
SCALE = int(os.environ.get("CYBERPLAYER_PROPERTY_SCALE", "1"))


def _settings(command: str) -> settings:
    """The same cases every run (derandomised: no example database, no clock)."""
    return settings(
        max_examples=CI_EXAMPLES[command] * SCALE,
        deadline=None,
        database=None,
        derandomize=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
    )


#: Cases run per command and outcome ("ok": exit 0, "refused": exit 2), for the census.
CASES: defaultdict[str, Counter[str]] = defaultdict(Counter)

# ------------------------------------------------------------------ the folder of a case

#: The inputs of every case (relative paths) and an earlier run of some command.
INPUTS = ("D/rec.csv", "D/model.pt", "D/c.toml", "D/s.toml")
EARLIER = ("OLD/model.pt", "OLD/meta.json")

#: Where ``--out`` may point: new places, inputs, the folder holding them, a path inside
#: an input, links to them, an earlier run, an ordinary file, the folder of the case.
OUTS = (
    "new",
    "new/deeper",
    "D",
    "D/sub",
    "D/rec.csv",
    "D/model.pt",
    "D/c.toml",
    "D/rec.csv/x",
    "link_D",
    "link_rec.csv",
    "link_D/sub",
    "OLD",
    "OLD/sub",
    "F.txt",
    ".",
)


def _recording(rows: int = 400, dt: float = 0.03) -> str:
    return "t,x\n" + "".join(
        f"{i * dt:.4g},{0.3 * math.sin(0.1 * i) + 0.05 * math.sin(0.7 * i):.4f}\n"
        for i in range(rows)
    )


def _case_folder(tmp: Path, recording: str, config: str, spec: str) -> None:
    import cyberplayer

    d = tmp / "D"
    d.mkdir()
    (d / "rec.csv").write_text(recording)
    shutil.copyfile(cyberplayer.pretrained_policy_path("closed_loop"), d / "model.pt")
    (d / "c.toml").write_text(config)
    (d / "s.toml").write_text(spec)
    old = tmp / "OLD"
    old.mkdir()
    (old / "model.pt").write_bytes(b"PK\x03\x04 an earlier run")
    (old / "meta.json").write_text("{}\n")
    (tmp / "F.txt").write_text("a file of the user's\n")
    os.symlink(d, tmp / "link_D")
    os.symlink(d / "rec.csv", tmp / "link_rec.csv")


def _under(key: str, prefix: str) -> bool:
    return prefix in (".", "") or key == prefix or key.startswith(prefix.rstrip("/") + "/")


def check_contract(
    command: str,
    argv: Sequence[str],
    out: str,
    force: bool,
    expected: Callable[[Path], list[str]],
    *,
    recording: str = "",
    config: str = "",
    spec: str = "",
    also_written: Sequence[str] = (),
) -> None:
    """Run ``cyberplayer ARGV`` (``{tmp}`` the case's folder) in a new folder of inputs
    and an earlier run; assert the contract (module docstring). The inputs are the files
    of :data:`INPUTS` that ``argv`` names. ``expected(out)``: the files a successful run
    must have written; ``also_written``: outputs besides ``--out`` (``{tmp}/...``)."""
    with tempfile.TemporaryDirectory() as name:
        tmp = Path(name)
        _case_folder(tmp, recording or _recording(), config, spec)
        before = snapshot(tmp)
        args = [a.replace("{tmp}", name) for a in argv]
        r = run_cli(*args, "--out", f"{name}/{out}" if out != "." else name, *(["--force"] * force))
        after = snapshot(tmp)
        lines = r.stderr.strip().splitlines()
        shown = f"cyberplayer {' '.join(args)} --out {out}{' --force' * force}: {r.stderr}"
        named = " ".join(a for a in argv if a not in also_written)
        inputs = [k for k in INPUTS if "{tmp}/" + k in named]  # what the command reads
        for key in (*inputs, "link_D", "link_rec.csv"):  # always intact
            assert after.get(key) == before[key], f"{key} changed: {shown}"
        if r.returncode == 2:
            CASES[command]["refused"] += 1
            assert len(lines) == 1 and lines[0].startswith("error: "), shown
            assert after == before, f"a refusal wrote or changed files: {shown}"
            return
        assert r.returncode == 0, f"exit status {r.returncode}: {shown}"
        CASES[command]["ok"] += 1
        target = (tmp / out).resolve()
        missing = [f for f in expected(target) if not (target / f if f else target).is_file()]
        assert not missing, f"incomplete output {missing}: {shown}"
        left = [k for k in after if k.rpartition("/")[2].endswith((".partial", ".tmp"))]
        assert not left, f"temporary files left {left}: {shown}"
        # anything outside the outputs (an earlier run replaced only as --out with --force)
        outputs = [out, *(a.removeprefix("{tmp}/") for a in also_written)]
        for key, value in before.items():
            if not any(_under(key, o) for o in outputs):
                assert after.get(key) == value, f"{key} changed: {shown}"


# -------------------------------------------------------------- generated option values


def _texts(*extra: str) -> st.SearchStrategy[str]:
    """Number-like words that are not numbers, or are numbers no option takes."""
    junk = ("", " ", "abc", "nan", "inf", "-inf", "1e309", "²", "٣", "0x10", "1_0", "1,5")
    return st.sampled_from((*junk, "99999999999999999999", "-1", "0", *extra))


def _int_option(low: int, high: int, *extra: str) -> st.SearchStrategy[str]:
    """Integers in [low, high] three times in four, else :func:`_texts`."""
    valid = st.integers(low, high).map(str)
    return st.one_of(valid, valid, valid, _texts(*extra))


def _float_option(low: float, high: float, *extra: str) -> st.SearchStrategy[str]:
    """Reals in [low, high] three times in four, else :func:`_texts` and tiny values."""
    valid = st.floats(low, high, allow_nan=False).map(lambda v: f"{v:.6g}")
    return st.one_of(valid, valid, valid, _texts("1e-300", "0.01", "-0.0", *extra))


def _optional(flag: str, values: st.SearchStrategy[str]) -> st.SearchStrategy[list[str]]:
    return st.one_of(st.just([]), values.map(lambda v: [flag, v]))


def _flat(options: Sequence[list[str]]) -> list[str]:
    return [word for option in options for word in option]


_TOML_SCALARS = st.one_of(
    st.integers(-3, 5),
    st.sampled_from([0.5, 1e-300, 2.5, -1.0, float("inf"), float("nan")]),
    st.booleans(),
    st.sampled_from(['"abc"', '"4"', '"5,6,7,4"', '""', '"complete"', '"²"']),
)


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return {"inf": "inf", "nan": "nan"}.get(str(value), repr(value))
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return str(value)


def toml_files(keys: Sequence[str]) -> st.SearchStrategy[str]:
    """``--config`` files: a few of the command's keys (and unknown ones) with values of
    any TOML type, tables among them, or text that is not TOML."""
    value = st.one_of(_TOML_SCALARS, st.lists(_TOML_SCALARS, max_size=3))
    pairs = st.dictionaries(st.sampled_from([*keys, "bogus", "set"]), value, max_size=3)
    text = pairs.map(lambda d: "".join(f"{k} = {_toml_value(v)}\n" for k, v in d.items()))
    broken = st.sampled_from(["seed = ", "[x\n", "a = 1\na = 2\n", "\x00", "= 3\n"])
    return st.one_of(st.just(""), text, broken)


def recordings() -> st.SearchStrategy[str]:
    """Recording files: a good one, one sampled too fast or too slowly, short ones, ones
    with holes, other columns, non-numbers, or no text at all."""
    good = st.builds(_recording, st.integers(120, 600), st.sampled_from([0.03, 0.02, 0.05]))
    odd = st.builds(_recording, st.integers(0, 30), st.sampled_from([0.03, 0.001, 30.0, 0.0]))
    broken = st.sampled_from(
        [
            "",
            "t,x\n",
            "x,t\n0,0\n",
            "t,y\n0,0\n0.03,0.1\n",
            _recording(200).replace("0.3", "nan", 3),
            _recording(200).replace(",", ";"),
            _recording(200) + "1e308,1e308\n",
            "t,x\n" + "0,abc\n" * 50,
            "\xff\xfe garbage",
        ]
    )
    return st.one_of(good, good, odd, broken)


def _outs(*extra: str) -> st.SearchStrategy[str]:
    """An ``--out`` of :data:`OUTS` (``extra`` too), a new place one time in two."""
    return st.one_of(st.sampled_from(["new", "new/deeper", *extra]), st.sampled_from(OUTS))


def _out_and_force() -> st.SearchStrategy[tuple[str, bool]]:
    return st.tuples(_outs(), st.booleans())


_CONFIG = ["--config", "{tmp}/D/c.toml"]


def _folder_files(*names: str) -> Callable[[Path], list[str]]:
    return lambda out: list(names)


# ------------------------------------------------------------------------- the commands


@_settings("simulate")
@given(
    options=st.tuples(
        _optional("--trials", _int_option(-1, 2)),
        _optional("--duration", _float_option(-1.0, 3.0, "2")),
        _optional("--seed", _int_option(-1, 3)),
        _optional("--members", st.sampled_from(["5,6,7,4", "4", "1*2,4", "4*²", ",", "9"])),
        _optional("--topology", st.sampled_from(["complete", "ring", "star", "erdos-renyi"])),
        _optional("--signature", st.just("VT4={tmp}/D/rec.csv")),
        _optional("--format", st.sampled_from(["csv", "parquet", "xml"])),
    ),
    use_config=st.booleans(),
    config=toml_files(["trials", "duration", "seed", "members", "topology", "format", "p"]),
    recording=recordings(),
    where=_out_and_force(),
)
def test_simulate_keeps_the_contract(options, use_config, config, recording, where) -> None:  # type: ignore[no-untyped-def]
    argv = ["simulate", "--no-progress", "--duration", "1.5", *_flat(options)]
    argv += _CONFIG if use_config else []

    def expected(out: Path) -> list[str]:
        return ["meta.json", "columns.json"]

    check_contract("simulate", argv, *where, expected, recording=recording, config=config)


@_settings("validate")
@given(
    options=st.tuples(
        _optional("--trials", _int_option(0, 2)),
        _optional("--duration", _float_option(-1.0, 10.5, "10")),
        _optional("--epsilon", _float_option(-0.5, 1.5)),
        _optional("--seed", _int_option(-1, 3)),
        _optional("--mode", st.sampled_from(["shadow", "closed_loop", "both"])),
        _optional("--signature", st.just("VT4={tmp}/D/rec.csv")),
    ),
    config=toml_files(["trials", "duration", "epsilon", "seed", "mode", "greedy"]),
    use_config=st.booleans(),
    recording=recordings(),
    where=_out_and_force(),
)
def test_validate_keeps_the_contract(options, config, use_config, recording, where) -> None:  # type: ignore[no-untyped-def]
    argv = ["validate", "--model", "{tmp}/D/model.pt", "--no-progress", "--trials", "2"]
    argv += [
        "--mode",
        "closed_loop",
        "--duration",
        "10",
        *_flat(options),
        *(_CONFIG if use_config else []),
    ]
    check_contract(
        "validate",
        argv,
        *where,
        _folder_files("metrics.csv", "summary.json"),
        recording=recording,
        config=config,
    )


_TRAIN_SETS = st.sampled_from(
    [
        "lr=0.001",
        "lr=-1",
        "lr=nan",
        "hidden=(8,)",
        "hidden=(0,)",
        "hidden=[[8]]",
        "buffer_size=100",
        "buffer_size=10000000000",
        "batch_size=0",
        "gamma=1.5",
        "max_neighbours=0",
        "max_trials=²",
        "trial_s=1e-300",
        "trial_s=0.01",
        "bogus=1",
        "target_signature={tmp}/D/rec.csv",
        "target_signature={tmp}/D/missing.npz",
        "group_signatures=#1={tmp}/D/rec.csv",
    ]
)


@_settings("train")
@given(
    sets=st.lists(_TRAIN_SETS, max_size=2),
    preset=_optional("--preset", st.sampled_from(["closed_loop", "shadow", "fancy"])),
    seed=_optional("--seed", _int_option(-1, 3)),
    config=toml_files(["seed", "preset", "max_trials", "snapshot_every"]),
    use_config=st.booleans(),
    recording=recordings(),
    where=_out_and_force(),
)
def test_train_keeps_the_contract(sets, preset, seed, config, use_config, recording, where) -> None:  # type: ignore[no-untyped-def]
    base = ["max_trials=1", "min_trials=0", "trial_s=2", "anticipation=fixed"]
    argv = ["train", "--no-progress", *preset, *seed, *(_CONFIG if use_config else [])]
    for item in [*base, *sets]:
        argv += ["--set", item]
    check_contract(
        "train",
        argv,
        *where,
        _folder_files("model.pt", "meta.json", "training.csv", "checkpoint.npz"),
        recording=recording,
        config=config,
    )


@_settings("signature fit")
@given(
    options=st.tuples(
        _optional("--states", _int_option(0, 4)),
        _optional("--codewords", _int_option(0, 8)),
        _optional("--seed", _int_option(-1, 3)),
        _optional("--name", st.sampled_from(["p1", "", "a\nb", "x" * 300])),
    ),
    config=toml_files(["states", "codewords", "seed", "name", "no_equalise"]),
    use_config=st.booleans(),
    recording=recordings(),
    out=st.one_of(st.just("new.npz"), st.sampled_from([*OUTS, "D/new.npz", "OLD/model.pt"])),
    force=st.booleans(),
)
def test_signature_fit_keeps_the_contract(
    options, config, use_config, recording, out, force
) -> None:  # type: ignore[no-untyped-def]
    # the choice of states and codewords by held-out likelihood is slow: fixed unless given
    given_ = _flat(options)
    fixed = [f for f, v in (("--states", "2"), ("--codewords", "4")) if f not in given_]
    argv = ["signature", "fit", "{tmp}/D/rec.csv", *given_]
    for flag in fixed:
        argv += [flag, "2" if flag == "--states" else "4"]
    argv += _CONFIG if use_config else []
    check_contract(
        "signature fit", argv, out, force, lambda p: [""], recording=recording, config=config
    )


@_settings("export")
@given(
    options=st.tuples(
        _optional("--format", st.sampled_from(["onnx", "torchscript", "tflite"])),
        _optional("--dtype", st.sampled_from(["float64", "float32", "float16"])),
        _optional(
            "--signature-samples",
            st.sampled_from(["{tmp}/D/rec.csv", "{tmp}/D/model.pt", "{tmp}/samples"]),
        ),
        _optional("--signature-trials", _int_option(0, 2)),
        _optional("--seed", _int_option(-1, 3)),
    ),
    config=toml_files(["format", "dtype", "seed", "signature_trials"]),
    use_config=st.booleans(),
    out=st.one_of(st.just("m.pt"), st.sampled_from([*OUTS, "D/m.pt", "OLD/model.pt"])),
    force=st.booleans(),
)
def test_export_keeps_the_contract(options, config, use_config, out, force) -> None:  # type: ignore[no-untyped-def]
    argv = ["export", "{tmp}/D/model.pt", "--format", "torchscript", *_flat(options)]
    argv += _CONFIG if use_config else []
    samples = [w for f, w in itertools.pairwise(argv) if f == "--signature-samples"]
    check_contract("export", argv, out, force, lambda p: [""], config=config, also_written=samples)


def sweep_specs() -> st.SearchStrategy[str]:
    """Sweep specs: grids of seeds, targets and overrides, stage tables, broken ones."""
    seeds = st.one_of(
        st.lists(st.integers(-2, 5), max_size=3).map(str),
        st.sampled_from(['["a"]', "[1.5]", "3", "[]", "[99999999999999999999]"]),
    )
    targets = st.sampled_from(['["builtin"]', '["{tmp}/D/rec.csv"]', '["missing.csv"]', "[]"])
    assess = st.sampled_from(["blocks = 1", "blocks = 0", "trials = -1", "bogus = 1", ""])
    train = st.sampled_from(["", 'preset = "shadow"', 'preset = "fancy"', "snapshot_every = -1"])
    tables = st.tuples(seeds, targets, train, assess, st.booleans()).map(
        lambda p: (
            f"[grid]\nseeds = {p[0]}\ntargets = {p[1]}\n[train]\n{p[2]}\n"
            + ("[assess]\n" + p[3] + "\n" if p[4] else "")
        )
    )
    return st.one_of(tables, st.sampled_from(["", "[grid]\n", "grid = 1\n", "[[grid]]\n"]))


@_settings("sweep")
@given(
    spec=sweep_specs(), workers=_optional("--workers", _int_option(0, 2)), where=_out_and_force()
)
def test_sweep_keeps_the_contract(spec, workers, where) -> None:  # type: ignore[no-untyped-def]
    argv = ["sweep", "{tmp}/D/s.toml", "--address", "127.0.0.1:1", "--no-progress", *workers]
    check_contract("sweep", argv, *where, _folder_files("results.csv"), spec=spec)


#: Every property test, by command (the census runs them with more examples).
PROPERTIES = {
    "simulate": test_simulate_keeps_the_contract,
    "validate": test_validate_keeps_the_contract,
    "train": test_train_keeps_the_contract,
    "signature fit": test_signature_fit_keeps_the_contract,
    "export": test_export_keeps_the_contract,
    "sweep": test_sweep_keeps_the_contract,
}


def test_every_case_folder_is_what_the_contract_checks(tmp_path) -> None:
    # The inputs and earlier run the contract compares are those the case folder holds.
    _case_folder(tmp_path, _recording(), "", "")
    snap = snapshot(tmp_path)
    assert set(INPUTS) | set(EARLIER) | {"F.txt"} <= set(snap)
    assert snap["link_D"] == ("link", str(tmp_path / "D"))
    assert snap["D"] == ("kind", stat.S_IFDIR)
