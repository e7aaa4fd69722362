"""Saved cyber-player models: ``model.pt`` (PyTorch) with its metadata inside.

The file is ``torch.save`` of a plain dictionary (readable with ``torch.load(...,
weights_only=True)``)::

    {"format": "cyberplayer-dqn", "format_version": 1,
     "state_dict": QNetwork.state_dict(),
     "metadata": {"max_neighbours", "actions", "layer_sizes", "activation",
                  "input_scaling": {"xoffset", "gain", "ymin"}, "preset", "config",
                  "seed", "cyberplayer_version", ...}}

:func:`load_policy` turns it into a :class:`~cyberplayer.policy.MLPPolicy`, the NumPy
policy every consumer uses (validation, the environment, live play).
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

import numpy as np

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.io.files import atomic_write_bytes
from cyberplayer.policy import ACTIONS, MinMaxScaling, MLPPolicy, Policy, action_scale
from cyberplayer.policy.actuation import Actuation
from cyberplayer.policy.observation import observation_size

FORMAT = "cyberplayer-dqn"


def save_model(path: str | Path, policy: MLPPolicy, metadata: dict[str, Any]) -> Path:
    """Write ``policy`` (weights, scaling) and ``metadata`` to ``path`` atomically."""
    import torch

    from cyberplayer.learn.qnet import QNetwork

    sizes = policy.layer_sizes
    net = QNetwork(sizes[0], sizes[-1], sizes[1:-1])
    net.set_flat([a for pair in zip(policy.weights, policy.biases, strict=True) for a in pair])
    meta = dict(metadata)
    meta.setdefault("max_neighbours", policy.max_neighbours)
    meta.setdefault("signature_inputs", policy.signature_inputs)
    meta.setdefault("actions", np.asarray(policy.actions).tolist())
    meta.setdefault("layer_sizes", list(sizes))
    meta.setdefault("activation", "tanh")
    if policy.input_scaling is not None:
        meta["input_scaling"] = policy.input_scaling.to_dict()
    state = net.state_dict()
    payload = {
        "format": FORMAT,
        "format_version": 1,
        "state_dict": state,
        "metadata": meta,
        "sha256": content_hash(state, meta),
    }
    buf = io.BytesIO()
    torch.save(payload, buf)
    path = Path(path)
    atomic_write_bytes(path, buf.getvalue())
    return path


def content_hash(state_dict: dict[str, Any], metadata: dict[str, Any]) -> str:
    """SHA-256 of a model's weights (float32 bytes, in key order) and metadata (canonical
    JSON): written into ``model.pt`` and checked on load, so a changed byte is refused
    even where the zip container's CRC does not catch it."""
    import hashlib
    import json

    h = hashlib.sha256()
    for key in sorted(state_dict):
        h.update(key.encode())
        h.update(np.ascontiguousarray(state_dict[key].detach().cpu().numpy(), np.float32).tobytes())
    h.update(json.dumps(metadata, sort_keys=True, default=str).encode())
    return h.hexdigest()


def load_policy(
    path: str | os.PathLike[str],
    *,
    max_neighbours: int | None = None,
    trust_unhashed: bool = False,
) -> Policy:
    """Load a cyber-player policy from a file.

    Parameters
    ----------
    path : path
        A ``model.pt`` written by ``cyberplayer train`` (or :func:`save_model`), or the
        authors' MATLAB network (``.mat``, via :func:`cyberplayer.policy.interop.load_matlab_qnet`).
    max_neighbours : int, optional
        Refuse a model made for another number of neighbour slots ``N``.
    trust_unhashed : bool
        Load a ``model.pt`` that carries no content hash (refused otherwise: a file
        whose hash entry was deleted could hold any weights).

    Returns
    -------
    Policy
        With ``q_values(obs)`` and ``act(obs, rng=None, epsilon=0.0)``.

    Raises
    ------
    CyberplayerError
        Missing, corrupted or foreign file; a model for another ``N`` or another action set.
    """
    p = Path(path)
    if not p.is_file():
        raise CyberplayerError(f"model file {str(p)!r} not found")
    if p.suffix.lower() == ".mat":
        from cyberplayer.policy.interop import load_matlab_qnet

        policy: Policy = load_matlab_qnet(p)
    else:
        policy = _load_torch(p, trust_unhashed)
    if max_neighbours is not None and policy.max_neighbours != max_neighbours:
        raise CyberplayerError(
            f"{p}: model was trained for N = {policy.max_neighbours} neighbour slots, "
            f"not N = {max_neighbours}"
        )
    return policy


def _load_torch(p: Path, trust_unhashed: bool = False) -> MLPPolicy:
    import pickle
    import zipfile

    import torch

    try:
        payload = torch.load(p, map_location="cpu", weights_only=True)
    except (
        RuntimeError,
        pickle.UnpicklingError,
        zipfile.BadZipFile,
        EOFError,
        ValueError,
        OSError,
        IndexError,
        KeyError,
        TypeError,
    ) as exc:
        reason = str(exc).splitlines()[0][:120] if str(exc) else type(exc).__name__
        raise CyberplayerError(f"{p}: not a readable model file ({reason})") from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CyberplayerError(f"{p}: not a cyberplayer model (no '{FORMAT}' format tag)")
    meta = payload.get("metadata", {})
    sd = payload.get("state_dict", {})
    if not isinstance(meta, dict) or not isinstance(sd, dict):
        raise CyberplayerError(f"{p}: model file is incomplete (no metadata or weights)")
    stored = payload.get("sha256")  # files of versions before 0.3 carry none
    if stored is None and not trust_unhashed:
        # Integrity that cannot be switched off by deleting one entry: an unhashed file is
        # refused unless the caller vouches for it (--trust-unhashed).
        raise CyberplayerError(
            f"{p}: model file has no content hash (written before version 0.3, or its hash "
            "was removed); load it only if you trust it, with --trust-unhashed"
        )
    if stored is not None:
        try:
            ok = content_hash(sd, meta) == stored
        except (AttributeError, TypeError, ValueError, RuntimeError):
            ok = False
        if not ok:
            raise CyberplayerError(f"{p}: model file is corrupted (content hash mismatch)")
    try:
        actions = np.asarray(meta["actions"], dtype=float)
        # Files written before version 0.2 name the slot count N "n_neighbours".
        n = int(meta["max_neighbours"] if "max_neighbours" in meta else meta["n_neighbours"])
        sizes = [int(s) for s in meta["layer_sizes"]]
        scaling = meta.get("input_scaling")
        n_layers = len(sizes) - 1
        weights = [sd[f"layers.{k}.weight"].double().numpy() for k in range(n_layers)]
        biases = [sd[f"layers.{k}.bias"].double().numpy() for k in range(n_layers)]
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise CyberplayerError(
            f"{p}: model file is incomplete ({exc!r} missing or malformed)"
        ) from None
    action_scale(actions, f"{p}: model")
    try:
        Actuation.from_dict(meta.get("actuation"))
    except CyberplayerError as exc:
        raise CyberplayerError(f"{p}: model {exc}") from None
    if meta.get("activation", "tanh") != "tanh":
        raise CyberplayerError(f"{p}: unsupported activation {meta.get('activation')!r}")
    _check_model(p, meta, n, sizes, weights, biases)
    return MLPPolicy(
        weights=weights,
        biases=biases,
        max_neighbours=n,
        actions=actions,
        input_scaling=_scaling(p, scaling, sizes[0]) if scaling else None,
        name=str(meta.get("name", f"cyberplayer-dqn:{p.name}")),
        metadata=dict(meta),
        signature_inputs=int(meta.get("signature_inputs", 0)),
    )


def _scaling(p: Path, block: Any, size: int) -> MinMaxScaling:
    """A model's ``input_scaling`` block as a :class:`MinMaxScaling`: exactly the fields
    ``xoffset``, ``gain`` (``size`` finite numbers each) and ``ymin`` (one finite number)."""
    fields = {"xoffset", "gain", "ymin"}
    where = f"{p}: model's input_scaling"
    if not isinstance(block, dict):
        raise CyberplayerError(f"{where} must be a mapping, got {type(block).__name__}")
    if set(block) != fields:
        extra, missing = sorted(set(block) - fields), sorted(fields - set(block))
        raise CyberplayerError(
            f"{where} must have the fields gain, xoffset and ymin"
            + (f"; unknown: {', '.join(map(str, extra))}" if extra else "")
            + (f"; missing: {', '.join(missing)}" if missing else "")
        )
    values: dict[str, Any] = {}
    for key, shape in (("xoffset", (size,)), ("gain", (size,)), ("ymin", ())):
        raw = block[key]
        ok = isinstance(raw, int | float | list | tuple) and not isinstance(raw, bool)
        try:
            a = np.asarray(raw, dtype=float) if ok else None
        except (TypeError, ValueError):
            a = None
        if a is None or a.shape != shape or not np.isfinite(a).all():
            want = f"{size} finite numbers" if shape else "one finite number"
            raise CyberplayerError(f"{where} field {key!r} must be {want}, got {raw!r:.60}")
        values[key] = a if shape else float(a)
    return MinMaxScaling(**values)


def _check_model(
    p: Path, meta: dict[str, Any], n: int, sizes: list[int], weights: list[Any], biases: list[Any]
) -> None:
    """Shapes, values and leads of a loaded model agree with each other (one line if not)."""
    lead = meta.get("signature_lead", 0)
    sig = meta.get("signature_inputs", 0)
    if not (isinstance(lead, int) and not isinstance(lead, bool) and 0 <= lead <= 20_000):
        raise CyberplayerError(f"{p}: signature_lead must be a whole number >= 0, got {lead!r}")
    if sig not in (0, 1, True, False) or not 1 <= n <= 1024:
        raise CyberplayerError(f"{p}: bad signature_inputs {sig!r} or max_neighbours {n}")
    if sizes[0] != observation_size(n, int(sig)) or sizes[-1] != ACTIONS.size:
        raise CyberplayerError(
            f"{p}: layer sizes {sizes} do not fit N = {n} and {ACTIONS.size} actions"
        )
    for k, (w, b) in enumerate(zip(weights, biases, strict=True)):
        if w.shape != (sizes[k + 1], sizes[k]) or b.shape != (sizes[k + 1],):
            raise CyberplayerError(
                f"{p}: layer {k} has shape {w.shape}, expected {(sizes[k + 1], sizes[k])}"
            )
        if not (np.isfinite(w).all() and np.isfinite(b).all()):
            raise CyberplayerError(f"{p}: layer {k} has non-finite weights")


def trained_target_vt(metadata: dict[str, Any], model_path: str | Path | None = None) -> str | None:
    """The fitted VT's file (``vt.json``) a CP was trained to emulate, or ``None``.

    As :func:`trained_target_signature` does for the signature: the recorded path
    (``config.target_vt``) when it is there with the recorded SHA-256
    (``target_vt.sha256``), else a ``vt.json`` of that content in the model's folder or its
    parent (a folder moved, or written atomically under another name: ``study analyse``
    trains in ``participants/<id>/cp/`` beside the ``vt.json``). When none is found, the
    recorded path (its reader gives the one-line error)."""
    from cyberplayer.io.files import sha256_file

    recorded = str((metadata.get("config") or {}).get("target_vt") or "")
    if not recorded:
        return None
    sha = (metadata.get("target_vt") or {}).get("sha256")
    candidates = [Path(recorded)]
    if model_path is not None:
        here = Path(model_path).resolve().parent
        candidates += [here / "vt.json", here.parent / "vt.json"]
    for c in candidates:
        if c.is_file() and (sha is None or sha256_file(c) == sha):
            return str(c)
    return recorded


def trained_signature_file(
    metadata: dict[str, Any], model_path: str | Path | None = None
) -> Path | None:
    """The file of the signature a CP was trained against (:func:`trained_target_signature`'s
    search), or ``None`` when there is none or it is not found."""
    from cyberplayer.io.files import sha256_file

    recorded = metadata.get("config", {}).get("target_signature") or ""
    if not recorded:
        return None
    sha = metadata.get("target_signature_sha256")
    candidates = [Path(recorded)]
    if model_path is not None:
        here = Path(model_path).resolve().parent
        for folder in (here, here.parent):
            candidates += [folder / "signature.npz", folder / Path(recorded).name]
    for c in candidates:
        if c.is_file() and (sha is None or sha256_file(c) == sha):
            return c
    return None


def trained_target_signature(metadata: dict[str, Any], model_path: str | Path | None = None) -> Any:
    """The motor signature a CP was trained to emulate, or ``None`` for a built-in target.

    A signature-driven CP needs its own draws of that signature when it plays. The model
    stores the signature's path (``config.target_signature``) and its SHA-256; when the
    path is gone (the folder was moved or copied), a file with the same content is looked
    for beside the model: ``signature.npz`` or the original file name, in the model's
    folder or its parent (the layout of ``cyberplayer emulate``).

    Raises
    ------
    CyberplayerError
        If no file with the recorded content is found.
    """
    from cyberplayer.game.signature import load as load_signature

    recorded = metadata.get("config", {}).get("target_signature") or ""
    if not recorded:
        return None
    found = trained_signature_file(metadata, model_path)
    if found is not None:
        return load_signature(found)
    raise CyberplayerError(
        f"the cyber player was trained against the signature {recorded!r}, which is not there "
        "any more (nor, with the same content, as signature.npz beside the model): put it back "
        "or copy it beside the model"
    )
