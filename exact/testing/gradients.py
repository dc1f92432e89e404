"""Central finite differences against a claimed gradient (the package's analogue of ``scipy.optimize.check_grad``)."""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InvalidArgument


def check_gradient(
    function: Callable[[NDArray[np.float64]], float],
    gradient: ArrayLike | Callable[[NDArray[np.float64]], ArrayLike],
    theta: ArrayLike,
    *,
    step: float = 1e-5,
    indices: Iterable[tuple[int, ...]] | None = None,
    floor: float = 1e-4,
) -> tuple[float, NDArray[np.float64]]:
    """Compare ``gradient`` with central finite differences of ``function`` at ``theta``.

    For each checked entry i, with ``h = step``,

        fd[i] = (f(theta + h e_i) - f(theta - h e_i)) / (2 h),
        error[i] = |g[i] - fd[i]| / max(|g[i]|, |fd[i]|, floor),

    so entries smaller than ``floor`` in magnitude are compared absolutely, against ``floor`` (a relative tolerance
    r then allows an absolute error r * floor, where the truncation and rounding errors of the differences
    dominate).

    Parameters
    ----------
    function : callable
        f(theta) -> float.
    gradient : array_like or callable
        The claimed gradient, or a callable that gives it at ``theta``.
    theta : array_like
        The point.
    step : float
        h, > 0.
    indices : iterable of tuple of int, optional
        The entries to check (tuples indexing ``theta``); all by default. The others are NaN in ``fd``.
    floor : float
        The magnitude below which errors are absolute.

    Returns
    -------
    worst : float
        The largest relative error over the checked entries.
    fd : numpy.ndarray
        The central differences, in the shape of ``theta``.

    Raises
    ------
    InvalidArgument
        If the gradient's shape is not theta's, or ``step`` is not positive.

    Examples
    --------
    f(theta) = sum(theta ** 3) has the gradient 3 theta ** 2:

    >>> import numpy as np
    >>> theta = np.array([[0.5, -1.0], [2.0, 0.0]])
    >>> worst, fd = check_gradient(lambda t: float((t**3).sum()), 3 * theta**2, theta)
    >>> bool(worst < 1e-5), fd.round(6).tolist()
    (True, [[0.75, 3.0], [12.0, 0.0]])
    >>> worst, _ = check_gradient(lambda t: float((t**3).sum()), 2 * theta**2, theta)  # a wrong factor
    >>> round(float(worst), 3)
    0.333
    """
    theta = np.array(theta, dtype=float)
    claimed = np.asarray(gradient(theta) if callable(gradient) else gradient, dtype=float)
    if claimed.shape != theta.shape:
        raise InvalidArgument(f"the gradient has shape {claimed.shape}; theta has shape {theta.shape}")
    if not step > 0:
        raise InvalidArgument(f"step must be positive; got {step!r}")
    entries = list(np.ndindex(theta.shape)) if indices is None else [tuple(np.atleast_1d(i)) for i in indices]
    fd = np.full(theta.shape, np.nan)
    worst = 0.0
    for i in entries:
        plus, minus = theta.copy(), theta.copy()
        plus[i] += step
        minus[i] -= step
        fd[i] = (float(function(plus)) - float(function(minus))) / (plus[i] - minus[i])  # the step as rounded
        scale = max(abs(claimed[i]), abs(fd[i]), floor)
        worst = max(worst, abs(claimed[i] - fd[i]) / scale)
    return worst, fd
