"""Certified intervals beyond the exact reach: H(C | Y) between two bounds, P(W_T = 1) and P(C = c) exact.

The sequence graph (:mod:`exact.engines.graph.compiled`) is built layer by layer, but at most N nodes a layer are kept; the others
are *cut*. A cut node r of decision t is a set of prefixes y_{0:t-1} with one (memory, belief) (x_r, b_r) and
probability p_r. Grouping the sequences y by their prefix,

    H(C | Y) = sum_{kept leaves y} P(y) H(C | y) + sum_{cut r} p_r H(C | Y, r),

    L_r <= H(C | Y, r) <= U_r = H(C | r)         (conditioning on the later observations cannot raise the entropy)

so [exact part + sum p_r L_r, exact part + sum p_r U_r] contains H(C | Y). The linear quantities are exact: P(W_T =
1), P(C = c) and the class distribution behind U_r follow from b_r by pushing it through the closed-loop chain on
(memory, state) without branching on observations (:func:`closed_loop_reads`):

    Phi_t[x, v, j] = sum_a psi(a|x) sum_o E(o|v,a) sum_v' Delta(v'|v,a) Phi_{t+1}[update(x, o), v', j],

    Phi_last[x, v, j] = sum_a psi(a|x) (Delta^a m_j)(v)   (transition-last),   m_j(v)   (observe-last),

with m_j the masks of the secret's classes and of F; then P(C = c | r) = b_r . Phi_t[x_r, :, c], P(W_T = 1 | r) =
b_r . Phi_t[x_r, :, k].

The lower term L_r (a better one than 0 where one exists):

- an initial-state secret (C = the class of s_0, :func:`exact.model.product.build_product`'s ``initial_classes``), whose
  product states v = (c, z) move and emit alike for every class c: given the lump z_t = (s, q) at the cut the
  future observations do not depend on C, so H(C | Y, r) >= H(C | r, z_t) = H(b_r) - H(lump marginal of b_r),
  independent of theta;
- a secret read on the state at the end: H(C | Y, r) >= H(C | Y, r, v_{T-1}), and given v_{T-1} (with the actions
  and the last observation in Y) only the last step is left: a term linear in b_r, pushed back through the same
  recursion as Phi (the column ``ell``).

Merging cut prefixes keeps validity by concavity (one prefix set of equal belief is one cut node here), and keeping
more only narrows the interval: a kept node's children refine its prefix (the upper terms fall, the lower rise).

Which nodes to keep. The *width* rule keeps, in each layer, the candidates of largest p_r (U_r - L_r) (what cutting
them would add to the width, at the theta of the compile); the *mass* rule the heaviest. To make the width of the
interval never grow with N, the kept sets are nested: the build runs every level g of :data:`NESTED_SERIES` below N
at once, level g keeping its own nodes of the level below plus the best of its other candidates (children of its
own kept nodes), up to g; the graph is that of the largest level g* <= N. The kept set of each level is then a
function of g alone, and K(g) contains K(g') for g >= g'. When N is at least every layer's size nothing is cut and
the interval is the exact value. The last decision is never cut: its nodes keep only their leaf sums.

With the cut set fixed at compile time the bounds are valid at every theta (a cut is a cut, and the beliefs do not
depend on theta): :meth:`BoundedGraph.evaluate` gives the interval at any theta, and the gradient of the upper
bound of H - alpha P (the masses through the kept graph, by Lemma 1, and Phi, by the adjoint of its recursion).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.special import entr

from ..._validation import whole_number
from ...errors import EnumerationTooLarge, InvalidArgument
from ...model.controllers import FiniteStateController
from ...model.product import ProductPOMDP
from ...model.time import TimeConvention, product_convention
from ..graph.compiled import (
    GraphLayer,
    format_bytes,
    group_edges,
    index_dtype,
    leaf_layer,
    memory_budget,
    resident_bytes,
    structure_weights,
    transpose_times,
)
from ..graph.merge import MERGE_TOLERANCE, MergeTable, RowStore
from ..operators import (
    StepOperators,
    categorical_entropy_nats,
    check_engine_arguments,
    mean_support,
    normalise_rows,
    take_rows,
)
from ..result import LN2, ResultFields

#: One decade of the nested levels (times 10^k): the kept sets of the levels are nested (module docstring).
NESTED_SERIES = (1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0)
#: The rules that choose the nodes to keep.
CUT_RULES = ("width", "mass")
DEFAULT_CUT_RULE = "width"
#: Scores that agree to this relative precision tie, and ties are broken by the nodes' contents, so that two builds
#: whose sums differ in the last bits choose the same nodes.
_SCORE_PRECISION = 1e-9
_HASH_SEED = 20261222
#: Peak bytes of one layer's build per belief entry of a child (the distinct children's rows, their terms and
#: content hashes, the kept and cut copies; the children are made and merged in chunks of parents: peak RSS less
#: the process's own at the start and the stored graph, on the grid at T = 9..15, N = 20,000..80,000: 27-32).
BUILD_ENTRY_BYTES = 32
#: Bytes of children a chunk of parents makes at once (:func:`_expand`).
EXPAND_CHUNK_BYTES = 32 * 2**20
#: The default and the largest ``lower_depth`` of :func:`compile_bounded`.
DEFAULT_LOWER_DEPTH = 2
MAX_LOWER_DEPTH = 4
#: The memory budget is projected once a layer has this many parents (its fan-out then means something).
PROJECT_FROM_PARENTS = 1000
#: The first N of :func:`bound_to_width` unless given.
DEFAULT_START_BOUND = 1000


def nested_levels(bound: int) -> list[int]:
    """The levels 1, 2, 3, 4, 5, 6, 8, 10, 12, 15, 20, 25, ... (:data:`NESTED_SERIES` times powers of 10, as whole
    numbers) up to ``bound``; the last is the number of nodes a layer a bound of ``bound`` keeps."""
    levels: set[int] = set()
    scale = 1
    while scale <= bound:
        levels.update(int(math.floor(s * scale)) for s in NESTED_SERIES if s * scale <= bound)
        scale *= 10
    return sorted(levels)


def initial_secret_lumps(product: ProductPOMDP) -> np.ndarray | None:
    """The lump z(v) = the (model state, DFA state) origin of each product state when the secret is an initial-state
    one whose classes move and emit alike (module docstring), else None: every state of a lump is in another class,
    the transitions never change the class, emit alike and move alike lump to lump."""
    partition = product.partition
    origin = product.origin
    if partition is None or not origin or any(o is None for o in origin):
        return None
    keys: dict = {}
    lump = np.array([keys.setdefault(o, len(keys)) for o in origin], dtype=np.intp)
    if len(keys) == product.n_states:
        return None  # no lump holds two classes: the bound is 0 anyway
    cls = partition.class_of
    if len(set(zip(lump.tolist(), cls.tolist()))) != product.n_states:
        return None
    n_lumps = len(keys)
    to_lump = sp.csr_array(
        (np.ones(product.n_states), (np.arange(product.n_states), lump)), shape=(product.n_states, n_lumps)
    )
    first = np.zeros(n_lumps, dtype=np.intp)
    first[lump[::-1]] = np.arange(product.n_states)[::-1]
    for a in range(product.n_actions):
        if not np.allclose(product.emission[a], product.emission[a][first[lump]], rtol=0, atol=1e-15):
            return None
        m = sp.csr_array(product.transition[a])
        rows, cols = m.nonzero()
        if np.any(cls[rows] != cls[cols]):
            return None
        moved = (m @ to_lump).toarray()
        if not np.allclose(moved, moved[first[lump]], rtol=0, atol=1e-15):
            return None
    return lump


def _entropy_rows(rows) -> np.ndarray:
    """-sum_v b(v) log b(v) per row of a dense or CSR batch of normalised rows (nats; 0 log 0 = 0)."""
    if sp.issparse(rows):
        return np.bincount(
            np.repeat(np.arange(rows.shape[0]), np.diff(rows.indptr)), weights=entr(rows.data), minlength=rows.shape[0]
        )
    return entr(rows).sum(axis=1)


def _times(rows, matrix) -> np.ndarray:
    """rows @ matrix as a dense array, for dense or CSR rows and a dense or CSR matrix."""
    out = rows @ matrix
    return out.toarray() if sp.issparse(out) else np.asarray(out)


def lump_matrix(lumps: np.ndarray | None) -> sp.csr_array | None:
    """The (states x lumps) incidence of :func:`initial_secret_lumps`' lumps (None for None)."""
    if lumps is None:
        return None
    return sp.csr_array((np.ones(len(lumps)), (np.arange(len(lumps)), lumps)), shape=(len(lumps), int(lumps.max()) + 1))


class ClosedLoopReads:
    """Phi_t (classes and F, per (memory, state)) and the end-secret lower terms ``ell_t`` of one theta (module
    docstring): ``phi[t]`` has shape (memory, states, k + 1); ``ell[t]`` (memory, states, depths): column i is
    H(C | Y_{s:}, v_s = v, x_s = x) of the sub-problem from decision s = decisions - ``depths[i]`` (the last
    ``depths[i]`` decisions, from one state), pushed back to t < s by the same recursion, and 0 for t > s: each is a
    valid lower term, per unit mass, of a node cut at t.

    Built by :meth:`BoundedGraph.reads`; :meth:`psi_weights` is the adjoint of Phi's recursion: the weights on
    grad log psi(a|x) of a linear functional of the Phi's."""

    def __init__(
        self,
        ops: StepOperators,
        psi: np.ndarray,
        masks: np.ndarray,
        depths: tuple[int, ...],
        sub_operators: StepOperators | None = None,
    ):
        self.ops, self.psi = ops, psi
        D, conv = ops.decisions, ops.convention
        M, N, J = psi.shape[0], ops.N, masks.shape[0]
        self.update = ops.update
        self.emission = ops.emission  # (A_product, N, O)
        self.moved = [self._transition(i) @ masks.T for i in range(len(ops.act))]  # (N, J) per controller action
        last_moves = conv.moves(D - 1, D)
        phi = [None] * D
        phi[D - 1] = (
            np.einsum("xa,avj->xvj", psi, np.stack(self.moved))
            if last_moves
            else np.broadcast_to(masks.T[None], (M, N, J)).copy()
        )
        starts = {D - d: i for i, d in enumerate(depths) if D - d >= 1}
        ell = [np.zeros((M, N, len(depths))) for _ in range(D)]
        if D - 1 in starts:
            ell[D - 1][:, :, starts[D - 1]] = subproblem_entropies(sub_operators, D - 1, M)
        for t in range(D - 2, -1, -1):
            phi[t] = self.step(phi[t + 1])
            if depths:
                ell[t] = self.step(ell[t + 1])
            if t in starts:
                ell[t][:, :, starts[t]] = subproblem_entropies(sub_operators, t, M)
        self.phi, self.ell = phi, ell

    def _transition(self, i: int) -> sp.csr_array:
        return self.ops.transition_rows[self.ops.act[i]]

    def step(self, nxt: np.ndarray) -> np.ndarray:
        """One decision of the recursion: out[x, v, j] = sum_a psi(a|x) sum_o E(o|v,a) (Delta^a nxt[update(x,o)])[v, j]
        for ``nxt`` of shape (memory, states, columns)."""
        M, N, J = nxt.shape
        flat = np.ascontiguousarray(nxt.transpose(1, 0, 2)).reshape(N, M * J)
        out = np.zeros((M, N, J))
        for i, a in enumerate(self.ops.act):
            moved = (self._transition(i) @ flat).reshape(N, M, J)
            acc = np.zeros((N, M, J))
            for o in range(self.ops.O):
                e = self.emission[a, :, o]
                if not e.any():
                    continue
                acc += e[:, None, None] * moved[:, self.update[:, o], :]
            out += self.psi[:, i][:, None, None] * acc.transpose(1, 0, 2)
        return out

    def step_adjoint(self, adjoint: np.ndarray, nxt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The adjoint of :meth:`step` at ``nxt``: for G = d f / d out (shape of out), returns (d f / d nxt,
        d f / d psi)."""
        M, N, J = nxt.shape
        flat = np.ascontiguousarray(nxt.transpose(1, 0, 2)).reshape(N, M * J)
        g = adjoint.transpose(1, 0, 2)  # (N, M, J)
        d_psi = np.zeros_like(self.psi)
        d_next = np.zeros((N, M, J))
        for i, a in enumerate(self.ops.act):
            T = self._transition(i)
            moved = (T @ flat).reshape(N, M, J)
            weighted = self.psi[:, i][None, :, None] * g  # (N, M, J)
            back = np.zeros((N, M, J))
            for o in range(self.ops.O):
                e = self.emission[a, :, o]
                if not e.any():
                    continue
                d_psi[:, i] += np.einsum("vxj,vxj->x", g, e[:, None, None] * moved[:, self.update[:, o], :])
                _scatter_memory(back, self.update[:, o], e[:, None, None] * weighted)  # d / d moved[:, x', :]
            d_next += (T.T @ back.reshape(N, M * J)).reshape(N, M, J)
        return d_next.transpose(1, 0, 2), d_psi

    def psi_weights(self, adjoints: list[np.ndarray | None]) -> np.ndarray:
        """d f / d psi(a|x) * psi(a|x) for f = sum_t sum adjoints[t] * phi[t] (``adjoints[t]`` None for 0): the
        weights on grad log psi of the linear functional (reverse pass through the recursion)."""
        D = len(self.phi)
        d_psi = np.zeros_like(self.psi)
        carry = None
        for t in range(D - 1):
            g = adjoints[t] if carry is None else (carry if adjoints[t] is None else carry + adjoints[t])
            if g is None:
                carry = None
                continue
            carry, dp = self.step_adjoint(g, self.phi[t + 1])
            d_psi += dp
        g = adjoints[D - 1] if carry is None else (carry if adjoints[D - 1] is None else carry + adjoints[D - 1])
        if g is not None and self.ops.convention.moves(D - 1, D):
            d_psi += np.einsum("xvj,avj->xa", g, np.stack(self.moved))
        return d_psi * self.psi


def subproblem_entropies(ops: StepOperators, start: int, n_memory: int, chunk_rows: int = 50_000) -> np.ndarray:
    """h[x, v] = H(C | Y_{start:}, v_start = v, x_start = x): the exact entropy of the last decisions from one state
    and memory, by the tree of their sequences (``ops`` weighs the actions by psi, as the tree engine's; roots in
    chunks of about ``chunk_rows`` rows of the deepest layer)."""
    N, D = ops.N, ops.decisions
    roots = n_memory * N
    per_root = (len(ops.act) * ops.O) ** max(D - 1 - start, 0)
    step = max(1, chunk_rows // per_root)
    out = np.zeros(roots)
    for lo in range(0, roots, step):
        index = np.arange(lo, min(roots, lo + step))
        alpha = np.zeros((len(index), N))
        alpha[np.arange(len(index)), index % N] = 1.0
        memory, root = index // N, np.arange(len(index))
        for t in range(start, D - 1):
            parent, _, obs, alpha = ops.children(alpha, memory, t)
            memory, root = ops.update[memory[parent], obs], root[parent]
        leaf = ops.leaf_edges(alpha, memory)
        out[index] = np.bincount(root[leaf["parent"]], weights=leaf["entropy"], minlength=len(index))
    return out.reshape(n_memory, N)


def _scatter_memory(out: np.ndarray, target: np.ndarray, values: np.ndarray) -> None:
    """out[:, target[x], :] += values[:, x, :] for every x (targets may repeat)."""
    order = np.argsort(target, kind="stable")
    sorted_t = target[order]
    starts = np.flatnonzero(np.r_[True, sorted_t[1:] != sorted_t[:-1]])
    sums = np.add.reduceat(values[:, order, :], starts, axis=1)
    out[:, sorted_t[starts], :] += sums


def _content_hash(memory: np.ndarray, rows) -> np.ndarray:
    """A hash of each node's memory and belief rounded to the merge grid: the tie-break of the cut rule (a function
    of the node's contents, not of its number)."""
    weights = np.random.default_rng(_HASH_SEED).random(rows.shape[1] + 1) + 0.5
    if sp.issparse(rows):
        grid = np.rint(rows.data / MERGE_TOLERANCE)
        out = np.bincount(
            np.repeat(np.arange(rows.shape[0]), np.diff(rows.indptr)),
            weights=grid * weights[rows.indices],
            minlength=rows.shape[0],
        )
    else:
        out = np.rint(rows / MERGE_TOLERANCE) @ weights[:-1]
    return out + memory * weights[-1]


@dataclass(frozen=True, eq=False)
class CutLayer:
    """The cut nodes of one decision t >= 1: ``transition`` (the kept groups of decision t-1 x the cut nodes,
    entries q, as a layer's ``transition``), their ``memory``, and either their ``beliefs`` (normalised rows, dense
    or CSR: the terms are recomputed at each theta) or, when no term depends on theta, their per-unit ``upper``,
    ``lower`` (nats) and ``classes`` (P(C = c | r))."""

    transition: sp.csr_array
    memory: np.ndarray
    beliefs: np.ndarray | sp.csr_array | None = None
    upper: np.ndarray | None = None
    lower: np.ndarray | None = None
    classes: np.ndarray | None = None

    @property
    def n_nodes(self) -> int:
        return len(self.memory)

    @property
    def nbytes(self) -> int:
        parts = [self.transition.data, self.transition.indices, self.transition.indptr, self.memory]
        if self.beliefs is not None:
            parts += (
                [self.beliefs.data, self.beliefs.indices, self.beliefs.indptr]
                if sp.issparse(self.beliefs)
                else [self.beliefs]
            )
        parts += [a for a in (self.upper, self.lower, self.classes) if a is not None]
        return sum(a.nbytes for a in parts)


@dataclass(frozen=True)
class BoundedEvaluation(ResultFields[float]):
    """A certified interval for H(C | Y) and exact linear quantities at one theta (module docstring).

    ``entropy_nats_lower`` <= H(C | Y) <= ``entropy_nats_upper``; ``success_probability`` = P(W_T = 1),
    ``secret_probability`` = P(C = class 0) (P(Z_T = 1) for the bit), ``class_probabilities`` = P(C = c), all exact
    to float rounding; ``residual_mass`` = the probability of the cut prefixes, ``residual_entropy_nats`` = sum_r
    p_r H(C | r), what they add to the upper bound (the width a lower term of 0 would give); ``exact`` = nothing was
    cut (then lower = upper = the exact value); ``bound`` = the N asked for, ``kept_per_layer`` = the nested level used
    (:func:`nested_levels`), ``nodes`` the kept nodes, ``cut_nodes`` the cut ones; ``entropy_gradient_nats_upper``
    and ``success_gradient``: the gradients of the upper bound and of P (None when not asked for)."""

    entropy_nats_lower: float
    entropy_nats_upper: float
    residual_mass: float
    total_probability: float
    bound: int
    kept_per_layer: int
    nodes: int
    cut_nodes: int
    exact: bool
    rule: str
    residual_entropy_nats: float = 0.0
    entropy_gradient_nats_upper: np.ndarray | None = field(default=None, repr=False)
    success_gradient: np.ndarray | None = field(default=None, repr=False)

    @property
    def entropy_bits_lower(self) -> float:
        return self.entropy_nats_lower / LN2

    @property
    def entropy_bits_upper(self) -> float:
        return self.entropy_nats_upper / LN2

    def _unit(self, nats: float) -> float:
        return nats / LN2 if self.entropy_unit == "bits" else nats

    @property
    def entropy_lower(self) -> float:
        """The lower bound in ``entropy_unit``."""
        return self._unit(self.entropy_nats_lower)

    @property
    def entropy_upper(self) -> float:
        return self._unit(self.entropy_nats_upper)

    @property
    def width(self) -> float:
        """upper - lower in ``entropy_unit``."""
        return self.entropy_upper - self.entropy_lower

    @property
    def objective_lower(self) -> float:
        """H - alpha P with H at its lower bound (P exact)."""
        return self.entropy_lower - self.alpha * self.success_probability

    @property
    def objective_upper(self) -> float:
        return self.entropy_upper - self.alpha * self.success_probability

    @property
    def objective_gradient_upper(self) -> np.ndarray | None:
        """grad (upper H - alpha P), H in ``entropy_unit``, where the gradients were computed."""
        if self.entropy_gradient_nats_upper is None:
            return None
        scale = 1 / LN2 if self.entropy_unit == "bits" else 1.0
        return self.entropy_gradient_nats_upper * scale - self.alpha * self.success_gradient

    def to_dict(self) -> dict:
        """Plain JSON-ready dict."""
        out = {
            "entropy_bits_lower": self.entropy_bits_lower,
            "entropy_bits_upper": self.entropy_bits_upper,
            "entropy_nats_lower": self.entropy_nats_lower,
            "entropy_nats_upper": self.entropy_nats_upper,
            "width": self.width,
            "objective_lower": self.objective_lower,
            "objective_upper": self.objective_upper,
            "success_probability": self.success_probability,
            "secret_probability": self.secret_probability,
            "class_probabilities": dict(zip(self.class_names, self.class_probabilities)),
            "residual_mass": self.residual_mass,
            "residual_entropy_nats": self.residual_entropy_nats,
            "total_probability": self.total_probability,
            "exact": self.exact,
            "bound": self.bound,
            "kept_per_layer": self.kept_per_layer,
            "nodes": self.nodes,
            "cut_nodes": self.cut_nodes,
            "rule": self.rule,
            "alpha": self.alpha,
            "entropy_unit": self.entropy_unit,
            "horizon": self.horizon,
            "convention": self.convention.value,
            "engine": "bounded",
        }
        if self.entropy_gradient_nats_upper is not None:
            out["objective_gradient_upper"] = self.objective_gradient_upper.tolist()
        return out


class BoundedGraph:
    """The kept layers (:class:`~exact.engines.graph.compiled.GraphLayer`, the last with its leaf sums) and the cut nodes
    (:class:`CutLayer`, one per decision 1..last-1) of a bounded build (:func:`compile_bounded`); evaluated at any
    theta by :meth:`evaluate`."""

    def __init__(
        self,
        product: ProductPOMDP,
        controller: FiniteStateController,
        horizon: int,
        layers: list[GraphLayer],
        cuts: list[CutLayer],
        *,
        bound: int,
        kept: int,
        rule: str,
        lumps: np.ndarray | None,
        ops: StepOperators,
        lower_depth: int = 0,
    ):
        self.product, self.controller, self.horizon = product, controller, int(horizon)
        self.convention = TimeConvention(product.convention)
        self.layers, self.cuts = layers, cuts
        self.bound, self.kept_per_layer, self.rule = bound, kept, rule
        self.lumps = lumps
        self.lower_depth = lower_depth
        self._ops = ops
        #: the build's projected peak resident bytes, the process's own at the start included (None when no layer
        #: had :data:`PROJECT_FROM_PARENTS` parents)
        self.projected_bytes: float | None = None
        partition = product.secret_classes
        self._masks = np.concatenate([partition.masks(), product.final[None, :]]).astype(float)  # (k + 1, N)
        self._class_masks = np.ascontiguousarray(self._masks[:-1].T)
        self._lump_matrix = lump_matrix(lumps)

    @property
    def nodes(self) -> int:
        return sum(layer.n_nodes for layer in self.layers)

    @property
    def cut_nodes(self) -> int:
        return sum(cut.n_nodes for cut in self.cuts)

    @property
    def exact(self) -> bool:
        """Whether nothing was cut (the interval is then the exact value)."""
        return self.cut_nodes == 0

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for layer in self.layers for a in layer.arrays().values()) + sum(
            cut.nbytes for cut in self.cuts
        )

    def __repr__(self) -> str:
        return (
            f"BoundedGraph(horizon={self.horizon}, convention={self.convention.value!r}, bound={self.bound:,}, "
            f"kept_per_layer={self.kept_per_layer:,}, nodes={self.nodes:,}, cut_nodes={self.cut_nodes:,})"
        )

    def reads(self, psi: np.ndarray) -> ClosedLoopReads:
        """Phi and ell at action probabilities ``psi``."""
        depths = () if self.lumps is not None else tuple(range(1, self.lower_depth + 1))
        sub = StepOperators(self.product, self.controller, psi, self.horizon, "dense") if depths else None
        return ClosedLoopReads(self._ops, psi, self._masks, depths, sub)

    def cut_terms(self, t: int, cut: CutLayer, reads: ClosedLoopReads | None) -> dict[str, np.ndarray]:
        """Per unit mass of each cut node of decision t: ``classes`` (n, k), ``success``, ``upper``, ``lower``."""
        return (
            unit_terms(cut.beliefs, cut.memory, t, reads, self._class_masks, self._lump_matrix)
            if cut.beliefs is not None
            else {"classes": cut.classes, "success": np.zeros(cut.n_nodes), "upper": cut.upper, "lower": cut.lower}
        )

    def evaluate(
        self, theta: np.ndarray, *, alpha: float = 1.0, entropy_unit: str = "bits", gradient: bool = False
    ) -> BoundedEvaluation:
        """The interval for H(C | Y), the exact P(W_T = 1) and P(C = c) at ``theta`` and, with ``gradient``, the
        gradients of the upper bound of H and of P (module docstring)."""
        check_engine_arguments(self.product, None, self.horizon, alpha, entropy_unit, "true")
        psi = self.controller.action_probabilities(theta)
        flat = psi.ravel()
        needs_reads = any(cut.beliefs is not None for cut in self.cuts) or gradient
        reads = self.reads(psi) if needs_reads and self.cuts and self.cut_nodes else None
        k = self.product.secret_classes.k
        lower = upper = 0.0
        success = 0.0
        classes = np.zeros(k)
        residual = 0.0
        mass = np.ones(1)
        group_masses, terms_all, cut_masses = [], [], []
        for t, (layer, cut) in enumerate(zip(self.layers[:-1], self.cuts)):
            M = layer.node_values(mass) * flat[layer.group_key]
            group_masses.append(M)
            if cut.n_nodes:
                m = transpose_times(cut.transition, M)
                terms = self.cut_terms(t + 1, cut, reads)
                lower += float(m @ terms["lower"])
                upper += float(m @ terms["upper"])
                success += float(m @ terms["success"])
                classes += m @ terms["classes"]
                residual += float(m.sum())
            else:
                m, terms = np.zeros(0), None
            cut_masses.append(m)
            terms_all.append(terms)
            mass = transpose_times(layer.transition, M)
        last = self.layers[-1]
        M = last.node_values(mass) * flat[last.group_key]
        group_masses.append(M)
        leaf, leaf_classes = last.leaf_totals(M)
        exact_h, success_leaf, total = float(leaf[0]), float(leaf[1]), float(leaf[3])
        classes += leaf_classes
        success += success_leaf
        total += residual
        grad_h = grad_p = None
        if gradient:
            grad_h, grad_p = self._gradients(theta, psi, group_masses, cut_masses, terms_all, reads)
        return BoundedEvaluation(
            entropy_nats_lower=exact_h + lower,
            entropy_nats_upper=exact_h + upper,
            success_probability=success,
            secret_probability=float(classes[0]),
            class_probabilities=tuple(classes.tolist()),
            class_names=self.product.secret_classes.names,
            residual_mass=residual,
            total_probability=total,
            horizon=self.horizon,
            convention=self.convention,
            bound=self.bound,
            kept_per_layer=self.kept_per_layer,
            nodes=self.nodes,
            cut_nodes=self.cut_nodes,
            exact=self.exact,
            rule=self.rule,
            residual_entropy_nats=upper,
            alpha=float(alpha),
            entropy_unit=entropy_unit,
            entropy_gradient_nats_upper=grad_h,
            success_gradient=grad_p,
        )

    def _gradients(self, theta, psi, group_masses, cut_masses, terms_all, reads) -> tuple[np.ndarray, np.ndarray]:
        """grad of the upper bound of H (nats) and of P(W_T = 1): Lemma 1 on the kept graph, whose cut children
        carry their per-unit (upper, success), plus the adjoint of Phi for the cut terms' own dependence on theta."""
        flat = psi.ravel()
        K = flat.size
        last = self.layers[-1]
        tables = np.zeros((K, 2))
        leaf_values = last.leaf  # (q H nats, P(W_T = 1)) per group
        np.add.at(tables, last.group_key, group_masses[-1][:, None] * leaf_values)
        psi_last = flat[last.group_key]
        to_go = np.zeros((last.n_nodes, 2))
        np.add.at(to_go, last.group_node, psi_last[:, None] * leaf_values)
        for t in range(len(self.layers) - 2, -1, -1):
            layer, cut, terms = self.layers[t], self.cuts[t], terms_all[t]
            S = np.asarray(layer.transition @ to_go)
            if cut.n_nodes:
                S = S + np.asarray(cut.transition @ np.column_stack([terms["upper"], terms["success"]]))
            np.add.at(tables, layer.group_key, group_masses[t][:, None] * S)
            to_go = np.zeros((layer.n_nodes, 2))
            np.add.at(to_go, layer.group_node, flat[layer.group_key][:, None] * S)
        weights_h = tables[:, 0].reshape(psi.shape)
        weights_p = tables[:, 1].reshape(psi.shape)
        if reads is not None and any(cut.beliefs is not None and cut.n_nodes for cut in self.cuts):
            adj_h, adj_p = self._read_adjoints(cut_masses, terms_all, reads)
            weights_h = weights_h + reads.psi_weights(adj_h)
            weights_p = weights_p + reads.psi_weights(adj_p)
        if hasattr(self.controller, "score_gradients"):
            return tuple(self.controller.score_gradients(theta, [weights_h, weights_p], psi=psi))
        return self.controller.score_gradient(theta, weights_h), self.controller.score_gradient(theta, weights_p)

    def _read_adjoints(self, cut_masses, terms_all, reads) -> tuple[list, list]:
        """d(sum_r m_r U_r) / d Phi_t and d(sum_r m_r w_r) / d Phi_t per decision (None where nothing is cut)."""
        D = len(self.layers)
        M, N = reads.psi.shape[0], self.product.n_states
        k = self.product.secret_classes.k
        adj_h: list = [None] * D
        adj_p: list = [None] * D
        for t, (cut, m, terms) in enumerate(zip(self.cuts, cut_masses, terms_all)):
            if not cut.n_nodes or cut.beliefs is None:
                continue
            J = k + 1
            g = np.zeros((cut.n_nodes, J))
            p = terms["classes"]
            if self._lump_matrix is None:
                with np.errstate(divide="ignore"):
                    g[:, :k] = np.where(p > 0, -np.log(np.where(p > 0, p, 1.0)) - 1.0, 0.0)
            g *= m[:, None]
            gp = np.zeros((cut.n_nodes, J))
            gp[:, k] = m
            ah, ap = np.zeros((M, N, J)), np.zeros((M, N, J))
            for x in np.unique(cut.memory):
                rows = np.flatnonzero(cut.memory == x)
                B = cut.beliefs[rows] if not sp.issparse(cut.beliefs) else take_rows(cut.beliefs, rows)
                ah[x] = np.asarray(B.T @ g[rows])
                ap[x] = np.asarray(B.T @ gp[rows])
            adj_h[t + 1], adj_p[t + 1] = ah, ap
        return adj_h, adj_p


def unit_terms(
    beliefs,
    memory: np.ndarray,
    t: int,
    reads: ClosedLoopReads | None,
    class_masks: np.ndarray,
    lump_matrix: sp.csr_array | None,
) -> dict[str, np.ndarray]:
    """Per unit mass of nodes (normalised ``beliefs`` rows, dense or CSR, and ``memory``) of decision t: the class
    distribution at the end ``classes``, P(W_T = 1 | r) ``success``, and the terms ``upper`` = H(C | r) and
    ``lower`` (nats; module docstring). ``class_masks`` (states, k); ``lump_matrix`` (states x lumps) for an
    initial-state secret, whose classes never change (then ``reads`` may be None: no term depends on theta but
    P(W_T = 1 | r), which is then 0)."""
    n, k = beliefs.shape[0], class_masks.shape[1]
    classes = np.zeros((n, k))
    success = np.zeros(n)
    lower = np.zeros(n)
    if reads is not None:
        phi, ell = reads.phi[t], reads.ell[t]
        for x in np.unique(memory):
            rows = np.flatnonzero(memory == x)
            B = take_rows(beliefs, rows) if sp.issparse(beliefs) else beliefs[rows]
            values = _times(B, np.concatenate([phi[x], ell[x]], axis=1))
            classes[rows] = values[:, :k]
            success[rows] = values[:, k]
            if values.shape[1] > k + 1:
                lower[rows] = np.maximum(values[:, k + 1 :].max(axis=1), 0.0)
    if lump_matrix is not None:
        classes = _times(beliefs, class_masks)
        lower = np.maximum(_entropy_rows(beliefs) - categorical_entropy_nats(_times(beliefs, lump_matrix)), 0.0)
    upper = categorical_entropy_nats(classes)
    return {"classes": classes, "success": success, "upper": upper, "lower": np.minimum(lower, upper)}


def _columns(matrix: sp.csr_array, keep: np.ndarray, new_index: np.ndarray, n: int) -> tuple[sp.csr_array, np.ndarray]:
    """The entries of ``matrix`` in the columns where ``keep``, renumbered by ``new_index`` (``n`` columns), and the
    positions of those entries in ``matrix.data``."""
    entries = np.flatnonzero(keep[matrix.indices])
    rows = np.repeat(np.arange(matrix.shape[0]), np.diff(matrix.indptr))[entries]
    indptr = np.zeros(matrix.shape[0] + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=matrix.shape[0]), out=indptr[1:])
    itype = index_dtype(max(n, len(entries)))
    out = sp.csr_array(
        (matrix.data[entries], new_index[matrix.indices[entries]].astype(itype), indptr.astype(itype)),
        shape=(matrix.shape[0], n),
    )
    return out, entries


def _choose(score: np.ndarray, content: np.ndarray, slots: int) -> np.ndarray:
    """The positions of the ``slots`` largest scores, ties (to :data:`_SCORE_PRECISION` relative) broken by the
    smaller content hash."""
    if slots <= 0:
        return np.zeros(0, dtype=np.intp)
    if slots >= len(score):
        return np.arange(len(score))
    with np.errstate(divide="ignore"):
        rounded = np.where(score > 0, np.rint(np.log(np.where(score > 0, score, 1.0)) / _SCORE_PRECISION), -np.inf)
    threshold = np.partition(rounded, len(rounded) - slots)[len(rounded) - slots]
    above = np.flatnonzero(rounded > threshold)
    tied = np.flatnonzero(rounded == threshold)
    tied = tied[np.argsort(content[tied], kind="stable")][: slots - len(above)]
    return np.concatenate([above, tied])


def _rows(rows, index: np.ndarray):
    return take_rows(rows, index) if sp.issparse(rows) else rows[index]


def compile_bounded(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    bound: int,
    *,
    theta: np.ndarray | None = None,
    rule: str = DEFAULT_CUT_RULE,
    beliefs: str = "auto",
    max_memory: int | str | None = "auto",
    progress: Callable[[int, int], None] | None = None,
    lower_depth: int = DEFAULT_LOWER_DEPTH,
) -> BoundedGraph:
    """The bounded sequence graph of ``product`` under ``controller``'s memory at ``horizon``: at most ``bound``
    nodes a layer kept (the nested level :func:`nested_levels` gives, or all when every layer fits in ``bound``),
    chosen by ``rule`` (:data:`CUT_RULES`) at ``theta`` (default 0); the others cut (module docstring).

    Parameters
    ----------
    product, controller, horizon
        The problem, as for :func:`exact.engines.graph.compiled.compile_graph` (the product's own convention).
    bound
        N, the most nodes a layer keeps (a whole number >= 1).
    theta
        The parameters whose masses choose the cut (the interval is valid at every theta).
    rule
        ``"width"``: keep the largest p_r (U_r - L_r); ``"mass"``: keep the heaviest.
    beliefs
        The representation of the belief rows (:class:`~exact.engines.operators.StepOperators`).
    max_memory
        Bytes (``"auto"``: half the memory available; None: no budget): the build is refused
        (:class:`~exact.errors.EnumerationTooLarge`) when its projected peak is over it.
    progress
        Called as ``progress(layer, kept nodes)`` after each layer.
    lower_depth
        For a secret read at the end: the lower terms condition on the state d = 1..``lower_depth`` decisions
        before the end and solve those last decisions exactly from each (memory, state) (0: the lower term is 0;
        at most :data:`MAX_LOWER_DEPTH`). An initial-state secret's lower term is its own (module docstring).

    Returns
    -------
    BoundedGraph

    Raises
    ------
    InvalidArgument
        A bound that is not a whole number >= 1, an unknown rule, or a controller on the product's states.
    EnumerationTooLarge
        The build would not fit in ``max_memory``.

    Examples
    --------
    >>> from exact.examples import load_example
    >>> problem = load_example("uav-ground-robot")
    >>> controller = problem.controller(2)
    >>> graph = compile_bounded(problem.product, controller, 6, 50)
    >>> ev = graph.evaluate(controller.zero_parameters())
    >>> ev.entropy_bits_lower <= ev.entropy_bits_upper
    True
    """
    product_convention(product).check_horizon(horizon)
    whole_number(bound, "bound", least=1)
    if rule not in CUT_RULES:
        raise InvalidArgument(f"rule must be one of {', '.join(map(repr, CUT_RULES))}; got {rule!r}")
    theta = controller.zero_parameters() if theta is None else theta
    psi = controller.action_probabilities(theta)
    budget = memory_budget(max_memory)
    levels = nested_levels(int(bound))
    whole_number(lower_depth, "lower_depth", least=0, most=MAX_LOWER_DEPTH)
    graph = _build(
        product, controller, horizon, psi, levels, int(bound), rule, beliefs, budget, progress, False, lower_depth
    )
    if not graph.exact and levels[-1] < bound:  # every layer may still fit in the bound itself
        full = _build(
            product, controller, horizon, psi, [int(bound)], int(bound), rule, beliefs, budget, None, True, lower_depth
        )
        if full is not None:
            graph = full
    return graph


def _build(product, controller, horizon, psi, levels, bound, rule, beliefs, budget, progress, whole, lower_depth):
    """One bounded build over the nested ``levels`` (module docstring); with ``whole``, None as soon as a layer
    would need a cut."""
    structure = structure_weights(controller)
    ops = StepOperators(product, controller, structure, horizon, beliefs)
    A = len(controller.actions)
    lumps = initial_secret_lumps(product)
    lumps_matrix = lump_matrix(lumps)
    masks = np.concatenate([product.secret_classes.masks(), product.final[None, :]]).astype(float)
    class_masks = np.ascontiguousarray(masks[:-1].T)
    theta_free = lumps is not None and not product.final.any()
    partial = BoundedGraph(
        product,
        controller,
        horizon,
        [],
        [],
        bound=bound,
        kept=bound,
        rule=rule,
        lumps=lumps,
        ops=ops,
        lower_depth=lower_depth,
    )
    reads = None if theta_free else partial.reads(psi)
    flat = psi.ravel()
    L = len(levels)
    belief_rows, memory = product.initial[None, :].copy(), np.array([controller.initial_memory])
    level_mass = [np.ones(1) for _ in levels]  # per level: masses of the nodes of that level or below, in order
    level_count = [1] * L
    layers: list[GraphLayer] = []
    cuts: list[CutLayer] = []
    stored = 0
    projection = None
    resident = resident_bytes()
    for t in range(ops.decisions - 1):
        parent, action, obs, q, key, cand_beliefs, cand_memory = _expand(ops, belief_rows, memory, t)
        n = len(cand_memory)
        order, group, starts, group_node, group_key, group_start = group_edges(parent, action, memory, len(memory), A)
        itype = index_dtype(max(n, len(order)))
        Q = sp.csr_array(
            (q[order], key[order].astype(itype), np.append(starts, len(order)).astype(itype)), shape=(len(starts), n)
        )
        observation = obs[order]
        entries_per_edge = cand_beliefs.nnz / max(n, 1) if sp.issparse(cand_beliefs) else float(product.n_states)
        parent_memory = memory
        last = t + 1 == ops.decisions - 1
        new_mass, new_count = None, None
        computed: dict = {}  # the candidates' per-unit terms, once a level has needed them
        if last:
            keep_order = np.arange(n)
        elif whole:
            if n > bound:
                return None
            keep_order = np.arange(n)
        else:
            keep_order, new_mass, new_count = _select_nested(
                levels,
                Q,
                group_node,
                group_key,
                group_start,
                level_mass,
                level_count,
                flat,
                rule,
                lambda: computed.setdefault(
                    "terms", unit_terms(cand_beliefs, cand_memory, t + 1, reads, class_masks, lumps_matrix)
                ),
                lambda: _content_hash(cand_memory, cand_beliefs),
            )
        is_kept = np.zeros(n, dtype=bool)
        is_kept[keep_order] = True
        new_index = np.zeros(n, dtype=np.int64)
        new_index[keep_order] = np.arange(len(keep_order))
        kept_matrix, kept_entries = _columns(Q, is_kept, new_index, len(keep_order))
        cut_index = np.flatnonzero(~is_kept)
        cut_number = np.zeros(n, dtype=np.int64)
        cut_number[cut_index] = np.arange(len(cut_index))
        cut_matrix, _ = _columns(Q, ~is_kept, cut_number, len(cut_index))
        layer = GraphLayer(
            memory=memory.astype(index_dtype(controller.n_memory)),
            group_node=group_node,
            group_key=group_key,
            group_start=group_start,
            transition=kept_matrix,
            edge_observation=observation[kept_entries].astype(index_dtype(product.n_observations)),
        )
        if theta_free:
            cut_terms = (
                {key: value[cut_index] for key, value in computed["terms"].items()}
                if "terms" in computed
                else unit_terms(
                    _rows(cand_beliefs, cut_index), cand_memory[cut_index], t + 1, None, class_masks, lumps_matrix
                )
            )
            cut = CutLayer(
                cut_matrix,
                cand_memory[cut_index],
                upper=cut_terms["upper"],
                lower=cut_terms["lower"],
                classes=cut_terms["classes"],
            )
        else:
            cut = CutLayer(cut_matrix, cand_memory[cut_index], beliefs=_rows(cand_beliefs, cut_index))
        layers.append(layer)
        cuts.append(cut)
        belief_rows, memory = _rows(cand_beliefs, keep_order), cand_memory[keep_order]
        if new_mass is not None:
            level_mass, level_count = new_mass, new_count
        if progress is not None:
            progress(t + 1, len(keep_order))
        stored += sum(a.nbytes for a in layer.arrays().values()) + cut.nbytes
        if not last and (len(parent_memory) >= PROJECT_FROM_PARENTS or (budget is not None and stored > budget)):
            cap = bound if whole else levels[-1]
            kept_so_far = sum(cut_layer.n_nodes for cut_layer in cuts) + sum(x.n_nodes for x in layers) + 1
            per_node = stored / kept_so_far  # stored bytes per node built (kept or cut)
            remaining = ops.decisions - 2 - t
            fan_out = len(order) / len(parent_memory)
            build = cap * fan_out * BUILD_ENTRY_BYTES * entries_per_edge  # the largest layer's children
            projected = resident + stored + per_node * cap * fan_out * remaining + build
            projection = max(projection or 0.0, projected)
            if budget is not None and projected > budget:
                raise EnumerationTooLarge(
                    f"the bounded graph at horizon {horizon} with {cap:,} nodes a layer would need about "
                    f"{format_bytes(projected)} (layer {t + 1} of {ops.decisions - 1}: {fan_out:.1f} children a "
                    f"node of {entries_per_edge:.0f} belief entries, {format_bytes(per_node)} stored a node), over "
                    f"the memory budget of {format_bytes(budget)} (max_memory); use a smaller bound or raise "
                    f"max_memory (None lifts it)",
                    estimate=projected,
                    budget=budget,
                )
    layers.append(leaf_layer(ops, belief_rows, memory, controller, A))
    kept_per_layer = bound if whole else levels[-1]
    graph = BoundedGraph(
        product,
        controller,
        horizon,
        layers,
        cuts,
        bound=bound,
        kept=kept_per_layer,
        rule=rule,
        lumps=lumps,
        ops=ops,
        lower_depth=lower_depth,
    )
    graph.projected_bytes = projection
    return graph


def _select_nested(levels, Q, group_node, group_key, group_start, level_mass, level_count, flat, rule, terms, content):
    """The kept candidates of one layer over the nested levels (module docstring): returns their order (by the
    level that keeps them, then by content hash) and, per level, their masses and count (of that level or below).
    ``terms`` and ``content`` are called once a level must choose."""
    n = Q.shape[1]
    L = len(levels)
    node_level = np.searchsorted(np.asarray(level_count), np.arange(level_count[-1]), side="right")
    edge_level = np.repeat(node_level[group_node], np.diff(Q.indptr))
    first_level = np.full(n, L, dtype=np.intp)
    np.minimum.at(first_level, Q.indices, edge_level)
    kept = np.zeros(n, dtype=bool)
    count = 0
    pieces: list[np.ndarray] = []
    new_mass, new_count = [], []
    worth = hashes = None
    for i, g in enumerate(levels):
        G = _groups(group_start, Q, level_count[i])
        m = transpose_times(
            _prefix(Q, group_start, level_count[i]), level_mass[i][group_node[:G]] * flat[group_key[:G]]
        )
        reached = first_level <= i
        eligible = np.flatnonzero(reached & ~kept)
        if hashes is None and len(eligible):
            hashes = content()
        if int(reached.sum()) <= g:
            chosen = eligible
        else:
            if worth is None:
                unit = terms()
                worth = unit["upper"] - unit["lower"] if rule == "width" else np.ones(n)
            chosen = eligible[_choose(m[eligible] * worth[eligible], hashes[eligible], g - count)]
        if len(chosen):
            chosen = chosen[np.argsort(hashes[chosen], kind="stable")]
            kept[chosen] = True
            pieces.append(chosen)
            count += len(chosen)
        keep_order = np.concatenate(pieces) if pieces else np.zeros(0, dtype=np.intp)
        new_mass.append(m[keep_order])
        new_count.append(count)
    return keep_order, new_mass, new_count


def _expand(ops: StepOperators, rows, memory: np.ndarray, t: int, chunk_bytes: float = EXPAND_CHUNK_BYTES):
    """Decision t's children of the nodes (``rows``, ``memory``), in chunks of parents, action after action, merged
    as they arrive (:class:`~exact.engines.graph.merge.MergeTable`: numbered by first occurrence in the order of the whole
    layer's edges, as :func:`~exact.engines.graph.merge.merge_keys` numbers them at once): the edges' parent, action,
    observation, q and child node, and the children's rows and memories."""
    n, A, O = len(memory), len(ops.act), ops.O
    sparse = ops.sparse_batch(n, mean_support(rows))
    row_bytes = 16 * max(mean_support(rows), 1.0) if sparse else 8 * ops.N
    per_chunk = max(1, int(chunk_bytes // (row_bytes * O)))
    table = MergeTable(ops.N, RowStore(ops.N, sparse))
    parts: list[tuple] = []
    for i in range(A):
        for lo in range(0, n, per_chunk):
            hi = min(n, lo + per_chunk)
            chunk = _rows(rows, np.arange(lo, hi))
            parent, _, obs, child = ops.children(chunk, memory[lo:hi], t, action=i, sparse=sparse)
            if not len(parent):
                continue
            q = normalise_rows(child)
            node, _ = table.add(ops.update[memory[lo:hi][parent], obs], child)
            parts.append((parent + lo, np.full(len(parent), i, dtype=np.intp), obs, q, node))
    parent, action, obs, q, node = (np.concatenate([p[j] for p in parts]) for j in range(5))
    return parent, action, obs, q, node, table.store.finish().all(), table.memory.finish()


def _groups(group_start: np.ndarray, Q: sp.csr_array, nodes: int) -> int:
    """The number of groups of the first ``nodes`` nodes (groups are sorted by node)."""
    return int(group_start[nodes]) if nodes < len(group_start) else Q.shape[0]


def _prefix(Q: sp.csr_array, group_start: np.ndarray, nodes: int) -> sp.csr_array:
    """The rows of ``Q`` of the groups of the first ``nodes`` nodes."""
    G = _groups(group_start, Q, nodes)
    if G == Q.shape[0]:
        return Q
    end = Q.indptr[G]
    return sp.csr_array((Q.data[:end], Q.indices[:end], Q.indptr[: G + 1]), shape=(G, Q.shape[1]))


@dataclass(frozen=True)
class WidthSearch:
    """What :func:`bound_to_width` found: the last ``evaluation``, every try as ``steps`` (dicts of ``bound``,
    ``width``, ``nodes``, ``seconds``: CPU seconds of that try), whether the ``width`` asked for was ``reached``,
    and ``stopped``: why the search ended otherwise (the memory budget's refusal, or the largest bound)."""

    evaluation: BoundedEvaluation
    steps: tuple[dict, ...]
    reached: bool
    stopped: str = ""


def bound_to_width(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: np.ndarray,
    horizon: int,
    width: float,
    *,
    start: int = DEFAULT_START_BOUND,
    max_bound: int | None = None,
    rule: str = DEFAULT_CUT_RULE,
    alpha: float = 1.0,
    entropy_unit: str = "bits",
    max_memory: int | str | None = "auto",
    report: Callable[[dict], None] | None = None,
) -> WidthSearch:
    """Grow N (``start``, then the nested level at or above twice the last, :func:`nested_levels`) until the
    interval at ``theta`` is at most ``width`` wide (in ``entropy_unit``), the memory budget refuses the next build
    or N passes ``max_bound``; ``report(step)`` is called after each try. The widths never grow along the way (the
    levels are nested).

    Parameters
    ----------
    product, controller, theta, horizon
        The problem and the parameters (which also choose the cut).
    width
        The width wanted (> 0).
    start, max_bound
        The first N and the largest (None: until the memory budget refuses).
    rule, alpha, entropy_unit, max_memory
        As for :func:`compile_bounded` and :meth:`BoundedGraph.evaluate`.
    report
        Called with each step's dict.

    Returns
    -------
    WidthSearch

    Examples
    --------
    >>> from exact.examples import load_example
    >>> problem = load_example("uav-ground-robot")
    >>> controller = problem.controller(1)
    >>> found = bound_to_width(problem.product, controller, controller.zero_parameters(), 5, 1e-3, start=10)
    >>> found.reached, found.evaluation.width <= 1e-3
    (True, True)
    """
    if not (isinstance(width, (int, float)) and width > 0 and math.isfinite(width)):
        raise InvalidArgument(f"width must be a positive number; got {width!r}")
    whole_number(start, "start", least=1)
    if max_bound is not None:
        whole_number(max_bound, "max_bound", least=start)
    steps: list[dict] = []
    bound, ev = int(start), None
    while True:
        clock = time.process_time()
        try:
            graph = compile_bounded(product, controller, horizon, bound, theta=theta, rule=rule, max_memory=max_memory)
        except EnumerationTooLarge as err:
            if ev is None:
                raise
            return WidthSearch(ev, tuple(steps), False, str(err))
        ev = graph.evaluate(theta, alpha=alpha, entropy_unit=entropy_unit)
        step = {"bound": bound, "width": ev.width, "nodes": ev.nodes, "seconds": time.process_time() - clock}
        steps.append(step)
        if report is not None:
            report(step)
        if ev.width <= width or ev.exact:
            return WidthSearch(ev, tuple(steps), True)
        following = next(level for level in nested_levels(4 * bound) if level >= 2 * bound)
        if max_bound is not None and following > max_bound:
            return WidthSearch(ev, tuple(steps), False, f"the next bound {following:,} is over max_bound {max_bound:,}")
        bound = following


__all__ = [
    "bound_to_width",
    "BoundedEvaluation",
    "BoundedGraph",
    "ClosedLoopReads",
    "compile_bounded",
    "CUT_RULES",
    "CutLayer",
    "DEFAULT_CUT_RULE",
    "DEFAULT_LOWER_DEPTH",
    "DEFAULT_START_BOUND",
    "initial_secret_lumps",
    "MAX_LOWER_DEPTH",
    "nested_levels",
    "NESTED_SERIES",
    "unit_terms",
    "WidthSearch",
]
