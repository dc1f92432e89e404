"""N grown until the certified interval is narrow enough (the widths never grow: the levels are nested)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from ..._validation import whole_number
from ...errors import EnumerationTooLarge, InvalidArgument
from ...model.controllers import FiniteStateController
from ...model.product import ProductPOMDP
from .build import compile_bounded
from .compiled import BoundedEvaluation
from .cut import DEFAULT_CUT_RULE, nested_levels
from .reads import FloatArray

#: The first N of :func:`bound_to_width` unless given.
DEFAULT_START_BOUND = 1000


@dataclass(frozen=True)
class WidthSearch:
    """What :func:`bound_to_width` found: the last ``evaluation``, every try as ``steps`` (dicts of ``bound``,
    ``width``, ``nodes``, ``seconds``: CPU seconds of that try), whether the ``width`` asked for was ``reached``,
    and ``stopped``: why the search ended otherwise (the memory budget's refusal, or the largest bound)."""

    evaluation: BoundedEvaluation
    steps: tuple[dict[str, float], ...]
    reached: bool
    stopped: str = ""


def bound_to_width(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: FloatArray,
    horizon: int,
    width: float,
    *,
    start: int = DEFAULT_START_BOUND,
    max_bound: int | None = None,
    rule: str = DEFAULT_CUT_RULE,
    alpha: float = 1.0,
    entropy_unit: str = "bits",
    max_memory: int | str | None = "auto",
    report: Callable[[dict[str, float]], None] | None = None,
) -> WidthSearch:
    """Grow N (``start``, then the nested level at or above twice the last, :func:`nested_levels`) until the
    interval at ``theta`` is at most ``width`` wide (in ``entropy_unit``), the memory budget refuses the next build
    or N passes ``max_bound``; ``report(step)`` is called after each try. The widths never grow along the way (the
    levels are nested).

    Parameters
    ----------
    product, controller, theta, horizon
        The problem and the parameters (which also choose the cut).
    width
        The width wanted (> 0).
    start, max_bound
        The first N and the largest (None: until the memory budget refuses).
    rule, alpha, entropy_unit, max_memory
        As for :func:`~exact.engines.bounds.build.compile_bounded` and
        :meth:`~exact.engines.bounds.compiled.BoundedGraph.evaluate`.
    report
        Called with each step's dict.

    Returns
    -------
    WidthSearch

    Examples
    --------
    >>> from exact.examples import load_example
    >>> problem = load_example("uav-ground-robot")
    >>> controller = problem.controller(1)
    >>> found = bound_to_width(problem.product, controller, controller.zero_parameters(), 5, 1e-3, start=10)
    >>> found.reached, found.evaluation.width <= 1e-3
    (True, True)
    """
    if not (isinstance(width, (int, float)) and width > 0 and math.isfinite(width)):
        raise InvalidArgument(f"width must be a positive number; got {width!r}")
    whole_number(start, "start", least=1)
    if max_bound is not None:
        whole_number(max_bound, "max_bound", least=start)
    steps: list[dict[str, float]] = []
    bound, ev = int(start), None
    while True:
        clock = time.process_time()
        try:
            graph = compile_bounded(product, controller, horizon, bound, theta=theta, rule=rule, max_memory=max_memory)
        except EnumerationTooLarge as err:
            if ev is None:
                raise
            return WidthSearch(ev, tuple(steps), False, str(err))
        ev = graph.evaluate(theta, alpha=alpha, entropy_unit=entropy_unit)
        step = {"bound": bound, "width": ev.width, "nodes": ev.nodes, "seconds": time.process_time() - clock}
        steps.append(step)
        if report is not None:
            report(step)
        if ev.width <= width or ev.exact:
            return WidthSearch(ev, tuple(steps), True)
        following = next(level for level in nested_levels(4 * bound) if level >= 2 * bound)
        if max_bound is not None and following > max_bound:
            return WidthSearch(ev, tuple(steps), False, f"the next bound {following:,} is over max_bound {max_bound:,}")
        bound = following


__all__ = ["bound_to_width", "DEFAULT_START_BOUND", "WidthSearch"]
