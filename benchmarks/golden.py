"""Golden check: the same commands with the same seeds give byte-identical results.

Runs a fixed set of commands (simulate, validate in both modes, train with both presets,
signature fit, a live-game session) and prints the SHA-256 of every result file that
must not change when the code is reorganised: ``trajectories.csv``, ``metrics.csv``,
``training.csv``, the trained weights (hashed tensor by tensor, since ``model.pt`` also
stores wall times) and the live game's positions.

    python benchmarks/golden.py --write benchmarks/golden.json   # before a change
    python benchmarks/golden.py --check benchmarks/golden.json   # after: exit 1 on a change

Hashes are of floating-point results, so they are specific to one machine kind;
``--check`` on another machine may differ without a bug. ``golden.json`` was written on
the machine of the earlier sessions (its CPU kind was not recorded); ``golden-avx2.json``
on an AMD EPYC with AVX2 and no AVX-512, from the same code (commit 4ab96ea). There the
trained weights, the default training curve and the signature fits differ from
``golden.json`` (floating-point kernels chosen per CPU), while simulations, validations
and the live game are identical. Check against the file of your machine's kind.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: name -> (command line after ``cyberplayer``, files to hash inside --out)
COMMANDS: dict[str, tuple[list[str], list[str]]] = {
    "simulate_validation": (
        ["simulate", "--group", "validation", "--trials", "3", "--duration", "15", "--seed", "3"],
        ["trajectories.csv"],
    ),
    "simulate_er_all": (
        "simulate --group all --topology erdos-renyi --p 0.5 --trials 2 --duration 20 "
        "--seed 11 --role leader".split(),
        ["trajectories.csv"],
    ),
    "validate_shadow": (
        ["validate", "--trials", "8", "--duration", "20", "--seed", "5"],
        ["metrics.csv"],
    ),
    "validate_closed_loop": (
        ["validate", "--trials", "6", "--duration", "15", "--seed", "7", "--mode", "closed_loop"],
        ["metrics.csv"],
    ),
    # The Q-learning preset called `default` before 0.2 (renamed: its hashes are the same).
    "train_dqn_signature": (
        [
            "train",
            "--preset",
            "dqn_signature",
            "--max-trials",
            "12",
            "--seed",
            "2",
            "--no-progress",
        ],
        ["training.csv", "model.pt"],
    ),
    "train_paper": (
        ["train", "--preset", "paper", "--max-trials", "8", "--seed", "4", "--no-progress"],
        ["training.csv", "model.pt"],
    ),
}


def _weights_hash(path: Path) -> str:
    import torch

    blob = torch.load(path, map_location="cpu", weights_only=True)
    state = blob.get("state_dict", blob)
    h = hashlib.sha256()
    for key in sorted(state):
        value = state[key]
        if hasattr(value, "numpy"):
            h.update(key.encode())
            h.update(value.detach().cpu().numpy().tobytes())
    return h.hexdigest()


#: Columns of a CSV that hold wall-clock figures, not results.
_TIMING_COLUMNS = ("steps_per_s", "wall_s")


def _csv_hash(path: Path) -> str:
    """SHA-256 of a CSV without its timing columns (``training.csv``)."""
    lines = path.read_text(encoding="utf-8").splitlines()
    header = lines[0].split(",")
    keep = [i for i, c in enumerate(header) if c not in _TIMING_COLUMNS]
    h = hashlib.sha256()
    for line in lines:
        cells = line.split(",")
        h.update((",".join(cells[i] for i in keep) + "\n").encode())
    return h.hexdigest()


def _file_hash(path: Path) -> str:
    if path.suffix == ".pt":
        return _weights_hash(path)
    if path.name == "training.csv":
        return _csv_hash(path)
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _live_hash() -> str:
    """States of a live room (2 humans replayed, 1 CP, 1 VT) over 300 ticks.

    Hashed as the live recording writes them (``%.7g``, as ``trajectories.csv``): the VT's
    float64 state may move by one unit in the last place when the order of its floating-
    point operations changes, which no written result shows.
    """
    import numpy as np

    import cyberplayer
    from cyberplayer.app.live.game import LiveConfig, LiveGame

    policy = cyberplayer.load_policy(cyberplayer.pretrained_policy_path())
    game = LiveGame(
        LiveConfig(humans=2, cp=1, vt=1, topology="complete", duration_s=12.0, seed=9), policy
    )
    game.set_connected(0, True)
    game.set_connected(1, True)
    h = hashlib.sha256()
    for k in range(300):
        game.set_input(0, 0.3 * np.sin(0.05 * k))
        if k == 150:
            game.set_connected(1, False)  # a VT takes over seat 1
        elif k < 150:
            game.set_input(1, 0.2 * np.cos(0.07 * k))
        if game.done:
            game.new_trial()
        game.step()
        h.update(",".join(np.char.mod("%.7g", np.concatenate([game.x, game.v]))).encode())
    return h.hexdigest()


def _signature_fit_hash(tmp: Path, *extra: str) -> str | None:
    data = ROOT.parent / "shared" / "reference-data" / "mirrorgame" / "reference2.mat"
    if not data.is_file():
        return None
    out = tmp / "sig.npz"
    _run(["signature", "fit", f"{data}@1", "--out", str(out), "--seed", "0", "--force", *extra])
    import numpy as np

    with np.load(out, allow_pickle=False) as z:
        h = hashlib.sha256()
        for key in sorted(z.files):
            h.update(key.encode())
            h.update(np.ascontiguousarray(z[key]).tobytes())
        return h.hexdigest()


def _run(argv: list[str]) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "cyberplayer", *argv], capture_output=True, text=True, cwd=ROOT
    )
    if proc.returncode != 0:
        raise SystemExit(f"cyberplayer {' '.join(argv)} failed:\n{proc.stderr}")


def compute() -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for name, (argv, files) in COMMANDS.items():
            t0 = time.perf_counter()
            _run([*argv, "--out", str(tmp / name)])
            for f in files:
                out[f"{name}/{f}"] = _file_hash(tmp / name / f)
            print(f"{name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        # The plain fit (as before spectral equalisation existed) and the default one.
        out["signature_fit/reference2@1"] = _signature_fit_hash(tmp, "--no-equalise")
        out["signature_fit_equalised/reference2@1"] = _signature_fit_hash(tmp)
    out["live/positions"] = _live_hash()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--write", type=Path, help="write the hashes to this JSON file")
    g.add_argument("--check", type=Path, help="compare with the hashes in this JSON file")
    args = ap.parse_args()
    got = compute()
    if args.write:
        args.write.write_text(json.dumps(got, indent=2) + "\n", encoding="utf-8")
        print(f"wrote {len(got)} hashes to {args.write}")
        return 0
    want = json.loads(args.check.read_text(encoding="utf-8"))
    bad = [k for k in want if want[k] is not None and got.get(k) not in (None, want[k])]
    for k in want:
        status = "skipped" if got.get(k) is None else ("CHANGED" if k in bad else "identical")
        print(f"golden {k}: {status}")
    print(f"golden: {len(want) - len(bad)} of {len(want)} identical")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
