"""The exact H-P front of a controller class: the least H(Z_T | Y) for every level of P(W_T = 1).

Two ways to trace it, both on one compiled :class:`~exact.engines.graph.compiled.SequenceGraph` and exact gradients:

- ``mode="constrained"`` (default): for p on a grid between the P of the least-H controller and the largest P
  found, min H s.t. P >= p (:func:`exact.optimize.minimize.minimize_entropy`, SLSQP), swept upwards warm-started from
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

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..engines.dispatch import single_blas_thread
from ..engines.graph.budgets import DEFAULT_MAX_NODES
from ..engines.graph.compiled import compile_graph
from ..errors import InvalidArgument
from ..model.controllers import FiniteStateController
from ..model.product import ProductPOMDP
from ..model.time import product_convention
from .minimize import maximize_success, minimize_entropy, minimize_objective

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
    """A traced front: ``points`` (non-dominated, by increasing P) and ``candidates`` (every level's best end,
    dominated or not), in ``mode`` at ``horizon`` under the product's ``convention``."""

    mode: str
    horizon: int
    convention: str
    points: tuple[FrontPoint, ...]
    candidates: tuple[FrontPoint, ...]

    def table(self) -> str:
        level = "p (P >= p)" if self.mode == "constrained" else "alpha"
        lines = [f"| {level} | H bits | P(W_T = 1) | solver success |", "|---|---|---|---|"]
        lines += [
            f"| {p.level:.4f} | {p.entropy_bits:.6f} | {p.success_probability:.6f} | {p.solver_success} |"
            for p in self.points
        ]
        return "\n".join(lines)

    def to_dict(self) -> dict:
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
    alphas=None,
    starts: int = 1,
    seed: int | None = 0,
    max_nodes: int | None = DEFAULT_MAX_NODES,
    max_memory: int | str | None = "auto",
    refinements: int = 5,
    progress: Callable[[int, int], None] | None = None,
) -> Front:
    """Trace the front (module docstring). ``mode="constrained"``: ``points`` levels of p, then up to
    ``refinements`` rounds that solve at the midpoints of the largest P-gaps (warm-started from both neighbours)
    while the front has fewer than ``points`` points (levels whose constraint is inactive collapse onto one point).
    ``mode="alpha"``: ``alphas`` (default ``points`` values from 0 to 4). ``starts``/``seed`` go to the anchor runs
    (the least H and the largest P); ``progress(done, total)`` is called after each solve of the sweeps;
    ``max_nodes`` and ``max_memory`` bound the graph (:func:`~exact.engines.graph.compiled.compile_graph`)."""
    convention = product_convention(product)
    if mode not in MODES:
        raise InvalidArgument(f"unknown mode {mode!r} (known: {', '.join(MODES)})")
    if isinstance(points, bool) or not isinstance(points, (int, np.integer)) or points < 2:
        raise InvalidArgument(f"points must be a whole number >= 2; got {points!r}")
    with single_blas_thread():
        graph = compile_graph(product, controller, horizon, max_nodes=max_nodes, max_memory=max_memory)
    common = dict(graph=graph)

    def point(level: float, result) -> FrontPoint:
        with single_blas_thread():
            ev = graph.evaluate(result.x)  # every point re-evaluated exactly at its theta
        return FrontPoint(
            float(level),
            ev.entropy_bits,
            ev.entropy_nats,
            ev.success_probability,
            np.array(result.x),
            bool(result.success),
        )

    if mode == "constrained":
        low = minimize_entropy(product, controller, horizon, starts=starts, seed=seed, **common)
        high = maximize_success(product, controller, horizon, starts=starts, seed=seed, **common)
        levels = np.linspace(low.success_probability, high.success_probability, points)

        def solve(level, theta0):
            return minimize_entropy(
                product,
                controller,
                horizon,
                min_success=float(min(max(level, 0.0), 1.0)),
                theta0=theta0,
                options={"maxiter": SOLVE_ITERATIONS},
                **common,
            )

        def better(a, b):
            feasible = [r for r in (a, b) if r.constraint_violation <= 1e-8]
            return min(feasible or (a, b), key=lambda r: r.fun)
    else:
        levels = np.linspace(0.0, 4.0, points) if alphas is None else np.asarray(alphas, dtype=float)
        if levels.ndim != 1 or len(levels) < 1 or not np.all(np.isfinite(levels)):
            raise InvalidArgument(f"alphas must be a non-empty list of finite numbers; got {alphas!r}")
        levels = np.sort(levels)
        low = high = None

        def solve(level, theta0):
            return minimize_objective(product, controller, horizon, alpha=float(level), theta0=theta0, **common)

        def better(a, b):
            return min((a, b), key=lambda r: r.fun)

    total, done = 2 * len(levels), 0
    up, down = [None] * len(levels), [None] * len(levels)
    # downwards from the largest-P end first (feasible all the way: each solution satisfies the next, lower
    # level), then upwards from the least-H end, each step warm-started from the previous upward solution when it
    # was feasible, else from the downward solution at that level (an infeasible warm start makes SLSQP flail)
    theta = None if high is None else high.x
    for i in reversed(range(len(levels))):
        down[i] = result = solve(levels[i], theta)
        theta = result.x
        done += 1
        if progress is not None:
            progress(done, total)
    theta = None if low is None else low.x
    for i, level in enumerate(levels):
        up[i] = result = solve(level, theta)
        feasible = getattr(result, "constraint_violation", 0.0) <= 1e-8
        theta = result.x if feasible or mode == "alpha" else down[min(i + 1, len(levels) - 1)].x
        done += 1
        if progress is not None:
            progress(done, total)
    candidates = [point(level, better(a, b)) for level, a, b in zip(levels, up, down)]
    if mode == "constrained":
        candidates += [point(levels[0], low), point(levels[-1], high)]
        # Levels where the constraint is inactive collapse onto one point of a flat stretch; refine the largest
        # P-gaps between the front's points not tried yet, until the front has `points` points, no new gap is
        # left, or `refinements` rounds have run.
        tried: set[tuple[float, float]] = set()
        for _ in range(refinements):
            front = non_dominated(candidates)
            missing = points - len(front)
            gaps = [
                (a, b) for a, b in zip(front, front[1:]) if (a.success_probability, b.success_probability) not in tried
            ]
            if missing <= 0 or not gaps:
                break
            gaps.sort(key=lambda ab: ab[0].success_probability - ab[1].success_probability)
            for a, b in gaps[:missing]:
                tried.add((a.success_probability, b.success_probability))
                level = (a.success_probability + b.success_probability) / 2
                result = better(solve(level, b.theta), solve(level, a.theta))
                candidates.append(point(level, result))
    return Front(
        mode=mode,
        horizon=int(horizon),
        convention=convention.value,
        points=tuple(non_dominated(candidates)),
        candidates=tuple(candidates),
    )


__all__ = ["DOMINANCE_TOLERANCE", "Front", "FrontPoint", "MODES", "non_dominated", "trace_front"]
