"""Sparse interaction graphs: large populations without a dense adjacency matrix.

A group of more than :data:`SPARSE_FROM` - 1 players gets one :class:`scipy.sparse.csr_array`
adjacency matrix per trial (symmetric, boolean, no self loops) instead of the dense
matrices of :mod:`cyberplayer.game.graphs`, and its neighbour means are a sparse product
(:func:`neighbour_mean_operator`): memory and time grow with the number of edges, not
with the square of the group size. Smaller groups keep the dense matrices and their
random streams, so every result of a group of up to 256 players is unchanged.

The topologies are those of :class:`cyberplayer.game.graphs.Topology`, with the same
distributions: ``"erdos-renyi"`` draws the number of edges from its binomial law and
then that many distinct pairs uniformly (:func:`erdos_renyi_sparse`), which is G(n, p);
``"ring"``, ``"path"`` and ``"star"`` are built from their edge lists; ``"complete"``,
``"random"`` (every pair with probability 1/2) and ``"custom"`` are dense by nature and
are converted from their dense matrices.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game.graphs import MAX_TRIES, Topology, check_n, check_p, check_rng

#: Groups of at least this many players get sparse graphs.
SPARSE_FROM = 257


def _from_edges(n: int, i: NDArray[np.int64], j: NDArray[np.int64]) -> Any:
    """The symmetric boolean CSR matrix of the undirected edges ``(i[k], j[k])``."""
    from scipy import sparse

    rows = np.concatenate([i, j])
    cols = np.concatenate([j, i])
    A = sparse.csr_array((np.ones(rows.size, dtype=bool), (rows, cols)), shape=(n, n))
    A.sum_duplicates()
    A.sort_indices()
    return A


def _pairs(n: int, k: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Row-major index ``k`` of the strict upper triangle of an ``n x n`` matrix -> (i, j)."""
    # Row i starts at s(i) = i (2n - i - 1) / 2; invert the quadratic, then correct the
    # rounding of the square root by one row where needed.
    b = 2 * n - 1
    i = np.floor((b - np.sqrt(b * b - 8.0 * k)) / 2).astype(np.int64)
    start = i * (2 * n - i - 1) // 2
    i = np.where(start > k, i - 1, i)
    nxt = (i + 1) * (2 * n - i - 2) // 2
    i = np.where(k >= nxt, i + 1, i)
    start = i * (2 * n - i - 1) // 2
    return i, k - start + i + 1


def erdos_renyi_sparse(
    n: int,
    p: float,
    rng: np.random.Generator,
    connected: bool = True,
    *,
    max_tries: int = MAX_TRIES,
) -> Any:
    """G(n, p) as a sparse matrix, by default resampled until it is connected.

    The number of edges is drawn from Binomial(n (n - 1) / 2, p), then that many distinct
    pairs uniformly: the law of G(n, p), in memory proportional to the edges.

    Raises
    ------
    CyberplayerError
        If ``p`` is outside ``(0, 1]``, or no connected graph was drawn in ``max_tries``
        draws (connectivity needs p above about ln(n) / n).
    """
    from scipy.sparse.csgraph import connected_components

    n = check_n(n, what="an Erdos-Renyi graph")
    p = check_p(p)
    pairs = n * (n - 1) // 2
    for _ in range(max_tries if connected else 1):
        m = int(rng.binomial(pairs, p))
        k = rng.choice(pairs, size=m, replace=False).astype(np.int64)
        A = _from_edges(n, *_pairs(n, k))
        if not connected or connected_components(A, directed=False)[0] == 1:
            return A
    raise CyberplayerError(
        f"no connected Erdos-Renyi graph G(n={n}, p={p}) in {max_tries} draws: p is too "
        f"small for {n} players (connectivity needs p above about ln(n)/n = "
        f"{math.log(n) / n:.3g})"
    )


def sparse_graph(topology: Topology, n: int, rng: np.random.Generator | None = None) -> Any:
    """One graph of ``n`` players of ``topology`` as a sparse matrix (same law as
    :meth:`Topology.graph`)."""
    idx = np.arange(n, dtype=np.int64)
    if topology.name == "erdos-renyi":
        rng = check_rng(rng, "the 'erdos-renyi' topology")
        return erdos_renyi_sparse(n, float(topology.p or 0.0), rng)
    if topology.name == "ring":
        return _from_edges(check_n(n, minimum=3, what="a ring"), idx, (idx + 1) % n)
    if topology.name == "path":
        return _from_edges(check_n(n, what="a path"), idx[:-1], idx[1:])
    if topology.name == "star":
        centre = 0 if topology.centre is None else topology.centre
        if centre >= n:
            topology.graph(n)  # the dense constructor's error names the problem
        others = idx[idx != centre]
        return _from_edges(n, np.full(others.size, centre, dtype=np.int64), others)
    from scipy import sparse

    return sparse.csr_array(topology.graph(n, rng))  # dense by nature


def neighbour_mean_operator(graphs: Sequence[Any]) -> Any:
    """Row-normalised block-diagonal matrix of a batch of sparse graphs: applied to the
    states of every trial, flattened in (trial, player) order, it gives each player's
    unweighted neighbour mean (the sparse :func:`cyberplayer.game.graphs.neighbour_mean_matrix`).

    Raises
    ------
    ValueError
        If a node has no neighbour: its neighbour mean is undefined.
    """
    from scipy import sparse

    blocks = []
    for k, A in enumerate(graphs):
        deg = np.diff(A.indptr)
        if (deg == 0).any():
            node = int(np.flatnonzero(deg == 0)[0])
            raise ValueError(
                f"node {node} of graph ({k},) has no neighbours: its neighbour mean is undefined"
            )
        W = sparse.csr_array((np.repeat(1.0 / deg, deg), A.indices, A.indptr), shape=A.shape)
        blocks.append(W)
    return sparse.block_diag(blocks, format="csr")


def degree_summary(graphs: Sequence[Any]) -> dict[str, float]:
    """Minimum, mean and maximum degree over every player of every graph."""
    deg = np.concatenate([np.diff(A.indptr) for A in graphs])
    return {"min": int(deg.min()), "mean": float(deg.mean()), "max": int(deg.max())}


def edge_rows(graphs: Sequence[Any]) -> Iterator[tuple[int, int, int]]:
    """``(trial, i, j)`` for every edge ``i < j`` of every graph (the ``graphs.csv`` rows)."""
    from scipy import sparse

    for k, A in enumerate(graphs):
        upper = sparse.triu(A, k=1).tocoo()
        order = np.lexsort((upper.col, upper.row))
        for i, j in zip(upper.row[order].tolist(), upper.col[order].tolist(), strict=True):
            yield k, i, j
