"""Replay of a recorded movement as a motor signature.

A :class:`RecordedSignature` holds one recording resampled to the 0.03 s grid and plays
it back from a random (or zero) offset. A trial longer than what is left of the
recording continues it as a loop with a smooth join (see
:meth:`RecordedSignature.extended`).

Sources
-------
- :meth:`RecordedSignature.from_mirrorgame_mat`: the 18 human signatures published with
  the dyadic mirror-game virtual player of Zhai et al. (``reference1.mat``,
  ``reference2.mat``: struct arrays with fields ``x`` and ``v``, 779 samples each).
- :meth:`RecordedSignature.from_csv`: a CSV with columns ``t,x`` and optionally ``v``.

Units of the mirror-game recordings
-----------------------------------
The positions ``x`` are already on the track (range at most -0.49..0.46, standard
deviation 0.11-0.22), so they are not rescaled. The time base, however, is *not* 0.03 s:
every stored velocity equals the 4th-order central difference of ``x`` with step
exactly 1/13 s (to 1e-15), and the player that published the data replays the 779
samples over 60 s (``interp1(linspace(0, 60, numel(vd)), vd, t)``, a step of 60/778 s,
within 0.3 % of 1/13 s). The recordings are therefore 13 Hz samples of a one-minute
trial, and are resampled here from a 1/13 s step (``sample_period``). Read with a 0.03 s
step instead (as if 779 samples covered 23 s), the first file's movements would have
dominant frequencies of 2-2.7 Hz and velocities 2.6 times too large for the stored ``v``.

Examples
--------
A 12 s recording replayed for a 60 s trial from its first sample:

>>> import numpy as np
>>> t = np.arange(400) * 0.03
>>> rec = RecordedSignature(0.3 * np.sin(2 * np.pi * 0.5 * t), name="sine", random_start=False)
>>> x, v = rec.generate(60.0, np.random.default_rng(0))
>>> x.shape, bool(np.array_equal(x[:300], rec.position[:300]))
((2010,), True)
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cyberplayer.core.constants import DT, X_MAX, n_steps
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.core.limits import require_memory
from cyberplayer.game.signature import _dsp, _io

__all__ = ["MIN_SAMPLES", "MIRRORGAME_SAMPLE_PERIOD", "RecordedSignature"]

#: Sampling step of the mirror-game recordings, seconds (implied by their stored velocity).
MIRRORGAME_SAMPLE_PERIOD: float = 1.0 / 13.0
#: Shortest usable recording after resampling to 0.03 s (1 s; also >= the 5-point stencil).
MIN_SAMPLES: int = 34
#: Longest step between two samples of a usable recording, seconds: the players' motion
#: (up to about 1 Hz) is lost at one sample a second or fewer, and a file whose time
#: stamps are in milliseconds would otherwise be upsampled 1000-fold.
MAX_SAMPLE_PERIOD: float = 1.0
#: Largest |velocity| of a recording, track units per second (the track is 1 long).
MAX_SPEED: float = 1000.0
#: Relative tolerance on the deviation of time stamps from a uniform grid.
_GRID_TOL: float = 0.01
#: Tolerance on |x| beyond the track half-length (rounding in files).
_TRACK_TOL: float = 1e-9

_NPZ_KIND = "recorded"


def _cells(p: Path, lineno: int, line: str) -> list[str]:
    """The comma-separated fields of one CSV line (a malformed line: one clear error)."""
    try:
        return next(csv.reader([line]))
    except csv.Error as exc:
        raise CyberplayerError(f"{p}: line {lineno} is not a CSV row ({exc})") from None


def _resample(values: NDArray[np.float64], period: float, n_out: int) -> NDArray[np.float64]:
    """Linear interpolation from a ``period`` grid onto the first ``n_out`` 0.03 s steps."""
    require_memory(32.0 * n_out, f"resampling a recording of {n_out * DT:.4g} s to 0.03 s steps")
    t_in = np.arange(values.size) * period
    return np.interp(np.arange(n_out) * DT, t_in, values)


def _n_resampled(n_in: int, period: float) -> int:
    """Number of 0.03 s samples within a recording of ``n_in`` samples every ``period``."""
    return math.floor((n_in - 1) * period / DT + 1e-9) + 1


class RecordedSignature:
    """A recorded trajectory replayed as a signature.

    Parameters
    ----------
    position : array_like, shape (L,)
        Position every 0.03 s, track units, within [-0.5, 0.5]; ``L >= 34`` (1 s).
    velocity : array_like, shape (L,), optional
        Velocity, track units per second; by default the
        :func:`~cyberplayer.game.signature._dsp.finite_difference_velocity` of ``position``.
    name : str
        Identifier.
    random_start : bool
        Start each trial at an offset drawn uniformly from the loop (``rng.integers``);
        ``False`` always starts at the first sample and draws nothing from ``rng``.
    crossfade_s : float
        Length of the smooth join of the loop, seconds (1 s; at most a quarter of the
        recording).

    Notes
    -----
    The recording is replayed as is (no filtering): it already is a movement.
    """

    __slots__ = (
        "_crossfade_s",
        "_loop_position",
        "_loop_velocity",
        "_name",
        "_position",
        "_random_start",
        "_velocity",
    )

    def __init__(
        self,
        position: ArrayLike,
        velocity: ArrayLike | None = None,
        *,
        name: str = "recorded",
        random_start: bool = True,
        crossfade_s: float = 1.0,
    ) -> None:
        x = np.array(position, dtype=np.float64)
        if x.ndim != 1:
            raise CyberplayerError(f"recorded position must be 1-D, got shape {x.shape}")
        if x.size < MIN_SAMPLES:
            raise CyberplayerError(
                f"recording too short: {x.size} samples at 0.03 s, need at least "
                f"{MIN_SAMPLES} (1 s)"
            )
        if not np.all(np.isfinite(x)):
            raise CyberplayerError("recorded position contains NaN or infinite values")
        if np.max(np.abs(x)) > X_MAX + _TRACK_TOL:
            raise CyberplayerError(
                f"recorded position leaves the track [-0.5, 0.5] (max |x| = "
                f"{np.max(np.abs(x)):.4g}); rescale it"
            )
        if velocity is None:
            v = _dsp.finite_difference_velocity(x, DT)
        else:
            v = np.array(velocity, dtype=np.float64)
            if v.shape != x.shape:
                raise CyberplayerError(
                    f"recorded velocity has shape {v.shape}, position has {x.shape}"
                )
            if not np.all(np.isfinite(v)):
                raise CyberplayerError("recorded velocity contains NaN or infinite values")
            if np.max(np.abs(v)) > MAX_SPEED:
                raise CyberplayerError(
                    f"recorded velocity reaches {np.max(np.abs(v)):.3g} track units/s, beyond "
                    f"{MAX_SPEED:g} (the whole track in a millisecond): not a player's motion"
                )
        if not (math.isfinite(crossfade_s) and crossfade_s >= 0):
            raise CyberplayerError(
                f"crossfade must be a non-negative number of seconds, got {crossfade_s!r}"
            )
        loop_x, loop_v = self._make_loop(x, v, crossfade_s)
        for arr in (x, v, loop_x, loop_v):
            arr.setflags(write=False)
        self._position = x
        self._velocity = v
        self._loop_position = loop_x
        self._loop_velocity = loop_v
        self._name = str(name)
        self._random_start = bool(random_start)
        self._crossfade_s = float(crossfade_s)

    @property
    def name(self) -> str:
        """Identifier of the recording."""
        return self._name

    @property
    def random_start(self) -> bool:
        """Whether :meth:`generate` draws a random start offset (else starts at sample 0)."""
        return self._random_start

    @property
    def crossfade_s(self) -> float:
        """Length of the smooth join of the loop, seconds."""
        return self._crossfade_s

    @property
    def position(self) -> NDArray[np.float64]:
        """Recorded position every 0.03 s, shape ``(L,)``, read-only."""
        return self._position

    @property
    def velocity(self) -> NDArray[np.float64]:
        """Recorded (or finite-difference) velocity every 0.03 s, shape ``(L,)``, read-only."""
        return self._velocity

    def __repr__(self) -> str:
        return (
            f"RecordedSignature(name={self.name!r}, samples={self.n_samples}, "
            f"duration_s={self.n_samples * DT:.2f}, random_start={self.random_start})"
        )

    @property
    def n_samples(self) -> int:
        """Length ``L`` of the recording in 0.03 s samples."""
        return int(self._position.size)

    @property
    def loop_length(self) -> int:
        """Period ``P = L - M`` of the looped continuation, samples."""
        return int(self._loop_position.size)

    @staticmethod
    def _make_loop(
        x: NDArray[np.float64], v: NDArray[np.float64], crossfade_s: float
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """One period of the looped recording, with the tail cross-faded into the head.

        With ``M`` crossfade samples and ``P = L - M``, the period is ``c[k] = x[k]`` for
        ``k >= M`` and, for ``k < M``, ``c[k] = w[k] x[k] + (1 - w[k]) x[P + k]`` with the
        raised cosine ``w[k] = (1 - cos(pi (k + 1/2) / M)) / 2``. So ``c`` runs
        ``x[M] .. x[P - 1]`` and then, through the join, continues from ``x[P]`` (where
        the recording went next) back into ``x[M]``. The velocity is the exact
        derivative of that blend: ``w v[k] + (1 - w) v[P + k] + w' (x[k] - x[P + k])``.
        """
        n = x.size
        m = min(round(crossfade_s / DT), n // 4)
        if m == 0:
            return x.copy(), v.copy()
        p = n - m
        k = np.arange(m)
        arg = np.pi * (k + 0.5) / m
        w = 0.5 - 0.5 * np.cos(arg)
        dw = 0.5 * np.pi / (m * DT) * np.sin(arg)  # dw/dt, 1/s
        head_x, tail_x = x[:m], x[p:]
        loop_x = x[:p].copy()
        loop_v = v[:p].copy()
        loop_x[:m] = w * head_x + (1.0 - w) * tail_x
        loop_v[:m] = w * v[:m] + (1.0 - w) * v[p:] + dw * (head_x - tail_x)
        return loop_x, loop_v

    def extended(self, n: int, offset: int = 0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Samples ``offset .. offset + n - 1`` of the recording continued forever.

        Sample ``k`` of the continuation is the recording's ``x[k]`` for ``k < P`` and
        the loop period ``c[k mod P]`` afterwards (see :meth:`_make_loop`): the recording
        itself up to the start of the join, then the smooth loop. With ``offset = 0``
        and ``n <= P`` this is the recording, untouched.
        """
        if n < 0 or offset < 0:
            raise ValueError(f"need n >= 0 and offset >= 0, got n={n}, offset={offset}")
        p = self.loop_length
        idx = offset + np.arange(n)
        first_pass = idx < p
        head = np.minimum(idx, p - 1)
        wrapped = idx % p
        x = np.where(first_pass, self._position[head], self._loop_position[wrapped])
        v = np.where(first_pass, self._velocity[head], self._loop_velocity[wrapped])
        return x, v

    def generate(
        self, duration_s: float, rng: np.random.Generator
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Replay ``n_steps(duration_s)`` samples from a random (or zero) offset.

        ``rng`` draws the offset, uniform on ``0 .. P - 1`` (one ``rng.integers`` call),
        when ``random_start``; see :meth:`Signature.generate`.
        """
        n = n_steps(duration_s)
        offset = int(rng.integers(self.loop_length)) if self.random_start else 0
        return self.extended(n, offset)

    # -- sources ------------------------------------------------------------------------

    @classmethod
    def from_samples(
        cls,
        position: ArrayLike,
        velocity: ArrayLike | None = None,
        *,
        sample_period: float = DT,
        name: str = "recorded",
        random_start: bool = True,
    ) -> RecordedSignature:
        """Build from uniformly sampled data, resampling to 0.03 s by linear interpolation.

        Parameters
        ----------
        position : array_like, shape (L,)
            Positions every ``sample_period`` seconds.
        velocity : array_like, shape (L,), optional
            Velocities on the same grid (else finite differences after resampling).
        sample_period : float
            Seconds between samples. Within 0.1 % of 0.03 s the samples are used as they
            are; otherwise both series are interpolated linearly onto ``0, 0.03, ...``
            up to the last sample time.
        """
        if not (math.isfinite(sample_period) and sample_period > 0):
            raise CyberplayerError(f"sample period must be positive, got {sample_period!r}")
        x = np.asarray(position, dtype=np.float64)
        v = None if velocity is None else np.asarray(velocity, dtype=np.float64)
        if x.ndim != 1 or x.size < 2:
            raise CyberplayerError(f"recording must be 1-D with >= 2 samples, got {x.shape}")
        if v is not None and v.shape != x.shape:
            raise CyberplayerError(f"recorded velocity has shape {v.shape}, position {x.shape}")
        if abs(sample_period / DT - 1.0) > 1e-3:
            n_out = _n_resampled(x.size, sample_period)
            x = _resample(x, sample_period, n_out)
            v = None if v is None else _resample(v, sample_period, n_out)
        if sample_period > MAX_SAMPLE_PERIOD:
            raise CyberplayerError(
                f"one sample every {sample_period:.4g} s is too slow for the motion "
                f"(at most {MAX_SAMPLE_PERIOD:g} s between samples); time stamps in "
                "milliseconds? give them in seconds"
            )
        return cls(x, v, name=name, random_start=random_start)

    @classmethod
    def from_mirrorgame_mat(
        cls,
        path: str | os.PathLike[str],
        index: int,
        *,
        sample_period: float = MIRRORGAME_SAMPLE_PERIOD,
        random_start: bool = True,
    ) -> RecordedSignature:
        """Read recording ``index`` (0-based) of a mirror-game ``referenceN.mat``.

        Parameters
        ----------
        path : path-like
            ``reference1.mat`` or ``reference2.mat``: one struct-array variable whose
            elements have fields ``x`` (position) and ``v`` (velocity).
        index : int
            Element of the struct array, 0-based (the original player's "signature"
            choice 1..9 is index 0..8 of ``reference1``, 10..18 index 0..8 of
            ``reference2``).
        sample_period : float
            Seconds between samples: 1/13 s (see the module docstring); pass 0.03 to
            read the samples as 0.03 s apart.
        random_start : bool
            See :class:`RecordedSignature`.

        Raises
        ------
        CyberplayerError
            Missing or unreadable file, no struct array with ``x`` and ``v``, index out of
            range, malformed or non-finite series.
        """
        variables = _io.read_mat(path)
        stem = Path(path).stem
        candidates = [stem, *sorted(k for k in variables if k != stem)]
        records: Any = None
        for key in candidates:
            value = variables.get(key)
            items: Any = np.atleast_1d(np.asarray(value, dtype=object)) if value is not None else []
            if len(items) and all(hasattr(r, "x") and hasattr(r, "v") for r in items):
                records = items
                break
        if records is None:
            raise CyberplayerError(f"{path}: no struct array with fields 'x' and 'v'")
        if isinstance(index, bool) or not isinstance(index, int | np.integer):
            raise CyberplayerError(f"{path}: recording index must be an integer, got {index!r}")
        if not 0 <= index < len(records):
            raise CyberplayerError(
                f"{path}: recording index {index} out of range 0..{len(records) - 1}"
            )
        rec = records[int(index)]
        x = _io.real_array(rec.x, f"{path}: recording {index}").ravel()
        v = _io.real_array(rec.v, f"{path}: recording {index}").ravel()
        if x.shape != v.shape:
            raise CyberplayerError(
                f"{path}: recording {index} has {x.size} positions but {v.size} velocities"
            )
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(v))):
            raise CyberplayerError(f"{path}: recording {index} contains NaN or infinite values")
        try:
            return cls.from_samples(
                x,
                v,
                sample_period=sample_period,
                name=f"{stem}[{int(index)}]",
                random_start=random_start,
            )
        except CyberplayerError as exc:
            raise CyberplayerError(f"{path}: recording {index}: {exc}") from exc

    @classmethod
    def from_csv(
        cls,
        path: str | os.PathLike[str],
        *,
        position_scale: float = 1.0,
        random_start: bool = True,
    ) -> RecordedSignature:
        """Read a CSV recording with a header naming ``t``, ``x`` and optionally ``v``.

        Parameters
        ----------
        path : path-like
            Comma-separated text; the first non-empty line is the header (column names
            are case-insensitive, in any order; other columns are ignored). ``t`` in
            seconds, ``x`` in track units (times ``position_scale``), ``v`` in track
            units per second (times ``position_scale``).
        position_scale : float
            Factor applied to ``x`` and ``v`` (e.g. 0.1 for data on [-5, 5]).
        random_start : bool
            See :class:`RecordedSignature`.

        Notes
        -----
        Time stamps must increase strictly and be uniform: every ``t`` within 1 % of a
        step of the grid ``t[0] + k * (t[-1] - t[0]) / (n - 1)`` (so that rounded time
        stamps pass). A step other than 0.03 s is resampled by linear interpolation. The
        recording must last at least 1 s; without ``v`` the velocity is the 4th-order
        finite difference of the resampled position.

        Raises
        ------
        CyberplayerError
            Missing file, missing column, a row that is not numbers, NaN or infinite
            values, non-increasing or non-uniform time stamps, fewer than 5 rows or less
            than 1 s, positions outside [-0.5, 0.5].
        """
        p = _io.require_file(path)
        try:
            text = p.read_text(encoding="utf-8-sig")
        except (OSError, UnicodeDecodeError) as exc:
            raise CyberplayerError(f"{p}: cannot read as text ({exc})") from exc
        lines = [(i + 1, ln) for i, ln in enumerate(text.splitlines()) if ln.strip()]
        if not lines:
            raise CyberplayerError(f"{p}: empty file (expected a header t,x[,v])")
        header_line, header = lines[0]
        names = [h.strip().lower() for h in _cells(p, header_line, header)]
        columns: dict[str, int] = {}
        for col in ("t", "x", "v"):
            if names.count(col) > 1:
                raise CyberplayerError(f"{p}: column {col!r} appears twice in the header")
            if col in names:
                columns[col] = names.index(col)
        for col in ("t", "x"):
            if col not in columns:
                raise CyberplayerError(
                    f"{p}: missing column {col!r} (header line {header_line} must name t, x "
                    f"and optionally v; found {', '.join(names)})"
                )
        width = max(columns.values()) + 1
        rows: list[list[float]] = []
        for lineno, line in lines[1:]:
            cells = _cells(p, lineno, line)
            if len(cells) < width:
                raise CyberplayerError(f"{p}: line {lineno} has {len(cells)} fields, need {width}")
            try:
                rows.append([float(cells[columns[c]]) for c in columns])
            except ValueError as exc:
                raise CyberplayerError(f"{p}: line {lineno} is not numeric ({exc})") from exc
        data = np.array(rows, dtype=np.float64).reshape(-1, len(columns))
        if data.shape[0] < 5:
            raise CyberplayerError(f"{p}: too few rows ({data.shape[0]}; need at least 5)")
        order = list(columns)
        for j, col in enumerate(order):
            bad = ~np.isfinite(data[:, j])
            if np.any(bad):
                lineno = lines[1 + int(np.flatnonzero(bad)[0])][0]
                raise CyberplayerError(
                    f"{p}: NaN or infinite value in column {col!r} (line {lineno})"
                )
        t = data[:, order.index("t")]
        steps = np.diff(t)
        if np.any(steps <= 0):
            i = int(np.flatnonzero(steps <= 0)[0])
            raise CyberplayerError(
                f"{p}: time stamps must increase strictly (t = {t[i]:g} then {t[i + 1]:g} "
                f"at line {lines[2 + i][0]})"
            )
        period = float((t[-1] - t[0]) / (t.size - 1))
        deviation = np.abs(t - (t[0] + period * np.arange(t.size)))
        if np.max(deviation) > _GRID_TOL * period:
            raise CyberplayerError(
                f"{p}: non-uniform time stamps (steps from {steps.min():g} to "
                f"{steps.max():g} s); resample to a uniform grid first"
            )
        if t[-1] - t[0] < (MIN_SAMPLES - 1) * DT:
            raise CyberplayerError(
                f"{p}: recording too short ({t[-1] - t[0]:g} s; need at least 1 s)"
            )
        if not (math.isfinite(position_scale) and position_scale > 0):
            raise CyberplayerError(f"position scale must be positive, got {position_scale!r}")
        x = data[:, order.index("x")] * position_scale
        v = data[:, order.index("v")] * position_scale if "v" in columns else None
        try:
            return cls.from_samples(
                x, v, sample_period=period, name=p.stem, random_start=random_start
            )
        except CyberplayerError as exc:
            raise CyberplayerError(f"{p}: {exc}") from exc

    # -- files --------------------------------------------------------------------------

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the (resampled) recording to a compressed ``.npz`` (see :meth:`load`)."""
        return _io.write_npz(
            path,
            _NPZ_KIND,
            name=np.asarray(self.name),
            position=self._position,
            velocity=self._velocity,
            random_start=np.asarray(self.random_start),
            crossfade_s=np.asarray(self.crossfade_s),
        )

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> RecordedSignature:
        """Read a recording written by :meth:`save`."""
        data = _io.read_npz(path, _NPZ_KIND, required=("position",))
        try:
            return cls(
                data["position"],
                data.get("velocity"),
                name=_io.npz_scalar(data, "name", Path(path).stem, str),
                random_start=_io.npz_scalar(data, "random_start", True, bool),
                crossfade_s=_io.npz_scalar(data, "crossfade_s", 1.0, float),
            )
        except CyberplayerError as exc:
            raise CyberplayerError(f"{path}: {exc}") from exc
