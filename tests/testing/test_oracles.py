"""The brute-force oracle's own refusals and its hand-checkable values (exact.testing.oracles).

Expected numbers: the hidden coin of exact.testing.models, by hand: one look (observe-last, T = 0) reads heads
(prior 1/3) correctly with probability 3/4, so P(h) = 1/3 * 3/4 + 2/3 * 1/4 = 5/12 and P(heads, h) = 1/4.
"""

from __future__ import annotations

import dataclasses
from fractions import Fraction

import numpy as np
import pytest

from exact.errors import InvalidArgument
from exact.model.controllers import last_observations_controller
from exact.testing.models import hidden_coin_rational
from exact.testing.oracles import sequence_masses


def coin():
    product = hidden_coin_rational()
    return product, last_observations_controller(product.observations, product.actions, 0)


def test_the_coin_by_hand_in_fractions_and_floats():
    product, controller = coin()
    exact = sequence_masses(product, controller, [[Fraction(1)]], 0, exact=True)
    floats = sequence_masses(product, controller, np.ones((1, 1)), 0)
    h = product.observations.index("h")
    (y,) = [y for y in exact if y[0] == (h,)]
    assert exact[y].probability == Fraction(5, 12) and exact[y].classes[0] == Fraction(1, 4)
    assert floats[y].probability == pytest.approx(5 / 12, abs=1e-15)


def test_refusals_name_the_problem():
    product, controller = coin()
    with pytest.raises(ValueError, match=r"psi\[0\] = \[0.5\] sums to 0.5, not 1"):
        sequence_masses(product, controller, np.array([[0.5]]), 0)
    with pytest.raises(ValueError, match=r"exact tables need exact psi; psi\[0\] is \[1.0\]"):
        sequence_masses(product, controller, [[1.0]], 0, exact=True)
    with pytest.raises(InvalidArgument, match=r"this product has no exact numbers"):
        sequence_masses(dataclasses.replace(product, exact=None), controller, [[Fraction(1)]], 0, exact=True)
    with pytest.raises(ValueError, match="observer must be one of"):
        sequence_masses(product, controller, np.ones((1, 1)), 0, observer="states")
    with pytest.raises(ValueError, match="more than 1 paths"):
        sequence_masses(product, controller, np.ones((1, 1)), 0, max_paths=1)
