"""Deep-Q learning: the NumPy kernel against PyTorch autograd, TD targets, replay,
training improvement, determinism, checkpoint/resume, divergence, saved models."""

import numpy as np
import pytest
import torch

import cyberplayer
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.envs.mirror_game import VectorMirrorGame
from cyberplayer.learn import DQNTrainer, TrainingDiverged, preset
from cyberplayer.learn.model_io import load_policy, save_model
from cyberplayer.learn.numpy_learner import FastQLearner
from cyberplayer.learn.qnet import QNetwork, init_params, layer_sizes
from cyberplayer.learn.replay import ReplayBuffer
from cyberplayer.learn.torch_learner import TorchQLearner

SIZES = layer_sizes(12, 9)


def _batch(rng, B=32):
    return (
        rng.normal(0, 0.4, (B, 12)).astype(np.float32),
        rng.integers(0, 9, B),
        -rng.random(B).astype(np.float32) * 0.1,
        rng.normal(0, 0.4, (B, 12)).astype(np.float32),
        np.ones(B, np.float32),
    )


SCALE = {
    "in_offset": np.linspace(-0.2, 0.2, 12),
    "in_gain": np.linspace(1.0, 3.0, 12),
    "in_ymin": -1.0,
    "out_offset": np.linspace(0.0, 0.2, 9),
    "out_gain": np.linspace(2.0, 2.9, 9),
    "out_ymin": -1.0,
}


@pytest.mark.parametrize("loss", ["mse", "huber", "mse_all"])
@pytest.mark.parametrize("double", [False, True])
@pytest.mark.parametrize("scaled", [False, True])
def test_numpy_gradient_equals_torch_autograd(loss, double, scaled):
    rng = np.random.default_rng(0)
    init = init_params(SIZES, rng)
    kw = SCALE if scaled else {}
    fast = FastQLearner(SIZES, init, loss=loss, double_dqn=double, optimizer="sgd", lr=0.1, **kw)
    ref = TorchQLearner(SIZES, init, loss=loss, double_dqn=double, optimizer="sgd", lr=0.1, **kw)
    # Make online and target differ so the TD target depends on both.
    fast.online.flat[:] += 0.01
    ref.online.set_flat(fast.online.copy_arrays())
    obs, act, rew, nxt, boot = _batch(rng)
    y = fast.td_targets(rew, nxt, boot)
    fast.gradient(obs, act, y)
    # Reference gradient by autograd on the same loss.
    ref.opt.zero_grad()
    st = ref.update(obs, act, rew, nxt, boot)  # also steps, but grads stay in .grad
    grads = [p.grad.numpy() for p in ref.online.parameters()]
    for g_fast, g_ref in zip(fast.grad.views, grads, strict=True):
        np.testing.assert_allclose(g_fast, g_ref, rtol=2e-4, atol=1e-7)
    assert np.isfinite(st.loss)


@pytest.mark.parametrize("loss", ["mse", "huber", "mse_all"])
@pytest.mark.parametrize("double", [False, True])
@pytest.mark.parametrize("scaled", [False, True])
def test_fused_kernel_gradient_equals_torch_autograd(loss, double, scaled):
    # The fused kernel fills grad during update() (before its optimiser step).
    rng = np.random.default_rng(0)
    init = init_params(SIZES, rng)
    kw = SCALE if scaled else {}
    fused = FastQLearner(
        SIZES, init, loss=loss, double_dqn=double, optimizer="sgd", lr=0.1, kernel="fused", **kw
    )
    ref = TorchQLearner(SIZES, init, loss=loss, double_dqn=double, optimizer="sgd", lr=0.1, **kw)
    fused.online.flat[:] += 0.01
    ref.online.set_flat(fused.online.copy_arrays())
    batch = _batch(rng)
    st_fused = fused.update(*batch)
    ref.opt.zero_grad()
    st_ref = ref.update(*batch)
    grads = [p.grad.numpy() for p in ref.online.parameters()]
    for g_fused, g_ref in zip(fused.grad.views, grads, strict=True):
        np.testing.assert_allclose(g_fused, g_ref, rtol=2e-4, atol=1e-7)
    assert st_fused.loss == pytest.approx(st_ref.loss, rel=1e-5)


@pytest.mark.parametrize(
    ("optimizer", "momentum", "loss", "double"),
    [
        ("adam", 0.0, "mse", False),
        ("sgd", 0.95, "huber", True),
        ("sgd", 0.0, "mse_all", False),
    ],
)
def test_fused_kernel_equals_the_numpy_kernel_on_the_same_batches(
    optimizer, momentum, loss, double
):
    rng = np.random.default_rng(2)
    init = init_params(SIZES, rng)
    kw = {
        "optimizer": optimizer,
        "momentum": momentum,
        "lr": 1e-3,
        "loss": loss,
        "double_dqn": double,
        **SCALE,
    }
    fused = FastQLearner(SIZES, init, kernel="fused", **kw)
    numpy_ = FastQLearner(SIZES, init, kernel="numpy", **kw)
    for k in range(100):
        b = _batch(rng)
        a, c = fused.update(*b), numpy_.update(*b)
        assert a.loss == pytest.approx(c.loss, rel=1e-5, abs=1e-7)
        assert a.max_abs_q == pytest.approx(c.max_abs_q, rel=1e-5)
        if k % 25 == 24:
            fused.sync_target()
            numpy_.sync_target()
    assert np.abs(fused.online.flat - numpy_.online.flat).max() <= 1e-5
    assert fused.steps == numpy_.steps == 100


@pytest.mark.parametrize(("optimizer", "momentum"), [("sgd", 0.95), ("adam", 0.0)])
def test_numpy_updates_track_torch_optim(optimizer, momentum):
    rng = np.random.default_rng(1)
    init = init_params(SIZES, rng)
    kw = {"optimizer": optimizer, "momentum": momentum, "lr": 1e-3, "loss": "huber"}
    fast = FastQLearner(SIZES, init, **kw)
    ref = TorchQLearner(SIZES, init, **kw)
    for k in range(20):
        b = _batch(rng)
        fast.update(*b)
        ref.update(*b)
        if k % 7 == 6:
            fast.sync_target()
            ref.sync_target()
    for a, b in zip(fast.online.copy_arrays(), ref.flat_params(), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-3, atol=2e-6)


def test_td_target_on_hand_made_batch():
    # A network whose output is its last bias only: Q_target(x', .) = [0, 1, ..., 8] / 10.
    init = [
        np.zeros(s, np.float32)
        for s in [(100, 12), (100,), (50, 100), (50,), (50, 50), (50,), (9, 50), (9,)]
    ]
    init[-1] = np.arange(9, dtype=np.float32) / 10
    lr = FastQLearner(SIZES, init, gamma=0.95)
    r = np.array([-0.1, -0.2], np.float32)
    y = lr.td_targets(r, np.zeros((2, 12), np.float32), np.array([1.0, 0.0], np.float32))
    np.testing.assert_allclose(y, [-0.1 + 0.95 * 0.8, -0.2], rtol=1e-6)


def test_matlab_momentum_semantics():
    # traingdm: dX = mc dX + lr (1 - mc) g  ==  torch SGD with lr (1 - mc).
    cfg = preset("paper")
    assert cfg.learner.torch_lr == pytest.approx(0.1 * 0.05)


def test_replay_buffer_is_circular_and_uniform():
    buf = ReplayBuffer(100, 2)
    for k in range(250):
        buf.add(np.full(2, k), k % 9, -k, np.full(2, k + 1))
    assert len(buf) == 100
    assert set(buf.obs[:, 0].astype(int)) == set(range(150, 250))
    rng = np.random.default_rng(0)
    counts = np.zeros(100)
    for _ in range(200):
        b = buf.sample(32, rng)
        assert b.obs.dtype == np.float32 and b.obs.shape == (32, 2)
        np.testing.assert_array_equal(b.next_obs[:, 0], b.obs[:, 0] + 1)
        np.testing.assert_array_equal(b.reward, -b.obs[:, 0])
        counts[(b.obs[:, 0] - 150).astype(int)] += 1
    # 6400 draws over 100 slots: every slot drawn, none far more than expected.
    assert counts.min() > 20 and counts.max() < 120
    other = ReplayBuffer(100, 2)
    other.load_state(buf.state())
    np.testing.assert_array_equal(other.obs, buf.obs)
    assert other.pos == buf.pos
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(3, 2).sample(1, rng)


SHORT = {"trial_s": 3.0, "learning_starts": 64, "buffer_size": 5000, "checkpoint_every": 2}


def _flat(tr):
    return np.concatenate([a.ravel() for a in tr.learner.online.copy_arrays()])


def test_same_seed_same_training_and_resume_is_exact(tmp_path):
    cfg = preset("dqn_signature", **SHORT)
    a = DQNTrainer(cfg, seed=3)
    a.train(max_trials=4)
    b = DQNTrainer(cfg, seed=3)
    b.train(max_trials=4)
    np.testing.assert_array_equal(_flat(a), _flat(b))
    c = DQNTrainer(cfg, seed=4)
    c.train(max_trials=4)
    assert not np.array_equal(_flat(a), _flat(c))
    # Stop after 2 trials, checkpoint, resume in a fresh trainer, finish: identical. The
    # checkpoint cadence changes no result, so the resumed run may use another.
    d = DQNTrainer(cfg, seed=3)
    d.train(max_trials=2)
    d.save_checkpoint(tmp_path / "ck.npz")
    cadence = cfg.replace(checkpoint_every=7)
    e = DQNTrainer.from_checkpoint(tmp_path / "ck.npz", cadence)
    assert e.config.learner.checkpoint_every == 7
    e.train(max_trials=4)
    np.testing.assert_array_equal(_flat(a), _flat(e))
    assert [lg.rms_gap for lg in a.logs] == [lg.rms_gap for lg in e.logs]
    assert e.total_steps == a.total_steps and e.epsilon == a.epsilon


def test_one_call_steps_equal_the_step_by_step_path():
    # FastQLearner.replay_step (buffer add, replay draw, fused update, next greedy action
    # in one compiled call) against ReplayBuffer.add, .indices, update_from and
    # greedy_action called one by one: the same bits everywhere.
    cfg = preset("dqn_signature", **SHORT)
    runs = []
    for one_call in (True, False):
        tr = DQNTrainer(cfg, seed=5)
        tr.one_call_steps = one_call
        assert tr._one_call_steps(imitating=False) is one_call
        tr.train(max_trials=4)
        runs.append(tr)
    a, b = runs
    assert a.learner.steps == b.learner.steps > 0
    np.testing.assert_array_equal(a.learner.online.flat, b.learner.online.flat)
    np.testing.assert_array_equal(a.learner.target.flat, b.learner.target.flat)
    np.testing.assert_array_equal(a.learner.v, b.learner.v)
    np.testing.assert_array_equal(a.buffer.obs, b.buffer.obs)
    np.testing.assert_array_equal(a.buffer.reward, b.buffer.reward)
    assert (a.buffer.pos, a.buffer.size) == (b.buffer.pos, b.buffer.size)
    assert a.rng.bit_generator.state == b.rng.bit_generator.state
    assert [lg.mean_loss for lg in a.logs] == [lg.mean_loss for lg in b.logs]
    assert [lg.max_abs_q for lg in a.logs] == [lg.max_abs_q for lg in b.logs]


def test_checkpoint_from_another_configuration_is_refused(tmp_path):
    cfg = preset("dqn_signature", **SHORT)
    tr = DQNTrainer(cfg, seed=0)
    tr.train(max_trials=1)
    tr.save_checkpoint(tmp_path / "ck.npz")
    with pytest.raises(CyberplayerError, match="another configuration"):
        DQNTrainer.from_checkpoint(tmp_path / "ck.npz", preset("paper", **SHORT))
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"garbage")
    with pytest.raises(CyberplayerError, match="not a readable training checkpoint"):
        DQNTrainer.from_checkpoint(bad)


def test_divergence_is_detected_with_trial_number():
    cfg = preset("dqn_signature", **SHORT, optimizer="sgd", lr=1e4, loss="mse")
    tr = DQNTrainer(cfg, seed=0)
    with pytest.raises(TrainingDiverged, match=r"diverged at trial \d+"):
        tr.train(max_trials=5)


def _greedy_tracking_error(policy, seeds=(101, 102, 103, 104)):
    g = VectorMirrorGame(len(seeds), max_neighbours=3, group="training", duration_s=15.0)
    obs, _ = g.reset(seed=list(seeds))
    total = 0.0
    while g.steps_left > 0:
        obs, r = g.step_unchecked(np.argmax(policy.q_values(obs), axis=1))
        total += r.sum()
    return -total / len(seeds)


def test_short_training_measurably_improves_the_cp():
    # The paper's observation (4N inputs) with the default optimiser settings.
    cfg = preset("dqn_signature", learning_starts=500, signature_input=False, target_lead=0)
    tr = DQNTrainer(cfg, seed=0)
    before = _greedy_tracking_error(tr.policy())
    tr.train(max_trials=40)
    after = _greedy_tracking_error(tr.policy())
    # Accumulated reward cost of the greedy CP against VT4 over held-out trials.
    assert after < 0.5 * before, (before, after)
    first = np.mean([lg.rms_gap for lg in tr.logs[:5]])
    last = np.mean([lg.rms_gap for lg in tr.logs[-10:]])
    assert last < 0.6 * first, (first, last)


def test_model_roundtrip_and_bad_model_files(tmp_path):
    cfg = preset("dqn_signature", **SHORT)
    tr = DQNTrainer(cfg, seed=0)
    tr.train(max_trials=2)
    pol = tr.policy()
    path = save_model(tmp_path / "model.pt", pol, tr.metadata())
    loaded = cyberplayer.load_policy(path)
    obs = np.random.default_rng(0).normal(0, 0.3, (50, 13))  # 4N + the signature input
    assert loaded.signature_inputs == 1 and loaded.metadata["signature_lead"] == 6
    np.testing.assert_allclose(loaded.q_values(obs), pol.q_values(obs), rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(loaded.q_values(obs), tr.learner.q_values(obs), rtol=1e-4, atol=1e-5)
    assert loaded.describe()["metadata"]["preset"] == "dqn_signature"
    assert loaded.metadata["algorithm"] == loaded.metadata["config"]["algorithm"] == "dqn"
    with pytest.raises(CyberplayerError, match="N = 3"):
        load_policy(path, max_neighbours=4)
    with pytest.raises(CyberplayerError, match="expects 4N"):
        loaded.q_values(np.zeros((1, 12)))
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"\x00not a model")
    with pytest.raises(CyberplayerError, match="not a readable model file"):
        load_policy(junk)
    foreign = tmp_path / "foreign.pt"
    torch.save({"weights": torch.zeros(3)}, foreign)
    with pytest.raises(CyberplayerError, match="not a cyberplayer model"):
        load_policy(foreign)
    other_actions = dict(tr.metadata(), actions=[-1.0, 0.0, 1.0] * 3)
    odd = save_model(tmp_path / "odd.pt", pol, other_actions)
    with pytest.raises(CyberplayerError, match="action set"):
        load_policy(odd)
    with pytest.raises(CyberplayerError, match="not found"):
        load_policy(tmp_path / "missing.pt")


def test_qnetwork_matches_flat_layout():
    rng = np.random.default_rng(0)
    init = init_params(SIZES, rng)
    net = QNetwork(12, 9)
    net.set_flat(init)
    for a, b in zip(net.get_flat(), init, strict=True):
        np.testing.assert_array_equal(a, b)
    z = rng.normal(size=(4, 12)).astype(np.float32)
    fast = FastQLearner(SIZES, init)
    np.testing.assert_allclose(
        net(torch.from_numpy(z)).detach().numpy(), fast.q_values(z), rtol=1e-5, atol=1e-6
    )


def test_config_validation():
    with pytest.raises(CyberplayerError, match="max_neighbours"):
        preset("dqn_signature", max_neighbours=0)
    with pytest.raises(CyberplayerError, match="unknown training preset"):
        preset("fastest")
    with pytest.raises(CyberplayerError, match="gamma"):
        preset("dqn_signature", gamma=1.5)
    cfg = preset("paper")
    assert cfg.to_dict()["buffer_size"] == 200_000 and cfg.algorithm == "dqn"
    assert (cfg.learner.batch_size, cfg.dqn.target_update, cfg.dqn.gamma) == (32, 150, 0.95)
    learner = cfg.learner
    assert (
        learner.epsilon_start,
        learner.epsilon_decay,
        learner.epsilon_min,
        cfg.game.trial_s,
    ) == (
        1.0,
        0.9,
        0.1,
        15.0,
    )


def test_the_fused_forward_pass_gives_the_policys_q_values() -> None:
    # The fused training kernel keeps its own forward pass (compiled, transposed, with a
    # rational tanh): on random weights and observations it gives the Q-values of the one
    # NumPy forward pass (mlp_forward, through the MLPPolicy those weights make) to float32
    # rounding, and the same greedy actions.
    from cyberplayer.learn import fused_learner as fused
    from cyberplayer.learn.numpy_learner import FlatParams
    from cyberplayer.policy import MLPPolicy

    rng = np.random.default_rng(7)
    for n_slots, hidden in ((3, (100, 50, 50)), (1, (8,)), (5, (20, 20))):
        sizes = layer_sizes(4 * n_slots, 9, hidden)
        params = FlatParams(sizes, init_params(sizes, rng))
        obs = rng.normal(0.0, 0.5, (64, sizes[0])).astype(np.float32)
        got = fused._forward(
            params.flat,
            fused.layout(sizes),
            np.ascontiguousarray(obs.T),
            np.empty(1, np.float32),
            False,
        )
        arrays = params.copy_arrays()
        policy = MLPPolicy(
            [a.astype(np.float64) for a in arrays[0::2]],
            [a.astype(np.float64) for a in arrays[1::2]],
            max_neighbours=n_slots,
        )
        want = policy.q_values(obs.astype(np.float64))
        assert got.shape == want.shape == (64, 9)
        np.testing.assert_allclose(got, want, rtol=0, atol=2e-5)
        learner = FastQLearner(sizes, arrays)
        greedy = [learner.greedy_action(o) for o in obs]
        # A near-tie may flip at float32 rounding; every pick is within it of the best.
        best = want[np.arange(64), greedy]
        assert (best >= want.max(axis=1) - 4e-5).all()


def test_numpy_sampler_trains_the_same_bits_as_the_compiled_one():
    # replay_step's mini-batch rows drawn by Generator.integers before the compiled call
    # instead of inside it (fast_random): the same numbers, so the same training.
    cfg = preset("default", **SHORT)
    runs = []
    for sampler in ("compiled", "numpy"):
        tr = DQNTrainer(cfg, seed=6)
        tr.learner.sampler = sampler
        tr.train(max_trials=3)
        runs.append(tr)
    a, b = runs
    assert a.learner.steps == b.learner.steps > 0
    np.testing.assert_array_equal(a.learner.online.flat, b.learner.online.flat)
    assert a.rng.bit_generator.state == b.rng.bit_generator.state
    with pytest.raises(ValueError, match="unknown sampler"):
        FastQLearner(SIZES, init_params(SIZES, np.random.default_rng(0)), sampler="ctypes")
