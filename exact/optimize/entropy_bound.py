"""A lower bound of min H(Z_T | Y) s.t. P(W_T = 1) >= p over all observation-based controllers (Lagrangian duality).

For alpha >= 0 and any controller with P >= p,

    H >= min_pi (H - alpha P) + alpha P >= J*(alpha) + alpha p,   so   H >= max_alpha [J*(alpha) + alpha p]

with J*(alpha) the belief DP's optimum (:func:`~exact.optimize.belief_dp.optimal_policy`): the bound is the lower
convex envelope of the (P, H) points of the deterministic belief policies. Its vertices are found exactly by the
bisection of slopes: between two vertices, the DP at the slope alpha of their segment either finds a point below it
(a new vertex) or certifies the segment.

Exactness: H(Z_T | Y) = sum_y P(y) h(z_y) with z_y the same under every controller, so (H, P) is linear in the law
of Y, and a controller that flips a hidden coin once and follows one of two policies reaches every point of the
segment between theirs. The envelope is therefore the optimum over randomised controllers (with enough memory); over
deterministic ones (or a restricted class, such as last-K controllers) it can be strictly lower, between vertices,
where their front is not convex.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..engines.graph.budgets import DEFAULT_MAX_NODES
from ..model.product import ProductPOMDP
from .belief_dp import TIE_TOLERANCE, belief_graph, optimal_policy

#: A point of the front: (P(W_T = 1), H(Z_T | Y) in the bound's unit).
Point = tuple[float, float]


@dataclass(frozen=True)
class EntropyLowerBound:
    """The lower convex envelope of the (P, H) points of the belief-DP optima: the result of
    :func:`entropy_lower_bound`.

    Attributes
    ----------
    vertices : tuple of (float, float)
        ((P, H), ...) sorted by P (H in ``entropy_unit``): the left end is the least H (and, among those, the
        largest P), the right end the largest P (and, among those, the least H).
    alphas : tuple of float
        The slopes of the segments between the vertices (the alpha at which both ends are optimal).
    entropy_unit : {"bits", "nats"}
        The unit of H.
    evaluations : int
        The belief-DP runs.

    Examples
    --------
    >>> import exact
    >>> product = exact.load_example("uav-ground-robot").product
    >>> bound = exact.entropy_lower_bound(product, 3)
    >>> round(bound.at(0.5), 6), round(bound.achieved(0.5), 6), bound.at(0.7)
    (0.712436, 1.0, inf)
    """

    vertices: tuple[Point, ...]
    alphas: tuple[float, ...]
    entropy_unit: str
    evaluations: int

    def at(self, p: float) -> float:
        """The bound on min H s.t. P(W_T = 1) >= p: H of the left end for p at or below its P, the envelope
        between the vertices, ``inf`` above the largest P (no controller reaches it)."""
        ps = [v[0] for v in self.vertices]
        hs = [v[1] for v in self.vertices]
        if p > ps[-1] + TIE_TOLERANCE:
            return math.inf
        return float(np.interp(p, ps, hs))

    def achieved(self, p: float) -> float:
        """The least H of a vertex with P >= p (``inf`` if none): a deterministic belief policy reaches it, so the
        optimum of min H s.t. P >= p, over deterministic and randomised controllers alike, lies in
        [:meth:`at`, :meth:`achieved`]."""
        return min((h for q, h in self.vertices if q >= p - TIE_TOLERANCE), default=math.inf)


def entropy_lower_bound(
    product: ProductPOMDP,
    horizon: int,
    *,
    entropy_unit: str = "bits",
    controller_actions: Sequence[str] | None = None,
    max_nodes: int | None = DEFAULT_MAX_NODES,
    max_memory: int | str | None = "auto",
) -> EntropyLowerBound:
    """A lower bound of min H(Z_T | Y) s.t. P(W_T = 1) >= p over all observation-based controllers, for every p.

        H >= max_{alpha >= 0} [J*(alpha) + alpha p],   J*(alpha) = min_pi H - alpha P   (module docstring)

    the lower convex envelope of the (P, H) points of the deterministic belief policies, found exactly by the
    bisection of slopes; it is the optimum over randomised controllers.

    Parameters
    ----------
    product : ProductPOMDP
        The product POMDP.
    horizon : int
        T.
    entropy_unit : {"bits", "nats"}, default "bits"
        The unit of H.
    controller_actions : sequence of str, optional
        The actions the controllers choose among (default: all the product's).
    max_nodes, max_memory : int or None, int or "auto" or None
        The budgets of the belief graph (:func:`~exact.engines.graph.compiled.compile_graph`).

    Returns
    -------
    EntropyLowerBound
        The envelope's vertices and slopes; :meth:`EntropyLowerBound.at` reads the bound at any p.

    Raises
    ------
    exact.errors.InvalidArgument
        An unknown entropy unit, a horizon out of range, or controller actions the product lacks.
    exact.errors.EnumerationTooLarge
        The belief graph exceeds ``max_nodes`` or ``max_memory``.

    Examples
    --------
    The paper's example at T = 3: three vertices, from the least H to the largest P:

    >>> import exact
    >>> product = exact.load_example("uav-ground-robot").product
    >>> bound = exact.entropy_lower_bound(product, 3)
    >>> [(round(p, 6), round(h, 6)) for p, h in bound.vertices]
    [(0.275, 0.647546), (0.475, 0.667505), (0.66, 1.0)]
    >>> [round(alpha, 6) for alpha in bound.alphas], bound.evaluations
    ([0.099793, 1.797273], 5)
    """
    graph = belief_graph(
        product, horizon, controller_actions=controller_actions, max_nodes=max_nodes, max_memory=max_memory
    )

    def optimum(objective: str, alpha: float = 1.0) -> tuple[Point, float]:
        found = optimal_policy(
            product,
            horizon,
            objective=objective,
            alpha=alpha,
            entropy_unit=entropy_unit,
            controller_actions=controller_actions,
            graph=graph,
        )
        return (found.success_probability, found.entropy), found.value

    points = {optimum("entropy")[0], optimum("success")[0]}
    runs = [2]

    def refine(lo: Point, hi: Point) -> None:
        if hi[0] - lo[0] <= TIE_TOLERANCE:
            return
        alpha = max(0.0, (hi[1] - lo[1]) / (hi[0] - lo[0]))
        middle, value = optimum("combined", alpha)
        runs[0] += 1
        if value < lo[1] - alpha * lo[0] - 1e3 * TIE_TOLERANCE:
            points.add(middle)
            refine(lo, middle)
            refine(middle, hi)

    ends = sorted(points)
    if len(ends) == 2:
        refine(*ends)
    vertices = tuple(sorted(points))
    alphas = tuple((b[1] - a[1]) / (b[0] - a[0]) for a, b in zip(vertices, vertices[1:], strict=False))
    return EntropyLowerBound(vertices=vertices, alphas=alphas, entropy_unit=entropy_unit, evaluations=runs[0])


__all__ = ["EntropyLowerBound", "entropy_lower_bound"]
