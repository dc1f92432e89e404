"""The observable operators of one evaluation, shared by every float engine: the tree and merged engines, the bounded
graph, the per-call passes and the sampler.

For a batch of forward vectors f (one row per node, unnormalised or normalised) and their memories x, one
decision step computes every positive-probability child (action a, observation o):

    child = psi(a | x) * (f * E(o | ., a)) @ T^a        (= psi(a|x) A_{o|a} f, Prop. 1)

except at the last decision under observe-last, where the state does not move. At the last decision only k + 1
numbers per child are needed (Prop. 4): its mass in each of the secret's k classes (F_sec and its complement for
the paper's bit; :mod:`exact.model.secret`) and in F; they are one matrix product per action with precomputed read
operators. The engines differ only in how they organise the nodes.

Belief rows are held one of two ways, chosen per batch by :func:`sparse_rows_pay` (a rule measured in
docs/benchmarks.md, "Sparse beliefs"): dense ``(rows, N)`` float arrays, or canonical CSR arrays
(``scipy.sparse.csr_array``: sorted column indices, no stored zeros: the stored entries are the support), whose
bytes and work follow the support of the beliefs, not N. Both add the same products in the same order, so their
children and normalised beliefs are equal to the last bit (and merge alike); the leaf reads agree to 1e-15.
:func:`normalise_rows` and :func:`exact.engines.graph.merge.merge_keys` take either.

Specification: these operators compute, on arrays and for speed, the closed-loop step of
:mod:`exact.engines.closed_loop` (:func:`~exact.engines.closed_loop.closed_loop_step`), whose number-generic loop is
the one definition of that step. :class:`ClosedLoopOperators` holds what does not depend on theta (E, T^a, the read
masks); :class:`StepOperators` adds the action weights, the belief rows' representation and the leaf reads.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeAlias

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from .._validation import entropy_unit as check_entropy_unit
from .._validation import real_number, shown
from ..errors import InvalidArgument, InvalidModel
from ..model.controllers import FiniteStateController
from ..model.product import ProductPOMDP
from ..model.tabular import controller_reads
from ..model.time import TimeConvention, product_convention

#: :func:`sparse_rows_pay`'s cost model, in units of one stored entry of a CSR row (measured, docs/benchmarks.md,
#: "Sparse beliefs"): the fixed cost of a CSR row, and the cost of one entry of a dense row.
SPARSE_ROW_COST = 5.0
DENSE_ENTRY_COST = 0.3
#: Batches of fewer than this many dense entries (rows x N) stay dense: a few ms either way, and fewer calls.
SPARSE_MIN_BATCH = 20_000
#: Representations of the belief rows an engine may be asked for (``beliefs=``).
BELIEF_ROWS = ("auto", "dense", "sparse")

FloatArray: TypeAlias = NDArray[np.float64]
IndexArray: TypeAlias = NDArray[np.intp]
#: Belief rows, one a node: a dense (nodes, states) array or a CSR array of that shape.
BeliefRows: TypeAlias = NDArray[np.float64] | sp.csr_array
#: A batch of belief rows (vectors over the states): a dense ``(rows, N)`` float array or a canonical
#: ``scipy.sparse.csr_array``. scipy ships no type information, so to mypy a CSR array is Any, and so is this union
#: (written as Any: the union would need a cast after every ``sp.issparse`` test).
Rows: TypeAlias = Any


def sparse_rows_pay(n_states: int, mean_support: float, rows: int) -> bool:
    """Whether CSR belief rows are faster than dense ones for a batch of ``rows`` rows of ``n_states`` entries with
    ``mean_support`` positive entries on average: ``rows * n_states >= SPARSE_MIN_BATCH`` and
    ``SPARSE_ROW_COST + mean_support <= DENSE_ENTRY_COST * n_states``. The cost model fits one layer's work (children,
    normalisation, merge keys) measured by ``benchmarks/sparse_beliefs.py rule``: the crossover lies at about a
    fifth of N stored for N = 59 and a third for N >= 1024; sparse rows are 5-38x faster at a fiftieth of N stored,
    dense ones 4x faster at full rows."""
    return rows * n_states >= SPARSE_MIN_BATCH and SPARSE_ROW_COST + mean_support <= DENSE_ENTRY_COST * n_states


def mean_support(rows: Rows) -> float:
    """The mean number of positive entries per row of a dense or CSR batch of belief rows."""
    n = rows.shape[0]
    if n == 0:
        return 0.0
    return (rows.nnz if sp.issparse(rows) else np.count_nonzero(rows)) / n


def take_rows(rows: sp.csr_array, index: IndexArray) -> sp.csr_array:
    """``rows[index]`` of a canonical CSR array, canonical (one vectorised gather; scipy's fancy indexing is
    slower)."""
    starts = rows.indptr[index]
    lengths = rows.indptr[index + 1] - starts
    indptr = np.zeros(len(index) + 1, dtype=rows.indptr.dtype)
    np.cumsum(lengths, out=indptr[1:])
    position = np.arange(indptr[-1], dtype=rows.indptr.dtype) + np.repeat(starts - indptr[:-1], lengths)
    return _csr(rows.data[position], rows.indices[position], indptr, rows.shape[1])


def stack_rows(blocks: list[Rows], n_states: int) -> Rows:
    """The blocks of rows one under the other (all dense, or all CSR); an empty dense batch when there are none."""
    if not blocks:
        return np.zeros((0, n_states))
    if not sp.issparse(blocks[0]):
        return np.concatenate(blocks)
    offsets = np.cumsum([0] + [b.nnz for b in blocks[:-1]], dtype=np.int64)
    indptr = np.concatenate(
        [np.zeros(1, dtype=np.int64)] + [b.indptr[1:] + off for b, off in zip(blocks, offsets, strict=True)]
    )
    return _csr(
        np.concatenate([b.data for b in blocks]),
        np.concatenate([b.indices for b in blocks]),
        indptr.astype(np.int64 if indptr[-1] >= 2**31 else np.int32),
        n_states,
    )


def normalise_rows(rows: Rows) -> FloatArray:
    """Divide each row (dense or CSR) in place by its sum q (b = f / q); returns q. Both sum a row's entries
    one after the other in column order (a dense row's zeros add nothing), so equal rows give equal bits."""
    if sp.issparse(rows):
        lengths = np.diff(rows.indptr)
        row_of = np.repeat(np.arange(rows.shape[0]), lengths)
        q: FloatArray = np.asarray(np.bincount(row_of, weights=rows.data, minlength=rows.shape[0]), dtype=np.float64)
        rows.data /= np.repeat(q, lengths)
    else:
        q = np.cumsum(rows, axis=1)[:, -1]  # in column order (a sum may add pairwise); q of an empty row: 0
        rows /= q[:, None]
    return q


def as_rows(rows: Rows, sparse: bool) -> Rows:
    """A batch of belief rows in the asked representation (a canonical CSR array when ``sparse``)."""
    if sparse == sp.issparse(rows):
        return rows
    if sparse:
        out = sp.csr_array(rows)
        out.eliminate_zeros()
        return out
    return rows.toarray()


def _csr(data: FloatArray, indices: IndexArray, indptr: IndexArray, n_states: int) -> sp.csr_array:
    out = sp.csr_array((data, indices, indptr), shape=(len(indptr) - 1, n_states))
    out.has_sorted_indices = True  # built from sorted rows: spare scipy the check
    return out


#: Dense rows are multiplied by a matrix in blocks of exactly this many rows (the last one padded with zeros).
ROW_BLOCK = 512


def row_products(rows: Rows, matrix: FloatArray) -> FloatArray:
    """``rows @ matrix`` for dense or CSR rows, each row's product with the same bits in any batch: CSR rows by
    scipy's row-by-row kernel; dense rows in BLAS calls of one shape, blocks of :data:`ROW_BLOCK` rows (the last
    padded with zero rows), since a BLAS kernel may add a row's products in another order at the end of a
    batch (a row left over by its register blocking)."""
    if sp.issparse(rows):
        return np.asarray(rows @ matrix)
    n = rows.shape[0]
    out = np.empty((n, matrix.shape[1]))
    full = n - n % ROW_BLOCK
    for lo in range(0, full, ROW_BLOCK):
        np.matmul(rows[lo : lo + ROW_BLOCK], matrix, out=out[lo : lo + ROW_BLOCK])
    if full < n:
        block = np.zeros((ROW_BLOCK, rows.shape[1]))
        block[: n - full] = rows[full:]
        out[full:] = (block @ matrix)[: n - full]
    return out


def format_log_size(log_size: float) -> str:
    """A count given by its natural logarithm, for messages: ``1.43e+07``, or ``10^383.8`` past floats."""
    return f"{math.exp(log_size):.3g}" if log_size < 700 else f"10^{log_size / math.log(10):.1f}"


def categorical_entropy_nats(masses: FloatArray) -> FloatArray:
    """H = -sum_c p_c log p_c with p_c = masses[:, c] / sum_c masses[:, c], 0 log 0 = 0, in nats, one value per row.
    For two classes (z, 1 - z) this is the binary entropy -z log z - (1-z) log(1-z), with the same roundings."""
    total = masses.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        p = masses / total[:, None]
        terms = np.where(p > 0, p * np.log(p), 0.0)
    return -terms.sum(axis=1)


def controller_action_indices(
    product: ProductPOMDP, controller: FiniteStateController, *, allow_state: bool = False
) -> NDArray[np.intp]:
    """``indices[i]`` = the index in ``product.actions`` of ``controller.actions[i]``.

    Raises :class:`~exact.errors.InvalidModel` naming an action the product lacks, a memory update that reads
    another number of observations, or a state controller whose rows are not the product's states; and
    :class:`~exact.errors.InvalidArgument` for a controller on the product's states, whose beliefs depend on theta
    (:mod:`exact.engines.percall`), unless ``allow_state`` (the per-call passes and the samplers)."""
    reads_state = controller_reads(controller) == "state"
    if reads_state and not allow_state:
        raise InvalidArgument(
            "a controller on the product's states (StateController) makes the observer's beliefs "
            "depend on theta: the compiled graph, the tree engine and this estimator do not "
            "evaluate it; use engine='per-call' (or 'per-call-tree')"
        )
    missing = [name for name in controller.actions if name not in product.actions]
    if missing:
        raise InvalidModel(
            f"the controller's action {missing[0]!r} is not an action of the product "
            f"(product actions: {', '.join(product.actions)})"
        )
    if reads_state:
        names = tuple(getattr(controller, "memory_names", ()))
        if names != tuple(product.states):
            raise InvalidModel(
                f"the state controller's rows are {len(names)} states, not this product's "
                f"{product.n_states} states (build it with state_controller(product))"
            )
    elif controller.memory_update.shape[1] != product.n_observations:
        raise InvalidModel(
            f"the controller's memory update reads {controller.memory_update.shape[1]} observations; "
            f"the product has {product.n_observations}"
        )
    return np.array([product.actions.index(name) for name in controller.actions], dtype=np.intp)


def outside_action_score(controller: FiniteStateController) -> Callable[[FloatArray, FloatArray], FloatArray]:
    """The controller's ``outside_action_score(theta, weights_per_memory)``: the score of the authors' dummy action
    at each memory, for their biased estimator (docs/conventions.md); raises
    :class:`~exact.errors.InvalidModel` naming a controller that has none."""
    score = getattr(controller, "outside_action_score", None)
    if score is None:
        raise InvalidModel(
            f"gradient='biased' needs a controller with outside_action_score; {type(controller).__name__} has none"
        )
    return score


def check_engine_arguments(
    product: ProductPOMDP,
    convention: TimeConvention | str | None,
    horizon: int,
    alpha: float,
    entropy_unit: str,
    gradient: str,
) -> tuple[TimeConvention, int]:
    """The argument checks every engine shares (:mod:`exact._validation`); returns the product's convention
    (``convention``, if stated, must agree: :func:`~exact.model.time.product_convention`) and the horizon as an
    int."""
    convention = product_convention(product, convention)
    horizon = convention.check_horizon(horizon)
    if gradient not in ("true", "biased"):
        raise InvalidArgument(f"gradient must be 'true' or 'biased'; got {shown(gradient)}")
    if gradient == "biased" and convention is not TimeConvention.TRANSITION_LAST:
        raise InvalidArgument(
            "gradient='biased' is the authors' estimator, defined for the transition-last "
            "convention (authors-code semantics) only"
        )
    check_entropy_unit(entropy_unit)
    real_number(alpha, "alpha")
    return convention, horizon


class ClosedLoopOperators:
    """The theta-independent float operators of the closed-loop step of one (product, controller, horizon).

    The step of :func:`exact.engines.closed_loop.closed_loop_step` on arrays: a batch of dense rows f (vectors over
    the states) goes to (f * E(o | ., a)) T^a (Prop. 1), or stops at f * E(o | ., a) at a decision that does not
    move (:meth:`moves`); the weights psi(a | .) are the users'.

    Attributes
    ----------
    convention : TimeConvention
        The product's convention; ``decisions`` = its number of decisions at the horizon.
    act : numpy.ndarray
        ``act[i]`` = the product's index of the controller's action i.
    update : numpy.ndarray
        The controller's memory update, ``update[x, o]``.
    emission, emission_rows : numpy.ndarray
        ``emission[a, v, o]`` = E(o | v, a) and ``emission_rows[a, o, v]``, the same as rows over states.
    transition_rows, transition : list of scipy.sparse.csr_array
        T^a (row v = the state left) and its transpose (row v' = the state entered), canonical CSR (sorted
        indices, no stored zeros), indexed by the product's action: dense rows (:meth:`moved`) and CSR rows
        (``rows @ transition_rows[a]``) then add the same products in the same order (the sources in increasing
        order), so their beliefs are equal to the last bit and merge alike (a BLAS product's order differs;
        beliefs of decimal models lie exactly on the merge grid's cell boundaries).
    read_masks : numpy.ndarray
        (k + 1, N): the indicator of each of the secret's k classes (``classes``), then of F.

    Parameters
    ----------
    product, controller, horizon
        The product, the controller (its actions and memory update) and T.
    allow_state : bool
        Accept a controller on the product's states (:func:`controller_action_indices`).
    """

    def __init__(
        self, product: ProductPOMDP, controller: FiniteStateController, horizon: int, *, allow_state: bool = False
    ) -> None:
        self.convention = TimeConvention(product.convention)
        self.decisions = self.convention.decisions(int(horizon))
        self.act = controller_action_indices(product, controller, allow_state=allow_state)
        self.update = controller.memory_update
        self.emission = product.emission  # (A, N, O)
        self.emission_rows = np.ascontiguousarray(product.emission.transpose(0, 2, 1))  # (A, O, N)
        self.transition_rows: list[sp.csr_array] = []
        self.transition: list[sp.csr_array] = []
        for m in product.transition:
            m = sp.csr_array(m, copy=True)
            m.sum_duplicates()
            m.eliminate_zeros()
            m.sort_indices()
            moved = m.T.tocsr()
            moved.sort_indices()
            self.transition_rows.append(m)
            self.transition.append(moved)
        self.N = product.n_states
        self.O = product.n_observations
        self.classes = product.secret_classes.k
        self.read_masks = np.concatenate([product.secret_classes.masks(), product.final[None, :]]).astype(float)

    def moves(self, t: int) -> bool:
        """Whether decision t moves the state (:meth:`TimeConvention.moves <exact.model.time.TimeConvention.moves>`)."""
        return self.convention.moves(t, self.decisions)

    def moved(self, rows: NDArray[np.float64], a: int) -> NDArray[np.float64]:
        """``rows @ T^a`` for dense rows (vectors over the states), under the product's action ``a``."""
        return (self.transition[a] @ rows.T).T

    def moved_back(self, block: NDArray[np.float64], a: int) -> NDArray[np.float64]:
        """T^a g for a batch of adjoints g of shape (n, N, J) (the reverse of :meth:`moved`)."""
        n, N, J = block.shape
        flat = block.transpose(1, 0, 2).reshape(N, n * J)
        return (self.transition_rows[a] @ flat).reshape(N, n, J).transpose(1, 0, 2)


class StepOperators(ClosedLoopOperators):
    """The operators of :class:`ClosedLoopOperators` with action weights, belief rows and the leaf reads.

    ``pi[x, i]`` weighs action i in memory x: psi_theta(a_i | x) for the tree engine, which enumerates one theta;
    1 (or 0 where the action is unavailable) for the compiled graph, whose edges do not depend on theta.
    ``beliefs`` (:data:`BELIEF_ROWS`): the representation of the children :meth:`children` builds: ``"auto"``
    chooses per batch by :func:`sparse_rows_pay` from the parents' support, ``"dense"`` / ``"sparse"`` force one;
    the methods accept parents in either."""

    def __init__(
        self,
        product: ProductPOMDP,
        controller: FiniteStateController,
        pi: NDArray[np.float64],
        horizon: int,
        beliefs: str = "auto",
    ) -> None:
        if beliefs not in BELIEF_ROWS:
            raise InvalidArgument(f"beliefs must be one of {', '.join(map(repr, BELIEF_ROWS))}; got {shown(beliefs)}")
        super().__init__(product, controller, horizon)
        self.beliefs = beliefs
        self.pi = pi
        # With the read masks m (after the last move under transition-last: T^a m), leaf_ops[a][:, j*O + o] =
        # E(o|v,a) m_j(v) for m_c = the secret's class c (c < k; F_sec and not F_sec for the bit), m_k = F.
        self.leaf_ops = {}
        last_moves = self.moves(self.decisions - 1)
        for a in self.act:
            read = (product.transition[a] @ self.read_masks.T).T if last_moves else self.read_masks
            self.leaf_ops[a] = np.concatenate([product.emission[a] * m[:, None] for m in read], axis=1)

    def masses(self, forward: Rows, memory: IndexArray) -> FloatArray:
        """masses[i, n, o] = psi(a_i | x_n) * sum_v E(o | v, a_i) alpha_n(v): the probability of each child."""
        probs = self.pi[memory]  # (n, A_pol)
        return np.stack([(forward @ self.emission[a]) * probs[:, [i]] for i, a in enumerate(self.act)])

    def sparse_rows(self, forward: Rows) -> bool:
        """Whether :meth:`children` of the batch ``forward`` are built as CSR rows (class docstring)."""
        return self.sparse_batch(forward.shape[0], mean_support(forward))

    def sparse_batch(self, rows: int, support: float) -> bool:
        """Whether the children of a batch of ``rows`` rows with ``support`` positive entries per row on average
        are built as CSR rows (:meth:`sparse_rows` of such a batch; a chunked build decides once per layer)."""
        if self.beliefs != "auto":
            return self.beliefs == "sparse"
        return rows * self.N >= SPARSE_MIN_BATCH and sparse_rows_pay(self.N, support, rows)

    def children(
        self, forward: Rows, memory: IndexArray, t: int, *, action: int | None = None, sparse: bool | None = None
    ) -> tuple[IndexArray, IndexArray, IndexArray, Rows]:
        """All positive-probability (action, observation) children of a batch of nodes at step t < last, grouped
        by action: returns (parent, action, obs, child vectors). ``forward`` is dense or CSR; the children are CSR
        when :meth:`sparse_rows` says so (or ``sparse``, when given), then canonical: sorted indices, no stored
        zeros; else dense: normalise them with :func:`normalise_rows`, gather rows with :func:`take_rows` (CSR)
        or indexing (dense). ``action``: the children under the controller's action of that index only. Each
        child row is computed on its own (no product mixes rows), so it has the same bits in any batch."""
        sparse = self.sparse_rows(forward) if sparse is None else sparse
        forward = as_rows(forward, sparse)
        probs = self.pi[memory]  # (n, A_pol)
        moves = self.moves(t)
        if action is not None:
            a = self.act[action]
            parent, obs = np.nonzero((forward @ self.emission[a]) * probs[:, [action]] > 0)
            block = (
                self._sparse_block(forward, parent, obs, action, a, probs, moves)
                if sparse
                else self._dense_block(forward, parent, obs, action, a, probs, moves)
            )
            return (
                parent,
                np.full(len(parent), action, dtype=np.intp),
                obs,
                block if sparse else np.ascontiguousarray(block),
            )
        actions, parent, obs = np.nonzero(self.masses(forward, memory) > 0)  # sorted by action
        bounds = np.searchsorted(actions, np.arange(len(self.act) + 1))
        blocks = []
        for i, a in enumerate(self.act):
            lo, hi = bounds[i], bounds[i + 1]
            if lo == hi:
                continue
            p, o = parent[lo:hi], obs[lo:hi]
            blocks.append(
                self._sparse_block(forward, p, o, i, a, probs, moves)
                if sparse
                else self._dense_block(forward, p, o, i, a, probs, moves)
            )
        return parent, actions, obs, stack_rows(blocks, self.N)

    def _dense_block(
        self,
        forward: FloatArray,
        p: IndexArray,
        o: IndexArray,
        i: int,
        a: int,
        probs: FloatArray,
        moves: bool,
    ) -> FloatArray:
        """The children (p, i, o) of dense rows: psi(a_i | x_p) (f_p * E(o | ., a)), moved by T^a when ``moves``."""
        block = forward[p]  # a new array: scaled in place below
        block *= self.emission_rows[a, o]
        block *= probs[p, i][:, None]
        if moves:
            block = self.moved(block, a)  # (N, n) C-ordered: the block is F-ordered
        return block

    def _sparse_block(
        self,
        forward: sp.csr_array,
        p: IndexArray,
        o: IndexArray,
        i: int,
        a: int,
        probs: FloatArray,
        moves: bool,
    ) -> sp.csr_array:
        """The dense block's numbers on the support: the same products entry by entry, then T^a as CSR."""
        rows = take_rows(forward, p)
        entry_row = np.repeat(np.arange(len(p)), np.diff(rows.indptr))
        data = rows.data * self.emission[a, rows.indices, o[entry_row]]
        data *= probs[p, i][entry_row]
        keep = data > 0  # the emission's zeros (and underflow) leave the support
        indptr = np.zeros(len(p) + 1, dtype=rows.indptr.dtype)
        np.cumsum(np.bincount(entry_row[keep], minlength=len(p)), out=indptr[1:])
        block = _csr(data[keep], rows.indices[keep], indptr, self.N)
        if moves:
            block = block @ self.transition_rows[a]
            block.sort_indices()
            block.eliminate_zeros()  # products that underflow to 0
        return block

    def leaf_edges(self, forward: Rows, memory: IndexArray) -> dict[str, np.ndarray]:
        """The last decision, for every positive-probability leaf edge (parent, action i, o): its mass in each
        secret class (``classes``, edges x k; class 0 is F_sec for the bit), in all of them (``total``), in F
        (``final``), and ``entropy`` = total * H(C | leaf) in nats; masses include psi(a_i | x). Returns a dict of
        arrays with one row per edge."""
        probs = self.pi[memory]
        n, k = forward.shape[0], self.classes
        parts: dict[str, list[np.ndarray]] = {
            key: [] for key in ("parent", "action", "obs", "classes", "total", "final")
        }
        for i, a in enumerate(self.act):
            split = row_products(forward, self.leaf_ops[a]).reshape(n, k + 1, self.O) * probs[:, i, None, None]
            classes, final = split[:, :k], split[:, k]
            total = classes.sum(axis=1)
            p, o = np.nonzero(total > 0)
            for key, value in (
                ("parent", p),
                ("action", np.full(len(p), i)),
                ("obs", o),
                ("classes", classes[p, :, o]),
                ("total", total[p, o]),
                ("final", final[p, o]),
            ):
                parts[key].append(value)
        out = {key: np.concatenate(value) for key, value in parts.items()}
        out["entropy"] = out["total"] * categorical_entropy_nats(out["classes"])
        return out
