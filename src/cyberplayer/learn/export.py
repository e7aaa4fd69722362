"""Export a cyber player's Q-function to ONNX or TorchScript, input scaling included.

The exported graph is :class:`~cyberplayer.learn.qnet.PolicyNetwork`: it takes the raw
observation laid out as in :mod:`cyberplayer.policy` (input ``obs``, shape
``(batch, 4N [+ 1])``, any batch size) and returns the Q-values (output ``q``, shape
``(batch, n_actions)``), the min-max input scaling and any output un-scaling folded in,
so that a runtime needs no preprocessing. The greedy action is ``argmax(q)`` (ties to the
lowest index), the acceleration ``actions[argmax(q)]`` in units/s^2, for a model of the
paper's actuation. The file records the model's actuation
(:mod:`cyberplayer.policy.actuation`, metadata ``actuation``): with decoding
``"continuous"`` the commanded acceleration is ``-c1 / (2 c2)`` clipped to the action
range (``actions[argmax(q)]`` where ``c2 >= 0``), ``c1 = vertex_rows[0] . q`` and
``c2 = vertex_rows[1] . q`` (metadata ``vertex_rows``); a lag ``tau_s`` or a jerk limit
is then applied to the command as :class:`~cyberplayer.policy.actuation.Actuator` does.
With decoding ``"regression"`` the command is ``q . w + w0`` clipped to the action range,
``regression_row = [*w, w0]``.

Each file carries its provenance (:func:`export_metadata`): the model's content hash,
the action set, the names of the inputs. ONNX stores it as ``metadata_props`` (lists as
JSON text), TorchScript as the extra file ``cyberplayer.json``; :func:`read_metadata`
reads either.

ONNX files are written by PyTorch's TorchScript-based exporter (``torch.onnx.export(...,
dynamo=False)``), which needs only the ``onnx`` package; the newer ``torch.export``-based
one also needs ``onnxscript``, for the same graph here.
"""

from __future__ import annotations

import contextlib
import io
import json
import tempfile
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.policy import MLPPolicy, Policy
from cyberplayer.policy.actuation import actuation_of, regression_row, vertex_rows
from cyberplayer.policy.observation import build_observation, input_names

__all__ = [
    "DTYPES",
    "FORMATS",
    "ExportResult",
    "export_metadata",
    "export_model",
    "export_policy",
    "input_names",
    "random_observations",
    "read_metadata",
]

#: Export formats: ``onnx`` (any ONNX runtime) and ``torchscript`` (``torch.jit.load``).
FORMATS = ("onnx", "torchscript")
#: Precisions of the exported weights and input: float64 gives ``q_values`` to ~1e-15.
DTYPES = ("float64", "float32")
#: Names of the graph's input and output tensors.
INPUT, OUTPUT = "obs", "q"
#: ONNX operator set: old enough for every current runtime.
OPSET = 17
#: The TorchScript extra file holding the metadata.
EXTRA_FILE = "cyberplayer.json"


@dataclass(frozen=True)
class ExportResult:
    """What :func:`export_model` wrote."""

    #: The exported file.
    path: Path
    #: ``onnx`` or ``torchscript``.
    format: str
    #: The metadata stored in the file (:func:`export_metadata`).
    metadata: dict[str, Any] = field(default_factory=dict)
    #: Largest ``|Q_export - q_values|`` on :func:`random_observations` (the written bytes
    #: run by ONNX Runtime or ``torch.jit.load``); None when ONNX Runtime is not installed.
    max_abs_error: float | None = None


def random_observations(policy: Policy, n: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """``n`` observations of the kinds the game produces: positions uniform on the track
    [-0.5, 0.5], velocities (and the signature input) standard normal, units/s."""
    shape = (n, policy.max_neighbours)
    x, v, y, vy = (
        rng.uniform(-0.5, 0.5, n),
        rng.normal(size=n),
        rng.uniform(-0.5, 0.5, shape),
        rng.normal(size=shape),
    )
    sigma = rng.normal(size=n) if policy.signature_inputs else None
    return build_observation(x, v, y, vy, sigma=sigma)


def export_metadata(policy: MLPPolicy, model_sha256: str, dtype: str) -> dict[str, Any]:
    """What an exported file records about its model (JSON-ready)."""
    from cyberplayer.core.version import __version__

    actuation = actuation_of(policy)
    return {
        "producer": f"cyberplayer {__version__}",
        "model_sha256": model_sha256,
        "model_name": policy.name,
        "actions": policy.actions.tolist(),
        "input": INPUT,
        "output": OUTPUT,
        "input_names": input_names(policy.max_neighbours, policy.signature_inputs),
        "max_neighbours": policy.max_neighbours,
        "signature_inputs": policy.signature_inputs,
        "signature_lead": policy.signature_lead,
        "dtype": dtype,
        "input_scaling": "included",
        "actuation": actuation.to_dict(),
        **(
            {"vertex_rows": vertex_rows(policy.actions)}
            if actuation.decoding == "continuous"
            else {}
        ),
        **(
            {"regression_row": regression_row(policy.actions)}
            if actuation.decoding == "regression"
            else {}
        ),
    }


@contextlib.contextmanager
def _quiet_deprecations() -> Iterator[None]:
    """TorchScript and the TorchScript-based ONNX exporter are deprecated in favour of
    ``torch.export`` (PyTorch 2.9+), but they are the ones that need no extra packages and
    torch is pinned: their warnings would only confuse the command's output."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", FutureWarning)
        yield


def export_policy(policy: MLPPolicy, fmt: str, metadata: dict[str, Any]) -> bytes:
    """The bytes of ``policy``'s Q-function in format ``fmt``, with ``metadata`` inside."""
    import torch

    from cyberplayer.learn.qnet import PolicyNetwork

    if fmt not in FORMATS:
        raise CyberplayerError(f"unknown export format {fmt!r}; choose one of {', '.join(FORMATS)}")
    dtype = getattr(torch, str(metadata.get("dtype", "float64")))
    module = PolicyNetwork.from_policy(policy, dtype)
    with _quiet_deprecations():
        if fmt == "torchscript":
            buf = io.BytesIO()
            scripted = torch.jit.script(module)
            torch.jit.save(scripted, buf, _extra_files={EXTRA_FILE: json.dumps(metadata)})
            return buf.getvalue()
        example = torch.zeros((1, policy.layer_sizes[0]), dtype=dtype)
        with tempfile.TemporaryDirectory() as tmp:
            graph = Path(tmp) / "graph.onnx"
            torch.onnx.export(
                module,
                (example,),
                graph,
                input_names=[INPUT],
                output_names=[OUTPUT],
                opset_version=OPSET,
                dynamo=False,
                dynamic_axes={INPUT: {0: "batch"}, OUTPUT: {0: "batch"}},
            )
            raw = graph.read_bytes()
    import onnx

    proto = onnx.load_from_string(raw)
    proto.doc_string = "cyberplayer Q-function: raw observation -> Q-values (scaling included)"
    for key, value in metadata.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value if isinstance(value, str) else json.dumps(value)
    onnx.checker.check_model(proto)
    data: bytes = proto.SerializeToString()
    return data


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The metadata of an exported file (ONNX or TorchScript), as :func:`export_metadata`.

    Raises
    ------
    CyberplayerError
        If the file is not an export of this package.
    """
    import zipfile

    p = Path(path)
    if not p.is_file():
        raise CyberplayerError(f"exported file {str(p)!r} not found")
    if not zipfile.is_zipfile(p):  # TorchScript files are zip archives, ONNX protobuf
        import onnx

        try:
            proto = onnx.load(str(p), load_external_data=False)
        except Exception as exc:  # protobuf's DecodeError and others
            raise CyberplayerError(f"{p}: not an ONNX file ({type(exc).__name__})") from None
        meta: dict[str, Any] = {}
        for e in proto.metadata_props:
            try:
                meta[e.key] = json.loads(e.value)
            except ValueError:
                meta[e.key] = e.value
    else:
        import torch

        extra = {EXTRA_FILE: ""}
        try:
            with _quiet_deprecations():
                torch.jit.load(str(p), map_location="cpu", _extra_files=extra)
        except RuntimeError as exc:
            raise CyberplayerError(f"{p}: not a TorchScript file ({exc})") from None
        meta = json.loads(extra[EXTRA_FILE] or "{}")
    if "model_sha256" not in meta:
        raise CyberplayerError(f"{p}: no cyberplayer metadata")
    return meta


def _model_sha256(path: Path) -> str:
    """The content hash recorded in (and checked on loading) a ``model.pt``; of a MATLAB
    ``.mat`` network, the file's SHA-256."""
    from cyberplayer.io.files import sha256_file

    if path.suffix.lower() == ".mat":
        return sha256_file(path)
    import torch

    from cyberplayer.learn.model_io import content_hash

    payload = torch.load(path, map_location="cpu", weights_only=True)
    return str(payload.get("sha256") or content_hash(payload["state_dict"], payload["metadata"]))


def _max_abs_error(data: bytes, fmt: str, policy: MLPPolicy, dtype: str) -> float | None:
    """Largest ``|Q - q_values|`` of the exported bytes on 1000 random observations."""
    obs = random_observations(policy, 1000, np.random.default_rng(0))
    ref = policy.q_values(obs)
    x = obs.astype(dtype)
    if fmt == "torchscript":
        import torch

        with torch.inference_mode(), _quiet_deprecations():
            q = torch.jit.load(io.BytesIO(data))(torch.from_numpy(x)).numpy()
    else:
        try:
            import onnxruntime
        except ImportError:
            return None
        sess = onnxruntime.InferenceSession(data, providers=["CPUExecutionProvider"])
        q = sess.run([OUTPUT], {INPUT: x})[0]
    return float(np.abs(q - ref).max())


def export_model(
    model: str | Path,
    out: str | Path,
    fmt: str = "onnx",
    *,
    dtype: str = "float64",
    force: bool = False,
    trust_unhashed: bool = False,
) -> ExportResult:
    """Export the cyber player in ``model`` to ``out`` (written atomically).

    Parameters
    ----------
    model : path
        A ``model.pt`` of ``cyberplayer train`` or the authors' MATLAB network (``.mat``).
    out : path
        The file to write; its folder is created if needed.
    fmt : {"onnx", "torchscript"}
    dtype : {"float64", "float32"}
        Precision of the weights and of the input the graph takes.
    force : bool
        Replace an existing ``out``.
    trust_unhashed : bool
        Export a model file without a content hash (:func:`load_policy`).

    Raises
    ------
    CyberplayerError
        An unknown format or dtype, a missing or foreign model file, an existing ``out``
        (without ``force``) or a folder there, an ``out`` that cannot be written. Nothing
        is written then.
    """
    from cyberplayer.io.files import atomic_write_bytes, check_output, require_writable
    from cyberplayer.learn.model_io import load_policy

    if fmt not in FORMATS:
        raise CyberplayerError(f"unknown export format {fmt!r}; choose one of {', '.join(FORMATS)}")
    if dtype not in DTYPES:
        raise CyberplayerError(f"unknown dtype {dtype!r}; choose one of {', '.join(DTYPES)}")
    model, out = Path(model), Path(out)
    check_output(out, [model], folder=False)
    if out.exists() and not force:
        raise CyberplayerError(f"output {str(out)!r} already exists (use --force to replace it)")
    require_writable(out.parent)
    policy = load_policy(model, trust_unhashed=trust_unhashed)
    if not isinstance(policy, MLPPolicy):  # pragma: no cover - load_policy gives MLPPolicy
        raise CyberplayerError(f"{model}: only network policies can be exported")
    meta = export_metadata(policy, _model_sha256(model), dtype)
    data = export_policy(policy, fmt, meta)
    error = _max_abs_error(data, fmt, policy, dtype)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CyberplayerError(f"cannot create {str(out.parent)!r}: {exc.strerror}") from None
    atomic_write_bytes(out, data)
    return ExportResult(path=out, format=fmt, metadata=meta, max_abs_error=error)
