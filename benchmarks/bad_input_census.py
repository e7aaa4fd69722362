"""Census of bad input: every case of ``tests/test_bad_input.py`` and more, each run as the
real installed command under a 4 GiB address-space cap and a time limit, classified as

* clean: exit status 2 and one line ``error: ...`` on stderr;
* traceback: a Python traceback on stderr;
* timeout: still running at the limit (then stopped as ``timeout`` stops a command:
  SIGTERM, SIGKILL 20 s later, so that "files left" counts what its clean-up left);
* accepted: exit status 0;
* other: any other exit status without a traceback;

and whether any file was left in the case's folder. The data-loss cases of
``tests/test_inputs_sacred.py`` (an ``--out`` that is, holds or lies inside an input, a
special file, ``--force`` over an earlier run with a bad option) run in a folder of inputs
and earlier runs and also count ``inputs_changed``: any path, file kind or byte of that
folder different afterwards. Prints one table row per command (``COMMAND (inputs)`` for
the data-loss class) and ``name: value`` lines::

    python benchmarks/bad_input_census.py [--timeout 60] [--only inputs]
"""

from __future__ import annotations

import argparse
import io
import resource
import subprocess
import sys
import tempfile
import zipfile
from collections import Counter, defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

import test_bad_input as T  # noqa: E402
import test_inputs_sacred as S  # noqa: E402

#: More cases beyond the test tables: (command, arguments, uses --out).
EXTRA: list[tuple[list[str], bool]] = [
    (["simulate", "--duration", "inf"], True),
    (["simulate", "--trials", "-3"], True),
    (["simulate", "--p", "2", "--topology", "erdos_renyi"], True),
    (["simulate", "--centre", "9", "--topology", "star"], True),
    (["simulate", "--plot-trial", "5"], True),
    (["train", "--set", "hidden=(0,)"], True),
    (["train", "--set", "reward_weights=1"], True),
    (["train", "--set", "lr=-1"], True),
    (["train", "--set", "imitation_extrapolation=201"], True),  # in range (7) is a training
    (["train", "--set", "imitation_signature_gain=nan"], True),
    (["train", "--resume"], True),
    (["validate", "--epsilon", "nan"], True),
    (["validate", "--duration", "1e12"], True),
    (["validate", "--members", "1"], True),
    (["assess", "--blocks", "1", "--margin", "nan"], True),
    (["assess", "--blocks", "1", "--workers", "0"], True),
    (["assess", "--blocks", "1", "--trials", "1"], True),
    (["assess", "--blocks", "1", "--modes", ","], True),
    (["emulate", "{tmp}/empty.npy"], True),
    (["emulate", "{tmp}/nan.csv", "--set", "bogus=1"], True),
    (["signature", "fit", "{tmp}/empty.npy", "--out", "{tmp}/s.npz"], False),
    (["signature", "fit", "{tmp}/nan.csv", "--states", "0", "--out", "{tmp}/s.npz"], False),
    (["signature", "compare", "{tmp}/nan.csv", "{tmp}/slow.csv"], False),
    # found by tests/test_properties.py: k-means takes seeds below 2**32 only
    (
        [
            "signature",
            "fit",
            "{tmp}/slow.csv",
            "--seed",
            "99999999999999999999",
            "--out",
            "{tmp}/s.npz",
        ],
        False,
    ),
    (["serve", "--humans", "100000"], False),
    (["serve", "--humans", "-1"], False),
    (["serve", "--duration", "0"], False),
    (["serve", "--model", "{tmp}/model.csv"], False),
    (["serve", "--port", "70000"], False),
]


_BIG_GROUP = ["--set", "group=VT1*60,VT4", "--set", "max_neighbours=60"]

#: Classes of issue #29's second round, each a row ``COMMAND [class]``: inputs that scale
#: (memory estimates, grid and plan bounds), hang, or hide in a file's fields. Their files
#: are made by :func:`_limit_files`.
LIMITS: list[tuple[str, list[str]]] = [
    ("memory", ["train", "--set", "buffer_size=10000000", "--set", "max_neighbours=256"]),
    ("memory", ["signature", "fit", "{tmp}/rec.csv", "--states", "1000000"]),
    ("npy headers", ["validate", "--signature", "VT4={tmp}/bomb.npz"]),
    ("npy headers", ["validate", "--signature", "VT4={tmp}/objects.npz"]),
    ("hangs", ["signature", "fit", "{tmp}/ms.csv"]),
    ("hangs", ["emulate", "{tmp}/still.csv", "--quick"]),
    ("hangs", ["train", "--preset", "dqn_signature", "--set", "mode=shadow", *_BIG_GROUP]),
    ("exit status", ["simulate", "--signature", "VT4={tmp}/v308.csv", "--duration", "5"]),
    ("exit status", ["simulate", "--signature", "VT4={tmp}/cpx.mat@0", "--duration", "5"]),
    ("exit status", ["signature", "compare", "{tmp}/s.npz", "{tmp}/rec.csv", "--duration", "0.5"]),
    ("exit status", ["train", "--config", "{tmp}/nested.toml"]),
    ("exit status", ["assess", "--blocks", "1", "--address", "ray://127.0.0.1:1"]),
    ("spec scaling", ["sweep", "{tmp}/seeds.toml"]),
    ("spec scaling", ["serve", "--protocol", "{tmp}/repeat.toml", "--record", "{tmp}/r"]),
    ("spec scaling", ["serve", "--protocol", "{tmp}/twice.toml", "--record", "{tmp}/r"]),
]


def _limit_files(tmp: Path) -> None:
    """The files of :data:`LIMITS` (beside :func:`test_bad_input._files`')."""
    import numpy as np
    import scipy.io

    T._files(tmp)
    t = np.arange(2000) * 0.03
    x = 0.3 * np.sin(2 * t)
    (tmp / "ms.csv").write_text("t,x\n" + "".join(f"{30 * k},{a:.4f}\n" for k, a in enumerate(x)))
    (tmp / "still.csv").write_text("t,x\n" + "".join(f"{a:.2f},0.1\n" for a in t))
    (tmp / "v308.csv").write_text(
        "t,x,v\n" + "".join(f"{a:.2f},{b:.4f},1e308\n" for a, b in zip(t, x, strict=True))
    )
    rec = np.zeros(1, dtype=[("x", "O"), ("v", "O")])
    rec[0]["x"] = rec[0]["v"] = x[:500] + 0.01j
    scipy.io.savemat(tmp / "cpx.mat", {"cpx": rec})
    (tmp / "nested.toml").write_text("[set]\nhidden = [[8, 8]]\n")
    seeds = ", ".join(map(str, range(500_000)))
    (tmp / "seeds.toml").write_text(f"[grid]\nseeds = [{seeds}]\ntargets = ['builtin']\n[assess]\n")
    room = '[[rooms]]\nname = "{}"\nparticipants = ["{}"]\n'
    rest = (
        '[[seats]]\nkind = "human"\n[[seats]]\nkind = "vt"\npreset = 4\n[[blocks]]\n'
        'repeat = {}\nconditions = [{{topology = "complete", duration = 1.2}}]\n'
    )
    (tmp / "repeat.toml").write_text(room.format("a", "P1") + rest.format(3_000_000))
    (tmp / "twice.toml").write_text(
        room.format("a", "P1") + room.format("b", "P1") + rest.format(1)
    )
    # A fitted signature (the generator's own), and two tampered copies of it.
    from cyberplayer.game.signature.fit import fit_signature, read_recordings

    fit_signature(read_recordings(tmp / "rec.csv"), n_states=3, n_codewords=4).signature.save(
        tmp / "s.npz"
    )
    with np.load(tmp / "s.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    for name, descr, shape in (("bomb", "<f8", (100_000, 100_000)), ("objects", "|O", (3,))):
        with zipfile.ZipFile(tmp / f"{name}.npz", "w") as zf:
            for k, a in arrays.items():
                buf = io.BytesIO()
                if k == "transition":
                    header = {"descr": descr, "fortran_order": False, "shape": shape}
                    np.lib.format.write_array_header_1_0(buf, header)
                else:
                    np.lib.format.write_array(buf, a, allow_pickle=False)
                zf.writestr(f"{k}.npy", buf.getvalue())


def _cases() -> list[tuple[str, list[str], bool]]:
    """(row of the table, arguments, a data-loss case)."""
    out = []
    for param in T.CASES:
        argv = list(param.values[0])
        out.append((argv[0], argv, False))
    for argv, with_out in EXTRA:
        out.append((argv[0], [*argv, *(["--out", "{tmp}/out"] if with_out else [])], False))
    for argv, _ in S.DATA_LOSS:
        out.append((f"{argv[0]} (inputs)", list(argv), True))
    for kind, argv in LIMITS:
        tail = [] if argv[0] == "serve" else ["--out", "{tmp}/out"]  # serve: --record
        out.append((f"{argv[0]} [{kind}]", [*argv, *tail], False))
    return out


def _limit() -> None:  # in the child: 4 GiB of address space
    resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument(
        "--only",
        default="",
        metavar="TEXT",
        help="run only the rows whose name holds TEXT (a quick slice, e.g. 'inputs')",
    )
    a = ap.parse_args()
    exe = Path(sys.executable).with_name("cyberplayer")
    rows: dict[str, Counter[str]] = defaultdict(Counter)
    bad: list[str] = []
    for command, argv, sacred in _cases():
        if a.only not in command:
            continue
        with tempfile.TemporaryDirectory() as d:
            tmp = Path(d)
            if sacred:
                S._tree(tmp)
            elif "[" in command:
                _limit_files(tmp)
            else:
                T._files(tmp)
            before = set(tmp.rglob("*"))
            snap = S.snapshot(tmp)
            args = [x.replace("{tmp}", str(tmp)) for x in argv]
            proc = subprocess.Popen(
                [str(exe), *args],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                preexec_fn=_limit,
            )
            try:
                _, err = proc.communicate(timeout=a.timeout)
                lines = err.strip().splitlines()
                if "Traceback" in err:
                    kind = "traceback"
                elif proc.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "):
                    kind = "clean"
                elif proc.returncode == 0:
                    kind = "accepted"
                else:
                    kind = "other"
            except subprocess.TimeoutExpired:
                # as `timeout` does: SIGTERM first (the command cleans up), SIGKILL after 20 s
                kind = "timeout"
                proc.terminate()
                try:
                    proc.communicate(timeout=20)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.communicate()
            left = set(tmp.rglob("*")) - before
            after = S.snapshot(tmp)
            changed = any(after.get(k) != v for k, v in snap.items())
        rows[command]["cases"] += 1
        rows[command][kind] += 1
        rows[command]["files_left"] += bool(left)
        rows[command]["inputs_changed"] += changed
        if kind != "clean" or left or changed:
            flags = (" +files" if left else "") + (" +inputs changed" if changed else "")
            bad.append(f"{kind}{flags}: cyberplayer {' '.join(argv)}")
    cols = (
        "cases",
        "clean",
        "traceback",
        "timeout",
        "accepted",
        "other",
        "files_left",
        "inputs_changed",
    )
    print("| command | " + " | ".join(cols) + " |")
    print("|" + " --- |" * (len(cols) + 1))
    total: Counter[str] = Counter()
    for command, c in rows.items():
        total.update(c)
        print(f"| {command} | " + " | ".join(str(c[k]) for k in cols) + " |")
    print("| **total** | " + " | ".join(str(total[k]) for k in cols) + " |")
    for line in bad:
        print("  " + line)
    for k in cols:
        print(f"bad_input_{k}: {total[k]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
