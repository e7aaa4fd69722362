"""A fitted VT as a player: the ``vt.json`` that ``cyberplayer fit-vt`` writes.

``vt.json`` holds, for each of :data:`FITTED` (``omega``, ``theta_p``, ``theta_s``,
``theta_v``), an object whose ``"estimate"`` is the VT's value, the other
:class:`~cyberplayer.game.optimal_control.VTParams` fields under ``"fixed"``, and the
name of its signature file (``"signature"``, beside the file; default
``signature.npz``). :func:`load_vt` is the one reader: every command that names a VT
(``simulate``/``validate``/``assess --vt``, ``train --target``, ``serve``'s VT seats)
plays the fitted VT through it. A folder stands for its ``vt.json``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from cyberplayer.core.errors import CyberplayerError

#: The parameters ``fit-vt`` estimates (each ``{"estimate", "ci90", "identified"}``).
FITTED = ("omega", "theta_p", "theta_s", "theta_v")
#: The file name of a fitted VT in its folder.
VT_FILE = "vt.json"


def vt_file(path: str | Path) -> Path:
    """``path`` itself, or ``path/vt.json`` for a folder (a one-line error when neither
    is a file)."""
    p = Path(path)
    if p.is_dir():
        p = p / VT_FILE
    if not p.is_file():
        raise CyberplayerError(f"{p}: fitted VT file not found")
    return p


def is_vt_file(text: str) -> bool:
    """Whether ``text`` names a fitted VT (a ``.json`` file, or a folder: its ``vt.json``)
    rather than a signature file (a signature is never a folder)."""
    p = Path(text)
    return p.suffix.lower() == ".json" or p.is_dir()


def read_vt(path: str | Path) -> tuple[Path, dict[str, float], Path, str]:
    """``(file, parameters, signature file, name)`` of a fitted VT, every value checked
    (finite, non-negative; the signature file present) without loading the signature."""
    p = vt_file(path)
    try:
        doc = json.loads(p.read_text("utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise CyberplayerError(f"{p}: not a fitted VT file (not JSON: {exc})") from None
    if not isinstance(doc, dict):
        raise CyberplayerError(f"{p}: not a fitted VT file (not a JSON object)")
    values: dict[str, float] = {}
    for k in FITTED:
        entry = doc.get(k)
        if not isinstance(entry, dict) or "estimate" not in entry:
            raise CyberplayerError(f"{p}: not a fitted VT file (no {k} estimate)")
        values[k] = _number(p, k, entry["estimate"])
    fixed = doc.get("fixed") or {}
    if not isinstance(fixed, dict):
        raise CyberplayerError(f"{p}: 'fixed' must be an object of parameters")
    from cyberplayer.game.optimal_control import VTParams

    for k, v in fixed.items():
        if k not in VTParams.names():
            raise CyberplayerError(f"{p}: unknown fixed parameter {k!r}")
        if k not in FITTED:
            values[k] = _number(p, k, v, signed=k in ("alpha", "beta", "gamma"))
    if values.get("eta", 1.0) == 0:
        raise CyberplayerError(f"{p}: eta must be positive, got 0")
    sig = p.parent / str(doc.get("signature") or "signature.npz")
    if not sig.is_file():
        raise CyberplayerError(f"{p}: its signature file {sig.name!r} is missing")
    name = f"VT-{doc.get('participant') or p.parent.name}"
    return p, values, sig, name


def _number(p: Path, key: str, value: Any, *, signed: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CyberplayerError(f"{p}: {key} must be a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x) or (x < 0 and not signed):
        what = "a finite number" if signed else "a finite number >= 0"
        raise CyberplayerError(f"{p}: {key} must be {what}, got {value!r}")
    return x


def load_vt(path: str | Path, *, role: str = "joint_improviser") -> Any:
    """The :class:`~cyberplayer.game.presets.VirtualTrainerSpec` of a ``vt.json`` written
    by ``fit-vt`` (or a folder holding one), its signature loaded from beside it and
    ``role``'s overrides applied (:func:`~cyberplayer.game.presets.role_params`).

    Raises
    ------
    CyberplayerError
        One line: a file that is missing or not JSON, a parameter missing, not finite or
        negative, a signature file missing or unreadable.
    """
    from cyberplayer.game.optimal_control import VTParams
    from cyberplayer.game.presets import VirtualTrainerSpec, role_params
    from cyberplayer.game.signature import load as load_signature

    p, values, sig, name = read_vt(path)
    try:
        params = VTParams(**values)
    except (TypeError, ValueError) as exc:
        raise CyberplayerError(f"{p}: {exc}") from None
    return VirtualTrainerSpec(name, role_params(params, role), load_signature(sig), role=role)


def fitted_vt_record(path: str | Path) -> dict[str, Any]:
    """What a model's metadata records of the fitted VT it was trained to emulate: the
    file, the VT's name, every parameter (``VTParams`` fields), the signature file and
    the SHA-256 of both files."""
    from cyberplayer.game.optimal_control import VTParams
    from cyberplayer.io.files import sha256_file

    p, values, sig, name = read_vt(path)
    try:
        params = VTParams(**values).as_dict()
    except (TypeError, ValueError) as exc:
        raise CyberplayerError(f"{p}: {exc}") from None
    return {
        "file": str(p),
        "name": name,
        "params": {k: float(v) for k, v in params.items()},
        "sha256": sha256_file(p),
        "signature": str(sig),
        "signature_sha256": sha256_file(sig),
    }
