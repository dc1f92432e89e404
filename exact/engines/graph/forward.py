"""The value-only pass: H(C | Y), P(W_T = 1) and P(Z_T = 1) at one theta by one forward sweep that keeps only the
frontier, for a fixed policy or whenever no gradient is wanted.

Layer by layer, each node of decision t is (memory x, belief b) with its mass m (the probability of its prefixes,
psi included); its children under action a and observation o have mass m psi(a | x) q with q = P(o | b, a), and the
children merge into the next layer's nodes by the graph's rule (:class:`~exact.engines.graph.merge.MergeTable`),
their masses added. Only the current layer (rows, memories, masses), the next one and one chunk are held: no
edges, no graph. The step into the last decision does not merge: each child's leaf sums (Prop. 4) are read from
its unnormalised row, m psi(a | x) (b * E(o|.,a)) T^a, since every leaf sum is homogeneous of degree 1 in the row:

    H = sum over leaves of M q H(C | leaf),   P(W_T = 1) = sum of M q P(F | leaf),   P(C = c) likewise

The numbers equal the compiled graph's (:meth:`~exact.engines.graph.compiled.SequenceGraph.evaluate`) to rounding:
the sums run in another order, and a last-layer node's leaf sums come from its own row, not its representative's
(rows that merge differ by at most :data:`~exact.engines.graph.merge.MERGE_TOLERANCE` an entry).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...errors import EnumerationTooLarge
from ...model.controllers import FiniteStateController
from ...model.product import ProductPOMDP
from ...model.time import TimeConvention, product_convention
from ..operators import Rows, StepOperators, check_engine_arguments
from ..result import FloatResult
from .budgets import (
    CHUNK_WORK,
    DRY_RUN_NODES,
    PROJECT_FROM_LAYER,
    Projection,
    check_budget_arguments,
    dry_run,
    format_bytes,
    memory_budget,
    projected_sizes,
    resident_bytes,
)
from .expand import CHUNK_BYTES, expand_layer
from .layers import structure_weights
from .merge import GrowArray, MergeTable, RowStore


@dataclass(frozen=True)
class ValueEvaluation(FloatResult):
    """The values of one (product, policy, horizon) without gradients, from :func:`evaluate_values`.

    H(C | Y) = sum_y P(y) H(C | Y = y) (the paper's H(Z_T | Y) for the bit secret), P(W_T = 1) and P(C = c) per
    class, and the objective H - alpha P(W_T = 1) of Problem 2 with H in ``entropy_unit``: the same numbers as an
    :class:`~exact.engines.result.Evaluation`, without its gradients and sequence count.

    Attributes
    ----------
    entropy_nats : float
        H(C | Y) in nats (``entropy_bits``, ``entropy``: in bits, in ``entropy_unit``).
    success_probability : float
        P(W_T = 1).
    secret_probability : float
        P(Z_T = 1), the probability of class 0.
    total_probability : float
        sum_y P(y) (1 up to rounding).
    horizon : int
        T.
    convention : TimeConvention
        The product's convention.
    alpha : float
        The weight of P(W_T = 1) in ``objective``.
    entropy_unit : {"bits", "nats"}
        The unit of ``entropy`` and ``objective``.
    nodes : int
        The merged nodes of the non-last decisions (the last is not merged).
    class_probabilities, class_names : tuple
        P(C = c) and the names of the secret's classes.
    engine, gradient : str
        ``"value"`` and ``"none"``.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> c = problem.controller()
    >>> ev = exact.evaluate_values(problem.product, c, c.zero_parameters(), 3)
    >>> print(f"{ev.entropy_bits:.6f} {ev.success_probability:.6f} {ev.objective:.6f}")
    0.843755 0.296296 0.547459
    >>> ev.nodes, ev.class_names, round(ev.total_probability, 12)
    (9, ('Z=1', 'Z=0'), 1.0)
    """

    total_probability: float
    nodes: int
    engine: str = "value"
    gradient: str = "none"

    def to_dict(self) -> dict[str, Any]:
        """The values as JSON-ready numbers and names."""
        return {
            **self.values_dict(),
            "total_probability": self.total_probability,
            "horizon": self.horizon,
            "convention": self.convention.value,
            "engine": self.engine,
            "gradient": self.gradient,
            "nodes": self.nodes,
            "class_probabilities": dict(zip(self.class_names, self.class_probabilities, strict=True)),
        }


#: Bytes the value-only pass holds per node of the layer it builds beyond its rows (the merge table's digest, node
#: and memory, its mass, the look-up's copy on insertion) and per node of the layer it expands (memory and mass).
VALUE_TABLE_NODE_BYTES = 48
VALUE_PARENT_NODE_BYTES = 16


@dataclass(frozen=True)
class ValueProjection(Projection):
    """What the value-only pass (:func:`evaluate_values`) is projected to need, from :func:`project_value_pass`.

    The merged decisions not built follow the growth of those built
    (:func:`~exact.engines.graph.budgets.log_projection`: geometric or polynomial); bytes and CPU seconds scale what
    the steps built measured (:func:`project_values`).

    Attributes
    ----------
    nodes : tuple of int
        The merged nodes per decision (the last decision is not merged), the first ``built`` measured.
    peak_bytes : int
        The process's projected peak resident memory: ``base_bytes`` plus the largest step's bytes
        (:func:`value_step_bytes`).
    seconds : float
        Projected CPU seconds.
    built : int
        The decisions whose nodes were built.
    base_bytes : int
        The process's resident memory when the pass started.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> c = problem.controller()
    >>> projection = exact.project_value_pass(problem.product, c, c.zero_parameters(), 3)
    >>> projection.nodes, projection.built, projection.to_dict()["pass"]
    ((1, 3, 5), 3, 'value-only')
    """

    def to_dict(self) -> dict[str, Any]:
        """The projection as JSON-ready numbers, with ``"pass": "value-only"``."""
        return {**super().to_dict(), "pass": "value-only"}


class ValuePass:
    """The value-only pass of the module docstring, one :meth:`step` a decision: ``t`` (the steps done), ``sizes``
    (merged nodes per decision so far), ``edges`` and ``seconds`` (children and CPU seconds per step), ``row_bytes``
    (bytes per belief row of the current decision), ``peak_own`` (the largest step's bytes,
    :func:`value_step_bytes`) and ``base_bytes`` (the process's resident memory at the start)."""

    def __init__(
        self,
        product: ProductPOMDP,
        controller: FiniteStateController,
        theta: NDArray[np.float64],
        horizon: int,
        chunk_bytes: int = CHUNK_BYTES,
    ):
        psi = np.asarray(controller.action_probabilities(theta), dtype=float) * structure_weights(controller)
        self.product, self.chunk_bytes = product, int(chunk_bytes)
        self.ops = StepOperators(product, controller, psi, horizon)
        self.decisions = self.ops.decisions
        self.store = RowStore.of(product.initial[None, :].copy())
        self.memory = np.array([controller.initial_memory])
        self.mass = np.ones(1)
        self.sums = np.zeros(3 + self.ops.classes)  # H nats, P(W), sum_y P(y), P(C = c)
        self.sizes: list[int] = [1]
        self.edges: list[int] = []
        self.seconds: list[float] = []
        self.t = 0
        self.base_bytes = resident_bytes()
        self.peak_own = 0.0
        self.row_bytes = 8.0 * self.ops.N
        if self.decisions == 1:
            _add_leaves(self.ops, self.store.all(), self.memory, self.mass, self.sums)

    @property
    def done(self) -> bool:
        """Whether every decision is done."""
        return self.t >= self.decisions - 1

    def step(self) -> None:
        """Expand decision t's nodes: into decision t + 1's merged nodes and masses, or, at the last step, into the
        leaf sums."""
        begin = time.process_time()
        ops, t, store = self.ops, self.t, self.store
        last = t == self.decisions - 2
        sparse = ops.sparse_batch(len(self.memory), store.mean_support())
        rows = None if last else RowStore(ops.N, sparse)
        table = None if rows is None else MergeTable(ops.N, rows)
        next_mass = GrowArray(np.float64)
        edges = 0
        for _, parent, _, child, child_memory, q in expand_layer(
            ops, store, self.memory, t, sparse, self.chunk_bytes, normalise=not last
        ):
            edges += len(parent)
            weight = self.mass[parent]
            if table is None:
                _add_leaves(ops, child, child_memory, weight, self.sums)
                continue
            node, new = table.add(child_memory, child)  # q = psi(a | x) P(o | b, a)
            assert q is not None  # the rows of a merged step are normalised
            next_mass.append(np.zeros(len(new)))
            np.add.at(next_mass.view, node, weight * q)
        n = len(self.memory)
        chunk = min(self.chunk_bytes, edges * self.row_bytes)
        if table is None or rows is None:
            self.peak_own = max(self.peak_own, value_step_bytes(n, 0, store.nbytes / max(n, 1), 0, chunk))
        else:
            self.mass = next_mass.finish()
            self.store, self.memory = rows.finish(), table.memory.finish()
            self.sizes.append(table.n)
            next_rows = self.store.nbytes / max(table.n, 1)
            self.peak_own = max(self.peak_own, value_step_bytes(n, table.n, self.row_bytes, next_rows, chunk))
            self.row_bytes = next_rows
        self.edges.append(edges)
        self.seconds.append(time.process_time() - begin)
        self.t += 1

    def result(self, convention: TimeConvention, horizon: int, alpha: float, entropy_unit: str) -> ValueEvaluation:
        """The values of the pass (every step done)."""
        entropy, success, total = self.sums[:3].tolist()
        classes = tuple(self.sums[3:].tolist())
        return ValueEvaluation(
            entropy_nats=entropy,
            success_probability=success,
            secret_probability=classes[0],
            total_probability=total,
            horizon=horizon,
            convention=convention,
            alpha=float(alpha),
            entropy_unit=entropy_unit,
            nodes=sum(self.sizes),
            class_probabilities=classes,
            class_names=self.product.secret_classes.names,
        )


def value_step_bytes(
    parents: int, children: int, parent_row_bytes: float, child_row_bytes: float, chunk: float
) -> float:
    """The bytes one step of :class:`ValuePass` holds at its peak: the parents' rows, memories and masses, the
    children's merged rows with their table entries and masses, and the chunk's work (:data:`CHUNK_WORK` times
    its rows)."""
    return (
        parents * (parent_row_bytes + VALUE_PARENT_NODE_BYTES)
        + children * (child_row_bytes + VALUE_TABLE_NODE_BYTES)
        + CHUNK_WORK * chunk
    )


def project_values(run: ValuePass, *, grow: bool = True) -> ValueProjection:
    """The projection of the rest of ``run`` (a :class:`ValuePass` part-way or done): the merged decisions not yet
    built by :func:`~exact.engines.graph.budgets.projected_sizes` (``grow=False``: as many as the last), their rows
    at the bytes per row measured last; bytes by :func:`value_step_bytes` for each step ahead, seconds at the CPU
    seconds per child of the last step done."""
    built = len(run.sizes)
    sizes = projected_sizes(run.sizes, run.decisions - 1, grow=grow)  # decisions 0..L-2 are merged; the last is not
    peak = run.peak_own
    children_per_node = (
        run.edges[-1] / max(run.sizes[len(run.edges) - 1], 1) if run.edges else float(run.ops.O * len(run.ops.act))
    )
    seconds = sum(run.seconds)
    per_child = run.seconds[-1] / max(run.edges[-1], 1) if run.edges else 0.0
    chunk = run.chunk_bytes
    for t in range(run.t, run.decisions - 1):  # the steps not yet done: t -> t + 1
        last = t == run.decisions - 2
        parents = sizes[t]
        peak = max(
            peak,
            value_step_bytes(
                parents,
                0 if last else sizes[t + 1],
                run.row_bytes,
                run.row_bytes,
                min(chunk, parents * children_per_node * run.row_bytes),
            ),
        )
        seconds += parents * children_per_node * per_child
    return ValueProjection(
        nodes=tuple(sizes),
        peak_bytes=run.base_bytes + int(peak),
        seconds=float(seconds),
        built=built,
        base_bytes=run.base_bytes,
    )


def check_values_budget(run: ValuePass, budget: int, horizon: int) -> None:
    """Refuse (:class:`~exact.errors.EnumerationTooLarge`, with the projection, the budget and the ways out) a
    value-only pass whose own peak (:attr:`ValueProjection.own_bytes`) is projected over ``budget`` bytes."""
    projection = project_values(run, grow=run.sizes[-1] >= PROJECT_FROM_LAYER)
    if projection.own_bytes > budget:
        raise EnumerationTooLarge(
            f"the value-only pass at horizon {horizon} would need about {format_bytes(projection.own_bytes)} of "
            f"memory (layer {run.t} of {run.decisions - 1} has {run.sizes[-1]:,} nodes, about "
            f"{projection.total_nodes:,} merged in all), over the memory budget of {format_bytes(budget)} "
            f"(max_memory); use a smaller horizon or memory, the sampled estimators, or raise max_memory (None lifts "
            f"it)",
            estimate=projection.own_bytes,
            budget=budget,
        )


def evaluate_values(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: NDArray[np.float64],
    horizon: int,
    *,
    alpha: float = 1.0,
    entropy_unit: str = "bits",
    chunk_bytes: int = CHUNK_BYTES,
    max_memory: int | str | None = "auto",
) -> ValueEvaluation:
    """H(C | Y), P(W_T = 1) and the objective at one theta, by a forward pass that keeps only the frontier.

    Layer by layer, the nodes (x, b) carry their masses m; a child under (a, o) gets m psi(a | x) q with
    q = P(o | b, a) (Prop. 1), merged children add their masses, and the last step adds each leaf's
    H = sum M q H(C | leaf) and P(W_T = 1) = sum M q P(F | leaf) (Prop. 4, module docstring). No edges and no graph
    are kept: the memory is the largest two layers' rows, so it reaches horizons a compiled graph does not.

    Parameters
    ----------
    product : ProductPOMDP
        The product POMDP, in its own convention.
    controller : FiniteStateController
        The policy.
    theta : ndarray
        Its parameters (for a :class:`~exact.model.tabular.TabularController`, its table: ``theta`` as its
        ``action_probabilities`` takes it).
    horizon : int
        T.
    alpha : float, optional
        The weight of P(W_T = 1) in the objective H - alpha P.
    entropy_unit : {"bits", "nats"}, optional
        The unit of H in the objective.
    chunk_bytes : int, optional
        Bytes of child rows computed at once.
    max_memory : int, "auto" or None, optional
        Bytes the pass may hold (``"auto"``: :data:`~exact.engines.graph.budgets.MEMORY_FRACTION` of the memory
        available at the start; None: no budget).

    Returns
    -------
    ValueEvaluation
        The values, without gradients.

    Raises
    ------
    EnumerationTooLarge
        As soon as the pass's projection (:func:`project_values`) exceeds ``max_memory``.
    InvalidArgument
        A horizon, unit, ``alpha``, ``chunk_bytes`` or ``max_memory`` out of range.

    See Also
    --------
    exact.evaluate : the values with both gradients (``gradient=False`` runs this pass).
    exact.project_value_pass : what the pass is projected to need.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> c = problem.controller()
    >>> ev = exact.evaluate_values(problem.product, c, c.zero_parameters(), 3, alpha=2.0)
    >>> print(f"{ev.entropy_bits:.6f} {ev.success_probability:.6f} {ev.objective:.6f}")
    0.843755 0.296296 0.251163
    """
    convention, horizon = check_engine_arguments(product, None, horizon, alpha, entropy_unit, "true")
    check_budget_arguments(None, chunk_bytes, None)
    budget = memory_budget(max_memory)
    run = ValuePass(product, controller, theta, horizon, chunk_bytes)
    while not run.done:
        run.step()
        if not run.done and budget is not None:
            check_values_budget(run, budget, horizon)
    return run.result(convention, horizon, alpha, entropy_unit)


def project_value_pass(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: NDArray[np.float64],
    horizon: int,
    *,
    build_nodes: int = DRY_RUN_NODES,
    chunk_bytes: int = CHUNK_BYTES,
) -> ValueProjection:
    """What :func:`evaluate_values` is projected to need, from a dry run.

    The merged decisions are built while the next one is projected to have at most ``build_nodes`` nodes; the
    others are projected from the growth of those built (:func:`~exact.engines.graph.budgets.log_projection`), and
    the bytes and seconds from what the built steps measured (:func:`project_values`).

    Parameters
    ----------
    product, controller, theta, horizon
        The problem and the policy, as for :func:`evaluate_values`.
    build_nodes : int, optional
        The largest decision the dry run builds.
    chunk_bytes : int, optional
        As for :func:`evaluate_values`.

    Returns
    -------
    ValueProjection
        The merged nodes per decision (built ones measured), peak bytes and CPU seconds.

    Raises
    ------
    InvalidArgument
        A horizon, ``build_nodes`` or ``chunk_bytes`` out of range.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> c = problem.controller()
    >>> projection = exact.project_value_pass(problem.product, c, c.zero_parameters(), 6, build_nodes=10)
    >>> projection.built, projection.nodes[: projection.built], len(projection.nodes)
    (3, (1, 3, 5), 6)
    """
    product_convention(product).check_horizon(horizon)
    check_budget_arguments(build_nodes, chunk_bytes, None)
    return project_values(dry_run(ValuePass(product, controller, theta, horizon, chunk_bytes), build_nodes))


def _add_leaves(
    ops: StepOperators, rows: Rows, memory: NDArray[Any], weight: NDArray[np.float64], sums: NDArray[np.float64]
) -> None:
    """Add to ``sums`` the leaf sums of the rows (unnormalised: per unit mass of their parents) times ``weight``."""
    leaf = ops.leaf_edges(rows, memory)
    w = weight[leaf["parent"]]
    sums[0] += w @ leaf["entropy"]
    sums[1] += w @ leaf["final"]
    sums[2] += w @ leaf["total"]
    sums[3:] += w @ leaf["classes"]


__all__ = [
    "VALUE_PARENT_NODE_BYTES",
    "VALUE_TABLE_NODE_BYTES",
    "ValueEvaluation",
    "ValuePass",
    "ValueProjection",
    "check_values_budget",
    "evaluate_values",
    "project_value_pass",
    "project_values",
    "value_step_bytes",
]
