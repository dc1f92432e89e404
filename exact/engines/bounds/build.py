"""The bounded build: the sequence graph layer by layer, at most N nodes a layer kept and the others cut.

Each layer's candidates are the children of the kept nodes of the layer before (made and merged in chunks of
parents, :func:`expand_children`); the kept ones are chosen over the nested levels (:mod:`exact.engines.bounds.cut`)
and become the next layer's parents, the cut ones are stored with their beliefs, or with their terms when none
depends on theta (:mod:`exact.engines.bounds.reads`). When N is at least every layer's size nothing is cut and the
interval is the exact value. The last decision is never cut: its nodes keep only their leaf sums.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial

import numpy as np
import scipy.sparse as sp

from ..._validation import whole_number
from ...errors import EnumerationTooLarge, InvalidArgument
from ...model.controllers import FiniteStateController
from ...model.product import ProductPOMDP
from ...model.time import product_convention
from ..graph.budgets import format_bytes, memory_budget, resident_bytes
from ..graph.layers import GraphLayer, group_edges, index_dtype, leaf_layer, structure_weights
from ..graph.merge import MergeTable, RowStore
from ..operators import StepOperators, mean_support, normalise_rows
from .compiled import BoundedGraph
from .cut import (
    CUT_RULES,
    DEFAULT_CUT_RULE,
    Candidates,
    CutLayer,
    content_hash,
    nested_levels,
    select_nested,
    split_columns,
)
from .reads import (
    BeliefRows,
    ClosedLoopReads,
    FloatArray,
    IndexArray,
    closed_loop_reads,
    initial_secret_lumps,
    lump_matrix,
    read_masks,
    select_rows,
    unit_terms,
)

#: Peak bytes of one layer's build per belief entry of a child (the distinct children's rows, their terms and
#: content hashes, the kept and cut copies; the children are made and merged in chunks of parents: peak RSS less
#: the process's own at the start and the stored graph, on the grid at T = 9..15, N = 20,000..80,000: 27-32).
BUILD_ENTRY_BYTES = 32
#: Bytes of children a chunk of parents makes at once (:func:`expand_children`).
EXPAND_CHUNK_BYTES = 32 * 2**20
#: The default and the largest ``lower_depth`` of :func:`compile_bounded`.
DEFAULT_LOWER_DEPTH = 2
MAX_LOWER_DEPTH = 4
#: The memory budget is projected once a layer has this many parents (its fan-out then means something).
PROJECT_FROM_PARENTS = 1000


def compile_bounded(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    bound: int,
    *,
    theta: FloatArray | None = None,
    rule: str = DEFAULT_CUT_RULE,
    beliefs: str = "auto",
    max_memory: int | str | None = "auto",
    progress: Callable[[int, int], None] | None = None,
    lower_depth: int = DEFAULT_LOWER_DEPTH,
) -> BoundedGraph:
    """The bounded sequence graph: at most ``bound`` nodes a layer, the others cut, for a certified interval on H.

    The graph of :func:`exact.engines.graph.compiled.compile_graph` (nodes (x_t, b_t), merged by memory and belief),
    built layer by layer from the kept nodes only: each layer keeps the nested level g* <= ``bound`` of
    :func:`~exact.engines.bounds.cut.nested_levels` (or every node, when every layer fits in ``bound``), chosen by
    ``rule`` at ``theta``, and cuts the others. A cut node r (probability p_r) then adds p_r L_r to the lower bound of
    H(C | Y) and p_r H(C | r) to the upper (:mod:`exact.engines.bounds.compiled`); the interval is valid at every
    theta, since the cut set and the beliefs do not depend on it.

    Parameters
    ----------
    product : ProductPOMDP
        The product POMDP (its own time convention).
    controller : FiniteStateController
        The controller whose memory structure the graph follows (not one on the product's states).
    horizon : int
        The horizon T.
    bound : int
        N, the most nodes a layer keeps (a whole number >= 1).
    theta : ndarray, optional
        The parameters whose masses choose the cut (default 0).
    rule : {"width", "mass"}
        ``"width"``: keep the largest p_r (U_r - L_r); ``"mass"``: keep the heaviest.
    beliefs : {"auto", "dense", "sparse"}
        The representation of the belief rows (:class:`~exact.engines.operators.StepOperators`).
    max_memory : int, "auto" or None
        Bytes (``"auto"``: half the memory available; None: no budget): the build is refused when its projected
        peak is over it.
    progress : callable, optional
        Called as ``progress(layer, kept nodes)`` after each layer.
    lower_depth : int
        For a secret read at the end: the lower terms condition on the state d = 1..``lower_depth`` decisions before
        the end and solve those last decisions exactly from each (memory, state) (0: the lower term is 0; at most
        :data:`MAX_LOWER_DEPTH`). An initial-state secret's lower term is its own
        (:mod:`exact.engines.bounds.reads`).

    Returns
    -------
    BoundedGraph
        The kept layers and the cut nodes; :meth:`BoundedGraph.evaluate` gives the interval at any theta.

    Raises
    ------
    InvalidArgument
        A bound or ``lower_depth`` that is not a whole number in range, an unknown rule, a horizon the convention
        refuses, or a controller on the product's states.
    EnumerationTooLarge
        The build would not fit in ``max_memory``.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> controller = problem.controller(1)
    >>> graph = exact.compile_bounded(problem.product, controller, 3, 4)
    >>> graph.kept_per_layer, graph.nodes, graph.cut_nodes
    (4, 25, 1)
    >>> theta = controller.zero_parameters()
    >>> ev = graph.evaluate(theta)
    >>> h = exact.evaluate(problem.product, controller, theta, 3).entropy_bits  # the exact value
    >>> print(f"{ev.entropy_bits_lower:.6f} <= {h:.6f} <= {ev.entropy_bits_upper:.6f}")
    0.742003 <= 0.843755 <= 0.853115
    """
    product_convention(product).check_horizon(horizon)
    whole_number(bound, "bound", least=1)
    if rule not in CUT_RULES:
        raise InvalidArgument(f"rule must be one of {', '.join(map(repr, CUT_RULES))}; got {rule!r}")
    whole_number(lower_depth, "lower_depth", least=0, most=MAX_LOWER_DEPTH)
    theta = np.zeros(controller.parameter_shape) if theta is None else theta
    psi = controller.action_probabilities(theta)
    budget = memory_budget(max_memory)
    levels = nested_levels(int(bound))
    build = partial(
        _Build, product, controller, horizon, psi, bound=int(bound), rule=rule, beliefs=beliefs, budget=budget
    )
    graph = build(levels=levels, whole=False, lower_depth=lower_depth).run(progress)
    if not graph.exact and levels[-1] < bound:  # every layer may still fit in the bound itself
        try:
            graph = build(levels=[int(bound)], whole=True, lower_depth=lower_depth).run()
        except _CutNeeded:
            pass
    return graph


class _CutNeeded(Exception):
    """A build of the whole graph (no cut) met a layer over its bound."""


@dataclass
class _Children:
    """One layer's candidates: the children of the kept nodes (``candidates``: their groups and edges), the
    ``observation`` of each edge, their ``beliefs`` and ``memory``, the number of ``edges`` and the belief entries
    an edge's child has on average; ``terms``: their per-unit terms, once computed."""

    candidates: Candidates
    observation: IndexArray
    beliefs: BeliefRows
    memory: IndexArray
    edges: int
    entries_per_edge: float
    terms: dict[str, FloatArray] | None = None


class _Build:
    """One bounded build over the nested ``levels`` (module docstring); with ``whole``, one that gives up
    (:class:`_CutNeeded`) as soon as a layer would need a cut."""

    def __init__(
        self,
        product: ProductPOMDP,
        controller: FiniteStateController,
        horizon: int,
        psi: FloatArray,
        *,
        levels: Sequence[int],
        bound: int,
        rule: str,
        beliefs: str,
        budget: int | None,
        whole: bool,
        lower_depth: int,
    ) -> None:
        self.product, self.controller, self.horizon = product, controller, horizon
        self.levels, self.bound, self.rule, self.budget, self.whole = levels, bound, rule, budget, whole
        self.lower_depth = lower_depth
        self.cap = bound if whole else levels[-1]
        self.ops = StepOperators(product, controller, structure_weights(controller), horizon, beliefs)
        self.lumps = initial_secret_lumps(product)
        self.lumps_matrix = lump_matrix(self.lumps)
        self.class_masks = np.ascontiguousarray(read_masks(product)[:-1].T)
        self.theta_free = self.lumps is not None and not product.final.any()
        self.reads: ClosedLoopReads | None = None
        if not self.theta_free:
            self.reads = closed_loop_reads(
                self.ops,
                product,
                controller,
                horizon,
                psi,
                initial_secret=self.lumps is not None,
                lower_depth=lower_depth,
            )
        self.flat_psi = psi.ravel()
        self.beliefs: BeliefRows = product.initial[None, :].copy()
        self.memory: IndexArray = np.array([controller.initial_memory])
        self.level_mass = [np.ones(1) for _ in levels]  # per level: masses of its nodes or below, in order
        self.level_count = [1] * len(levels)
        self.layers: list[GraphLayer] = []
        self.cuts: list[CutLayer] = []
        self.stored = 0
        self.projection: float | None = None
        self.resident = resident_bytes()

    def run(self, progress: Callable[[int, int], None] | None = None) -> BoundedGraph:
        """Every layer, then the leaf layer: the graph."""
        for t in range(self.ops.decisions - 1):
            self.add_layer(t, progress)
        A = len(self.controller.actions)
        self.layers.append(leaf_layer(self.ops, self.beliefs, self.memory, self.controller, A))
        graph = BoundedGraph(
            self.product,
            self.controller,
            self.horizon,
            self.layers,
            self.cuts,
            bound=self.bound,
            kept=self.cap,
            rule=self.rule,
            lumps=self.lumps,
            ops=self.ops,
            lower_depth=self.lower_depth,
        )
        graph.projected_bytes = self.projection
        return graph

    def add_layer(self, t: int, progress: Callable[[int, int], None] | None) -> None:
        """Decision t's edges (kept and cut) and decision t + 1's kept nodes."""
        last = t + 1 == self.ops.decisions - 1
        children = self.children(t)
        keep = self.keep_order(t, children, last)
        layer, cut = self.split(t, children, keep)
        parents = len(self.memory)
        self.layers.append(layer)
        self.cuts.append(cut)
        self.beliefs, self.memory = select_rows(children.beliefs, keep), children.memory[keep]
        if progress is not None:
            progress(t + 1, len(keep))
        self.stored += sum(a.nbytes for a in layer.arrays().values()) + cut.nbytes
        if not last and (parents >= PROJECT_FROM_PARENTS or (self.budget is not None and self.stored > self.budget)):
            self.check_memory(t, children.edges / parents, children.entries_per_edge)

    def children(self, t: int) -> _Children:
        """Decision t's candidates: the children of the kept nodes, their groups and edges."""
        parent, action, obs, q, key, beliefs, memory = expand_children(self.ops, self.beliefs, self.memory, t)
        n, A = len(memory), len(self.controller.actions)
        order, _, starts, group_node, group_key, group_start = group_edges(
            parent, action, self.memory, len(self.memory), A
        )
        itype = index_dtype(max(n, len(order)))
        Q = sp.csr_array(
            (q[order], key[order].astype(itype), np.append(starts, len(order)).astype(itype)), shape=(len(starts), n)
        )
        entries = float(self.product.n_states) if isinstance(beliefs, np.ndarray) else beliefs.nnz / max(n, 1)
        candidates = Candidates(Q, group_node, group_key, group_start)
        return _Children(candidates, obs[order], beliefs, memory, len(order), entries)

    def terms(self, children: _Children, t: int) -> dict[str, FloatArray]:
        """The candidates' per-unit terms at decision t, computed once."""
        if children.terms is None:
            children.terms = unit_terms(
                children.beliefs, children.memory, t, self.reads, self.class_masks, self.lumps_matrix
            )
        return children.terms

    def keep_order(self, t: int, children: _Children, last: bool) -> IndexArray:
        """The kept candidates, in their order in the next layer (all at the last decision and in a whole build);
        the nested levels' masses and counts follow."""
        n = len(children.memory)
        if last or (self.whole and n <= self.bound):
            return np.arange(n)
        if self.whole:
            raise _CutNeeded
        keep, self.level_mass, self.level_count = select_nested(
            self.levels,
            children.candidates,
            self.level_mass,
            self.level_count,
            self.flat_psi,
            self.rule,
            lambda: self.terms(children, t + 1),
            lambda: content_hash(children.memory, children.beliefs),
        )
        return keep

    def split(self, t: int, children: _Children, keep: IndexArray) -> tuple[GraphLayer, CutLayer]:
        """Decision t's layer (its edges to the kept candidates) and the cut candidates (the edges to them)."""
        n = len(children.memory)
        is_kept = np.zeros(n, dtype=bool)
        is_kept[keep] = True
        new_index = np.zeros(n, dtype=np.int64)
        new_index[keep] = np.arange(len(keep))
        c = children.candidates
        kept_matrix, kept_entries = split_columns(c.transition, is_kept, new_index, len(keep))
        cut_index = np.flatnonzero(~is_kept)
        cut_number = np.zeros(n, dtype=np.int64)
        cut_number[cut_index] = np.arange(len(cut_index))
        cut_matrix, _ = split_columns(c.transition, ~is_kept, cut_number, len(cut_index))
        layer = GraphLayer(
            memory=self.memory.astype(index_dtype(self.controller.n_memory)),
            group_node=c.group_node,
            group_key=c.group_key,
            group_start=c.group_start,
            transition=kept_matrix,
            edge_observation=children.observation[kept_entries].astype(index_dtype(self.product.n_observations)),
        )
        memory = children.memory[cut_index]
        if not self.theta_free:
            return layer, CutLayer(cut_matrix, memory, beliefs=select_rows(children.beliefs, cut_index))
        if children.terms is not None:
            terms = {key: value[cut_index] for key, value in children.terms.items()}
        else:
            beliefs = select_rows(children.beliefs, cut_index)
            terms = unit_terms(beliefs, memory, t + 1, None, self.class_masks, self.lumps_matrix)
        return layer, CutLayer(cut_matrix, memory, upper=terms["upper"], lower=terms["lower"], classes=terms["classes"])

    def check_memory(self, t: int, fan_out: float, entries_per_edge: float) -> None:
        """Project the build's peak after decision t (``fan_out`` children a node of ``entries_per_edge`` belief
        entries) and refuse it over the budget."""
        kept_so_far = sum(cut.n_nodes for cut in self.cuts) + sum(layer.n_nodes for layer in self.layers) + 1
        per_node = self.stored / kept_so_far  # stored bytes per node built (kept or cut)
        remaining = self.ops.decisions - 2 - t
        build = self.cap * fan_out * BUILD_ENTRY_BYTES * entries_per_edge  # the largest layer's children
        projected = self.resident + self.stored + per_node * self.cap * fan_out * remaining + build
        self.projection = max(self.projection or 0.0, projected)
        if self.budget is not None and projected > self.budget:
            raise EnumerationTooLarge(
                f"the bounded graph at horizon {self.horizon} with {self.cap:,} nodes a layer would need about "
                f"{format_bytes(projected)} (layer {t + 1} of {self.ops.decisions - 1}: {fan_out:.1f} children a "
                f"node of {entries_per_edge:.0f} belief entries, {format_bytes(per_node)} stored a node), over "
                f"the memory budget of {format_bytes(self.budget)} (max_memory); use a smaller bound or raise "
                f"max_memory (None lifts it)",
                estimate=projected,
                budget=self.budget,
            )


def expand_children(
    ops: StepOperators, rows: BeliefRows, memory: IndexArray, t: int, chunk_bytes: float = EXPAND_CHUNK_BYTES
) -> tuple[IndexArray, IndexArray, IndexArray, FloatArray, IndexArray, BeliefRows, IndexArray]:
    """Decision t's children of the nodes (``rows``, ``memory``), in chunks of parents, action after action, merged
    as they arrive (:class:`~exact.engines.graph.merge.MergeTable`: numbered by first occurrence in the order of the
    whole layer's edges, as :func:`~exact.engines.graph.merge.merge_keys` numbers them at once): the edges' parent,
    action, observation, q and child node, and the children's rows and memories."""
    n, A = len(memory), len(ops.act)
    sparse = ops.sparse_batch(n, mean_support(rows))
    row_bytes = 16 * max(mean_support(rows), 1.0) if sparse else 8 * ops.N
    per_chunk = max(1, int(chunk_bytes // (row_bytes * ops.O)))
    store = RowStore(ops.N, sparse)
    table = MergeTable(ops.N, store)
    parts: list[tuple[IndexArray, IndexArray, IndexArray, FloatArray, IndexArray]] = []
    for i in range(A):
        for lo in range(0, n, per_chunk):
            hi = min(n, lo + per_chunk)
            chunk = select_rows(rows, np.arange(lo, hi))
            parent, _, obs, child = ops.children(chunk, memory[lo:hi], t, action=i, sparse=sparse)
            if not len(parent):
                continue
            q = normalise_rows(child)
            node, _ = table.add(ops.update[memory[lo:hi][parent], obs], child)
            parts.append((parent + lo, np.full(len(parent), i, dtype=np.intp), obs, q, node))
    parent, action, obs, q, node = (np.concatenate(column) for column in zip(*parts, strict=True))
    return parent, action, obs, q, node, store.finish().all(), table.memory.finish()


__all__ = [
    "BUILD_ENTRY_BYTES",
    "compile_bounded",
    "DEFAULT_LOWER_DEPTH",
    "EXPAND_CHUNK_BYTES",
    "expand_children",
    "MAX_LOWER_DEPTH",
    "PROJECT_FROM_PARENTS",
]
