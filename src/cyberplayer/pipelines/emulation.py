"""``cyberplayer emulate``: from one person's recordings to a CP per mode, assessed.

:func:`emulate` fits the person's signature, trains and selects the shadow-mode CP,
validates it, trains the closed-loop CP, assesses both against the person's VT and writes
the report (steps in its docstring); :func:`emulation_verdicts` are the emulation
criteria of an assessment. The commands it builds on (``train``, ``validate``,
``assess``) are in :mod:`cyberplayer.pipelines.workflows`.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.pipelines.workflows import (
    QUICK_TRIALS,
    QUICK_VALIDATION_TRIALS,
    _samples,
    run_assess,
    run_validate,
    say,
    train,
)

if TYPE_CHECKING:
    from cyberplayer.game.presets import VirtualTrainerSpec
    from cyberplayer.learn.config import TrainingConfig

#: Offset of the calibration trials' seed from the final validation's (no shared trials).
SELECTION_SEED_OFFSET = 100_000
#: What ``emulate`` adds to the presets for a person: actions scaled to the person's VT
#: (both CPs), and the closed-loop CP's imitation of the law with the matched hold
#: (docs/lab/experiments.md, "A CP for a fast mover").
SHADOW_EMULATION: dict[str, Any] = {"action_range": "target"}
#: The training preset of the shadow-mode CP of ``emulate`` (deep Q-learning with the
#: anticipation lead calibrated for the person).
EMULATION_PRESET = "dqn_signature"
CLOSED_LOOP_EMULATION: dict[str, Any] = {"action_range": "target", "imitation_hold": "matched"}
#: Offset of the assessment's first seed from the validation's; its blocks of 60 trials
#: never meet the validation's or the selection's trials.
ASSESS_SEED_OFFSET = 1_000_000
#: Assessment blocks of ``emulate`` (``--quick``: fewer), and the share of blocks that must
#: pass the paper's gate (the emulation criteria, with equivalence of all five metrics).
EMULATE_BLOCKS = 20
QUICK_BLOCKS = 2
GATE_FRACTION = 0.6


@dataclass
class EmulateRun:
    """What :func:`emulate` did; ``passed`` is the paper's gate on the final validation."""

    out: Path
    passed: bool
    acceptance: dict[str, bool]
    selection: dict[str, Any]
    wall_s: float
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def holds(self) -> dict[str, bool]:
        """Per mode, whether the emulation criteria hold (:func:`emulation_verdicts`)."""
        return dict(self.meta.get("holds", {}))


def select_emulation_model(
    out: Path,
    signature: Path,
    train_dir: Path,
    *,
    cap: int,
    n_val: int,
    seed: int,
    method: str = "calibration",
    progress: bool | None = None,
) -> dict[str, Any]:
    """Pick the CP that :func:`emulate` validates: a snapshot chosen on calibration trials.

    DQN policies keep changing from snapshot to snapshot (docs/lab/experiments.md,
    "Snapshot selection on calibration trials"), so with
    ``method="calibration"`` every snapshot of the second half of training is validated on
    trials the final validation never sees (seed + :data:`SELECTION_SEED_OFFSET`) and the
    best is kept (:func:`cyberplayer.evaluation.validation.select_snapshot`); ``"last"`` keeps the
    final one. Writes ``model.pt``, ``selection.csv`` and ``selection.json`` atomically and
    returns what ``selection.json`` holds.
    """
    from threadpoolctl import threadpool_limits

    from cyberplayer.evaluation.validation import PAPER_METRICS, ValidationConfig, select_snapshot
    from cyberplayer.io.files import atomic_write_bytes, atomic_write_text, csv_text, write_json

    final = train_dir / "model.pt"
    trials = int(json.loads((train_dir / "meta.json").read_text(encoding="utf-8"))["trials"])
    snaps = {int(p.stem.split("_")[1]): p for p in (train_dir / "snapshots").glob("trial_*.pt")}
    cands = {t: p for t, p in snaps.items() if cap // 2 <= t <= trials}
    cands[trials] = final  # the final model (== its snapshot when there is one)
    order = sorted(cands)
    cal_seed = seed + SELECTION_SEED_OFFSET
    rows = []
    if method == "calibration" and len(order) > 1:
        members = _emulation_members(signature)
        with threadpool_limits(1):
            best, scores = select_snapshot(
                [str(cands[t]) for t in order],
                ValidationConfig(n_trials=n_val, seed=cal_seed),
                members=members,
                progress=progress is not False,
            )
        chosen = order[best]
        rows = [
            {
                "trial": t,
                "n_pass": sc.n_pass,
                "n_checks": sc.n_checks,
                "min_p": sc.min_p,
                **{f"p_{k}": v for k, v in sc.p.items()},
                "selected": int(i == best),
            }
            for i, (t, sc) in enumerate(zip(order, scores, strict=True))
        ]
        summary = (
            f"the snapshot of trial {chosen} of {trials}, selected among {len(order)} "
            f"(trials {order[0]}-{order[-1]}) on calibration trials with seeds {cal_seed}-"
            f"{cal_seed + n_val - 1}, where it passes {scores[best].n_pass} of "
            f"{scores[best].n_checks} criteria (`selection.csv`)."
        )
    else:
        chosen = trials
        summary = f"the final model of training (trial {trials})."
    columns = [
        "trial",
        "n_pass",
        "n_checks",
        "min_p",
        *(f"p_{k}" for k in PAPER_METRICS),
        "selected",
    ]
    atomic_write_text(out / "selection.csv", csv_text(rows, columns))
    info = {
        "method": method,
        "trial": chosen,
        "calibration_seed": cal_seed,
        "n_candidates": len(order),
        "summary": summary,
    }
    write_json(out / "selection.json", info)
    # Last: emulate takes an existing model.pt for a finished selection (resume).
    atomic_write_bytes(out / "model.pt", cands[chosen].read_bytes())
    say(f"selected: {summary}")
    return info


def emulate(
    inputs: Sequence[str],
    out: str | Path,
    *,
    index: int | None = None,
    agent: str | None = None,
    seed: int = 0,
    quick: bool = False,
    overrides: dict[str, Any] | None = None,
    select: str = "calibration",
    resume: bool = False,
    force: bool = False,
    progress: bool | None = None,
    argv: Sequence[str] | None = None,
    blocks: int | None = None,
    closed_loop: bool = True,
    gain_calibration: bool = True,
    gain_blocks: int | None = None,
) -> EmulateRun:
    """From one person's recordings to a validated CP (``cyberplayer emulate``).

    Steps, each written atomically and skipped by ``resume`` when finished: fit the
    person's signature (``signature.npz``), train a CP to emulate VT4 carrying it
    (``train/``, the default preset with its calibrated anticipation lead, a snapshot
    every 1/20 of the trial cap), select the CP on calibration trials
    (:func:`select_emulation_model`), validate it on other trials (``validate/``), train
    the closed-loop CP (``closed_loop/``, the ``closed_loop`` preset), assess both
    against the person's VT on :data:`EMULATE_BLOCKS` blocks nobody chose on
    (``assess/``, :func:`emulation_verdicts`), draw the velocity distributions
    (``velocity.png``), and write ``report.md`` and ``meta.json``. Both CPs get actions
    scaled to the VT (:data:`SHADOW_EMULATION`, :data:`CLOSED_LOOP_EMULATION`); ``--set``
    overrides apply to both. The closed-loop CP's signature gain is chosen on calibration
    blocks of its own (``gain/``, :func:`cyberplayer.pipelines.gain_calibration.calibrate_gain`)
    unless ``gain_calibration=False`` or ``--set imitation_signature_gain`` fixes it
    (``gain_blocks``: calibration blocks per candidate, default
    :data:`cyberplayer.pipelines.gain_calibration.GAIN_BLOCKS`).
    ``closed_loop=False`` stops after the validation (no closed-loop CP, no assessment).
    A refused input leaves no folder behind.
    """
    from cyberplayer.game.signature.inputs import split_spec
    from cyberplayer.io.files import claimed_output_dir

    out = Path(out)
    over = dict(overrides or {})
    if "target_signature" in over:
        raise CyberplayerError("--set target_signature: emulate fits the signature itself")
    if select not in ("calibration", "last"):
        raise CyberplayerError(f"unknown selection {select!r}; choose calibration or last")
    for flag, value in (("--blocks", blocks), ("--gain-blocks", gain_blocks)):
        if value is not None and (
            isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 1000
        ):
            raise CyberplayerError(f"{flag} must be a whole number in 1..1000, got {value!r}")

    def run_in(folder: Path) -> EmulateRun:
        return _emulate_in(
            inputs,
            folder.resolve(),
            index=index,
            agent=agent,
            seed=seed,
            quick=quick,
            over=over,
            select=select,
            progress=progress,
            argv=argv,
            blocks=blocks,
            closed_loop=closed_loop,
            gain_calibration=gain_calibration,
            gain_blocks=gain_blocks,
        )

    if resume:
        if not (out / "signature.npz").is_file():
            raise CyberplayerError(f"nothing to resume: {str(out)!r} holds no emulation run")
        return run_in(out)
    # Every training value is checked before the signature is fitted (nothing left behind).
    _emulation_configs(dict(over), quick, out / "signature.npz")
    recordings = [split_spec(spec)[0] for spec in inputs]
    with claimed_output_dir(out, force=force, inputs=recordings) as work:
        run = run_in(work)
    run.out = out.resolve()
    return run


def _emulate_in(
    inputs: Sequence[str],
    out: Path,
    *,
    index: int | None,
    agent: str | None,
    seed: int,
    quick: bool,
    over: dict[str, Any],
    select: str,
    progress: bool | None,
    argv: Sequence[str] | None,
    blocks: int | None,
    closed_loop: bool,
    gain_calibration: bool,
    gain_blocks: int | None,
) -> EmulateRun:
    """The steps of :func:`emulate` in the folder ``out`` (absolute), each skipped when
    finished."""
    created = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    try:
        model = out / "signature.npz"
        if not model.is_file():
            fit_signature_file(inputs, model, index=index, agent=agent, seed=seed)
        cap, config, cl_config = _emulation_configs(over, quick, model)
    except BaseException:
        if created and not any(out.iterdir()):
            out.rmdir()  # refused before anything was written: leave nothing behind
        raise
    train_dir = out / "train"
    if not (train_dir / "model.pt").is_file():
        train(
            config,
            train_dir,
            seed=seed,
            resume=(train_dir / "checkpoint.npz").is_file(),
            force=True,
            snapshot_every=max(1, cap // 20),
            progress=progress,
        )
    n_val = QUICK_VALIDATION_TRIALS if quick else 60
    chosen = out / "model.pt"
    if not chosen.is_file():
        select_emulation_model(
            out, model, train_dir, cap=cap, n_val=n_val, seed=seed, method=select, progress=progress
        )
    selection = json.loads((out / "selection.json").read_text(encoding="utf-8"))
    val_dir = out / "validate"
    if not (val_dir / "summary.json").is_file():
        _validate_emulation(chosen, model, val_dir, seed=seed, n_val=n_val, progress=progress)
    if not closed_loop:  # the shadow CP alone (a sweep assesses it itself)
        run = _write_emulation_report(out, inputs, index, agent, seed, quick, over, selection, argv)
        run.wall_s = time.perf_counter() - start
        return run
    if not (out / "closed_loop" / "model.pt").is_file():
        _closed_loop_cp(
            cl_config,
            out,
            model,
            seed=seed,
            quick=quick,
            n_val=n_val,
            calibrate=gain_calibration and "imitation_signature_gain" not in over,
            blocks=gain_blocks,
            progress=progress,
        )
    if not (out / "assess" / "summary.json").is_file():
        _assess_emulation(
            out,
            model,
            out / "assess",
            seed=seed,
            trials=n_val,
            progress=progress,
            blocks=blocks or (QUICK_BLOCKS if quick else EMULATE_BLOCKS),
        )
    if not (out / "velocity.png").is_file():
        _velocity_figure(inputs, index, agent, out, model, seed=seed)
    run = _write_emulation_report(out, inputs, index, agent, seed, quick, over, selection, argv)
    run.wall_s = time.perf_counter() - start
    return run


def _emulation_configs(
    over: dict[str, Any], quick: bool, signature: Path
) -> tuple[int, TrainingConfig, TrainingConfig]:
    """The trial cap and the two CPs' configurations (``over``: the ``--set`` overrides,
    completed in place with ``--quick``'s cap)."""
    from cyberplayer.learn.dqn import preset as dqn_preset

    cap = QUICK_TRIALS if quick else dqn_preset(EMULATION_PRESET, **over).learner.max_trials
    if quick:
        over["max_trials"] = QUICK_TRIALS
    config = dqn_preset(
        EMULATION_PRESET, **{**SHADOW_EMULATION, **over}, target_signature=str(signature)
    )
    cl_over = {**CLOSED_LOOP_EMULATION, **over}
    cl_over.setdefault(
        "min_trials",
        min(dqn_preset("closed_loop").learner.min_trials, cl_over.get("max_trials", 10**9)),
    )
    return cap, config, dqn_preset("closed_loop", **cl_over, target_signature=str(signature))


def _closed_loop_cp(
    config: TrainingConfig,
    out: Path,
    signature: Path,
    *,
    seed: int,
    quick: bool,
    n_val: int,
    calibrate: bool,
    blocks: int | None,
    progress: bool | None,
) -> None:
    """Train ``closed_loop/``: at the configuration's gain, or with ``calibrate`` at the
    gain chosen on ``blocks`` calibration blocks (None: the default), copied whole from its
    candidate folder (``gain/gain-G/``, atomically)."""
    import shutil

    from cyberplayer.io.files import atomic_output_dir
    from cyberplayer.pipelines.gain_calibration import GAIN_BLOCKS, calibrate_gain

    if not calibrate:
        cl_dir = out / "closed_loop"
        train(
            config,
            cl_dir,
            seed=seed,
            resume=(cl_dir / "checkpoint.npz").is_file(),
            force=True,
            progress=progress,
        )
        return

    n = 2 if quick else 3
    blocks = blocks or (1 if quick else GAIN_BLOCKS)
    gain, where, _ = calibrate_gain(
        config,
        out / "gain",
        _emulation_members(signature),
        seed=seed,
        blocks=blocks,
        trials=n_val,
        candidates=n,
        train=train,
        progress=progress,
    )
    say(f"closed-loop CP: signature gain {gain:.3f}, chosen on calibration blocks")
    with atomic_output_dir(out / "closed_loop", force=True) as tmp:
        shutil.copytree(where, tmp, dirs_exist_ok=True)


def emulation_verdicts(summary: dict[str, Any]) -> dict[str, dict[str, bool]]:
    """Per mode, the emulation criteria on an assessment's ``summary.json``: the paper's
    gate in at least :data:`GATE_FRACTION` of the blocks and each of the five metrics
    equivalent within the margin."""
    out: dict[str, dict[str, bool]] = {}
    for mode, s in summary["modes"].items():
        checks = {f"gate>={GATE_FRACTION:.0%}": s["gate_pass_fraction"] >= GATE_FRACTION}
        checks.update(
            {f"equivalent:{k}": bool(e["equivalent"]) for k, e in s["equivalence"].items()}
        )
        out[mode] = checks
    return out


def _emulation_members(signature: Path) -> list[VirtualTrainerSpec]:
    """The validation group, the target carrying the person's signature."""
    from cyberplayer.game.group import Group

    return Group.parse("validation", target_signature=str(signature)).vt_specs()


def _assess_emulation(
    out: Path,
    signature: Path,
    as_dir: Path,
    *,
    seed: int,
    blocks: int,
    trials: int,
    progress: bool | None,
) -> None:
    """Assess the shadow CP (``model.pt``) and the closed-loop CP (``closed_loop/``) on
    blocks the selection and the validation never saw (``assess/``)."""
    from cyberplayer.evaluation.assessment import AssessConfig
    from cyberplayer.learn.model_io import load_policy

    models = {"shadow": out / "model.pt", "closed_loop": out / "closed_loop" / "model.pt"}
    run_assess(
        {m: load_policy(p) for m, p in models.items()},
        as_dir,
        AssessConfig(blocks=blocks, trials=trials, seed=seed + ASSESS_SEED_OFFSET),
        members=_emulation_members(signature),
        source={m: str(p) for m, p in models.items()},
        force=True,
        progress=progress is not False,
    )


def _velocity_figure(
    inputs: Sequence[str],
    index: int | None,
    agent: str | None,
    out: Path,
    signature: Path,
    *,
    seed: int,
) -> None:
    """``velocity.png`` and ``velocity.json``: the velocity distributions of the person,
    their VT and the two CPs (20 trials of the validation group, the assessment's first
    seeds) and the EMDs to the VT."""
    import numpy as np

    from cyberplayer.analysis.metrics import velocity_emd
    from cyberplayer.evaluation.plots import plot_velocity_distributions
    from cyberplayer.evaluation.validation import ValidationConfig, validate_modes
    from cyberplayer.game.signature.inputs import read_inputs
    from cyberplayer.io.files import write_json
    from cyberplayer.learn.model_io import load_policy

    person = np.concatenate([r.velocity for r in read_inputs(list(inputs), index, agent)])
    cfg = ValidationConfig(n_trials=20, seed=seed + ASSESS_SEED_OFFSET)
    cps = {
        "shadow": load_policy(out / "model.pt"),
        "closed_loop": load_policy(out / "closed_loop" / "model.pt"),
    }
    res = validate_modes(cps, cfg, tuple(cps), members=_emulation_members(signature))
    vt = res["shadow"].vt_v[:, res["shadow"].target].ravel()
    series = {
        "person (recording)": person,
        "CP, shadow mode": res["shadow"].cp_v.ravel(),
        "CP, closed loop": res["closed_loop"].cp_v.ravel(),
    }
    emd = {k: float(velocity_emd(v, vt)) for k, v in series.items()}
    plot_velocity_distributions(
        series["CP, closed loop"],
        vt,
        out / "velocity.png",
        labels=("CP, closed loop", "VT"),
        more={k: series[k] for k in ("person (recording)", "CP, shadow mode")},
        title=f"velocity: the person, their VT and the CPs ({cfg.n_trials} trials)",
    )
    write_json(
        out / "velocity.json",
        {
            "emd_to_vt": emd,
            "n_trials": cfg.n_trials,
            "seed": cfg.seed,
            "sd": {"VT": float(np.std(vt)), **{k: float(np.std(v)) for k, v in series.items()}},
        },
    )


def _emulation_lines(
    meta: dict[str, Any],
    cl_meta: dict[str, Any],
    assessed: dict[str, Any],
    velocity: dict[str, Any],
    verdicts: dict[str, dict[str, bool]],
    holds: dict[str, bool],
) -> list[str]:
    """The report's lines on the closed-loop CP, the assessment and the velocities."""
    return [
        f"- `closed_loop/`: the closed-loop CP (imitation of the VT's law, matched hold, "
        f"{cl_meta.get('trials')} trials).",
        f"- Actions: {_actions_words(meta)} (shadow CP), {_actions_words(cl_meta)} "
        "(closed-loop CP).",
        f"- `assess/`: {assessed['config']['blocks']} blocks of "
        f"{assessed['config']['trials']} trials per mode against the person's VT (seeds "
        f"from {assessed['config']['seed']}, apart from the selection's and the "
        f"validation's); the emulation **holds in shadow mode: "
        f"{'yes' if holds['shadow'] else 'no'}; in closed loop: "
        f"{'yes' if holds['closed_loop'] else 'no'}**.",
        "- `velocity.png`: velocity distributions of the person, their VT and both CPs; "
        "EMD to the VT: "
        + ", ".join(f"{k} {v:.3f}" for k, v in velocity["emd_to_vt"].items())
        + ".",
        "",
        "## Emulation criteria per mode",
        "",
        "| criterion | " + " | ".join(verdicts) + " |",
        "| --- | " + " | ".join("---" for _ in verdicts) + " |",
        *(
            f"| {c} | " + " | ".join(_cell(assessed, m, c, verdicts[m][c]) for m in verdicts) + " |"
            for c in next(iter(verdicts.values()))
        ),
        "",
    ]


def _gain_lines(path: Path, cl_meta: dict[str, Any]) -> tuple[dict[str, Any] | None, list[str]]:
    """The closed-loop gain's calibration (``gain/calibration.json``, if any) and the
    report's line on it."""
    if not path.is_file():
        g = (cl_meta.get("config") or {}).get("imitation_signature_gain")
        return None, [f"- Closed-loop signature gain: {g} (given, not calibrated)."]
    gain = json.loads(path.read_text(encoding="utf-8"))
    tried = ", ".join(f"{c['gain']:.3f} ({c['score']:.2f})" for c in gain["candidates"])
    return gain, [
        f"- `gain/`: the closed-loop CP's signature gain **{gain['chosen']:.3f}**, the lowest "
        f"largest |90% CI bound| on {gain['blocks']} calibration blocks of {gain['trials']} "
        f"trials (seeds from {gain['seed']}, apart from the assessment's) among: {tried}."
    ]


def _actions_words(meta: dict[str, Any]) -> str:
    actions = meta.get("actions") or []
    top = f"largest {max(actions):g} units/s^2" if actions else "unknown"
    cal = meta.get("action_calibration")
    why = (
        f", scaled for the VT's 99th-percentile acceleration {cal['target_accel_q99']:.2f}"
        if cal
        else ""
    )
    return f"the paper's nine x{(max(actions) / 4 if actions else 1):g} ({top}{why})"


def _cell(summary: dict[str, Any], mode: str, criterion: str, ok: bool) -> str:
    """One cell of the emulation table: pass/FAIL and the figure behind it."""
    s = summary["modes"][mode]
    if criterion.startswith("gate"):
        figure = f"{s['gate_pass_fraction']:.0%} of blocks"
    else:
        e = s["equivalence"][criterion.split(":", 1)[1]]
        lo, hi = e["ci90_sd"]
        figure = f"{e['diff_sd']:+.2f} [{lo:+.2f}, {hi:+.2f}] sd"
    return f"{'pass' if ok else 'FAIL'} ({figure})"


def fit_signature_file(
    inputs: Sequence[str],
    out: Path,
    *,
    index: int | None = None,
    agent: str | None = None,
    seed: int = 0,
    n_states: int | None = None,
    n_codewords: int | None = None,
    name: str | None = None,
    force: bool = False,
) -> Any:
    """Fit a motor signature to recordings (``signature fit``) and save it atomically."""
    from cyberplayer.game.signature.fit import fit_signature
    from cyberplayer.game.signature.inputs import read_inputs, save_signature

    recordings = read_inputs(inputs, index, agent)
    res = fit_signature(
        recordings, n_states=n_states, n_codewords=n_codewords, seed=seed, name=name or out.stem
    )
    save_signature(res.signature, out, force)
    return res


def _validate_emulation(
    model: Path, signature: Path, out: Path, *, seed: int, n_val: int, progress: bool | None
) -> None:
    from cyberplayer.evaluation.validation import ValidationConfig
    from cyberplayer.learn.model_io import load_policy

    members = _emulation_members(signature)
    run_validate(
        load_policy(model),
        out,
        ValidationConfig(n_trials=n_val, seed=seed),
        members=members,
        source=str(model),
        force=True,
        progress=progress,
    )


def _write_emulation_report(
    out: Path,
    inputs: Sequence[str],
    index: int | None,
    agent: str | None,
    seed: int,
    quick: bool,
    overrides: dict[str, Any],
    selection: dict[str, Any],
    argv: Sequence[str] | None,
) -> EmulateRun:
    from cyberplayer.io.files import atomic_write_text, provenance, write_json

    val_dir, train_dir = out / "validate", out / "train"
    summary = json.loads((val_dir / "summary.json").read_text(encoding="utf-8"))
    meta = json.loads((train_dir / "meta.json").read_text(encoding="utf-8"))
    full = (out / "assess" / "summary.json").is_file()
    lines_full: list[str] = []
    extra: dict[str, Any] = {}
    files = {
        "signature": "signature.npz",
        "train": "train/",
        "model": "model.pt",
        "selection": "selection.csv",
        "validate": "validate/",
        "report": "report.md",
    }
    if full:
        cl_meta = json.loads((out / "closed_loop" / "meta.json").read_text(encoding="utf-8"))
        assessed = json.loads((out / "assess" / "summary.json").read_text(encoding="utf-8"))
        velocity = json.loads((out / "velocity.json").read_text(encoding="utf-8"))
        verdicts = emulation_verdicts(assessed)
        holds = {m: all(c.values()) for m, c in verdicts.items()}
        lines_full = _emulation_lines(meta, cl_meta, assessed, velocity, verdicts, holds)
        gain, gain_lines = _gain_lines(out / "gain" / "calibration.json", cl_meta)
        lines_full = gain_lines + lines_full
        extra = {
            "emulation": verdicts,
            "holds": holds,
            "closed_loop_gain": gain,
            "actions": {"shadow": meta.get("actions"), "closed_loop": cl_meta.get("actions")},
            "velocity_emd_to_vt": velocity["emd_to_vt"],
        }
        files.update(
            closed_loop="closed_loop/",
            assess="assess/",
            velocity="velocity.png",
            **({"gain": "gain/"} if gain else {}),
        )
    checks = summary.get("acceptance", {})
    passed = bool(checks) and all(checks.values())
    cal = meta.get("lead_calibration") or {}
    lead = meta.get("target_lead")
    calibrated = (
        f", calibrated: the detached copy lags the VT by {cal['copy_delay']:.2f} samples"
        if cal
        else ""
    )
    lines = [
        "# cyberplayer emulate",
        "",
        f"Recordings: {', '.join(f'`{i}`' for i in inputs)}"
        + (f" (index {index})" if index is not None else "")
        + (f" (agent {agent})" if agent is not None else ""),
        "",
        "- `signature.npz`: the fitted motor signature (`cyberplayer signature fit`).",
        f"- `train/`: the CP (seed {seed}, {meta.get('trials')} trials, anticipation lead "
        f"{_samples(lead)}" + calibrated + ").",
        f"- `model.pt`: {selection['summary']}",
        f"- `validate/`: the paper's protocol against VT4 carrying this signature: "
        f"**{'passes' if passed else 'does not pass'}** the validation criteria.",
        *lines_full,
        "## Validation of the shadow CP (one block, the paper's gate)",
        "",
        "| check | result |",
        "| --- | --- |",
        *(f"| {k} | {'pass' if v else 'FAIL'} |" for k, v in checks.items()),
        "",
        (val_dir / "report.md").read_text(encoding="utf-8").replace("# ", "## ", 1),
    ]
    atomic_write_text(out / "report.md", "\n".join(lines) + "\n")
    info = {
        "command": "emulate",
        "argv": list(argv or []),
        "inputs": list(inputs),
        "index": index,
        "agent": agent,
        "seed": seed,
        "quick": quick,
        "set": [f"{k}={v}" for k, v in overrides.items() if k != "max_trials"],
        "target_lead": lead,
        "lead_calibration": cal or None,
        "selection": selection,
        "passes": passed,
        "acceptance": checks,
        "files": files,
        **extra,
        "provenance": provenance(),
    }
    write_json(out / "meta.json", info)
    return EmulateRun(out, passed, checks, selection, 0.0, info)
