"""Interaction graphs of the group: who sees whom.

A graph of ``n`` players is a symmetric boolean adjacency matrix ``A`` of shape ``(n, n)``
with a false diagonal: ``A[i, j]`` true means that player ``i`` sees player ``j`` and
``j`` sees ``i`` (the visual coupling of the mirror game is mutual). A batch of graphs,
one per trial, has shape ``(n_trials, n, n)``.

Topologies (:data:`TOPOLOGIES`)
-------------------------------
``"complete"``, ``"ring"``, ``"path"``, ``"star"``
    The fixed topologies of the original configuration (docs/original.md, "Group and
    graphs"); the star's centre is the target or another node.
``"random"``
    The authors' random graph, :func:`original_random`: every pair an edge with
    probability 1/2, resampled until no node is isolated, a new graph every trial.
    It is *not* necessarily connected: a group of four may split into two pairs.
``"erdos-renyi"``
    :func:`erdos_renyi` with a chosen edge probability ``p``, resampled until connected,
    a new graph every trial.
``"custom"``
    A user-supplied adjacency matrix (:func:`from_adjacency`, :func:`load_adjacency`),
    the same graph every trial.

Neighbour means are unweighted over the graph neighbours (docs/original.md, "Virtual
trainer"), so they are a product with the row-normalised matrix of
:func:`neighbour_mean_matrix`.

Examples
--------
>>> A = ring(4)
>>> neighbour_lists(A)
[[1, 3], [0, 2], [1, 3], [0, 2]]
>>> neighbour_mean_matrix(A) @ np.array([0.0, 0.1, 0.2, 0.3])
array([0.2, 0.1, 0.2, 0.1])
"""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, cast

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cyberplayer.core.errors import CyberplayerError
from cyberplayer.core.limits import require_memory
from cyberplayer.game.names import TOPOLOGIES as TOPOLOGIES

__all__ = [
    "MAX_TRIES",
    "TOPOLOGIES",
    "Topology",
    "check_n",
    "check_p",
    "check_rng",
    "complete",
    "components",
    "degrees",
    "erdos_renyi",
    "from_adjacency",
    "is_connected",
    "load_adjacency",
    "make_topology",
    "neighbour_lists",
    "neighbour_mean_matrix",
    "original_random",
    "path",
    "ring",
    "sample_graphs",
    "star",
]

#: Topologies that draw a new graph every trial and so need a random generator.
RANDOM_TOPOLOGIES = frozenset({"random", "erdos-renyi"})

#: Default bound on the number of draws of the resampling constructors.
MAX_TRIES = 1000

BoolMatrix = NDArray[np.bool_]


# --------------------------------------------------------------------------- checks


def check_n(n: int, *, minimum: int = 2, what: str = "a group") -> int:
    """``n`` as a number of players (an integer of at least ``minimum``), or a one-line
    error."""
    if isinstance(n, bool) or not isinstance(n, int | np.integer):
        raise CyberplayerError(f"number of players must be an integer, got {n!r}")
    if n < minimum:
        raise CyberplayerError(f"{what} needs at least {minimum} players, got n={n}")
    return int(n)


def check_rng(rng: object, what: str) -> np.random.Generator:
    """``rng`` if it is an explicit ``numpy.random.Generator``, else a one-line error."""
    if not isinstance(rng, np.random.Generator):
        raise CyberplayerError(
            f"{what} draws random graphs and needs a numpy.random.Generator as rng, got {rng!r}"
        )
    return rng


def check_p(p: object) -> float:
    """``p`` as an edge probability in (0, 1], or a one-line error."""
    if isinstance(p, bool) or not isinstance(p, int | float | np.integer | np.floating):
        raise CyberplayerError(f"edge probability p must be a number, got {p!r}")
    if not (math.isfinite(p) and 0 < p <= 1):
        raise CyberplayerError(f"edge probability p must be in (0, 1], got p={p}")
    return float(p)


def _check_index(index: object, what: str) -> int:
    if isinstance(index, bool) or not isinstance(index, int | np.integer):
        raise CyberplayerError(f"{what} must be an integer node index, got {index!r}")
    if index < 0:
        raise CyberplayerError(f"{what} must be a node index >= 0, got {index}")
    return int(index)


def _as_adjacency(A: ArrayLike, *, batched: bool = False) -> BoolMatrix:
    """Shape-check ``A`` (``(n, n)``, or ``(..., n, n)`` if batched) and view it as bool."""
    arr = np.asarray(A)
    if (arr.ndim < 2) if batched else (arr.ndim != 2):
        want = "(..., n, n)" if batched else "(n, n)"
        raise ValueError(f"adjacency matrix must have shape {want}, got shape {arr.shape}")
    if arr.shape[-1] != arr.shape[-2]:
        raise ValueError(f"adjacency matrix must be square, got shape {arr.shape}")
    return arr != 0


def _fmt(value: Any) -> str:
    """Format one matrix entry for an error message (``1``, ``0.5``, ``nan``)."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return str(value)


# --------------------------------------------------------------------- constructors


def complete(n: int) -> BoolMatrix:
    """Complete graph: every player sees every other player.

    Parameters
    ----------
    n : int
        Number of players, at least 2.

    Returns
    -------
    numpy.ndarray of bool, shape (n, n)
        Adjacency matrix; every node has degree ``n - 1``.

    Examples
    --------
    >>> complete(3).astype(int)
    array([[0, 1, 1],
           [1, 0, 1],
           [1, 1, 0]])
    """
    n = check_n(n, what="a complete graph")
    return ~np.eye(n, dtype=bool)


def ring(n: int) -> BoolMatrix:
    """Ring (cycle): player ``i`` sees players ``i - 1`` and ``i + 1`` modulo ``n``.

    Parameters
    ----------
    n : int
        Number of players, at least 3 (two players cannot form a cycle).

    Returns
    -------
    numpy.ndarray of bool, shape (n, n)
        Adjacency matrix; every node has degree 2 and there are ``n`` edges.

    Examples
    --------
    >>> degrees(ring(5))
    array([2, 2, 2, 2, 2])
    """
    n = check_n(n, minimum=3, what="a ring")
    A = np.zeros((n, n), dtype=bool)
    i = np.arange(n)
    A[i, (i + 1) % n] = True
    A[(i + 1) % n, i] = True
    return A


def path(n: int) -> BoolMatrix:
    """Path (chain): player ``i`` sees players ``i - 1`` and ``i + 1`` where they exist.

    Parameters
    ----------
    n : int
        Number of players, at least 2.

    Returns
    -------
    numpy.ndarray of bool, shape (n, n)
        Adjacency matrix with ``n - 1`` edges; the two ends have degree 1.

    Examples
    --------
    >>> degrees(path(4))
    array([1, 2, 2, 1])
    """
    n = check_n(n, what="a path")
    i = np.arange(n - 1)
    A = np.zeros((n, n), dtype=bool)
    A[i, i + 1] = True
    A[i + 1, i] = True
    return A


def star(n: int, centre: int = 0) -> BoolMatrix:
    """Star: the centre sees everybody, every other player sees only the centre.

    Parameters
    ----------
    n : int
        Number of players, at least 2.
    centre : int, default 0
        Index of the hub, ``0 <= centre < n`` (the original used the target VT or
        another node).

    Returns
    -------
    numpy.ndarray of bool, shape (n, n)
        Adjacency matrix with ``n - 1`` edges.

    Examples
    --------
    >>> degrees(star(4, centre=2))
    array([1, 1, 3, 1])
    """
    n = check_n(n, what="a star")
    centre = _check_index(centre, "star centre")
    if centre >= n:
        raise CyberplayerError(f"star centre must be a node in 0..{n - 1}, got {centre}")
    A = np.zeros((n, n), dtype=bool)
    A[centre, :] = True
    A[:, centre] = True
    A[centre, centre] = False
    return A


def _bernoulli_graph(n: int, p: float, rng: np.random.Generator) -> BoolMatrix:
    """One symmetric draw: each of the ``n (n - 1) / 2`` pairs an edge with probability p."""
    upper = np.triu_indices(n, k=1)
    edges = rng.random(upper[0].size) < p
    A = np.zeros((n, n), dtype=bool)
    A[upper] = edges
    return A | A.T


def original_random(n: int, rng: np.random.Generator, *, max_tries: int = MAX_TRIES) -> BoolMatrix:
    """The authors' random graph: pairs are edges with probability 1/2, no isolated node.

    Every off-diagonal pair ``(i, j)``, ``i < j``, is an edge with probability 1/2,
    mirrored to ``(j, i)``; the draw is repeated until every node has at least one
    neighbour (docs/original.md, "Group and graphs").

    Parameters
    ----------
    n : int
        Number of players, at least 2.
    rng : numpy.random.Generator
        Source of randomness.
    max_tries : int, default 1000
        Bound on the number of draws. A draw is accepted with probability at least 1/2
        for every ``n >= 2``, so the bound is never reached in practice.

    Returns
    -------
    numpy.ndarray of bool, shape (n, n)
        Symmetric adjacency matrix without self loops or isolated nodes.

    Raises
    ------
    CyberplayerError
        If ``n < 2``, or no acceptable graph was drawn in ``max_tries`` draws.

    Notes
    -----
    Like the original, only isolated nodes are rejected, not disconnected graphs: for
    ``n = 4`` the 41 graphs without an isolated node are equally likely, and 3 of them
    (7.3%) are two separate pairs, in which each player only sees its partner. Use
    :func:`erdos_renyi` with ``p=0.5`` for the same edge probability conditioned on
    connectivity.

    The distribution, not the random stream, matches the original: a seeded run here
    does not reproduce the MATLAB graphs.

    Examples
    --------
    >>> A = original_random(4, np.random.default_rng(0))
    >>> bool((A == A.T).all()), bool(A.diagonal().any()), bool(degrees(A).min() >= 1)
    (True, False, True)
    """
    n = check_n(n, what="a random graph")
    rng = check_rng(rng, "the 'random' topology")
    for _ in range(max_tries):
        A = _bernoulli_graph(n, 0.5, rng)
        if A.any(axis=1).all():
            return A
    raise CyberplayerError(  # pragma: no cover - probability below 2**-max_tries
        f"no random graph of {n} players without an isolated node in {max_tries} draws"
    )


def erdos_renyi(
    n: int,
    p: float,
    rng: np.random.Generator,
    connected: bool = True,
    *,
    max_tries: int = MAX_TRIES,
) -> BoolMatrix:
    """Erdos-Renyi graph G(n, p), by default resampled until it is connected.

    Parameters
    ----------
    n : int
        Number of players, at least 2.
    p : float
        Probability that a pair is an edge, ``0 < p <= 1``.
    rng : numpy.random.Generator
        Source of randomness.
    connected : bool, default True
        Redraw until the graph is connected. With ``False`` the first draw is returned
        as it is and may have isolated nodes (which :func:`neighbour_mean_matrix`
        refuses).
    max_tries : int, default 1000
        Bound on the number of draws when ``connected`` is true.

    Returns
    -------
    numpy.ndarray of bool, shape (n, n)
        Symmetric adjacency matrix without self loops.

    Raises
    ------
    CyberplayerError
        If ``p`` is outside ``(0, 1]``, or no connected graph was drawn in
        ``max_tries`` draws (``p`` too small for ``n``: G(n, p) is connected with high
        probability only when ``p`` exceeds about ``ln(n) / n``).

    Examples
    --------
    >>> A = erdos_renyi(10, 0.3, np.random.default_rng(1))
    >>> is_connected(A)
    True
    """
    n = check_n(n, what="an Erdos-Renyi graph")
    p = check_p(p)
    rng = check_rng(rng, "the 'erdos-renyi' topology")
    if not connected:
        return _bernoulli_graph(n, p, rng)
    for _ in range(max_tries):
        A = _bernoulli_graph(n, p, rng)
        if is_connected(A):
            return A
    raise CyberplayerError(
        f"no connected Erdos-Renyi graph G(n={n}, p={p}) in {max_tries} draws: p is too "
        f"small for {n} players (connectivity needs p above about ln(n)/n = "
        f"{math.log(n) / n:.3g})"
    )


# ------------------------------------------------------------------ user matrices


def from_adjacency(matrix: ArrayLike) -> BoolMatrix:
    """Validate a user-supplied adjacency matrix and return it as a boolean array.

    Parameters
    ----------
    matrix : array_like, shape (n, n)
        Entries 0/1 (integers, floats equal to 0 or 1, or booleans).

    Returns
    -------
    numpy.ndarray of bool, shape (n, n)
        A new array.

    Raises
    ------
    CyberplayerError
        With a one-line message naming the first problem found: not 2-D, not square,
        fewer than 2 nodes, an entry other than 0/1, a self loop, an asymmetric pair, or
        an isolated node.

    Examples
    --------
    >>> from_adjacency([[0, 1], [1, 0]]).astype(int)
    array([[0, 1],
           [1, 0]])
    >>> from_adjacency([[0, 1, 1], [1, 0, 0], [0, 0, 0]])  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    cyberplayer.core.errors.CyberplayerError: adjacency matrix is not symmetric: A[0,2]=1 ...
    """
    try:
        arr = np.asarray(matrix)
    except (TypeError, ValueError) as exc:  # ragged nested lists
        raise CyberplayerError(f"adjacency matrix is not a rectangular array: {exc}") from None
    if arr.dtype.kind not in "biuf":
        raise CyberplayerError(
            f"adjacency matrix entries must be 0 or 1, got an array of dtype {arr.dtype}"
        )
    if arr.ndim != 2:
        raise CyberplayerError(f"adjacency matrix must be 2-D, got shape {arr.shape}")
    n, m = arr.shape
    if n != m:
        raise CyberplayerError(f"adjacency matrix must be square, got shape {arr.shape}")
    if n < 2:
        raise CyberplayerError(f"adjacency matrix needs at least 2 nodes, got {n}")
    bad = np.argwhere((arr != 0) & (arr != 1))
    if bad.size:
        i, j = bad[0]
        raise CyberplayerError(
            f"adjacency matrix entries must be 0 or 1: A[{i},{j}]={_fmt(arr[i, j])}"
        )
    A = arr == 1
    loops = np.flatnonzero(A.diagonal())
    if loops.size:
        i = loops[0]
        raise CyberplayerError(f"adjacency matrix has a self loop: A[{i},{i}]=1")
    asym = np.argwhere(A & ~A.T)
    if asym.size:
        i, j = asym[0]
        raise CyberplayerError(f"adjacency matrix is not symmetric: A[{i},{j}]=1 but A[{j},{i}]=0")
    isolated = np.flatnonzero(~A.any(axis=1))
    if isolated.size:
        raise CyberplayerError(
            f"adjacency matrix has an isolated node (no neighbours): node {isolated[0]}"
        )
    return A


_SEPARATORS = re.compile(r"[,;\s]+")


def load_adjacency(path: str | os.PathLike[str]) -> BoolMatrix:
    """Read and validate an adjacency matrix from a text file or a ``.npy`` file.

    Parameters
    ----------
    path : str or path-like
        A ``.npy`` array, or a text file with one matrix row per line and 0/1 entries
        separated by commas, semicolons or whitespace. Blank lines and text after ``#``
        are ignored.

    Returns
    -------
    numpy.ndarray of bool, shape (n, n)
        The validated matrix (see :func:`from_adjacency`).

    Raises
    ------
    CyberplayerError
        If the file cannot be read or parsed, or the matrix is invalid; the message
        starts with the file name.
    """
    from cyberplayer.io.files import check_input_file

    file = check_input_file(Path(path), "adjacency file")
    try:
        if file.suffix.lower() == ".npy":
            try:
                # Memory-mapped first: the header's shape is checked before anything is read.
                data: ArrayLike = np.load(file, allow_pickle=False, mmap_mode="r")
            except (ValueError, EOFError) as exc:
                raise CyberplayerError(
                    f"{file}: not a numeric .npy array ({exc or 'empty'})"
                ) from None
            shape = np.shape(data)
            if len(shape) != 2:
                raise CyberplayerError(
                    f"{file}: an adjacency matrix must be 2-D, got shape {shape}"
                )
            require_memory(2.0 * np.asarray(data).nbytes, f"{file}: a {shape} matrix")
            data = np.array(data)
        else:
            data = _parse_text_matrix(file, file.read_text(encoding="utf-8"))
    except OSError as exc:
        raise CyberplayerError(f"cannot read adjacency file {file}: {exc.strerror}") from None
    except UnicodeDecodeError:
        raise CyberplayerError(f"{file}: not a text file (use .npy for binary)") from None
    try:
        return from_adjacency(data)
    except CyberplayerError as exc:
        raise CyberplayerError(f"{file}: {exc}") from None


def _parse_text_matrix(file: Path, text: str) -> list[list[float]]:
    rows: list[list[float]] = []
    width = 0
    for lineno, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        tokens = [tok for tok in _SEPARATORS.split(line) if tok]
        try:
            row = [float(tok) for tok in tokens]
        except ValueError:
            bad = next(tok for tok in tokens if not _is_number(tok))
            raise CyberplayerError(f"{file}, line {lineno}: not a number: {bad!r}") from None
        if rows and len(row) != width:
            raise CyberplayerError(
                f"{file}, line {lineno}: {len(row)} entries, but earlier rows have {width}"
            )
        width = len(row)
        rows.append(row)
    if not rows:
        raise CyberplayerError(f"{file}: no matrix rows found")
    return rows


def _is_number(token: str) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


# ----------------------------------------------------------------------- queries


def degrees(A: ArrayLike) -> NDArray[np.int_]:
    """Number of neighbours of each node.

    Parameters
    ----------
    A : array_like, shape (..., n, n)
        Adjacency matrix or batch of them.

    Returns
    -------
    numpy.ndarray of int, shape (..., n)

    Examples
    --------
    >>> degrees(complete(4))
    array([3, 3, 3, 3])
    """
    return _as_adjacency(A, batched=True).sum(axis=-1)


def neighbour_lists(A: ArrayLike) -> list[list[int]]:
    """Neighbours of each node, in increasing index ("player order").

    Parameters
    ----------
    A : array_like, shape (n, n)

    Returns
    -------
    list of list of int
        ``result[i]`` lists the neighbours of node ``i``.

    Examples
    --------
    >>> neighbour_lists(star(3, centre=1))
    [[1], [0, 2], [1]]
    """
    adj = _as_adjacency(A)
    return [np.flatnonzero(row).tolist() for row in adj]


def neighbour_mean_matrix(A: ArrayLike) -> NDArray[np.float64]:
    """Row-normalised adjacency: ``W @ x`` is each node's unweighted neighbour mean.

    ``W[i, j] = 1 / deg(i)`` if ``j`` is a neighbour of ``i``, else 0.

    Parameters
    ----------
    A : array_like, shape (n, n) or (n_trials, n, n)
        Adjacency matrix, or one per trial.

    Returns
    -------
    numpy.ndarray of float64, same shape as ``A``
        Every row sums to 1. For a batch, ``W @ x[..., None]`` with ``x`` of shape
        ``(n_trials, n)`` gives the means of every trial at once.

    Raises
    ------
    ValueError
        If a node has no neighbour: its neighbour mean is undefined.

    Examples
    --------
    >>> neighbour_mean_matrix(path(3))
    array([[0. , 1. , 0. ],
           [0.5, 0. , 0.5],
           [0. , 1. , 0. ]])
    """
    adj = _as_adjacency(A, batched=True)
    deg = adj.sum(axis=-1)
    if (deg == 0).any():
        where = np.argwhere(deg == 0)[0]
        node = int(where[-1])
        trial = f" of graph {tuple(int(k) for k in where[:-1])}" if where.size > 1 else ""
        raise ValueError(f"node {node}{trial} has no neighbours: its neighbour mean is undefined")
    return adj / deg[..., None].astype(np.float64)


def components(A: ArrayLike) -> list[list[int]]:
    """Connected components, each sorted, ordered by their smallest node.

    Parameters
    ----------
    A : array_like, shape (n, n)

    Returns
    -------
    list of list of int

    Examples
    --------
    >>> components(from_adjacency([[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 1], [0, 0, 1, 0]]))
    [[0, 1], [2, 3]]
    """
    adj = _as_adjacency(A)
    adj = adj | adj.T  # reachability of the undirected graph, whatever the input
    n = adj.shape[0]
    unseen = np.ones(n, dtype=bool)
    result: list[list[int]] = []
    for start in range(n):
        if not unseen[start]:
            continue
        reached = np.zeros(n, dtype=bool)
        reached[start] = True
        frontier = reached.copy()
        while frontier.any():
            frontier = adj[frontier].any(axis=0) & ~reached
            reached |= frontier
        unseen &= ~reached
        result.append(np.flatnonzero(reached).tolist())
    return result


def is_connected(A: ArrayLike) -> bool:
    """Whether every node can be reached from every other along edges.

    Parameters
    ----------
    A : array_like, shape (n, n)

    Returns
    -------
    bool

    Examples
    --------
    >>> is_connected(path(5)), is_connected(np.zeros((3, 3), dtype=bool))
    (True, False)
    """
    return len(components(A)) == 1


# ---------------------------------------------------------------------- topologies


@dataclass(frozen=True)
class Topology:
    """How the players of a group are connected, trial after trial.

    Validated on construction; :meth:`graph` and :meth:`sample` draw the matrices.

    Parameters
    ----------
    name : str, default "random"
        One of :data:`TOPOLOGIES`.
    centre : int or None
        Hub of a ``"star"`` (default node 0); only for ``"star"``.
    p : float or None
        Edge probability of ``"erdos-renyi"``, required there and only there.
    adjacency : array_like or None
        The matrix of ``"custom"``, required there and only there. Stored as a tuple of
        tuples of 0/1 ints so that the topology stays hashable and JSON-friendly.

    Examples
    --------
    >>> Topology("star", centre=3).graph(4).astype(int)
    array([[0, 0, 0, 1],
           [0, 0, 0, 1],
           [0, 0, 0, 1],
           [1, 1, 1, 0]])
    >>> Topology("random").sample(4, 60, np.random.default_rng(0)).shape
    (60, 4, 4)
    >>> Topology("cube")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    cyberplayer.core.errors.CyberplayerError: unknown topology 'cube'; valid names: complete, ...
    """

    name: str = "random"
    centre: int | None = None
    p: float | None = None
    adjacency: tuple[tuple[int, ...], ...] | None = None

    def __post_init__(self) -> None:
        if self.name not in TOPOLOGIES:
            raise CyberplayerError(
                f"unknown topology {self.name!r}; valid names: {', '.join(TOPOLOGIES)}"
            )
        if self.centre is not None and self.name != "star":
            raise CyberplayerError(f"centre applies only to the 'star' topology, not {self.name!r}")
        if self.p is not None and self.name != "erdos-renyi":
            raise CyberplayerError(
                f"p applies only to the 'erdos-renyi' topology, not {self.name!r}"
            )
        if self.name == "erdos-renyi" and self.p is None:
            raise CyberplayerError("the 'erdos-renyi' topology needs an edge probability p")
        if self.name == "erdos-renyi":
            object.__setattr__(self, "p", check_p(self.p))
        if self.centre is not None:
            _check_index(self.centre, "star centre")
        if self.adjacency is not None and self.name != "custom":
            raise CyberplayerError(
                f"adjacency applies only to the 'custom' topology, not {self.name!r}"
            )
        if self.name == "custom":
            if self.adjacency is None:
                raise CyberplayerError("the 'custom' topology needs an adjacency matrix")
            matrix = from_adjacency(self.adjacency)
            frozen = tuple(tuple(int(v) for v in row) for row in matrix)
            object.__setattr__(self, "adjacency", frozen)

    @property
    def is_random(self) -> bool:
        """Whether every trial draws a new graph (and a generator is needed)."""
        return self.name in RANDOM_TOPOLOGIES

    def graph(self, n: int, rng: np.random.Generator | None = None) -> BoolMatrix:
        """One graph of ``n`` players.

        Parameters
        ----------
        n : int
            Number of players, at least 2 (3 for ``"ring"``).
        rng : numpy.random.Generator, optional
            Required by the random topologies, ignored by the others.

        Returns
        -------
        numpy.ndarray of bool, shape (n, n)
        """
        if self.name == "complete":
            return complete(n)
        if self.name == "ring":
            return ring(n)
        if self.name == "path":
            return path(n)
        if self.name == "star":
            return star(n, 0 if self.centre is None else self.centre)
        if self.name == "random":
            return original_random(n, check_rng(rng, "the 'random' topology"))
        if self.name == "erdos-renyi":
            p = cast(float, self.p)  # required by __post_init__
            return erdos_renyi(n, p, check_rng(rng, "the 'erdos-renyi' topology"))
        n = check_n(n)
        matrix = np.array(self.adjacency, dtype=bool)
        if matrix.shape[0] != n:
            raise CyberplayerError(
                f"custom adjacency matrix has {matrix.shape[0]} nodes but the group has {n}"
            )
        return matrix

    def sample(self, n: int, n_trials: int, rng: np.random.Generator | None = None) -> BoolMatrix:
        """One graph per trial.

        Parameters
        ----------
        n : int
            Number of players.
        n_trials : int
            Number of trials, at least 1.
        rng : numpy.random.Generator, optional
            Required by the random topologies (a new graph per trial), ignored by the
            fixed ones (the same graph repeated).

        Returns
        -------
        numpy.ndarray of bool, shape (n_trials, n, n)
            A writable array.
        """
        if isinstance(n_trials, bool) or not isinstance(n_trials, int | np.integer):
            raise CyberplayerError(f"number of trials must be an integer, got {n_trials!r}")
        if n_trials < 1:
            raise CyberplayerError(f"number of trials must be at least 1, got {n_trials}")
        if self.is_random:
            rng = check_rng(rng, f"the {self.name!r} topology")
            return np.stack([self.graph(n, rng) for _ in range(n_trials)])
        one = self.graph(n)
        return np.repeat(one[None], n_trials, axis=0)


def make_topology(
    name: str,
    n: int,
    *,
    rng: np.random.Generator | None = None,
    centre: int | None = None,
    p: float | None = None,
    adjacency: ArrayLike | None = None,
) -> BoolMatrix:
    """One graph of ``n`` players of the named topology.

    Shorthand for ``Topology(name, centre, p, adjacency).graph(n, rng)``.

    Parameters
    ----------
    name : str
        One of :data:`TOPOLOGIES`.
    n : int
        Number of players.
    rng, centre, p, adjacency
        See :class:`Topology` and :meth:`Topology.graph`.

    Returns
    -------
    numpy.ndarray of bool, shape (n, n)

    Examples
    --------
    >>> make_topology("path", 3).astype(int)
    array([[0, 1, 0],
           [1, 0, 1],
           [0, 1, 0]])
    """
    return _topology(name, centre, p, adjacency).graph(n, rng)


def sample_graphs(
    name: str,
    n: int,
    n_trials: int,
    rng: np.random.Generator | None = None,
    *,
    centre: int | None = None,
    p: float | None = None,
    adjacency: ArrayLike | None = None,
) -> BoolMatrix:
    """One graph per trial of the named topology.

    Shorthand for ``Topology(name, centre, p, adjacency).sample(n, n_trials, rng)``.

    Parameters
    ----------
    name : str
        One of :data:`TOPOLOGIES`.
    n : int
        Number of players.
    n_trials : int
        Number of trials.
    rng : numpy.random.Generator, optional
        Required by ``"random"`` and ``"erdos-renyi"``.
    centre, p, adjacency
        See :class:`Topology`.

    Returns
    -------
    numpy.ndarray of bool, shape (n_trials, n, n)

    Examples
    --------
    >>> graphs = sample_graphs("random", 4, 3, np.random.default_rng(7))
    >>> graphs.shape, bool((degrees(graphs) >= 1).all())
    ((3, 4, 4), True)
    """
    return _topology(name, centre, p, adjacency).sample(n, n_trials, rng)


def _topology(
    name: str, centre: int | None, p: float | None, adjacency: ArrayLike | None
) -> Topology:
    # Topology.__post_init__ validates any array-like and freezes it into tuples.
    return Topology(name, centre=centre, p=p, adjacency=cast(Any, adjacency))
