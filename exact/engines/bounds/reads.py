"""What a cut node contributes per unit mass: its class distribution, P(W_T = 1 | r), and H(C | Y, r)'s two terms.

A cut node r of decision t is a set of prefixes with one (memory, belief) (x_r, b_r). The linear quantities follow
from b_r by pushing it through the closed-loop chain on (memory, state) without branching on observations:

    Phi_t[x, v, j] = sum_a psi(a|x) sum_o E(o|v,a) sum_v' Delta(v'|v,a) Phi_{t+1}[update(x, o), v', j],

    Phi_last[x, v, j] = sum_a psi(a|x) (Delta^a m_j)(v)   (transition-last),   m_j(v)   (observe-last),

with m_j the masks of the secret's classes and of F (:func:`read_masks`); then P(C = c | r) = b_r . Phi_t[x_r, :, c]
and P(W_T = 1 | r) = b_r . Phi_t[x_r, :, k]. The upper term is U_r = H(C | r), the entropy of that class
distribution (conditioning on the later observations cannot raise it). The lower term L_r <= H(C | Y, r):

- an initial-state secret (C = the class of s_0, :func:`exact.model.product.build_product`'s ``initial_classes``),
  whose product states v = (c, z) move and emit alike for every class c (:func:`initial_secret_lumps`): given the
  lump z_t = (s, q) at the cut the future observations do not depend on C, so H(C | Y, r) >= H(C | r, z_t) =
  H(b_r) - H(lump marginal of b_r), independent of theta;
- a secret read on the state at the end: H(C | Y, r) >= H(C | Y, r, v_s), and given v_s (with the actions and the
  observations in Y) only the last decisions from s on are left: their exact entropy from each (memory, state)
  (:func:`subproblem_entropies`), a term linear in b_r pushed back through the same recursion as Phi (the
  columns ``ell`` of :class:`ClosedLoopReads`).
"""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray
from scipy.special import entr

from ...errors import InvalidArgument
from ...model.controllers import FiniteStateController
from ...model.product import ProductPOMDP
from ..operators import BeliefRows, FloatArray, IndexArray, StepOperators, categorical_entropy_nats, take_rows

BoolArray: TypeAlias = NDArray[np.bool_]


def read_masks(product: ProductPOMDP) -> FloatArray:
    """The (k + 1, states) masks read at the end: m_c of the secret's classes c < k, then m_k of F."""
    return np.concatenate([product.secret_classes.masks(), product.final[None, :]]).astype(float)


def initial_secret_lumps(product: ProductPOMDP) -> IndexArray | None:
    """The lump z(v) = the (model state, DFA state) origin of each product state when the secret is an initial-state
    one whose classes move and emit alike (module docstring), else None: every state of a lump is in another class,
    the transitions never change the class, emit alike and move alike lump to lump."""
    partition = product.partition
    origin = product.origin
    if partition is None or not origin or any(o is None for o in origin):
        return None
    keys: dict[object, int] = {}
    lump = np.array([keys.setdefault(o, len(keys)) for o in origin], dtype=np.intp)
    if len(keys) == product.n_states:
        return None  # no lump holds two classes: the bound is 0 anyway
    cls = partition.class_of
    if len(set(zip(lump.tolist(), cls.tolist(), strict=True))) != product.n_states:
        return None
    to_lump = lump_matrix(lump)
    first = np.zeros(len(keys), dtype=np.intp)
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


def lump_matrix(lumps: IndexArray | None) -> sp.csr_array | None:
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

    Built by :func:`closed_loop_reads`; :meth:`psi_weights` is the adjoint of Phi's recursion: the weights on
    grad log psi(a|x) of a linear functional of the Phi's."""

    def __init__(
        self,
        ops: StepOperators,
        psi: FloatArray,
        masks: FloatArray,
        depths: tuple[int, ...],
        sub_operators: StepOperators | None = None,
    ) -> None:
        self.ops, self.psi = ops, psi
        D = ops.decisions
        M, N, J = psi.shape[0], ops.N, masks.shape[0]
        self.update = ops.update
        self.emission = ops.emission  # (A_product, N, O)
        self.moved = [self._transition(i) @ masks.T for i in range(len(ops.act))]  # (N, J) per controller action
        if ops.convention.moves(D - 1, D):
            last = np.einsum("xa,avj->xvj", psi, np.stack(self.moved))
        else:
            last = np.broadcast_to(masks.T[None], (M, N, J)).copy()
        starts = {D - d: i for i, d in enumerate(depths) if D - d >= 1}
        ell_last = np.zeros((M, N, len(depths)))
        if D - 1 in starts:
            ell_last[:, :, starts[D - 1]] = self._subproblem(sub_operators, D - 1, M)
        phi, ell = [last], [ell_last]  # built from the end: reversed below
        for t in range(D - 2, -1, -1):
            phi.append(self.step(phi[-1]))
            ell.append(self.step(ell[-1]) if depths else np.zeros((M, N, 0)))
            if t in starts:
                ell[-1][:, :, starts[t]] = self._subproblem(sub_operators, t, M)
        self.phi, self.ell = phi[::-1], ell[::-1]

    @staticmethod
    def _subproblem(sub_operators: StepOperators | None, start: int, n_memory: int) -> FloatArray:
        if sub_operators is None:
            raise InvalidArgument("the lower terms of an end secret need the operators weighed by psi (sub_operators)")
        return subproblem_entropies(sub_operators, start, n_memory)

    def _transition(self, i: int) -> sp.csr_array:
        return self.ops.transition_rows[self.ops.act[i]]

    def step(self, nxt: FloatArray) -> FloatArray:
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

    def step_adjoint(self, adjoint: FloatArray, nxt: FloatArray) -> tuple[FloatArray, FloatArray]:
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

    def psi_weights(self, adjoints: list[FloatArray | None]) -> FloatArray:
        """d f / d psi(a|x) * psi(a|x) for f = sum_t sum adjoints[t] * phi[t] (``adjoints[t]`` None for 0): the
        weights on grad log psi of the linear functional (reverse pass through the recursion)."""
        D = len(self.phi)
        d_psi = np.zeros_like(self.psi)
        carry: FloatArray | None = None
        for t in range(D - 1):
            g = _plus(carry, adjoints[t])
            if g is None:
                carry = None
                continue
            carry, dp = self.step_adjoint(g, self.phi[t + 1])
            d_psi += dp
        g = _plus(carry, adjoints[D - 1])
        if g is not None and self.ops.convention.moves(D - 1, D):
            d_psi += np.einsum("xvj,avj->xa", g, np.stack(self.moved))
        return d_psi * self.psi


def _plus(a: FloatArray | None, b: FloatArray | None) -> FloatArray | None:
    """a + b where None stands for 0."""
    if a is None:
        return b
    return a if b is None else a + b


def closed_loop_reads(
    ops: StepOperators,
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    psi: FloatArray,
    *,
    initial_secret: bool,
    lower_depth: int,
) -> ClosedLoopReads:
    """Phi and ell at action probabilities ``psi`` (:class:`ClosedLoopReads`): ell has the ``lower_depth`` columns
    of an end secret, none for an ``initial_secret`` (whose lower term is its own, module docstring)."""
    depths = () if initial_secret else tuple(range(1, lower_depth + 1))
    sub = StepOperators(product, controller, psi, horizon, "dense") if depths else None
    return ClosedLoopReads(ops, psi, read_masks(product), depths, sub)


def subproblem_entropies(ops: StepOperators, start: int, n_memory: int, chunk_rows: int = 50_000) -> FloatArray:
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


def _scatter_memory(out: FloatArray, target: IndexArray, values: FloatArray) -> None:
    """out[:, target[x], :] += values[:, x, :] for every x (targets may repeat)."""
    order = np.argsort(target, kind="stable")
    sorted_t = target[order]
    starts = np.flatnonzero(np.r_[True, sorted_t[1:] != sorted_t[:-1]])
    sums = np.add.reduceat(values[:, order, :], starts, axis=1)
    out[:, sorted_t[starts], :] += sums


def unit_terms(
    beliefs: BeliefRows,
    memory: IndexArray,
    t: int,
    reads: ClosedLoopReads | None,
    class_masks: FloatArray,
    lumps: sp.csr_array | None,
) -> dict[str, FloatArray]:
    """Per unit mass of nodes (normalised ``beliefs`` rows and ``memory``) of decision t: the class distribution at
    the end ``classes``, P(W_T = 1 | r) ``success``, and the terms ``upper`` = H(C | r) and ``lower`` (nats; module
    docstring). ``class_masks`` (states, k); ``lumps`` the (states x lumps) :func:`lump_matrix` of an initial-state
    secret, whose classes never change (then ``reads`` may be None: no term depends on theta but P(W_T = 1 | r),
    which is then 0)."""
    n, k = beliefs.shape[0], class_masks.shape[1]
    classes = np.zeros((n, k))
    success = np.zeros(n)
    lower = np.zeros(n)
    if reads is not None:
        phi, ell = reads.phi[t], reads.ell[t]
        for x in np.unique(memory):
            rows = np.flatnonzero(memory == x)
            values = _times(select_rows(beliefs, rows), np.concatenate([phi[x], ell[x]], axis=1))
            classes[rows] = values[:, :k]
            success[rows] = values[:, k]
            if values.shape[1] > k + 1:
                lower[rows] = np.maximum(values[:, k + 1 :].max(axis=1), 0.0)
    if lumps is not None:
        classes = _times(beliefs, class_masks)
        lower = np.maximum(_entropy_rows(beliefs) - categorical_entropy_nats(_times(beliefs, lumps)), 0.0)
    upper = categorical_entropy_nats(classes)
    return {"classes": classes, "success": success, "upper": upper, "lower": np.minimum(lower, upper)}


def select_rows(rows: BeliefRows, index: IndexArray) -> BeliefRows:
    """Rows ``index`` of dense or CSR rows, in that order."""
    return rows[index] if isinstance(rows, np.ndarray) else take_rows(rows, index)


def _entropy_rows(rows: BeliefRows) -> FloatArray:
    """-sum_v b(v) log b(v) per row of a dense or CSR batch of normalised rows (nats; 0 log 0 = 0)."""
    if isinstance(rows, np.ndarray):
        return entr(rows).sum(axis=1)
    entries = np.repeat(np.arange(rows.shape[0]), np.diff(rows.indptr))
    return np.bincount(entries, weights=entr(rows.data), minlength=rows.shape[0]).astype(np.float64, copy=False)


def _times(rows: BeliefRows, matrix: FloatArray | sp.csr_array) -> FloatArray:
    """rows @ matrix as a dense array, for dense or CSR rows and a dense or CSR matrix."""
    out = rows @ matrix
    return np.asarray(out) if isinstance(out, np.ndarray) else out.toarray()


__all__ = [
    "BeliefRows",
    "ClosedLoopReads",
    "closed_loop_reads",
    "initial_secret_lumps",
    "lump_matrix",
    "read_masks",
    "select_rows",
    "subproblem_entropies",
    "unit_terms",
]
