"""Central finite differences against a claimed gradient (the package's analogue of ``scipy.optimize.check_grad``)."""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np


def check_gradient(
    function: Callable[[np.ndarray], float],
    gradient: np.ndarray | Callable[[np.ndarray], np.ndarray],
    theta: np.ndarray,
    *,
    step: float = 1e-5,
    indices: Iterable[tuple[int, ...]] | None = None,
    floor: float = 1e-4,
) -> tuple[float, np.ndarray]:
    """Compare ``gradient`` (an array, or a callable evaluated at ``theta``) with central differences of ``function``.

    For each checked entry i, ``fd[i] = (f(theta + h e_i) - f(theta - h e_i)) / (2 h)`` with ``h = step``, and the
    relative error is ``|g[i] - fd[i]| / max(|g[i]|, |fd[i]|, floor)``: entries smaller than ``floor`` in magnitude
    are compared absolutely, against ``floor`` (so a relative tolerance ``r`` allows an absolute error ``r * floor``
    there, where the truncation and rounding errors of the differences dominate).

    ``indices``: the entries to check (tuples indexing ``theta``), all by default; the others are NaN in ``fd``.

    Returns ``(max relative error, fd)``, ``fd`` in the shape of ``theta``.
    """
    theta = np.array(theta, dtype=float)
    claimed = np.asarray(gradient(theta) if callable(gradient) else gradient, dtype=float)
    if claimed.shape != theta.shape:
        raise ValueError(f"the gradient has shape {claimed.shape}; theta has shape {theta.shape}")
    if not step > 0:
        raise ValueError(f"step must be positive; got {step!r}")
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
