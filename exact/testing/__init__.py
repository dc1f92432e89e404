"""Testing helpers for users of the package and for its own test suite.

- :mod:`exact.testing.strategies`: hypothesis strategies for random valid labeled POMDPs, DFAs, products,
  controllers and parameters (small sizes, so the exact engines stay fast);
- :mod:`exact.testing.gradients`: :func:`check_gradient`, central finite differences against a claimed gradient;
- :mod:`exact.testing.models`: small hand models whose numbers are derived on paper (the hidden coin, ...);
- :mod:`exact.testing.oracles`: second algorithms the tests check the package against;
- :mod:`exact.testing.storm`: Storm's value of a memoryless choice on its own model of a PRISM file.

The strategies need ``hypothesis`` (the ``test`` extra); :func:`check_gradient` needs only numpy.
"""

from __future__ import annotations

from .gradients import check_gradient

__all__ = ["check_gradient"]
