"""The nodes of one layer, built chunk by chunk: merge keys, the merge table, growable arrays and row stores.

A layer of the sequence graph (:mod:`exact.engines.graph.compiled`) is the set of distinct (memory x, belief b) rows
among its parents' children. Two rows merge when their memories are equal, their supports are equal and every
belief entry rounds to the same multiple of the tolerance (:func:`merge_keys`): the key of row i is (x_i, grid_i)
with

    grid_ij = rint(b_ij / tolerance) + [b_ij > 0]

(whole numbers below 2^53, exact in float64). A float digest, sum_j grid_ij w_j + x_i w_x with fixed random weights
w, finds candidate merges fast; every candidate is verified against the grids themselves, so a digest collision
never merges two different rows.

A :class:`MergeTable` receives a layer's children in chunks, in the order of the whole layer's edges, and numbers
each distinct key by its first occurrence, exactly as :func:`merge_keys` numbers the rows of the whole layer at once:
node k is the k-th distinct key to arrive, its representative row the first row with that key. It holds, per node,
the digest (in a :class:`DigestIndex`, for the look-ups), the memory and either the representative rows (a
:class:`RowStore`) or, where the rows are not kept, each node's origin (the build recomputes a representative to
verify a candidate merge).

A :class:`GrowArray` grows at its end on an anonymous memory map (in memory: grown by ``mremap``, so capacity not
yet written is not resident) or on a memory-mapped file (spilled to disk), so a layer is never copied to grow.
"""

from __future__ import annotations

import mmap
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import DTypeLike, NDArray

from ..operators import Rows, take_rows

#: Beliefs merge when every entry agrees to within this (absolute; beliefs sum to 1) and the supports are equal.
MERGE_TOLERANCE = 1e-12
_HASH_WEIGHTS_SEED = 20261213


def hash_weights(n_states: int) -> np.ndarray:
    """The digest's weights: one per state and one for the memory, uniform in [0.5, 1.5), from a fixed seed."""
    return np.random.default_rng(_HASH_WEIGHTS_SEED).random(n_states + 1) + 0.5


def merge_grid(
    memory: np.ndarray, belief: Rows, tolerance: float = MERGE_TOLERANCE, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """``(grid, digest)`` of a batch of rows (module docstring): ``grid`` is ``(rows, N)`` for dense rows, one value
    per stored entry for canonical CSR rows (all positive); ``digest[i]`` depends on row i only (not on the batch),
    and rows with equal keys have equal digests in either representation of one batch."""
    if weights is None:
        weights = hash_weights(belief.shape[1])
    if sp.issparse(belief):
        n = belief.shape[0]
        grid = np.multiply(belief.data, 1.0 / tolerance)
        np.rint(grid, out=grid)
        grid += 1.0
        entry_row = np.repeat(np.arange(n), np.diff(belief.indptr))
        digest = np.bincount(entry_row, weights=grid * weights[belief.indices], minlength=n) + memory * weights[-1]
        return grid, digest
    grid = np.multiply(belief, 1.0 / tolerance)
    np.rint(grid, out=grid)
    grid += belief > 0  # the support is part of the key (integers below 2^53: exact in float64)
    return grid, _row_hash(grid, weights[:-1]) + memory * weights[-1]


def dense_grid(belief: Rows, tolerance: float = MERGE_TOLERANCE) -> np.ndarray:
    """The ``(rows, N)`` grid of dense or CSR rows (a CSR row's grid scattered: 0 off its support)."""
    rows = belief.toarray() if sp.issparse(belief) else belief
    grid = np.multiply(rows, 1.0 / tolerance)
    np.rint(grid, out=grid)
    grid += rows > 0
    return grid


def merge_keys(memory: np.ndarray, belief: Rows, tolerance: float = MERGE_TOLERANCE) -> tuple[np.ndarray, np.ndarray]:
    """Merge rows: ``(node, first)`` where ``node[i]`` is the merged node of row i (nodes numbered by first
    occurrence) and ``first[k]`` the row that represents node k. Rows merge when their memories are equal, their
    supports are equal and every belief entry rounds to the same multiple of ``tolerance``. ``belief`` is a dense
    ``(rows, N)`` array or a canonical CSR array (:mod:`exact.engines.operators`: sorted indices, no stored zeros); both
    give the same result for the same numbers."""
    grid, digest = merge_grid(memory, belief, tolerance)
    return group_rows(memory, belief, grid, digest)


def group_rows(memory: np.ndarray, belief: Rows, grid: np.ndarray, digest: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`merge_keys` from the rows' :func:`merge_grid`: the rows grouped by digest, every group verified on
    the grids, and grouped by the exact keys (slower) where a digest collides."""
    _, first, inverse = np.unique(digest, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    merged = np.flatnonzero(first[inverse] != np.arange(len(inverse)))  # rows represented by another row
    rep = first[inverse[merged]]
    if not sp.issparse(belief):
        if not (np.array_equal(grid[rep], grid[merged]) and np.array_equal(memory[rep], memory[merged])):
            _, first, inverse = np.unique(
                np.column_stack([memory, grid]), axis=0, return_index=True, return_inverse=True
            )
        return _by_first_occurrence(first, inverse.ravel())
    n = belief.shape[0]
    lengths = np.diff(belief.indptr)
    same = np.array_equal(lengths[rep], lengths[merged]) and np.array_equal(memory[rep], memory[merged])
    if same and len(merged):
        a, b = _entries(belief.indptr, rep), _entries(belief.indptr, merged)
        same = np.array_equal(belief.indices[a], belief.indices[b]) and np.array_equal(grid[a], grid[b])
    if not same:  # a digest collision: group the rows by their exact contents
        seen: dict[tuple[int, bytes, bytes], int] = {}
        inverse = np.empty(n, dtype=np.intp)
        for r in range(n):
            lo, hi = belief.indptr[r], belief.indptr[r + 1]
            key = (int(memory[r]), belief.indices[lo:hi].tobytes(), grid[lo:hi].tobytes())
            inverse[r] = seen.setdefault(key, len(seen))
        first = np.full(len(seen), n, dtype=np.intp)
        np.minimum.at(first, inverse, np.arange(n))
    return _by_first_occurrence(first, inverse)


def _entries(indptr: np.ndarray, rows: np.ndarray) -> np.ndarray:
    """Positions of the stored entries of these CSR rows, row after row."""
    starts, sizes = indptr[rows], indptr[rows + 1] - indptr[rows]
    return np.arange(sizes.sum()) + np.repeat(starts - np.cumsum(sizes) + sizes, sizes)


def _row_hash(grid: np.ndarray, weights: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """sum_j grid[i, j] weights[j] per row, by numpy's row reduction: equal rows get equal hashes wherever they
    are in the batch (BLAS's ``grid @ weights`` does not guarantee that: it missed merges); in chunks of rows, so
    the temporary stays small."""
    out = np.empty(len(grid))
    for lo in range(0, len(grid), chunk):  # C order: numpy then sums every row alike (F order: not a lone row)
        out[lo : lo + chunk] = (np.ascontiguousarray(grid[lo : lo + chunk]) * weights).sum(axis=1)
    return out


def _by_first_occurrence(first: np.ndarray, inverse: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(node of each row, representative row of each node), nodes renumbered by their first row."""
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return rank[inverse], first[order]


class GrowArray:
    """An array of rows of a fixed shape appended at its end (module docstring), without copies: on an anonymous
    memory map (in memory; grown by ``mremap``, so capacity not yet written is never resident), or on the raw file
    ``path`` (spilled to disk) when given. :attr:`view` is valid until the next :meth:`append`; :meth:`finish`
    returns the array at its length and ends the growth.

    Examples
    --------
    >>> grow = GrowArray(np.int64)
    >>> grow.append(np.arange(3))
    >>> grow.append(np.array([7]))
    >>> grow.finish().tolist()
    [0, 1, 2, 7]
    """

    def __init__(
        self, dtype: DTypeLike, width: int | None = None, *, capacity: int = 1024, path: str | Path | None = None
    ):
        self.dtype = np.dtype(dtype)
        self.tail = () if width is None else (int(width),)
        self.row_bytes = self.dtype.itemsize * int(np.prod(self.tail, dtype=np.int64))
        self.n = 0
        self.path = None if path is None else Path(path)
        self._anonymous: mmap.mmap | None = None  # in memory
        self._file: np.memmap[Any, np.dtype[np.uint8]] | None = None  # on the file ``path``
        self._array: NDArray[Any] = np.empty(0, dtype=self.dtype)
        self._array = self._resize(max(int(capacity), 1))

    def _resize(self, capacity: int) -> NDArray[Any]:
        size = max(capacity * self.row_bytes, 1)
        self._array = np.empty(0, dtype=self.dtype)  # no buffer may be exported while the map moves
        raw: NDArray[np.uint8]
        if self.path is not None:
            if self._file is not None:
                self._file.flush()
            with open(self.path, "r+b" if self.path.exists() else "w+b") as handle:
                handle.truncate(size)
            self._file = raw = np.memmap(self.path, dtype=np.uint8, mode="r+", shape=(size,))
        else:
            if self._anonymous is None:
                self._anonymous = mmap.mmap(-1, size, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
            else:
                self._anonymous.resize(size)
            raw = np.frombuffer(self._anonymous, dtype=np.uint8)
        return raw[: capacity * self.row_bytes].view(self.dtype).reshape((capacity,) + self.tail)

    def append(self, values: np.ndarray) -> None:
        k = len(values)
        need = self.n + k
        if need > len(self._array):
            self._array = self._resize(max(need, 2 * len(self._array)))
        self._array[self.n : need] = values
        self.n = need

    @property
    def view(self) -> np.ndarray:
        return self._array[: self.n]

    @property
    def nbytes(self) -> int:
        return self.n * self.row_bytes

    def finish(self) -> np.ndarray:
        """The rows appended, as one array (in memory: the map shrunk to them; on a file: its memory map)."""
        if self._file is None:
            self._array = self._resize(self.n)[: self.n]
        else:
            self._file.flush()
        return self._array[: self.n]


class RowStore:
    """A layer's belief rows, dense ``(rows, N)`` or canonical CSR, appended in blocks (:class:`GrowArray`s; on
    files in ``folder`` when given). :meth:`finish` ends the appends; :meth:`rows` and :meth:`take` read."""

    def __init__(self, n_states: int, sparse: bool, folder: str | Path | None = None):
        self.n_states, self.sparse = int(n_states), bool(sparse)
        self.spilled = folder is not None
        self.positive = 0  # stored (positive) entries, for the mean support
        self._finished: tuple[NDArray[Any], ...] | None = None

        def path(name: str) -> Path | None:
            return None if folder is None else Path(folder) / name

        if sparse:
            self.data = GrowArray(np.float64, path=path("data"))
            self.indices = GrowArray(np.int32, path=path("indices"))
            self.indptr = GrowArray(np.int64, path=path("indptr"))
            self.indptr.append(np.zeros(1, dtype=np.int64))
        else:
            self.dense = GrowArray(np.float64, n_states, path=path("rows"))

    @classmethod
    def of(cls, rows: Rows, folder: str | Path | None = None) -> RowStore:
        """A finished store holding ``rows`` (dense or canonical CSR)."""
        store = cls(rows.shape[1], sp.issparse(rows), folder)
        store.append(rows)
        store.finish()
        return store

    def __len__(self) -> int:
        return self.indptr.n - 1 if self.sparse else self.dense.n

    @property
    def nbytes(self) -> int:
        if self.sparse:
            return self.data.nbytes + self.indices.nbytes + self.indptr.nbytes
        return self.dense.nbytes

    def mean_support(self) -> float:
        return self.positive / max(len(self), 1)

    def append(self, rows: Rows) -> None:
        """Add rows at the end (CSR rows to a sparse store, dense rows to a dense one)."""
        if sp.issparse(rows):
            if not self.sparse:
                raise ValueError("CSR rows appended to a dense store")
            self.data.append(rows.data)
            self.indices.append(rows.indices.astype(np.int32, copy=False))
            self.indptr.append(rows.indptr[1:].astype(np.int64) + self.indptr.view[-1])
            self.positive += rows.nnz
        else:
            self.dense.append(rows)
            self.positive += int(np.count_nonzero(rows))

    def finish(self) -> RowStore:
        """End the appends (the arrays take their final length)."""
        if self.sparse:
            self._finished = (self.data.finish(), self.indices.finish(), self.indptr.finish())
        else:
            self._finished = (self.dense.finish(),)
        return self

    def _csr(self) -> sp.csr_array:
        data, indices, indptr = self._finished or (
            self.data.view,
            self.indices.view,
            self.indptr.view,
        )
        out = sp.csr_array((data, indices, indptr), shape=(len(indptr) - 1, self.n_states))
        out.has_sorted_indices = True
        return out

    def _dense(self) -> NDArray[np.float64]:
        return self._finished[0] if self._finished is not None else self.dense.view

    def rows(self, lo: int, hi: int) -> Rows:
        """Rows lo..hi - 1: a view for dense rows (valid until the next append), a CSR array for sparse ones."""
        if not self.sparse:
            return self._dense()[lo:hi]
        whole = self._csr()
        a, b = int(whole.indptr[lo]), int(whole.indptr[hi])
        out = sp.csr_array(
            (whole.data[a:b], whole.indices[a:b], whole.indptr[lo : hi + 1] - a), shape=(hi - lo, self.n_states)
        )
        out.has_sorted_indices = True
        return out

    def take(self, index: np.ndarray) -> Rows:
        """Rows ``index``, in that order (a copy)."""
        index = np.asarray(index, dtype=np.intp)
        return take_rows(self._csr(), index) if self.sparse else self._dense()[index]

    def all(self) -> Rows:
        """Every row: the dense array or the CSR array."""
        return self._csr() if self.sparse else self._dense()


class DigestIndex:
    """digest -> node for the nodes of a :class:`MergeTable`: sorted runs of (digest, node), each at least twice
    the size of the next (a log-structured merge). A look-up searches every run (at most log2 of the nodes); an
    insertion appends a run and merges the last two while the last is more than half the one before, so each
    digest is copied O(log n) times over a layer instead of once a chunk (a single sorted array, grown by insertion,
    costs a copy of the whole layer's digests a chunk: quadratic in the layer). A digest is in at most one run.

    Examples
    --------
    >>> index = DigestIndex()
    >>> index.insert(np.array([0.5, 2.0]), np.array([0, 1]))
    >>> index.insert(np.array([1.0]), np.array([2]))
    >>> index.find(np.array([2.0, 3.0, 1.0])).tolist(), len(index.runs)
    ([1, -1, 2], 2)
    """

    def __init__(self) -> None:
        self.runs: list[tuple[np.ndarray, np.ndarray]] = []

    def __len__(self) -> int:
        return sum(len(keys) for keys, _ in self.runs)

    @property
    def nbytes(self) -> int:
        return sum(keys.nbytes + values.nbytes for keys, values in self.runs)

    def find(self, digests: np.ndarray) -> np.ndarray:
        """The node of each digest, -1 where there is none."""
        node = np.full(len(digests), -1, dtype=np.int64)
        for keys, values in self.runs:
            pos = np.minimum(np.searchsorted(keys, digests), len(keys) - 1)
            hit = np.flatnonzero(keys[pos] == digests)
            node[hit] = values[pos[hit]]
        return node

    def insert(self, digests: np.ndarray, nodes: np.ndarray) -> None:
        """Add sorted, distinct digests none of which is present, with their nodes."""
        if not len(digests):
            return
        self.runs.append((np.asarray(digests, dtype=float), np.asarray(nodes, dtype=np.int64)))
        while len(self.runs) > 1 and 2 * len(self.runs[-1][0]) > len(self.runs[-2][0]):
            (keys, values), (more, more_values) = self.runs[-2], self.runs.pop()
            at = np.searchsorted(keys, more)
            self.runs[-1] = (np.insert(keys, at, more), np.insert(values, at, more_values))


class MergeTable:
    """The nodes of a layer under construction (module docstring): :meth:`add` merges a chunk of child rows into
    the nodes so far and numbers the new ones. ``store``: where the representative rows are kept (None: not kept;
    then ``recompute(nodes)`` must return the nodes' representative rows, dense or CSR, to verify a candidate
    merge)."""

    def __init__(
        self,
        n_states: int,
        store: RowStore | None,
        recompute: Callable[[np.ndarray], Rows] | None = None,
        tolerance: float = MERGE_TOLERANCE,
    ):
        self.weights = hash_weights(n_states)
        self.tolerance = tolerance
        self.store, self.recompute = store, recompute
        self.n = 0
        self.memory = GrowArray(np.int64)
        self._index = DigestIndex()  # the node of each digest
        self.collided: dict[float, list[int]] = {}  # digest -> every node with it, where several share one

    @property
    def nbytes(self) -> int:
        """Bytes of the look-up arrays and memories (not the rows)."""
        return self._index.nbytes + self.memory.nbytes

    def add(self, memory: np.ndarray, rows: Rows) -> tuple[np.ndarray, np.ndarray]:
        """Merge the chunk's rows (memory and belief, dense or canonical CSR): returns the node of each row and the
        rows that became new nodes (their positions in the chunk, in the order of their node numbers); their
        representatives are appended to the store, when there is one."""
        grid, digest = merge_grid(memory, rows, self.tolerance, self.weights)
        local, first = group_rows(memory, rows, grid, digest)
        d, m = digest[first], memory[first]
        node = np.full(len(first), -1, dtype=np.int64)
        slow = np.zeros(0, dtype=np.intp)
        if self._index.runs:
            found = self._index.find(d)
            hits = np.flatnonzero(found >= 0)
            if len(hits):
                candidate = found[hits]
                same = self._same(
                    candidate, m[hits], take_rows(rows, first[hits]) if sp.issparse(rows) else rows[first[hits]]
                )
                if self.collided:
                    same &= ~np.isin(d[hits], np.fromiter(self.collided, dtype=float))
                node[hits[same]] = candidate[same]
                slow = hits[~same]
        for j in slow.tolist():  # a digest shared by different keys: compare with every node that has it
            row = take_rows(rows, first[[j]]) if sp.issparse(rows) else rows[first[[j]]]
            for k in self.collided.get(float(d[j]), [int(self._index.find(d[[j]])[0])]):
                if self._same(np.array([k]), m[[j]], row)[0]:
                    node[j] = k
                    break
        new = np.flatnonzero(node < 0)
        node[new] = self.n + np.arange(len(new))
        self._enter(d[new], node[new])
        self.n += len(new)
        self.memory.append(m[new])
        if self.store is not None:
            self.store.append(take_rows(rows, first[new]) if sp.issparse(rows) else rows[first[new]])
        return node[local], first[new]

    def _same(self, nodes: np.ndarray, memory: np.ndarray, rows: Rows) -> np.ndarray:
        """Whether each row has the key of the node at its place (memory and grid)."""
        if self.store is not None:
            stored = self.store.take(nodes)
        elif self.recompute is not None:
            stored = self.recompute(nodes)
        else:
            raise ValueError("a merge table that keeps no rows needs recompute to verify a merge")
        same = self.memory.view[nodes] == memory
        same &= (dense_grid(stored, self.tolerance) == dense_grid(rows, self.tolerance)).all(axis=1)
        return same

    def _enter(self, digests: np.ndarray, nodes: np.ndarray) -> None:
        """Enter new nodes into the look-up: a digest already present, or repeated, goes to ``collided``."""
        if not len(digests):
            return
        unique, first, counts = np.unique(digests, return_index=True, return_counts=True)
        found = self._index.find(unique)
        present = found >= 0
        for j in np.flatnonzero(present | (counts > 1)).tolist():
            value = float(unique[j])
            listed = self.collided.get(value)
            if listed is None:
                listed = [int(found[j])] if present[j] else []
                self.collided[value] = listed
            listed.extend(int(k) for k in nodes[digests == value])
        fresh = ~present
        self._index.insert(unique[fresh], nodes[first[fresh]])


def spill_folder(directory: str | Path, name: str) -> Path:
    """``directory/name``, created (a layer's files when it is spilled to disk)."""
    folder = Path(directory) / name
    os.makedirs(folder, exist_ok=True)
    return folder


__all__ = [
    "MERGE_TOLERANCE",
    "DigestIndex",
    "GrowArray",
    "MergeTable",
    "RowStore",
    "Rows",
    "dense_grid",
    "group_rows",
    "hash_weights",
    "merge_grid",
    "merge_keys",
    "spill_folder",
]
