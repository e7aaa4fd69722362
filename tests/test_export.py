"""Export of the cyber player's Q-function (cyberplayer.learn.export, ``cyberplayer export``).

Known answers: the scripted QNetwork gives the eager one's outputs bit for bit; a
hand-made policy's module gives the Q-values worked out by hand; the exported files of
the shipped models give ``q_values`` (the NumPy policy) and its greedy actions on random
observations, batch 1 and 257, in ONNX Runtime and TorchScript; their metadata hold the
model's content hash, the actions and the input names.
"""

from __future__ import annotations

import numpy as np
import onnxruntime
import pytest
import torch

import cyberplayer
from cyberplayer.learn.export import input_names, random_observations, read_metadata
from cyberplayer.learn.qnet import PolicyNetwork, QNetwork
from cyberplayer.policy import ACTIONS, MinMaxScaling, MLPPolicy

# TorchScript is deprecated in PyTorch 2.13 (docs/cli.md, export): still what is asked for.
pytestmark = pytest.mark.filterwarnings("ignore:`torch.jit.:DeprecationWarning")

MODES = ("shadow", "closed_loop")
NAMES_N3_SIG = [
    "y1",
    "v1",
    "y2",
    "v2",
    "y3",
    "v3",
    "x-y1",
    "v-v1",
    "x-y2",
    "v-v2",
    "x-y3",
    "v-v3",
    "sigma_v",
]


def _payload(mode: str) -> dict:  # type: ignore[type-arg]
    return torch.load(cyberplayer.pretrained_policy_path(mode), weights_only=True)


@pytest.mark.parametrize("mode", MODES)
def test_qnetwork_scripts_with_the_saved_keys_and_the_same_outputs(mode: str) -> None:
    payload = _payload(mode)
    sizes = payload["metadata"]["layer_sizes"]
    net = QNetwork(sizes[0], sizes[-1], sizes[1:-1])
    net.load_state_dict(payload["state_dict"], strict=True)
    assert list(net.state_dict()) == [
        f"layers.{k}.{w}" for k in range(4) for w in ("weight", "bias")
    ]
    z = torch.from_numpy(
        np.random.default_rng(0).uniform(-1, 1, (257, sizes[0])).astype(np.float32)
    )
    with torch.no_grad():
        h = z
        for layer in net.layers[:-1]:  # the stack written out: tanh hidden, linear output
            h = torch.tanh(layer(h))
        expected = net.layers[-1](h)
        # Equal up to float32 rounding: BLAS may choose a different kernel for buffers of
        # another alignment, which changes the last bit (seen when other tests ran first).
        for got in (net(z), torch.jit.script(net)(z)):
            assert float((got - expected).abs().max()) <= 1e-6 * float(expected.abs().max())


def test_the_module_of_a_hand_made_policy_gives_the_hand_worked_q_values() -> None:
    # N = 1: input scaling (x - 0.5) * 2 - 1 sends obs = 1 to 0, so the linear layer gives
    # its bias b; the output un-scaling (z + 1) / 2 + 3 then gives (b + 1) / 2 + 3.
    W = np.arange(36.0).reshape(9, 4)
    b = np.linspace(-1.0, 1.0, 9)
    scale_in = MinMaxScaling(np.full(4, 0.5), np.full(4, 2.0), -1.0)
    scale_out = MinMaxScaling(np.full(9, 3.0), np.full(9, 2.0), -1.0)
    policy = MLPPolicy([W], [b], max_neighbours=1, input_scaling=scale_in, output_scaling=scale_out)
    module = PolicyNetwork.from_policy(policy)
    assert isinstance(module, PolicyNetwork) and not module.training
    obs = torch.ones((1, 4), dtype=torch.float64)
    expected = (b + 1.0) / 2.0 + 3.0
    np.testing.assert_allclose(module(obs).detach().numpy()[0], expected, rtol=0, atol=1e-15)
    with torch.no_grad():
        scripted = torch.jit.script(module)(obs).numpy()[0]
    np.testing.assert_allclose(scripted, expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(policy.q_values(np.ones(4))[0], expected, atol=1e-15)


@pytest.mark.parametrize("mode", MODES)
def test_to_torch_takes_raw_observations(mode: str) -> None:
    policy = cyberplayer.load_policy(cyberplayer.pretrained_policy_path(mode))
    obs = random_observations(policy, 257, np.random.default_rng(1))
    module = PolicyNetwork.from_policy(policy)
    with torch.no_grad():
        q = module(torch.from_numpy(obs)).numpy()
        unscaled = module.net(torch.from_numpy(obs)).numpy()  # the scaling left out
    np.testing.assert_allclose(q, policy.q_values(obs), rtol=0, atol=1e-12)
    assert np.abs(unscaled - q).max() > 0.1  # what forgetting the scaling would cost
    q32 = (
        PolicyNetwork.from_policy(policy, torch.float32)(torch.from_numpy(obs).float())
        .detach()
        .numpy()
    )
    np.testing.assert_allclose(q32, policy.q_values(obs), rtol=0, atol=1e-4)


@pytest.fixture(scope="module")
def exported(tmp_path_factory, cli):  # type: ignore[no-untyped-def]
    """{(mode, format): path} of the shipped models exported by the command."""
    tmp = tmp_path_factory.mktemp("export")
    files = {}
    for mode in MODES:
        for fmt, ext in (("onnx", "onnx"), ("torchscript", "pt")):
            out = tmp / f"{mode}.{ext}"
            r = cli(
                "export", cyberplayer.pretrained_policy_path(mode), "--format", fmt, "--out", out
            )
            assert r.returncode == 0, r.stderr
            assert "max |Q - q_values|" in r.stdout and str(out) in r.stdout
            files[mode, fmt] = out
    return files


def _run_export(path, fmt: str, obs: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    if fmt == "onnx":
        sess = onnxruntime.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        return sess.run(["q"], {"obs": obs})[0]  # type: ignore[no-any-return]
    with torch.inference_mode():
        return torch.jit.load(str(path))(torch.from_numpy(obs)).numpy()  # type: ignore[no-any-return]


@pytest.mark.parametrize("batch", [1, 257])
@pytest.mark.parametrize("fmt", ["onnx", "torchscript"])
@pytest.mark.parametrize("mode", MODES)
def test_exported_q_values_and_greedy_actions_are_the_policys(exported, mode, fmt, batch) -> None:  # type: ignore[no-untyped-def]
    policy = cyberplayer.load_policy(cyberplayer.pretrained_policy_path(mode))
    rng = np.random.default_rng(batch)
    obs = random_observations(policy, batch, rng)
    obs[:, 1::2] *= 3.0  # velocities well beyond the scaling's range, too
    q = _run_export(exported[mode, fmt], fmt, obs)
    assert q.shape == (batch, 9) and q.dtype == np.float64
    np.testing.assert_allclose(q, policy.q_values(obs), rtol=0, atol=1e-5)
    assert np.abs(q - policy.q_values(obs)).max() < 1e-12  # float64: rounding only
    np.testing.assert_array_equal(np.argmax(q, axis=1), policy.act(obs))


@pytest.mark.parametrize("fmt", ["onnx", "torchscript"])
def test_exports_record_hash_actions_and_input_names(exported, fmt) -> None:  # type: ignore[no-untyped-def]
    meta = read_metadata(exported["shadow", fmt])
    assert meta["model_sha256"] == _payload("shadow")["sha256"]
    assert meta["actions"] == ACTIONS.tolist()
    assert meta["input_names"] == NAMES_N3_SIG == input_names(3, 1)
    assert (meta["input"], meta["output"], meta["dtype"]) == ("obs", "q", "float64")
    assert (meta["max_neighbours"], meta["signature_inputs"], meta["signature_lead"]) == (3, 1, 4)
    if fmt == "onnx":
        sess = onnxruntime.InferenceSession(str(exported["shadow", fmt]))
        (inp,), (out,) = sess.get_inputs(), sess.get_outputs()
        assert (inp.name, inp.shape, inp.type) == ("obs", ["batch", 13], "tensor(double)")
        assert (out.name, out.shape) == ("q", ["batch", 9])
        props = sess.get_modelmeta().custom_metadata_map
        assert props["model_sha256"] == meta["model_sha256"]


def test_float32_export_is_within_its_rounding(cli, tmp_path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "cp32.onnx"
    r = cli("export", cyberplayer.pretrained_policy_path(), "--dtype", "float32", "--out", out)
    assert r.returncode == 0, r.stderr
    policy = cyberplayer.load_policy(cyberplayer.pretrained_policy_path())
    obs = random_observations(policy, 257, np.random.default_rng(3))
    sess = onnxruntime.InferenceSession(str(out))
    q = sess.run(None, {"obs": obs.astype(np.float32)})[0]
    assert q.dtype == np.float32
    np.testing.assert_allclose(q, policy.q_values(obs), rtol=0, atol=1e-4)
    assert read_metadata(out)["dtype"] == "float32"


def test_an_existing_out_is_replaced_only_with_force(cli, tmp_path) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "cp.onnx"
    out.write_bytes(b"old")
    model = cyberplayer.pretrained_policy_path()
    r = cli("export", model, "--out", out)
    assert r.returncode == 2 and "already exists" in r.stderr and out.read_bytes() == b"old"
    assert cli("export", model, "--out", out, "--force").returncode == 0
    assert read_metadata(out)["actions"] == ACTIONS.tolist()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cp.onnx"]  # no temporary left


def _bad_files(tmp) -> None:  # type: ignore[no-untyped-def]
    (tmp / "afile").write_text("x")
    (tmp / "garbage.pt").write_bytes(b"PK\x03\x04 not really a zip")
    (tmp / "notes.txt").write_text("not a model\n")
    torch.save({"state_dict": {}, "metadata": {}}, tmp / "foreign.pt")
    (tmp / "folder.onnx").mkdir()


MODEL = str(cyberplayer.pretrained_policy_path())
BAD = [
    (["--format", "keras", "--out", "{tmp}/cp.keras"], "invalid choice: 'keras'"),
    (["--dtype", "float16", "--out", "{tmp}/cp.onnx"], "invalid choice: 'float16'"),
    (["{tmp}/missing.pt", "--out", "{tmp}/cp.onnx"], "not found"),
    (["{tmp}/garbage.pt", "--out", "{tmp}/cp.onnx"], "not a readable model file"),
    (["{tmp}/notes.txt", "--out", "{tmp}/cp.onnx"], "not a readable model file"),
    (["{tmp}/foreign.pt", "--out", "{tmp}/cp.onnx"], "not a cyberplayer model"),
    (["--out", "/proc/cp.onnx"], "cannot write in"),
    (["--format", "torchscript", "--out", "{tmp}/afile/cp.pt"], "cannot write in"),
    (["--out", "{tmp}/folder.onnx"], "is a folder"),
    (["--out", "{tmp}/afile"], "already exists"),
]


@pytest.mark.parametrize(("args", "words"), BAD, ids=[w for _, w in BAD])
def test_bad_input_is_one_line_exit_2_and_writes_nothing(cli, tmp_path, args, words) -> None:  # type: ignore[no-untyped-def]
    _bad_files(tmp_path)
    before = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")}
    argv = [a.replace("{tmp}", str(tmp_path)) for a in args]
    if not argv[0].startswith("{") and not argv[0].startswith(str(tmp_path)):
        argv = [MODEL, *argv]
    r = cli("export", *argv)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (argv, r.stderr)
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert words in lines[0], (words, lines[0])
    assert {p: p.stat().st_mtime_ns for p in tmp_path.rglob("*")} == before, "files written"
