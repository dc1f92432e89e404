"""The exact H-P front of a controller class: the least H(Z_T | Y) for every level of P(W_T = 1).

Two ways to trace it, both on one compiled :class:`~exact.engines.graph.compiled.SequenceGraph` and exact gradients:

- ``mode="constrained"`` (default): for p on a grid between the P of the least-H controller and the largest P
  found, min H s.t. P >= p (:func:`exact.optimize.constrained.minimize_entropy`, SLSQP), swept upwards warm-started from
  the least-H controller and downwards from the most-successful one; each level keeps the better feasible end.
- ``mode="alpha"``: min H - alpha P for each alpha (:func:`exact.optimize.minimize.minimize_objective`, L-BFGS-B), swept
  in both directions the same way. Where the front is not convex this finds only the points of its convex hull
  (docs/optimize.md shows where on the paper's example): the constrained form reaches the rest.

Every point is re-evaluated exactly at its theta, and only the non-dominated points are kept (no other point has
both lower H and higher P, up to 1e-12), sorted by P: along the front both P and H increase. The optimizers are
local, so this is the best front found from these starts: an upper bound on the true front of the class (the
best any controller can do is bounded from the other side by the belief dynamic programme).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import cast

import numpy as np

from ..engines.dispatch import compile_graph, single_blas_thread
from ..engines.graph.compiled import SequenceGraph
from ..engines.options import DEFAULT_ENGINE, EngineOptions, as_engine_options
from ..errors import InvalidArgument
from ..model.controllers import FiniteStateController
from ..model.product import ProductPOMDP
from ..model.time import product_convention
from ._result import ControllerOptimizeResult
from .constrained import FEASIBILITY_TOLERANCE, maximize_success, minimize_entropy
from .minimize import minimize_objective

#: SLSQP iterations of one constrained solve of the front (a level that does not converge by then keeps what it
#: reached; the sweeps from both ends and the better-of-two rule cover it).
SOLVE_ITERATIONS = 60
#: Points closer than this in both H and P count as one when filtering dominated points.
DOMINANCE_TOLERANCE = 1e-12
MODES = ("constrained", "alpha")


@dataclass(frozen=True)
class FrontPoint:
    """One point: the level (p of the constraint P >= p, or alpha), the exact H (bits and nats) and P at ``theta``,
    and whether its solver reported success."""

    level: float
    entropy_bits: float
    entropy_nats: float
    success_probability: float
    theta: np.ndarray
    solver_success: bool

    def to_dict(self) -> dict:
        return {
            "level": self.level,
            "entropy_bits": self.entropy_bits,
            "entropy_nats": self.entropy_nats,
            "success_probability": self.success_probability,
            "solver_success": self.solver_success,
        }


@dataclass(frozen=True)
class Front:
    """A traced front (:func:`trace_front`): the least H(Z_T | Y) found for each level of P(W_T = 1).

    Parameters
    ----------
    mode : {"constrained", "alpha"}
        How it was traced.
    horizon : int
        T.
    convention : str
        The product's time convention.
    points : tuple of FrontPoint
        The non-dominated points (no other has both lower H and higher P), by increasing P.
    candidates : tuple of FrontPoint
        Every level's best end, dominated or not.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> front = exact.trace_front(problem.product, problem.controller(1), 3, points=2, refinements=0)
    >>> print(front.table())
    | p (P >= p) | H bits | P(W_T = 1) | solver success |
    |---|---|---|---|
    | 0.2750 | 0.647546 | 0.275000 | True |
    | 0.6600 | 1.000000 | 0.660000 | True |
    """

    mode: str
    horizon: int
    convention: str
    points: tuple[FrontPoint, ...]
    candidates: tuple[FrontPoint, ...]

    def table(self) -> str:
        """The points as a Markdown table: the level, H in bits, P and whether the solver reported success."""
        level = "p (P >= p)" if self.mode == "constrained" else "alpha"
        lines = [f"| {level} | H bits | P(W_T = 1) | solver success |", "|---|---|---|---|"]
        lines += [
            f"| {p.level:.4f} | {p.entropy_bits:.6f} | {p.success_probability:.6f} | {p.solver_success} |"
            for p in self.points
        ]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """The front as JSON-ready data (the points' thetas left out)."""
        return {
            "mode": self.mode,
            "horizon": self.horizon,
            "convention": self.convention,
            "points": [p.to_dict() for p in self.points],
            "candidates": [p.to_dict() for p in self.candidates],
        }


def non_dominated(points: list[FrontPoint]) -> list[FrontPoint]:
    """The points no other point dominates (H' <= H and P' >= P, one of them strictly beyond
    :data:`DOMINANCE_TOLERANCE`), by increasing P; of near-equal points, the first."""
    kept: list[FrontPoint] = []
    for i, a in enumerate(points):
        dominated = False
        for j, b in enumerate(points):
            if i == j:
                continue
            better_or_equal = (
                b.entropy_bits <= a.entropy_bits + DOMINANCE_TOLERANCE
                and b.success_probability >= a.success_probability - DOMINANCE_TOLERANCE
            )
            strictly = (
                b.entropy_bits < a.entropy_bits - DOMINANCE_TOLERANCE
                or b.success_probability > a.success_probability + DOMINANCE_TOLERANCE
            )
            if better_or_equal and (strictly or j < i):
                dominated = True
                break
        if not dominated:
            kept.append(a)
    return sorted(kept, key=lambda p: (p.success_probability, p.entropy_bits))


def trace_front(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    *,
    mode: str = "constrained",
    points: int = 21,
    alphas: Sequence[float] | None = None,
    starts: int = 1,
    seed: int | None = 0,
    refinements: int = 5,
    engine: str | EngineOptions = DEFAULT_ENGINE,
    progress: Callable[[int, int], None] | None = None,
) -> Front:
    """Trace the least H(Z_T | Y) for every level of P(W_T = 1) the controller class reaches (module docstring).

    ``mode="constrained"``: min H s.t. P >= p for ``points`` levels of p between the P of the least-H controller
    and the largest P found, then up to ``refinements`` rounds that solve at the midpoints of the largest P-gaps
    (warm-started from both neighbours) while the front has fewer than ``points`` points (levels whose constraint
    is inactive collapse onto one point). ``mode="alpha"``: min H - alpha P for each alpha.

    Parameters
    ----------
    product, controller, horizon
        The problem, the controller and T.
    mode : {"constrained", "alpha"}
        The constrained form, or the sweep of alpha (which finds only the convex hull of the front).
    points : int
        Levels of p (``"constrained"``), or of alpha from 0 to 4 when ``alphas`` is not given.
    alphas : sequence of float or None
        The alphas of ``mode="alpha"``.
    starts, seed
        Multi-start of the two anchor runs (the least H and the largest P).
    refinements : int
        Most rounds of midpoint solves (``"constrained"``).
    engine : str or EngineOptions
        The merged engine and the budgets of its one graph (:func:`exact.compile_graph`).
    progress : callable or None
        ``progress(done, total)`` after each solve of the sweeps.

    Returns
    -------
    Front
        The non-dominated points by increasing P and every level's candidate.

    Raises
    ------
    InvalidArgument
        An unknown mode, fewer than 2 points, bad alphas, or an engine other than the merged one.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> front = exact.trace_front(problem.product, problem.controller(1), 3, points=2, refinements=0)
    >>> [(round(p.entropy_bits, 4), round(p.success_probability, 4)) for p in front.points]
    [(0.6475, 0.275), (1.0, 0.66)]
    """
    convention = product_convention(product)
    if mode not in MODES:
        raise InvalidArgument(f"unknown mode {mode!r} (known: {', '.join(MODES)})")
    if isinstance(points, bool) or not isinstance(points, (int, np.integer)) or points < 2:
        raise InvalidArgument(f"points must be a whole number >= 2; got {points!r}")
    options = as_engine_options(engine)
    if options.bound is not None:
        raise InvalidArgument("trace_front solves on exact values; a bounded graph (bound=N) does not apply")
    with single_blas_thread():
        graph = cast(SequenceGraph, compile_graph(product, controller, horizon, engine=options))
    sweep = _Sweep(product, controller, horizon, graph)
    if mode == "constrained":
        low, high = sweep.anchors(starts, seed)
        levels = np.linspace(low.success_probability, high.success_probability, points)
        candidates = sweep.both_ways(levels, mode, low, high, progress)
        candidates += [sweep.point(levels[0], low), sweep.point(levels[-1], high)]
        sweep.refine(candidates, points, refinements)
    else:
        candidates = sweep.both_ways(_alpha_levels(alphas, points), mode, None, None, progress)
    return Front(
        mode=mode,
        horizon=int(horizon),
        convention=convention.value,
        points=tuple(non_dominated(candidates)),
        candidates=tuple(candidates),
    )


def _alpha_levels(alphas: Sequence[float] | None, points: int) -> np.ndarray:
    """The alphas of ``mode="alpha"``, sorted: ``alphas``, or ``points`` values from 0 to 4."""
    levels = np.linspace(0.0, 4.0, points) if alphas is None else np.asarray(alphas, dtype=float)
    if levels.ndim != 1 or len(levels) < 1 or not np.all(np.isfinite(levels)):
        raise InvalidArgument(f"alphas must be a non-empty list of finite numbers; got {alphas!r}")
    return np.sort(levels)


class _Sweep:
    """The solves of one front, all on one compiled graph: the anchors, a solve at a level (warm-started), the
    better of two results, the exact re-evaluation of a result as a :class:`FrontPoint`."""

    def __init__(
        self, product: ProductPOMDP, controller: FiniteStateController, horizon: int, graph: SequenceGraph
    ) -> None:
        self.problem = (product, controller, horizon)
        self.graph = graph

    def anchors(self, starts: int, seed: int | None) -> tuple[ControllerOptimizeResult, ControllerOptimizeResult]:
        """The least-H controller and the most successful one."""
        low = minimize_entropy(*self.problem, starts=starts, seed=seed, graph=self.graph)
        high = maximize_success(*self.problem, starts=starts, seed=seed, graph=self.graph)
        return low, high

    def solve(self, mode: str, level: float, theta0: np.ndarray | None) -> ControllerOptimizeResult:
        """min H s.t. P >= level (``"constrained"``), or min H - level P (``"alpha"``), from ``theta0``."""
        if mode == "alpha":
            return minimize_objective(*self.problem, alpha=float(level), theta0=theta0, graph=self.graph)
        return minimize_entropy(
            *self.problem,
            min_success=float(min(max(level, 0.0), 1.0)),
            theta0=theta0,
            options={"maxiter": SOLVE_ITERATIONS},
            graph=self.graph,
        )

    @staticmethod
    def better(a: ControllerOptimizeResult, b: ControllerOptimizeResult) -> ControllerOptimizeResult:
        """The feasible one of least value (of both feasible or both not: the least value)."""
        feasible = [r for r in (a, b) if r.get("constraint_violation", 0.0) <= FEASIBILITY_TOLERANCE]
        return min(feasible or (a, b), key=lambda r: r.fun)

    def point(self, level: float, result: ControllerOptimizeResult) -> FrontPoint:
        """``result`` re-evaluated exactly at its theta."""
        with single_blas_thread():
            ev = self.graph.evaluate(result.x)
        return FrontPoint(
            float(level),
            ev.entropy_bits,
            ev.entropy_nats,
            ev.success_probability,
            np.array(result.x),
            bool(result.success),
        )

    def both_ways(
        self,
        levels: np.ndarray,
        mode: str,
        low: ControllerOptimizeResult | None,
        high: ControllerOptimizeResult | None,
        progress: Callable[[int, int], None] | None,
    ) -> list[FrontPoint]:
        """Every level solved downwards from the largest-P end first (feasible all the way: each solution
        satisfies the next, lower level), then upwards from the least-H end, each step warm-started from the
        previous upward solution when it was feasible, else from the downward solution at that level (an
        infeasible warm start makes SLSQP flail); each level keeps the better end."""
        total, done = 2 * len(levels), 0
        down: list[ControllerOptimizeResult] = []
        theta = None if high is None else high.x
        for level in reversed(levels):
            down.insert(0, self.solve(mode, level, theta))
            theta, done = down[0].x, done + 1
            if progress is not None:
                progress(done, total)
        up: list[ControllerOptimizeResult] = []
        theta = None if low is None else low.x
        for i, level in enumerate(levels):
            up.append(self.solve(mode, level, theta))
            feasible = up[-1].get("constraint_violation", 0.0) <= FEASIBILITY_TOLERANCE
            theta = up[-1].x if feasible or mode == "alpha" else down[min(i + 1, len(levels) - 1)].x
            done += 1
            if progress is not None:
                progress(done, total)
        return [self.point(level, self.better(a, b)) for level, a, b in zip(levels, up, down, strict=True)]

    def refine(self, candidates: list[FrontPoint], points: int, refinements: int) -> None:
        """Levels where the constraint is inactive collapse onto one point of a flat stretch: solve at the
        midpoints of the largest P-gaps between the front's points not tried yet (adding to ``candidates``),
        until the front has ``points`` points, no new gap is left, or ``refinements`` rounds have run."""
        tried: set[tuple[float, float]] = set()
        for _ in range(refinements):
            front = non_dominated(candidates)
            missing = points - len(front)
            gaps = [
                (a, b)
                for a, b in zip(front, front[1:], strict=False)
                if (a.success_probability, b.success_probability) not in tried
            ]
            if missing <= 0 or not gaps:
                break
            gaps.sort(key=lambda ab: ab[0].success_probability - ab[1].success_probability)
            for a, b in gaps[:missing]:
                tried.add((a.success_probability, b.success_probability))
                level = (a.success_probability + b.success_probability) / 2
                result = self.better(
                    self.solve("constrained", level, b.theta), self.solve("constrained", level, a.theta)
                )
                candidates.append(self.point(level, result))


__all__ = ["DOMINANCE_TOLERANCE", "Front", "FrontPoint", "MODES", "non_dominated", "trace_front"]
