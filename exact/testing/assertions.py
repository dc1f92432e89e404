"""Statistical assertions: does a sampled estimate agree with the exact value, up to its own noise?

Each assertion raises :class:`AssertionError` when the gap between an estimate and the exact value is larger than
the noise of an unbiased estimator explains, and states how often it raises on an unbiased one (its false-alarm
rate). The rate is set by one number ``z``, as a two-sided normal test at ``z`` standard errors,

    alpha(z) = P(|N(0, 1)| > z) = erfc(z / sqrt 2)        (z = 5: alpha = 5.7e-7),

:func:`false_alarm_rate`. A property test that checks ``n`` drawn examples raises falsely on an unbiased estimator
with probability at most ``n * alpha``; the default z = 5 keeps that below 1e-4 for n up to a hundred.

- :func:`assert_estimate_matches`: one number, by the normal approximation (``z`` standard errors), or, given the
  number of samples and the range of the per-sample terms, by an empirical Bernstein bound that holds for every
  distribution of bounded terms (rare sequences included, where a standard error estimated from the samples is
  too small);
- :func:`assert_gradient_matches`: an array (a gradient) at the same family-wise rate alpha(z), either per
  component with the Bonferroni correction (alpha / k for each of the k components) or by one chi-square test of
  the whole gap against the estimate's covariance.
"""

from __future__ import annotations

import math
from typing import SupportsFloat

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special

from ..errors import InvalidArgument

#: The default number of standard errors: a false-alarm rate of erfc(5 / sqrt 2) = 5.7e-7 per assertion.
DEFAULT_Z = 5.0
#: Absolute slack for float rounding (an estimate whose samples all agree has standard error 0).
DEFAULT_ATOL = 1e-12
METHODS = ("per-component", "chi-square")


def false_alarm_rate(z: float = DEFAULT_Z) -> float:
    """The false-alarm rate of the assertions at ``z``, the two-sided normal tail.

    alpha(z) = P(|N(0, 1)| > z) = erfc(z / sqrt 2).

    Parameters
    ----------
    z : float
        The threshold in standard errors, > 0.

    Returns
    -------
    float
        alpha(z), in (0, 1).

    Raises
    ------
    InvalidArgument
        If ``z`` is not a positive finite number.

    Examples
    --------
    >>> round(false_alarm_rate(2.0), 4)
    0.0455
    >>> f"{false_alarm_rate(5.0):.2g}"
    '5.7e-07'
    """
    return math.erfc(_positive(z, "z") / math.sqrt(2.0))


def assert_estimate_matches(
    estimate: float,
    standard_error: float,
    exact: float,
    z: float = DEFAULT_Z,
    *,
    samples: int | None = None,
    value_range: float | None = None,
    atol: float = DEFAULT_ATOL,
) -> float:
    """Raise AssertionError unless ``estimate`` is within the noise of an unbiased estimator of ``exact``.

    Normal approximation (the default): the estimate passes when

        |estimate - exact| <= z * standard_error + atol.

    For the mean of M i.i.d. terms with the sample standard error std(ddof=1) / sqrt(M), the false-alarm rate is
    alpha(z) = erfc(z / sqrt 2) as M grows (central limit theorem; 5.7e-7 at z = 5). For small M, or terms whose
    distribution has rare large values (an observation sequence of probability below 1 / M with an unusual
    posterior), the sampled standard error can be far too small, and the rate is then higher.

    Bounded terms (``samples`` = M and ``value_range`` = R given, every term in an interval of width R, as
    H(C | Y = y) lies in [0, log k]): the empirical Bernstein bound (Maurer and Pontil 2009, Theorem 4, both
    tails) with delta = alpha(z),

        |estimate - exact| <= sqrt(2 log(4 / delta)) * standard_error + 7 R log(4 / delta) / (3 (M - 1)) + atol,

    holds with probability at least 1 - delta for every distribution of the terms: the false-alarm rate is at
    most alpha(z), whatever M.

    Parameters
    ----------
    estimate : float
        The sampled estimate, the mean of the per-sample terms.
    standard_error : float
        Its standard error, std(terms, ddof=1) / sqrt(M).
    exact : float
        The exact value (e.g. ``evaluate(...).entropy_nats``).
    z : float
        The threshold in standard errors (default 5), setting the false-alarm rate alpha(z).
    samples : int, optional
        M, the number of i.i.d. terms; with ``value_range``, selects the bound for bounded terms.
    value_range : float, optional
        R, the width of an interval holding every term.
    atol : float
        Absolute slack for float rounding (default 1e-12).

    Returns
    -------
    float
        The gap |estimate - exact| in units of the tolerance (<= 1 when it passes).

    Raises
    ------
    AssertionError
        If the gap exceeds the tolerance; the message gives the gap, the tolerance and the false-alarm rate.
    InvalidArgument
        If a number is not finite, the standard error or ``atol`` is negative, or only one of ``samples`` and
        ``value_range`` is given.

    Examples
    --------
    >>> round(assert_estimate_matches(0.52, 0.01, 0.5), 3)  # 2 standard errors: passes at z = 5
    0.4
    >>> assert_estimate_matches(0.6, 0.01, 0.5)  # 10 standard errors: a bias
    Traceback (most recent call last):
    ...
    AssertionError: the estimate 0.6 differs from the exact 0.5 by 0.1, more than the tolerance 0.05 (z = 5 ...
    """
    estimate, exact = _finite(estimate, "estimate"), _finite(exact, "exact")
    se = _finite(standard_error, "standard_error", least=0.0)
    atol = _finite(atol, "atol", least=0.0)
    alpha = false_alarm_rate(z)
    if (samples is None) != (value_range is None):
        raise InvalidArgument(
            "samples and value_range go together (the bound for bounded terms needs both); "
            f"got samples={samples!r}, value_range={value_range!r}"
        )
    if samples is None:
        tolerance, how = z * se + atol, f"z = {z:g} standard errors of {se:.3g}"
    else:
        if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 2:
            raise InvalidArgument(f"samples must be a whole number >= 2; got {samples!r}")
        width = _finite(value_range, "value_range", least=0.0)
        log_term = math.log(4.0 / alpha)
        tolerance = math.sqrt(2.0 * log_term) * se + 7.0 * width * log_term / (3.0 * (samples - 1)) + atol
        how = f"empirical Bernstein bound at z = {z:g}, M = {samples}, range {width:g}"
    gap = abs(estimate - exact)
    if not gap <= tolerance:
        raise AssertionError(
            f"the estimate {estimate:.6g} differs from the exact {exact:.6g} by {gap:.3g}, more "
            f"than the tolerance {tolerance:.3g} ({how}; an unbiased estimator fails this with "
            f"probability {alpha:.2g})"
        )
    return gap / tolerance if tolerance > 0 else 0.0


def assert_gradient_matches(
    estimate: ArrayLike,
    standard_error: ArrayLike | None,
    exact: ArrayLike,
    z: float = DEFAULT_Z,
    *,
    method: str = "per-component",
    covariance: ArrayLike | None = None,
    atol: float = DEFAULT_ATOL,
) -> float:
    """Raise AssertionError unless an array estimate (a gradient) agrees with ``exact`` at false-alarm rate alpha(z).

    ``method="per-component"`` (Bonferroni): with k the number of components of positive standard error, each
    must satisfy

        |estimate_i - exact_i| <= z_k * standard_error_i + atol,    z_k = Phi^{-1}(1 - alpha(z) / (2 k)),

    and a component of standard error 0 must equal ``exact`` within ``atol``. The family-wise false-alarm rate is
    at most alpha(z) for any dependence between the components (union bound), and
    1 - (1 - alpha(z) / k)^k ~ alpha(z) for independent ones, in the normal approximation of each component.

    ``method="chi-square"``: with d = estimate - exact and Sigma = ``covariance`` of the estimate (for M i.i.d.
    term vectors g_m, ``np.cov(g, rowvar=False) / M``), the gap passes when

        d^T Sigma^+ d <= chi2_r^{-1}(1 - alpha(z))    and    |d| outside the range of Sigma <= atol,

    r the rank of Sigma (eigenvalues above 1e-10 of the largest; a softmax gradient's rows sum to 0, so Sigma is
    singular and the gap must be too). For normal d ~ N(0, Sigma) the statistic is chi-square with r degrees of
    freedom, so the false-alarm rate is alpha(z); with Sigma estimated from M samples it is slightly higher
    (Hotelling's T^2), and close to alpha(z) for M much larger than r. One test of all components: more power
    than per component against a bias spread over many of them.

    Parameters
    ----------
    estimate, standard_error, exact : array_like
        The estimate, its entrywise standard error and the exact value, of one shape (``standard_error`` is
        unused by the chi-square test and may be None there).
    z : float
        Sets the family-wise false-alarm rate alpha(z) = erfc(z / sqrt 2) (default 5: 5.7e-7).
    method : {"per-component", "chi-square"}
        The test (see above).
    covariance : array_like, optional
        The (k, k) covariance of the flattened estimate; required by the chi-square test.
    atol : float
        Absolute slack for float rounding (default 1e-12).

    Returns
    -------
    float
        The largest per-component gap over its tolerance, or the chi-square statistic over its threshold
        (<= 1 when it passes).

    Raises
    ------
    AssertionError
        If the gap is too large; the message names the worst component (or the statistic) and the rate.
    InvalidArgument
        If the shapes disagree, a number is not finite, a standard error is negative, the method is unknown, or
        the chi-square test has no covariance of shape (k, k).

    Examples
    --------
    >>> assert_gradient_matches([0.11, -0.2], [0.01, 0.02], [0.1, -0.21]) < 1
    True
    >>> assert_gradient_matches([0.2, -0.2], [0.01, 0.02], [0.1, -0.21])
    Traceback (most recent call last):
    ...
    AssertionError: component (0,): the estimate 0.2 differs from the exact 0.1 by 0.1, more than ...
    """
    if method not in METHODS:
        raise InvalidArgument(f"method must be one of {', '.join(METHODS)}; got {method!r}")
    estimate, exact = _finite_array(estimate, "estimate"), _finite_array(exact, "exact")
    if estimate.shape != exact.shape:
        raise InvalidArgument(f"estimate has shape {estimate.shape}; exact has shape {exact.shape}")
    atol = _finite(atol, "atol", least=0.0)
    alpha = false_alarm_rate(z)
    gap = estimate - exact
    if method == "chi-square":
        return _chi_square(gap, covariance, alpha, atol)
    se = _finite_array(standard_error, "standard_error")
    if se.shape != estimate.shape:
        raise InvalidArgument(f"standard_error has shape {se.shape}; estimate has shape {estimate.shape}")
    if (se < 0).any():
        raise InvalidArgument(f"standard_error must be >= 0; it holds {se.min()}")
    k = max(int(np.count_nonzero(se > 0)), 1)
    z_k = math.sqrt(2.0) * float(special.erfcinv(alpha / k))
    tolerance = z_k * se + atol
    ratio = np.abs(gap) / tolerance if atol > 0 else np.where(np.abs(gap) > 0, np.abs(gap) / tolerance, 0.0)
    worst = np.unravel_index(int(np.argmax(ratio)), ratio.shape) if ratio.size else ()
    if ratio.size and not ratio[worst] <= 1.0:
        raise AssertionError(
            f"component {tuple(int(i) for i in worst)}: the estimate {estimate[worst]:.6g} differs from the exact "
            f"{exact[worst]:.6g} by {abs(gap[worst]):.3g}, more than the tolerance {tolerance[worst]:.3g} "
            f"(z_k = {z_k:.3g} standard errors, Bonferroni over k = {k}; an unbiased estimator fails this with "
            f"probability at most {alpha:.2g})"
        )
    return float(ratio.max()) if ratio.size else 0.0


def _chi_square(gap: NDArray[np.float64], covariance: ArrayLike | None, alpha: float, atol: float) -> float:
    """The chi-square test of :func:`assert_gradient_matches`; the statistic over its threshold."""
    if covariance is None:
        raise InvalidArgument("the chi-square test needs the covariance of the estimate (covariance=...)")
    d = gap.ravel()
    sigma = _finite_array(covariance, "covariance")
    if sigma.shape != (d.size, d.size):
        raise InvalidArgument(f"covariance has shape {sigma.shape}; the estimate has {d.size} components")
    values, vectors = np.linalg.eigh((sigma + sigma.T) / 2)
    kept = values > 1e-10 * max(float(values.max(initial=0.0)), 0.0) if values.size else values > 0
    kept &= values > 0
    projected = vectors.T @ d
    outside = float(np.abs(vectors[:, ~kept] @ projected[~kept]).max(initial=0.0))
    if not outside <= atol:
        raise AssertionError(
            f"the gap has a part of size {outside:.3g} where the estimate has no variance (outside "
            f"the range of the covariance), more than atol = {atol:.3g}"
        )
    rank = int(kept.sum())
    if rank == 0:
        return 0.0
    statistic = float(np.sum(projected[kept] ** 2 / values[kept]))
    threshold = float(special.chdtri(rank, alpha))
    if not statistic <= threshold:
        raise AssertionError(
            f"the chi-square statistic of the gap is {statistic:.4g} on {rank} degrees of freedom, "
            f"more than the threshold {threshold:.4g} (an unbiased estimator fails this with "
            f"probability {alpha:.2g})"
        )
    return statistic / threshold


def _positive(value: float, name: str) -> float:
    """``value`` as a float, checked finite and positive."""
    number = _finite(value, name)
    if not number > 0:
        raise InvalidArgument(f"{name} must be positive; got {value!r}")
    return number


def _finite(value: SupportsFloat | str | None, name: str, *, least: float | None = None) -> float:
    """``value`` as a float, checked finite (and >= ``least``)."""
    try:
        if value is None:
            raise TypeError(name)
        number = float(value)
    except (TypeError, ValueError):
        raise InvalidArgument(f"{name} must be a number; got {value!r}") from None
    if isinstance(value, bool) or not math.isfinite(number):
        raise InvalidArgument(f"{name} must be a finite number; got {value!r}")
    if least is not None and number < least:
        raise InvalidArgument(f"{name} must be >= {least:g}; got {value!r}")
    return number


def _finite_array(value: ArrayLike | None, name: str) -> NDArray[np.float64]:
    """``value`` as a float array, checked finite."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidArgument(f"{name} must be an array of numbers") from None
    if not np.isfinite(array).all():
        raise InvalidArgument(f"{name} holds a value that is not finite")
    return array


__all__ = [
    "DEFAULT_ATOL",
    "DEFAULT_Z",
    "METHODS",
    "assert_estimate_matches",
    "assert_gradient_matches",
    "false_alarm_rate",
]
