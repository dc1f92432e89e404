"""One decision of the sequence graph, and the kernels every pass over a layer is made of.

A :class:`GraphLayer` holds one decision. Decision t has ``n_t`` nodes (their memories); each node has one *group*
per available action (node, a), with key ``x * A + a`` (the row of psi). A non-last decision stores
``transition``, a CSR matrix (groups x next nodes) whose entry (g, c) is q = P(o | b, a) of the edge from group g to
child c (several observations may reach one merged child: one stored entry each, summed by every product), and
``edge_observation`` the observation of each stored entry (aligned with ``transition.data``), so that a
deterministic policy on the graph can name the child each observation leads to. The last decision stores, per
group, the sums over its observations o of, per unit mass of the parent: q H(C | leaf) in nats (the categorical
entropy of the secret's classes, :mod:`exact.model.secret`; H(Z_T | leaf) for the bit), P(W_T = 1, o) and the k
sums of P(C = c, o) (Prop. 4); and, for the authors' biased estimator (transition-last), the H and W sums split by
the memory x_T after the last observation.

The kernels (:func:`transpose_times`, :func:`times_into`, :func:`key_sums`, :func:`node_sums`, :func:`group_edges`,
:func:`leaf_layer`, :func:`count_children`, :func:`exact_sum`, :func:`graph_evaluation`) are public because both
the single-process graph (:mod:`exact.engines.graph.compiled`) and the sharded one
(:mod:`exact.engines.distributed.graph`) build and pass their layers with them: one implementation of each step for
both. They call scipy's compiled CSR kernels directly, without the public operators' per-call checks (the passes
make thousands of products on small layers, where those checks cost more than the product).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Any, Protocol, TypeVar

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

try:  # the compiled CSR kernels behind scipy.sparse's `@`, called without its per-call checks
    from scipy.sparse import _sparsetools
except ImportError:  # pragma: no cover - a scipy without them: the public operator
    _sparsetools = None

from ...errors import InvalidArgument
from ...model.controllers import FiniteStateController
from ...model.product import ProductPOMDP
from ...model.time import TimeConvention
from ..operators import Rows, StepOperators
from ..result import Evaluation

#: Sequence counts are exact in float64 below this; above it they are recounted with Python integers.
EXACT_FLOAT_COUNT = 2.0**53

Array = NDArray[Any]
#: 0, 1, 2, ... per index dtype: the column indices of the incidence matrices the kernels never store.
Aranges = dict[np.dtype[Any], Array]
T = TypeVar("T")


def stored(value: T | None, name: str) -> T:
    """``value``, a field of a :class:`GraphLayer`; refused (ValueError naming ``name``) when the layer does not
    store it (``transition`` and ``edge_observation`` belong to a non-last decision, the leaf arrays to the last)."""
    if value is None:
        raise ValueError(f"this decision of the graph has no {name}")
    return value


@dataclass(frozen=True, eq=False)
class GraphLayer:
    """One decision of a :class:`~exact.engines.graph.compiled.SequenceGraph` (module docstring).

    ``memory[n]`` = x of node n; per group g (sorted by node), ``group_node[g]``, ``group_key[g]`` = x * A + a and
    ``group_start`` (the first group of each node). A non-last decision has ``transition`` (groups x next nodes,
    entries q) and ``edge_observation`` (the o of each stored entry). The last has ``leaf[g]`` = (q H nats,
    P(W_T=1, o)) summed over o, ``leaf_classes[g, c]`` = P(C = c, o) summed over o, per unit mass of the parent,
    for the secret's k classes (class 0 is Z_T = 1 for the bit; q is their sum), ``leaf_sequences[g]`` = the number
    of observations o with q > 0 (the smallest unsigned type that holds the number of observations), and, when the
    biased estimator is possible, ``leaf_memory_entropy`` / ``leaf_memory_success`` (groups x memory states: the H
    and W sums split by x_T)."""

    memory: Array
    group_node: Array
    group_key: Array
    group_start: Array
    transition: sp.csr_array | None = None
    edge_observation: Array | None = None
    leaf: NDArray[np.float64] | None = None
    leaf_sequences: Array | None = None
    leaf_memory_entropy: sp.csr_array | None = None
    leaf_memory_success: sp.csr_array | None = None
    leaf_classes: NDArray[np.float64] | None = None

    @property
    def n_nodes(self) -> int:
        return len(self.memory)

    @property
    def n_groups(self) -> int:
        return len(self.group_key)

    @property
    def nbytes(self) -> int:
        """Bytes of the stored arrays."""
        return sum(a.nbytes for a in self.arrays().values())

    @cached_property
    def groups_per_node(self) -> int:
        """k when every node has exactly k groups (every action available everywhere), else 0."""
        n, G = len(self.memory), len(self.group_key)
        k = G // n if n and G % n == 0 else 0
        return k if k and np.array_equal(self.group_start, np.arange(0, G, k)) else 0

    def node_values(self, per_node: Array) -> Array:
        """``per_node[group_node]``: each group's node's entry (a repeat when every node has k groups)."""
        k = self.groups_per_node
        return per_node.repeat(k) if k else per_node[self.group_node]

    def arrays(self) -> dict[str, Array]:
        """Every stored array by name (sparse matrices as their CSR parts), for :attr:`nbytes` and saving."""
        out = {
            "memory": self.memory,
            "group_node": self.group_node,
            "group_key": self.group_key,
            "group_start": self.group_start,
        }
        for name in ("transition", "leaf_memory_entropy", "leaf_memory_success"):
            matrix = getattr(self, name)
            if matrix is not None:
                out.update(
                    {
                        f"{name}.data": matrix.data,
                        f"{name}.indices": matrix.indices,
                        f"{name}.indptr": matrix.indptr,
                        f"{name}.shape": np.array(matrix.shape),
                    }
                )
        for name in ("edge_observation", "leaf", "leaf_sequences", "leaf_classes"):
            if getattr(self, name) is not None:
                out[name] = getattr(self, name)
        return out

    @classmethod
    def from_arrays(cls, arrays: dict[str, Array]) -> GraphLayer:
        """The layer of :meth:`arrays`; a last decision saved in the first format (``leaf`` with the columns q H,
        P(W_T=1), P(Z_T=1), q, and ``leaf_classes`` absent for a binary secret) is read into this one."""
        fields: dict[str, Any] = {k: arrays[k] for k in ("memory", "group_node", "group_key", "group_start")}
        for name in ("transition", "leaf_memory_entropy", "leaf_memory_success"):
            if f"{name}.data" in arrays:
                fields[name] = sp.csr_array(
                    (arrays[f"{name}.data"], arrays[f"{name}.indices"], arrays[f"{name}.indptr"]),
                    shape=tuple(arrays[f"{name}.shape"]),
                )
        for name in ("edge_observation", "leaf", "leaf_sequences", "leaf_classes"):
            if name in arrays:
                fields[name] = arrays[name]
        leaf = fields.get("leaf")
        if leaf is not None and leaf.shape[1] == 4:
            if fields.get("leaf_classes") is None:
                fields["leaf_classes"] = np.column_stack([leaf[:, 2], leaf[:, 3] - leaf[:, 2]])
            fields["leaf"] = np.ascontiguousarray(leaf[:, :2])
        return cls(**fields)

    def leaf_totals(self, mass: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The last decision's sums at group masses ``mass``: (H nats, P(W_T=1), P(Z_T=1), sum_y P(y)) and
        P(C = c) per class (sum_g mass_g leaf_g; P(Z_T=1) is class 0, sum_y P(y) by :meth:`class_sums`)."""
        classes, total = self.class_sums(mass)
        entropy, success = (mass @ stored(self.leaf, "leaf")).tolist()
        return np.array([entropy, success, classes[0], total]), classes

    def class_sums(self, mass: NDArray[np.float64], block: int = 2**16) -> tuple[NDArray[np.float64], float]:
        """P(C = c) = sum_g mass_g leaf_classes[g, c] per class, and sum_y P(y) = sum_g mass_g q_g with q_g the
        group's row sum (the classes partition q: adding a group's classes before weighing it keeps sum_y P(y)
        within a few ulps of 1 where the sum of the k class totals is not); in blocks of groups, so the row sums'
        temporary stays small."""
        leaf_classes = stored(self.leaf_classes, "leaf_classes")
        classes = mass @ leaf_classes
        total = 0.0
        for lo in range(0, len(mass), block):
            total += float(mass[lo : lo + block] @ leaf_classes[lo : lo + block].sum(axis=1))
        return classes, total


def transpose_times(matrix: sp.csr_array, x: NDArray[np.float64]) -> NDArray[np.float64]:
    """``matrix.T @ x`` for a CSR matrix and a float64 vector: the CSR arrays of ``matrix`` are the CSC arrays of
    its transpose (scipy's ``csc_matvec``), so no transpose is built."""
    if _sparsetools is None:
        return np.asarray(matrix.T @ x)
    rows, cols = matrix.shape
    out = np.zeros(cols)
    _sparsetools.csc_matvec(cols, rows, matrix.indptr, matrix.indices, matrix.data, x, out)
    return out


def times_into(matrix: sp.csr_array, x: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    """``out += matrix @ x`` for a CSR matrix and C-contiguous float64 arrays of shapes (columns, k) and (rows, k)
    (``out`` may be a block of rows of a larger array): scipy's ``csr_matvecs``."""
    if _sparsetools is None:  # pragma: no cover - a scipy without the kernels
        out += matrix @ x
        return
    rows, cols = matrix.shape
    _sparsetools.csr_matvecs(rows, cols, x.shape[1], matrix.indptr, matrix.indices, matrix.data, x, out)


def key_sums(
    keys: Array, group_mass: NDArray[np.float64], values: NDArray[np.float64], n_keys: int, arange: Array
) -> NDArray[np.float64]:
    """``out[k] = sum over the groups g with keys[g] = k of group_mass[g] * values[g]`` (values: (groups, c),
    C-contiguous; ``arange`` = 0, 1, ... of the keys' dtype): a weighted bincount of several columns in one pass
    (the CSC kernel of the (keys x groups) matrix with one entry per column g, at row keys[g])."""
    G, c = values.shape
    out = np.zeros((n_keys, c))
    if _sparsetools is None:  # pragma: no cover
        for j in range(c):
            out[:, j] = np.bincount(keys, weights=group_mass * values[:, j], minlength=n_keys)
        return out
    _sparsetools.csc_matvecs(n_keys, G, c, arange[: G + 1], keys, group_mass, values, out)
    return out


def node_sums(
    indptr: Array, group_psi: NDArray[np.float64], values: NDArray[np.float64], aranges: Aranges
) -> NDArray[np.float64]:
    """``out[n] = sum over the groups g of node n of group_psi[g] * values[g]`` (values: (groups, c), C-contiguous):
    the CSR kernel with each node's groups as its row (``indptr`` = the layer's ``group_start`` and its number of
    groups)."""
    G, c = values.shape
    n = len(indptr) - 1
    if _sparsetools is None:  # pragma: no cover
        return np.add.reduceat(values * group_psi[:, None], indptr[:-1], axis=0)
    out = np.zeros((n, c))
    _sparsetools.csr_matvecs(n, G, c, indptr, aranges[indptr.dtype][:G], group_psi, values, out)
    return out


def index_dtype(size: int) -> type[np.int32] | type[np.int64]:
    """int32 for indices below 2^31, else int64 (the stored arrays' index type)."""
    return np.int32 if size < 2**31 else np.int64


def sequence_dtype(observations: int) -> np.dtype[Any]:
    """The smallest unsigned integer type that holds 0..``observations`` (a last-decision group's sequences)."""
    return np.min_scalar_type(int(observations))


def group_edges(
    node: Array, action: Array, memory: Array, n_nodes: int, n_actions: int
) -> tuple[Array, Array, Array, Array, Array, Array]:
    """Sort edges by (node, action): ``order`` of the edges, the group of each sorted edge, the first sorted edge
    of each group and, per group, its node and key x * A + a, and per node the position of its first group."""
    order = np.lexsort((action, node))
    node, action = node[order], action[order]
    new = np.ones(len(node), dtype=bool)
    new[1:] = (node[1:] != node[:-1]) | (action[1:] != action[:-1])
    group = np.cumsum(new) - 1
    starts = np.flatnonzero(new)
    group_node = node[starts]
    itype = index_dtype(max(n_nodes, len(starts), int(memory.max(initial=0) + 1) * n_actions))
    group_key = (memory[group_node].astype(np.int64) * n_actions + action[starts]).astype(itype)
    group_start = np.searchsorted(group_node, np.arange(n_nodes)).astype(itype)
    if np.any(np.bincount(group_node, minlength=n_nodes) == 0):  # every node has an action, hence a group
        raise AssertionError("a graph node without groups")
    return order, group, starts, group_node.astype(itype), group_key, group_start


def exact_sum(counts: Array, multiplicity: Array) -> int:
    """sum_i counts[i] * multiplicity[i] as an exact int (object arithmetic when floats could round)."""
    if counts.dtype != object and float(counts.max(initial=0)) * float(multiplicity.sum()) < EXACT_FLOAT_COUNT:
        return int(round(float(np.dot(counts, multiplicity))))
    return int(sum(int(c) * int(k) for c, k in zip(counts.tolist(), multiplicity.tolist(), strict=True)))


def count_children(layer: GraphLayer, counts: Array, active: Array) -> Array:
    """Sequences through each child: sum over the groups' edges (one edge per observation) of the parent's count,
    for active groups; exact (Python ints) once float64 could round."""
    matrix = stored(layer.transition, "transition")
    edges = np.diff(matrix.indptr)  # edges per group (merged duplicates are separate entries)
    if counts.dtype != object:
        weights = counts[layer.group_node] * active
        out = np.bincount(matrix.indices, weights=np.repeat(weights, edges), minlength=matrix.shape[1])
        if float(out.max(initial=0)) < EXACT_FLOAT_COUNT:
            return out
        counts = np.array([int(c) for c in counts.tolist()], dtype=object)
    weights = counts[layer.group_node] * np.array([int(a) for a in active.tolist()], dtype=object)
    out = np.zeros(matrix.shape[1], dtype=object)
    np.add.at(out, matrix.indices, np.repeat(weights, edges))
    return out


def structure_weights(controller: FiniteStateController) -> NDArray[np.float64]:
    """1 where the controller may choose an action, 0 where it declares it unavailable (``action_mask``): the
    (memory, action) pairs that have groups."""
    shape = (controller.n_memory, len(controller.actions))
    mask = getattr(controller, "action_mask", None)
    if mask is None:
        return np.ones(shape)
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != shape:
        raise InvalidArgument(
            f"the controller's action_mask has shape {mask.shape}; expected {shape} (memory states, actions)"
        )
    return mask.astype(float)


def leaf_layer(
    ops: StepOperators, beliefs: Rows, memory: Array, controller: FiniteStateController, A: int
) -> GraphLayer:
    """The last decision of the nodes with belief rows ``beliefs`` (dense or CSR) and memories ``memory``: per
    (node, action) group, the sums over o of the leaf values (Prop. 4)."""
    return GraphLayer(**leaf_fields(ops, beliefs, memory, controller, A))


def leaf_fields(
    ops: StepOperators, beliefs: Rows, memory: Array, controller: FiniteStateController, A: int
) -> dict[str, Any]:
    """The fields of :func:`leaf_layer` by name (a build that appends the last decision in parts adds them up)."""
    leaf = ops.leaf_edges(beliefs, memory)
    order, group, starts, group_node, group_key, group_start = group_edges(
        leaf["parent"], leaf["action"], memory, len(memory), A
    )
    columns = np.column_stack([leaf["entropy"], leaf["final"]])[order]
    values = np.add.reduceat(columns, starts, axis=0) if len(starts) else np.zeros((0, 2))
    leaf_classes = (
        np.add.reduceat(leaf["classes"][order], starts, axis=0) if len(starts) else np.zeros((0, ops.classes))
    )
    leaf_sequences = np.diff(np.append(starts, len(order))).astype(sequence_dtype(ops.O))
    fields: dict[str, Any] = dict(
        memory=memory.astype(index_dtype(controller.n_memory)),
        group_node=group_node,
        group_key=group_key,
        group_start=group_start,
        leaf=values,
        leaf_sequences=leaf_sequences,
        leaf_classes=leaf_classes,
    )
    if ops.convention is TimeConvention.TRANSITION_LAST:  # the authors' biased estimator needs x_T per leaf
        x_last = ops.update[memory[leaf["parent"]], leaf["obs"]][order]
        shape = (len(starts), controller.n_memory)
        for name, column in (("leaf_memory_entropy", 0), ("leaf_memory_success", 1)):
            matrix = sp.csr_array((columns[:, column], (group, x_last)), shape=shape)
            matrix.sum_duplicates()
            fields[name] = matrix
    return fields


class PassedGraph(Protocol):
    """What :func:`graph_evaluation` reads of a graph (one process or sharded)."""

    product: ProductPOMDP
    controller: FiniteStateController
    horizon: int
    convention: TimeConvention

    @property
    def nodes(self) -> int: ...

    def sequences(self, psi: NDArray[np.float64] | None = None) -> int: ...


def graph_evaluation(
    graph: PassedGraph,
    theta: NDArray[np.float64],
    psi: NDArray[np.float64],
    totals: tuple[float, float, float, float],
    tables: tuple[NDArray[np.float64], NDArray[np.float64]],
    biased: tuple[NDArray[np.float64], NDArray[np.float64]] | None,
    *,
    alpha: float,
    entropy_unit: str,
    gradient: str,
    engine: str,
    class_probabilities: tuple[float, ...],
) -> Evaluation:
    """The :class:`~exact.engines.result.Evaluation` of a sequence graph's passes (one process or sharded):
    ``totals`` = (H in nats, P(W_T=1), P(Z_T=1), sum_y P(y)); the gradients are the controller's score gradients of
    the weight ``tables`` (H, P) per (memory, action) (Lemma 1, Props. 3 and 5), plus, for ``gradient="biased"``,
    the authors' spurious term on the last decision's ``biased`` = (H, P) weights per memory
    (docs/conventions.md); ``class_probabilities`` = P(C = c) for each class of the product's secret."""
    controller: Any = graph.controller  # score_gradients and outside_action_score are optional
    if hasattr(controller, "score_gradients"):  # theta checked and psi computed once for both
        entropy_gradient, success_gradient = controller.score_gradients(theta, tables, psi=psi)
    else:
        entropy_gradient, success_gradient = (controller.score_gradient(theta, w) for w in tables)
    if biased is not None:
        entropy_gradient = entropy_gradient + controller.outside_action_score(theta, biased[0])
        success_gradient = success_gradient + controller.outside_action_score(theta, biased[1])
    entropy, success, secret, total = totals
    return Evaluation(
        entropy_nats=entropy,
        success_probability=success,
        secret_probability=secret,
        entropy_gradient_nats=entropy_gradient,
        success_gradient=success_gradient,
        sequences=graph.sequences(psi),
        total_probability=total,
        horizon=graph.horizon,
        convention=graph.convention,
        alpha=float(alpha),
        entropy_unit=entropy_unit,
        engine=engine,
        gradient=gradient,
        nodes=graph.nodes,
        class_probabilities=class_probabilities,
        class_names=graph.product.secret_classes.names,
    )


__all__ = [
    "EXACT_FLOAT_COUNT",
    "GraphLayer",
    "PassedGraph",
    "count_children",
    "exact_sum",
    "graph_evaluation",
    "group_edges",
    "index_dtype",
    "key_sums",
    "leaf_fields",
    "leaf_layer",
    "node_sums",
    "sequence_dtype",
    "stored",
    "structure_weights",
    "times_into",
    "transpose_times",
]
