"""The data dictionary: every column of every table the package writes, with its unit, its
definition and its type, in one table (:data:`COLUMNS`, :data:`FAMILIES` for the columns
named after a mode, a metric or a neighbour slot, :data:`PER_FILE` where a table gives a
name its own meaning).

Every output folder gets ``columns.json`` beside its tables (:func:`write_codebook`, called
by the output-folder helpers of :mod:`cyberplayer.io.files` when the folder is complete,
and by the live recorder), and every Parquet file carries the definitions of its own
columns in its schema metadata under the key ``cyberplayer.columns``
(:func:`parquet_metadata`). ``columns.json`` reads::

    {"files": {"metrics.csv": [{"name": "rms", "unit": "track units",
                                "definition": "...", "type": "float64"}, ...], ...}}

A column the dictionary does not know is listed with ``unit``, ``definition`` and ``type``
null (a test checks that the commands write none).
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any, NamedTuple

#: The name of the data dictionary in every output folder.
CODEBOOK = "columns.json"
#: The key of the definitions in a Parquet file's schema metadata.
PARQUET_KEY = b"cyberplayer.columns"
#: The suffixes of the tables the dictionary describes.
TABLE_SUFFIXES = (".csv", ".parquet")


class Column(NamedTuple):
    """One column: its unit (``"1"``: a pure number; ``""``: not a quantity), what it is,
    and its type (``int64``, ``float64``, ``string``; 0/1 flags are ``int64``)."""

    unit: str
    definition: str
    type: str


#: The paper's metrics and the others of ``metrics.csv`` -> (unit, what).
METRICS: dict[str, tuple[str, str]] = {
    "phase_error": ("rad", "circular mean of the phase difference to the neighbours"),
    "phase_error_plain": ("rad", "arithmetic mean of the phase difference to the neighbours"),
    "rms": ("track units", "root-mean-square distance to the neighbours' positions"),
    "time_lag": ("s", "lag of the cross-covariance peak (negative when the player lags)"),
    "max_xcov": ("1", "peak normalised cross-covariance with the neighbours (K)"),
    "group_sync": ("1", "group synchronisation index (paper Eq. 5)"),
    "dyadic_sync": ("1", "mean dyadic synchronisation index with the neighbours"),
    "velocity_emd": (
        "track units/s",
        "earth mover's distance of the velocity distribution to the target's",
    ),
}

_METRIC = "|".join(METRICS)

#: Every column by name (a table's own meaning of a name: :data:`PER_FILE`).
COLUMNS: dict[str, Column] = {
    # trajectories (simulate, serve)
    "trial": Column("", "trial number, from 0 in the run", "int64"),
    "t": Column("s", "time since the start of the trial", "float64"),
    "agent": Column("", "the player's seat in the group, from 0", "int64"),
    "name": Column("", "the player's name (CP, or the target's: VT4)", "string"),
    "x": Column("track units", "end-effector position, in [-0.5, 0.5]", "float64"),
    "v": Column("track units/s", "end-effector velocity", "float64"),
    "sigma_v": Column(
        "track units/s", "the player's motor-signature velocity (empty for a CP)", "float64"
    ),
    "controller": Column(
        "",
        "who moved the seat at that sample: human, cp or vt (a stand-in VT); deleted: its "
        "participant withdrew and their data were deleted (x, v, sigma_v empty)",
        "string",
    ),
    "server_time": Column("s", "the server's clock at the sample (Unix time)", "float64"),
    "client_time": Column(
        "s", "when the client sent the position in use, on the server's clock", "float64"
    ),
    "latency_s": Column("s", "that message's one-way latency", "float64"),
    "participant": Column(
        "", "the id of the person playing the seat (empty for a CP or a VT)", "string"
    ),
    "condition": Column(
        "",
        "the trial's condition in the study protocol, as key=value;... (empty outside a study)",
        "string",
    ),
    # graphs.csv
    "i": Column("", "one end of an edge of the trial's graph (a seat, i < j)", "int64"),
    "j": Column("", "the other end of the edge (a seat)", "int64"),
    # metrics.csv, trials.csv
    "player": Column(
        "",
        "the player's role: cp (the cyber player) or target (the VT it "
        "emulates); its name is the name column",
        "string",
    ),
    **{m: Column(u, what, "float64") for m, (u, what) in METRICS.items()},
    "degenerate": Column("", "1 when the trial has no well-defined phase, else 0", "int64"),
    "n_neighbours": Column("", "the number of the target's neighbours in the trial", "int64"),
    "neighbours": Column("", "the seats of the target's neighbours, separated by ;", "string"),
    # summary.csv
    "mode": Column(
        "", "shadow (nobody follows the CP) or closed_loop (the CP in VT4's seat)", "string"
    ),
    "metric": Column("", "the metric of the row (a column of metrics.csv)", "string"),
    "mean": Column(
        "the metric's", "mean over the trials after outlier removal (2.5 sd)", "float64"
    ),
    "sd": Column("the metric's", "sd over the trials after outlier removal (2.5 sd)", "float64"),
    "n": Column("", "the number of trials after outlier removal", "int64"),
    "mean_all": Column("the metric's", "mean over every trial", "float64"),
    "sd_all": Column("the metric's", "sd over every trial", "float64"),
    "n_all": Column("", "the number of trials", "int64"),
    "n_pairs": Column("", "the number of paired trials (CP and target)", "int64"),
    "n_degenerate": Column("", "the number of trials without a well-defined phase", "int64"),
    "W": Column("1", "paired Wilcoxon signed-rank statistic, CP against target", "float64"),
    "p": Column("1", "p value of the paired Wilcoxon signed-rank test", "float64"),
    "effect_size": Column("1", "matched-pairs rank-biserial correlation (the paper's)", "float64"),
    "margin": Column("target sd", "equivalence margin of the TOST", "float64"),
    "diff_sd": Column("target sd", "mean CP - target difference over the paired trials", "float64"),
    "ci90_lo": Column("target sd", "lower end of its 90% confidence interval", "float64"),
    "ci90_hi": Column("target sd", "upper end of its 90% confidence interval", "float64"),
    "p_tost": Column("1", "p value of the two one-sided tests against +-margin", "float64"),
    "equivalent": Column("", "1 when the 90% interval lies inside +-margin, else 0", "int64"),
    # blocks.csv, trials.csv
    "block": Column("", "the seed block, from 0", "int64"),
    "seed": Column(
        "", "the random seed (of the block's first trial; of a sweep cell's training)", "int64"
    ),
    "gate": Column("", "1 when the block passes the paper's acceptance gate, else 0", "int64"),
    "trial_seed": Column("", "the trial's random seed", "int64"),
    # training.csv
    "epsilon": Column("1", "probability of a random action in the trial", "float64"),
    "steps": Column("", "steps of 0.03 s in the trial", "int64"),
    "total_steps": Column("", "steps since the start of training", "int64"),
    "mean_reward": Column("1", "mean reward per step (paper Eq. 1)", "float64"),
    "mean_loss": Column("1", "mean training loss per update", "float64"),
    "max_abs_q": Column("1", "largest absolute Q-value seen in the trial", "float64"),
    "rms_gap": Column(
        "track units",
        "mean over the neighbours of the CP's RMS distance minus the target's",
        "float64",
    ),
    "rms_gap_max": Column("track units", "largest absolute gap over the neighbours", "float64"),
    "moving_gap": Column("track units", "moving mean of rms_gap (the stopping rule's)", "float64"),
    "steps_per_s": Column("1/s", "training speed in the trial", "float64"),
    "wall_s": Column("s", "wall time", "float64"),
    # selection.csv (emulate)
    "n_pass": Column("", "criteria of the paper's gate passed", "int64"),
    "n_checks": Column("", "criteria of the paper's gate checked", "int64"),
    "min_p": Column("1", "smallest p value of the five paired Wilcoxon tests", "float64"),
    "selected": Column("", "1 for the snapshot selected, else 0", "int64"),
    # distances.csv (signature compare)
    "feature": Column(
        "", "the kinematic feature compared: velocity, position, speed or acceleration", "string"
    ),
    "a": Column("", "the first input (its file name; #k: the k-th input of that name)", "string"),
    "b": Column("", "the second input", "string"),
    "distance": Column(
        "the feature's",
        "1-D Wasserstein distance between the two inputs' distributions of the feature",
        "float64",
    ),
    # results.csv (sweep)
    "cell": Column("", "the cell's id (its folder under cells/)", "string"),
    "target": Column("", "the VT the cell's CP emulates (VT4, or a recording's name)", "string"),
    "target_file": Column("", "the recording the target was fitted to (empty for VT4)", "string"),
    "override": Column("", "the name of the cell's override table", "string"),
    "preset": Column("", "the training preset", "string"),
    "set": Column("", "the training fields the cell overrides (KEY=VALUE; ...)", "string"),
    "stage": Column("", "the stage the cell reached (train, emulate, assess, done)", "string"),
    "status": Column("", "done, failed or not run", "string"),
    "error": Column("", "why the cell failed (empty otherwise)", "string"),
    "trials": Column("", "training trials run", "int64"),
    "stop_reason": Column("", "why training stopped", "string"),
}

#: Columns named after a mode, a metric or a neighbour slot: (pattern, column); the
#: definition's ``{0}``, ``{1}`` ... are the pattern's groups.
FAMILIES: list[tuple[re.Pattern[str], Column]] = [
    # a sweep's axes (results.csv)
    (
        re.compile(r"assess\.(blocks|trials|seed)"),
        Column("", "the cell's assessment {0} (a sweep axis)", "int64"),
    ),
    (
        re.compile(r"assess\.(duration)"),
        Column("s", "the cell's assessment trial {0} (a sweep axis)", "float64"),
    ),
    (
        re.compile(r"assess\.(margin)"),
        Column("target sd", "the cell's equivalence {0} (a sweep axis)", "float64"),
    ),
    (
        re.compile(r"assess\.(epsilon)"),
        Column(
            "1", "the cell's share of random CP actions in its assessment (a sweep axis)", "float64"
        ),
    ),
    (
        re.compile(r"emulate\.(select)"),
        Column("", "the cell's emulate --select (calibration or last; a sweep axis)", "string"),
    ),
    (
        re.compile(r"emulate\.(quick)"),
        Column("", "1 when the cell's emulate ran --quick, else 0 (a sweep axis)", "int64"),
    ),
    (
        re.compile(r"train\.(\w+)"),
        Column(
            "the key's",
            "the cell's value of the training key {0} (a sweep axis; as in the spec)",
            "string",
        ),
    ),
    (
        re.compile(r"param_(\w+)"),
        Column("", "the study link's URL parameter {0} (recruitment platform)", "string"),
    ),
    (
        re.compile(r"rms_vt_(\d+)"),
        Column("track units", "the target's RMS distance to its neighbour in slot {0}", "float64"),
    ),
    (
        re.compile(r"rms_cp_(\d+)"),
        Column(
            "track units", "the CP's RMS distance to the target's neighbour in slot {0}", "float64"
        ),
    ),
    (
        re.compile(rf"p_({_METRIC})"),
        Column("1", "p value of the paired Wilcoxon test of {0}", "float64"),
    ),
    (
        re.compile(rf"cp_({_METRIC})"),
        Column("the metric's", "the CP's mean {0} in the block", "float64"),
    ),
    (
        re.compile(r"(\w+?)_gate"),
        Column("1", "share of the {0} blocks passing the paper's gate", "float64"),
    ),
    (
        re.compile(rf"(\w+?)_({_METRIC})_diff_sd"),
        Column("target sd", "{0}: mean CP - target difference of {1}", "float64"),
    ),
    (
        re.compile(rf"(\w+?)_({_METRIC})_ci_lo"),
        Column("target sd", "{0}: lower end of the 90% interval of the {1} difference", "float64"),
    ),
    (
        re.compile(rf"(\w+?)_({_METRIC})_ci_hi"),
        Column("target sd", "{0}: upper end of the 90% interval of the {1} difference", "float64"),
    ),
    (
        re.compile(rf"(\w+?)_({_METRIC})_equivalent"),
        Column(
            "", "{0}: 1 when {1} is equivalent (its interval inside the margin), else 0", "int64"
        ),
    ),
    (
        re.compile(r"(\w+?)_equivalent"),
        Column("", "{0}: 1 when all five paper metrics are equivalent, else 0", "int64"),
    ),
]

#: A table's own meaning of a name: file name (a live session's number dropped) -> columns.
PER_FILE: dict[str, dict[str, Column]] = {
    "trajectories.csv": {
        "name": Column("", "the player's name (VT4, CP0, a human seat's)", "string"),
        "block": Column(
            "", "the study protocol's block of the trial (empty outside a study)", "string"
        ),
    },
    "training.csv": {
        "trial": Column("", "training trial, from 1", "int64"),
        "n_neighbours": Column("", "the target's neighbours in the trial", "int64"),
        "group": Column(
            "", "the trial's training group, from 0 in the order of the groups key", "int64"
        ),
    },
    "participants.csv": {  # an online study: one row per participant
        "participant": Column(
            "", "the participant id (the study link's id parameter, or generated)", "string"
        ),
        "outcome": Column(
            "",
            "completed, timed_out (the lobby's timeout), withdrew, declined (the consent "
            "text), dropped (disconnected too long); empty while under way",
            "string",
        ),
        "stage": Column(
            "",
            "where the participant is: consent, pre, lobby, playing, post, done; deleted: "
            "withdrew and their data were deleted (on_withdraw = delete: the row keeps "
            "nothing else)",
            "string",
        ),
        "room": Column("", "the room the lobby seated them in (empty: never seated)", "string"),
        "seat": Column("", "their seat in the room, from 0 (empty: never seated)", "int64"),
        "arrived_unix": Column("s", "when they opened the study link (Unix time)", "float64"),
        "consented_unix": Column(
            "s", "when they agreed to the consent text (Unix time)", "float64"
        ),
        "assigned_unix": Column("s", "when the lobby seated them (Unix time)", "float64"),
        "ended_unix": Column("s", "when their outcome was reached (Unix time)", "float64"),
        "lobby_wait_s": Column("s", "time in the lobby until seated or timed out", "float64"),
        "completion_code": Column("", "the code the protocol gives for their outcome", "string"),
    },
    "forms.csv": {  # an online study: one row per answer
        "participant": Column("", "the participant id", "string"),
        "form": Column("", "pre (before the game) or post (after it)", "string"),
        "question": Column("", "the question's name in the protocol", "string"),
        "type": Column("", "text, choice or likert", "string"),
        "answer": Column(
            "", "the answer as given (likert: 1..points; empty: an optional one skipped)", "string"
        ),
        "answered_unix": Column("s", "when the form was sent (Unix time)", "float64"),
    },
    "selection.csv": {"trial": Column("", "the training trial of the snapshot", "int64")},
    "candidates.csv": {  # fit-vt: every candidate VT of the search
        "omega": Column("rad/s", "the candidate VT's HKB natural frequency", "float64"),
        "rho_s": Column("1", "the candidate's signature weight over theta_p", "float64"),
        "rho_v": Column("1", "the candidate's neighbour-velocity weight over theta_p", "float64"),
        "theta_p": Column("1", "position weight (held at the seat's value)", "float64"),
        "theta_s": Column("1", "signature-velocity weight (rho_s x theta_p)", "float64"),
        "theta_v": Column("1", "neighbour-velocity weight (rho_v x theta_p)", "float64"),
        "log_likelihood": Column(
            "1", "synthetic log-likelihood of the recording under the candidate", "float64"
        ),
    },
    "recorded_metrics.csv": {  # study analyse: a participant's recorded group trials
        "participant": Column("", "the participant id the recording carries", "string"),
        "room": Column("", "the room of the recording (its folder's name)", "string"),
        "seat": Column("", "the participant's seat in the room, from 0", "int64"),
        "trial": Column("", "the trial's number in the room's recording", "int64"),
        "n_neighbours": Column("", "the number of dots the participant saw in the trial", "int64"),
    },
    "cp_in_seat.csv": {  # study analyse --cp: the CP in the participant's recorded seat
        "participant": Column("", "the participant id the recording carries", "string"),
        "trial": Column("", "the recorded trial's number in its room's recording", "int64"),
        "metric": Column("", "the paper metric of the row (a column of metrics.csv)", "string"),
        "recorded": Column("the metric's", "the participant's recorded value", "float64"),
        "cp_mean": Column(
            "the metric's", "the CP's mean over its replays in the participant's seat", "float64"
        ),
        "cp_sd": Column("the metric's", "the sd of the CP's value over the replays", "float64"),
        "replays": Column("", "closed-loop replays of the CP in the trial", "int64"),
        "diff": Column("the metric's", "cp_mean - recorded", "float64"),
    },
    "calibration.csv": {  # train --target: every candidate of the imitated law's constants
        "kind": Column(
            "",
            "proxy (the imitated law played without training) or trained (a CP trained "
            "with the constants)",
            "string",
        ),
        "gain": Column("1", "the imitated law's signature gain (theta_s times it)", "float64"),
        "extrapolation": Column(
            "samples", "the imitated law's extrapolation of the neighbours' mean", "float64"
        ),
        "score": Column(
            "target sd", "the largest |90% CI bound| of the five paper metrics", "float64"
        ),
        "gate_pass_fraction": Column(
            "1", "share of the calibration blocks passing the paper's gate", "float64"
        ),
        "failed": Column("", "why the candidate could not be assessed (empty otherwise)", "string"),
        **{
            f"{m}_{stat}": Column(
                "target sd",
                f"{m}: mean CP - target difference on the calibration blocks"
                if stat == "diff_sd"
                else f"{m}: largest |end| of its 90% interval on the calibration blocks",
                "float64",
            )
            for m in ("phase_error", "rms", "time_lag", "max_xcov", "group_sync")
            for stat in ("diff_sd", "max_abs_bound")
        },
    },
}


def _table_name(file_name: str) -> str:
    """``trajectories-2.csv`` (a live session's) -> ``trajectories.csv``; Parquet files by
    their CSV name."""
    stem, _, suffix = file_name.rpartition(".")
    stem = re.sub(r"-\d+$", "", stem)
    return f"{stem}.csv" if suffix in ("csv", "parquet") else file_name


def describe(column: str, file_name: str = "") -> Column | None:
    """The definition of ``column`` (in the table ``file_name``), or None if unknown."""
    own = PER_FILE.get(_table_name(file_name), {})
    if column in own:
        return own[column]
    if column in COLUMNS:
        return COLUMNS[column]
    for pattern, family in FAMILIES:
        match = pattern.fullmatch(column)
        if match:
            return family._replace(definition=family.definition.format(*match.groups()))
    return None


def entries(columns: list[str], file_name: str = "") -> list[dict[str, Any]]:
    """The dictionary's entries of ``columns`` (of table ``file_name``), in their order."""
    out = []
    for name in columns:
        found = describe(name, file_name)
        out.append({"name": name, **(found._asdict() if found else dict.fromkeys(Column._fields))})
    return out


def parquet_metadata(columns: list[str], file_name: str = "") -> dict[bytes, bytes]:
    """The schema metadata of a Parquet file with ``columns``: :data:`PARQUET_KEY` -> JSON."""
    return {PARQUET_KEY: json.dumps(entries(columns, file_name)).encode("utf-8")}


def table_columns(path: Path) -> list[str]:
    """The column names of a CSV (its header) or Parquet (its schema) file."""
    if path.suffix == ".parquet":
        import pyarrow.parquet as pq

        return list(pq.read_schema(path).names)
    import csv

    with path.open(newline="", encoding="utf-8") as f:
        return next(csv.reader(f), [])


def codebook(folder: Path) -> dict[str, Any]:
    """What ``columns.json`` holds for ``folder``: the entries of every column of every table
    directly in it (not in its sub-folders, which have their own)."""
    files: dict[str, list[dict[str, Any]]] = {}
    for path in sorted(folder.iterdir()):
        if path.name.startswith(".") or path.suffix not in TABLE_SUFFIXES or not path.is_file():
            continue
        try:
            names = table_columns(path)
        except (OSError, ValueError):  # being replaced, or not a table: not described
            continue
        files[path.name] = entries(names, path.name)
    return {
        "about": "every column of every table of this folder: unit, definition, type",
        "files": files,
    }
