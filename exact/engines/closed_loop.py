"""One decision of the closed loop, number-generic (floats or Fractions): the specification every engine follows.

At decision t, in state v with controller memory x (paper, Problem 2 and Props. 1, 2; time conventions in
:mod:`exact.engines.result`):

    P(a, o, v' | v, x) = psi(a | x) E(o | v, a) Delta(v' | v, a)

except that a decision that does not move (the last one under observe-last, :meth:`TimeConvention.moves
<exact.model.time.TimeConvention.moves>`) keeps v' = v: its factor Delta is 1. The number of decisions is
:meth:`TimeConvention.decisions <exact.model.time.TimeConvention.decisions>` (the horizon rule).

The tables are the one table of probabilities, :class:`exact.model.tables.Tables` (``transition[a][v] = ((v', Delta),
...)``, ``emission[a][v] = ((o, E), ...)``; positive entries only), in Fractions (a product's ``exact``) or floats
(:func:`exact.model.tables.float_tables`). The vectorised float operators
(:class:`exact.engines.operators.ClosedLoopOperators`, on which the tree and merged engines, the per-call passes and
the sampler build) compute the same step on arrays for speed; this module is their specification.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from fractions import Fraction

from ..model.tables import Tables

#: The tables' kind of number: Fractions (a product's ``exact``) or floats.
Number = Fraction | float


def observe_and_move(tables: Tables, a: int, v: int, moves: bool, one: Number = 1) -> Iterator[tuple[int, int, Number]]:
    """``(o, v', E(o | v, a) Delta(v' | v, a))`` for every observation o and next state v' of positive probability
    from v under action index ``a``; without ``moves``, v' = v and Delta = ``one`` (the 1 of the tables' numbers)."""
    stay = ((v, one),)
    for o, e in tables.emission[a][v]:
        for v2, d in tables.transition[a][v] if moves else stay:
            yield o, v2, e * d


def closed_loop_step(
    tables: Tables, actions: Sequence[int], psi: Sequence[Number], v: int, moves: bool, one: Number = 1
) -> Iterator[tuple[int, int, int, Number]]:
    """``(i, o, v', psi(a_i | x) E(o | v, a_i) Delta(v' | v, a_i))`` for every controller action i (product action
    index ``actions[i]``) with ``psi[i]`` > 0 and every o, v' of positive probability (module docstring); ``psi`` is
    the row psi(. | x) of the memory x. The product is taken left to right, (psi E) Delta."""
    stay = ((v, one),)
    for i, a in enumerate(actions):
        if psi[i] == 0:
            continue
        for o, e in tables.emission[a][v]:
            weight = psi[i] * e
            for v2, d in tables.transition[a][v] if moves else stay:
                yield i, o, v2, weight * d


def observation_children(
    tables: Tables, belief: Iterable[tuple[int, Number]], a: int, moves: bool
) -> list[tuple[int, Number, dict[int, Number]]]:
    """``[(o, P(o | b, a), r), ...]`` in observation order, for every o of positive probability from the belief (or
    any weighting) ``belief`` = ``((v, b(v)), ...)`` under action index ``a``: ``r(v') = sum_v b(v) E(o | v, a)
    Delta(v' | v, a)`` (without ``moves``, ``r(v) = b(v) E(o | v, a)``) and ``P(o | b, a) = sum r``, exactly in
    Fractions since the rows of Delta sum to 1 (Props. 1, 2: ``r / P(o | b, a)`` is the next belief)."""
    read: dict[int, dict[int, Number]] = {}
    for v, b in belief:
        for o, v2, p in observe_and_move(tables, a, v, moves):
            row = read.setdefault(o, {})
            row[v2] = row.get(v2, 0) + b * p
    return [(o, sum(r.values()), r) for o, r in sorted(read.items())]


__all__ = ["closed_loop_step", "observation_children", "observe_and_move"]
