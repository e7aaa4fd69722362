"""Is a participant's fitted VT equivalent to the hidden VT that played their seat?
(docs/lab/fit-vt.md, issue "From a study's recordings to a CP for each participant").

For every synthetic participant of a pilot (``pilot.json`` holds the hidden VTs) and its
``study analyse`` (or ``fit-vt``) output, the recorded group is played again in
simulation: the participant's seat by (a) the hidden VT, (b) the fitted VT (``vt.json``
with its fitted signature) and (c) the toolkit's old default, VT4's parameters with the
fitted signature; the other seats by the VTs that played or model them (the other
participants' hidden VTs, VT4 for the CP seat, the VT seats' own). Arms (b) and (c) are
compared with (a) on the same trial seeds, ``--blocks`` blocks of 60 trials of 60 s,
graph as recorded (complete): the paper's five metrics of the seat against its
neighbours, two one-sided tests at +-0.2 sd of the hidden VT (the assessment's
criterion)::

    python examples/vt_fit_equivalence.py PILOT_REC ANALYSIS --blocks 10 --seed 130000000

The seeds must be ones no fit or choice used (reporting seeds). Prints a Markdown table.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    from cyberplayer.evaluation.validation import PAPER_METRICS

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("pilot", type=Path, help="the pilot's recordings (with pilot.json)")
    ap.add_argument("analysis", type=Path, help="study analyse --out (participants/<id>/)")
    ap.add_argument("--blocks", type=int, default=10)
    ap.add_argument("--seed", type=int, default=130_000_000)
    ap.add_argument("--margin", type=float, default=0.2)
    ap.add_argument("--json", type=Path, help="also write every figure here")
    ap.add_argument("--workers", type=int, default=1, help="participants at once (processes)")
    ap.add_argument("--participants", help="comma-separated ids (default: every one)")
    args = ap.parse_args(argv)

    pilot = json.loads((args.pilot / "pilot.json").read_text())
    seats_of_room: dict[str, list[dict]] = {}
    for p in pilot["participants"]:
        seats_of_room.setdefault(p["room"], []).append(p)
    meta0 = json.loads((args.pilot / pilot["participants"][0]["room"] / "meta.json").read_text())
    agents = meta0["agents"]
    out: dict[str, dict] = {}
    lines: list[str] = [
        "| participant | arm | verdict (largest bound) | " + " | ".join(PAPER_METRICS) + " |",
        "| --- | --- | --- | " + " | ".join("---" for _ in PAPER_METRICS) + " |",
    ]
    wanted = set(args.participants.split(",")) if args.participants else None
    jobs = [
        (p, seats_of_room, agents, args)
        for p in pilot["participants"]
        if wanted is None or p["participant"] in wanted
    ]
    if args.workers > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(args.workers, mp_context=mp.get_context("spawn")) as pool:
            results = list(pool.map(_participant, jobs))
    else:
        results = [_participant(j) for j in jobs]
    for pid, doc, rows in results:
        out[pid] = doc
        lines += rows
    print("\n".join(lines))
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    return 0


def _participant(job: tuple) -> tuple[str, dict, list[str]]:
    """The three arms of one participant: (id, figures, table rows)."""
    from cyberplayer.analysis.metrics import trial_metrics
    from cyberplayer.analysis.stats import equivalence_test
    from cyberplayer.evaluation.assessment import _usable
    from cyberplayer.evaluation.validation import PAPER_METRICS, _table
    from cyberplayer.game.fitted_vt import load_vt
    from cyberplayer.game.optimal_control import VTParams
    from cyberplayer.game.presets import paper_vt
    from cyberplayer.game.simulation import simulate

    p, seats_of_room, agents, args = job
    rows: list[str] = []
    pid, seat = p["participant"], int(p["seat"])
    hidden = replace(paper_vt(4), name=f"{pid}-hidden", params=VTParams(**p["vt"]["params"]))
    base = []
    for i, a in enumerate(agents):
        if a.get("kind") == "human":
            q = next(q for q in seats_of_room[p["room"]] if int(q["seat"]) == i)
            base.append(
                replace(paper_vt(4), name=q["participant"], params=VTParams(**q["vt"]["params"]))
            )
        elif a.get("kind") == "vt" and a.get("vt"):
            base.append(paper_vt(int(str(a["vt"].get("name", "VT4"))[2:] or 4)))
        else:  # the CP seat: the VT it emulates
            base.append(paper_vt(4))
    fitted = load_vt(args.analysis / "participants" / pid / "vt.json")
    arms = {
        "hidden": hidden,
        "fitted": replace(fitted, name=f"{pid}-fitted"),
        "VT4 default": replace(fitted, name=f"{pid}-VT4", params=paper_vt(4).params),
    }
    tables: dict[str, list] = {k: [] for k in arms}
    for b in range(args.blocks):
        for arm, vt in arms.items():
            members = list(base)
            members[seat] = vt
            res = simulate(
                members,
                duration_s=60.0,
                n_trials=60,
                topology="complete",
                seed=args.seed + 60 * b,
            )
            others = np.delete(res.x, seat, axis=1)
            tables[arm].append(
                _table(
                    trial_metrics(
                        res.x[:, seat],
                        res.v[:, seat],
                        res.neighbour_mean(seat),
                        others,
                        res.v[:, seat],
                    )
                )
            )
    pooled = {
        arm: {k: np.concatenate([t[k] for t in ts]) for k in ts[0]} for arm, ts in tables.items()
    }
    doc = {"hidden": p["vt"]["params"], "fitted": fitted.params.as_dict(), "arms": {}}
    for arm in ("fitted", "VT4 default"):
        m = _usable({"cp": pooled[arm], "target": pooled["hidden"]})
        eq = {k: equivalence_test(m["cp"][k], m["target"][k], args.margin) for k in PAPER_METRICS}
        bound = max(max(abs(e.ci90_sd[0]), abs(e.ci90_sd[1])) for e in eq.values())
        ok = all(e.equivalent for e in eq.values())
        doc["arms"][arm] = {
            "equivalent": ok,
            "largest_bound": bound,
            "n_trials": int(m["cp"]["rms"].size),
            **{k: e.as_dict() for k, e in eq.items()},
        }
        cells = [
            f"{e.diff_sd:+.2f} [{e.ci90_sd[0]:+.2f}, {e.ci90_sd[1]:+.2f}]"
            + ("" if e.equivalent else "*")
            for e in eq.values()
        ]
        word = "**equivalent**" if ok else "not equivalent"
        rows.append(f"| {pid} | {arm} | {word} ({bound:.2f}) | " + " | ".join(cells) + " |")
        print(rows[-1], flush=True)
    return pid, doc, rows


if __name__ == "__main__":
    raise SystemExit(main())
