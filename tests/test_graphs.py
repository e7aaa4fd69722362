"""Interaction graphs: constructors, validation, neighbour means, topologies."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.game import graphs
from cyberplayer.game.graphs import (
    TOPOLOGIES,
    Topology,
    complete,
    components,
    degrees,
    erdos_renyi,
    from_adjacency,
    is_connected,
    load_adjacency,
    make_topology,
    neighbour_lists,
    neighbour_mean_matrix,
    original_random,
    path,
    ring,
    sample_graphs,
    star,
)

SIZES = [2, 3, 4, 5, 7, 10, 100]


def assert_simple_graph(A: np.ndarray) -> None:
    """Symmetric boolean matrix without self loops."""
    assert A.dtype == bool
    assert A.ndim == 2 and A.shape[0] == A.shape[1]
    assert np.array_equal(A, A.T)
    assert not A.diagonal().any()


def n_edges(A: np.ndarray) -> int:
    return int(np.triu(A, k=1).sum())


# ------------------------------------------------------------------- constructors


@pytest.mark.parametrize("n", SIZES)
def test_complete(n: int) -> None:
    A = complete(n)
    assert_simple_graph(A)
    assert (degrees(A) == n - 1).all()
    assert n_edges(A) == n * (n - 1) // 2


@pytest.mark.parametrize("n", [n for n in SIZES if n >= 3])
def test_ring(n: int) -> None:
    A = ring(n)
    assert_simple_graph(A)
    assert (degrees(A) == 2).all()
    assert n_edges(A) == n
    assert is_connected(A)
    for i in range(n):
        assert neighbour_lists(A)[i] == sorted({(i - 1) % n, (i + 1) % n})


@pytest.mark.parametrize("n", SIZES)
def test_path(n: int) -> None:
    A = path(n)
    assert_simple_graph(A)
    assert n_edges(A) == n - 1
    expected = np.full(n, 2)
    expected[[0, -1]] = 1
    assert np.array_equal(degrees(A), expected)
    assert is_connected(A)


@pytest.mark.parametrize("n", SIZES)
@pytest.mark.parametrize("where", ["first", "last"])
def test_star(n: int, where: str) -> None:
    centre = 0 if where == "first" else n - 1
    A = star(n, centre=centre)
    assert_simple_graph(A)
    assert n_edges(A) == n - 1
    deg = degrees(A)
    assert deg[centre] == n - 1
    assert (np.delete(deg, centre) == 1).all()
    assert all(neighbour_lists(A)[i] == [centre] for i in range(n) if i != centre)


def test_star_default_centre_is_node_zero() -> None:
    assert np.array_equal(star(5), star(5, centre=0))


def test_ring_of_three_is_complete() -> None:
    assert np.array_equal(ring(3), complete(3))


@pytest.mark.parametrize("build", [complete, path, star, ring])
@pytest.mark.parametrize("n", [0, 1, -3])
def test_too_few_players(build, n: int) -> None:
    with pytest.raises(CyberplayerError, match="at least"):
        build(n)


def test_ring_needs_three() -> None:
    with pytest.raises(CyberplayerError, match="a ring needs at least 3 players"):
        ring(2)


@pytest.mark.parametrize("n", [2.0, "4", True, None])
def test_n_must_be_an_integer(n: object) -> None:
    with pytest.raises(CyberplayerError, match="must be an integer"):
        complete(n)  # type: ignore[arg-type]


@pytest.mark.parametrize("centre", [4, 10, -1])
def test_star_centre_out_of_range(centre: int) -> None:
    with pytest.raises(CyberplayerError, match="star centre"):
        star(4, centre=centre)


def test_constructors_accept_numpy_integers() -> None:
    assert np.array_equal(star(np.int64(4), centre=np.int64(2)), star(4, centre=2))


# ------------------------------------------------------------- the authors' graph


def all_graphs(n: int) -> list[np.ndarray]:
    """Every labelled simple graph on n nodes."""
    pairs = list(itertools.combinations(range(n), 2))
    result = []
    for bits in itertools.product([False, True], repeat=len(pairs)):
        A = np.zeros((n, n), dtype=bool)
        for (i, j), bit in zip(pairs, bits, strict=True):
            A[i, j] = A[j, i] = bit
        result.append(A)
    return result


@pytest.mark.parametrize("n", SIZES)
def test_original_random_is_simple_without_isolated_nodes(n: int) -> None:
    rng = np.random.default_rng(1234 + n)
    for _ in range(200 if n <= 10 else 20):
        A = original_random(n, rng)
        assert_simple_graph(A)
        assert degrees(A).min() >= 1


def test_original_random_n2_is_the_single_edge() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        assert np.array_equal(original_random(2, rng), complete(2))


def test_original_random_edge_frequency_is_one_half() -> None:
    # With n = 30 conditioning on "no isolated node" changes nothing measurable
    # (P(isolated) ~ 30 * 2**-29), so each pair is an edge with probability 1/2.
    rng = np.random.default_rng(2021)
    n, draws = 30, 400
    upper = np.triu_indices(n, k=1)
    freq = np.mean([original_random(n, rng)[upper] for _ in range(draws)])
    # 174,000 Bernoulli(1/2) trials: sd 0.0012; the seed is fixed, the margin is 8 sd.
    assert abs(freq - 0.5) < 0.01


def test_original_random_n4_is_uniform_over_graphs_without_isolated_nodes() -> None:
    # Known answer by enumeration: of the 64 graphs on 4 labelled nodes, 41 have no
    # isolated node; with p = 1/2 and rejection, each is equally likely; 3 of them are
    # two separate pairs (the original does not require connectivity).
    valid = [A for A in all_graphs(4) if degrees(A).min() >= 1]
    assert len(valid) == 41
    two_pairs = [A for A in valid if len(components(A)) == 2]
    assert len(two_pairs) == 3
    assert all((degrees(A) == 1).all() for A in two_pairs)

    rng = np.random.default_rng(7)
    draws = 20_000
    counts: dict[bytes, int] = {}
    for _ in range(draws):
        key = np.packbits(original_random(4, rng)).tobytes()
        counts[key] = counts.get(key, 0) + 1
    assert len(counts) == 41
    expected = draws / 41
    # Each count is Binomial(20000, 1/41): sd about 15.4; the margin is over 6 sd.
    assert all(abs(c - expected) < 100 for c in counts.values())
    n_split = sum(counts.get(np.packbits(A).tobytes(), 0) for A in two_pairs)
    assert n_split > 0
    assert abs(n_split / draws - 3 / 41) < 0.01


def test_original_random_is_deterministic_for_a_seed() -> None:
    a = [original_random(6, np.random.default_rng(42)) for _ in range(3)]
    assert all(np.array_equal(a[0], b) for b in a[1:])
    rng1, rng2 = np.random.default_rng(5), np.random.default_rng(5)
    for _ in range(10):
        assert np.array_equal(original_random(10, rng1), original_random(10, rng2))


def test_original_random_needs_a_generator() -> None:
    with pytest.raises(CyberplayerError, match=r"numpy\.random\.Generator"):
        original_random(4, None)  # type: ignore[arg-type]
    with pytest.raises(CyberplayerError, match=r"numpy\.random\.Generator"):
        original_random(4, 0)  # type: ignore[arg-type]


# ------------------------------------------------------------------- Erdos-Renyi


@pytest.mark.parametrize(("n", "p"), [(2, 0.5), (4, 0.5), (10, 0.3), (100, 0.1), (100, 1.0)])
def test_erdos_renyi_is_connected(n: int, p: float) -> None:
    rng = np.random.default_rng(n)
    for _ in range(20):
        A = erdos_renyi(n, p, rng)
        assert_simple_graph(A)
        assert is_connected(A)


def test_erdos_renyi_p1_is_complete() -> None:
    assert np.array_equal(erdos_renyi(6, 1.0, np.random.default_rng(0)), complete(6))


def test_erdos_renyi_edge_frequency() -> None:
    rng = np.random.default_rng(3)
    n, p = 40, 0.3
    upper = np.triu_indices(n, k=1)
    freq = np.mean([erdos_renyi(n, p, rng, connected=False)[upper] for _ in range(200)])
    # 156,000 Bernoulli(0.3) trials: sd 0.0012.
    assert abs(freq - p) < 0.01


def test_erdos_renyi_unconnected_may_be_disconnected() -> None:
    rng = np.random.default_rng(0)
    drawn = [erdos_renyi(10, 0.05, rng, connected=False) for _ in range(20)]
    assert not all(is_connected(A) for A in drawn)


def test_erdos_renyi_hopeless_p_raises() -> None:
    with pytest.raises(CyberplayerError, match=r"no connected Erdos-Renyi graph.*too small"):
        erdos_renyi(100, 0.001, np.random.default_rng(0), max_tries=50)


@pytest.mark.parametrize("p", [0, -0.1, 1.5, float("nan"), float("inf"), "0.5", True])
def test_erdos_renyi_bad_p(p: object) -> None:
    with pytest.raises(CyberplayerError, match="edge probability p"):
        erdos_renyi(5, p, np.random.default_rng(0))  # type: ignore[arg-type]


def test_erdos_renyi_is_deterministic_for_a_seed() -> None:
    a = erdos_renyi(20, 0.2, np.random.default_rng(9))
    b = erdos_renyi(20, 0.2, np.random.default_rng(9))
    assert np.array_equal(a, b)


# ---------------------------------------------------------------- from_adjacency


def test_from_adjacency_accepts_ints_floats_and_bools() -> None:
    expected = path(3)
    for matrix in (
        [[0, 1, 0], [1, 0, 1], [0, 1, 0]],
        np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 1.0], [0.0, 1.0, 0.0]]),
        expected,
        expected.astype(np.uint8),
    ):
        A = from_adjacency(matrix)
        assert A.dtype == bool
        assert np.array_equal(A, expected)


def test_from_adjacency_returns_a_copy() -> None:
    source = complete(3)
    A = from_adjacency(source)
    A[0, 1] = False
    assert source[0, 1]


@pytest.mark.parametrize(
    ("matrix", "message"),
    [
        ([0, 1, 1, 0], "must be 2-D, got shape (4,)"),
        (np.zeros((2, 2, 2)), "must be 2-D, got shape (2, 2, 2)"),
        ([[0, 1, 1], [1, 0, 1]], "must be square, got shape (2, 3)"),
        ([[0]], "at least 2 nodes"),
        (np.zeros((0, 0)), "at least 2 nodes"),
        ([[0, 2], [2, 0]], "entries must be 0 or 1: A[0,1]=2"),
        ([[0, 1], [0.5, 0]], "entries must be 0 or 1: A[1,0]=0.5"),
        ([[0, 1], [-1, 0]], "entries must be 0 or 1: A[1,0]=-1"),
        ([[0, 1], [1, float("nan")]], "entries must be 0 or 1: A[1,1]=nan"),
        ([["0", "1"], ["1", "0"]], "entries must be 0 or 1, got an array of dtype <U1"),
        ([[0, 1, 0], [1, 1, 1], [0, 1, 0]], "self loop: A[1,1]=1"),
        ([[0, 1, 1], [1, 0, 0], [0, 0, 0]], "not symmetric: A[0,2]=1 but A[2,0]=0"),
        ([[0, 1, 0], [1, 0, 0], [0, 0, 0]], "isolated node (no neighbours): node 2"),
        ([[0, 1], [1]], "not a rectangular array"),
    ],
)
def test_from_adjacency_rejects(matrix: object, message: str) -> None:
    with pytest.raises(CyberplayerError) as info:
        from_adjacency(matrix)  # type: ignore[arg-type]
    text = str(info.value)
    assert message in text
    assert "\n" not in text
    assert isinstance(info.value, ValueError)


def test_from_adjacency_accepts_a_disconnected_graph_without_isolated_nodes() -> None:
    two_pairs = [[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 1], [0, 0, 1, 0]]
    A = from_adjacency(two_pairs)
    assert components(A) == [[0, 1], [2, 3]]
    assert not is_connected(A)


# ---------------------------------------------------------------- load_adjacency


RING4_TEXT = "0 1 0 1\n1 0 1 0\n0 1 0 1\n1 0 1 0\n"


@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("ring.txt", RING4_TEXT),
        ("ring.csv", RING4_TEXT.replace(" ", ",")),
        ("ring.csv", "# a ring of four\n0, 1, 0, 1\n\n1, 0, 1, 0  # row 1\n0,1,0,1\n1,0,1,0\n"),
        ("ring.dat", RING4_TEXT.replace(" ", "\t").replace("1", "1.0")),
    ],
)
def test_load_adjacency_text(tmp_path: Path, name: str, text: str) -> None:
    file = tmp_path / name
    file.write_text(text)
    assert np.array_equal(load_adjacency(file), ring(4))
    assert np.array_equal(load_adjacency(str(file)), ring(4))


def test_load_adjacency_npy(tmp_path: Path) -> None:
    file = tmp_path / "star.npy"
    np.save(file, star(5, centre=2).astype(np.int8))
    assert np.array_equal(load_adjacency(file), star(5, centre=2))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("0 1\n1 0 1\n", "line 2: 3 entries, but earlier rows have 2"),
        ("0 x\n1 0\n", "line 1: not a number: 'x'"),
        ("# nothing\n\n", "no matrix rows found"),
        ("0 1 1\n1 0 0\n0 0 0\n", "not symmetric: A[0,2]=1 but A[2,0]=0"),
        ("0 1\n1 1\n", "self loop: A[1,1]=1"),
    ],
)
def test_load_adjacency_errors_name_the_file(tmp_path: Path, text: str, message: str) -> None:
    file = tmp_path / "bad.csv"
    file.write_text(text)
    with pytest.raises(CyberplayerError) as info:
        load_adjacency(file)
    assert str(file) in str(info.value)
    assert message in str(info.value)


def test_load_adjacency_missing_file(tmp_path: Path) -> None:
    file = tmp_path / "missing.csv"
    with pytest.raises(CyberplayerError, match=r"adjacency file .*missing\.csv.* not found"):
        load_adjacency(file)


def test_load_adjacency_bad_npy(tmp_path: Path) -> None:
    file = tmp_path / "objects.npy"
    np.save(file, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(CyberplayerError, match=r"objects\.npy"):
        load_adjacency(file)


def test_load_adjacency_binary_text_file(tmp_path: Path) -> None:
    file = tmp_path / "binary.csv"
    file.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(CyberplayerError, match=r"binary\.csv"):
        load_adjacency(file)


# ------------------------------------------------------------ neighbour helpers


def test_neighbour_lists_are_in_player_order() -> None:
    A = from_adjacency([[0, 1, 1, 0], [1, 0, 0, 1], [1, 0, 0, 1], [0, 1, 1, 0]])
    assert neighbour_lists(A) == [[1, 2], [0, 3], [0, 3], [1, 2]]
    assert all(isinstance(j, int) for row in neighbour_lists(A) for j in row)


@pytest.mark.parametrize("n", SIZES)
def test_neighbour_mean_matrix_rows_sum_to_one(n: int) -> None:
    rng = np.random.default_rng(n)
    for A in (complete(n), path(n), star(n), original_random(n, rng)):
        W = neighbour_mean_matrix(A)
        assert W.dtype == np.float64
        assert W.shape == (n, n)
        np.testing.assert_allclose(W.sum(axis=1), 1.0, rtol=0, atol=1e-12)
        assert np.array_equal(W > 0, A)


def test_neighbour_mean_matrix_hand_computed() -> None:
    # 0 - 1, 0 - 2, 2 - 3: neighbours 0: {1, 2}; 1: {0}; 2: {0, 3}; 3: {2}.
    A = from_adjacency([[0, 1, 1, 0], [1, 0, 0, 0], [1, 0, 0, 1], [0, 0, 1, 0]])
    x = np.array([0.4, -0.2, 0.1, 0.3])
    expected = np.array([(-0.2 + 0.1) / 2, 0.4, (0.4 + 0.3) / 2, 0.1])
    np.testing.assert_allclose(neighbour_mean_matrix(A) @ x, expected, rtol=0, atol=1e-15)
    # Several signals at once: (n, n) @ (n, samples).
    X = np.stack([x, 2 * x, -x], axis=1)
    np.testing.assert_allclose(neighbour_mean_matrix(A) @ X, np.outer(expected, [1, 2, -1]))


def test_neighbour_mean_matrix_agrees_with_neighbour_lists() -> None:
    rng = np.random.default_rng(11)
    A = original_random(100, rng)
    x = rng.uniform(-0.5, 0.5, size=100)
    means = [x[nbrs].mean() for nbrs in neighbour_lists(A)]
    np.testing.assert_allclose(neighbour_mean_matrix(A) @ x, means, rtol=1e-12)


def test_neighbour_mean_matrix_batched() -> None:
    rng = np.random.default_rng(12)
    batch = sample_graphs("random", 5, 8, rng)
    W = neighbour_mean_matrix(batch)
    assert W.shape == (8, 5, 5)
    for k in range(8):
        np.testing.assert_array_equal(W[k], neighbour_mean_matrix(batch[k]))
    x = rng.normal(size=(8, 5))
    batched = (W @ x[..., None])[..., 0]
    looped = np.stack([W[k] @ x[k] for k in range(8)])
    np.testing.assert_allclose(batched, looped, rtol=1e-14)


def test_neighbour_mean_matrix_isolated_node() -> None:
    A = np.zeros((3, 3), dtype=bool)
    A[0, 1] = A[1, 0] = True
    with pytest.raises(ValueError, match="node 2 has no neighbours"):
        neighbour_mean_matrix(A)
    batch = np.stack([complete(3), A])
    with pytest.raises(ValueError, match=r"node 2 of graph \(1,\) has no neighbours"):
        neighbour_mean_matrix(batch)


@pytest.mark.parametrize("shape", [(3,), (2, 3), (4, 2, 3)])
def test_helpers_reject_bad_shapes(shape: tuple[int, ...]) -> None:
    bad = np.zeros(shape)
    with pytest.raises(ValueError, match="adjacency matrix must"):
        neighbour_mean_matrix(bad)
    if len(shape) != 2 or shape[0] != shape[1]:
        with pytest.raises(ValueError, match="adjacency matrix must"):
            neighbour_lists(bad)
        with pytest.raises(ValueError, match="adjacency matrix must"):
            components(bad)


# ----------------------------------------------------------- connectivity helpers


def test_components_and_is_connected() -> None:
    assert components(complete(4)) == [[0, 1, 2, 3]]
    assert components(np.zeros((3, 3), dtype=bool)) == [[0], [1], [2]]
    A = np.zeros((6, 6), dtype=bool)
    for i, j in [(0, 4), (4, 2), (1, 5)]:
        A[i, j] = A[j, i] = True
    assert components(A) == [[0, 2, 4], [1, 5], [3]]
    assert not is_connected(A)
    assert is_connected(ring(100)) and is_connected(path(100)) and is_connected(star(100))


def test_components_agree_with_networkx() -> None:
    nx = pytest.importorskip("networkx")
    rng = np.random.default_rng(13)
    for _ in range(50):
        A = erdos_renyi(12, 0.12, rng, connected=False)
        ours = sorted(tuple(c) for c in components(A))
        theirs = sorted(tuple(sorted(c)) for c in nx.connected_components(nx.from_numpy_array(A)))
        assert ours == theirs
        assert is_connected(A) == nx.is_connected(nx.from_numpy_array(A))


# -------------------------------------------------------------------- topologies


def test_topology_names() -> None:
    assert TOPOLOGIES == ("complete", "ring", "path", "star", "random", "erdos-renyi", "custom")


@pytest.mark.parametrize(
    ("name", "build"),
    [("complete", complete), ("ring", ring), ("path", path), ("star", star)],
)
@pytest.mark.parametrize("n", [3, 4, 100])
def test_fixed_topologies(name: str, build, n: int) -> None:
    assert np.array_equal(make_topology(name, n), build(n))
    batch = sample_graphs(name, n, 5)
    assert batch.shape == (5, n, n) and batch.dtype == bool
    assert all(np.array_equal(g, build(n)) for g in batch)
    batch[0, 0, 1] = not batch[0, 0, 1]  # writable and not aliased across trials
    assert np.array_equal(batch[1], build(n))


def test_star_topology_centre() -> None:
    assert np.array_equal(make_topology("star", 4, centre=3), star(4, centre=3))
    with pytest.raises(CyberplayerError, match=r"star centre must be a node in 0\.\.3, got 4"):
        make_topology("star", 4, centre=4)
    with pytest.raises(CyberplayerError, match="star centre must be a node index >= 0"):
        Topology("star", centre=-1)


@pytest.mark.parametrize(("name", "p"), [("random", None), ("erdos-renyi", 0.4)])
@pytest.mark.parametrize("n", [2, 4, 100])
def test_random_topologies_draw_a_new_graph_per_trial(name: str, p: float | None, n: int) -> None:
    batch = sample_graphs(name, n, 30, np.random.default_rng(0), p=p)
    assert batch.shape == (30, n, n)
    for A in batch:
        assert_simple_graph(A)
        assert degrees(A).min() >= 1
        if name == "erdos-renyi":
            assert is_connected(A)
    if n > 2:
        assert len({np.packbits(A).tobytes() for A in batch}) > 1
    again = sample_graphs(name, n, 30, np.random.default_rng(0), p=p)
    assert np.array_equal(batch, again)


def test_random_topology_matches_original_random_stream() -> None:
    batch = sample_graphs("random", 5, 4, np.random.default_rng(3))
    rng = np.random.default_rng(3)
    assert all(np.array_equal(A, original_random(5, rng)) for A in batch)


@pytest.mark.parametrize("name", ["random", "erdos-renyi"])
def test_random_topologies_need_a_generator(name: str) -> None:
    p = 0.5 if name == "erdos-renyi" else None
    with pytest.raises(CyberplayerError, match=f"'{name}' topology draws random graphs"):
        sample_graphs(name, 4, 3, p=p)
    with pytest.raises(CyberplayerError, match=r"numpy\.random\.Generator"):
        make_topology(name, 4, p=p)


def test_custom_topology() -> None:
    matrix = [[0, 1, 0, 0], [1, 0, 1, 1], [0, 1, 0, 0], [0, 1, 0, 0]]
    batch = sample_graphs("custom", 4, 3, adjacency=matrix)
    assert batch.shape == (3, 4, 4)
    assert all(np.array_equal(A, np.array(matrix, dtype=bool)) for A in batch)
    assert np.array_equal(make_topology("custom", 4, adjacency=np.array(matrix)), star(4, 1))
    with pytest.raises(CyberplayerError, match="has 4 nodes but the group has 5"):
        make_topology("custom", 5, adjacency=matrix)
    with pytest.raises(CyberplayerError, match="needs an adjacency matrix"):
        make_topology("custom", 4)
    with pytest.raises(CyberplayerError, match="not symmetric"):
        make_topology("custom", 3, adjacency=[[0, 1, 1], [1, 0, 0], [0, 0, 0]])


def test_unknown_topology_lists_the_valid_names() -> None:
    with pytest.raises(CyberplayerError) as info:
        make_topology("hypercube", 4)
    message = str(info.value)
    assert "'hypercube'" in message
    assert all(name in message for name in TOPOLOGIES)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"name": "ring", "p": 0.5}, "p applies only to the 'erdos-renyi' topology"),
        ({"name": "random", "centre": 1}, "centre applies only to the 'star' topology"),
        ({"name": "path", "adjacency": [[0, 1], [1, 0]]}, "adjacency applies only"),
        ({"name": "erdos-renyi"}, "needs an edge probability p"),
        ({"name": "erdos-renyi", "p": 2.0}, "edge probability p must be in (0, 1]"),
    ],
)
def test_topology_rejects_options_that_do_not_apply(kwargs: dict, message: str) -> None:
    with pytest.raises(CyberplayerError) as info:
        Topology(**kwargs)
    assert message in str(info.value)


@pytest.mark.parametrize("name", ["complete", "path", "star", "random", "erdos-renyi"])
def test_topologies_need_two_players(name: str) -> None:
    p = 0.5 if name == "erdos-renyi" else None
    with pytest.raises(CyberplayerError, match="at least 2 players"):
        sample_graphs(name, 1, 2, np.random.default_rng(0), p=p)


def test_ring_topology_needs_three_players() -> None:
    with pytest.raises(CyberplayerError, match="a ring needs at least 3 players, got n=2"):
        make_topology("ring", 2)


@pytest.mark.parametrize("n_trials", [0, -1, 2.5])
def test_bad_trial_count(n_trials: object) -> None:
    with pytest.raises(CyberplayerError, match="number of trials"):
        sample_graphs("complete", 3, n_trials)  # type: ignore[arg-type]


def test_topology_is_frozen_hashable_and_comparable() -> None:
    a = Topology("custom", adjacency=np.array([[0, 1], [1, 0]]))
    b = Topology("custom", adjacency=[[0, 1], [1, 0]])
    assert a == b and hash(a) == hash(b)
    assert a.adjacency == ((0, 1), (1, 0))
    assert Topology() == Topology("random")
    assert Topology("random").is_random and not Topology("star").is_random
    with pytest.raises(AttributeError):
        a.name = "ring"  # type: ignore[misc]


def test_module_exports() -> None:
    for name in graphs.__all__:
        assert hasattr(graphs, name)
