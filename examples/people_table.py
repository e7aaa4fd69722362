"""The table of all 18 mirror-game people (docs/lab/people.md): ``cyberplayer emulate`` for each
recording, then one row per person::

    python examples/people_table.py ../shared/reference-data/mirrorgame --out people [--jobs 2]

Each person's run goes to ``OUT/reference1-3`` etc. (``emulate --seed 0``; about 5 minutes
each on this machine). The script resumes: a finished person is read, not rerun; a
half-finished one continues with ``emulate --resume``. ``OUT/people.md`` and
``OUT/people.csv`` are rewritten (atomically) after every person.

Columns: the recording's velocity sd; the VT's parameters (VT4's: they are not fitted
yet); the CPs' action scale and anticipation lead; the closed-loop CP's signature gain
and the gains tried on its calibration blocks; per mode the share of blocks passing
the paper's gate, the largest |CI bound| of the five equivalence tests and the verdict
(the emulation criteria: gate in >= 60 % of blocks and all five equivalent within
+-0.2 sd); the velocity EMD of each CP against the person's VT.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

from cyberplayer.io.files import atomic_write_text, csv_text

FILES = ("reference1.mat", "reference2.mat")


def _run(folder: Path, name: str, index: int, out: Path) -> Path:
    """``cyberplayer emulate`` for one person, resumed if it was interrupted."""
    person = out / f"{Path(name).stem}-{index}"
    if (person / "meta.json").is_file() and "holds" in json.loads(
        (person / "meta.json").read_text()
    ):
        return person
    resume = ["--resume"] if (person / "signature.npz").is_file() else ["--force"]
    cmd = [
        sys.executable,
        "-m",
        "cyberplayer",
        "emulate",
        str(folder / name),
        "--index",
        str(index),
        "--out",
        str(person),
        "--seed",
        "0",
        "--no-progress",
        *resume,
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    (out / f"{person.name}.log").write_text(proc.stdout + proc.stderr)
    if proc.returncode != 0:
        print(
            f"{person.name}: emulate failed (exit {proc.returncode}): "
            f"{proc.stderr.strip().splitlines()[-1:]}",
            file=sys.stderr,
        )
    return person


def _row(person: Path, folder: Path) -> dict[str, Any] | None:
    import numpy as np

    from cyberplayer.game.signature.fit import read_recordings

    meta_path = person / "meta.json"
    if not meta_path.is_file():
        return None
    meta = json.loads(meta_path.read_text())
    if "holds" not in meta:
        return None
    stem, index = person.name.rsplit("-", 1)
    rec = read_recordings(folder / f"{stem}.mat", index=int(index))[0]
    assessed = json.loads((person / "assess" / "summary.json").read_text())
    train = json.loads((person / "train" / "meta.json").read_text())
    cl = json.loads((person / "closed_loop" / "meta.json").read_text())
    row: dict[str, Any] = {
        "recording": f"{stem}.mat@{index}",
        "velocity_sd": round(float(np.std(rec.velocity)), 3),
        "vt_params": "VT4's (omega 0.75, theta_p 0.8, theta_s 0.15)",
        "action_scale_shadow": train["actions"][-1] / 4,
        "action_scale_closed_loop": cl["actions"][-1] / 4,
        "lead": train.get("target_lead"),
        "closed_loop_gain": cl["config"]["imitation_signature_gain"],
        "gains_tried": " ".join(
            f"{c['gain']:g}" for c in (meta.get("closed_loop_gain") or {}).get("candidates", [])
        ),
    }
    for mode, s in assessed["modes"].items():
        bound = max(max(abs(b) for b in e["ci90_sd"]) for e in s["equivalence"].values())
        worst = max(
            s["equivalence"], key=lambda k: max(abs(b) for b in s["equivalence"][k]["ci90_sd"])
        )
        row[f"{mode}_gate"] = round(s["gate_pass_fraction"], 2)
        row[f"{mode}_max_ci"] = round(bound, 3)
        row[f"{mode}_worst"] = worst
        row[f"{mode}_equivalent"] = bool(s["all_equivalent"])
        row[f"{mode}_holds"] = bool(meta["holds"][mode])
    emd = meta["velocity_emd_to_vt"]
    row["emd_shadow_cp"] = round(emd["CP, shadow mode"], 4)
    row["emd_closed_loop_cp"] = round(emd["CP, closed loop"], 4)
    row["emd_person"] = round(emd["person (recording)"], 4)
    return row


def _markdown(rows: list[dict[str, Any]]) -> str:
    head = (
        "| recording | velocity sd | actions x (shadow / closed loop) | lead | closed-loop "
        "gain (tried) | shadow: gate, "
        "equivalent (largest CI bound) | closed loop: gate, equivalent (largest CI bound) "
        "| EMD to VT (shadow CP / closed-loop CP / person) |"
    )
    lines = [head, "| " + " | ".join(["---"] * 8) + " |"]
    for r in rows:

        def mode(m: str, r: dict[str, Any] = r) -> str:
            eq = "**yes**" if r[f"{m}_equivalent"] else "no"
            return f"{r[f'{m}_gate']:.0%}, {eq} ({r[f'{m}_max_ci']:.2f}, {r[f'{m}_worst']})"

        lines.append(
            f"| {r['recording']} | {r['velocity_sd']:.2f} | "
            f"{r['action_scale_shadow']:g} / {r['action_scale_closed_loop']:g} | "
            f"{r['lead']} | {r['closed_loop_gain']:g} ({r['gains_tried'] or 'given'}) | "
            f"{mode('shadow')} | {mode('closed_loop')} | "
            f"{r['emd_shadow_cp']:.3f} / {r['emd_closed_loop_cp']:.3f} / "
            f"{r['emd_person']:.3f} |"
        )
    n = len(rows)
    lines.append("")
    for m, label in (("shadow", "shadow mode"), ("closed_loop", "closed loop")):
        fast = [r for r in rows if r["recording"].startswith("reference1")]
        k, kf = (sum(r[f"{m}_holds"] for r in g) for g in (rows, fast))
        e, ef = (sum(r[f"{m}_equivalent"] for r in g) for g in (rows, fast))
        lines.append(
            f"- {label}: the emulation criteria hold for {k} of {n} people ({kf} of "
            f"{len(fast)} fast movers); all five metrics are equivalent for {e} of {n} "
            f"({ef} of {len(fast)} fast movers)."
        )
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path, help="folder with reference1.mat and reference2.mat")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--jobs", type=int, default=1, help="people emulated at once")
    ap.add_argument("--only", default=None, help="comma-separated names, e.g. reference1-3")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    todo = [(name, k) for name in FILES for k in range(9)]
    if args.only:
        keep = set(args.only.split(","))
        todo = [(n, k) for n, k in todo if f"{Path(n).stem}-{k}" in keep]

    def write() -> None:
        rows = [r for n, k in todo if (r := _row(args.out / f"{Path(n).stem}-{k}", args.folder))]
        if rows:
            atomic_write_text(args.out / "people.md", _markdown(rows))
            atomic_write_text(args.out / "people.csv", csv_text(rows, list(rows[0])))

    with ThreadPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for person in pool.map(lambda nk: _run(args.folder, nk[0], nk[1], args.out), todo):
            print(f"{person.name}: done", flush=True)
            write()
    write()
    print((args.out / "people.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
