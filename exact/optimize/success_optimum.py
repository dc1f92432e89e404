"""The largest P(W_T = 1): over the policies that see the state, and exactly over those that see the observations.

Two upper bounds on the P(W_T = 1) of every finite-state controller, each tight for its class of policies:

- :func:`fully_observable_success`: finite-horizon value iteration on the product MDP (the policy sees v_t),

      U_T = 1_F,   U_t(v) = max_a sum_v' Delta(v' | v, a) U_{t+1}(v'),   bound = sum_v mu_0(v) U_0(v);

- :func:`optimal_success_rational`: the belief DP of :mod:`exact.optimize.belief_dp` for max P alone, on exact
  beliefs (tuples of Fractions, merged when equal), from the product's exact numbers (``product.exact``,
  :mod:`exact.model.tables`): the optimum over all observation-based controllers as a Fraction.

T moves under both time conventions (the observe-last convention's last decision emits o_T and does not move).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import cast

import numpy as np

from ..engines.closed_loop import observation_children
from ..engines.rational import RATIONAL_MAX_NODES, exact_tables_of
from ..errors import EnumerationTooLarge
from ..model.product import ProductPOMDP
from ..model.time import TimeConvention
from .belief_dp import controller_action_names

#: An exact belief: ((v, b(v)), ...), states increasing, positive entries only.
Belief = tuple[tuple[int, Fraction], ...]
#: The DPs below compute from ``tables_of(product, exact=True)``, whose every entry is a Fraction (checked when the
#: product was built), so every sum, product and quotient of them is one: ``cast(Fraction, ...)`` says so to the type
#: checker at no cost in the inner loops (a check there would repeat the construction's, once a belief entry).


def fully_observable_success(
    product: ProductPOMDP, horizon: int, *, controller_actions: Sequence[str] | None = None, exact: bool = False
) -> float | Fraction:
    """max P(W_T = 1) over the policies that see the product state, by finite-horizon MDP value iteration.

        U_T = 1_F,   U_t(v) = max_a sum_v' Delta(v' | v, a) U_{t+1}(v'),   bound = sum_v mu_0(v) U_0(v)

    An upper bound of the observation-based optimum (:func:`~exact.optimize.belief_dp.optimal_policy`) and of every
    controller's P(W_T = 1).

    Parameters
    ----------
    product : ProductPOMDP
        The product POMDP.
    horizon : int
        T (T moves under both conventions).
    controller_actions : sequence of str, optional
        The actions the policies choose among (default: all the product's).
    exact : bool, default False
        Compute in the product's exact numbers (``product.exact``, :mod:`exact.model.tables`).

    Returns
    -------
    float or Fraction
        The bound; a Fraction with ``exact``.

    Raises
    ------
    exact.errors.InvalidArgument
        A horizon out of range, controller actions the product lacks, or ``exact`` for a product without exact
        numbers.

    Examples
    --------
    >>> import exact
    >>> product = exact.decimal_product(exact.load_example("uav-ground-robot").product)
    >>> exact.fully_observable_success(product, 3, exact=True)
    Fraction(363, 400)
    >>> round(exact.fully_observable_success(product, 3), 6)
    0.9075
    """
    convention = TimeConvention(product.convention)
    horizon = convention.check_horizon(horizon)
    act = [product.actions.index(a) for a in controller_action_names(product, controller_actions)]
    if exact:
        tables = exact_tables_of(product)
        exact_to_go = [Fraction(int(f)) for f in product.final]
        for _ in range(horizon):
            exact_to_go = [
                max(
                    cast(Fraction, sum((p * exact_to_go[w] for w, p in tables.transition[a][v]), Fraction(0)))
                    for a in act
                )
                for v in range(product.n_states)
            ]
        return sum((mu * exact_to_go[v] for v, mu in tables.initial), Fraction(0))
    to_go = product.final.astype(float)
    for _ in range(horizon):
        to_go = np.max([product.transition[a] @ to_go for a in act], axis=0)
    return float(product.initial @ to_go)


@dataclass(frozen=True)
class RationalOptimum:
    """The result of :func:`optimal_success_rational`.

    Attributes
    ----------
    value : Fraction
        max P(W_T = 1) over the observation-based controllers.
    nodes : int
        Exact belief nodes over all decisions.
    horizon : int
        T.
    convention : TimeConvention
        The product's time convention.

    Examples
    --------
    >>> import exact
    >>> product = exact.decimal_product(exact.load_example("uav-ground-robot").product)
    >>> optimum = exact.optimal_success_rational(product, 3)
    >>> optimum.value, optimum.nodes
    (Fraction(33, 50), 28)
    """

    value: Fraction
    nodes: int
    horizon: int
    convention: TimeConvention


def optimal_success_rational(
    product: ProductPOMDP,
    horizon: int,
    *,
    controller_actions: Sequence[str] | None = None,
    max_nodes: int | None = RATIONAL_MAX_NODES,
) -> RationalOptimum:
    """max P(W_T = 1) over all observation-based controllers in exact arithmetic: the belief DP on exact beliefs.

        V_D-1(b) = max_a sum_o sum_{v in F} r_{b,a,o}(v),   V_t(b) = max_a sum_o P(o | b, a) V_{t+1}(r_{b,a,o} /
        P(o | b, a)),   optimum = V_0(mu_0)

    with r_{b,a,o}(v') = sum_v b(v) E(o | v, a) Delta(v' | v, a) (Props. 1 and 2; without Delta at the
    observe-last convention's last decision) and D decisions; beliefs that are equal as Fractions are one node.

    Parameters
    ----------
    product : ProductPOMDP
        The product POMDP, with exact numbers (``product.exact``, :mod:`exact.model.tables`).
    horizon : int
        T.
    controller_actions : sequence of str, optional
        The actions the controllers choose among (default: all the product's).
    max_nodes : int or None, default RATIONAL_MAX_NODES
        Refuse once more exact belief nodes have been expanded; None lifts the limit.

    Returns
    -------
    RationalOptimum
        The optimum as a Fraction and the number of belief nodes.

    Raises
    ------
    exact.errors.EnumerationTooLarge
        More than ``max_nodes`` exact belief nodes.
    exact.errors.InvalidArgument
        A horizon out of range, controller actions the product lacks, or a product without exact numbers.

    Examples
    --------
    The paper's example at T = 3: the float belief DP's 0.66 is exactly 33/50.

    >>> import exact
    >>> product = exact.decimal_product(exact.load_example("uav-ground-robot").product)
    >>> exact.optimal_success_rational(product, 3).value
    Fraction(33, 50)
    """
    tables = exact_tables_of(product)
    convention = TimeConvention(product.convention)
    horizon = convention.check_horizon(horizon)
    decisions = convention.decisions(horizon)
    act = [product.actions.index(a) for a in controller_action_names(product, controller_actions)]
    final = product.final.tolist()
    cache: list[dict[Belief, Fraction]] = [{} for _ in range(decisions)]
    expanded = [0]

    def value(t: int, belief: Belief) -> Fraction:
        if belief in cache[t]:
            return cache[t][belief]
        expanded[0] += 1
        if max_nodes is not None and expanded[0] > max_nodes:
            raise EnumerationTooLarge(
                f"the rational belief DP at horizon {horizon} needs more than {max_nodes:,} exact belief nodes "
                f"(reached at decision {t}); use a smaller horizon, the float optimum (optimal_policy), or raise "
                f"max_nodes",
                estimate=expanded[0],
                budget=max_nodes,
            )
        best = Fraction(0)
        for a in act:  # the closed-loop step (exact.engines.closed_loop), one child per observation
            children = observation_children(tables, belief, a, convention.moves(t, decisions))
            if t == decisions - 1:  # the F-mass of the read vectors, summed over o (moved under transition-last)
                total = sum((r for _, _, read in children for v, r in read.items() if final[v]), Fraction(0))
            else:
                total = sum(
                    (
                        q * value(t + 1, tuple(sorted((w, cast(Fraction, u / q)) for w, u in read.items())))
                        for _, q, read in children
                    ),
                    Fraction(0),
                )
            best = max(best, cast(Fraction, total))
        cache[t][belief] = best
        return best

    optimum = value(0, tuple((v, cast(Fraction, mu)) for v, mu in tables.initial))
    return RationalOptimum(value=optimum, nodes=sum(len(c) for c in cache), horizon=horizon, convention=convention)


__all__ = ["RationalOptimum", "fully_observable_success", "optimal_success_rational"]
