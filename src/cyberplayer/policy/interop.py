"""Import the authors' MATLAB cyber-player Q-network as a NumPy ``MLPPolicy``.

The published cyber player is a MATLAB Deep Learning Toolbox shallow ``network``
(``feedforwardnet``) saved in a MATLAB v5 MAT-file (``Q_nn_1500trials.mat``, variable
``Q_nn``). The ``network`` class is an old-style (pre-``classdef``) MATLAB object, stored as
``mxOBJECT_CLASS`` with class name ``network``; :func:`scipy.io.loadmat` decodes it as a
struct of its fields, so no MCOS reverse engineering is needed. The fields used are:

==============================  =====================================================
field                           meaning
==============================  =====================================================
``numInputs``, ``numLayers``    1 input, ``L`` layers (4 for the published network)
``inputConnect`` etc.           must describe a plain chain input -> 1 -> ... -> L
``layers{k}.transferFcn``       ``tansig`` for hidden layers, ``purelin`` for the last
``IW{1,1}``                     first-layer weights, ``(size_1, 4N)``
``LW{k,k-1}``                   weights of layer ``k`` from layer ``k - 1``
``b{k}``                        biases
``inputs{1}.processSettings``   ``mapminmax`` settings (``xoffset``, ``gain``, ``ymin``)
``outputs{L}.processSettings``  ``mapminmax`` settings of the output
==============================  =====================================================

The field ``revert`` holds the weights from before the last ``train`` call and is ignored.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import scipy.io
from numpy.typing import NDArray

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.policy import ACTIONS, MinMaxScaling, MLPPolicy

__all__ = ["load_matlab_qnet"]

#: Fields that identify a MATLAB shallow ``network`` saved as a struct.
_NETWORK_FIELDS = ("numInputs", "numLayers", "IW", "LW", "b", "layers", "inputs", "outputs")


def load_matlab_qnet(path: str | os.PathLike[str], variable: str | None = None) -> MLPPolicy:
    """Read a MATLAB shallow Q-network (``network`` object) into an :class:`MLPPolicy`.

    Parameters
    ----------
    path : str or path-like
        A MATLAB v5/v7 MAT-file, e.g. the authors' ``Q_nn_1500trials.mat``.
    variable : str, optional
        Name of the network variable; needed only when the file holds several networks.

    Returns
    -------
    MLPPolicy
        ``max_neighbours = (input size) / 4``, :data:`~cyberplayer.policy.ACTIONS` as the
        action set, the stored ``mapminmax`` input scaling (applied without clipping) and
        output un-scaling, ``tanh`` hidden layers (MATLAB ``tansig``), linear output.
        ``metadata`` records the file, the variable and the MATLAB training settings.

    Raises
    ------
    CyberplayerError
        One line naming the file and the problem: missing file, not a MAT-file, no
        network variable, a network that is not a plain ``tansig``/``purelin`` chain,
        weights of the wrong shape, an input size that is not ``4N`` or an output size
        that is not 9.

    Notes
    -----
    MATLAB evaluates ``net(p)`` for an input column ``p`` as::

        s   = (p - xoffset_in) .* gain_in + ymin_in            % mapminmax('apply')
        a1  = tansig(IW{1} * s + b{1})                          % 2 ./ (1 + exp(-2 n)) - 1
        ak  = tansig(LW{k,k-1} * a(k-1) + b{k})                 % k = 2 .. L-1
        z   = LW{L,L-1} * a(L-1) + b{L}                         % purelin
        q   = (z - ymin_out) ./ gain_out + xoffset_out          % mapminmax('reverse')

    which is what :meth:`MLPPolicy.q_values` computes on rows.

    Examples
    --------
    With the authors' file (``../shared/reference-data/cyberplayer_dqn/``):

    >>> policy = load_matlab_qnet("Q_nn_1500trials.mat")  # doctest: +SKIP
    >>> policy.max_neighbours, policy.layer_sizes  # doctest: +SKIP
    (3, [12, 100, 50, 50, 9])

    Problems come back as one line naming the file:

    >>> load_matlab_qnet("no/such/net.mat")
    Traceback (most recent call last):
    ...
    cyberplayer.core.errors.CyberplayerError: no/such/net.mat: no such file
    """
    p = Path(path)
    if not p.exists():
        raise CyberplayerError(f"{p}: no such file")
    if not p.is_file():
        raise CyberplayerError(f"{p}: not a file")
    contents = _read_mat(p)
    name, net = _find_network(p, contents, variable)

    def fail(problem: str) -> CyberplayerError:
        return CyberplayerError(f"{p}: network {name!r}: {problem}")

    n_layers = _int_field(net, "numLayers", fail)
    n_inputs = _int_field(net, "numInputs", fail)
    n_outputs = _int_field(net, "numOutputs", fail)
    if n_inputs != 1 or n_outputs != 1 or n_layers < 1:
        raise fail(
            f"expected 1 input, 1 output and at least 1 layer, got {n_inputs} inputs, "
            f"{n_outputs} outputs, {n_layers} layers"
        )
    for delays in ("numInputDelays", "numLayerDelays"):
        if hasattr(net, delays) and _int_field(net, delays, fail) != 0:
            raise fail(f"{delays} = {getattr(net, delays)}: tapped delays are not supported")
    _check_chain(net, n_layers, fail)

    layers = _cells(net.layers, n_layers, 1, "layers", fail)[:, 0]
    sizes = [_int_field(layer, "size", fail) for layer in layers]
    input_cell = _cells(net.inputs, 1, 1, "inputs", fail)[0, 0]
    n_in = _int_field(input_cell, "size", fail)
    for k, layer in enumerate(layers, start=1):
        want = "purelin" if k == n_layers else "tansig"
        got = _str_field(layer, "transferFcn")
        if got != want:
            raise fail(f"layer {k} transfer function is {got!r}, expected {want!r}")
        net_input = _str_field(layer, "netInputFcn")
        if net_input not in ("", "netsum"):
            raise fail(f"layer {k} net input function is {net_input!r}, expected 'netsum'")

    iw = _cells(net.IW, n_layers, 1, "IW", fail)
    lw = _cells(net.LW, n_layers, n_layers, "LW", fail)
    bias = _cells(net.b, n_layers, 1, "b", fail)
    weights: list[NDArray[np.float64]] = []
    biases: list[NDArray[np.float64]] = []
    fan_in = n_in
    for k in range(n_layers):
        label = "IW{1,1}" if k == 0 else f"LW{{{k + 1},{k}}}"
        raw = iw[0, 0] if k == 0 else lw[k, k - 1]
        weights.append(_matrix(raw, (sizes[k], fan_in), label, fail))
        biases.append(_matrix(bias[k, 0], (sizes[k],), f"b{{{k + 1}}}", fail))
        fan_in = sizes[k]

    if n_in % 4 != 0:
        raise fail(f"input size {n_in} is not 4N for a whole number N of neighbour slots")
    if sizes[-1] != ACTIONS.shape[0]:
        raise fail(f"output size {sizes[-1]} is not the {ACTIONS.shape[0]} cyber-player actions")

    output_cell = _cells(net.outputs, 1, n_layers, "outputs", fail)[0, n_layers - 1]
    input_scaling = _processing(input_cell, n_in, "inputs{1}", fail)
    output_scaling = _processing(output_cell, sizes[-1], f"outputs{{{n_layers}}}", fail)

    header = contents.get("__header__", b"")
    metadata: dict[str, Any] = {
        "source": str(p),
        "format": "MATLAB shallow network (scipy.io.loadmat)",
        "variable": name,
        "mat_header": header.decode("latin-1").strip() if isinstance(header, bytes) else "",
        "matlab_name": _str_field(net, "name"),
        "train_fcn": _str_field(net, "trainFcn"),
        "perform_fcn": _str_field(net, "performFcn"),
        "transfer_fcns": [_str_field(layer, "transferFcn") for layer in layers],
    }
    try:
        return MLPPolicy(
            weights,
            biases,
            max_neighbours=n_in // 4,
            actions=ACTIONS,
            input_scaling=input_scaling,
            output_scaling=output_scaling,
            name=f"matlab:{p.name}",
            metadata=metadata,
        )
    except CyberplayerError as exc:
        raise fail(str(exc)) from None


def _read_mat(path: Path) -> dict[str, Any]:
    """``scipy.io.loadmat`` with every failure turned into a one-line CyberplayerError."""
    try:
        return scipy.io.loadmat(path, squeeze_me=True, struct_as_record=False)
    except NotImplementedError as exc:  # SciPy's answer to v7.3 (HDF5) files
        raise CyberplayerError(
            f"{path}: MATLAB v7.3 (HDF5) MAT-files are not supported; "
            "re-save in MATLAB with save(..., '-v7')"
        ) from exc
    except Exception as exc:  # loadmat raises many types on foreign files
        detail = " ".join(str(exc).split()) or type(exc).__name__
        raise CyberplayerError(f"{path}: not a readable MATLAB MAT-file ({detail})") from exc


def _find_network(path: Path, contents: dict[str, Any], variable: str | None) -> tuple[str, Any]:
    """The (name, struct) of the network variable in a loaded MAT-file."""
    names = [k for k in contents if not k.startswith("__")]
    if variable is not None:
        if variable not in contents:
            raise CyberplayerError(
                f"{path}: no variable {variable!r} (variables: {', '.join(names) or 'none'})"
            )
        if not _is_network(contents[variable]):
            raise CyberplayerError(f"{path}: variable {variable!r} is not a MATLAB network")
        return variable, contents[variable]
    found = [k for k in names if _is_network(contents[k])]
    if len(found) == 1:
        return found[0], contents[found[0]]
    if len(found) > 1:
        raise CyberplayerError(
            f"{path}: several networks ({', '.join(found)}); choose one with variable="
        )
    opaque = [k for k in names if isinstance(contents[k], scipy.io.matlab.MatlabOpaque)]
    if opaque:
        raise CyberplayerError(
            f"{path}: {', '.join(opaque)} is a MATLAB classdef (MCOS) object SciPy cannot "
            "decode; in MATLAB save the network as a struct, e.g. net = struct(net)"
        )
    raise CyberplayerError(
        f"{path}: no MATLAB network in the file (variables: {', '.join(names) or 'none'})"
    )


def _is_network(obj: Any) -> bool:
    return isinstance(obj, scipy.io.matlab.mat_struct) and all(
        hasattr(obj, f) for f in _NETWORK_FIELDS
    )


def _int_field(obj: Any, name: str, fail: Any) -> int:
    value = getattr(obj, name, None)
    arr = np.asarray(value)
    if value is None or arr.size != 1 or not np.issubdtype(arr.dtype, np.number):
        raise fail(f"field {name} is missing or not a number")
    number = float(arr.reshape(-1)[0])
    if number != int(number):
        raise fail(f"field {name} = {number} is not an integer")
    return int(number)


def _str_field(obj: Any, name: str) -> str:
    value = getattr(obj, name, "")
    return value if isinstance(value, str) else ""


def _cells(obj: Any, rows: int, cols: int, label: str, fail: Any) -> NDArray[Any]:
    """A MATLAB cell array as a ``(rows, cols)`` object array (undoing ``squeeze_me``)."""
    if isinstance(obj, np.ndarray) and obj.dtype == object:
        if obj.size != rows * cols:
            raise fail(f"{label} has {obj.size} cells, expected {rows} x {cols}")
        return obj.reshape(rows, cols)
    if rows * cols != 1:
        raise fail(f"{label} is not a {rows} x {cols} cell array")
    cells = np.empty((1, 1), dtype=object)
    cells[0, 0] = obj
    return cells


def _check_chain(net: Any, n_layers: int, fail: Any) -> None:
    """The connections of a plain feed-forward chain input -> 1 -> ... -> L -> output."""
    want_bias = np.ones(n_layers)
    want_input = np.zeros(n_layers)
    want_input[0] = 1
    want_layer = np.eye(n_layers, k=-1)
    want_output = np.zeros(n_layers)
    want_output[-1] = 1
    for name, want in (
        ("biasConnect", want_bias),
        ("inputConnect", want_input),
        ("layerConnect", want_layer),
        ("outputConnect", want_output),
    ):
        got = np.asarray(getattr(net, name, None))
        if got.size != want.size or not np.array_equal(got.astype(float).reshape(want.shape), want):
            raise fail(f"{name} = {got.tolist()} is not a plain feed-forward chain")


def _matrix(raw: Any, shape: tuple[int, ...], label: str, fail: Any) -> NDArray[np.float64]:
    """A stored weight or bias as float64 of ``shape`` (``squeeze_me`` drops 1-long axes)."""
    arr = np.asarray(raw)
    if not np.issubdtype(arr.dtype, np.number):
        raise fail(f"{label} is not numeric")
    squeezed = tuple(n for n in shape if n != 1)
    if arr.shape != shape and arr.shape != squeezed:
        raise fail(f"{label} has shape {arr.shape}, expected {shape}")
    return arr.astype(np.float64).reshape(shape)


def _processing(cell: Any, size: int, label: str, fail: Any) -> MinMaxScaling | None:
    """The stored processing functions as one ``mapminmax`` scaling (or none)."""
    fcns_raw: Any = getattr(cell, "processFcns", [])
    settings_raw: Any = getattr(cell, "processSettings", [])
    if isinstance(fcns_raw, str):
        fcns = [fcns_raw]
        settings: list[Any] = [settings_raw]
    else:
        fcns = [str(f) for f in np.asarray(fcns_raw, dtype=object).reshape(-1)]
        settings = list(np.asarray(settings_raw, dtype=object).reshape(-1))
    if len(settings) != len(fcns):
        raise fail(f"{label}: {len(fcns)} processing functions but {len(settings)} settings")
    scaling: MinMaxScaling | None = None
    for fcn, s in zip(fcns, settings, strict=True):
        if fcn == "removeconstantrows":
            removed = np.asarray(getattr(s, "remove", []))
            if removed.size:
                raise fail(f"{label}: removeconstantrows drops rows {removed.tolist()}")
            continue
        if fcn != "mapminmax":
            raise fail(f"{label}: processing function {fcn!r} is not supported")
        if scaling is not None:
            raise fail(f"{label}: more than one mapminmax step")
        if bool(np.asarray(getattr(s, "no_change", 0)).reshape(-1)[0]):
            continue
        try:
            xoffset = np.asarray(s.xoffset, dtype=np.float64).reshape(-1)
            gain = np.asarray(s.gain, dtype=np.float64).reshape(-1)
            ymin = float(s.ymin)
        except (AttributeError, TypeError, ValueError):
            raise fail(f"{label}: mapminmax settings lack numeric xoffset, gain, ymin") from None
        if xoffset.shape != (size,) or gain.shape != (size,):
            raise fail(
                f"{label}: mapminmax has {xoffset.size} offsets and {gain.size} gains "
                f"for {size} elements"
            )
        try:
            scaling = MinMaxScaling(xoffset=xoffset, gain=gain, ymin=ymin)
        except CyberplayerError as exc:
            raise fail(f"{label}: {exc}") from None
    return scaling
