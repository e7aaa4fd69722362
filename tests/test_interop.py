"""Tests of the MATLAB Q-network importer (cyberplayer.policy.interop).

The authors' network is checked against a direct NumPy transcription of MATLAB's
evaluation of the stored fields; importer errors are checked on small files written here.
"""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.io

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.policy import ACTIONS, MLPPolicy, build_observation
from cyberplayer.policy.interop import load_matlab_qnet

REFDATA = Path(__file__).resolve().parents[1].parent / "shared" / "reference-data"
QNET = REFDATA / "cyberplayer_dqn" / "Q_nn_1500trials.mat"


@pytest.fixture(scope="module")
def qnet_path() -> Path:
    """The authors' trained network; skips the test when the shared data are absent."""
    if not QNET.is_file():
        pytest.skip("../shared reference data not available")
    return QNET


@pytest.fixture(scope="module")
def policy(qnet_path: Path) -> MLPPolicy:
    return load_matlab_qnet(qnet_path)


def realistic_observations(n: int, seed: int = 0) -> np.ndarray:
    """CP states like those of a group trial (docs/original.md: position sd 0.1-0.23 within
    +-0.5, velocity sd 0.2-0.5 units/s), with 1 to 3 real neighbours."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-0.4, 0.4, n)
    v = rng.normal(0.0, 0.3, n)
    y = rng.uniform(-0.4, 0.4, (n, 3))
    vy = rng.normal(0.0, 0.3, (n, 3))
    mask = np.arange(3) < rng.integers(1, 4, n)[:, None]
    return build_observation(x, v, y, vy, mask)


def matlab_sim(net: Any, p: np.ndarray) -> np.ndarray:
    """MATLAB's ``sim(net, p)`` for the 4-layer network, column inputs ``p`` (12, n)."""

    def tansig(n: np.ndarray) -> np.ndarray:
        return 2.0 / (1.0 + np.exp(-2.0 * n)) - 1.0

    ins = net.inputs.processSettings
    outs = net.outputs[3].processSettings
    s = (p - ins.xoffset[:, None]) * ins.gain[:, None] + ins.ymin  # mapminmax apply
    a1 = tansig(net.IW[0] @ s + net.b[0][:, None])
    a2 = tansig(net.LW[1, 0] @ a1 + net.b[1][:, None])
    a3 = tansig(net.LW[2, 1] @ a2 + net.b[2][:, None])
    z = net.LW[3, 2] @ a3 + net.b[3][:, None]  # purelin
    return (z - outs.ymin) / outs.gain[:, None] + outs.xoffset[:, None]  # mapminmax reverse


def test_published_network_structure(policy: MLPPolicy, qnet_path: Path) -> None:
    assert policy.max_neighbours == 3
    assert policy.layer_sizes == [12, 100, 50, 50, 9]
    np.testing.assert_array_equal(policy.actions, ACTIONS)
    assert policy.input_scaling is not None and policy.output_scaling is not None
    assert policy.input_scaling.ymin == -1.0 and policy.output_scaling.ymin == -1.0
    info = policy.describe()
    assert info["metadata"]["variable"] == "Q_nn"
    assert info["metadata"]["transfer_fcns"] == ["tansig", "tansig", "tansig", "purelin"]
    assert info["metadata"]["train_fcn"] == "traingdm"
    assert info["metadata"]["source"] == str(qnet_path)


def test_published_network_matches_matlab_formulas(policy: MLPPolicy, qnet_path: Path) -> None:
    net = scipy.io.loadmat(qnet_path, squeeze_me=True, struct_as_record=False)["Q_nn"]
    assert net.IW[0].shape == (100, 12)
    assert net.LW[1, 0].shape == (50, 100)
    assert net.LW[2, 1].shape == (50, 50)
    assert net.LW[3, 2].shape == (9, 50)
    assert net.inputs.processFcns == "mapminmax" == net.outputs[3].processFcns
    obs = realistic_observations(500)
    expected = matlab_sim(net, obs.T).T
    np.testing.assert_allclose(policy.q_values(obs), expected, rtol=1e-12, atol=1e-12)
    for row in obs[:5]:  # batch of one, the live-play case
        np.testing.assert_allclose(policy.q_values(row), matlab_sim(net, row[:, None]).T)


def test_stored_input_scaling_maps_real_states_outside_unit_range(policy: MLPPolicy) -> None:
    scaling = policy.input_scaling
    assert scaling is not None
    # Fitted to data in [0, 1]: xmin = xoffset and xmax = xoffset + 2 / gain lie in [0, 1].
    assert np.all(scaling.xoffset >= 0) and np.all(scaling.xoffset + 2 / scaling.gain <= 1)
    obs = realistic_observations(2000)
    scaled = scaling.apply(obs)
    assert scaled.min() < -3.0  # far outside [-1, 1] ...
    clipped = clipping_importer_actions(policy, obs)
    assert np.mean(clipped != policy.act(obs)) > 0.5  # ... and clipping changes ~0.77 of actions


def clipping_importer_actions(policy: MLPPolicy, obs: np.ndarray) -> np.ndarray:
    """Greedy actions of a (wrong) importer that clips the scaled inputs to [-1, 1]."""
    assert policy.input_scaling is not None
    s = np.clip(policy.input_scaling.apply(obs), -1.0, 1.0)
    no_input_scaling = dataclasses.replace(policy, input_scaling=None)
    return no_input_scaling.act(s)


def test_output_unscaling_changes_most_greedy_actions(policy: MLPPolicy) -> None:
    obs = realistic_observations(5000)
    without = dataclasses.replace(policy, output_scaling=None)
    differ = np.mean(policy.act(obs) != without.act(obs))
    assert differ > 0.5, differ  # about 0.8 for these states


def test_grouped_input_order_gives_other_actions(policy: MLPPolicy) -> None:
    obs = realistic_observations(5000, seed=1)
    # Paper's grouped order: (y1, y2, y3, v1, v2, v3, ex1, ex2, ex3, ev1, ev2, ev3).
    grouped = obs[:, [0, 2, 4, 1, 3, 5, 6, 8, 10, 7, 9, 11]]
    assert not np.array_equal(grouped, obs)
    differ = np.mean(policy.act(grouped) != policy.act(obs))
    assert differ > 0.5, differ  # about 0.65 for these states


def test_published_network_rejects_wrong_observation_size(policy: MLPPolicy) -> None:
    with pytest.raises(CyberplayerError, match=r"has 8 values .* 4N = 12 \(N = 3 neighbours\)"):
        policy.q_values(np.zeros(8))


# --- small networks written with scipy.io.savemat, laid out as MATLAB stores them ----------


def cell(items: list[Any], shape: tuple[int, int]) -> np.ndarray:
    out = np.empty(shape, dtype=object)
    for i, item in enumerate(items):
        out.flat[i] = item
    return out


def mapminmax_settings(xmin: np.ndarray, xmax: np.ndarray) -> dict[str, Any]:
    gain = 2.0 / (xmax - xmin)
    return {"name": "mapminmax", "xoffset": xmin, "gain": gain, "ymin": -1.0, "no_change": 0}


def network_struct(
    sizes: list[int], rng: np.random.Generator, transfer: str = "tansig"
) -> dict[str, Any]:
    """A MATLAB ``network`` as a struct: ``sizes = [n_in, layer 1, ..., layer L]``."""
    n_in, layer_sizes = sizes[0], sizes[1:]
    n_layers = len(layer_sizes)
    weights = [rng.normal(size=(o, i)) for i, o in itertools.pairwise(sizes)]
    iw = cell([weights[0]] + [np.zeros((0, 0))] * (n_layers - 1), (n_layers, 1))
    lw = cell([np.zeros((0, 0))] * n_layers**2, (n_layers, n_layers))
    for k in range(1, n_layers):
        lw[k, k - 1] = weights[k]
    layers = [
        {
            "size": s,
            "transferFcn": "purelin" if k == n_layers - 1 else transfer,
            "netInputFcn": "netsum",
        }
        for k, s in enumerate(layer_sizes)
    ]
    inputs = {
        "size": n_in,
        "processFcns": "mapminmax",
        "processSettings": mapminmax_settings(np.full(n_in, 0.1), np.full(n_in, 0.9)),
    }
    outputs = [np.zeros((0, 0))] * (n_layers - 1) + [
        {
            "size": layer_sizes[-1],
            "processFcns": "mapminmax",
            "processSettings": mapminmax_settings(
                np.linspace(0.0, 0.4, layer_sizes[-1]), np.linspace(0.5, 1.0, layer_sizes[-1])
            ),
        }
    ]
    return {
        "name": "Feed-Forward Neural Network",
        "numInputs": 1,
        "numLayers": n_layers,
        "numOutputs": 1,
        "numInputDelays": 0,
        "numLayerDelays": 0,
        "biasConnect": np.ones((n_layers, 1)),
        "inputConnect": np.eye(n_layers, 1),
        "layerConnect": np.eye(n_layers, k=-1),
        "outputConnect": np.eye(1, n_layers, n_layers - 1),
        "layers": cell(layers, (n_layers, 1)),
        "inputs": cell([inputs], (1, 1)),
        "outputs": cell(outputs, (1, n_layers)),
        "IW": iw,
        "LW": lw,
        "b": cell([rng.normal(size=(s, 1)) for s in layer_sizes], (n_layers, 1)),
        "trainFcn": "traingdm",
        "performFcn": "mse",
    }


def test_small_network_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    net = network_struct([8, 5, 9], rng)
    path = tmp_path / "small.mat"
    scipy.io.savemat(path, {"Q_small": net, "other": np.arange(3)})
    policy = load_matlab_qnet(path)
    assert policy.max_neighbours == 2
    assert policy.layer_sizes == [8, 5, 9]
    w1, w2 = net["IW"][0, 0], net["LW"][1, 0]
    b1, b2 = net["b"][0, 0][:, 0], net["b"][1, 0][:, 0]
    sin = net["inputs"][0, 0]["processSettings"]
    sout = net["outputs"][0, 1]["processSettings"]
    obs = rng.normal(size=(4, 8))
    s = (obs - sin["xoffset"]) * sin["gain"] - 1.0
    z = np.tanh(s @ w1.T + b1) @ w2.T + b2
    expected = (z + 1.0) / sout["gain"] + sout["xoffset"]
    np.testing.assert_allclose(policy.q_values(obs), expected, rtol=1e-12, atol=1e-12)
    assert policy.metadata["variable"] == "Q_small"


def save_net(tmp_path: Path, net: dict[str, Any], name: str = "net.mat") -> Path:
    path = tmp_path / name
    scipy.io.savemat(path, {"net": net})
    return path


def test_missing_and_foreign_files(tmp_path: Path) -> None:
    with pytest.raises(CyberplayerError, match=r"nope\.mat: no such file"):
        load_matlab_qnet(tmp_path / "nope.mat")
    with pytest.raises(CyberplayerError, match="not a file"):
        load_matlab_qnet(tmp_path)
    text = tmp_path / "notes.mat"
    text.write_text("this is not a MAT-file\n" * 20)
    with pytest.raises(CyberplayerError, match=r"notes\.mat: not a readable MATLAB MAT-file") as e:
        load_matlab_qnet(text)
    assert "\n" not in str(e.value)
    empty = tmp_path / "empty.mat"
    empty.write_bytes(b"")
    with pytest.raises(CyberplayerError, match=r"empty\.mat: not a readable"):
        load_matlab_qnet(empty)
    unrelated = tmp_path / "unrelated.mat"
    scipy.io.savemat(unrelated, {"a": np.arange(5.0), "s": {"IW": 1.0}})
    with pytest.raises(CyberplayerError, match=r"unrelated\.mat: no MATLAB network .*a, s"):
        load_matlab_qnet(unrelated)


def test_variable_choice(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    path = tmp_path / "two.mat"
    scipy.io.savemat(
        path, {"a": network_struct([4, 3, 9], rng), "b": network_struct([12, 2, 9], rng)}
    )
    with pytest.raises(CyberplayerError, match=r"several networks \(a, b\)"):
        load_matlab_qnet(path)
    assert load_matlab_qnet(path, variable="b").max_neighbours == 3
    with pytest.raises(CyberplayerError, match="no variable 'c'"):
        load_matlab_qnet(path, variable="c")


def test_wrong_layer_shapes(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    net = network_struct([8, 5, 9], rng)
    net["LW"][1, 0] = rng.normal(size=(9, 4))
    with pytest.raises(CyberplayerError, match=r"net\.mat: network 'net': LW\{2,1\} has shape"):
        load_matlab_qnet(save_net(tmp_path, net))
    net = network_struct([8, 5, 9], rng)
    net["b"][0, 0] = np.zeros((3, 1))
    with pytest.raises(CyberplayerError, match=r"b\{1\} has shape \(3,\), expected \(5,\)"):
        load_matlab_qnet(save_net(tmp_path, net))


def test_input_not_4n_or_output_not_9(tmp_path: Path) -> None:
    rng = np.random.default_rng(6)
    with pytest.raises(CyberplayerError, match="input size 10 is not 4N"):
        load_matlab_qnet(save_net(tmp_path, network_struct([10, 5, 9], rng)))
    with pytest.raises(CyberplayerError, match="output size 8 is not the 9 cyber-player actions"):
        load_matlab_qnet(save_net(tmp_path, network_struct([8, 5, 8], rng)))


def test_unsupported_networks(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    with pytest.raises(CyberplayerError, match="layer 1 transfer function is 'logsig'"):
        load_matlab_qnet(save_net(tmp_path, network_struct([8, 5, 9], rng, transfer="logsig")))
    net = network_struct([8, 5, 9], rng)
    net["layerConnect"] = np.zeros((2, 2))
    with pytest.raises(CyberplayerError, match=r"layerConnect .* not a plain feed-forward chain"):
        load_matlab_qnet(save_net(tmp_path, net))
    net = network_struct([8, 5, 9], rng)
    net["inputs"][0, 0]["processFcns"] = "mapstd"
    with pytest.raises(CyberplayerError, match=r"inputs\{1\}: processing function 'mapstd'"):
        load_matlab_qnet(save_net(tmp_path, net))
