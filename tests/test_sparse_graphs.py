"""Large populations: sparse graphs and neighbour means, the same law and the same means as
the dense ones, and simulations of groups above the sparse threshold."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import sparse

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game import engine, graphs, presets
from cyberplayer.game.simulation import simulate
from cyberplayer.game.sparse_graphs import (
    SPARSE_FROM,
    _pairs,
    degree_summary,
    edge_rows,
    erdos_renyi_sparse,
    neighbour_mean_operator,
    sparse_graph,
)
from cyberplayer.io.files import read_table


@pytest.mark.parametrize("n", [2, 3, 7, 40, 101])
def test_pair_indices_map_to_the_upper_triangle_in_row_major_order(n) -> None:
    i, j = _pairs(n, np.arange(n * (n - 1) // 2))
    ti, tj = np.triu_indices(n, k=1)
    assert np.array_equal(i, ti) and np.array_equal(j, tj)


def test_sparse_erdos_renyi_is_g_n_p() -> None:
    rng = np.random.default_rng(0)
    n, p = 300, 0.05
    pairs = n * (n - 1) // 2
    counts = []
    for _ in range(100):
        A = erdos_renyi_sparse(n, p, rng)
        assert (A != A.T).nnz == 0 and A.diagonal().sum() == 0  # symmetric, no self loops
        assert sparse.csgraph.connected_components(A, directed=False)[0] == 1
        counts.append(A.nnz // 2)
    # Edge count Binomial(pairs, p): the mean of 100 draws within 4 standard errors.
    se = np.sqrt(pairs * p * (1 - p) / 100)
    assert abs(np.mean(counts) - pairs * p) < 4 * se
    # Every pair equally likely: node degrees have the binomial mean.
    deg = degree_summary([erdos_renyi_sparse(n, p, rng) for _ in range(20)])
    assert abs(deg["mean"] - (n - 1) * p) < 0.5


def test_too_small_p_for_connectivity_is_one_clear_error() -> None:
    with pytest.raises(CyberplayerError, match="too small"):
        erdos_renyi_sparse(2000, 1e-4, np.random.default_rng(0), max_tries=3)


@pytest.mark.parametrize("name", ["ring", "path", "star", "complete", "custom"])
def test_fixed_topologies_equal_their_dense_graphs(name) -> None:
    n = 9
    adjacency = graphs.ring(n) if name == "custom" else None
    topo = graphs.Topology(name, adjacency=adjacency)
    A = sparse_graph(topo, n)
    assert np.array_equal(A.toarray(), topo.graph(n))


def test_sparse_and_dense_neighbour_means_agree_on_random_graphs() -> None:
    rng = np.random.default_rng(4)
    dense = np.stack([graphs.erdos_renyi(30, 0.2, rng) for _ in range(3)])
    x, v = rng.normal(size=(3, 30)), rng.normal(size=(3, 30))
    mx, mv = engine.neighbour_means(graphs.neighbour_mean_matrix(dense), x, v)
    W = neighbour_mean_operator([sparse.csr_array(a) for a in dense])
    sx, sv = engine.neighbour_means(W, x, v)
    np.testing.assert_allclose(sx, mx, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(sv, mv, rtol=1e-13, atol=1e-15)
    # and the mean of one row is the mean of that node's neighbours
    nbrs = np.flatnonzero(dense[1, 7])
    assert sx[1, 7] == pytest.approx(x[1, nbrs].mean(), rel=1e-14)


def test_an_isolated_node_is_refused() -> None:
    A = sparse.csr_array(graphs.path(4))
    B = A.tolil()
    B[0, 1] = B[1, 0] = False
    with pytest.raises(ValueError, match="node 0 of graph"):
        neighbour_mean_operator([A, sparse.csr_array(B.toarray())])


def test_a_large_group_simulates_on_sparse_graphs_reproducibly() -> None:
    members = [presets.paper_vt(1 + i % 7) for i in range(SPARSE_FROM + 3)]
    kwargs = {
        "duration_s": 1.5,
        "n_trials": 2,
        "topology": "erdos-renyi",
        "topology_options": {"p": 0.05},
        "seed": 3,
    }
    a = simulate(members, **kwargs)
    b = simulate(members, **kwargs)
    assert a.is_sparse and len(a.graphs) == 2 and a.graphs[0].shape == (260, 260)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.v, b.v)
    assert np.abs(a.x).max() <= 0.5 and np.isfinite(a.v).all()
    # neighbour_mean of an agent: the mean of its neighbours' positions, per trial
    nbrs = a.graphs[1].indices[a.graphs[1].indptr[5] : a.graphs[1].indptr[6]]
    np.testing.assert_allclose(a.neighbour_mean(5)[1], a.x[1, nbrs].mean(axis=0))
    assert [row for row in edge_rows(a.graphs) if row[0] == 0] == sorted(
        (0, int(i), int(j)) for i, j in zip(*sparse.triu(a.graphs[0], k=1).nonzero(), strict=True)
    )


def test_simulate_cli_with_a_large_group(cli, tmp_path) -> None:
    out = tmp_path / "big"
    r = cli(
        "simulate",
        "--members",
        "4*200,5*60",
        "--topology",
        "ring",
        "--duration",
        "1",
        "--out",
        str(out),
    )
    assert r.returncode == 0
    assert "260 players (200 VT4, 60 VT5)" in r.stdout and "VT4, VT4" not in r.stdout
    meta = json.loads((out / "meta.json").read_text())
    assert meta["graphs"]["edges"] == [260] and meta["graphs"]["degree"]["max"] == 2
    edges = read_table(out / "graphs.csv")
    assert edges.column_names == ["trial", "i", "j"] and edges.num_rows == 260
    assert (out / "trial.png").stat().st_size > 0


@pytest.mark.parametrize("members", ["4*0", "4*x", "VT9*3"])
def test_a_bad_member_count_or_vt_is_one_line_exit_2(cli, tmp_path, members) -> None:
    r = cli("simulate", "--members", members, "--duration", "1", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()
