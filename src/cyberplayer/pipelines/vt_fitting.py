"""``cyberplayer fit-vt``: a participant's VT from a recording of them playing in a group.

Reads a ``serve`` room recording (``trajectories.csv`` with ``meta.json`` and, for a
protocol, ``summary.json`` beside it) or a ``simulate`` output folder, and for one
participant:

1. the trials they played alone (visibility ``"none"``) give their motor signature
   (:func:`cyberplayer.game.signature.fit.fit_signature`); without solo trials every
   trial does, and ``vt.json`` says so;
2. the trials in which they saw others give the VT's parameters
   (:func:`cyberplayer.game.vt_fit.fit_vt`: synthetic likelihood of closed-loop replays
   of the recorded group; every other seat is modelled by the VT the recording names for
   it: a VT seat its own, a CP and another person VT4 unless told otherwise).

Trials that were aborted, or in which a stand-in played the participant's seat for part of
the trial (the ``controller`` column), are left out and listed. Writes ``vt.json``,
``signature.npz``, ``candidates.csv`` (every candidate of the search and its synthetic
log-likelihood) and ``profile.png`` to ``--out``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cyberplayer.core.constants import DT
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game.fitted_vt import load_vt as load_vt  # its reader, re-exported

#: Format version of ``vt.json``.
VT_FILE_VERSION = 1


@dataclass
class ParticipantData:
    """One participant's trials from a recording."""

    seat: int
    participant: str
    members: list[Any]  # VirtualTrainerSpec per seat (the models of the seats)
    solo: list[np.ndarray] = field(default_factory=list)  # own positions
    group: list[Any] = field(default_factory=list)  # GroupTrial
    left_out: list[str] = field(default_factory=list)
    #: the recording's trial number and condition of each of ``group``, in its order
    group_trials: list[tuple[int, str]] = field(default_factory=list)
    #: the other seats played by people (they see the others late, as the participant)
    people: list[int] = field(default_factory=list)


def _folder(path: Path) -> Path:
    if path.is_dir():
        return path
    if path.name.startswith("trajectories"):
        return path.parent
    raise CyberplayerError(f"{path}: expected a recording folder or its trajectories.csv")


def _vt_of(desc: dict[str, Any] | None) -> Any:
    """The VT a recording's seat description names (VT4 when it names none)."""
    from cyberplayer.game.optimal_control import VTParams
    from cyberplayer.game.presets import PAPER_VT, paper_vt

    base = paper_vt(4)
    if not desc:
        return base
    sig_name = str(desc.get("signature", ""))
    k = sig_name.upper().removeprefix("VT")
    spec = paper_vt(int(k)) if k.isdigit() and int(k) in PAPER_VT else base
    params = desc.get("params") or {}
    try:
        fields = {f: float(params[f]) for f in VTParams.names() if f in params}
        vt_params = VTParams(**{**spec.params.as_dict(), **fields})
    except (TypeError, ValueError) as exc:
        raise CyberplayerError(f"a seat's VT parameters cannot be read: {exc}") from None
    from dataclasses import replace

    return replace(spec, name=str(desc.get("name", spec.name)), params=vt_params)


def read_participant(path: str | Path, participant: str) -> ParticipantData:
    """The trials of ``participant`` (an id, a seat number or an agent name) in ``path``."""
    from cyberplayer.game.graphs import neighbour_mean_matrix
    from cyberplayer.game.vt_fit import GroupTrial
    from cyberplayer.io.files import read_table

    if Path(path).is_file() and not Path(path).name.startswith("trajectories"):
        return read_text_log(path, participant)
    folder = _folder(Path(path))
    traj = next(
        (
            folder / n
            for n in ("trajectories.csv", "trajectories.parquet")
            if (folder / n).is_file()
        ),
        None,
    )
    meta_path = folder / "meta.json"
    if traj is None or not meta_path.is_file():
        raise CyberplayerError(
            f"{folder}: no trajectories.csv and meta.json (a serve or simulate output)"
        )
    try:
        meta = json.loads(meta_path.read_text("utf-8"))
    except (OSError, ValueError) as exc:
        raise CyberplayerError(f"{meta_path}: cannot read it: {exc}") from None
    summary_path = folder / "summary.json"
    summary = json.loads(summary_path.read_text("utf-8")) if summary_path.is_file() else {}
    table = read_table(traj).to_pandas()
    names = list(dict.fromkeys(table.sort_values(["trial", "t", "agent"]).name.astype(str)))
    if "agents" in meta:  # serve
        agents = meta["agents"]
        kinds = [a.get("kind", "vt") for a in agents]
        descs = [a.get("vt") for a in agents]
        pids = {int(k): str(v) for k, v in (meta.get("participants") or {}).items()}
        graphs = {int(t["trial"]): np.asarray(t["graph"], bool) for t in meta.get("trials", [])}
    else:  # simulate
        config = meta.get("config") or {}
        descs = list(config.get("agents") or [])
        kinds = ["vt"] * len(descs)
        pids = {}
        graphs = {i: np.asarray(g, bool) for i, g in enumerate(meta.get("graphs") or [])}
    n = len(kinds)
    seat = _find_seat(participant, pids, names, n)
    members = [_vt_of(d) for d in descs]
    summarised = {int(t.get("trial", i)): t for i, t in enumerate(summary.get("trials", []))}
    protocol = {k: t.get("protocol") or {} for k, t in summarised.items()}
    data = ParticipantData(
        seat, pids.get(seat, names[seat] if seat < len(names) else str(seat)), members
    )
    data.people = [i for i, k in enumerate(kinds) if k == "human" and i != seat]
    for trial, rows in table.groupby("trial", sort=True):
        trial = int(trial)
        rows = rows.sort_values(["t", "agent"])
        L = len(rows) // n
        # the server writes summary.json after each trial: a trial it does not list (or
        # lists with more samples) was cut short by a server stopped during it
        listed = summarised.get(trial)
        unlisted = bool(summarised) and listed is None
        fewer = listed is not None and int(listed.get("n_samples", L)) > L
        if L * n != len(rows) or L < 2 or unlisted or fewer:
            data.left_out.append(f"trial {trial}: cut short")
            continue
        x = rows.x.to_numpy(np.float64).reshape(L, n).T
        info = protocol.get(trial, {})
        if info.get("aborted"):
            data.left_out.append(f"trial {trial}: aborted")
            continue
        if "controller" in rows:
            ctrl = rows.controller.astype(str).to_numpy().reshape(L, n)[:, seat]
            if kinds[seat] == "human" and (ctrl != "human").any():
                data.left_out.append(f"trial {trial}: a stand-in played the seat for part of it")
                continue
        visibility = info.get("visibility", "neighbours")
        if visibility == "none":
            data.solo.append(x[seat])
            continue
        if trial not in graphs:
            data.left_out.append(f"trial {trial}: no graph in meta.json")
            continue
        A = graphs[trial].astype(float)
        for i in range(n):
            if kinds[i] == "human" and visibility == "all":
                A[i] = 1.0
                A[i, i] = 0.0
        if not A[seat].any():
            data.solo.append(x[seat])
            continue
        if L * DT < 6.0:
            data.left_out.append(f"trial {trial}: {L * DT:.1f} s, too short")
            continue
        data.group.append(GroupTrial(x, neighbour_mean_matrix(A > 0), seat))
        condition = str(rows.condition.iloc[0]) if "condition" in rows else ""
        data.group_trials.append((trial, "" if condition == "nan" else condition))
    return data


#: The largest text log that ``fit-vt`` reads (a 60 s trial of 16 players at 1 kHz is ~10 MiB).
MAX_LOG_BYTES = 64 * 2**20


def read_text_log(path: str | Path, participant: str) -> ParticipantData:
    """One trial of a plain-text log, ``time x_0 x_1 ...`` per line (whitespace- or
    comma-separated, seconds and metres, any sampling; a header line of names allowed),
    as a group in which every player sees every other: the positions resampled onto the
    game's 0.03 s grid by linear interpolation, every seat other than the participant's
    modelled by VT4 (the log names no VT). ``participant``: a seat number (0 is the
    first position column) or a header name."""
    from cyberplayer.game.graphs import neighbour_mean_matrix
    from cyberplayer.game.presets import paper_vt
    from cyberplayer.game.vt_fit import GroupTrial
    from cyberplayer.io.files import check_input_file, shown_path

    p = check_input_file(path, "recording", max_bytes=MAX_LOG_BYTES)
    where = shown_path(p)
    try:
        lines = [ln.replace(",", " ").split() for ln in p.read_text("utf-8").splitlines()]
    except (OSError, UnicodeDecodeError) as exc:
        raise CyberplayerError(f"cannot read recording {where}: {exc}") from None
    lines = [ln for ln in lines if ln]
    names: list[str] = []
    if lines and not _numbers(lines[0]):
        names, lines = lines[0][1:], lines[1:]
    widths = {len(ln) for ln in lines}
    if len(widths) != 1 or widths.pop() < 3:
        raise CyberplayerError(
            f"recording {where}: expected lines of a time and at least two positions, all of "
            "the same length"
        )
    rows = [_numbers(ln) for ln in lines]
    if any(r is None for r in rows):
        bad = next(i for i, r in enumerate(rows) if r is None)
        raise CyberplayerError(f"recording {where}: line {bad + 1} is not all numbers")
    a = np.asarray(rows, dtype=np.float64)
    t, x = a[:, 0], a[:, 1:].T
    n = x.shape[0]
    names = names if len(names) == n else [str(i) for i in range(n)]
    if not np.all(np.isfinite(a)):
        raise CyberplayerError(f"recording {where}: a value is not finite")
    if np.any(np.diff(t) <= 0):
        raise CyberplayerError(f"recording {where}: the times must increase from line to line")
    if t[-1] - t[0] < 6.0:
        raise CyberplayerError(
            f"recording {where}: {t[-1] - t[0]:.1f} s, too short (at least 6 s of play)"
        )
    if np.abs(x).max() > 1.0:
        raise CyberplayerError(
            f"recording {where}: positions beyond +-1 m: not the game's metres (+-0.5)"
        )
    seat = _find_seat(participant, {}, names, n)
    grid = t[0] + DT * np.arange(int(np.floor((t[-1] - t[0]) / DT + 1e-9)) + 1)
    xs = np.vstack([np.interp(grid, t, xi) for xi in x])
    members = [paper_vt(4)] * n
    complete = ~np.eye(n, dtype=bool)
    data = ParticipantData(seat, names[seat], members)
    data.group.append(GroupTrial(xs, neighbour_mean_matrix(complete), seat))
    data.group_trials.append((0, ""))
    return data


def _numbers(cells: list[str]) -> list[float] | None:
    if not all(c.isascii() for c in cells):  # float() would read other scripts' digits
        return None
    try:
        return [float(c) for c in cells]
    except ValueError:
        return None


def _find_seat(participant: str, pids: dict[int, str], names: list[str], n: int) -> int:
    for seat, pid in pids.items():
        if pid == participant:
            return seat
    if participant in names:
        return names.index(participant)
    if participant.isdigit() and int(participant) < n:
        return int(participant)
    known = sorted(set(pids.values())) or names
    raise CyberplayerError(
        f"participant {participant!r} is not in the recording (it has {', '.join(known)})"
    )


def fit_participant(
    path: str | Path,
    participant: str,
    out: str | Path,
    *,
    seed: int = 0,
    force: bool = False,
    progress: bool | None = None,
    budget: dict[str, int] | None = None,
) -> dict[str, Any]:
    """Fit ``participant``'s signature and VT from the recording ``path``; write ``out``.

    ``budget``: the search's sizes (``replays``, ``first_design``, ``round_design``,
    ``rounds`` of :func:`cyberplayer.game.vt_fit.fit_vt`; its defaults when not given).
    """
    from cyberplayer.core.progress import bar
    from cyberplayer.evaluation.plots import plot_vt_fit
    from cyberplayer.game.signature.fit import Recording, fit_signature
    from cyberplayer.game.vt_fit import PARAMETERS, SEARCH, fit_vt
    from cyberplayer.io.files import atomic_output_dir, csv_text, provenance, write_json

    # the output is checked before any work; a refused or failed fit leaves nothing
    with atomic_output_dir(out, force=force, inputs=[path]) as work:
        data = read_participant(path, participant)
        if not data.group:
            raise CyberplayerError(
                f"participant {participant!r} never saw anyone in a usable trial of at least 6 s: "
                "no VT parameter can be fitted"
                + (f" ({'; '.join(data.left_out)})" if data.left_out else "")
            )
        solo = data.solo or [t.own for t in data.group]
        recordings = [
            Recording(f"{data.participant}-{i}", np.asarray(x), np.gradient(np.asarray(x), DT))
            for i, x in enumerate(solo)
        ]
        fitted_sig = fit_signature(recordings, seed=seed, name=data.participant).signature
        rng = np.random.default_rng(seed)
        with bar(1, "fit-vt", "candidate", progress) as shown:

            def tick(done: int, total: int) -> None:
                shown.total = total
                shown.n = done
                shown.refresh()

            fit = fit_vt(
                data.group,
                data.members,
                fitted_sig,
                rng=rng,
                people=data.people,
                progress=tick,
                **(budget or {}),
            )
        result = {
            "version": VT_FILE_VERSION,
            "participant": data.participant,
            "seat": data.seat,
            **fit.to_dict(),
            "fixed": {k: v for k, v in fit.params.as_dict().items() if k not in PARAMETERS},
            "signature": "signature.npz",
            "signature_from": "solo trials" if data.solo else "all trials (no solo trial)",
            "trials": {"solo": len(data.solo), "group": len(data.group), "left_out": data.left_out},
            "estimator": "synthetic likelihood of closed-loop replays (cyberplayer.game.vt_fit), "
            "statistics of positions low-pass filtered at 2 Hz, the people's perceptual delay "
            "profiled (delay_s), nothing called identified when the replays cannot have given "
            "the data (misfit)",
            "identification": "theta_p is held at its seat's value: only the ratios of the three "
            "weights can be fitted (the effort weight eta is too small beside them for their "
            "scale to matter); see ratios",
            "observed_statistics": fit.observed,
            "log_likelihood": fit.log_likelihood,
            "seed": seed,
            "recording": str(Path(path).resolve()),
            "provenance": provenance(),
        }
        fitted_sig.save(work / "signature.npz")
        write_json(work / "vt.json", result)
        cols = [*SEARCH, *(k for k in PARAMETERS if k not in SEARCH), "log_likelihood"]
        (work / "candidates.csv").write_text(csv_text(fit.evaluated, cols))
        plot_vt_fit(fit, work / "profile.png")
    return result
