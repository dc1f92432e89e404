"""Monte-Carlo estimates of H(C | Y), P(W_T = 1) and their gradients from M sampled sequences (paper, Section IV,
last equations), each with its standard error. The sequences are drawn by :mod:`exact.engines.sampling`; the exact
engine (:mod:`exact.engines.tree`) is their oracle, and this module is never used by it.

Estimators, for y_1..y_M i.i.d. ~ P_theta, z_k = P(Z_T = 1 | y_k), w_k = P(W_T = 1 | y_k) and the score s_k =
grad log P_theta(y_k) = sum_t grad log psi(a_t | x_t) (Prop. 3):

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
from typing import TypedDict, Unpack

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from .._validation import choice, parameter_array, real_number
from .._validation import entropy_unit as check_entropy_unit
from ..errors import InvalidArgument, InvalidModel
from ..model.controllers import FiniteStateController
from ..model.product import ProductPOMDP
from ..model.time import TimeConvention
from .percall import DEFAULT_OBSERVER
from .result import LN2, GradientResult
from .sampling import (
    GRADIENTS,
    MAX_SAMPLES,
    SAMPLE_CHUNK,
    SampleBatch,
    Seeds,
    SequenceSampler,
    check_samples,
    generator,
    sample_sequences,
    sample_streams,
)

BASELINES = (None, "leave-one-out")
SUCCESS_ESTIMATORS = ("posterior", "indicator")
#: What draws a :class:`~exact.engines.sampling.SampleBatch`: ``draw(theta, samples, rng)``.
Draw = Callable[[NDArray[np.float64], int, Seeds], SampleBatch]


class EstimatorOptions(TypedDict, total=False):
    """The options of :meth:`Sampler.estimate` and :func:`estimate` (see :func:`estimate`)."""

    alpha: float
    entropy_unit: str
    gradient: str
    baseline: str | None
    success_estimator: str


class Sampler(SequenceSampler):
    """A :class:`~exact.engines.sampling.SequenceSampler` that also estimates: :meth:`estimate` draws M sequences
    and returns the estimates of the module docstring."""

    def estimate(
        self,
        theta: NDArray[np.float64],
        samples: int,
        rng: Seeds = None,
        *,
        alpha: float = 1.0,
        entropy_unit: str = "bits",
        gradient: str = "true",
        baseline: str | None = None,
        success_estimator: str = "posterior",
        draw: Draw | None = None,
    ) -> SampledEvaluation:
        """Draw ``samples`` sequences and estimate H, P, P(Z_T = 1), both gradients and the objective H - alpha P
        (eq. 3) with their standard errors (module docstring); options as :func:`estimate`. ``draw``: what draws
        them (default :meth:`draw`; :func:`exact.engines.distributed.sampling.estimate_distributed` passes its own,
        which draws the same samples on a cluster's workers)."""
        choice(baseline, "baseline", BASELINES)
        choice(success_estimator, "success_estimator", SUCCESS_ESTIMATORS)
        check_entropy_unit(entropy_unit)
        if baseline is not None and gradient == "biased":
            raise InvalidArgument(
                "a baseline keeps the estimate's mean only for a score of mean 0; the authors' "
                "biased score (gradient='biased') has a non-zero mean, so it is used without a "
                "baseline"
            )
        weight = float(real_number(alpha, "alpha"))
        theta = parameter_array(theta)
        batch = (draw or self.draw)(theta, samples, rng)
        scores = self.scores(theta, batch, gradient)
        if batch.posterior_terms is not None and success_estimator != "posterior":
            raise InvalidArgument(
                "where the observer's beliefs depend on theta, P(W_T = 1) is estimated from the "
                "posterior (success_estimator='posterior')"
            )
        settings = EstimatorOptions(
            alpha=weight,
            entropy_unit=entropy_unit,
            gradient=gradient,
            baseline=baseline,
            success_estimator=success_estimator,
        )
        return _estimates(batch, scores, self.controller.parameter_shape, self.product.secret_classes.names, settings)


def _estimates(
    batch: SampleBatch,
    scores: sp.csr_array,
    shape: tuple[int, ...],
    class_names: tuple[str, ...],
    settings: EstimatorOptions,
) -> SampledEvaluation:
    """The estimates of the module docstring from the drawn ``batch`` and its ``scores`` (sparse (M, parameters))."""
    alpha, unit, baseline = settings["alpha"], settings["entropy_unit"], settings["baseline"]
    squared = scores.copy()
    squared.data **= 2
    h = batch.entropy_nats
    w = batch.success_posterior if settings["success_estimator"] == "posterior" else batch.success.astype(float)
    objective_values = (h if unit == "nats" else h / LN2) - alpha * w
    entropy, success, secret = (mean_estimate(f) for f in (h, w, batch.secret_posterior))
    classes = [mean_estimate(f) for f in batch.class_posterior.T]
    terms = batch.posterior_terms
    extra: tuple[NDArray[np.float64] | None, ...] = (None, None, None)
    if terms is not None:  # the gradients through the observer's posteriors
        grad_entropy = terms["entropy_gradient"] if unit == "nats" else terms["entropy_gradient"] / LN2
        extra = (terms["entropy_gradient"], terms["success_gradient"], grad_entropy - alpha * terms["success_gradient"])
    grad_h, grad_w, grad_objective = (
        _score_function(scores, squared, f, shape, baseline, posterior)
        for f, posterior in zip((h, w, objective_values), extra, strict=True)
    )
    return SampledEvaluation(
        entropy_nats=float(entropy.value),
        success_probability=float(success.value),
        secret_probability=float(secret.value),
        entropy_gradient_nats=np.asarray(grad_h.value),
        success_gradient=np.asarray(grad_w.value),
        entropy_nats_se=float(entropy.standard_error),
        success_probability_se=float(success.standard_error),
        secret_probability_se=float(secret.standard_error),
        entropy_gradient_nats_se=np.asarray(grad_h.standard_error),
        success_gradient_se=np.asarray(grad_w.standard_error),
        objective_se=float(mean_estimate(objective_values).standard_error),
        objective_gradient_se=np.asarray(grad_objective.standard_error),
        samples=batch.samples,
        horizon=batch.horizon,
        convention=batch.convention,
        alpha=alpha,
        entropy_unit=unit,
        gradient=settings["gradient"],
        baseline=baseline,
        success_estimator=settings["success_estimator"],
        class_names=class_names,
        class_probabilities=tuple(float(c.value) for c in classes),
        class_probabilities_se=tuple(float(c.standard_error) for c in classes),
    )


@dataclass(frozen=True)
class Estimate:
    """A Monte-Carlo estimate: ``value`` (a float or an array) and its ``standard_error`` (same shape), from
    ``samples`` sequences."""

    value: float | NDArray[np.float64]
    standard_error: float | NDArray[np.float64]
    samples: int


def mean_estimate(values: NDArray[np.float64]) -> Estimate:
    """(1/M) sum_k f_k with standard error std(f, ddof=1) / sqrt(M)."""
    values = np.asarray(values, dtype=float)
    M = check_samples(len(values))
    return Estimate(float(values.mean()), float(values.std(ddof=1) / math.sqrt(M)), M)


def _score_function(
    scores: sp.csr_array,
    squared: sp.csr_array,
    values: NDArray[np.float64],
    shape: tuple[int, ...],
    baseline: str | None,
    posterior: NDArray[np.float64] | None = None,
) -> Estimate:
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
    scores: sp.sparray | NDArray[np.float64], values: NDArray[np.float64], *, baseline: str | None = None
) -> Estimate:
    """The score-function estimate (1/M) sum_k (f_k - b_k) s_k of grad E[f(y)] (Lemma 1, Prop. 5), b_k = 0 or the
    leave-one-out mean of the other f_j (``baseline="leave-one-out"``); ``scores`` is (M, parameters), row k = s_k
    (e.g. :meth:`Sampler.scores`); ``values[k]`` = f_k. The value is flat, in the scores' column order."""
    choice(baseline, "baseline", BASELINES)
    values = np.asarray(values, dtype=float)
    scores = sp.csr_array(scores)
    if scores.shape[0] != len(values):
        raise InvalidModel(f"scores has {scores.shape[0]} rows; there are {len(values)} values (one per sample)")
    check_samples(len(values))
    squared = scores.copy()
    squared.data **= 2
    return _score_function(scores, squared, values, (scores.shape[1],), baseline)


@dataclass(frozen=True, kw_only=True)
class SampledEvaluation(GradientResult):
    """Monte-Carlo estimates for one (product, controller, theta, horizon, convention), with standard errors.

    The fields without ``_se`` have the meaning (and units) of the same fields of
    :class:`~exact.engines.result.Evaluation`; each ``<field>_se`` is the standard error of ``<field>``.
    ``objective_se`` and ``objective_gradient_se`` are in ``entropy_unit``. ``samples`` = M; ``gradient`` ('true' or
    'biased'), ``baseline`` (None or 'leave-one-out') and ``success_estimator`` ('posterior' or 'indicator') say which
    estimators were used; ``class_probabilities`` (P(C = c), Rao-Blackwellised) and ``class_probabilities_se`` are
    per class of ``class_names``.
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
        """The standard error of ``entropy_bits``."""
        return self.entropy_nats_se / LN2

    def to_dict(self) -> dict[str, object]:
        """Plain JSON-ready dict: the keys of ``Evaluation.to_dict`` that samples can estimate (not ``sequences``
        nor ``total_probability``), the standard errors and the estimator settings; arrays as nested lists."""
        out: dict[str, object] = {}
        for name in _DICT_KEYS:
            value = getattr(self, name)
            out[name] = value.tolist() if isinstance(value, np.ndarray) else getattr(value, "value", value)
        out["class_probabilities"] = dict(zip(self.class_names, self.class_probabilities, strict=True))
        out["class_probabilities_se"] = dict(zip(self.class_names, self.class_probabilities_se, strict=True))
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


def estimate(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: NDArray[np.float64],
    horizon: int,
    *,
    samples: int = 1000,
    rng: Seeds = None,
    convention: TimeConvention | str | None = None,
    observer: str = DEFAULT_OBSERVER,
    **options: Unpack[EstimatorOptions],
) -> SampledEvaluation:
    """Monte-Carlo estimates of H(C | Y), P(W_T = 1), P(Z_T = 1), their gradients and the objective, with standard
    errors.

    From ``samples`` fresh sequences y_k ~ P_theta (paper, Section IV, last equations, with W for the paper's Z in
    the task gradient): H ~ (1/M) sum_k h(z_k), P ~ (1/M) sum_k w_k, grad H ~ (1/M) sum_k (h(z_k) - b_k) s_k and
    grad P ~ (1/M) sum_k (w_k - b_k) s_k, s_k = grad log P_theta(y_k) (Lemma 1, Props. 3 and 5; module
    docstring); each standard error is the sample standard deviation of the terms over sqrt(M). The counterpart of
    :func:`exact.engines.tree.evaluate_tree`.

    Parameters
    ----------
    product : ProductPOMDP
        The product (it carries its time convention).
    controller : FiniteStateController
        The controller, finite-state or on the product's states.
    theta : numpy.ndarray
        The controller's parameters.
    horizon : int
        T.
    samples : int
        M >= 2, at most :data:`~exact.engines.sampling.MAX_SAMPLES`.
    rng : numpy.random.Generator, int or None
        A generator, a seed, or None (fresh entropy); the samples are a function of the seed alone
        (:func:`~exact.engines.sampling.sample_streams`).
    convention : TimeConvention, str or None
        A check only: it must be the product's.
    observer : str
        ``"observations+actions"`` (the paper's) or ``"observations"`` (the actions hidden); there, and for a
        controller on the product state, each sample's posterior and its gradient come from the per-call passes
        (:func:`exact.engines.percall.sequence_terms`): grad H ~ (1/M) sum_k [(h_k - b_k) s_k + grad H(C | y_k)].
    **options
        ``alpha`` and ``entropy_unit`` as for ``evaluate``; ``success_estimator``: 'posterior' (Rao-Blackwellised,
        w_k = P(W_T=1|y_k), the default) or 'indicator' (1[v_T in F]); ``baseline``: None (the paper's estimator)
        or 'leave-one-out'; ``gradient``: 'true', or 'biased' for the authors' estimator (transition-last only).

    Returns
    -------
    SampledEvaluation
        The estimates and their standard errors (``<field>_se``).

    Raises
    ------
    InvalidArgument
        A bad option, a baseline with the biased score, ``gradient='biased'`` outside transition-last or where the
        beliefs depend on theta, the indicator estimator where the beliefs depend on theta.
    InvalidModel
        A controller that does not fit the product.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> c = problem.controller()
    >>> est = estimate(problem.product, c, c.zero_parameters(), 3, samples=2000, rng=1)
    >>> print(f"H = {est.entropy_bits:.3f} +- {est.entropy_bits_se:.3f} bits")
    H = 0.845 +- 0.007 bits
    """
    return Sampler(product, controller, horizon, convention, observer).estimate(theta, samples, rng, **options)


__all__ = [
    "BASELINES",
    "Draw",
    "Estimate",
    "EstimatorOptions",
    "GRADIENTS",
    "MAX_SAMPLES",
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
