"""Bad input to every command: one line ``error: ...``, exit status 2, nothing written.

One table per command; each case names the arguments and words of the expected message.
Files the cases need (``{tmp}`` in an argument) are made by :func:`_files`. Each case runs
the command in-process with ``--out`` inside a fresh folder, then checks that folder holds
nothing at all (no output, no hidden ``.partial`` leftovers).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest


def _files(tmp: Path) -> None:
    (tmp / "afile").write_text("x")
    (tmp / "empty.npy").write_bytes(b"")
    with open(tmp / "big.npy", "wb") as f:  # a header promising 100000 x 100000 doubles
        np.lib.format.write_array_header_1_0(
            f, {"descr": "<f8", "fortran_order": False, "shape": (100_000, 100_000)}
        )
    (tmp / "ring3.csv").write_text("0,1,1\n1,0,1\n1,1,0\n")
    (tmp / "model.csv").write_text("t,x\n0,0\n0.03,0.1\n")
    (tmp / "model.pt").write_bytes(b"PK\x03\x04 not really a zip")
    rows = "".join(f"{i * 1e6},{0.3 * math.sin(i):.4f}\n" for i in range(200))
    (tmp / "slow.csv").write_text("t,x\n" + rows)
    (tmp / "long.csv").write_text("t,x\n0," + "1" * 200_000 + "\n0.03,0.1\n")
    t = np.arange(2000) * 0.03
    (tmp / "rec.csv").write_text(
        "t,x\n" + "".join(f"{a:.2f},{0.3 * np.sin(2 * a):.4f}\n" for a in t)
    )
    (tmp / "nan.csv").write_text("t,x\n" + "".join(f"{i * 0.03},nan\n" for i in range(50)))
    grid = '[grid]\nseeds = [0]\ntargets = ["builtin"]\n'
    (tmp / "sweep.toml").write_text(grid + "[assess]\nblocks = 1\n")
    (tmp / "sweep_key.toml").write_text(grid + "[assess]\nblocks = 1\nbatches = 3\n")
    (tmp / "sweep_empty.toml").write_text("[grid]\nseeds = []\ntargets = ['builtin']\n[assess]\n")
    (tmp / "sweep_file.toml").write_text(
        f"[grid]\nseeds = [0]\ntargets = ['{tmp}/missing.mat@1']\n[assess]\n"
    )


SIMULATE = [
    (["--duration", "1e12"], "needs about"),
    (["--trials", "10000000"], "needs about"),
    (["--duration", "-1"], "--duration"),
    (["--duration", "nan"], "--duration"),
    (["--duration", "1e-300"], "at least one step"),
    (["--duration", "0.01"], "at least one step"),
    (["--duration", "١٠"], "not a number"),
    (["--trials", "٣"], "not a whole number"),
    (["--members", "4*²"], "positive integer"),
    (["--members", "4*99999999999999999999"], "below 10**9"),
    (["--members", "VT²,4"], "unknown virtual trainer"),
    (["--config", "/dev/zero"], "not a regular file"),
    (["--trials", "0"], "--trials"),
    (["--seed", "-1"], "--seed"),
    (["--members", "99"], "99"),
    (["--topology", "moebius"], "moebius"),
    (["--topology", "custom"], "adjacency"),
    (["--topology", "custom", "--adjacency", "{tmp}/empty.npy"], "empty"),
    (["--topology", "custom", "--adjacency", "{tmp}/big.npy"], "big.npy"),
    (["--topology", "custom", "--adjacency", "{tmp}/ring3.csv"], "3"),
    (["--role", "dancer"], "dancer"),
    (["--signature", "VT4={tmp}/nan.csv"], "nan.csv"),
    (["--signature", "VT4={tmp}/long.csv"], "line 2 is not a CSV row"),
    (["--signature", "VT4={tmp}/slow.csv"], "needs about"),
    (["--signature", "VT9={tmp}/nan.csv"], "VT9"),
    (["--signature", "#9={tmp}/nan.csv"], "member '#9' is not in the group of 4"),
    (["--signature", "VT1={tmp}/nan.csv"], "VT1 is not in the group"),
    (["--matlab-signatures", "{tmp}/nowhere"], "not found"),
]

TRAIN = [
    (["--set", "bogus=1"], "bogus"),
    (["--set", "group_signatures=#4={tmp}/nan.csv"], "#4 is not a neighbour"),
    (["--set", "checkpoint_every=0"], "checkpoint_every"),
    (["--set", "imitation_trials=-2"], "imitation_trials"),
    (["--set", "mode=sideways"], "unknown mode"),
    (["--preset", "paper", "--set", "imitation_lead=3"], "need imitation"),
    (["--preset", "closed_loop", "--set", "target_lead=3"], "target_lead must be 0"),
    (["--preset", "nonsense"], "unknown training preset"),
    (["--seed", "-1"], "--seed"),
    (["--max-trials", "0"], "--max-trials"),
]

VALIDATE = [
    (["--model", "{tmp}/missing.pt"], "not found"),
    (["--observer", "--trials", "4", "--duration", "12"], "observer test needs at least 10"),
    (["--model", "{tmp}/model.csv"], "not a readable model file"),
    (["--model", "{tmp}/model.pt"], "not a readable model file"),
    (["--trials", "1"], "at least 2 trials"),
    (["--trials", "10000000"], "needs about"),
    (["--duration", "5"], "too short"),
    (["--mode", "open"], "invalid choice"),
    (["--epsilon", "2"], "epsilon"),
    (["--random-actions", "big"], "invalid choice: 'big'"),
    (["--max-neighbours", "4"], "N = 3"),
    (["--seed", "-5"], "--seed"),
]

ASSESS = [
    (["--model", "{tmp}/missing.pt"], "not found"),
    (["--observer", "2"], "observer_blocks must be in 0..1"),
    (["--observer", "--trials", "4", "--duration", "12"], "observer test needs at least 10"),
    (["--model", "{tmp}/model.csv"], "not a readable model file"),
    (["--margin", "0"], "must be a positive number"),
    (["--blocks", "0"], "--blocks"),
    (["--modes", "shadow,upside_down"], "unknown mode 'upside_down'"),
    (["--modes", "shadow,shadow"], "given twice"),
    (["--random-actions", "scaled"], "invalid choice: 'scaled'"),
    (["--max-neighbours", "2"], "not 2"),
    (["--address", "127.0.0.1:1"], "cannot reach 127.0.0.1:1"),
    (["--address", "http://x:1"], "expected auto"),
]

EMULATE = [
    (["{tmp}/rec.csv", "--set", "bogus=1"], "bogus"),
    (["{tmp}/rec.csv", "--set", "max_neighbours=0"], "max_neighbours"),  # before fitting
    (["{tmp}/rec.csv", "--set", "target_signature=x.npz"], "emulate fits the signature itself"),
    (["{tmp}/rec.csv", "--select", "best"], "invalid choice"),
    (["{tmp}/rec.csv", "--resume"], "nothing to resume"),
    (["{tmp}/nan.csv"], "nan.csv"),
    (["{tmp}/missing.csv"], "missing.csv"),
    (["{tmp}/long.csv"], "line 2 is not a CSV row"),
]

SWEEP = [  # nothing starts: the spec, the folder and the address are checked first
    (["{tmp}/sweep_key.toml"], "unknown key 'assess.batches'"),
    (["{tmp}/sweep_empty.toml"], "the grid is empty: grid.seeds has no entry"),
    (["{tmp}/sweep_file.toml"], "missing.mat' not found"),
    (["{tmp}/missing.toml"], "not found"),
    (["{tmp}/sweep.toml", "--address", "127.0.0.1:1"], "cannot reach 127.0.0.1:1"),
    (["{tmp}/sweep.toml", "--address", "nowhere"], "expected auto"),
    (["{tmp}/sweep.toml", "--resume"], "nothing to resume"),
    (["{tmp}/sweep.toml", "--workers", "0"], "--workers"),
]

SIGNATURE_FIT = [
    (["{tmp}/missing.csv"], "missing.csv"),
    (["{tmp}/long.csv"], "line 2 is not a CSV row"),
    (["{tmp}/slow.csv"], "needs about"),
    (["{tmp}/nan.csv"], "nan.csv"),
]

OUTPUT_PATHS = [
    (["simulate", "--duration", "1", "--out", "{tmp}/afile/sub"], "cannot create"),
    (["simulate", "--duration", "1", "--out", "/proc/cyberplayer-test"], "cannot write in"),
    (["validate", "--trials", "2", "--duration", "10", "--out", "/proc/x"], "cannot write in"),
    (["train", "--out", "/proc/cyberplayer-test"], "cannot"),
    (["train", "--tensorboard", "/proc/tb", "--out", "{tmp}/out"], "cannot write in"),
    (["train", "--tensorboard", "{tmp}/afile/tb", "--out", "{tmp}/out"], "cannot write in"),
    (["train", "--set", "target_signature={tmp}/missing.npz", "--out", "{tmp}/out"], "not found"),
]


def _run(cli, tmp_path: Path, argv: list[str], words: str) -> None:  # type: ignore[no-untyped-def]
    _files(tmp_path)
    before = set(tmp_path.iterdir())
    args = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    r = cli(*args)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (args, r.stderr)
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert words in lines[0], (words, lines[0])
    assert "Traceback" not in r.stderr
    assert set(tmp_path.iterdir()) == before, "files left behind"


def _case(command: list[str], table: list[tuple[list[str], str]], out: bool = True):  # type: ignore[no-untyped-def]
    return [
        pytest.param(
            [*command, *args, *(["--out", "{tmp}/out"] if out else [])],
            words,
            id=f"{command[-1]}:{' '.join(args)[:60]}",
        )
        for args, words in table
    ]


CASES = [
    *_case(["simulate"], SIMULATE),
    *_case(["train"], TRAIN),
    *_case(["validate"], VALIDATE),
    *_case(["assess", "--blocks", "1"], ASSESS),
    *_case(["emulate"], EMULATE),
    *_case(["sweep"], SWEEP),
    *_case(
        ["signature", "fit"],
        [([*a[:1], "--out", "{tmp}/s.npz"], w) for a, w in SIGNATURE_FIT],
        out=False,
    ),
    *[pytest.param(a, w, id=f"out:{' '.join(a[:1] + a[-1:])}") for a, w in OUTPUT_PATHS],
]


@pytest.mark.parametrize(("argv", "words"), CASES)
def test_bad_input_is_one_line_exit_2_and_writes_nothing(cli, tmp_path, argv, words) -> None:
    _run(cli, tmp_path, argv, words)


@pytest.fixture(scope="module")
def fitted(tmp_path_factory, cli) -> dict[str, np.ndarray]:  # type: ignore[no-untyped-def]
    tmp = tmp_path_factory.mktemp("fit")
    _files(tmp)
    assert cli("signature", "fit", tmp / "rec.csv", "--out", tmp / "s.npz").returncode == 0
    with np.load(tmp / "s.npz", allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.parametrize(
    ("change", "words"),
    [
        ({"filter_cutoff": 0.0}, "filter cutoff must be a fraction of Nyquist"),
        ({"filter_cutoff": float("nan")}, "filter cutoff"),
        ({"filter_order": 99}, "filter order must be a whole number in 1..12"),
        ({"filter_padlen": -5}, "filter padlen"),
        ({"position_scale": 1e300}, "position scale must be a number in (0, 1000]"),
        ({"codebook": np.zeros((60, 100_000))}, "codebook must have shape"),
        ({"transition": np.full((4, 4), np.nan)}, "transition matrix"),
        ({"filter_order": 2.7}, "'filter_order' must be one int, got 2.7"),
        ({"filter_order": np.array([2, 3])}, "an array of shape (2,)"),
        ({"position_scale": "big"}, "'position_scale' must be one float"),
        ({"position_scale": 0.1 + 1j}, "'position_scale' must be one float"),
        ({"format_version": np.array([1, 2])}, "'format_version' must be one int"),
        ({"name": np.array(["a", "b"])}, "'name' must be one str"),
    ],
    ids=lambda v: str(v)[:30],
)
def test_a_corrupted_signature_file_is_refused(cli, tmp_path, fitted, change, words) -> None:
    bad = tmp_path / "bad.npz"
    np.savez(bad, **{**fitted, **{k: np.asarray(v) for k, v in change.items()}})
    _run(
        cli,
        tmp_path,
        [
            "validate",
            "--signature",
            f"VT4={bad}",
            "--trials",
            "2",
            "--duration",
            "10",
            "--out",
            "{tmp}/out",
        ],
        words,
    )
