"""Built-in, named examples. Each returns a :class:`~exact.model.problem.Problem`.

- ``uav-ground-robot``: the paper's experiment (Section V), :func:`uav_ground_robot`, with options
  ``goals`` ('overlapping' | 'disjoint') and ``semantics`` ('paper' | 'authors-code').
- ``type-inference``: a hidden type among three, an initial-state secret (:func:`type_inference`).
- ``active-perception``: the authors' 6 x 6 grid of arXiv 2409.16439, a moving target's start cell among three, an
  initial-state secret H(S_0 | Y) (:func:`active_perception`).
- ``opacity``: a state policy, an observer without actions, secret = the DFA state at T (:func:`opacity`).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable

from .._validation import choice
from ..errors import InvalidArgument
from ..model.problem import Problem
from .active_perception import active_perception
from .opacity import opacity
from .type_inference import type_inference
from .uav_ground_robot import uav_ground_robot

#: The built-in examples by name: each a function of the example's options that returns the problem.
EXAMPLES: dict[str, Callable[..., Problem]] = {
    "uav-ground-robot": uav_ground_robot,
    "type-inference": type_inference,
    "opacity": opacity,
    "active-perception": active_perception,
}


def load_example(name: str, **options: object) -> Problem:
    """The built-in example ``name``, built with its options.

    Each example is a :class:`~exact.model.problem.Problem`: a product POMDP (the paper's Definition 4: a labeled
    POMDP and a DFA), the actions the controller chooses among, and default horizon T, memory K and weight alpha
    of the objective f(theta) = H(Z_T | Y) - alpha P(W_T = 1) (the paper's eq. 3).

    Parameters
    ----------
    name : {"uav-ground-robot", "type-inference", "opacity", "active-perception"}
        The example (module docstring).
    **options
        The example's options: ``goals`` ('overlapping' | 'disjoint'), ``semantics`` ('paper' | 'authors-code')
        and ``adversary_prior`` for ``uav-ground-robot``; ``horizon`` for ``active-perception``.

    Returns
    -------
    Problem
        The example, with its defaults (``problem.horizon``, ``problem.memory``, ...).

    Raises
    ------
    InvalidArgument
        ``name`` is no example, or an option is not one of that example's.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("type-inference")
    >>> problem.product.n_states, problem.product.secret_classes.names, problem.horizon
    (3, ('A', 'B', 'C'), 1)
    >>> controller = problem.controller(0)
    >>> ev = exact.evaluate(problem.product, controller, controller.zero_parameters(), 1)
    >>> print(f"{ev.entropy_bits:.6f}")
    0.302443
    >>> exact.load_example("uav-ground-robot", goals="disjoint").product.n_states
    68
    """
    choice(name, "example", EXAMPLES)
    known = tuple(inspect.signature(EXAMPLES[name]).parameters)
    unknown = sorted(set(options) - set(known))
    if unknown:
        takes = f"takes {', '.join(map(repr, known))}" if known else "takes no options"
        raise InvalidArgument(f"example {name!r} has no option {unknown[0]!r} (it {takes})")
    return EXAMPLES[name](**options)


__all__ = ["EXAMPLES", "active_perception", "load_example", "opacity", "type_inference", "uav_ground_robot"]
