"""The chunked construction of the sequence graph, one decision a step.

Step t expands the nodes of decision t in chunks of parents (:func:`~exact.engines.graph.expand.expand_layer`),
action after action (the order of the whole layer's edges: action, parent, observation), merges the children into
decision t + 1's nodes as they arrive (:class:`~exact.engines.graph.merge.MergeTable`, first occurrence first) and
stores decision t's groups and edges (:class:`~exact.engines.graph.layers.GraphLayer`). The step into the last
decision computes each new node's leaf sums as it arrives and keeps no belief. The graph is the same for every
chunk size and number of threads, array for array.
"""

from __future__ import annotations

import tempfile
import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from ...errors import EnumerationTooLarge
from ...model.controllers import FiniteStateController
from ...model.product import ProductPOMDP
from ...model.time import TimeConvention, product_convention
from ..operators import Rows, StepOperators, normalise_rows, take_rows
from .budgets import (
    DRY_RUN_NODES,
    BuildProjection,
    check_budget_arguments,
    dry_run,
    project_build,
    resident_bytes,
    step_bytes,
)
from .expand import CHUNK_BYTES, expand_layer
from .layers import (
    Array,
    GraphLayer,
    count_children,
    group_edges,
    index_dtype,
    leaf_fields,
    leaf_layer,
    sequence_dtype,
    stored,
    structure_weights,
)
from .merge import GrowArray, MergeTable, RowStore, spill_folder


class LayerBuild:
    """The chunked construction of a :class:`~exact.engines.graph.compiled.SequenceGraph` (module docstring), one
    :meth:`step` a decision.

    Attributes: ``t`` (the decisions done), ``sizes`` (nodes per decision so far), ``layers``, ``counts`` (the
    sequences through each node of the newest decision), ``seconds`` (CPU seconds per step), ``held`` (bytes of the
    graph and the belief rows in memory now), ``peak_own`` (the largest step's bytes,
    :func:`~exact.engines.graph.budgets.step_bytes`), ``spilled`` (bytes written to files), ``base_bytes`` (the
    process's resident memory when the build started), and what the projections scale (``groups_per_node``,
    ``edges_per_node``, ``inner_bytes_per_node``, ``seconds_per_edge`` of the last step)."""

    def __init__(
        self,
        product: ProductPOMDP,
        controller: FiniteStateController,
        horizon: int,
        *,
        beliefs: str = "auto",
        chunk_bytes: int = CHUNK_BYTES,
        spill_directory: str | Path | None = None,
        spill_after: int | None = None,
        workers: int = 1,
    ):
        self.product, self.controller, self.horizon = product, controller, int(horizon)
        self.workers = int(workers)
        self.ops = StepOperators(product, controller, structure_weights(controller), horizon, beliefs)
        self.decisions = self.ops.decisions
        self.A = len(controller.actions)
        self.chunk_bytes = int(chunk_bytes)
        self.spill_directory = None if spill_directory is None else Path(spill_directory)
        self.spill_after = spill_after
        self.store = RowStore.of(product.initial[None, :].copy())
        self.memory = np.array([controller.initial_memory])
        self.counts: Array = np.ones(1)
        self.layers: list[GraphLayer] = []
        self.sizes = [1]
        self.edges: list[int] = []
        self.seconds: list[float] = []
        self.t = 0
        self.graph_bytes = 0
        self.spilled = 0
        self.base_bytes = resident_bytes()
        self.peak_own = 0.0
        self.biased = self.ops.convention is TimeConvention.TRANSITION_LAST
        self.groups_per_node = float(self.A)
        self.edges_per_node = float(self.A * self.ops.O)
        self.inner_bytes_per_node = 8.0 * self.A + 13.0 * self.edges_per_node
        self.seconds_per_edge = 0.0
        if self.decisions == 1:
            self.layers.append(leaf_layer(self.ops, self.store.all(), self.memory, controller, self.A))
            self.graph_bytes = self.layers[-1].nbytes

    @property
    def done(self) -> bool:
        """Whether every decision is built."""
        return self.t >= self.decisions - 1

    @property
    def held(self) -> int:
        """Bytes of the graph and the belief rows in memory now (not spilled)."""
        return self.graph_bytes - self.spilled + (0 if self.store.spilled else self.store.nbytes)

    @property
    def row_bytes(self) -> float:
        """Bytes per belief row of the current decision (dense: 8 N; CSR: as measured)."""
        n = len(self.store)
        return self.store.nbytes / n if n else 8.0 * self.ops.N

    def _folder(self, name: str) -> Path | None:
        """Where new arrays go: None (memory) until what is held exceeds ``spill_after``."""
        if self.spill_after is None or self.held <= self.spill_after:
            return None
        if self.spill_directory is None:
            self.spill_directory = Path(tempfile.mkdtemp(prefix="exact-graph-"))
        return spill_folder(self.spill_directory, name)

    def step(self) -> None:
        """Build decision t's groups and edges and decision t + 1's nodes (module docstring)."""
        start = time.process_time()
        ops, t, n = self.ops, self.t, len(self.memory)
        last = t == self.decisions - 2
        sparse = ops.sparse_batch(n, self.store.mean_support())
        pool = ThreadPoolExecutor(self.workers - 1) if self.workers > 1 else None
        try:
            if last:
                leaves = _LeafParts(ops, self.controller, self._folder("leaves"), pool, self.workers)
                table = MergeTable(ops.N, None, lambda nodes: self._recompute(t, sparse, leaves.origin.view[nodes]))
                edges = self._merge_children(table, sparse, pool, leaves)
            else:
                rows = RowStore(ops.N, sparse, self._folder(f"beliefs{t + 1}"))
                table = MergeTable(ops.N, rows)
                edges = self._merge_children(table, sparse, pool, None)
        finally:
            if pool is not None:
                pool.shutdown(cancel_futures=True)
        layer = self._edge_layer(*edges, table.n)
        del edges
        graph_before, parent_rows, layer_bytes = self.graph_bytes, self.row_bytes, layer.nbytes
        self._measure(layer)
        next_memory = table.memory.finish()
        leaf_bytes = 0
        if last:
            leaf = leaves.layer(next_memory)
            leaf_bytes = leaf.nbytes
            self._keep(leaf, f"layer{t + 1}")
            self.store = RowStore.of(np.zeros((0, ops.N)))
        else:
            self.store = rows.finish()
        self.memory = next_memory
        self.sizes.append(table.n)
        self.t += 1
        self.seconds.append(time.process_time() - start)
        self.seconds_per_edge = self.seconds[-1] / max(self.edges[-1], 1)
        at_peak = step_bytes(
            graph_before, n, table.n, parent_rows, self.edges[-1], leaf_bytes, layer_bytes, self.chunk_bytes
        )
        self.peak_own = max(self.peak_own, at_peak)

    def _merge_children(
        self, table: MergeTable, sparse: bool, pool: ThreadPoolExecutor | None, leaves: _LeafParts | None
    ) -> tuple[Array, Array, Array, Array, Array]:
        """Expand decision t's nodes chunk by chunk and merge the children into ``table``; into the last decision,
        also give each new node to ``leaves``. Returns the edges' parent, action, observation, q and child node,
        in the order of the whole layer's edges."""
        grows = (
            GrowArray(index_dtype(len(self.memory))),
            GrowArray(np.int16),
            GrowArray(index_dtype(self.ops.O)),
            GrowArray(np.float64),
            GrowArray(np.int64),
        )
        for i, parent, obs, child, child_memory, q in expand_layer(
            self.ops, self.store, self.memory, self.t, sparse, self.chunk_bytes, pool=pool
        ):
            node, new = table.add(child_memory, child)
            if leaves is not None and len(new):
                origin = (parent[new].astype(np.int64) * self.A + i) * self.ops.O + obs[new]
                leaves.add(take_rows(child, new) if sp.issparse(child) else child[new], child_memory[new], origin)
            values = (parent, np.full(len(parent), i, dtype=np.int16), obs, q, node)
            for grow, value in zip(grows, values, strict=True):
                grow.append(value)
        if leaves is not None:
            leaves.drain()
        parent, action, obs, q, node = (grow.finish() for grow in grows)
        return parent, action, obs, q, node

    def _edge_layer(self, parent: Array, action: Array, obs: Array, q: Array, node: Array, n_next: int) -> GraphLayer:
        """Decision t's :class:`~exact.engines.graph.layers.GraphLayer` of its edges (parent, action, observation,
        q, child node): grouped by (node, action), the transition matrix's rows."""
        order, _, starts, group_node, group_key, group_start = group_edges(
            parent, action, self.memory, len(self.memory), self.A
        )
        itype = index_dtype(n_next)
        transition = sp.csr_array(
            (q[order], node[order].astype(itype), np.append(starts, len(order)).astype(itype)),
            shape=(len(starts), n_next),
        )
        return GraphLayer(
            memory=self.memory.astype(index_dtype(self.controller.n_memory)),
            group_node=group_node,
            group_key=group_key,
            group_start=group_start,
            transition=transition,
            edge_observation=obs[order].astype(index_dtype(self.ops.O)),
        )

    def _measure(self, layer: GraphLayer) -> None:
        """Keep decision t's ``layer``, count the sequences through its children and record what the projections
        scale: its edges, groups and bytes per node."""
        n = max(layer.n_nodes, 1)
        self.counts = count_children(layer, self.counts, np.ones(layer.n_groups))
        self.inner_bytes_per_node = layer.nbytes / n
        edges = int(stored(layer.transition, "transition").nnz)
        self._keep(layer, f"layer{self.t}")
        self.edges.append(edges)
        self.groups_per_node = layer.n_groups / n
        self.edges_per_node = edges / n

    def _keep(self, layer: GraphLayer, name: str) -> None:
        """Add ``layer`` to the graph, or, once what is held exceeds ``spill_after``, its arrays written to files
        and read back memory-mapped."""
        size = layer.nbytes
        folder = self._folder(name)
        if folder is not None:
            mapped = {}
            for key, array in layer.arrays().items():
                path = folder / f"{key}.npy"
                np.save(path, array)
                mapped[key] = np.load(path, mmap_mode="r")
            layer = GraphLayer.from_arrays(mapped)
            self.spilled += size
        self.layers.append(layer)
        self.graph_bytes += size

    def _recompute(self, t: int, sparse: bool, origin: Array) -> Array:
        """The child rows of the given origins ((parent A + action) O + observation), recomputed from decision
        t's parents (dense rows): the representatives of last-layer nodes, which are not kept."""
        A, n_obs, ops = self.A, self.ops.O, self.ops
        parent, action, obs = origin // (A * n_obs), (origin // n_obs) % A, origin % n_obs
        out = np.zeros((len(origin), ops.N))
        for i in np.unique(action).tolist():
            chosen = np.flatnonzero(action == i)
            parents = np.unique(parent[chosen])
            p, _, o, rows = ops.children(self.store.take(parents), self.memory[parents], t, action=i, sparse=sparse)
            normalise_rows(rows)
            at = np.searchsorted(p * n_obs + o, np.searchsorted(parents, parent[chosen]) * n_obs + obs[chosen])
            picked = take_rows(rows, at) if sp.issparse(rows) else rows[at]
            out[chosen] = picked.toarray() if sp.issparse(picked) else picked
        return out


class _LeafParts:
    """The last decision's nodes as they arrive, in node order: each one's origin ((parent A + action) O +
    observation, to recompute its representative) and its groups and leaf sums
    (:func:`~exact.engines.graph.layers.leaf_fields`), computed on the thread ``pool`` when there is one, at most
    ``ahead`` parts in flight."""

    def __init__(
        self,
        ops: StepOperators,
        controller: FiniteStateController,
        folder: Path | None,
        pool: ThreadPoolExecutor | None = None,
        ahead: int = 1,
    ):
        self.ops, self.controller, self.pool, self.ahead = ops, controller, pool, ahead
        self.A, self.k = len(controller.actions), ops.classes
        self.jobs: deque[Future[dict[str, Any]]] = deque()
        self.origin = GrowArray(np.int64)
        self.nodes = 0

        def path(name: str) -> Path | None:
            return None if folder is None else folder / name

        self.parts = {
            "group_node": GrowArray(np.int32, path=path("group_node")),
            "group_key": GrowArray(np.int32, path=path("group_key")),
            "group_start": GrowArray(np.int32, path=path("group_start")),
            "leaf": GrowArray(np.float64, 2, path=path("leaf")),
            "leaf_sequences": GrowArray(sequence_dtype(ops.O), path=path("leaf_sequences")),
            "leaf_classes": GrowArray(np.float64, self.k, path=path("leaf_classes")),
        }
        self.biased = ops.convention is TimeConvention.TRANSITION_LAST
        if self.biased:
            for name in ("leaf_memory_entropy", "leaf_memory_success"):
                self.parts[f"{name}.data"] = GrowArray(np.float64, path=path(f"{name}.data"))
                self.parts[f"{name}.indices"] = GrowArray(np.int64, path=path(f"{name}.indices"))
                self.parts[f"{name}.indptr"] = GrowArray(np.int64, path=path(f"{name}.indptr"))
                self.parts[f"{name}.indptr"].append(np.zeros(1, dtype=np.int64))
        self.index_dtype: np.dtype[Any] = np.dtype(np.int32)  # scipy's choice for the matrices of leaf_layer

    def add(self, beliefs: Rows, memory: Array, origin: Array) -> None:
        """New nodes: their rows, memories and origins."""
        self.origin.append(origin)
        if self.pool is None:
            self.append(leaf_fields(self.ops, beliefs, memory, self.controller, self.A))
            return
        self.jobs.append(self.pool.submit(leaf_fields, self.ops, beliefs, memory, self.controller, self.A))
        while self.jobs and (self.jobs[0].done() or len(self.jobs) > self.ahead):
            self.append(self.jobs.popleft().result())

    def drain(self) -> None:
        """Wait for the parts in flight."""
        while self.jobs:
            self.append(self.jobs.popleft().result())

    def append(self, fields: dict[str, Any]) -> None:
        groups = self.parts["group_node"].n
        parts = self.parts
        parts["group_node"].append(fields["group_node"] + self.nodes)
        parts["group_key"].append(fields["group_key"])
        parts["group_start"].append(fields["group_start"] + groups)
        for name in ("leaf", "leaf_sequences", "leaf_classes"):
            parts[name].append(fields[name])
        if self.biased:
            for name in ("leaf_memory_entropy", "leaf_memory_success"):
                matrix = fields[name]
                offset = parts[f"{name}.indptr"].view[-1]
                parts[f"{name}.data"].append(matrix.data)
                parts[f"{name}.indices"].append(matrix.indices)
                parts[f"{name}.indptr"].append(matrix.indptr[1:].astype(np.int64) + offset)
                if matrix.indices.dtype == np.int64:
                    self.index_dtype = np.dtype(np.int64)
        self.nodes += len(fields["memory"])

    def layer(self, memory: Array) -> GraphLayer:
        """The last decision's :class:`~exact.engines.graph.layers.GraphLayer` (its nodes' memories ``memory``)."""
        parts = {name: grow.finish() for name, grow in self.parts.items()}
        groups = len(parts["group_key"])
        if max(groups, self.nodes) >= 2**31:
            raise EnumerationTooLarge(
                f"the last decision has {groups:,} groups: over the 2^31 its index arrays hold",
                estimate=groups,
                budget=2**31 - 1,
            )
        fields = {
            name: parts[name]
            for name in ("group_node", "group_key", "group_start", "leaf", "leaf_sequences", "leaf_classes")
        }
        if self.biased:
            for name in ("leaf_memory_entropy", "leaf_memory_success"):
                indptr = parts[f"{name}.indptr"]
                itype = self.index_dtype if int(indptr[-1]) < 2**31 else np.int64
                fields[name] = sp.csr_array(
                    (parts[f"{name}.data"], parts[f"{name}.indices"].astype(itype), indptr.astype(itype)),
                    shape=(groups, self.controller.n_memory),
                )
        return GraphLayer(memory=memory.astype(index_dtype(self.controller.n_memory)), **fields)


def project_compile(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    *,
    build_nodes: int = DRY_RUN_NODES,
    beliefs: str = "auto",
    chunk_bytes: int = CHUNK_BYTES,
) -> BuildProjection:
    """What :func:`~exact.engines.graph.compiled.compile_graph` and one evaluation are projected to need, from a
    dry run.

    The decisions are built while the next one is projected to have at most ``build_nodes`` nodes; the nodes of
    the others are projected from the growth of those built (geometric or polynomial:
    :func:`~exact.engines.graph.budgets.log_projection`), and the bytes and seconds from what the built steps
    measured (:func:`~exact.engines.graph.budgets.project_build`).

    Parameters
    ----------
    product, controller, horizon
        The problem, as for :func:`~exact.engines.graph.compiled.compile_graph`.
    build_nodes : int, optional
        The largest decision the dry run builds.
    beliefs, chunk_bytes : optional
        As for :func:`~exact.engines.graph.compiled.compile_graph`.

    Returns
    -------
    BuildProjection
        The nodes per decision (built ones measured), peak bytes, graph bytes and CPU seconds.

    Raises
    ------
    InvalidArgument
        A horizon, ``build_nodes`` or ``chunk_bytes`` out of range.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> projection = exact.project_compile(problem.product, problem.controller(), 6, build_nodes=100)
    >>> projection.built, projection.nodes[: projection.built]
    (5, (1, 3, 5, 19, 79))
    >>> projection.total_nodes > sum(projection.nodes[: projection.built])
    True
    """
    horizon = product_convention(product).check_horizon(horizon)
    check_budget_arguments(build_nodes, chunk_bytes, None)
    build = LayerBuild(product, controller, horizon, beliefs=beliefs, chunk_bytes=chunk_bytes)
    return project_build(dry_run(build, build_nodes))


__all__ = ["LayerBuild", "project_compile"]
