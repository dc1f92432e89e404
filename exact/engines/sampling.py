"""Drawing sequences from P_theta, M at once: the sampled closed loop of the estimators of :mod:`exact.engines.sampled`.

M sequences are drawn at once, step by step with numpy (no Python loop over samples), in the time conventions of
:mod:`exact.model.time`: a_t ~ psi_theta(. | x_t), o_t ~ E(. | v_t, a_t), x_{t+1} = T(x_t, o_t), v_{t+1} ~
Delta(. | v_t, a_t) (no move at the last decision under observe-last): the closed-loop step whose one specification
is :func:`exact.engines.closed_loop.closed_loop_step`, drawn from instead of summed over, on the operators of
:class:`~exact.engines.operators.ClosedLoopOperators`. Along each sample the forward vector (Prop. 1) is carried
normalised, in batch: alpha_{t+1} = A_{o_t|a_t} alpha_t / P(o_t | o_{0:t-1}, a_{0:t}), so at the end it is the
posterior over v_T (Prop. 4) and gives z_k = P(Z_T = 1 | y_k) and w_k = P(W_T = 1 | y_k) exactly. Where the
observer's beliefs depend on theta, the posteriors come from the per-call passes restricted to the sampled y_k
(:func:`exact.engines.percall.sequence_terms`).

The score of each sample, s_k = grad log P_theta(y_k) = sum_t grad log psi(a_t | x_t) (Prop. 3), is one sparse
product of the visits of (memory, action) pairs with the table of grad log psi (:meth:`SequenceSampler.scores`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from .._validation import choice, whole_number
from ..errors import InvalidArgument
from ..model.controllers import FiniteStateController, SoftmaxController
from ..model.product import ProductPOMDP
from ..model.tabular import controller_reads
from ..model.time import TimeConvention, product_convention
from .operators import ClosedLoopOperators, categorical_entropy_nats, outside_action_score
from .percall import DEFAULT_OBSERVER, beliefs_depend_on_theta, check_observer, sequence_terms

GRADIENTS = ("true", "biased")
#: One chunk's arrays of a :class:`SampleBatch`, by field name.
Chunk = dict[str, np.ndarray]
Seeds = np.random.Generator | int | None
#: Most sequences one estimate draws (more would take hours; a larger count is a mistake).
MAX_SAMPLES = 100_000_000
#: Sequences drawn in one vectorised pass: M samples are drawn in chunks of this size (their (chunk, states) arrays
#: stay in cache: about 4x the samples per second of one pass at M = 10^5 on the example), each from its own stream
#: (:func:`sample_streams`), so that any number of workers draws the same samples
#: (:mod:`exact.engines.distributed.graph`).
SAMPLE_CHUNK = 4096


def check_samples(samples: object) -> int:
    """``samples`` as an int M with 2 <= M <= :data:`MAX_SAMPLES` (standard errors need two), else
    :class:`~exact.errors.InvalidArgument`; a float is refused even when integral."""
    if isinstance(samples, float):  # a float count is a mistake even when integral
        raise InvalidArgument(f"samples must be a whole number >= 2 (standard errors need two); got {samples!r}")
    return whole_number(samples, "samples", least=2, most=MAX_SAMPLES, where="(standard errors need two)")


def generator(rng: Seeds) -> np.random.Generator:
    """``numpy.random.default_rng(rng)`` for a Generator (used as is), a seed >= 0 or None (fresh entropy); anything
    else raises :class:`~exact.errors.InvalidArgument` naming it."""
    if rng is None or isinstance(rng, np.random.Generator):
        return np.random.default_rng(rng)
    if isinstance(rng, bool) or not isinstance(rng, (int, np.integer)) or rng < 0:
        raise InvalidArgument(f"rng must be a numpy.random.Generator, a whole-number seed >= 0 or None; got {rng!r}")
    return np.random.default_rng(int(rng))


def sample_streams(samples: int, rng: Seeds) -> list[tuple[int, np.random.SeedSequence]]:
    """The chunks of a draw of ``samples`` sequences: chunk c holds min(SAMPLE_CHUNK, M - c SAMPLE_CHUNK) samples,
    drawn from ``default_rng(s_c)`` with s_c the c-th of ``SeedSequence.spawn`` of the seed: ``SeedSequence(seed)``
    for a seed, a Generator's own seed sequence (each call spawns new children, so successive draws from one
    Generator are independent), fresh entropy for None. The samples are a function of the seed alone, however the
    chunks are shared out."""
    M = check_samples(samples)
    count = -(-M // SAMPLE_CHUNK)
    sizes = [min(SAMPLE_CHUNK, M - c * SAMPLE_CHUNK) for c in range(count)]
    rng = generator(rng)
    seed_sequence = getattr(rng.bit_generator, "seed_seq", None)
    if not isinstance(seed_sequence, np.random.SeedSequence):  # a bit generator seeded otherwise: seed from it
        seed_sequence = np.random.SeedSequence(rng.integers(0, 2**63, size=4).tolist())
    return list(zip(sizes, seed_sequence.spawn(count), strict=True))


class _RowSampler:
    """Inverse-CDF draws from many probability rows at once. Row r's cumulative sums, scaled to end at exactly 1 and
    offset by r, are one sorted array of keys; a draw from row r with u ~ U[0, 1) is the first key above r + u, so a
    single ``searchsorted`` serves a different row for every sample. ``rows``: a sparse or dense (R, K) array."""

    def __init__(self, rows: sp.sparray | NDArray[np.float64]) -> None:
        rows = sp.csr_array(rows)
        rows.eliminate_zeros()
        counts = np.diff(rows.indptr)
        row_of = np.repeat(np.arange(rows.shape[0]), counts)
        cumulative = np.cumsum(rows.data)
        within = cumulative - np.concatenate([[0.0], cumulative])[rows.indptr[:-1]][row_of]
        last = rows.indptr[1:] - 1
        self.keys = row_of + within / within[last][row_of]
        self.columns = rows.indices
        self.last = last

    def draw(self, rows: NDArray[np.intp], uniforms: NDArray[np.float64]) -> NDArray[np.intp]:
        """One column index per entry of ``rows``, drawn from that row."""
        position = np.searchsorted(self.keys, rows + uniforms, side="right")
        return self.columns[np.minimum(position, self.last[rows])]  # r + u may round up to r + 1


@dataclass(frozen=True, eq=False)
class SampleBatch:
    """M sequences drawn from P_theta. Arrays, one row per sample k (D = number of decisions):

    ``states[k, t]`` = v_t (t = 0..T); ``actions[k, t]`` = a_t as an index into ``controller.actions``;
    ``observations[k, t]`` = o_t (t < D); ``memory[k, t]`` = x_t (t = 0..D; x_D is the memory after the last
    observation); ``class_posterior[k, c]`` = P(C = c | y_k) for the secret's classes (:mod:`exact.model.secret`),
    ``secret_posterior[k]`` = its class 0 (P(Z_T = 1 | y_k) for the bit) and ``success_posterior[k]`` = P(W_T = 1 |
    y_k), from the batched forward vectors; ``secret_class[k]`` = C, ``secret[k]`` = 1[C = class 0] = Z_T and
    ``success[k]`` = W_T on the sampled v_T;
    ``log_probability[k]`` = log P_theta(y_k) = sum_t log psi(a_t | x_t) + log P(o_t | o_{0:t-1}, a_{0:t}).
    Where the observer's beliefs depend on theta (hidden actions, a state controller), y_k is what the observer
    sees, the posteriors and log P_theta(y_k) are those of :func:`exact.engines.percall.sequence_terms`, and
    ``posterior_terms`` holds its per-sequence scores and posterior gradients (None otherwise).
    """

    states: NDArray[np.intp]
    actions: NDArray[np.intp]
    observations: NDArray[np.intp]
    memory: NDArray[np.intp]
    class_posterior: NDArray[np.float64]
    secret_posterior: NDArray[np.float64]
    success_posterior: NDArray[np.float64]
    secret_class: NDArray[np.intp]
    secret: NDArray[np.bool_]
    success: NDArray[np.bool_]
    log_probability: NDArray[np.float64]
    horizon: int
    convention: TimeConvention
    posterior_terms: dict[str, NDArray[np.float64]] | None = None

    @property
    def samples(self) -> int:
        """M, the number of sequences."""
        return len(self.log_probability)

    @property
    def entropy_nats(self) -> NDArray[np.float64]:
        """H(C | Y = y_k) in nats, per sample (h(z_k) for the bit)."""
        return categorical_entropy_nats(self.class_posterior)


class SequenceSampler:
    """The theta-independent set-up for drawing sequences of ``product`` under ``controller`` at one horizon, in the
    product's convention (row samplers for mu_0, E and Delta, operators for the forward vectors); :meth:`draw`
    samples. ``convention``, if given, is a check only (it must be the product's)."""

    def __init__(
        self,
        product: ProductPOMDP,
        controller: FiniteStateController,
        horizon: int,
        convention: TimeConvention | str | None = None,
        observer: str = DEFAULT_OBSERVER,
    ) -> None:
        self.convention = product_convention(product, convention)
        self.horizon = self.convention.check_horizon(horizon)
        self.decisions = self.convention.decisions(self.horizon)
        self.product, self.controller = product, controller
        self.observer = check_observer(observer)
        self.dependent = beliefs_depend_on_theta(controller, observer)  # posteriors from exact.engines.percall
        self.by_state = controller_reads(controller) == "state"
        self.ops = ClosedLoopOperators(product, controller, self.horizon, allow_state=True)
        self.act = self.ops.act
        self.initial = _RowSampler(product.initial[None, :])
        self.emission = _RowSampler(product.emission.reshape(-1, product.n_observations))  # row a * N + v
        self.transition = _RowSampler(sp.vstack(product.transition, format="csr"))  # row a * N + v

    def _move_forward(self, alpha: NDArray[np.float64], actions: NDArray[np.intp]) -> NDArray[np.float64]:
        """alpha_k <- alpha_k Delta^{a_k}, grouped by action (sparse products: single-threaded, and cheaper than
        dense BLAS for these sparse rows on a loaded machine)."""
        moved = np.empty_like(alpha)
        for i, a in enumerate(self.act):
            rows = np.flatnonzero(actions == i)
            if rows.size:
                moved[rows] = self.ops.moved(alpha[rows], a)
        return moved

    def draw(self, theta: NDArray[np.float64], samples: int, rng: Seeds = None) -> SampleBatch:
        """``samples`` sequences drawn from P_theta (see :class:`SampleBatch`), seeded by ``rng`` (a Generator, a
        seed, or None for fresh entropy): the chunks of :func:`sample_streams`, in order."""
        return self.batch(theta, self.draw_chunks(theta, sample_streams(samples, rng)))

    def draw_chunks(self, theta: NDArray[np.float64], streams: list[tuple[int, np.random.SeedSequence]]) -> list[Chunk]:
        """The arrays of :class:`SampleBatch` for each chunk (size, seed sequence) of :func:`sample_streams`."""
        psi = self.controller.action_probabilities(theta)
        with np.errstate(divide="ignore"):  # psi may underflow to 0 for large theta; such actions are never drawn
            policy, log_psi = _RowSampler(psi), np.log(psi)
        return [self._draw_chunk(policy, log_psi, size, np.random.default_rng(seed)) for size, seed in streams]

    def batch(self, theta: NDArray[np.float64], chunks: list[Chunk]) -> SampleBatch:
        """The :class:`SampleBatch` of chunks drawn at ``theta`` by :meth:`draw_chunks`, in their order."""
        arrays = {name: np.concatenate([chunk[name] for chunk in chunks]) for name in chunks[0]}
        terms = None
        if self.dependent:  # the observer's posteriors and their gradients, by the per-call passes on each y_k
            terms = sequence_terms(
                self.product,
                self.controller,
                theta,
                self.horizon,
                arrays["observations"],
                arrays["actions"],
                observer=self.observer,
            )
            arrays.update(
                class_posterior=terms["class_posterior"],
                secret_posterior=terms["class_posterior"][:, 0],
                success_posterior=terms["success_posterior"],
                log_probability=terms["log_probability"],
            )
        return SampleBatch(**arrays, horizon=self.horizon, convention=self.convention, posterior_terms=terms)

    def _draw_chunk(self, policy: _RowSampler, log_psi: NDArray[np.float64], M: int, rng: np.random.Generator) -> Chunk:
        """The arrays of :class:`SampleBatch` for M sequences, step by step over all of them at once."""
        N, D, T = self.product.n_states, self.decisions, self.horizon
        states = np.empty((M, T + 1), dtype=np.intp)
        actions = np.empty((M, D), dtype=np.intp)
        observations = np.empty((M, D), dtype=np.intp)
        memory = np.empty((M, D + 1), dtype=np.intp)
        v = self.initial.draw(np.zeros(M, dtype=np.intp), rng.random(M))
        x = np.full(M, self.controller.initial_memory, dtype=np.intp)
        alpha = np.broadcast_to(self.product.initial, (M, N)).copy()
        log_probability = np.zeros(M)
        for t in range(D):
            states[:, t], memory[:, t] = v, x
            row = v if self.by_state else x
            i = policy.draw(row, rng.random(M))
            a = self.act[i]
            o = self.emission.draw(a * N + v, rng.random(M))
            alpha *= self.ops.emission_rows[a, o]
            likelihood = alpha.sum(axis=1)  # P(o_t | o_{0:t-1}, a_{0:t}), alpha being normalised before
            alpha *= (1.0 / likelihood)[:, None]
            log_probability += log_psi[row, i] + np.log(likelihood)
            actions[:, t], observations[:, t] = i, o
            x = self.controller.memory_update[x, o]
            if self.ops.moves(t):
                v = self.transition.draw(a * N + v, rng.random(M))
                alpha = self._move_forward(alpha, i)
        states[:, T], memory[:, D] = v, x
        partition = self.product.secret_classes
        masses = np.column_stack([alpha[:, mask].sum(axis=1) for mask in partition.masks()])
        final, total = alpha[:, self.product.final].sum(axis=1), masses.sum(axis=1)
        posterior = masses / total[:, None]
        if partition.k == 2:  # (z, 1 - z): the binary estimator's roundings
            posterior[:, 1] = 1.0 - posterior[:, 0]
        return dict(
            states=states,
            actions=actions,
            observations=observations,
            memory=memory,
            class_posterior=posterior,
            secret_posterior=posterior[:, 0],
            success_posterior=final / total,
            secret_class=partition.class_of[v],
            secret=self.product.secret[v],
            success=self.product.final[v],
            log_probability=log_probability,
        )

    def scores(self, theta: NDArray[np.float64], batch: SampleBatch, gradient: str = "true") -> sp.csr_array:
        """The per-sample scores as a sparse (M, parameters) array: row k is grad log P_theta(y_k) = sum_t grad log
        psi(a_t | x_t) (Prop. 3) flattened, plus, for ``gradient="biased"``, the authors' outside-action term at
        x_T (docs/conventions.md)."""
        choice(gradient, "gradient", GRADIENTS)
        if batch.posterior_terms is not None:
            if gradient != "true":
                raise InvalidArgument(
                    "gradient='biased' (the authors' estimator) is defined for the paper's observer and controller only"
                )
            return sp.csr_array(batch.posterior_terms["score"])
        if gradient == "biased" and self.convention is not TimeConvention.TRANSITION_LAST:
            raise InvalidArgument(
                "gradient='biased' is the authors' estimator, defined for the transition-last "
                "convention (authors-code semantics) only"
            )
        M, D = batch.actions.shape
        n_actions = len(self.act)
        edges = batch.memory[:, :D] * n_actions + batch.actions
        # row k counts the visits of sample k to each (memory, action) pair: D entries a row (repeats add up)
        visits = sp.csr_array(
            (np.ones(M * D), edges.ravel(), np.arange(0, M * D + 1, D)), shape=(M, self.controller.n_memory * n_actions)
        )
        scores = visits @ _edge_scores(self.controller, theta)
        if gradient == "biased":
            last = sp.csr_array((np.ones(M), batch.memory[:, D], np.arange(M + 1)), shape=(M, self.controller.n_memory))
            scores = scores + last @ _outside_scores(self.controller, theta)
        return sp.csr_array(scores)


def _edge_scores(controller: FiniteStateController, theta: NDArray[np.float64]) -> sp.csr_array:
    """Row x * A + a = grad log psi(a | x), flattened, for every (memory, action) pair. By linearity of
    ``score_gradient`` in its weights: one call per action for a softmax controller (whose row x depends only on
    the weights of row x), one per pair otherwise."""
    X, A = controller.n_memory, len(controller.actions)
    rows = []
    if isinstance(controller, SoftmaxController):
        for a in range(A):
            column = np.zeros((X, A))
            column[:, a] = 1.0
            rows.append(controller.score_gradient(theta, column))  # row x: grad log psi(a | x) restricted to row x
        block = np.stack(rows, axis=1)  # (X, A, A): [x, a, b]
        r = np.repeat(np.arange(X * A), A)
        c = (np.arange(X)[:, None, None] * A + np.arange(A)[None, None, :]).repeat(A, axis=1).ravel()
        return sp.csr_array((block.ravel(), (r, c)), shape=(X * A, X * A))
    for x in range(X):
        for a in range(A):
            one = np.zeros((X, A))
            one[x, a] = 1.0
            rows.append(np.ravel(controller.score_gradient(theta, one)))
    return sp.csr_array(np.array(rows))


def _outside_scores(controller: FiniteStateController, theta: NDArray[np.float64]) -> sp.csr_array:
    """Row x = ``controller.outside_action_score`` for weight 1 at memory x (the authors' term, docs/conventions.md),
    flattened; one call for a softmax controller (row-local), one per memory state otherwise."""
    outside = outside_action_score(controller)
    X = controller.n_memory
    if isinstance(controller, SoftmaxController):
        table = outside(theta, np.ones(X))  # (X, A), row x for memory x
        A = table.shape[1]
        r = np.repeat(np.arange(X), A)
        return sp.csr_array((table.ravel(), (r, np.arange(X * A))), shape=(X, X * A))
    return sp.csr_array(np.array([np.ravel(outside(theta, np.eye(X)[x])) for x in range(X)]))


def sample_sequences(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: NDArray[np.float64],
    horizon: int,
    samples: int,
    *,
    convention: TimeConvention | str | None = None,
    rng: Seeds = None,
) -> SampleBatch:
    """``samples`` sequences drawn at once from P_theta (see :class:`SampleBatch` and the module docstring)."""
    return SequenceSampler(product, controller, horizon, convention).draw(theta, samples, rng)


__all__ = [
    "GRADIENTS",
    "MAX_SAMPLES",
    "SAMPLE_CHUNK",
    "SampleBatch",
    "Seeds",
    "SequenceSampler",
    "check_samples",
    "generator",
    "sample_sequences",
    "sample_streams",
]
