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
    protocol = {
        int(t.get("trial", i)): t.get("protocol") or {}
        for i, t in enumerate(summary.get("trials", []))
    }
    data = ParticipantData(
        seat, pids.get(seat, names[seat] if seat < len(names) else str(seat)), members
    )
    for trial, rows in table.groupby("trial", sort=True):
        trial = int(trial)
        rows = rows.sort_values(["t", "agent"])
        L = len(rows) // n
        if L * n != len(rows) or L < 2:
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
    return data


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
) -> dict[str, Any]:
    """Fit ``participant``'s signature and VT from the recording ``path``; write ``out``."""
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

            fit = fit_vt(data.group, data.members, fitted_sig, rng=rng, progress=tick)
        result = {
            "version": VT_FILE_VERSION,
            "participant": data.participant,
            "seat": data.seat,
            **fit.to_dict(),
            "fixed": {k: v for k, v in fit.params.as_dict().items() if k not in PARAMETERS},
            "signature": "signature.npz",
            "signature_from": "solo trials" if data.solo else "all trials (no solo trial)",
            "trials": {"solo": len(data.solo), "group": len(data.group), "left_out": data.left_out},
            "estimator": "synthetic likelihood of closed-loop replays (cyberplayer.game.vt_fit)",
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
