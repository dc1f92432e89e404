"""One worker's part of a distributed sequence graph: its nodes, its edges and its share of every pass.

Layer t's nodes are partitioned over W workers by a hash of their merge key (:func:`owners`: memory x and the belief
rounded as :func:`~exact.engines.graph.merge.merge_keys` rounds it): rows that merge have equal keys, so they
always meet on one worker, and merging never depends on how the graph was split. Belief rows travel dense or CSR, as
:meth:`~exact.engines.operators.StepOperators.children` made them.

Construction, layer by layer (one exchange a layer), by the single-process build's pieces: each worker expands the
nodes it owns in chunks (:func:`~exact.engines.graph.expand.expand_layer`), merges its own children as they arrive
(a :class:`~exact.engines.graph.merge.MergeTable`, which only reduces what is sent), and sends each distinct child row
(belief, memory) to the owner of its key (:meth:`GraphShard.expand`); each owner merges what it received, sender after
sender (a :class:`~exact.engines.graph.merge.MergeTable` again), into its part of layer t + 1
(:meth:`GraphShard.merge`). The sender keeps the layer's edges: a CSR matrix Q_w (its groups x the distinct rows it
sent, ordered by destination); the owner keeps, per sender s, the node each of s's rows became (``incoming``). The
last layer's leaf sums are each worker's own.

Floating point: the representative belief of a merged node is the first row in the order the owner received them
(by sender, then the sender's order), not the single-process engine's first occurrence; merged rows agree to
:data:`~exact.engines.graph.merge.MERGE_TOLERANCE` and in practice to a few ulps, and the sums are added in
another order, so values and gradients agree with the single-process engine to about 1e-15 (tests: 1e-12).
"""

from __future__ import annotations

import os
import resource
import shutil
import socket
import tempfile
import time
from pathlib import Path
from typing import Any, TypeAlias

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from ...errors import InvalidArgument
from ...model.controllers import FiniteStateController
from ...model.product import ProductPOMDP
from ..graph.budgets import available_memory
from ..graph.expand import CHUNK_BYTES, expand_layer
from ..graph.layers import (
    EXACT_FLOAT_COUNT,
    GraphLayer,
    count_children,
    exact_sum,
    group_edges,
    index_dtype,
    leaf_layer,
    node_sums,
    structure_weights,
    times_into,
    transpose_times,
)
from ..graph.merge import MERGE_TOLERANCE, GrowArray, MergeTable, RowStore
from ..operators import BeliefRows, FloatArray, IndexArray, StepOperators, as_rows, take_rows

#: What a shard sends a worker of the next layer: its rows ``{"belief": BeliefRows, "memory": IndexArray}``.
Package: TypeAlias = dict[str, Any]

#: Seed of the routing hash's multipliers (fixed: a key's owner never changes).
_ROUTING_SEED = 20261215


def owners(memory: IndexArray, belief: BeliefRows, workers: int) -> IndexArray:
    """The worker owning each row (dense or canonical CSR): a hash of its merge key, the key of
    :func:`~exact.engines.graph.merge.merge_keys` (memory x and grid_j = rint(b_j / MERGE_TOLERANCE) + [b_j > 0]),
    as sum_j bits(grid_j) c_j + x c modulo 2^64, reduced modulo ``workers``. Integer arithmetic is exact in any order
    and zero entries add nothing, so rows that merge hash alike in either representation, on any machine."""
    n = belief.shape[0]
    if workers == 1 or n == 0:
        return np.zeros(n, dtype=np.intp)
    multipliers = np.random.default_rng(_ROUTING_SEED).integers(
        1, 2**63, size=belief.shape[1] + 1, dtype=np.uint64
    ) | np.uint64(1)
    values = belief if isinstance(belief, np.ndarray) else belief.data
    grid = np.multiply(values, 1.0 / MERGE_TOLERANCE)
    np.rint(grid, out=grid)
    grid += values > 0
    bits = np.ascontiguousarray(grid).view(np.uint64)  # whole numbers: equal grids, equal bits
    with np.errstate(over="ignore"):
        if isinstance(belief, np.ndarray):
            digest = bits @ multipliers[:-1]
        else:
            digest = np.add.reduceat(bits * multipliers[belief.indices], belief.indptr[:-1].astype(np.intp))
        digest += memory.astype(np.uint64) * multipliers[-1]
    return ((digest >> np.uint64(32)) % np.uint64(workers)).astype(np.intp)


def _nbytes(rows: BeliefRows) -> int:
    if isinstance(rows, np.ndarray):
        return rows.nbytes
    return int(rows.data.nbytes + rows.indices.nbytes + rows.indptr.nbytes)


def _per_node(layer: GraphLayer, group_psi: FloatArray, values: FloatArray) -> FloatArray:
    """sum over each node's groups g of ``group_psi[g] * values[g]`` (values: (groups, 2)), the graph's kernel."""
    indptr = np.append(layer.group_start, layer.n_groups).astype(layer.group_start.dtype)
    aranges = {indptr.dtype: np.arange(layer.n_groups + 1, dtype=indptr.dtype)}
    return node_sums(indptr, group_psi, np.ascontiguousarray(values), aranges)


def _peak_rss() -> int:
    """The peak resident memory of this process, in bytes (Linux reports KB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _current_rss() -> int:
    try:
        with open("/proc/self/statm") as handle:
            return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


class GraphShard:
    """Worker ``index`` of ``workers``' part of a distributed sequence graph (module docstring). Plain Python:
    the cluster runs one in each worker process (a Ray actor); every method takes and returns numpy arrays.

    Per non-last layer t: ``layers[t]`` (a :class:`~exact.engines.graph.compiled.GraphLayer` whose ``transition``
    columns are the distinct child rows this worker sent, ordered by destination: destination d's are
    ``bounds[t][d]`` to ``bounds[t][d + 1]``), ``incoming[t + 1][s]`` (the node of layer t + 1 each row from worker s
    became). ``beliefs`` and ``memory``: the nodes of the layer under construction (None once it is expanded)."""

    def __init__(
        self,
        index: int,
        workers: int,
        product: ProductPOMDP,
        controller: FiniteStateController,
        horizon: int,
        spill_directory: str | None = None,
    ) -> None:
        self.index, self.workers = index, workers
        self.controller = controller
        self.ops = StepOperators(product, controller, structure_weights(controller), horizon)
        self.n_actions = len(controller.actions)
        self.n_keys = controller.n_memory * self.n_actions
        root = index == 0  # layer 0 (the root) lives on worker 0
        self.beliefs: BeliefRows | None = product.initial[None, :].copy() if root else np.zeros((0, product.n_states))
        self.memory: IndexArray | None = np.array([controller.initial_memory] if root else [], dtype=np.intp)
        self.layers: list[GraphLayer] = []
        self.bounds: list[IndexArray] = []
        self.incoming: list[list[IndexArray]] = [[]]  # layer 0 has no senders
        self.spill_directory = spill_directory
        self.spill_threshold: int | None = None
        self.chunk_bytes = CHUNK_BYTES
        self.resident_bytes = 0
        self.spilled_bytes = 0
        self._masses: dict[int, tuple[FloatArray, FloatArray]] = {}  # per layer: (p_g, M_g) of the forward pass
        self._sums: dict[str, FloatArray] = {}  # the sums of the pass under way
        self._cpu_start = time.process_time()

    # ------------------------------------------------------------------------------------------------ set-up

    def host(self) -> dict[str, Any]:
        """This worker's host name, pid and available memory (for the per-worker budgets)."""
        return {"host": socket.gethostname(), "pid": os.getpid(), "available": available_memory()}

    def set_spill_threshold(self, threshold: int | None) -> None:
        self.spill_threshold = threshold

    def stats(self) -> dict[str, Any]:
        """Peak and current resident memory, CPU seconds since the shard started, bytes stored and spilled."""
        return {
            "peak_rss": _peak_rss(),
            "rss": _current_rss(),
            "cpu": time.process_time() - self._cpu_start,
            "resident_bytes": self.resident_bytes,
            "spilled_bytes": self.spilled_bytes,
            "nodes": [layer.n_nodes for layer in self.layers] + ([len(self.memory)] if self.memory is not None else []),
        }

    # ------------------------------------------------------------------------------------------------ construction

    def _frontier(self) -> tuple[BeliefRows, IndexArray]:
        """The nodes of the layer under construction."""
        if self.beliefs is None or self.memory is None:
            raise InvalidArgument(f"worker {self.index}: its layer {len(self.layers)} was already expanded")
        return self.beliefs, self.memory

    def expand(self, t: int) -> list[Package | dict[str, int]]:
        """Build this worker's layer t (its edges) and return, per destination d, the distinct child rows owned by d
        (``{"belief", "memory"}``), then a stats dict (rows, bytes sent to others, edges)."""
        beliefs, memory = self._frontier()
        parent, action, q, key, rows, rows_memory = self._children(t, beliefs, memory)
        distinct = len(rows_memory)
        owner = owners(rows_memory, rows, self.workers)
        by_owner = np.argsort(owner, kind="stable")
        column = np.empty(distinct, dtype=np.intp)
        column[by_owner] = np.arange(distinct)
        bounds = np.searchsorted(owner[by_owner], np.arange(self.workers + 1))
        order, _, starts, group_node, group_key, group_start = group_edges(
            parent, action, memory, len(memory), self.n_actions
        )
        itype = index_dtype(max(distinct, len(order)))
        transition = sp.csr_array(
            (q[order], column[key[order]].astype(itype), np.append(starts, len(order)).astype(itype)),
            shape=(len(starts), distinct),
        )
        layer = GraphLayer(
            memory=memory.astype(index_dtype(self.controller.n_memory)),
            group_node=group_node,
            group_key=group_key,
            group_start=group_start,
            transition=transition,
        )
        self.layers.append(self._keep(layer, t))
        self.bounds.append(bounds)
        self.beliefs = self.memory = None
        packages = [self._package(rows, rows_memory, by_owner[bounds[d] : bounds[d + 1]]) for d in range(self.workers)]
        others = [package for d, package in enumerate(packages) if d != self.index]
        stats = {
            "rows": distinct,
            "edges": len(order),
            "groups": layer.n_groups,
            "bytes_sent": sum(_nbytes(p["belief"]) + p["memory"].nbytes for p in others),
            "rows_sent": sum(len(p["memory"]) for p in others),
            "peak_rss": _peak_rss(),
            "pid": os.getpid(),
        }
        return [*packages, stats]

    def _children(
        self, t: int, beliefs: BeliefRows, memory: IndexArray
    ) -> tuple[IndexArray, IndexArray, FloatArray, IndexArray, BeliefRows, IndexArray]:
        """The edges of layer t (parent, action, q and the distinct child row of each) and the distinct child rows
        (beliefs, memories), merged locally chunk by chunk (fewer rows to send)."""
        ops = self.ops
        store = RowStore.of(beliefs)
        sparse = ops.sparse_batch(len(store), store.mean_support())
        kept = RowStore(ops.N, sparse)
        table = MergeTable(ops.N, kept)
        parts = {
            name: GrowArray(dtype)
            for name, dtype in (("parent", np.int64), ("action", np.int16), ("q", np.float64), ("key", np.int64))
        }
        for i, parent, _, child, child_memory, q in expand_layer(ops, store, memory, t, sparse, self.chunk_bytes):
            key, _ = table.add(child_memory, child)
            for name, values in (
                ("parent", parent),
                ("action", np.full(len(parent), i, dtype=np.int16)),
                ("q", q),
                ("key", key),
            ):
                parts[name].append(values)
        parent, action, q, key = (parts[name].finish() for name in ("parent", "action", "q", "key"))
        return parent, action, q, key, kept.finish().all(), table.memory.finish()

    @staticmethod
    def _package(rows: BeliefRows, memory: IndexArray, chosen: IndexArray) -> Package:
        """The rows ``chosen`` as sent to their owner."""
        belief = rows[chosen] if isinstance(rows, np.ndarray) else take_rows(rows, chosen)
        return {"belief": belief, "memory": memory[chosen]}

    def merge(self, t: int, *packages: Package) -> dict[str, int]:
        """Merge the rows every worker sent (in worker order) into this worker's part of layer t + 1."""
        sparse = any(sp.issparse(p["belief"]) for p in packages)  # senders may choose differently: one for all
        store = RowStore(self.ops.N, sparse)
        table = MergeTable(self.ops.N, store)  # the single-process engine's merge rule
        self.incoming.append([table.add(p["memory"], as_rows(p["belief"], sparse))[0] for p in packages])
        self.beliefs = store.finish().all()
        self.memory = table.memory.finish()
        return {"nodes": table.n, "received": sum(len(p["memory"]) for p in packages), "peak_rss": _peak_rss()}

    def finish(self) -> dict[str, int]:
        """The last layer's leaf sums (Prop. 4) from this worker's nodes."""
        beliefs, memory = self._frontier()
        layer = leaf_layer(self.ops, beliefs, memory, self.controller, self.n_actions)
        self.layers.append(layer)
        self.beliefs = self.memory = None
        return {"nodes": layer.n_nodes, "groups": layer.n_groups, "peak_rss": _peak_rss()}

    def _keep(self, layer: GraphLayer, t: int) -> GraphLayer:
        """``layer`` as is, or, once the resident layers exceed the spill threshold, its arrays written to
        memory-mapped ``.npy`` files and read back from them."""
        size = sum(a.nbytes for a in layer.arrays().values())
        if self.spill_threshold is None or self.resident_bytes + size <= self.spill_threshold:
            self.resident_bytes += size
            return layer
        if self.spill_directory is None:
            self.spill_directory = tempfile.mkdtemp(prefix="exact-graph-")
        folder = Path(self.spill_directory) / f"worker{self.index}" / f"layer{t}"
        folder.mkdir(parents=True, exist_ok=True)
        mapped = {}
        for name, array in layer.arrays().items():
            path = folder / f"{name}.npy"
            np.save(path, array)
            mapped[name] = np.load(path, mmap_mode="r")
        self.spilled_bytes += size
        return GraphLayer.from_arrays(mapped)

    def remove_spill(self) -> None:
        """Delete this worker's spilled files (the graph can no longer be evaluated)."""
        if self.spill_directory is not None:
            shutil.rmtree(Path(self.spill_directory) / f"worker{self.index}", ignore_errors=True)

    # ------------------------------------------------------------------------------------------------ passes

    def _gather(self, t: int, pieces: tuple[NDArray[Any], ...], counts: bool = False) -> NDArray[Any]:
        """Layer t's per-node sums of the pieces the workers sent (piece s: one value per row s sent here); for
        ``counts``, exact: Python ints once float64 could round (as
        :func:`exact.engines.graph.compiled.count_children`)."""
        if t < len(self.layers):
            n = self.layers[t].n_nodes
        else:
            n = len(self._frontier()[1])
        if t == 0:
            return np.ones(n)
        index = self.incoming[t]
        if not counts or all(p.dtype != object for p in pieces):
            out = np.zeros(n)
            for rows, piece in zip(index, pieces, strict=True):
                out += np.bincount(rows, weights=piece, minlength=n)
            if not counts or float(out.max(initial=0)) < EXACT_FLOAT_COUNT:
                return out
        exact = np.zeros(n, dtype=object)
        for rows, piece in zip(index, pieces, strict=True):
            np.add.at(exact, rows, np.array([int(v) for v in piece.tolist()], dtype=object))
        return exact

    def _scatter(self, t: int, columns: NDArray[Any]) -> list[NDArray[Any] | None]:
        """Per destination d, the slice of a per-column array of layer t for d's rows."""
        bounds = self.bounds[t]
        return [columns[bounds[d] : bounds[d + 1]] for d in range(self.workers)]

    def count(self, t: int, flat_psi: FloatArray | None, *pieces: NDArray[Any]) -> list[Any]:
        """Sequence counts, forward: the counts of layer t's nodes (from the pieces) pushed along the edges of the
        groups whose action probability is positive (all, when ``flat_psi`` is None): per destination its piece,
        then None; at the last layer, W Nones and this worker's number of sequences (an exact int)."""
        layer = self.layers[t]
        counts = self._gather(t, pieces, counts=True)
        active = np.ones(layer.n_groups) if flat_psi is None else (flat_psi[layer.group_key] > 0).astype(float)
        if layer.transition is None:
            assert layer.leaf_sequences is not None  # a last layer has its leaf sums
            return [None] * self.workers + [
                exact_sum(counts[layer.group_node], layer.leaf_sequences * active.astype(np.int64))
            ]
        return [*self._scatter(t, count_children(layer, counts, active)), None]

    def forward(self, t: int, flat_psi: FloatArray, *pieces: FloatArray) -> list[FloatArray | None]:
        """The forward pass at non-last layer t: group masses M_g, kept for the backward pass; returns per
        destination the masses M Q it sends (module docstring), then None."""
        layer = self.layers[t]
        p = flat_psi[layer.group_key]
        m = layer.node_values(self._gather(t, pieces)) * p
        self._masses[t] = (p, m)
        return [*self._scatter(t, transpose_times(layer.transition, m)), None]

    def leaf(self, flat_psi: FloatArray, gradient: str, *pieces: FloatArray) -> list[Any]:
        """The last layer: per sender s, the values-to-go V of the rows s sent here (``(rows, 2)``: H and W), then
        None; when the last layer is the first, W Nones and this worker's sums: ``{"totals": (H nats, P(W), P(Z),
        sum P(y)), "classes" (P(C = c) per class), "entropy", "success" (gradient tables
        by group key), "biased_entropy", "biased_success" (with ``gradient="biased"``)}`` (otherwise
        :meth:`backward` at layer 0 returns them)."""
        t = len(self.layers) - 1
        layer = self.layers[t]
        values = layer.leaf
        assert values is not None  # the last layer holds its leaf sums
        p = flat_psi[layer.group_key]
        m = layer.node_values(self._gather(t, pieces)) * p
        totals, classes = layer.leaf_totals(m)
        entropy, success = (
            np.bincount(layer.group_key, weights=m * values[:, j], minlength=self.n_keys).astype(np.float64, copy=False)
            for j in (0, 1)
        )
        self._sums = {"totals": totals, "classes": classes, "entropy": entropy, "success": success}
        if gradient == "biased":
            self._sums["biased_entropy"] = transpose_times(layer.leaf_memory_entropy, m)
            self._sums["biased_success"] = transpose_times(layer.leaf_memory_success, m)
        if t == 0:
            return [None] * self.workers + [self._take_sums()]
        to_go = _per_node(layer, p, values)
        return [*(to_go[rows] for rows in self.incoming[t]), None]

    def backward(self, t: int, *pieces: FloatArray) -> list[Any]:
        """The backward pass at non-last layer t, from the values-to-go of the rows this worker sent (one piece
        per destination, in worker order); returns per sender of layer t the values-to-go of its rows (at t = 0:
        this worker's sums, :meth:`leaf`)."""
        layer = self.layers[t]
        p, m = self._masses.pop(t)
        down = np.zeros((layer.n_groups, 2))
        times_into(layer.transition, np.ascontiguousarray(np.concatenate(pieces)).reshape(-1, 2), down)
        self._sums["entropy"] += np.bincount(layer.group_key, weights=m * down[:, 0], minlength=self.n_keys)
        self._sums["success"] += np.bincount(layer.group_key, weights=m * down[:, 1], minlength=self.n_keys)
        to_go = _per_node(layer, p, down)
        if t == 0:
            return [None] * self.workers + [self._take_sums()]
        return [*(to_go[rows] for rows in self.incoming[t]), None]

    def _take_sums(self) -> dict[str, FloatArray]:
        """The sums of the pass just finished (and none kept)."""
        sums, self._sums = self._sums, {}
        return sums


__all__ = ["GraphShard", "owners"]
