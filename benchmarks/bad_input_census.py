"""Census of bad input: every case of ``tests/test_bad_input.py`` and more, each run as the
real installed command under a 4 GiB address-space cap and a time limit, classified as

* clean: exit status 2 and one line ``error: ...`` on stderr;
* traceback: a Python traceback on stderr;
* timeout: still running at the limit;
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
import resource
import subprocess
import sys
import tempfile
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
    (["train", "--set", "imitation_extrapolation=7"], True),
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
    (["serve", "--humans", "100000"], False),
    (["serve", "--humans", "-1"], False),
    (["serve", "--duration", "0"], False),
    (["serve", "--model", "{tmp}/model.csv"], False),
    (["serve", "--port", "70000"], False),
]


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
            else:
                T._files(tmp)
            before = set(tmp.rglob("*"))
            snap = S.snapshot(tmp)
            args = [x.replace("{tmp}", str(tmp)) for x in argv]
            try:
                r = subprocess.run(
                    [str(exe), *args],
                    capture_output=True,
                    text=True,
                    timeout=a.timeout,
                    preexec_fn=_limit,
                )
                lines = r.stderr.strip().splitlines()
                if "Traceback" in r.stderr:
                    kind = "traceback"
                elif r.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "):
                    kind = "clean"
                elif r.returncode == 0:
                    kind = "accepted"
                else:
                    kind = "other"
            except subprocess.TimeoutExpired:
                kind = "timeout"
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
