"""Built-in, named examples. Each returns a :class:`~exact.problem.Problem`.

- ``uav-ground-robot``: the paper's experiment (Section V), :func:`uav_ground_robot`, with options
  ``goals`` ('overlapping' | 'disjoint') and ``semantics`` ('paper' | 'authors-code').
"""

from __future__ import annotations

from ..problem import Problem
from ..validation import choice
from .uav_ground_robot import uav_ground_robot

EXAMPLES = {"uav-ground-robot": uav_ground_robot}


def load_example(name: str, **options) -> Problem:
    """The built-in example ``name`` with its options (see the module docstring)."""
    choice(name, "example", EXAMPLES)
    return EXAMPLES[name](**options)


__all__ = ["EXAMPLES", "load_example", "uav_ground_robot"]
