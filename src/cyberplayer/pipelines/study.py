"""``cyberplayer study analyse``: a study's recordings, per participant, in one command.

For every participant of the recordings (``serve`` room folders, or ``pilot`` folders that
hold them), or those chosen:

1. the signature and the VT, fitted by ``fit-vt``'s own code path
   (:func:`cyberplayer.pipelines.vt_fitting.fit_participant`, same estimator, same
   outputs) into ``OUT/participants/<id>/``;
2. the paper's five metrics of each group trial the participant played, their recorded
   motion against the recorded mean of the dots they saw
   (:func:`cyberplayer.analysis.metrics.trial_metrics`), one row per trial in
   ``OUT/recorded_metrics.csv``;
3. a page per participant (``participants/<id>/report.md``: the VT with its intervals, the
   metrics per condition, one recorded trial as a figure) and ``OUT/report.md``, one row
   per participant, with ``study.json`` (the resolved options, the seed, the versions).

Every participant is read and checked before any fit starts; a refused or failed analysis
leaves no ``OUT``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cyberplayer.core.constants import DT
from cyberplayer.core.errors import CyberplayerError

#: The paper's five metrics, as ``recorded_metrics.csv`` names them (io/columns.METRICS).
FIVE = ("phase_error", "rms", "time_lag", "max_xcov", "group_sync")

#: The columns of ``recorded_metrics.csv``.
METRIC_COLUMNS = (
    "participant",
    "room",
    "seat",
    "trial",
    "condition",
    "n_neighbours",
    *FIVE,
    "degenerate",
)

#: The search sizes ``--set fit.KEY=N`` may change (fit_vt's keyword arguments).
FIT_KEYS = ("replays", "first_design", "round_design", "rounds")

#: ``--set cp.KEY=N``: the sizes of ``train --target``'s calibration and assessment
#: (its ``--blocks``, ``--calibration-blocks``, and the trials and seconds of every block).
CP_KEYS = ("blocks", "calibration_blocks", "trials", "duration", "replays")

#: The group a ``train --target vt.json`` CP is made for: 4 players (3 neighbour slots).
CP_GROUP = 4

#: Closed-loop plays of the CP in the participant's seat per recorded trial (``cp.replays``).
SEAT_REPLAYS = 10

#: The columns of ``cp_in_seat.csv``: one row per recorded trial and metric.
SEAT_COLUMNS = (
    "participant",
    "trial",
    "condition",
    "metric",
    "recorded",
    "cp_mean",
    "cp_sd",
    "replays",
    "diff",
)

#: The shortest trial the metrics of a replay are defined on (the lag and phase), s.
MIN_REPLAY_S = 10.0


@dataclass(frozen=True)
class Seat:
    """One participant of a recording: its room folder, id and seat."""

    room: Path
    participant: str
    seat: int


def is_room(folder: Path) -> bool:
    """A ``serve`` room recording: ``trajectories.csv`` (or Parquet) and ``meta.json``."""
    return (folder / "meta.json").is_file() and any(
        (folder / n).is_file() for n in ("trajectories.csv", "trajectories.parquet")
    )


def rooms_of(path: Path) -> list[Path]:
    """The room folders of ``path``: itself, or its sub-folders (a ``pilot`` output)."""
    if not path.is_dir():
        raise CyberplayerError(f"{path}: not a folder (expected a serve or pilot recording)")
    if is_room(path):
        return [path]
    rooms = sorted(p for p in path.iterdir() if p.is_dir() and is_room(p))
    if not rooms:
        raise CyberplayerError(
            f"{path}: not a recording (no trajectories.csv and meta.json in it or its sub-folders)"
        )
    return rooms


def find_participants(recordings: list[Path]) -> list[Seat]:
    """Every participant the recordings carry (``meta.json``'s ``participants``), in room
    and seat order."""
    seats: list[Seat] = []
    for path in recordings:
        for room in rooms_of(Path(path)):
            try:
                meta = json.loads((room / "meta.json").read_text("utf-8"))
            except (OSError, ValueError) as exc:
                raise CyberplayerError(f"{room / 'meta.json'}: cannot read it: {exc}") from None
            if not isinstance(meta, dict) or "agents" not in meta:
                raise CyberplayerError(f"{room}: not a serve recording (meta.json has no agents)")
            pids = meta.get("participants") or {}
            for key, pid in sorted(pids.items(), key=lambda kv: int(kv[0])):
                seats.append(Seat(room, str(pid), int(key)))
    ids = [s.participant for s in seats]
    twice = sorted({i for i in ids if ids.count(i) > 1})
    if twice:
        raise CyberplayerError(
            f"participant {twice[0]!r} is in more than one room of the recordings"
        )
    if not seats:
        raise CyberplayerError("the recordings carry no participant id (no human seat)")
    return seats


def choose(seats: list[Seat], wanted: list[str] | None) -> list[Seat]:
    """The seats of ``wanted`` ids (all when None), refused when one is not there."""
    if wanted is None:
        return seats
    by_id = {s.participant: s for s in seats}
    missing = [w for w in wanted if w not in by_id]
    if missing:
        raise CyberplayerError(
            f"participant {missing[0]!r} is not in the recordings (they have {', '.join(by_id)})"
        )
    return [by_id[w] for w in dict.fromkeys(wanted)]


def recorded_metrics(data: Any, seat: Seat) -> list[dict[str, Any]]:
    """The five metrics of each of ``data``'s group trials (a
    :class:`~cyberplayer.pipelines.vt_fitting.ParticipantData`): the participant's
    recorded position against the mean of the dots they saw, the group synchronisation
    over every seat."""
    from cyberplayer.analysis.metrics import trial_metrics

    rows = []
    for g, (trial, condition) in zip(data.group, data.group_trials, strict=True):
        own = g.own
        vel = np.gradient(own, DT)
        others = np.delete(g.positions, g.seat, axis=0)
        m = trial_metrics(own, vel, g.seen, others, vel)
        rows.append(
            {
                "participant": seat.participant,
                "room": seat.room.name,
                "seat": seat.seat,
                "trial": trial,
                "condition": condition,
                "n_neighbours": int(np.count_nonzero(g.W[g.seat])),
                "phase_error": float(m.relative_phase_error),
                "rms": float(m.rms_error),
                "time_lag": float(m.time_lag_s),
                "max_xcov": float(m.max_cross_covariance),
                "group_sync": float(m.group_synchronization),
                "degenerate": int(bool(m.degenerate)),
            }
        )
    return rows


def _check(data: Any, seat: Seat) -> None:
    """Refuse a participant whose recording was cut short or who never saw anyone."""
    cut = [r for r in data.left_out if r.endswith("cut short")]
    if cut:
        raise CyberplayerError(
            f"participant {seat.participant!r}: the recording {seat.room} was cut short "
            f"({cut[0]}); analyse it once complete, or without that trial"
        )
    if not data.group:
        raise CyberplayerError(
            f"participant {seat.participant!r} never saw anyone in a usable group trial of "
            "at least 6 s: no VT can be fitted"
            + (f" ({'; '.join(data.left_out)})" if data.left_out else "")
        )


def analyse(
    recordings: list[Path],
    out: str | Path,
    *,
    participants: list[str] | None = None,
    seed: int = 0,
    fit_budget: dict[str, int] | None = None,
    cp: bool = False,
    cp_sizes: dict[str, float] | None = None,
    train_overrides: dict[str, Any] | None = None,
    workers: int = 1,
    force: bool = False,
    progress: bool | None = None,
) -> dict[str, Any]:
    """Analyse the recordings' participants into ``out`` (see the module docstring);
    returns what ``study.json`` holds.

    ``cp``: also train a closed-loop CP per participant for their fitted VT
    (:func:`cyberplayer.pipelines.target.train_target`, ``train --target vt.json``) into
    ``participants/<id>/cp/``, with its assessment against the fitted VT; ``cp_sizes``
    (:data:`CP_KEYS`) and ``train_overrides`` (``train``'s ``--set``) make it smaller.
    ``workers``: processes fitting participants at once (the results do not depend on it:
    each participant's fit is seeded by ``seed`` alone).
    """
    from cyberplayer.core.progress import bar
    from cyberplayer.io.files import atomic_output_dir, csv_text, provenance, write_json
    from cyberplayer.pipelines.vt_fitting import read_participant

    budget = dict(fit_budget or {})
    bad = [k for k in budget if k not in FIT_KEYS]
    if bad:
        raise CyberplayerError(f"--set fit.{bad[0]}: expected one of {', '.join(FIT_KEYS)}")
    if any(v < 1 for v in budget.values()):
        raise CyberplayerError("--set fit.*: the search sizes must be at least 1")
    sizes = dict(cp_sizes or {})
    bad = [k for k in sizes if k not in CP_KEYS]
    if bad:
        raise CyberplayerError(f"--set cp.{bad[0]}: expected one of {', '.join(CP_KEYS)}")
    if not cp and (sizes or train_overrides):
        raise CyberplayerError("--set cp.* and train.* need --cp")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise CyberplayerError(f"--workers must be a whole number >= 1, got {workers!r}")
    recordings = [Path(r) for r in recordings]
    with atomic_output_dir(out, force=force, inputs=recordings) as work:
        start = time.perf_counter()
        seats = choose(find_participants(recordings), participants)
        datas = [read_participant(s.room, s.participant) for s in seats]
        for data, s in zip(datas, seats, strict=True):
            _check(data, s)
            if cp and len(data.members) != CP_GROUP:
                raise CyberplayerError(
                    f"--cp: room {s.room.name} has {len(data.members)} seats; the CP "
                    f"trained for a fitted VT plays in groups of {CP_GROUP} (train --target's "
                    "paper group), so it cannot take a seat of this room"
                )
        timing: dict[str, Any] = {"read": time.perf_counter() - start, "fit": {}, "pages": {}}
        rows: list[dict[str, Any]] = []
        study: list[dict[str, Any]] = []
        vts: list[dict[str, Any]] = []
        with bar(len(seats), "study analyse", "participant", progress) as shown:
            jobs = [
                (s.room, s.participant, work / "participants" / s.participant, seed, budget)
                for s in seats
            ]
            for s, (vt, seconds) in zip(seats, _fits(jobs, workers, shown), strict=True):
                vts.append(vt)
                timing["fit"][s.participant] = seconds
            for s, vt in zip(seats, vts, strict=True):
                if cp:
                    t0 = time.perf_counter()
                    folder = work / "participants" / s.participant
                    vt["cp"] = _train_cp(folder, seed, sizes, train_overrides)
                    timing.setdefault("cp", {})[s.participant] = time.perf_counter() - t0
        fitted = {(s.room, s.seat): work / "participants" / s.participant for s in seats}
        seat_rows: list[dict[str, Any]] = []
        for data, s, vt in zip(datas, seats, vts, strict=True):
            folder = work / "participants" / s.participant
            t0 = time.perf_counter()
            mine = recorded_metrics(data, s)
            rows.extend(mine)
            if cp and "failed" not in vt["cp"]:
                replays = int(sizes.get("replays", SEAT_REPLAYS))
                theirs = cp_in_recorded_seat(data, s, folder, fitted, mine, replays, seed)
                seat_rows.extend(theirs)
                vt["cp"]["in_seat"] = seat_differences(theirs)
                timing.setdefault("in_seat", {})[s.participant] = time.perf_counter() - t0
                t0 = time.perf_counter()
            _trial_figure(data, s, folder / "trial.png")
            (folder / "report.md").write_text(_participant_page(s, vt, mine), "utf-8")
            study.append(_study_row(s, vt, mine, data))
            timing["pages"][s.participant] = time.perf_counter() - t0
        timing["total"] = time.perf_counter() - start
        (work / "recorded_metrics.csv").write_text(csv_text(rows, METRIC_COLUMNS))
        if seat_rows:  # --cp, and at least one CP played in its participant's seat
            (work / "cp_in_seat.csv").write_text(csv_text(seat_rows, SEAT_COLUMNS))
        result = {
            "recordings": [str(r.resolve()) for r in recordings],
            "participants": study,
            "seed": seed,
            "fit_budget": budget,
            "workers": workers,
            "cp": {"trained": cp, "sizes": sizes, "train_overrides": dict(train_overrides or {})},
            "timing": timing,  # wall seconds per stage (fit and pages per participant)
            "provenance": provenance(),
        }
        write_json(work / "study.json", result)
        (work / "report.md").write_text(_study_page(study), "utf-8")
    return result


def _fit_job(job: tuple[Path, str, Path, int, dict[str, int]]) -> tuple[dict[str, Any], float]:
    """One participant's ``fit-vt`` fit (in a worker process or not) and its wall time."""
    from cyberplayer.pipelines.vt_fitting import fit_participant

    room, pid, folder, seed, budget = job
    t0 = time.perf_counter()
    vt = fit_participant(room, pid, folder, seed=seed, progress=False, budget=budget)
    return vt, time.perf_counter() - t0


def _fits(jobs: list[Any], workers: int, shown: Any) -> list[tuple[dict[str, Any], float]]:
    """Every job's :func:`_fit_job`, in order, on ``workers`` processes, stopped with the
    driver as ``assess``'s are. Spawned, not forked: a fork of a process with other
    threads (a server's, in a test) deadlocked its workers (measured)."""
    import multiprocessing as mp
    import os
    from concurrent.futures import ProcessPoolExecutor

    from cyberplayer.core.interrupts import worker_signals
    from cyberplayer.evaluation.assessment import _stop_workers

    done: list[tuple[dict[str, Any], float]] = []
    if workers == 1 or len(jobs) == 1:
        for job in jobs:
            done.append(_fit_job(job))
            shown.update(1)
        return done
    pool = ProcessPoolExecutor(
        min(workers, len(jobs)),
        mp_context=mp.get_context("spawn"),
        initializer=worker_signals,
        initargs=(os.getpid(),),
    )
    try:
        for item in pool.map(_fit_job, jobs):
            done.append(item)
            shown.update(1)
    except BaseException:
        _stop_workers(pool)
        raise
    pool.shutdown()
    return done


def _train_cp(
    folder: Path, seed: int, sizes: dict[str, float], overrides: dict[str, Any] | None
) -> dict[str, Any]:
    """``train --target folder/vt.json --mode closed_loop`` into ``folder/cp``; what the
    pages show of its assessment against the fitted VT (``verdict.json``), or why it
    failed: a fitted VT the optimal-control solver cannot play stops this CP only."""
    from cyberplayer.core.errors import SolverError

    try:
        run = _target_run(folder, seed, sizes, overrides)
    except SolverError as exc:  # a fitted VT the solver cannot play: this CP only
        return {"failed": str(exc).splitlines()[0]}
    verdict = json.loads((folder / "cp" / "verdict.json").read_text("utf-8"))
    return {"folder": "cp", "equivalent": run.runs["closed_loop"].equivalent, **verdict}


def _target_run(
    folder: Path, seed: int, sizes: dict[str, float], overrides: dict[str, Any] | None
) -> Any:
    from cyberplayer.pipelines.calibration import CALIBRATION_BLOCKS, CALIBRATION_TRIALS
    from cyberplayer.pipelines.target import TARGET_BLOCKS, train_target

    return train_target(
        str(folder / "vt.json"),
        folder / "cp",
        mode="closed_loop",
        seed=seed,
        blocks=int(sizes.get("blocks", TARGET_BLOCKS)),
        calibration_blocks=int(sizes.get("calibration_blocks", CALIBRATION_BLOCKS)),
        trials=int(sizes.get("trials", CALIBRATION_TRIALS)),
        duration_s=float(sizes.get("duration", 60.0)),
        overrides=overrides,
        workers=1,
        progress=False,
    )


def cp_in_recorded_seat(
    data: Any,
    s: Seat,
    folder: Path,
    fitted: dict[tuple[Path, int], Path],
    recorded: list[dict[str, Any]],
    replays: int,
    seed: int,
) -> list[dict[str, Any]]:
    """The participant's CP in their seat of each recorded group trial (the trial's graph
    and length), greedy as in live play, against the recorded neighbours' VTs: another
    participant's fitted VT (when analysed), a VT seat's own, VT4 for a CP seat or a
    participant not analysed (the recording's model of the seat); ``replays`` closed-loop
    plays per trial (:func:`cyberplayer.evaluation.validation.validate`). One row per
    trial and metric: the recorded value, the CP's mean and sd, their difference."""
    from cyberplayer.evaluation.validation import ValidationConfig, validate
    from cyberplayer.learn.model_io import load_policy
    from cyberplayer.pipelines.vt_fitting import load_vt

    policy = load_policy(folder / "cp" / "model.pt")
    models = list(data.members)
    for i in range(len(models)):
        other = fitted.get((s.room, i))
        if other is not None and i != s.seat:
            models[i] = load_vt(other / "vt.json")
    rows: list[dict[str, Any]] = []
    for g, (trial, condition), rec in zip(data.group, data.group_trials, recorded, strict=True):
        n, L = g.positions.shape
        if L * DT < MIN_REPLAY_S:
            continue
        order = [i for i in range(n) if i != g.seat] + [g.seat]  # the CP's seat last
        A = (np.asarray(g.W) > 0)[np.ix_(order, order)]
        members = [models[i] for i in order[:-1]] + [load_vt(folder / "vt.json")]
        config = ValidationConfig(
            n_trials=replays,
            duration_s=L * DT,
            seed=(seed * 10_000 + trial) * 1_000,
            epsilon=0.0,
            mode="closed_loop",
            topology="custom",
            adjacency=tuple(tuple(bool(v) for v in row) for row in A),
        )
        got = validate(policy, config, members=members).metrics["cp"]
        for m in FIVE:
            v = np.asarray(got[m], np.float64)
            rows.append(
                {
                    "participant": s.participant,
                    "trial": trial,
                    "condition": condition,
                    "metric": m,
                    "recorded": rec[m],
                    "cp_mean": float(v.mean()),
                    "cp_sd": float(v.std(ddof=1)) if len(v) > 1 else math.nan,
                    "replays": len(v),
                    "diff": float(v.mean()) - rec[m],
                }
            )
    return rows


def seat_differences(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Per metric: the mean CP - recorded difference over the recorded trials with its 90%
    t interval (none from one trial), in the metric's units."""
    from scipy import stats

    out: dict[str, Any] = {}
    for m in FIVE:
        d = np.array([r["diff"] for r in rows if r["metric"] == m], np.float64)
        if not len(d):
            continue
        mean = float(d.mean())
        if len(d) > 1:
            half = float(stats.t.ppf(0.95, len(d) - 1) * d.std(ddof=1) / math.sqrt(len(d)))
            ci = [mean - half, mean + half]
        else:
            ci = [math.nan, math.nan]
        out[m] = {"diff": mean, "ci90": ci, "trials": len(d)}
    return out


# ------------------------------------------------------------------------------ pages


def _num(x: float, digits: int = 3) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _vt_table(vt: dict[str, Any]) -> list[str]:
    lines = [
        "| parameter | estimate | 90% interval | identified |",
        "| --- | --- | --- | --- |",
    ]
    entries = [(k, vt[k]) for k in ("omega", "theta_p", "theta_s", "theta_v")]
    entries += list((vt.get("ratios") or {}).items())
    for k, p in entries:
        lo, hi = p["ci90"]
        lines.append(
            f"| {k} | {_num(p['estimate'])} | [{_num(lo)}, {_num(hi)}] | "
            f"{'yes' if p['identified'] else 'no'} |"
        )
    return lines


def _per_condition(rows: list[dict[str, Any]]) -> list[str]:
    lines = [
        "| condition | trials | " + " | ".join(FIVE) + " |",
        "| --- | --- | " + " | ".join("---" for _ in FIVE) + " |",
    ]
    for cond in dict.fromkeys(r["condition"] for r in rows):
        mine = [r for r in rows if r["condition"] == cond]
        cells = []
        for m in FIVE:
            v = np.array([r[m] for r in mine], np.float64)
            sd = f" ({_num(float(v.std(ddof=1)))})" if len(v) > 1 else ""
            cells.append(_num(float(v.mean())) + sd)
        lines.append(f"| {cond or '(none)'} | {len(mine)} | " + " | ".join(cells) + " |")
    return lines


def _participant_page(s: Seat, vt: dict[str, Any], rows: list[dict[str, Any]]) -> str:
    trials = vt["trials"]
    lines = [
        f"# Participant {s.participant}",
        "",
        f"Room `{s.room.name}`, seat {s.seat}; {trials['group']} group trial(s), "
        f"{trials['solo']} solo trial(s); signature from {vt['signature_from']}.",
        "",
        "## The fitted VT (`vt.json`)",
        "",
        *_vt_table(vt),
        "",
        f"Estimator: {vt['estimator']}. {vt['identification']}.",
        "",
        "## The paper's five metrics of the recorded play",
        "",
        "Per condition, the mean (sd) over the participant's group trials: their recorded "
        "motion against the recorded mean of the dots they saw (`../../recorded_metrics.csv`"
        " has every trial).",
        "",
        *_per_condition(rows),
        "",
        "![the first group trial](trial.png)",
        "",
        "The search's profile: `profile.png`; every candidate: `candidates.csv`.",
    ]
    if "cp" in vt:
        lines += ["", *_cp_section(vt["cp"])]
    if trials["left_out"]:
        lines += ["", "Left out: " + "; ".join(trials["left_out"]) + "."]
    return "\n".join(lines) + "\n"


def _cp_section(cp: dict[str, Any]) -> list[str]:
    """The CP against the fitted VT: ``train --target``'s own assessment (``cp/``)."""
    if "failed" in cp:
        return [
            "## The CP against the fitted VT",
            "",
            f"No CP: train --target on this fitted VT failed ({cp['failed']}).",
        ]
    verdict = "is" if cp["equivalent"] else "is not"
    lines = [
        "## The CP against the fitted VT",
        "",
        f"The closed-loop CP trained for this VT (`cp/model.pt`, `train --target vt.json`) "
        f"{verdict} equivalent to it (TOST +-0.2 target sd on all five metrics, "
        f"{cp['blocks']} fresh block(s) in the group {cp['group']}, the paper's 10% random "
        f"actions); it passes the paper's gate in {cp['gate_pass_fraction']:.0%} of the "
        f"blocks (the VT's own law: {cp['law_gate_pass_fraction']:.0%}). In full: "
        "`cp/report.md`.",
        "",
        "| metric | CP - VT (target sd) | 90% interval | equivalent |",
        "| --- | --- | --- | --- |",
    ]
    for m, e in cp["equivalence"].items():
        lo, hi = e["ci90_sd"]
        lines.append(
            f"| {m} | {_num(e['diff_sd'], 2)} | [{_num(lo, 2)}, {_num(hi, 2)}] | "
            f"{'yes' if e['equivalent'] else 'no'} |"
        )
    seat = cp.get("in_seat") or {}
    lines += ["", "## The CP in the participant's seat of their recorded trials", ""]
    if not seat:
        lines.append(
            f"No recorded group trial of at least {MIN_REPLAY_S:g} s: the CP was not played "
            "in the participant's seat."
        )
        return lines
    lines += [
        "The CP played greedily (as in live play) in the participant's seat of each recorded "
        "group trial (its graph and length), against the recorded neighbours' VTs (another "
        "participant's fitted VT, a VT seat's own, VT4 for a CP seat), in closed loop; per "
        "metric the mean CP - recorded difference over the trials, in the metric's units, "
        "with its 90% t interval (`../../cp_in_seat.csv` has every trial).",
        "",
        "| metric | CP - recorded | 90% interval | trials |",
        "| --- | --- | --- | --- |",
    ]
    for m, e in seat.items():
        lo, hi = e["ci90"]
        lines.append(f"| {m} | {_num(e['diff'])} | [{_num(lo)}, {_num(hi)}] | {e['trials']} |")
    return lines


def _study_row(
    s: Seat, vt: dict[str, Any], rows: list[dict[str, Any]], data: Any
) -> dict[str, Any]:
    return {
        "participant": s.participant,
        "room": s.room.name,
        "seat": s.seat,
        "group_trials": len(data.group),
        "solo_trials": len(data.solo),
        "vt": {k: vt[k] for k in ("omega", "theta_p", "theta_s", "theta_v")},
        "ratios": vt.get("ratios") or {},
        "mean": {m: float(np.mean([r[m] for r in rows])) for m in FIVE},
        **(
            {
                "cp_equivalent": vt["cp"].get("equivalent"),
                "cp_in_seat": vt["cp"].get("in_seat"),
                **({"cp_failed": vt["cp"]["failed"]} if "failed" in vt["cp"] else {}),
            }
            if "cp" in vt
            else {}
        ),
        "page": f"participants/{s.participant}/report.md",
    }


def _study_page(study: list[dict[str, Any]]) -> str:
    lines = [
        "# Study analysis",
        "",
        "One row per participant: the fitted VT (estimate, * when the data identify it) and "
        "the mean of the five metrics over their recorded group trials.",
        "",
        "| participant | room | trials (group/solo) | omega | theta_s/theta_p | "
        "theta_v/theta_p | " + " | ".join(FIVE) + " |",
        "| --- | --- | --- | --- | --- | --- | " + " | ".join("---" for _ in FIVE) + " |",
    ]
    with_cp = bool(study) and "cp_equivalent" in study[0]
    if with_cp:
        lines[-2] += " CP equivalent to the VT |"
        lines[-1] += " --- |"
    for row in study:

        def est(p: dict[str, Any] | None) -> str:
            return "n/a" if not p else _num(p["estimate"]) + ("*" if p["identified"] else "")

        ratios = row["ratios"]
        lines.append(
            f"| [{row['participant']}]({row['page']}) | {row['room']} | "
            f"{row['group_trials']}/{row['solo_trials']} | {est(row['vt']['omega'])} | "
            f"{est(ratios.get('theta_s/theta_p'))} | {est(ratios.get('theta_v/theta_p'))} | "
            + " | ".join(_num(row["mean"][m]) for m in FIVE)
            + " |"
            + (
                (
                    " no CP |"
                    if row["cp_equivalent"] is None
                    else " yes |"
                    if row["cp_equivalent"]
                    else " no |"
                )
                if with_cp
                else ""
            )
        )
    return "\n".join(lines) + "\n"


def _trial_figure(data: Any, s: Seat, path: Path) -> None:
    """The participant's first group trial: every seat, theirs highlighted, and the mean of
    what they saw."""
    from cyberplayer.evaluation.plots import plot_trial

    g = data.group[0]
    n, L = g.positions.shape
    labels = [f"seat {i}" for i in range(n)]
    labels[g.seat] = s.participant
    trial, condition = data.group_trials[0]
    plot_trial(
        DT * np.arange(L),
        g.positions,
        labels,
        path,
        title=f"{s.participant}, trial {trial}" + (f" ({condition})" if condition else ""),
        highlight=g.seat,
        neighbour_mean=g.seen,
        neighbour_mean_label="what they saw (mean)",
    )
