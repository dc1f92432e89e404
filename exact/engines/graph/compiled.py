"""The compiled sequence graph: built once per (product, controller memory, horizon), evaluated at any theta.

A node of decision t is (memory x_t, normalised forward vector b_t). The belief b_t is the posterior over product
states given the observed actions and observations: the policy's factors psi(a|x) cancel in its normalisation, and
x_t is a function of the observations. So the graph -- nodes, their (action) groups, the observation edges with
q = P(o | b, a) = sum_v E(o|v,a) b(v) and the children's beliefs b' = (b * E(o|.,a)) T^a / q (Prop. 1) -- and the
leaf data depend on the product, the controller's memory structure, the horizon and the convention only. Theta
enters through psi_theta(a | x) on the groups. Children with the same memory and belief are merged (as in
:func:`merge_keys`), so the graph has as many nodes as there are distinct (t, x, b), not one per sequence.

Layout. Decision t has ``n_t`` nodes; each node has one *group* per available action (node, a), with key
``x * A + a`` (the row of psi). A non-last decision stores ``transition``, a CSR matrix (groups x next nodes) whose
entry (g, c) is q of the edge from group g to child c (several observations may reach one merged child: one stored
entry each, summed by every product), and ``edge_observation`` the observation of each stored entry (aligned with
``transition.data``), so that a deterministic policy on the graph can name the child each observation leads to.
The last decision stores, per group, the four sums over its observations o of, per unit mass of the parent:
q H(C | leaf) in nats (the categorical entropy of the secret's classes, :mod:`exact.model.secret`; H(Z_T | leaf) for the
bit), P(W_T = 1, o), P(Z_T = 1, o) (class 0) and q (Prop. 4), the k sums of P(C = c, o); and, for the authors' biased
estimator (transition-last), the same H and W sums split by the memory x_T after the last observation.

Evaluation at theta (:meth:`SequenceGraph.evaluate`): with p_g = psi(a_g | x_g),

    forward:  m(root) = 1,  M_g = m(parent_g) p_g,  m(c) = sum_g M_g Q[g, c]           (masses of prefixes)
    leaves:   H = sum_g M_g h_g,  P(W_T=1) = sum_g M_g w_g,  P(Z_T=1), sum_y P(y) likewise
    backward: S_g = sum_c Q[g, c] V(c),  V(n) = sum_{g of n} p_g S_g  (values-to-go per unit mass)
    gradient: sum_g M_g S_g grad log psi(a_g | x_g)   (Lemma 1, Props. 3 and 5, grouped by (memory, action))

which is the merged-prefix form of the tree engine's sums (:mod:`exact.engines.tree`, the oracle this module is
tested against). Every pass is a few sparse products and segment sums over stored integer arrays.

Controllers whose action probabilities can be exactly 0 (a :class:`~exact.model.controllers.TabularController`), and softmax
rows that underflow, keep their groups with zero mass: the graph never depends on theta. Actions a controller
declares unavailable (an optional boolean ``action_mask[x, a]``) have no groups.

Merging floating-point beliefs: two beliefs merge when they have the same support and every entry rounds to the
same multiple of :data:`MERGE_TOLERANCE` (so they differ by at most that much, entry by entry). The rows are
hashed, and every merge is verified against the rounded rows themselves, so a hash collision never merges two
different beliefs.

The layer kernels (:func:`transpose_times`, :func:`times_into`, :func:`node_sums`, :func:`group_edges`,
:func:`leaf_layer`, :func:`count_children`, :func:`exact_sum`, :func:`log_projection`, :func:`format_bytes`) are
public because the sharded engine (:mod:`exact.engines.distributed.graph`) builds and passes its shards with them: one
implementation of each step for both.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import tempfile
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import scipy.sparse as sp

try:  # the compiled CSR kernels behind scipy.sparse's `@`, called without its per-call checks (see _times)
    from scipy.sparse import _sparsetools
except ImportError:  # pragma: no cover - a scipy without them: the public operator
    _sparsetools = None

from ...errors import EnumerationTooLarge, InvalidArgument
from ...model.controllers import FiniteStateController
from ...model.product import ProductPOMDP
from ...model.time import TimeConvention, product_convention
from ..operators import (
    StepOperators,
    check_engine_arguments,
    controller_action_indices,
    format_log_size,
    normalise_rows,
    take_rows,
)
from ..result import Evaluation
from .merge import MERGE_TOLERANCE, GrowArray, MergeTable, RowStore, merge_keys, spill_folder

#: Default budget on the number of merged nodes over all layers.
DEFAULT_MAX_NODES = 5_000_000
#: Version of the saved-graph format (:meth:`SequenceGraph.save`).
GRAPH_FORMAT = "exact-perception-graph/2"
#: Saved graphs of these formats are read too (:meth:`GraphLayer.from_arrays` converts their last decision).
_READ_FORMATS = ("exact-perception-graph/1", GRAPH_FORMAT)
#: The budget is extrapolated from the layers' growth once a layer has at least this many nodes.
PROJECT_FROM_LAYER = 1000
#: The default memory budget of a compile: this fraction of the memory available when it starts.
MEMORY_FRACTION = 0.5
#: Bytes of child rows one chunk of the build computes at once (:class:`LayerBuild`).
CHUNK_BYTES = 16 * 2**20
#: Sequence counts are exact in float64 below this; above it they are recounted with Python integers.
_EXACT_FLOAT_COUNT = 2.0**53


@dataclass(frozen=True, eq=False)
class GraphLayer:
    """One decision of a :class:`SequenceGraph` (module docstring): ``memory[n]`` = x of node n; per group g (sorted
    by node), ``group_node[g]``, ``group_key[g]`` = x * A + a and ``group_start`` (the first group of each node);
    ``transition`` (groups x next nodes, entries q) and ``edge_observation`` (the o of each stored entry) for a
    non-last decision; for the last, ``leaf[g]`` = (q H nats, P(W_T=1, o)) summed over o, ``leaf_classes[g, c]`` =
    P(C = c, o) summed over o, per unit mass of the parent, for the secret's k classes (class 0 is Z_T = 1 for the
    bit; q is their sum), ``leaf_sequences[g]`` = the number of observations o with q > 0 (the smallest unsigned
    type that holds the number of observations), and, when the biased estimator is possible,
    ``leaf_memory_entropy`` / ``leaf_memory_success`` (groups x memory states: the H and W sums split by x_T)."""

    memory: np.ndarray
    group_node: np.ndarray
    group_key: np.ndarray
    group_start: np.ndarray
    transition: sp.csr_array | None = None
    edge_observation: np.ndarray | None = None
    leaf: np.ndarray | None = None
    leaf_sequences: np.ndarray | None = None
    leaf_memory_entropy: sp.csr_array | None = None
    leaf_memory_success: sp.csr_array | None = None
    leaf_classes: np.ndarray | None = None

    @property
    def n_nodes(self) -> int:
        return len(self.memory)

    @cached_property
    def groups_per_node(self) -> int:
        """k when every node has exactly k groups (every action available everywhere), else 0."""
        n, G = len(self.memory), len(self.group_key)
        k = G // n if n and G % n == 0 else 0
        return k if k and np.array_equal(self.group_start, np.arange(0, G, k)) else 0

    def node_values(self, per_node: np.ndarray) -> np.ndarray:
        """``per_node[group_node]``: each group's node's entry (a repeat when every node has k groups)."""
        k = self.groups_per_node
        return per_node.repeat(k) if k else per_node[self.group_node]

    @property
    def n_groups(self) -> int:
        return len(self.group_key)

    def arrays(self) -> dict[str, np.ndarray]:
        """Every stored array by name (sparse matrices as their CSR parts), for :attr:`SequenceGraph.nbytes` and
        :meth:`SequenceGraph.save`."""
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
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> GraphLayer:
        """The layer of :meth:`arrays`; a last decision saved in the first format (``leaf`` with the columns q H,
        P(W_T=1), P(Z_T=1), q, and ``leaf_classes`` absent for a binary secret) is read into this one."""
        fields = {k: arrays[k] for k in ("memory", "group_node", "group_key", "group_start")}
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

    def leaf_totals(self, mass: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The last decision's sums at group masses ``mass``: (H nats, P(W_T=1), P(Z_T=1), sum_y P(y)) and
        P(C = c) per class (sum_g mass_g leaf_g; P(Z_T=1) is class 0, sum_y P(y) by :meth:`class_sums`)."""
        classes, total = self.class_sums(mass)
        entropy, success = (mass @ self.leaf).tolist()
        return np.array([entropy, success, classes[0], total]), classes

    def class_sums(self, mass: np.ndarray, block: int = 2**16) -> tuple[np.ndarray, float]:
        """P(C = c) = sum_g mass_g leaf_classes[g, c] per class, and sum_y P(y) = sum_g mass_g q_g with q_g the
        group's row sum (the classes partition q: adding a group's classes before weighing it keeps sum_y P(y)
        within a few ulps of 1 where the sum of the k class totals is not); in blocks of groups, so the row sums'
        temporary stays small."""
        classes = mass @ self.leaf_classes
        total = 0.0
        for lo in range(0, len(mass), block):
            total += float(mass[lo : lo + block] @ self.leaf_classes[lo : lo + block].sum(axis=1))
        return classes, total


def transpose_times(matrix: sp.csr_array, x: np.ndarray) -> np.ndarray:
    """``matrix.T @ x`` for a CSR matrix and a float64 vector: the CSR arrays of ``matrix`` are the CSC arrays of
    its transpose (scipy's ``csc_matvec``), so no transpose is built."""
    if _sparsetools is None:
        return matrix.T @ x
    rows, cols = matrix.shape
    out = np.zeros(cols)
    _sparsetools.csc_matvec(cols, rows, matrix.indptr, matrix.indices, matrix.data, x, out)
    return out


def times_into(matrix: sp.csr_array, x: np.ndarray, out: np.ndarray) -> None:
    """``out += matrix @ x`` for a CSR matrix and C-contiguous float64 arrays of shapes (columns, k) and (rows, k)
    (``out`` may be a block of rows of a larger array): scipy's ``csr_matvecs``, called without the public
    operator's per-call checks (the passes make thousands of products on small layers, where those checks cost more
    than the product)."""
    if _sparsetools is None:  # pragma: no cover - a scipy without the kernels
        out += matrix @ x
        return
    rows, cols = matrix.shape
    _sparsetools.csr_matvecs(rows, cols, x.shape[1], matrix.indptr, matrix.indices, matrix.data, x, out)


def _key_sums(
    keys: np.ndarray, group_mass: np.ndarray, values: np.ndarray, n_keys: int, arange: np.ndarray
) -> np.ndarray:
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


def node_sums(indptr: np.ndarray, group_psi: np.ndarray, values: np.ndarray, aranges) -> np.ndarray:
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


def index_dtype(size: int):
    """int32 for indices below 2^31, else int64 (the stored arrays' index type)."""
    return np.int32 if size < 2**31 else np.int64


def sequence_dtype(observations: int):
    """The smallest unsigned integer type that holds 0..``observations`` (a last-decision group's sequences)."""
    return np.min_scalar_type(int(observations))


def group_edges(node: np.ndarray, action: np.ndarray, memory: np.ndarray, n_nodes: int, n_actions: int):
    """Sort edges by (node, action): ``order`` of the edges, the group of each sorted edge, and per group its node,
    key x * A + a and, per node, the position of its first group."""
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


def log_total_nodes(sizes: list[int], remaining: int) -> float:
    """log of the nodes built so far (``sizes``, one per layer) plus the nodes the ``remaining`` layers are projected
    to add (:func:`log_projection`, once the last layer has :data:`PROJECT_FROM_LAYER` nodes): the quantity every
    node budget (single-process, distributed, per-call) is checked against."""
    built = sum(sizes)
    ahead = log_projection(sizes, remaining) if sizes[-1] >= PROJECT_FROM_LAYER else -math.inf
    return math.log(built + math.exp(min(ahead, 700))) if ahead < 700 else ahead


def check_node_budget(
    sizes: list[int],
    remaining: int,
    max_nodes: int | None,
    *,
    horizon: int,
    layers: int,
    where: str = "",
    advice: str = "the sampled estimators",
) -> None:
    """Refuse (:class:`~exact.errors.EnumerationTooLarge`) once the nodes built (``sizes``, one per layer) or
    projected over the ``remaining`` layers (:func:`log_total_nodes`) exceed ``max_nodes`` (None: no budget);
    ``where`` qualifies the last layer's size (e.g. " over 2 workers"), ``advice`` is the way out besides a smaller
    horizon or memory."""
    if max_nodes is None:
        return
    log_total = log_total_nodes(sizes, remaining)
    if sum(sizes) > max_nodes or log_total > math.log(max_nodes):
        raise EnumerationTooLarge(
            f"the sequence graph at horizon {horizon} would have about {format_log_size(log_total)} nodes "
            f"(layer {len(sizes) - 1} of {layers} has {sizes[-1]:,}{where}, growing "
            f"{sizes[-1] / max(sizes[-2], 1):.2f}x per step), over the budget of {max_nodes:,} (max_nodes); use a "
            f"smaller horizon or memory, {advice}, or raise max_nodes (None lifts it)",
            estimate=math.exp(min(log_total, 709)),
            budget=max_nodes,
        )


def log_projection(sizes: list[int], remaining: int, *, last: bool = False) -> float:
    """log of the nodes the remaining layers are projected to add (``last``: log of the size of the last of them),
    from the last layers' growth (module docstring of :func:`compile_graph`), in logs (never overflows).

    Of the last three growth ratios r_k = n_k / n_{k-1}: geometric growth keeps r_k - 1 constant, polynomial growth
    n_k ~ k^p keeps (r_k - 1) k ~ p constant. The model whose quantity varies less (relative spread) is used:
    polynomial (power fitted on the last three layers), or geometric at the geometric mean of the ratios."""
    if remaining <= 0:
        return -math.inf
    n = sizes[-1]
    recent = sizes[-4:]
    ratios = [b / max(a, 1) for a, b in zip(recent, recent[1:])]
    t = len(sizes) - 1

    def spread(values: list[float]) -> float:
        mean = sum(values) / len(values)
        return math.inf if mean <= 0 else (max(values) - min(values)) / mean

    polynomial = False
    if len(ratios) >= 3 and t >= 4 and all(r > 1 for r in ratios):  # t = 3: the power fit divides by 0
        steps = [t - 2, t - 1, t]
        polynomial = spread([(r - 1) * k for r, k in zip(ratios, steps)]) < spread([r - 1 for r in ratios])
    if polynomial:
        power = max(0.0, math.log(n / max(sizes[-4], 1)) / math.log(t / (t - 3)))
        if last:  # n ((t + r) / t)^p
            return math.log(n) + power * math.log((t + remaining) / t)
        # sum_{k=1..r} n ((t + k) / t)^p ~ n / t^p * integral of x^p over [t + 1/2, t + r + 1/2] (midpoint rule)
        high, low = t + remaining + 0.5, t + 0.5
        return (
            math.log(n)
            - power * math.log(t)
            - math.log(power + 1)
            + (power + 1) * math.log(high)
            + math.log1p(-math.exp((power + 1) * (math.log(low) - math.log(high))))
        )
    growth = math.exp(sum(math.log(max(r, 1e-300)) for r in ratios) / len(ratios)) if ratios else 1.0
    if growth <= 1.0 + 1e-12:
        return math.log(n) + (0.0 if last else math.log(remaining))
    log_g = math.log(growth)
    if last:
        return math.log(n) + remaining * log_g
    # sum_{k=1..r} g^k = g (g^r - 1) / (g - 1)
    log_geometric = remaining * log_g + (math.log1p(-math.exp(-remaining * log_g)) if remaining * log_g < 700 else 0)
    return math.log(n) + log_g + log_geometric - math.log(growth - 1.0)


def resident_bytes() -> int:
    """This process's resident memory now, in bytes (Linux's /proc/self/statm; 0 where unknown)."""
    try:
        with open("/proc/self/statm") as handle:
            return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError, AttributeError):
        return 0


def available_memory() -> int | None:
    """Bytes of memory available to this process now (``MemAvailable`` of /proc/meminfo, else the physical memory
    the OS reports); None when unknown."""
    try:
        with open("/proc/meminfo") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def memory_budget(max_memory) -> int | None:
    """The bytes ``max_memory`` allows: ``"auto"``, :data:`MEMORY_FRACTION` of the memory available now; None, no
    budget; else a whole number of bytes >= 1 (refused otherwise: :class:`~exact.errors.InvalidArgument`)."""
    if max_memory == "auto":
        free = available_memory()
        return None if free is None else int(MEMORY_FRACTION * free)
    if max_memory is None:
        return None
    if isinstance(max_memory, bool) or not isinstance(max_memory, (int, np.integer)) or max_memory < 1:
        raise InvalidArgument(f"max_memory must be a number of bytes >= 1, 'auto' or None; got {max_memory!r}")
    return int(max_memory)


def format_bytes(size: float) -> str:
    for unit, scale in (("GB", 2**30), ("MB", 2**20), ("KB", 2**10)):
        if size >= scale:
            return f"{size / scale:.3g} {unit}"
    return f"{size:.0f} B"


def structure_weights(controller: FiniteStateController) -> np.ndarray:
    """1 where the controller may choose an action, 0 where it declares it unavailable (``action_mask``)."""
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


def _hash(*parts) -> str:
    digest = hashlib.sha256()
    for part in parts:
        if isinstance(part, np.ndarray):
            digest.update(str((part.dtype.str, part.shape)).encode())
            digest.update(np.ascontiguousarray(part).tobytes())
        else:
            digest.update(json.dumps(part, default=str).encode())
        digest.update(b"|")
    return digest.hexdigest()


def fingerprint(product: ProductPOMDP, controller: FiniteStateController, horizon: int) -> dict[str, str | int]:
    """What a graph depends on, as hashes: the product's tables and names, the controller's memory structure
    (actions, memory update, initial memory, action mask), the horizon and the convention."""
    tables = [part for m in product.transition for part in (m.data, m.indices, m.indptr)]
    mask = getattr(controller, "action_mask", None)
    return {
        "product": _hash(
            list(product.states),
            list(product.actions),
            list(product.observations),
            *tables,
            product.emission,
            product.initial,
            product.final,
            product.secret,
            *(() if product.partition is None else (list(product.partition.names), product.partition.class_of)),
        ),
        "controller memory": _hash(
            list(controller.actions),
            np.asarray(controller.memory_update, dtype=np.int64),
            int(controller.initial_memory),
            None if mask is None else np.asarray(mask, dtype=bool),
        ),
        "horizon": int(horizon),
        "convention": TimeConvention(product.convention).value,
        "merge tolerance": repr(MERGE_TOLERANCE),
    }


def graph_evaluation(
    graph,
    theta: np.ndarray,
    psi: np.ndarray,
    totals: tuple,
    tables: tuple,
    biased: tuple | None,
    *,
    alpha: float,
    entropy_unit: str,
    gradient: str,
    engine: str,
    class_probabilities: tuple,
) -> Evaluation:
    """The :class:`~exact.engines.result.Evaluation` of a sequence graph's passes (one process or sharded): ``totals`` =
    (H in nats, P(W_T=1), P(Z_T=1), sum_y P(y)); the gradients are the controller's score gradients of the weight
    ``tables`` (H, P) per (memory, action) (Lemma 1, Props. 3 and 5), plus, for ``gradient="biased"``, the authors'
    spurious term on the last decision's ``biased`` = (H, P) weights per memory (docs/conventions.md);
    ``class_probabilities`` = P(C = c) for each class of the product's secret."""
    controller = graph.controller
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


class SequenceGraph:
    """The theta-independent graph of merged (memory, belief) prefixes (module docstring); built by
    :func:`compile_graph`, evaluated at any theta by :meth:`evaluate`, saved by :meth:`save` and read back by
    :func:`load_graph`."""

    def __init__(
        self,
        product: ProductPOMDP,
        controller: FiniteStateController,
        horizon: int,
        layers: list[GraphLayer],
        node_sequences: np.ndarray,
        fingerprint_: dict,
    ):
        self.product = product
        self.controller = controller
        self.horizon = int(horizon)
        self.convention = TimeConvention(product.convention)
        self.layers = layers
        self.fingerprint = fingerprint_
        self._node_sequences = node_sequences  # sequences through each last-layer node, all actions possible
        last = layers[-1]
        self._all_sequences = exact_sum(node_sequences[last.group_node], last.leaf_sequences)
        self._n_keys = controller.n_memory * len(controller.actions)
        # derived, for the passes (:meth:`_passes`): 0, 1, ..., groups of the largest layer, per index dtype
        # and every group's key and the layers' slices of them (the groups of all layers in one array)
        self._aranges = {}
        self._node_indptr = [
            np.append(layer.group_start, layer.n_groups).astype(layer.group_start.dtype) for layer in layers
        ]
        for layer in layers:
            for dtype in (layer.group_key.dtype, layer.group_start.dtype):
                if len(self._aranges.get(dtype, ())) < layer.n_groups + 1:
                    self._aranges[dtype] = np.arange(layer.n_groups + 1, dtype=dtype)
        ends = np.cumsum([0] + [layer.n_groups for layer in layers])
        self._spans = list(zip(ends[:-1].tolist(), ends[1:].tolist()))
        key_type = index_dtype(max(int(ends[-1]) + 1, self._n_keys))
        self._keys = np.concatenate([layer.group_key for layer in layers]).astype(key_type)
        if len(self._aranges.get(np.dtype(key_type), ())) < ends[-1] + 1:
            self._aranges[np.dtype(key_type)] = np.arange(ends[-1] + 1, dtype=key_type)

    @property
    def nodes(self) -> int:
        """Number of (t, memory, belief) nodes over all decisions."""
        return sum(layer.n_nodes for layer in self.layers)

    @property
    def groups(self) -> int:
        """Number of (node, action) groups over all decisions."""
        return sum(layer.n_groups for layer in self.layers)

    @property
    def nbytes(self) -> int:
        """Bytes of the stored arrays (what the passes read)."""
        return sum(a.nbytes for layer in self.layers for a in layer.arrays().values()) + self._node_sequences.nbytes

    def __repr__(self) -> str:
        return (
            f"SequenceGraph(horizon={self.horizon}, convention={self.convention.value!r}, "
            f"decisions={len(self.layers)}, nodes={self.nodes:,}, groups={self.groups:,}, "
            f"nbytes={self.nbytes:,})"
        )

    def with_controller(self, controller: FiniteStateController) -> SequenceGraph:
        """This graph for another controller of the same memory structure (actions, memory update, initial memory,
        action mask), e.g. a :class:`~exact.model.controllers.TabularController` on this one's memory; refused
        (:class:`~exact.errors.InvalidArgument`) for any other."""
        own = self.fingerprint["controller memory"]
        if fingerprint(self.product, controller, self.horizon)["controller memory"] != own:
            raise InvalidArgument(
                "the controller's memory structure (actions, memory update, initial memory, action "
                "mask) is not the one this graph was compiled for"
            )
        return SequenceGraph(
            self.product, controller, self.horizon, self.layers, self._node_sequences, self.fingerprint
        )

    # ------------------------------------------------------------------------------------------------ evaluation

    def evaluate(
        self, theta: np.ndarray, *, alpha: float = 1.0, entropy_unit: str = "bits", gradient: str = "true"
    ) -> Evaluation:
        """H(Z_T|Y), P(W_T=1), P(Z_T=1), both gradients and the objective H - alpha P at ``theta`` (the passes of
        the module docstring); the same :class:`~exact.engines.result.Evaluation` as the tree engine, ``engine="merged"``.
        ``gradient="biased"`` (transition-last only) gives the exact expectation of the authors' estimator."""
        check_engine_arguments(self.product, None, self.horizon, alpha, entropy_unit, gradient)
        psi = self.controller.action_probabilities(theta)
        entropy, success, tables, last_mass = self._passes(psi)
        last = self.layers[-1]
        classes, total = last.class_sums(last_mass)
        secret = float(classes[0])
        biased = None
        if gradient == "biased":
            biased = (
                transpose_times(last.leaf_memory_entropy, last_mass),
                transpose_times(last.leaf_memory_success, last_mass),
            )
        return graph_evaluation(
            self,
            theta,
            psi,
            (entropy, success, secret, total),
            tables,
            biased,
            alpha=alpha,
            entropy_unit=entropy_unit,
            gradient=gradient,
            engine="merged",
            class_probabilities=tuple(classes.tolist()),
        )

    def _passes(self, psi: np.ndarray):
        """The forward and backward passes at action probabilities ``psi`` (module docstring): H in nats, P(W_T=1),
        the weight tables sum_g M_g S_g of (H, P) per (memory, action), and the last
        decision's group masses.

        Every step is one compiled sparse product over a layer (the graph is memory-bound on large layers and
        call-bound on small ones, and each product is one pass with no temporary of the layer's size):

            M = diag(p) N m              group masses, N the (groups x nodes) incidence of each group's node
            m' = Q^T M                   masses of the next layer's nodes
            S = Q V'                     values-to-go (H, P) per unit mass of each group (the leaf data at the end)
            V = N^T diag(p) S            values-to-go of the nodes
            tables += K diag(M) S        K the (keys x groups) incidence of each group's key x * A + a

        N, N^T and K are never stored: their CSR/CSC arrays are the layer's ``group_node``, ``group_start`` and
        ``group_key`` and a shared ``arange``. S and V are row-major (rows, 2) arrays."""
        K = self._n_keys
        layers, spans, indptrs, aranges = self.layers, self._spans, self._node_indptr, self._aranges
        p_all = psi.ravel()[self._keys]
        m_all = np.empty(len(p_all))
        inner = spans[-1][0]  # the groups of the non-last decisions come first
        s_all = np.zeros((inner, 2))
        mass = np.ones(1)
        for layer, (lo, hi) in zip(layers, spans):
            np.multiply(layer.node_values(mass), p_all[lo:hi], out=m_all[lo:hi])
            if layer.transition is not None:
                mass = transpose_times(layer.transition, m_all[lo:hi])
        last, (lo, hi) = layers[-1], spans[-1]
        last_mass = m_all[lo:hi]
        leaf_tables = _key_sums(last.group_key, last_mass, last.leaf, K, aranges[last.group_key.dtype])  # (K, 2)
        entropy, success = leaf_tables.sum(axis=0).tolist()
        to_go = node_sums(indptrs[-1], p_all[lo:hi], last.leaf, aranges)
        for t in range(len(layers) - 2, -1, -1):
            lo, hi = spans[t]
            times_into(layers[t].transition, to_go, s_all[lo:hi])  # S = Q V', (groups, 2)
            to_go = node_sums(indptrs[t], p_all[lo:hi], s_all[lo:hi], aranges)
        tables = leaf_tables + _key_sums(self._keys[:inner], m_all[:inner], s_all, K, aranges[self._keys.dtype])
        return entropy, success, (tables[:, 0].reshape(psi.shape), tables[:, 1].reshape(psi.shape)), last_mass

    def sequences(self, psi: np.ndarray | None = None) -> int:
        """The number of observation-action sequences of positive probability under action probabilities ``psi``
        (all the graph's sequences when None, or when no action probability is 0), as an exact integer."""
        flat = None if psi is None else np.asarray(psi).ravel()
        if flat is None or flat.all():  # no action probability is 0
            return self._all_sequences
        counts = np.ones(1)
        for layer in self.layers[:-1]:
            active = (flat[layer.group_key] > 0).astype(float)
            counts = count_children(layer, counts, active)
        last = self.layers[-1]
        active = flat[last.group_key] > 0
        return exact_sum(counts[last.group_node], last.leaf_sequences * active)

    # ------------------------------------------------------------------------------------------------ files

    def save(self, path: str | Path) -> Path:
        """Write the graph to one ``.npz`` file (uncompressed), with its :func:`fingerprint`, so that
        :func:`load_graph` can refuse it for another problem."""
        path = Path(path)
        counts = self._node_sequences  # exact Python ints (object) are written as decimal strings
        arrays = {"node_sequences": counts.astype(str) if counts.dtype == object else counts}
        for t, layer in enumerate(self.layers):
            arrays.update({f"layer{t}/{name}": a for name, a in layer.arrays().items()})
        meta = {"format": GRAPH_FORMAT, "fingerprint": self.fingerprint, "decisions": len(self.layers)}
        with path.open("wb") as handle:
            np.savez(handle, meta=np.array(json.dumps(meta, sort_keys=True)), **arrays)
        return path


def exact_sum(counts: np.ndarray, multiplicity: np.ndarray) -> int:
    """sum_i counts[i] * multiplicity[i] as an exact int (object arithmetic when floats could round)."""
    if counts.dtype != object and float(counts.max(initial=0)) * float(multiplicity.sum()) < _EXACT_FLOAT_COUNT:
        return int(round(float(np.dot(counts, multiplicity))))
    return int(sum(int(c) * int(k) for c, k in zip(counts.tolist(), multiplicity.tolist())))


def count_children(layer: GraphLayer, counts: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Sequences through each child: sum over the groups' edges (one edge per observation) of the parent's count,
    for active groups; exact (Python ints) once float64 could round."""
    matrix = layer.transition
    edges = np.diff(matrix.indptr)  # edges per group (merged duplicates are separate entries)
    if counts.dtype != object:
        weights = counts[layer.group_node] * active
        out = np.bincount(matrix.indices, weights=np.repeat(weights, edges), minlength=matrix.shape[1])
        if float(out.max(initial=0)) < _EXACT_FLOAT_COUNT:
            return out
        counts = np.array([int(c) for c in counts.tolist()], dtype=object)
    weights = counts[layer.group_node] * np.array([int(a) for a in active.tolist()], dtype=object)
    out = np.zeros(matrix.shape[1], dtype=object)
    np.add.at(out, matrix.indices, np.repeat(weights, edges))
    return out


def compile_graph(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    *,
    max_nodes: int | None = DEFAULT_MAX_NODES,
    max_memory: int | str | None = "auto",
    progress: Callable[[int, int], None] | None = None,
    beliefs: str = "auto",
    chunk_bytes: int = CHUNK_BYTES,
    spill_directory: str | Path | None = None,
    spill_after: int | None = None,
    workers: int = 1,
) -> SequenceGraph:
    """Build the :class:`SequenceGraph` of ``product`` (in its own convention) under ``controller``'s memory
    structure at ``horizon``, once; evaluate it at any theta with :meth:`SequenceGraph.evaluate`.

    The build is chunked (:class:`LayerBuild`): a layer's parents are expanded in chunks of about ``chunk_bytes``
    of child rows, action after action, and the children merged into the next layer's nodes as they arrive
    (:class:`~exact.engines.graph.merge.MergeTable`); the graph is the same for every chunk size, array for array. It holds the
    stored graph, the current and next layers' representative beliefs (the last layer's: none, only its leaf sums)
    and one chunk. With ``spill_after`` (bytes), once the graph and the belief rows held exceed it, new layers and
    belief rows are written to memory-mapped files in ``spill_directory`` (default: a temporary directory).

    Two budgets, each ``None`` to lift it; the build is refused (:class:`~exact.errors.EnumerationTooLarge`, with
    the estimate, the budget and the ways out) as soon as the layers are projected to exceed one
    (:func:`project_build`), and always once what was built exceeds it:

    - ``max_nodes``: the nodes over all layers;
    - ``max_memory``: bytes (``"auto"``: :data:`MEMORY_FRACTION` of the memory available at the start): the
      projected peak of the build and one evaluation (:func:`project_build`; bytes held when spilling is on).

    ``workers``: threads that build a layer together: with k > 1, k - 1 threads expand the next chunks of parents
    (and compute the new last-decision nodes' leaf sums) while this one merges; numpy and scipy's kernels release
    the interpreter lock, and every chunk's numbers are the same, so the graph is the same bit for bit.

    ``progress(layer, nodes)`` is called after each layer. ``beliefs``: the representation of the belief rows
    (:class:`~exact.engines.operators.StepOperators`: ``"auto"`` chooses by the measured rule, once a layer, ``"dense"`` /
    ``"sparse"`` force one); the graph is the same up to the order of float sums (nodes and edges equal, numbers to
    1e-15).
    """
    convention = product_convention(product)
    horizon = convention.check_horizon(horizon)
    check_budget_arguments(max_nodes, chunk_bytes, spill_after)
    budget = memory_budget(max_memory)
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise InvalidArgument(f"workers must be a whole number >= 1; got {workers!r}")
    build = LayerBuild(
        product,
        controller,
        horizon,
        beliefs=beliefs,
        chunk_bytes=chunk_bytes,
        spill_directory=spill_directory,
        spill_after=spill_after,
        workers=int(workers),
    )
    while not build.done:
        build.step()
        if progress is not None:
            progress(build.t, build.sizes[-1])
        if not build.done:
            check_node_budget(
                build.sizes, build.decisions - 1 - build.t, max_nodes, horizon=horizon, layers=build.decisions - 1
            )
            if budget is not None:
                check_memory_budget(build, budget)
    return build.graph()


def expand_layer(
    ops: StepOperators,
    store: RowStore,
    memory: np.ndarray,
    t: int,
    sparse: bool,
    chunk_bytes: int,
    *,
    normalise: bool = True,
    pool: ThreadPoolExecutor | None = None,
):
    """The children of decision t's nodes (rows ``store``, memories ``memory``), chunk after chunk in the order of
    the whole layer's edges (action, parent, observation): yields ``(action, parent, obs, child, child_memory, q)``
    per chunk of parents whose child rows take about ``chunk_bytes``, ``parent`` numbered in the layer, ``child``
    dense or CSR (``sparse``) and normalised in place with ``q`` = psi(a | x) P(o | b, a) its former sums
    (``normalise=False``: the rows unnormalised and ``q`` None). With a ``pool`` of threads, the next chunks are
    computed while the caller works on this one (:func:`in_order`); each chunk's numbers are the same."""
    n = len(memory)
    row_bytes = 16 * max(store.mean_support(), 1.0) if sparse else 8 * ops.N
    per_chunk = max(1, int(chunk_bytes // (row_bytes * ops.O)))
    chunks = ((i, lo, min(n, lo + per_chunk)) for i in range(len(ops.act)) for lo in range(0, n, per_chunk))

    def expand(i: int, lo: int, hi: int):
        mem = memory[lo:hi]
        parent, _, obs, child = ops.children(store.rows(lo, hi), mem, t, action=i, sparse=sparse)
        q = normalise_rows(child) if normalise and len(parent) else None
        parent += lo
        return i, parent, obs, child, ops.update[mem[parent - lo], obs], q

    for chunk in in_order(pool, expand, chunks):
        if len(chunk[1]):
            yield chunk


def in_order(pool: ThreadPoolExecutor | None, fn: Callable, items, ahead: int = 2):
    """``fn(*item)`` for each item, in the items' order: on a thread ``pool``, at most ``ahead`` computed ahead of
    the caller (so the memory in flight is bounded); without one, one after another."""
    if pool is None:
        for item in items:
            yield fn(*item)
        return
    pending: deque = deque()
    for item in items:
        pending.append(pool.submit(fn, *item))
        if len(pending) > ahead:
            yield pending.popleft().result()
    while pending:
        yield pending.popleft().result()


class LayerBuild:
    """The chunked construction of a :class:`SequenceGraph` (:func:`compile_graph`), one :meth:`step` a decision:
    step t expands the nodes of decision t, in chunks of parents, action after action (the order of the whole
    layer's edges: action, parent, observation), merges the children into decision t + 1's nodes
    (:class:`~exact.engines.graph.merge.MergeTable`, first occurrence first) and stores decision t's groups and edges; the
    step into the last decision computes each new node's leaf sums as it arrives and keeps no belief.

    Attributes: ``t`` (the decisions done), ``sizes`` (nodes per decision so far), ``layers``, ``seconds`` (CPU
    seconds per step), ``held`` (bytes of the graph and the belief rows in memory now), ``peak_own`` (the largest
    step's bytes, :func:`step_bytes`), ``spilled`` (bytes written to files), ``base_bytes`` (the process's resident
    memory when the build started)."""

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
        self._own_spill = False
        self.store = RowStore.of(product.initial[None, :].copy())
        self.memory = np.array([controller.initial_memory])
        self.counts = np.ones(1)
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
            self.graph_bytes = _layer_bytes(self.layers[-1])

    @property
    def done(self) -> bool:
        return self.t >= self.decisions - 1

    @property
    def held(self) -> int:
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
            self._own_spill = True
        return spill_folder(self.spill_directory, name)

    def step(self) -> None:
        """Build decision t's groups and edges and decision t + 1's nodes (class docstring)."""
        start = time.process_time()
        ops, A, O, t = self.ops, self.A, self.ops.O, self.t
        store, memory = self.store, self.memory
        n = len(memory)
        last = t == self.decisions - 2
        sparse = ops.sparse_batch(n, store.mean_support())
        folder = None if last else self._folder(f"beliefs{t + 1}")
        table = MergeTable(ops.N, None if last else RowStore(ops.N, sparse, folder))
        if last:
            origin = GrowArray(np.int64)
            table.recompute = lambda nodes: self._recompute(t, sparse, origin.view[nodes])
            leaves = _LeafParts(self.ops, self.controller, self._folder("leaves"))
        pdtype, odtype = index_dtype(n), index_dtype(O)
        e_parent, e_action, e_obs = GrowArray(pdtype), GrowArray(np.int16), GrowArray(odtype)
        e_q, e_node = GrowArray(np.float64), GrowArray(np.int64)
        pool = ThreadPoolExecutor(self.workers - 1) if self.workers > 1 else None
        leaf_jobs: deque = deque()  # the leaf sums of new last-decision nodes, computed on the pool, kept in order
        try:
            for i, parent, obs, child, child_memory, q in expand_layer(
                ops, store, memory, t, sparse, self.chunk_bytes, pool=pool
            ):
                node, new = table.add(child_memory, child)
                if last and len(new):
                    origin.append((parent[new].astype(np.int64) * A + i) * O + obs[new])
                    rows = take_rows(child, new) if sp.issparse(child) else child[new]
                    if pool is None:
                        leaves.add(rows, child_memory[new])
                    else:
                        leaf_jobs.append(pool.submit(leaves.fields, rows, child_memory[new]))
                        while leaf_jobs and (leaf_jobs[0].done() or len(leaf_jobs) > self.workers):
                            leaves.append(leaf_jobs.popleft().result())
                e_parent.append(parent)
                e_action.append(np.full(len(parent), i, dtype=np.int16))
                e_obs.append(obs)
                e_q.append(q)
                e_node.append(node)
            while leaf_jobs:
                leaves.append(leaf_jobs.popleft().result())
        finally:
            if pool is not None:
                pool.shutdown(cancel_futures=True)
        parent, action, obs, q, node = (g.finish() for g in (e_parent, e_action, e_obs, e_q, e_node))
        n_next = table.n
        order, group, starts, group_node, group_key, group_start = group_edges(parent, action, memory, n, A)
        itype = index_dtype(n_next)
        transition = sp.csr_array(
            (q[order], node[order].astype(itype), np.append(starts, len(order)).astype(itype)),
            shape=(len(starts), n_next),
        )
        layer = GraphLayer(
            memory=memory.astype(index_dtype(self.controller.n_memory)),
            group_node=group_node,
            group_key=group_key,
            group_start=group_start,
            transition=transition,
            edge_observation=obs[order].astype(index_dtype(O)),
        )
        del parent, action, obs, q, node, order, group
        self.counts = count_children(layer, self.counts, np.ones(layer.n_groups))
        layer_bytes = _layer_bytes(layer)
        parent_rows = self.row_bytes
        graph_before = self.graph_bytes
        self._keep(layer, f"layer{t}")
        edges = int(layer.transition.nnz)
        self.edges.append(edges)
        self.groups_per_node = layer.n_groups / max(n, 1)
        self.edges_per_node = edges / max(n, 1)
        self.inner_bytes_per_node = layer_bytes / max(n, 1)
        next_memory = table.memory.finish()
        leaf_bytes = 0
        if last:
            leaf = leaves.layer(next_memory)
            leaf_bytes = _layer_bytes(leaf)
            self._keep(leaf, f"layer{t + 1}")
            self.store = RowStore.of(np.zeros((0, ops.N)))
        else:
            self.store = table.store.finish()
        self.memory = next_memory
        self.sizes.append(n_next)
        self.t += 1
        self.seconds.append(time.process_time() - start)
        self.seconds_per_edge = self.seconds[-1] / max(edges, 1)
        self.peak_own = max(
            self.peak_own,
            step_bytes(graph_before, n, n_next, parent_rows, edges, leaf_bytes, layer_bytes, self.chunk_bytes),
        )

    def _keep(self, layer: GraphLayer, name: str) -> None:
        """Add ``layer`` to the graph, or, once what is held exceeds ``spill_after``, its arrays written to files
        and read back memory-mapped."""
        size = _layer_bytes(layer)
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

    def _recompute(self, t: int, sparse: bool, origin: np.ndarray) -> np.ndarray:
        """The child rows of the given origins ((parent A + action) O + observation), recomputed from decision
        t's parents (dense rows): the representatives of last-layer nodes, which are not kept."""
        A, O, ops = self.A, self.ops.O, self.ops
        parent, action, obs = origin // (A * O), (origin // O) % A, origin % O
        out = np.zeros((len(origin), ops.N))
        for i in np.unique(action).tolist():
            chosen = np.flatnonzero(action == i)
            parents = np.unique(parent[chosen])
            p, _, o, rows = ops.children(self.store.take(parents), self.memory[parents], t, action=i, sparse=sparse)
            normalise_rows(rows)
            at = np.searchsorted(p * O + o, np.searchsorted(parents, parent[chosen]) * O + obs[chosen])
            picked = take_rows(rows, at) if sp.issparse(rows) else rows[at]
            out[chosen] = picked.toarray() if sp.issparse(picked) else picked
        return out

    def graph(self) -> SequenceGraph:
        """The graph built (every step done)."""
        return SequenceGraph(
            self.product,
            self.controller,
            self.horizon,
            self.layers,
            self.counts,
            fingerprint(self.product, self.controller, self.horizon),
        )


class _LeafParts:
    """The last decision's groups and leaf sums (:func:`leaf_layer`), appended for its nodes in node order."""

    def __init__(self, ops: StepOperators, controller: FiniteStateController, folder: Path | None):
        self.ops, self.controller = ops, controller
        self.A, self.k = len(controller.actions), ops.classes
        path = (lambda name: None) if folder is None else (lambda name: folder / name)
        self.nodes = 0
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
        self.index_dtype = np.dtype(np.int32)  # scipy's choice for the matrices of leaf_layer

    def fields(self, beliefs, memory: np.ndarray) -> dict:
        """The leaf fields of new nodes (their rows and memories), to :meth:`append` in node order."""
        return _leaf_fields(self.ops, beliefs, memory, self.controller, self.A)

    def add(self, beliefs, memory: np.ndarray) -> None:
        self.append(self.fields(beliefs, memory))

    def append(self, fields: dict) -> None:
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

    def layer(self, memory: np.ndarray) -> GraphLayer:
        """The last decision's :class:`GraphLayer` (its nodes' memories ``memory``)."""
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


def _layer_bytes(layer: GraphLayer) -> int:
    return sum(a.nbytes for a in layer.arrays().values())


def check_budget_arguments(max_nodes, chunk_bytes, spill_after) -> None:
    """Refuse (:class:`~exact.errors.InvalidArgument`) a ``max_nodes``, ``chunk_bytes`` or ``spill_after`` that is
    not a whole number of the right range (``max_nodes`` and ``spill_after`` may be None)."""
    for name, value, least, optional in (
        ("max_nodes", max_nodes, 1, True),
        ("chunk_bytes", chunk_bytes, 1, False),
        ("spill_after", spill_after, 0, True),
    ):
        if value is None and optional:
            continue
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
            raise InvalidArgument(
                f"{name} must be a whole number >= {least}{' or None' if optional else ''}; got {value!r}"
            )


#: Bytes an evaluation holds beyond the graph (:meth:`SequenceGraph._passes`; measured on the grid, 22.7M groups):
#: per group (its probability, mass and key, the keys' range), per group of a non-last decision (its values-to-go)
#: and per node of the last decision (its leaf sums per node).
EVALUATION_GROUP_BYTES = 28
EVALUATION_INNER_GROUP_BYTES = 16
EVALUATION_LEAF_NODE_BYTES = 52
#: Bytes the build holds per node of the decision it builds (the merge table's digest, node and memory, the origin
#: of a last-decision node), per edge of the step (the edge arrays and their sort into groups), and per chunk byte
#: (the chunk's rows, their grid and digests).
TABLE_NODE_BYTES = 32
EDGE_WORK_BYTES = 48
CHUNK_WORK = 6
#: CPU seconds of one evaluation per group (value and both gradients; measured on the grid at T = 9).
EVALUATION_SECONDS_PER_GROUP = 2e-8
#: The step into the last decision costs this many times a step's CPU seconds per edge (its leaf sums; grid).
LAST_STEP_SECONDS = 2.0
#: A dry run builds the decisions while the next one is projected to have at most this many nodes.
DRY_RUN_NODES = 100_000


@dataclass(frozen=True)
class Projection:
    """What a pass is projected to need: ``nodes`` per decision (built ones measured), ``peak_bytes`` (the process's
    peak resident memory: ``base_bytes`` at its start plus its own), ``seconds`` (CPU seconds) and ``built`` (the
    decisions whose nodes were built, not projected)."""

    nodes: tuple[int, ...]
    peak_bytes: int
    seconds: float
    built: int
    base_bytes: int

    @property
    def total_nodes(self) -> int:
        return sum(self.nodes)

    @property
    def own_bytes(self) -> int:
        """The peak beyond the memory the process held when the pass started (what ``max_memory`` bounds)."""
        return self.peak_bytes - self.base_bytes

    def to_dict(self) -> dict:
        return {
            "projected_nodes": self.total_nodes,
            "projected_nodes_per_layer": list(self.nodes),
            "projected_peak_bytes": self.peak_bytes,
            "projected_seconds": self.seconds,
            "layers_built": self.built,
        }


@dataclass(frozen=True)
class BuildProjection(Projection):
    """The :class:`Projection` of a compile and one evaluation (:func:`project_build`), with ``graph_bytes`` (the
    stored graph)."""

    graph_bytes: int

    def to_dict(self) -> dict:
        return {**super().to_dict(), "projected_graph_bytes": self.graph_bytes}


def project_build(build: LayerBuild, *, grow: bool = True) -> BuildProjection:
    """The projection of the rest of ``build`` (a :class:`LayerBuild` part-way or done) and one evaluation.

    Nodes of the decisions not built: :func:`log_projection` of the sizes built (geometric or polynomial growth;
    ``grow=False``: as many as the last decision built).
    Bytes, from what the build measured: a non-last decision stores, per node, the bytes its last built one stored
    per node; the last stores per group its leaf arrays (:class:`GraphLayer`: 2 + k floats, a count and two
    indices) at the groups per node and edges per node measured. The peak is the larger of the largest step (the
    graph so far, the parents' and children's belief rows at the bytes per row measured, the merge table, the
    step's edges and one chunk: :data:`TABLE_NODE_BYTES`, :data:`EDGE_WORK_BYTES`, :data:`CHUNK_WORK`) and the
    graph with one evaluation (:data:`EVALUATION_GROUP_BYTES` ...). Seconds: the CPU seconds per edge of the last
    step built, and :data:`EVALUATION_SECONDS_PER_GROUP`."""
    sizes = list(build.sizes)
    built = len(sizes)
    L = build.decisions  # decisions 0..L-1
    measured = list(sizes)
    for ahead in range(1, L - built + 1):  # decision built - 1 + ahead, from the growth of the decisions built
        log_size = log_projection(measured, ahead, last=True) if grow else math.log(measured[-1])
        sizes.append(max(1, int(round(math.exp(min(log_size, 60))))))
    n_last = sizes[-1]
    groups_per_node = build.groups_per_node
    edges_per_node = build.edges_per_node
    row_bytes = build.row_bytes
    k = build.ops.classes
    leaf_group_bytes = (
        4 + 4 + 8 * (2 + k) + sequence_dtype(build.ops.O).itemsize + (2 * (8 + 8 + 8) if build.biased else 0)
    )
    leaf_bytes = n_last * (groups_per_node * leaf_group_bytes + 8)
    inner_node_bytes = build.inner_bytes_per_node
    graph = build.graph_bytes
    peak_step = build.peak_own
    for t in range(built - 1, L - 1):  # the steps not yet done: t -> t + 1
        parents, children = sizes[t], sizes[t + 1]
        last = t + 1 == L - 1
        layer_bytes = parents * inner_node_bytes
        peak_step = max(
            peak_step,
            step_bytes(
                graph,
                parents,
                children,
                row_bytes,
                parents * edges_per_node,
                leaf_bytes if last else 0,
                layer_bytes,
                build.chunk_bytes,
            ),
        )
        graph += layer_bytes + (leaf_bytes if last else 0)
    groups = sum(sizes) * groups_per_node
    evaluation = (
        graph
        + EVALUATION_GROUP_BYTES * groups
        + EVALUATION_INNER_GROUP_BYTES * (groups - n_last * groups_per_node)
        + EVALUATION_LEAF_NODE_BYTES * n_last
    )
    edges_ahead = sum(
        sizes[t] * edges_per_node * (LAST_STEP_SECONDS if t == L - 2 and t > built - 2 else 1.0)
        for t in range(built - 1, L - 1)
    )
    seconds = sum(build.seconds) + edges_ahead * build.seconds_per_edge + EVALUATION_SECONDS_PER_GROUP * groups
    own = int(max(peak_step, evaluation))
    return BuildProjection(
        nodes=tuple(sizes),
        peak_bytes=build.base_bytes + own,
        graph_bytes=int(graph),
        seconds=float(seconds),
        built=built,
        base_bytes=build.base_bytes,
    )


def project_compile(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    *,
    build_nodes: int = DRY_RUN_NODES,
    beliefs: str = "auto",
    chunk_bytes: int = CHUNK_BYTES,
) -> BuildProjection:
    """The projection of :func:`compile_graph` and one evaluation (:func:`project_build`), from the decisions
    built while the next one is projected to have at most ``build_nodes`` nodes (the rest is not built).

    Examples
    --------
    >>> from exact.examples import load_example
    >>> problem = load_example("uav-ground-robot")
    >>> projection = project_compile(problem.product, problem.controller(), 6)
    >>> projection.total_nodes, projection.built
    (1195, 7)
    """
    convention = product_convention(product)
    horizon = convention.check_horizon(horizon)
    check_budget_arguments(build_nodes, chunk_bytes, None)
    build = LayerBuild(product, controller, horizon, beliefs=beliefs, chunk_bytes=chunk_bytes)
    while not build.done:
        if len(build.sizes) > 1 and math.exp(min(log_projection(build.sizes, 1, last=True), 60)) > build_nodes:
            break
        build.step()
    return project_build(build)


def step_bytes(
    graph: int,
    parents: int,
    children: int,
    row_bytes: float,
    edges: float,
    leaf_bytes: int,
    layer_bytes: int,
    chunk_bytes: int,
) -> float:
    """The bytes one step of :class:`LayerBuild` holds at its peak: the ``graph`` before it, the parents' rows and
    the children's (``leaf_bytes`` > 0: the step into the last decision, whose rows are not kept, but its leaf
    arrays), the merge table, the edges' work, the stored layer and the chunk (:func:`project_build`)."""
    return (
        graph
        + parents * row_bytes
        + (leaf_bytes if leaf_bytes else children * row_bytes)
        + children * TABLE_NODE_BYTES
        + edges * EDGE_WORK_BYTES
        + layer_bytes
        + CHUNK_WORK * min(chunk_bytes, edges * row_bytes)
    )


def check_memory_budget(build: LayerBuild, budget: int) -> None:
    """Refuse (:class:`~exact.errors.EnumerationTooLarge`, naming the projection, the budget and the ways out) a
    build whose own peak (:attr:`BuildProjection.own_bytes`) is projected over ``budget`` bytes."""
    projection = project_build(build, grow=build.sizes[-1] >= PROJECT_FROM_LAYER)  # once growth means something
    if projection.own_bytes > budget:
        raise EnumerationTooLarge(
            f"the sequence graph at horizon {build.horizon} would need about {format_bytes(projection.own_bytes)} "
            f"of memory to build and evaluate (layer {build.t} of {build.decisions - 1} has {build.sizes[-1]:,} "
            f"nodes, about {projection.total_nodes:,} in all, {format_bytes(projection.graph_bytes)} stored), over "
            f"the memory budget of {format_bytes(budget)} (max_memory); use a smaller horizon or memory, the "
            f"value-only pass (gradient=False), the sampled estimators, or raise max_memory (None lifts it)",
            estimate=projection.own_bytes,
            budget=budget,
        )


def leaf_layer(ops: StepOperators, beliefs, memory: np.ndarray, controller, A: int) -> GraphLayer:
    """The last decision: per (node, action) group, the sums over o of the leaf values (Prop. 4)."""
    return GraphLayer(**_leaf_fields(ops, beliefs, memory, controller, A))


def _leaf_fields(ops: StepOperators, beliefs, memory: np.ndarray, controller, A: int) -> dict:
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
    fields = dict(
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


def load_graph(path: str | Path, product: ProductPOMDP, controller: FiniteStateController) -> SequenceGraph:
    """Read a graph written by :meth:`SequenceGraph.save` for ``product`` and ``controller``; refused
    (:class:`~exact.errors.InvalidArgument`, naming what differs) when it was compiled for another product,
    controller memory, horizon or convention."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {name: data[name] for name in data.files if name != "meta"}
    except (OSError, ValueError, KeyError) as err:
        raise InvalidArgument(f"{path}: not a saved sequence graph ({err})") from None
    if meta.get("format") not in _READ_FORMATS:
        raise InvalidArgument(f"{path}: format {meta.get('format')!r}, expected {GRAPH_FORMAT!r}")
    saved = meta["fingerprint"]
    horizon = int(saved["horizon"])
    controller_action_indices(product, controller)
    here = fingerprint(product, controller, horizon)
    differ = [name for name in here if here[name] != saved.get(name)]
    if differ:
        raise InvalidArgument(
            f"{path}: the graph was compiled for another problem: its {', '.join(differ)} "
            f"differ{'s' if len(differ) == 1 else ''} from the given "
            f"product and controller's"
        )
    layers = []
    for t in range(int(meta["decisions"])):
        prefix = f"layer{t}/"
        layers.append(GraphLayer.from_arrays({k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)}))
    counts = arrays["node_sequences"]
    if counts.dtype.kind == "U":
        counts = np.array([int(c) for c in counts.tolist()], dtype=object)
    return SequenceGraph(product, controller, horizon, layers, counts, here)


__all__ = [
    "BuildProjection",
    "DEFAULT_MAX_NODES",
    "GRAPH_FORMAT",
    "GraphLayer",
    "Projection",
    "MERGE_TOLERANCE",
    "SequenceGraph",
    "compile_graph",
    "check_node_budget",
    "fingerprint",
    "load_graph",
    "log_total_nodes",
    "memory_budget",
    "merge_keys",
    "structure_weights",
]
