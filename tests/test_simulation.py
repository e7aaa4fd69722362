"""The group simulator: synchronous updates, determinism, presets, realism."""

import numpy as np
import pytest
import scipy.io as sio

from cyberplayer.core.constants import DT, n_steps
from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game import engine, presets
from cyberplayer.game.graphs import neighbour_mean_matrix
from cyberplayer.game.optimal_control import optimal_control_step
from cyberplayer.game.simulation import simulate, stack_params


def test_shapes_start_and_track():
    res = simulate(presets.group("validation"), duration_s=15.0, n_trials=3, seed=1)
    assert res.x.shape == (3, 4, 510) and res.v.shape == (3, 4, 510)
    assert res.names == ("VT5", "VT6", "VT7", "VT4")
    np.testing.assert_array_equal(res.x[:, :, 0], 0.0)  # all start at rest at 0
    np.testing.assert_array_equal(res.v[:, :, 0], 0.0)
    assert res.x.min() >= -0.5 and res.x.max() <= 0.5
    assert res.t[1] - res.t[0] == pytest.approx(DT)
    # A new random graph per trial, each without isolated nodes.
    assert (res.graphs.sum(axis=2) > 0).all()


def test_same_seed_same_result_and_trials_independent_of_batch():
    agents = presets.group("training")
    a = simulate(agents, duration_s=5.0, n_trials=3, seed=42)
    b = simulate(agents, duration_s=5.0, n_trials=3, seed=42)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.graphs, b.graphs)
    one = simulate(agents, duration_s=5.0, n_trials=1, seed=42)
    np.testing.assert_array_equal(one.x[0], a.x[0])
    c = simulate(agents, duration_s=5.0, n_trials=3, seed=43)
    assert not np.array_equal(a.x, c.x)


def test_update_is_synchronous_and_uses_neighbour_predictions():
    # Re-derive one step by hand from docs/original.md's inputs, with the old states only.
    agents = presets.group("validation")
    res = simulate(agents, duration_s=3.0, n_trials=1, seed=5, topology="complete")
    k = 40
    x, v = res.x[0, :, k], res.v[0, :, k]
    A = res.graphs[0].astype(float)
    W = A / A.sum(1, keepdims=True)
    r_v = W @ v
    r_p = W @ x + DT * r_v
    p = stack_params(agents)
    x1, v1 = optimal_control_step(x, v, r_p, r_v, res.sigma_v[0, :, k], p)
    np.testing.assert_allclose(res.x[0, :, k + 1], np.clip(x1, -0.5, 0.5), atol=1e-14)
    np.testing.assert_allclose(res.v[0, :, k + 1], v1, atol=1e-14)
    nxt = engine.step(x, v, neighbour_mean_matrix(res.graphs[0]), res.sigma_v[0, :, k], p)
    np.testing.assert_allclose(nxt.x, res.x[0, :, k + 1], atol=1e-14)


def test_group_coordinates():
    # Players that see each other move together: positions correlate strongly.
    res = simulate(
        presets.group("validation"), duration_s=30.0, n_trials=2, seed=3, topology="complete"
    )
    for tr in range(2):
        c = np.corrcoef(res.x[tr])
        assert c[np.triu_indices(4, 1)].min() > 0.5


def test_large_group_and_fixed_topologies():
    agents = [presets.paper_vt(1 + (i % 7)) for i in range(100)]
    for topo in ("ring", "path", "star", "complete"):
        res = simulate(agents, duration_s=2.0, topology=topo, seed=0)
        assert res.x.shape == (1, 100, n_steps(2.0))
        assert np.isfinite(res.x).all()


def test_roles_change_behaviour():
    lead = simulate(presets.group("validation", role="leader"), duration_s=20.0, seed=2)
    foll = simulate(presets.group("validation", role="follower"), duration_s=20.0, seed=2)

    # Followers weigh the neighbours far more than their own signature.
    def sig_corr(r):
        return np.mean([np.corrcoef(r.v[0, i], r.sigma_v[0, i])[0, 1] for i in range(4)])

    assert sig_corr(lead) > sig_corr(foll)


def test_bad_arguments():
    agents = presets.group("validation")
    with pytest.raises(CyberplayerError, match="duration"):
        simulate(agents, duration_s=-1.0)
    with pytest.raises(CyberplayerError, match="trials"):
        simulate(agents, n_trials=0)
    with pytest.raises(CyberplayerError, match="topology"):
        simulate(agents, topology="lattice")
    with pytest.raises(CyberplayerError, match="group preset"):
        presets.group("nope")
    with pytest.raises(CyberplayerError, match="VT9"):
        presets.paper_vt(9)


def _dominant_frequency(x):
    x = x - x.mean()
    f = np.fft.rfftfreq(x.size, DT)
    p = np.abs(np.fft.rfft(x)) ** 2
    return f[1:][np.argmax(p[1:])]


def test_vt_group_looks_like_the_authors_trial(markov_dir, example_trial):
    # The authors' recorded trial (rows 1-4 assumed VT5, VT6, VT7, VT4; docs/original.md gives
    # their statistics: position sd 0.10-0.12, velocity sd 0.22-0.29, 0.23-0.27 Hz).
    data = sio.loadmat(example_trial, squeeze_me=True)["keep_data"]
    theirs = data[1:5]
    agents = presets.group("validation", matlab_dir=markov_dir)
    res = simulate(agents, duration_s=60.0, n_trials=6, seed=0)
    ours_sd = res.x.std(axis=2).mean(axis=0)
    their_sd = theirs.std(axis=1)
    ours_vsd = res.v.std(axis=2).mean(axis=0)
    their_vsd = np.gradient(theirs, DT, axis=1).std(axis=1)
    assert res.x.shape[2] == data.shape[1] == 2010
    np.testing.assert_allclose(ours_sd, their_sd, rtol=0.35)
    np.testing.assert_allclose(ours_vsd, their_vsd, rtol=0.35)
    ours_f = np.median([[_dominant_frequency(res.x[t, i]) for i in range(4)] for t in range(6)])
    their_f = np.median([_dominant_frequency(r) for r in theirs])
    assert ours_f == pytest.approx(their_f, abs=0.1)


def test_the_compiled_trial_loop_is_the_step_loop_bit_for_bit():
    # engine.play_vts (simulate, the shadow environment) against engine.step per sample.
    import numpy as np

    from cyberplayer.game import engine, graphs, presets
    from cyberplayer.game.simulation import stack_params

    rng = np.random.default_rng(5)
    members = presets.group("all")
    W = graphs.neighbour_mean_matrix(np.stack([graphs.original_random(7, rng) for _ in range(3)]))
    S = 300
    v_sigma = rng.normal(0, 0.5, (3, 7, S))
    params = stack_params(members)
    X, V = engine.play_vts(W, v_sigma, params, S)
    x, v = np.zeros_like(X), np.zeros_like(V)
    for k in range(S - 1):
        nxt = engine.step(x[:, :, k], v[:, :, k], W, v_sigma[:, :, k], params)
        x[:, :, k + 1], v[:, :, k + 1] = nxt.x, nxt.v
    assert np.array_equal(X, x) and np.array_equal(V, v)
    assert np.abs(X).max() <= 0.5 and np.abs(X).max() > 0.01


def test_the_compiled_trial_loop_reports_an_unsolvable_step_as_the_step_does():
    import numpy as np
    import pytest

    from cyberplayer.core.errors import SolverError
    from cyberplayer.game import engine, graphs, presets
    from cyberplayer.game.simulation import stack_params

    W = graphs.neighbour_mean_matrix(graphs.complete(4)[None])
    v_sigma = np.zeros((1, 4, 50))
    v_sigma[0, 2, 30] = 1e120  # far outside any physical range: the solve overflows
    with pytest.raises(SolverError, match="not solved"):
        engine.play_vts(W, v_sigma, stack_params(presets.group("validation")), 50)
