"""The result of a controller optimisation and its multi-start: the common fields, the determinism check and the
rounded policy (:func:`exact.optimize.minimize.minimize_objective`'s docstring lists the fields)."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from fractions import Fraction

import numpy as np
from scipy.optimize import OptimizeResult

from .._validation import parameter_array, whole_number
from ..engines.result import Evaluation
from ..engines.sampled import SampledEvaluation
from ..model.controllers import FiniteStateController
from ..model.tabular import TabularController
from ._objective import ExactObjective

#: A policy counts as (numerically) deterministic when every reached memory state gives its likeliest action at
#: least 1 - this (the softmax saturates as theta runs off to infinity; |theta| ~ 14 gives 1 - 1e-6).
DETERMINISTIC_TOLERANCE = 1e-6
#: Rounding the policy to its likeliest actions counts as changing nothing below this change of H (bits) and P.
ROUNDING_TOLERANCE = 1e-9
#: Random starts of a multi-start run are theta ~ N(0, START_SCALE^2), entry by entry.
START_SCALE = 2.0
#: Most descent steps one call accepts (a larger count is a mistake, not a long run).
MAX_ITERATIONS = 10_000_000


class StochasticOptimumWarning(UserWarning):
    """Rounding an optimised policy to its likeliest actions changed H or P by more than 1e-9."""


class ControllerOptimizeResult(OptimizeResult):
    """A :class:`scipy.optimize.OptimizeResult` of the optimizers (its fields: the module docstring of
    :mod:`exact.optimize.minimize`), with :meth:`deterministic_policy`."""

    def deterministic_policy(self) -> TabularController:
        """The likeliest action of psi_x(.) in each memory state (ties: the first action), as a
        :class:`~exact.model.tabular.TabularController` of exact 0/1 probabilities. It is evaluated exactly; the
        :class:`~exact.engines.result.Evaluation` is stored as ``self.deterministic_evaluation``, and a
        :class:`StochasticOptimumWarning` says when rounding changed H or P by more than 1e-9 (a stochastic
        optimum, or a run that stopped before saturating)."""
        policy, ev = rounded_policy(self.__dict__["_objective"], self.x)
        self["deterministic_evaluation"] = ev
        change_h = abs(ev.entropy_bits - self.evaluation.entropy_bits)
        change_p = abs(ev.success_probability - self.evaluation.success_probability)
        if max(change_h, change_p) > ROUNDING_TOLERANCE:
            warnings.warn(
                f"rounding the policy to its likeliest actions changes H by {change_h:.3g} bits and P by "
                f"{change_p:.3g}: the optimum found is stochastic (or not saturated)",
                StochasticOptimumWarning,
                stacklevel=2,
            )
        return policy


def rounded_policy(objective: ExactObjective, theta: np.ndarray) -> tuple[TabularController, Evaluation]:
    """The likeliest action in each memory state (ties: the first) as a 0/1 TabularController, evaluated exactly."""
    controller = objective.controller
    best = controller.action_probabilities(theta).argmax(axis=1)
    width = len(controller.actions)
    rows = [tuple(Fraction(int(i == b)) for i in range(width)) for b in best]
    policy = TabularController(controller, tuple(rows))
    return policy, objective.evaluate_other(policy)


def check_starts(starts: int, seed: int | None) -> np.random.Generator:
    """The random source of the random starts, ``starts`` (>= 1) and ``seed`` (>= 0 or None) checked."""
    whole_number(starts, "starts", least=1, most=MAX_ITERATIONS)
    return np.random.default_rng(None if seed is None else whole_number(seed, "seed", least=0))


def start_points(
    controller: FiniteStateController, theta0: np.ndarray | None, starts: int, seed: int | None
) -> list[np.ndarray]:
    """theta0 (default 0), then ``starts - 1`` draws from N(0, :data:`START_SCALE`^2) with ``seed``."""
    rng = check_starts(starts, seed)
    shape = controller.parameter_shape
    first = np.zeros(shape) if theta0 is None else controller.check_parameters(parameter_array(theta0, "theta0")).copy()
    return [first] + [rng.normal(0.0, START_SCALE, shape) for _ in range(starts - 1)]


def finish(
    result: OptimizeResult,
    controller: FiniteStateController,
    objective: ExactObjective | None,
    ev: Evaluation | SampledEvaluation,
    method: str,
    estimator: str,
    history: list[dict],
) -> ControllerOptimizeResult:
    """The common fields of every result (:mod:`exact.optimize.minimize`); with the exact ``objective``, the
    determinism gap and the change of rounding the policy."""
    out = ControllerOptimizeResult(result)
    out.update(
        x=np.asarray(result.x, dtype=float).reshape(controller.parameter_shape),
        evaluation=ev,
        entropy=ev.entropy,
        success_probability=ev.success_probability,
        history=history,
        method=method,
        estimator=estimator,
    )
    if objective is not None:
        out.__dict__["_objective"] = objective
        psi = objective.controller.action_probabilities(out.x)
        gap = float(np.max(1.0 - psi.max(axis=1)[objective.reached_memory()], initial=0.0))
        _, at_rounded = rounded_policy(objective, out.x)
        change = max(
            abs(at_rounded.entropy_bits - ev.entropy_bits),
            abs(at_rounded.success_probability - ev.success_probability),
        )
        out.update(
            determinism_gap=gap,
            rounding_change=change,
            deterministic=bool(gap <= DETERMINISTIC_TOLERANCE or change <= ROUNDING_TOLERANCE),
        )
    return out


def multistart(
    run: Callable[[np.ndarray], ControllerOptimizeResult],
    starts: list[np.ndarray],
    key: Callable[[ControllerOptimizeResult], object],
    summary: tuple[str, ...] = (),
) -> ControllerOptimizeResult:
    """Run from every start; the best result by ``key`` (ties: the earliest start) with ``runs`` summarising them
    all (the fields ``summary`` names after ``success_probability``)."""
    results = [run(theta) for theta in starts]
    best = min(range(len(results)), key=lambda i: (key(results[i]), i))
    out = results[best]
    if len(results) > 1:
        out["runs"] = [
            {
                "start": i,
                "fun": r.fun,
                "entropy": r.entropy,
                "success_probability": r.success_probability,
                **{name: r[name] for name in summary},
                "nit": r.nit,
                "nfev": r.nfev,
                "success": bool(r.success),
                "message": r.message,
            }
            for i, r in enumerate(results)
        ]
        out["best_start"] = best
    return out


__all__ = [
    "ControllerOptimizeResult",
    "DETERMINISTIC_TOLERANCE",
    "MAX_ITERATIONS",
    "ROUNDING_TOLERANCE",
    "START_SCALE",
    "StochasticOptimumWarning",
    "check_starts",
    "finish",
    "multistart",
    "rounded_policy",
    "start_points",
]
