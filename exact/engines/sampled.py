"""Monte-Carlo estimates of H(Z_T | Y), P(W_T = 1) and their gradients from M sampled sequences (paper, Section IV,
last equations), each with its standard error. The exact engine (:mod:`exact.engines.tree`) is their oracle; this
module is never used by it.

Sampling (:class:`Sampler`, :func:`sample_sequences`). M sequences are drawn at once, step by step with numpy (no
Python loop over samples), in the time conventions of :mod:`exact.engines.result`: a_t ~ psi_theta(. | x_t), o_t ~
E(. | v_t, a_t), x_{t+1} = T(x_t, o_t), v_{t+1} ~ Delta(. | v_t, a_t) (no move at the last decision under
observe-last): the closed-loop step whose one specification is :func:`exact.engines.closed_loop.closed_loop_step`, drawn
from instead of summed over. Along each sample the forward vector
(Prop. 1) is carried normalised, in batch: alpha_{t+1} = A_{o_t|a_t} alpha_t / P(o_t | o_{0:t-1}, a_{0:t}), so at the
end it is the posterior over v_T (Prop. 4) and gives z_k = P(Z_T = 1 | y_k) and w_k = P(W_T = 1 | y_k) exactly.

Estimators, for y_1..y_M i.i.d. ~ P_theta and the score s_k = grad log P_theta(y_k) = sum_t grad log psi(a_t | x_t)
(Prop. 3):

    H(Z_T | Y)   ~ (1/M) sum_k h(z_k),  h(z) = -z log z - (1 - z) log(1 - z)            (Lemma 1: H = E_y h(z_y))
    P(W_T = 1)   ~ (1/M) sum_k w_k      (Rao-Blackwellised)   or   (1/M) sum_k 1[v_T^k in F]   (indicator)
    grad H       ~ (1/M) sum_k h(z_k) s_k                                                 (Lemma 1 with Prop. 3)
    grad P       ~ (1/M) sum_k w_k s_k   or   (1/M) sum_k 1[v_T^k in F] s_k                (Prop. 5; the paper's
                                                                  last equation writes P(Z_T=1|y_k), see errata 3)

and the baseline versions (1/M) sum_k (f_k - b_k) s_k with the leave-one-out mean b_k = sum_{j != k} f_j / (M - 1):
b_k is independent of y_k and E[s_k] = sum_y grad P_theta(y) = grad 1 = 0, so E[b_k s_k] = E[b_k] E[s_k] = 0 and
the estimator stays unbiased (docs/estimators.md); the authors' biased score below has a non-zero mean, so it takes
no baseline. Every standard error is the sample standard deviation of the per-sample terms over sqrt(M).

``gradient="biased"`` (transition-last only) is the authors' estimator (docs/conventions.md): s_k gains
``controller.outside_action_score`` at the memory x_T after the last real observation (for the softmax,
-psi(. | x_T) in row x_T); its exact expectation is ``evaluate(..., gradient="biased")``.

Categorical secrets (:mod:`exact.model.secret`): h(z_k) becomes H(C | Y = y_k) of the class posterior, and P(C = c) is
estimated by the mean posterior of class c. Where the observer's beliefs depend on theta (``observer=
"observations"``, the actions hidden; a controller on the product state), y_k is what the observer sees, s_k the
score of its marginal P_theta(y_k) (the hidden actions summed over), and each term gains the gradient through the
posterior: grad H ~ (1/M) sum_k [(h_k - b_k) s_k + grad H(C | Y = y_k)], likewise for P with w_k, both from the
per-call passes restricted to the sampled y_k (:func:`exact.engines.percall.sequence_terms`). Unbiased: the mean of
h(y) s(y) + grad h(y) over y ~ P_theta is sum_y grad [P_theta(y) h(y)] = grad H.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from .._validation import choice, parameter_array, real_number, whole_number
from .._validation import entropy_unit as check_entropy_unit
from ..errors import InvalidArgument, InvalidModel
from ..model.controllers import FiniteStateController, SoftmaxController, controller_reads
from ..model.product import ProductPOMDP
from ..model.time import TimeConvention, product_convention
from .operators import ClosedLoopOperators, categorical_entropy_nats
from .percall import DEFAULT_OBSERVER, beliefs_depend_on_theta, check_observer, sequence_terms
from .result import LN2, GradientResult

BASELINES = (None, "leave-one-out")
SUCCESS_ESTIMATORS = ("posterior", "indicator")
GRADIENTS = ("true", "biased")
#: Most sequences one estimate draws (more would take hours; a larger count is a mistake).
MAX_SAMPLES = 100_000_000
#: Sequences drawn in one vectorised pass: M samples are drawn in chunks of this size (their (chunk, states) arrays
#: stay in cache: about 4x the samples per second of one pass at M = 10^5 on the example), each from its own stream
#: (:func:`sample_streams`), so that any number of workers draws the same samples (:mod:`exact.engines.distributed.graph`).
SAMPLE_CHUNK = 4096


def _check_samples(samples) -> int:
    if isinstance(samples, float):  # a float count is a mistake even when integral
        raise InvalidArgument(f"samples must be a whole number >= 2 (standard errors need two); got {samples!r}")
    return whole_number(samples, "samples", least=2, most=MAX_SAMPLES, where="(standard errors need two)")


def generator(rng: np.random.Generator | int | None) -> np.random.Generator:
    """``numpy.random.default_rng(rng)`` for a Generator (used as is), a seed >= 0 or None (fresh entropy); anything
    else raises :class:`~exact.errors.InvalidArgument` naming it."""
    if rng is None or isinstance(rng, np.random.Generator):
        return np.random.default_rng(rng)
    if isinstance(rng, bool) or not isinstance(rng, (int, np.integer)) or rng < 0:
        raise InvalidArgument(f"rng must be a numpy.random.Generator, a whole-number seed >= 0 or None; got {rng!r}")
    return np.random.default_rng(int(rng))


def sample_streams(samples: int, rng: np.random.Generator | int | None) -> list[tuple[int, np.random.SeedSequence]]:
    """The chunks of a draw of ``samples`` sequences: chunk c holds min(SAMPLE_CHUNK, M - c SAMPLE_CHUNK) samples,
    drawn from ``default_rng(s_c)`` with s_c the c-th of ``SeedSequence.spawn`` of the seed: ``SeedSequence(seed)``
    for a seed, a Generator's own seed sequence (each call spawns new children, so successive draws from one
    Generator are independent), fresh entropy for None. The samples are a function of the seed alone, however the
    chunks are shared out."""
    M = _check_samples(samples)
    count = -(-M // SAMPLE_CHUNK)
    sizes = [min(SAMPLE_CHUNK, M - c * SAMPLE_CHUNK) for c in range(count)]
    rng = generator(rng)
    seed_sequence = getattr(rng.bit_generator, "seed_seq", None)
    if not isinstance(seed_sequence, np.random.SeedSequence):  # a bit generator seeded otherwise: seed from it
        seed_sequence = np.random.SeedSequence(rng.integers(0, 2**63, size=4).tolist())
    return list(zip(sizes, seed_sequence.spawn(count)))


class _RowSampler:
    """Inverse-CDF draws from many probability rows at once. Row r's cumulative sums, scaled to end at exactly 1 and
    offset by r, are one sorted array of keys; a draw from row r with u ~ U[0, 1) is the first key above r + u, so a
    single ``searchsorted`` serves a different row for every sample. ``rows``: a sparse or dense (R, K) array."""

    def __init__(self, rows) -> None:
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

    def draw(self, rows: np.ndarray, uniforms: np.ndarray) -> np.ndarray:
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

    states: np.ndarray
    actions: np.ndarray
    observations: np.ndarray
    memory: np.ndarray
    class_posterior: np.ndarray
    secret_posterior: np.ndarray
    success_posterior: np.ndarray
    secret_class: np.ndarray
    secret: np.ndarray
    success: np.ndarray
    log_probability: np.ndarray
    horizon: int
    convention: TimeConvention
    posterior_terms: dict | None = None

    @property
    def samples(self) -> int:
        return len(self.log_probability)

    @property
    def entropy_nats(self) -> np.ndarray:
        """H(C | Y = y_k) in nats, per sample (h(z_k) for the bit)."""
        return categorical_entropy_nats(self.class_posterior)


class Sampler:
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

    def _move_forward(self, alpha: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """alpha_k <- alpha_k Delta^{a_k}, grouped by action (sparse products: single-threaded, and cheaper than
        dense BLAS for these sparse rows on a loaded machine)."""
        moved = np.empty_like(alpha)
        for i, a in enumerate(self.act):
            rows = np.flatnonzero(actions == i)
            if rows.size:
                moved[rows] = self.ops.moved(alpha[rows], a)
        return moved

    def draw(self, theta: np.ndarray, samples: int, rng: np.random.Generator | int | None = None) -> SampleBatch:
        """``samples`` sequences drawn from P_theta (see :class:`SampleBatch`), seeded by ``rng`` (a Generator, a
        seed, or None for fresh entropy): the chunks of :func:`sample_streams`, in order."""
        return self.batch(theta, self.draw_chunks(theta, sample_streams(samples, rng)))

    def draw_chunks(self, theta: np.ndarray, streams: list[tuple[int, np.random.SeedSequence]]) -> list[dict]:
        """The arrays of :class:`SampleBatch` for each chunk (size, seed sequence) of :func:`sample_streams`."""
        psi = self.controller.action_probabilities(theta)
        with np.errstate(divide="ignore"):  # psi may underflow to 0 for large theta; such actions are never drawn
            policy, log_psi = _RowSampler(psi), np.log(psi)
        return [self._draw_chunk(policy, log_psi, size, np.random.default_rng(seed)) for size, seed in streams]

    def batch(self, theta: np.ndarray, chunks: list[dict]) -> SampleBatch:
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

    def _draw_chunk(self, policy: _RowSampler, log_psi: np.ndarray, M: int, rng: np.random.Generator) -> dict:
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
            if self.convention.moves(t, D):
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

    def scores(self, theta: np.ndarray, batch: SampleBatch, gradient: str = "true") -> sp.csr_array:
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

    def estimate(
        self,
        theta: np.ndarray,
        samples: int,
        rng: np.random.Generator | int | None = None,
        *,
        alpha: float = 1.0,
        entropy_unit: str = "bits",
        gradient: str = "true",
        baseline: str | None = None,
        success_estimator: str = "posterior",
        draw: Callable[[np.ndarray, int, object], SampleBatch] | None = None,
    ) -> SampledEvaluation:
        """Draw ``samples`` sequences and estimate H, P, P(Z_T = 1), both gradients and the objective H - alpha P
        (eq. 3) with their standard errors (module docstring); options as :func:`estimate`. ``draw``: what draws
        them (default :meth:`draw`; :func:`exact.engines.distributed.graph.estimate_distributed` passes its own, which draws the
        same samples on a cluster's workers)."""
        choice(baseline, "baseline", BASELINES)
        choice(success_estimator, "success_estimator", SUCCESS_ESTIMATORS)
        check_entropy_unit(entropy_unit)
        if baseline is not None and gradient == "biased":
            raise InvalidArgument(
                "a baseline keeps the estimate's mean only for a score of mean 0; the authors' "
                "biased score (gradient='biased') has a non-zero mean, so it is used without a "
                "baseline"
            )
        alpha = real_number(alpha, "alpha")
        theta = parameter_array(theta)
        batch = (draw or self.draw)(theta, samples, rng)
        scores = self.scores(theta, batch, gradient)
        squared = scores.copy()
        squared.data **= 2
        shape = self.controller.parameter_shape
        h = batch.entropy_nats
        w = batch.success_posterior if success_estimator == "posterior" else batch.success.astype(float)
        objective_values = (h if entropy_unit == "nats" else h / LN2) - alpha * w
        entropy, success, secret = (mean_estimate(f) for f in (h, w, batch.secret_posterior))
        classes = [mean_estimate(f) for f in batch.class_posterior.T]
        terms = batch.posterior_terms
        if terms is not None and success_estimator != "posterior":
            raise InvalidArgument(
                "where the observer's beliefs depend on theta, P(W_T = 1) is estimated from the "
                "posterior (success_estimator='posterior')"
            )
        extra = (
            (None, None, None)
            if terms is None
            else (
                terms["entropy_gradient"],
                terms["success_gradient"],
                (terms["entropy_gradient"] if entropy_unit == "nats" else terms["entropy_gradient"] / LN2)
                - alpha * terms["success_gradient"],
            )
        )
        grad_h, grad_w, grad_objective = (
            _score_function(scores, squared, f, shape, baseline, posterior)
            for f, posterior in zip((h, w, objective_values), extra)
        )
        return SampledEvaluation(
            entropy_nats=entropy.value,
            success_probability=success.value,
            secret_probability=secret.value,
            entropy_gradient_nats=grad_h.value,
            success_gradient=grad_w.value,
            entropy_nats_se=entropy.standard_error,
            success_probability_se=success.standard_error,
            secret_probability_se=secret.standard_error,
            entropy_gradient_nats_se=grad_h.standard_error,
            success_gradient_se=grad_w.standard_error,
            objective_se=mean_estimate(objective_values).standard_error,
            objective_gradient_se=grad_objective.standard_error,
            samples=batch.samples,
            horizon=self.horizon,
            convention=self.convention,
            alpha=float(alpha),
            entropy_unit=entropy_unit,
            gradient=gradient,
            baseline=baseline,
            success_estimator=success_estimator,
            class_names=self.product.secret_classes.names,
            class_probabilities=tuple(c.value for c in classes),
            class_probabilities_se=tuple(c.standard_error for c in classes),
        )


def _edge_scores(controller: FiniteStateController, theta: np.ndarray) -> sp.csr_array:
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


def _outside_scores(controller: FiniteStateController, theta: np.ndarray) -> sp.csr_array:
    """Row x = ``controller.outside_action_score`` for weight 1 at memory x (the authors' term, docs/conventions.md),
    flattened; one call for a softmax controller (row-local), one per memory state otherwise."""
    if not hasattr(controller, "outside_action_score"):
        raise InvalidModel(
            f"gradient='biased' needs a controller with outside_action_score; {type(controller).__name__} has none"
        )
    X = controller.n_memory
    if isinstance(controller, SoftmaxController):
        table = controller.outside_action_score(theta, np.ones(X))  # (X, A), row x for memory x
        A = table.shape[1]
        r = np.repeat(np.arange(X), A)
        return sp.csr_array((table.ravel(), (r, np.arange(X * A))), shape=(X, X * A))
    return sp.csr_array(np.array([np.ravel(controller.outside_action_score(theta, np.eye(X)[x])) for x in range(X)]))


@dataclass(frozen=True)
class Estimate:
    """A Monte-Carlo estimate: ``value`` (a float or an array) and its ``standard_error`` (same shape), from
    ``samples`` sequences."""

    value: float | np.ndarray
    standard_error: float | np.ndarray
    samples: int


def mean_estimate(values: np.ndarray) -> Estimate:
    """(1/M) sum_k f_k with standard error std(f, ddof=1) / sqrt(M)."""
    values = np.asarray(values, dtype=float)
    M = _check_samples(len(values))
    return Estimate(float(values.mean()), float(values.std(ddof=1) / math.sqrt(M)), M)


def _score_function(scores, squared, values, shape, baseline, posterior=None) -> Estimate:
    """(1/M) sum_k c_k s_k, c_k = f_k (no baseline) or f_k - b_k (leave-one-out mean b_k), with the entrywise
    standard error of the per-sample terms g_k = c_k s_k: sqrt((sum_k g_k^2 - M mean^2) / (M - 1) / M); ``scores``
    and ``squared`` (its entrywise square) are sparse (M, parameters). ``posterior`` (dense (M, parameters), where
    the beliefs depend on theta): grad f(y_k) through the posterior, added to each term, g_k = c_k s_k + grad f_k."""
    M = len(values)
    weights = values if baseline is None else values - (values.sum() - values) / (M - 1)
    if posterior is not None:
        terms = scores.toarray() * weights[:, None] + posterior
        return Estimate(terms.mean(axis=0).reshape(shape), (terms.std(axis=0, ddof=1) / math.sqrt(M)).reshape(shape), M)
    mean = scores.T @ weights / M
    second = squared.T @ weights**2
    variance = np.maximum(second - M * mean**2, 0.0) / (M - 1)
    return Estimate(mean.reshape(shape), np.sqrt(variance / M).reshape(shape), M)


def score_function_estimate(
    scores: sp.sparray | np.ndarray, values: np.ndarray, *, baseline: str | None = None
) -> Estimate:
    """The score-function estimate (1/M) sum_k (f_k - b_k) s_k of grad E[f(y)] (Lemma 1, Prop. 5), b_k = 0 or the
    leave-one-out mean of the other f_j (``baseline="leave-one-out"``); ``scores`` is (M, parameters), row k = s_k
    (e.g. :meth:`Sampler.scores`); ``values[k]`` = f_k. The value is flat, in the scores' column order."""
    choice(baseline, "baseline", BASELINES)
    values = np.asarray(values, dtype=float)
    scores = sp.csr_array(scores)
    if scores.shape[0] != len(values):
        raise InvalidModel(f"scores has {scores.shape[0]} rows; there are {len(values)} values (one per sample)")
    _check_samples(len(values))
    squared = scores.copy()
    squared.data **= 2
    return _score_function(scores, squared, values, (scores.shape[1],), baseline)


@dataclass(frozen=True, kw_only=True)
class SampledEvaluation(GradientResult):
    """Monte-Carlo estimates for one (product, controller, theta, horizon, convention), with standard errors.

    The fields without ``_se`` have the meaning (and units) of the same fields of :class:`~exact.engines.result.Evaluation`;
    each ``<field>_se`` is the standard error of ``<field>``. ``objective_se`` and ``objective_gradient_se`` are in
    ``entropy_unit``. ``samples`` = M; ``gradient`` ('true' or 'biased'), ``baseline`` (None or 'leave-one-out') and
    ``success_estimator`` ('posterior' or 'indicator') say which estimators were used; ``class_probabilities``
    (P(C = c), Rao-Blackwellised) and ``class_probabilities_se`` are per class of ``class_names``.
    """

    entropy_nats_se: float
    success_probability_se: float
    secret_probability_se: float
    entropy_gradient_nats_se: NDArray[np.float64]
    success_gradient_se: NDArray[np.float64]
    objective_se: float
    objective_gradient_se: NDArray[np.float64]
    samples: int
    engine: str = "sampled"
    baseline: str | None = None
    success_estimator: str = "posterior"
    class_probabilities_se: tuple[float, ...] = ()

    @property
    def entropy_bits_se(self) -> float:
        return self.entropy_nats_se / LN2

    def to_dict(self) -> dict:
        """Plain JSON-ready dict: the keys of ``Evaluation.to_dict`` that samples can estimate (not ``sequences``
        nor ``total_probability``), the standard errors and the estimator settings; arrays as nested lists."""
        out = {}
        for name in _DICT_KEYS:
            value = getattr(self, name)
            out[name] = value.tolist() if isinstance(value, np.ndarray) else getattr(value, "value", value)
        out["class_probabilities"] = dict(zip(self.class_names, self.class_probabilities))
        out["class_probabilities_se"] = dict(zip(self.class_names, self.class_probabilities_se))
        return out


_DICT_KEYS = (
    "entropy_bits",
    "entropy_nats",
    "success_probability",
    "secret_probability",
    "objective",
    "entropy_bits_se",
    "entropy_nats_se",
    "success_probability_se",
    "secret_probability_se",
    "objective_se",
    "alpha",
    "entropy_unit",
    "samples",
    "horizon",
    "convention",
    "engine",
    "gradient",
    "baseline",
    "success_estimator",
    "entropy_gradient",
    "success_gradient",
    "objective_gradient",
    "objective_gradient_se",
)


def sample_sequences(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: np.ndarray,
    horizon: int,
    samples: int,
    *,
    convention: TimeConvention | str | None = None,
    rng: np.random.Generator | int | None = None,
) -> SampleBatch:
    """``samples`` sequences drawn at once from P_theta (see :class:`SampleBatch` and the module docstring)."""
    return Sampler(product, controller, horizon, convention).draw(theta, samples, rng)


def estimate(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: np.ndarray,
    horizon: int,
    *,
    samples: int = 1000,
    rng: np.random.Generator | int | None = None,
    convention: TimeConvention | str | None = None,
    observer: str = DEFAULT_OBSERVER,
    **options,
) -> SampledEvaluation:
    """Monte-Carlo H(Z_T|Y), P(W_T=1), P(Z_T=1), their gradients and the objective H - alpha P from ``samples``
    fresh sequences (paper, Section IV, last equations, with W for the paper's Z in the task gradient), each with its
    standard error; the counterpart of :func:`exact.engines.tree.evaluate_tree`.

    ``rng``: a ``numpy.random.Generator``, a seed, or None (fresh entropy). ``options`` (see
    :meth:`Sampler.estimate`): ``alpha`` and ``entropy_unit`` as for ``evaluate``; ``success_estimator``:
    'posterior' (Rao-Blackwellised, w_k = P(W_T=1|y_k), the default) or 'indicator' (1[v_T in F]); ``baseline``:
    None (the paper's estimator) or 'leave-one-out'; ``gradient``: 'true', or 'biased' for the authors' estimator
    (transition-last only). ``observer``: ``"observations"`` hides the actions from the observer; there, and for a
    controller on the product state, each sample's posterior and its gradient come from the per-call passes
    (:func:`exact.engines.percall.sequence_terms`): grad H ~ (1/M) sum_k [(h_k - b_k) s_k + grad H(C | y_k)], s_k the
    score of the observer's y_k (module docstring; docs/estimators.md).
    """
    return Sampler(product, controller, horizon, convention, observer).estimate(theta, samples, rng, **options)


__all__ = [
    "BASELINES",
    "Estimate",
    "GRADIENTS",
    "SAMPLE_CHUNK",
    "SUCCESS_ESTIMATORS",
    "SampleBatch",
    "SampledEvaluation",
    "Sampler",
    "estimate",
    "generator",
    "mean_estimate",
    "sample_sequences",
    "sample_streams",
    "score_function_estimate",
]
