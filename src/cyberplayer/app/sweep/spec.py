"""The sweep specification: a TOML file naming a grid of cells and the stages of each.

A cell is one training seed x one target x one named override x one combination of the
values of the ``[grid.set]`` axes. An axis is a training configuration key (as ``--set``;
``train.KEY`` is the same), an assessment key (``assess.blocks``, ``assess.trials``,
``assess.duration``, ``assess.seed``, ``assess.margin``, ``assess.epsilon``,
``assess.random_actions``) or an
emulation key (``emulate.select``, ``emulate.quick``); a named override may likewise hold
``assess = {...}`` and ``emulate = {...}`` tables. Its stages: ``train``
(the built-in target VT4, :func:`cyberplayer.pipelines.workflows.train`) or ``emulate`` (a
person's recording, :func:`cyberplayer.pipelines.emulation.emulate`), then ``assess``
(:func:`cyberplayer.pipelines.workflows.run_assess` of the CP it trained)::

    [grid]
    seeds = [101, 102]                       # training seeds
    targets = ["builtin", "person.csv", "reference2.mat@1",
               {file = "run/trajectories.csv", agent = "VT4", name = "vt4-run"}]

    [grid.overrides.lr_low]                  # named overrides (default: one, "base")
    set = {lr = 1e-4}
    [grid.overrides.lr_high]
    set = {lr = 3e-4}

    [grid.set]                               # axes: every combination of their values,
    gamma = [0.9, 0.95, 0.99]                # times the overrides (3 x 2 x 2 here); a
    assess.epsilon = [0.0, 0.1]              # cell's override is named from its values:
                                             # lr_low_gamma0.9_assess.epsilon0.0

    [train]                                  # every cell's training
    preset = "dqn_signature"                 # built-in target only: emulate uses dqn_signature
    set = {max_trials = 300}                 # training configuration keys, as --set KEY=VALUE
    snapshot_every = 0

    [emulate]                                # recording targets
    select = "calibration"
    quick = false

    [assess]                                 # as cyberplayer assess
    blocks = 20
    trials = 60
    duration = 60.0
    seed = 10000000
    modes = ["shadow", "closed_loop"]
    margin = 0.2
    epsilon = 0.1
    random_actions = "paper"                 # or "own" (the CP's scaled set)

Instead of ``[grid.set]``, a ``[search]`` (with ``[search.space]``: ranges
``{low, high, log}`` or lists of choices) draws ``samples`` points from its ``seed`` when
the file is read; they are the cells' overrides as the axes' combinations would be, and
:mod:`cyberplayer.app.sweep.search` runs them as Ray Tune trials under an early-stopping
scheduler.

Paths are relative to the current folder, as on the command line. Every check is made
when the file is read (:func:`load_spec`): an unknown key, a value of the wrong kind, an
empty grid, a target file that does not exist or a training configuration that the
preset refuses is one :class:`~cyberplayer.core.errors.CyberplayerError` line.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from cyberplayer.core.constants import RANDOM_ACTIONS
from cyberplayer.core.errors import CyberplayerError, is_decimal
from cyberplayer.core.limits import MAX_SWEEP_CELLS, require_count
from cyberplayer.evaluation.assessment import AssessConfig
from cyberplayer.io.config_file import read_toml, set_value_text

#: Sections of a spec and their keys.
SECTIONS: dict[str, tuple[str, ...]] = {
    "grid": ("seeds", "targets", "overrides", "set"),
    "train": ("preset", "set", "snapshot_every"),
    "emulate": ("select", "quick"),
    "assess": (
        "blocks",
        "trials",
        "duration",
        "seed",
        "modes",
        "margin",
        "epsilon",
        "random_actions",
    ),
    "search": (
        "algorithm",
        "samples",
        "seed",
        "metric",
        "mode",
        "scheduler",
        "report",
        "report_mode",
        "grace_trials",
        "reduction_factor",
        "space",
    ),
}
#: Search algorithms of ``[search]``: ``random`` draws ``samples`` points of the space
#: from the search's seed when the spec is read, so the cells are known before any runs.
ALGORITHMS = ("random",)
#: Early-stopping schedulers: ``asha`` (Ray Tune's asynchronous successive halving) on the
#: figure a training reports per trial; ``none`` runs every cell to its end.
SCHEDULERS = ("none", "asha")
#: The ``training.csv`` columns a cell can report per training trial to the scheduler.
REPORTS = ("moving_gap", "rms_gap", "rms_gap_max", "mean_loss", "mean_reward", "max_abs_q")
_MODES = ("min", "max")
_OVERRIDE_KEYS = ("preset", "set", "assess", "emulate")
#: The keys of each stage that a ``[grid.set]`` or ``[search.space]`` axis (``STAGE.KEY``)
#: or a named override's ``STAGE = {...}`` table may set per cell (``assess.modes`` is the
#: sweep's, as the columns of ``results.csv`` depend on it); training keys are any of
#: ``--set``'s, plain or as ``train.KEY``.
AXIS_KEYS: dict[str, tuple[str, ...]] = {
    "assess": ("blocks", "trials", "duration", "seed", "margin", "epsilon", "random_actions"),
    "emulate": ("select", "quick"),
}
_STAGES = ("train", *AXIS_KEYS)
_TARGET_KEYS = ("file", "index", "agent", "name")
_NAME = re.compile(r"[A-Za-z0-9_.-]+")
BUILTIN = "builtin"


@dataclass(frozen=True)
class Target:
    """What a cell's CP emulates: the built-in VT4 (``file`` None) or a person's recording.

    ``file`` is absolute (every Ray worker reads it); ``given`` is the text of the spec.
    """

    name: str
    file: str | None = None
    given: str = BUILTIN
    index: int | None = None
    agent: str | None = None

    @property
    def stage(self) -> str:
        """``"train"`` for the built-in target, ``"emulate"`` for a recording."""
        return "train" if self.file is None else "emulate"


@dataclass(frozen=True)
class Cell:
    """One cell of the grid: everything a worker needs to run it (no other state)."""

    id: str
    target: Target
    override: str
    seed: int
    preset: str
    set_items: tuple[str, ...]
    snapshot_every: int
    select: str
    quick: bool
    assess: AssessConfig
    #: The cell's value of each axis of the sweep, as ``(column, text)``: ``train.KEY``,
    #: ``assess.KEY`` or ``emulate.KEY`` (the columns of ``results.csv``).
    axes: tuple[tuple[str, str], ...] = ()

    def overrides(self) -> dict[str, Any]:
        """The ``--set`` values as typed flat keys of a
        :class:`~cyberplayer.learn.config.TrainingConfig`."""
        from cyberplayer.learn.dqn import parse_overrides

        return parse_overrides(self.set_items)

    def train_config(self) -> Any:
        """The training configuration of a built-in-target cell."""
        from cyberplayer.learn.dqn import preset

        return preset(self.preset, **self.overrides())


@dataclass(frozen=True)
class Search:
    """A checked ``[search]``: how its points were drawn, the figure that ranks the cells
    (``metric``, a ``results.csv`` column, by ``mode``) and the early-stopping scheduler
    with the training figure it compares (``report``, by ``report_mode``)."""

    algorithm: str
    samples: int
    seed: int
    metric: str
    mode: str
    scheduler: str
    report: str
    report_mode: str
    grace_trials: int
    reduction_factor: int


@dataclass(frozen=True)
class Spec:
    """A checked sweep specification: its cells sorted by id, the target names in the
    spec's order, and the file it came from."""

    path: Path
    text: str
    table: dict[str, Any]
    cells: tuple[Cell, ...]
    assess: AssessConfig
    targets: tuple[str, ...]
    search: Search | None = None
    #: The axes' columns of ``results.csv`` (``train.KEY``, ``assess.KEY``, ``emulate.KEY``).
    axes: tuple[str, ...] = ()

    @property
    def varied(self) -> tuple[str, ...]:
        """The ``[assess]`` keys whose value differs between cells."""
        return tuple(
            k
            for k in AXIS_KEYS["assess"]
            if len({getattr(c.assess, _ASSESS_FIELDS.get(k, k)) for c in self.cells}) > 1
        )


def _check_keys(table: Mapping[str, Any], allowed: tuple[str, ...], where: str, what: str) -> None:
    for key in table:
        if key not in allowed:
            raise CyberplayerError(
                f"{where}: unknown key '{what}{key}' (expected one of: {', '.join(allowed)})"
            )


def _table(value: Any, where: str, what: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise CyberplayerError(f"{where}: {what} must be a table, got {value!r}")
    return value


def _int(value: Any, where: str, what: str, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise CyberplayerError(
            f"{where}: {what} must be a whole number >= {minimum}, got {value!r}"
        )
    return value


def _set_items(value: Any, where: str, what: str) -> dict[str, str]:
    """A ``set`` table -> ``{key: "key=value"}`` (checked by ``parse_overrides``)."""
    from cyberplayer.learn.dqn import parse_overrides

    items = {
        k: f"{k}={set_value_text(v, f'{where}: {what}.{k}')}"
        for k, v in _table(value, where, what).items()
    }
    try:
        parse_overrides(list(items.values()))
    except CyberplayerError as exc:
        raise CyberplayerError(f"{where}: {what}: {exc}") from None
    return items


def _target(item: Any, where: str) -> Target:
    """One entry of ``grid.targets``: "builtin", "FILE[@INDEX|@AGENT]" or a table."""
    if isinstance(item, str):
        if item in (BUILTIN, "VT4"):
            return Target(BUILTIN)
        path_text, at, tail = item.rpartition("@")
        if not at or not tail or Path(item).is_file():
            path_text, tail = item, ""
        entry: dict[str, Any] = {"file": path_text}
        if tail:
            entry["index" if is_decimal(tail) else "agent"] = (
                int(tail) if is_decimal(tail) else tail
            )
    else:
        entry = _table(item, where, "a target")
        _check_keys(entry, _TARGET_KEYS, where, "grid.targets[].")
        if "file" not in entry:
            raise CyberplayerError(f'{where}: a target table needs file = "PATH"')
    file, index, agent = entry["file"], entry.get("index"), entry.get("agent")
    if not isinstance(file, str) or not file:
        raise CyberplayerError(f"{where}: a target's file must be a path, got {file!r}")
    if index is not None:
        _int(index, where, f"the index of target {file!r}")
    if agent is not None and not isinstance(agent, str):
        raise CyberplayerError(f"{where}: the agent of target {file!r} must be text")
    path = Path(file).expanduser()
    if not path.is_file():
        raise CyberplayerError(f"{where}: target file {file!r} not found")
    tail = "" if index is None and agent is None else f"-{index if index is not None else agent}"
    name = entry.get("name", re.sub(r"[^A-Za-z0-9_.-]+", "_", path.stem + tail))
    _name(name, where, "target name")
    given = item if isinstance(item, str) else file
    return Target(name, str(path.resolve()), given, index, agent)


def _name(name: Any, where: str, what: str) -> str:
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise CyberplayerError(
            f"{where}: {what} {name!r}: use letters, digits, '_', '.' "
            "and '-' only (it names folders)"
        )
    return name


def _first_repeat(values: list[Any]) -> tuple[Any] | None:
    """``(v,)`` for the first value seen twice (in one pass), else None."""
    seen: set[Any] = set()
    for v in values:
        if v in seen:
            return (v,)
        seen.add(v)
    return None


def _grid(table: dict[str, Any], where: str) -> tuple[list[int], list[Target], dict[str, Any]]:
    grid = _table(table.get("grid", {}), where, "[grid]")
    _check_keys(grid, SECTIONS["grid"], where, "grid.")
    seeds, targets = grid.get("seeds", []), grid.get("targets", [])
    if not isinstance(seeds, list) or not isinstance(targets, list):
        raise CyberplayerError(f"{where}: grid.seeds and grid.targets must be lists")
    if not seeds or not targets:
        empty = "grid.seeds" if not seeds else "grid.targets"
        raise CyberplayerError(f"{where}: the grid is empty: {empty} has no entry")
    overrides = _table(grid.get("overrides", {"base": {}}), where, "grid.overrides")
    # Bounded before anything per entry is checked: a spec of millions of seeds is
    # refused in one line, not checked for minutes.
    require_count(
        len(seeds) * len(targets) * max(len(overrides), 1),
        MAX_SWEEP_CELLS,
        f"{where}: the grid's cells (seeds x targets x overrides)",
    )
    seeds = [_int(s, where, "a seed") for s in seeds]
    if dup_seed := _first_repeat(seeds):
        raise CyberplayerError(f"{where}: grid.seeds repeats a seed: {dup_seed[0]}")
    found = [_target(t, where) for t in targets]
    if dup := _first_repeat([t.name for t in found]):
        dup = dup[0]
        raise CyberplayerError(
            f"{where}: two targets are named {dup!r}; give them names "
            '({file = "...", name = "..."})'
        )
    named = "overrides" in grid
    if not overrides:
        raise CyberplayerError(f"{where}: the grid is empty: grid.overrides has no entry")
    for name, body in overrides.items():
        _name(name, where, "override")
        _check_keys(
            _table(body, where, f"grid.overrides.{name}"),
            _OVERRIDE_KEYS,
            where,
            f"grid.overrides.{name}.",
        )
        for stage, keys in AXIS_KEYS.items():
            section = _table(body.get(stage, {}), where, f"grid.overrides.{name}.{stage}")
            _check_keys(section, keys, where, f"grid.overrides.{name}.{stage}.")
    if "set" in grid:
        if "search" in table:
            raise CyberplayerError(
                f"{where}: grid.set and [search] both name the axes; use one "
                "([search.space] for a search)"
            )
        overrides = _with_axes(overrides, grid["set"], named, where, len(seeds) * len(targets))
    elif "search" in table:
        points = _search_points(_search(table, where), table["search"].get("space"), where)
        require_count(
            len(seeds) * len(targets) * len(overrides) * len(points),
            MAX_SWEEP_CELLS,
            f"{where}: the grid's cells (seeds x targets x overrides x search samples)",
        )
        overrides = _named_points(overrides, points, named, where)
    return seeds, found, overrides


def _axis_text(value: Any) -> str:
    """A value of an axis as a cell's name shows it (``1e-4`` -> ``0.0001``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", str(value))


def _with_axes(
    overrides: dict[str, Any], axes_table: Any, named: bool, where: str, cells: int = 1
) -> dict[str, Any]:
    """The overrides times every combination of the ``[grid.set]`` axes' values: each
    override's ``set`` with one value per axis (the axis's value wins), named
    ``OVERRIDE_KEYVALUE_...`` (without ``base_`` when no override is named)."""
    import itertools

    axes = _flat_axes(_table(axes_table, where, "grid.set"), where, "grid.set")
    if not axes:
        raise CyberplayerError(f"{where}: the grid is empty: grid.set has no axis")
    for key, values in axes.items():
        if not isinstance(values, list) or not values:
            raise CyberplayerError(
                f"{where}: grid.set.{key} must be a non-empty list of values, got {values!r}"
            )
        if len({_axis_text(v) for v in values}) != len(values):
            raise CyberplayerError(f"{where}: grid.set.{key} repeats a value: {values}")
    require_count(  # before the product is made: ``cells`` per combination
        cells * len(overrides) * math.prod(len(v) for v in axes.values()),
        MAX_SWEEP_CELLS,
        f"{where}: the grid's cells (seeds x targets x overrides x grid.set axes)",
    )
    points = [dict(zip(axes, c, strict=True)) for c in itertools.product(*axes.values())]
    return _named_points(overrides, points, named, where)


def _named_points(
    overrides: dict[str, Any], points: list[dict[str, Any]], named: bool, where: str
) -> dict[str, Any]:
    """Every override times every point (``{key: value}``): the override's ``set`` with the
    point's values (which win), named ``OVERRIDE_KEYVALUE_...`` (without ``base_`` when no
    override is named)."""
    out: dict[str, Any] = {}
    for name, body in overrides.items():
        for point in points:
            label = "_".join(f"{k}{_axis_text(v)}" for k, v in point.items())
            cell_name = f"{name}_{label}" if named else label
            parts: dict[str, dict[str, Any]] = {stage: {} for stage in _STAGES}
            for key, value in point.items():
                stage, field = _stage_key(key, where, "an axis")
                parts[stage][field] = value
            out[_name(cell_name, where, "cell name")] = {
                **body,
                **{
                    section: {
                        **_table(body.get(section, {}), where, f"grid.overrides.{name}.{section}"),
                        **parts[stage],
                    }
                    for stage, section in (
                        ("train", "set"),
                        ("assess", "assess"),
                        ("emulate", "emulate"),
                    )
                },
                "_axes": {_column(k, where): v for k, v in point.items()},
            }
    return out


def _stage_key(key: str, where: str, what: str) -> tuple[str, str]:
    """An axis's ``KEY``, ``train.KEY``, ``assess.KEY`` or ``emulate.KEY`` -> (stage, key),
    or one line naming the unknown one."""
    stage, dot, field = key.partition(".")
    if not dot:
        return "train", key
    if stage not in _STAGES or not field:
        raise CyberplayerError(
            f"{where}: {what} {key!r} is not a training key, train.KEY, "
            + ", ".join(f"{s}.KEY" for s in AXIS_KEYS)
        )
    if stage in AXIS_KEYS and field not in AXIS_KEYS[stage]:
        why = " (the sweep's modes are the same for every cell)" if key == "assess.modes" else ""
        raise CyberplayerError(
            f"{where}: {what} {key!r} cannot vary per cell{why}; {stage} keys that can: "
            + ", ".join(AXIS_KEYS[stage])
        )
    return stage, field


def _column(key: str, where: str) -> str:
    """The ``results.csv`` column of an axis: ``STAGE.KEY`` (``train.`` for a plain key)."""
    stage, field = _stage_key(key, where, "an axis")
    return f"{stage}.{field}"


def _flat_axes(axes: dict[str, Any], where: str, what: str) -> dict[str, Any]:
    """The axes of a ``[grid.set]`` or ``[search.space]`` with TOML's dotted keys
    (``assess.epsilon = [...]``, a table ``assess``) as ``STAGE.KEY``, each key checked."""
    flat: dict[str, Any] = {}
    for key, value in axes.items():
        if key in _STAGES and isinstance(value, dict):
            flat.update({f"{key}.{k}": v for k, v in value.items()})
        elif isinstance(value, dict) and value and not set(value) <= {"low", "high", "log"}:
            _stage_key(f"{key}.{next(iter(value))}", where, "an axis")  # TOML's a.b = ...
            flat[key] = value
        else:
            flat[key] = value
    columns: dict[str, str] = {}
    for key in flat:
        column = _column(key, where)
        if column in columns:
            raise CyberplayerError(
                f"{where}: {what} names {column} twice ({columns[column]!r} and {key!r})"
            )
        columns[column] = key
    return flat


def _choice(value: Any, where: str, what: str, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise CyberplayerError(f"{where}: {what} {value!r} is not one of: {', '.join(allowed)}")
    return str(value)


def _search(table: dict[str, Any], where: str) -> Search:
    """The ``[search]`` section but its space (``metric`` is checked against the results'
    columns by :func:`cyberplayer.app.sweep.results.check_metric`)."""
    s = _table(table["search"], where, "[search]")
    _check_keys(s, SECTIONS["search"], where, "search.")
    for key in ("metric", "space"):
        if key not in s:
            raise CyberplayerError(f"{where}: [search] needs {key} =")
    metric = s["metric"]
    if not isinstance(metric, str) or not metric:
        raise CyberplayerError(f"{where}: search.metric must be a results.csv column")
    samples = _int(s.get("samples", 8), where, "search.samples", 1)
    require_count(samples, MAX_SWEEP_CELLS, f"{where}: search.samples")
    return Search(
        algorithm=_choice(s.get("algorithm", "random"), where, "search.algorithm", ALGORITHMS),
        samples=samples,
        seed=_int(s.get("seed", 0), where, "search.seed"),
        metric=metric,
        mode=_choice(s.get("mode", "min"), where, "search.mode", _MODES),
        scheduler=_choice(s.get("scheduler", "none"), where, "search.scheduler", SCHEDULERS),
        report=_choice(s.get("report", "moving_gap"), where, "search.report", REPORTS),
        report_mode=_choice(s.get("report_mode", "min"), where, "search.report_mode", _MODES),
        grace_trials=_int(s.get("grace_trials", 1), where, "search.grace_trials", 1),
        reduction_factor=_int(s.get("reduction_factor", 2), where, "search.reduction_factor", 2),
    )


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _axis(key: str, value: Any, where: str) -> tuple[str, Any]:
    """One axis of ``[search.space]``: ``[a, b, ...]`` (choices) or ``{low, high, log}``
    (a range: whole numbers when both ends are, else real; ``log`` draws its logarithm)."""
    what = f"search.space.{key}"
    if isinstance(value, list):
        if not value:
            raise CyberplayerError(f"{where}: {what} is an empty list of choices")
        if len({_axis_text(v) for v in value}) != len(value):
            raise CyberplayerError(f"{where}: {what} repeats a value: {value}")
        return "choices", value
    body = _table(value, where, what)
    _check_keys(body, ("low", "high", "log"), where, f"{what}.")
    low: Any = body.get("low")
    high: Any = body.get("high")
    log = body.get("log", False)
    if not _number(low) or not _number(high) or not isinstance(log, bool):
        raise CyberplayerError(
            f"{where}: {what} needs low and high numbers (and log = true or false)"
        )
    if not low < high:
        raise CyberplayerError(f"{where}: {what} is an empty range: low {low} >= high {high}")
    if log and low <= 0:
        raise CyberplayerError(f"{where}: {what}: a log range needs low > 0, got {low}")
    whole = isinstance(low, int) and isinstance(high, int)
    return ("log" if log else "uniform") + ("_int" if whole else ""), (low, high)


def _draw(rng: Any, kind: str, spec: Any) -> Any:
    """One value of an axis (reals to 4 significant digits, so a cell's name shows it)."""
    if kind == "choices":
        return spec[int(rng.integers(len(spec)))]
    low, high = spec
    if kind == "uniform_int":
        return int(rng.integers(low, high + 1))
    if kind.startswith("log"):
        value = math.exp(rng.uniform(math.log(low), math.log(high)))
    else:
        value = rng.uniform(low, high)
    if kind.endswith("_int"):
        return min(max(round(value), low), high)
    return min(max(float(f"{value:.4g}"), low), high)


def _search_points(search: Search, space: Any, where: str) -> list[dict[str, Any]]:
    """``search.samples`` distinct points of the space, drawn from ``search.seed``: the same
    spec gives the same cells."""
    import numpy as np

    space = _flat_axes(_table(space, where, "search.space"), where, "search.space")
    axes = {k: _axis(k, v, where) for k, v in space.items()}
    if not axes:
        raise CyberplayerError(f"{where}: search.space has no axis")
    rng = np.random.default_rng(search.seed)
    points: dict[str, dict[str, Any]] = {}
    for _ in range(100 * search.samples):
        if len(points) == search.samples:
            break
        point = {k: _draw(rng, kind, s) for k, (kind, s) in axes.items()}
        points.setdefault("_".join(f"{k}{_axis_text(v)}" for k, v in point.items()), point)
    if len(points) < search.samples:
        raise CyberplayerError(
            f"{where}: search.samples = {search.samples}, but only {len(points)} distinct "
            "points of search.space were drawn; ask for fewer"
        )
    return list(points.values())


#: ``[assess]`` keys whose :class:`AssessConfig` field has another name.
_ASSESS_FIELDS = {"duration": "duration_s"}


def _assess_fields(section: dict[str, Any], where: str, what: str) -> dict[str, Any]:
    """The :class:`AssessConfig` fields of the per-cell ``[assess]`` keys in ``section``."""
    kw: dict[str, Any] = {}
    for key in ("blocks", "trials", "seed"):
        if key in section:
            kw[key] = _int(section[key], where, f"{what}.{key}", 1 if key != "seed" else 0)
    for key in ("duration", "margin", "epsilon"):
        if key in section:
            value = section[key]
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise CyberplayerError(f"{where}: {what}.{key} must be a number, got {value!r}")
            kw[_ASSESS_FIELDS.get(key, key)] = float(value)
    if "random_actions" in section:
        value = section["random_actions"]
        if value not in RANDOM_ACTIONS:
            raise CyberplayerError(
                f"{where}: {what}.random_actions must be one of {', '.join(RANDOM_ACTIONS)}, "
                f"got {value!r}"
            )
        kw["random_actions"] = value
    return kw


def _emulate_fields(section: dict[str, Any], where: str, what: str) -> dict[str, Any]:
    """``select`` and ``quick`` of an ``[emulate]`` table (only those it names)."""
    kw: dict[str, Any] = {}
    if "select" in section:
        if section["select"] not in ("calibration", "last"):
            raise CyberplayerError(f"{where}: {what}.select must be calibration or last")
        kw["select"] = section["select"]
    if "quick" in section:
        if not isinstance(section["quick"], bool):
            raise CyberplayerError(f"{where}: {what}.quick must be true or false")
        kw["quick"] = section["quick"]
    return kw


def _assess_config(table: dict[str, Any], where: str) -> AssessConfig:
    section = _table(table.get("assess", {}), where, "[assess]")
    _check_keys(section, SECTIONS["assess"], where, "assess.")
    kw = _assess_fields(section, where, "assess")
    if "modes" in section:
        modes = section["modes"]
        if isinstance(modes, str):
            modes = [m.strip() for m in modes.split(",") if m.strip()]
        if not isinstance(modes, list) or not all(isinstance(m, str) for m in modes):
            raise CyberplayerError(f"{where}: assess.modes must be a list of modes")
        kw["modes"] = tuple(modes)
    try:
        return AssessConfig(**kw)
    except CyberplayerError as exc:
        raise CyberplayerError(f"{where}: [assess] {exc}") from None


def _options(table: dict[str, Any], where: str) -> dict[str, Any]:
    """The ``[train]`` and ``[emulate]`` options shared by every cell (a sweep trains the
    preset ``emulate`` uses unless ``[train]`` names another)."""
    from cyberplayer.pipelines.emulation import EMULATION_PRESET

    train = _table(table.get("train", {}), where, "[train]")
    _check_keys(train, SECTIONS["train"], where, "train.")
    em = _table(table.get("emulate", {}), where, "[emulate]")
    _check_keys(em, SECTIONS["emulate"], where, "emulate.")
    return {
        "preset": train.get("preset", EMULATION_PRESET),
        "set": _set_items(train.get("set", {}), where, "train.set"),
        "snapshot_every": _int(train.get("snapshot_every", 0), where, "train.snapshot_every"),
        "select": "calibration",
        "quick": False,
        **_emulate_fields(em, where, "emulate"),
    }


def _cell(
    target: Target,
    name: str,
    body: dict[str, Any],
    seed: int,
    width: int,
    opts: dict[str, Any],
    assess: AssessConfig,
    where: str,
    items: dict[str, str],
    check: bool = True,
) -> Cell:
    """One cell; ``items``: its ``set`` values (the options' and the override's)."""
    from cyberplayer.learn.config import RENAMED_PRESETS
    from cyberplayer.learn.dqn import preset as dqn_preset
    from cyberplayer.pipelines.emulation import EMULATION_PRESET

    chosen = body.get("preset", opts["preset"])
    if not isinstance(chosen, str):
        raise CyberplayerError(f"{where}: a preset must be a name, got {chosen!r}")
    cell_id = f"{target.name}-{name}-s{seed:0{width}d}"
    what = f"cell {cell_id}: assess"
    own, em = body.get("assess", {}), body.get("emulate", {})  # checked by _grid
    fields = _assess_fields(own, where, what)
    try:
        assess = replace(assess, **fields)
    except CyberplayerError as exc:
        raise CyberplayerError(f"{where}: {what}: {exc}") from None
    emulate = {**opts, **_emulate_fields(em, where, f"cell {cell_id}: emulate")}
    cell = Cell(
        id=cell_id,
        target=target,
        override=name,
        seed=seed,
        preset=chosen,
        set_items=tuple(items.values()),
        snapshot_every=opts["snapshot_every"],
        select=emulate["select"],
        quick=emulate["quick"],
        assess=assess,
        axes=tuple(body.get("_axes", {}).items()),
    )
    if not check:
        return cell
    try:
        if target.file is None:
            cell.train_config()
            return cell
        if RENAMED_PRESETS.get(chosen, chosen) != EMULATION_PRESET:
            raise CyberplayerError(
                f"emulate trains with the {EMULATION_PRESET} preset, not {chosen!r}; "
                "use set values for the recording targets"
            )
        over = cell.overrides()
        if "target_signature" in over:
            raise CyberplayerError("set target_signature: emulate fits the signature itself")
        dqn_preset(EMULATION_PRESET, **over)
    except CyberplayerError as exc:
        raise CyberplayerError(f"{where}: cell {cell.id}: {exc}") from None
    return cell


def parse_spec(table: dict[str, Any], where: str, text: str = "", path: Path | None = None) -> Spec:
    """Check a spec's table (:func:`load_spec` reads it) and expand its grid into cells."""
    _check_keys(table, tuple(SECTIONS), where, "")
    if "assess" not in table:
        raise CyberplayerError(
            f"{where}: no [assess] table (the stage after training: "
            "blocks, trials, duration, seed, modes)"
        )
    seeds, targets, overrides = _grid(table, where)
    assess = _assess_config(table, where)
    opts = _options(table, where)
    width = len(str(max(seeds)))
    # A cell's configuration does not depend on its seed: each (target, override) is
    # checked once, on its first seed.
    items = {
        name: {
            **opts["set"],
            **_set_items(body.get("set", {}), where, f"grid.overrides.{name}.set"),
        }
        for name, body in overrides.items()
    }
    cells = [
        _cell(t, name, body, s, width, opts, assess, where, items[name], check=k == 0)
        for t in targets
        for name, body in overrides.items()
        for k, s in enumerate(seeds)
    ]
    if repeated := _first_repeat([c.id for c in cells]):
        dup = repeated[0]
        raise CyberplayerError(
            f"{where}: two cells are both named {dup!r}; rename a target or an override"
        )
    return Spec(
        path or Path(where),
        text,
        table,
        tuple(sorted(cells, key=lambda c: c.id)),
        assess,
        tuple(t.name for t in targets),
        _search(table, where) if "search" in table else None,
        tuple(dict.fromkeys(k for body in overrides.values() for k in body.get("_axes", {}))),
    )


def read_table(path: str | Path) -> tuple[dict[str, Any], str]:
    """The TOML table of a spec file and its text, or a one-line error."""
    return read_toml(path, "sweep spec")


def load_spec(path: str | Path) -> Spec:
    """Read and check a sweep spec (see the module's documentation for the format).

    Raises
    ------
    CyberplayerError
        One line naming the file and what is wrong with it.
    """
    table, text = read_table(path)
    return parse_spec(table, str(path), text, Path(path))
