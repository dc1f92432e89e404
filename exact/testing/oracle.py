"""The exact oracle of an estimator's tests: one object holding the exact evaluation and the assertions.

:class:`ExactOracle` is what the pytest plugin's fixture ``exact_oracle`` gives a test (``exact_pytest``): the
exact values of a problem (:meth:`ExactOracle.evaluate`, the merged engine under a node budget), problems from
arrays, and the statistical and Storm assertions of :mod:`exact.testing`, so that a test needs one fixture.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from ..engines.options import EngineOptions
from ..engines.result import Evaluation
from ..model.controllers import FiniteStateController, SoftmaxController
from ..model.problem import Problem
from .arrays import ArrayProblem, from_arrays, gradient_evaluation, product_arrays
from .assertions import assert_estimate_matches, assert_gradient_matches, false_alarm_rate

if TYPE_CHECKING:
    from model_export.checks import CrossCheck


@dataclass(frozen=True)
class ExactOracle:
    """The exact values of problems, under a budget, and the assertions that compare an estimate with them.

    ``engine`` and ``max_nodes`` are passed to :func:`exact.evaluate` (a problem too large for the budget is
    refused with :class:`~exact.errors.EnumerationTooLarge`, never approximated). The assertions are those of
    :mod:`exact.testing` (:func:`~exact.testing.assert_estimate_matches`, ...), as static methods.

    Parameters
    ----------
    engine : str
        The exact engine (default ``"merged"``, the graph of merged beliefs).
    max_nodes : int or None
        Most nodes the merged graph may hold (None: no bound).

    Examples
    --------
    >>> from exact import load_example
    >>> oracle = ExactOracle()
    >>> round(oracle.evaluate(load_example("type-inference"), horizon=0).entropy_bits, 6)
    0.727536
    """

    engine: str = "merged"
    max_nodes: int | None = 2_000_000

    def evaluate(
        self,
        problem: Problem | ArrayProblem,
        theta: ArrayLike | None = None,
        *,
        controller: FiniteStateController | None = None,
        horizon: int | None = None,
        **options: Any,
    ) -> Evaluation:
        """The exact H(C | Y), P(W_T = 1), P(C = c) and both gradients.

        Parameters
        ----------
        problem : Problem or ArrayProblem
            A problem (its controller is ``problem.controller()`` unless given) or a :func:`from_arrays` result
            (its own controller and theta unless given).
        theta : array_like, optional
            Default: the ArrayProblem's theta, else 0 (uniform).
        controller : FiniteStateController, optional
            Default: as above.
        horizon : int, optional
            Default ``problem.horizon``.
        **options
            Further keywords of :func:`exact.evaluate` (``entropy_unit``, ``alpha``, ...).

        Returns
        -------
        Evaluation
            The exact values.

        Raises
        ------
        InvalidArgument
            If the options ask for a value-only or bounded result (``gradient=False``, a ``bound``).
        """
        if isinstance(problem, ArrayProblem):
            controller = problem.controller if controller is None else controller
            theta = problem.theta if theta is None else theta
            problem = problem.problem
        controller = problem.controller() if controller is None else controller
        theta = controller.zero_parameters() if theta is None else np.asarray(theta, dtype=float)
        engine = options.pop("engine", self.engine)
        if isinstance(engine, str):
            engine = EngineOptions(engine=engine, max_nodes=self.max_nodes)
        return gradient_evaluation(
            problem.product,
            controller,
            theta,
            problem.horizon if horizon is None else horizon,
            engine=engine,
            **options,
        )

    from_arrays = staticmethod(from_arrays)
    product_arrays = staticmethod(product_arrays)
    assert_estimate_matches = staticmethod(assert_estimate_matches)
    assert_gradient_matches = staticmethod(assert_gradient_matches)
    false_alarm_rate = staticmethod(false_alarm_rate)

    @staticmethod
    def assert_storm_agrees(
        problem: Problem,
        controller: SoftmaxController | None = None,
        theta: ArrayLike | None = None,
        horizon: int | None = None,
        **options: Any,
    ) -> CrossCheck:
        """:func:`exact.testing.storm.assert_storm_agrees` (imports stormpy on first use)."""
        from .storm import assert_storm_agrees

        return assert_storm_agrees(problem, controller, theta, horizon, **options)


__all__ = ["ExactOracle"]
