"""The paper's errata (docs/errata.md), each shown on a model small enough to work out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from exact import evaluate
from exact.examples import load_example
from exact.model.controllers import last_observations_controller
from exact.model.time import TimeConvention
from exact.testing.models import hidden_coin


def coin(sensor_accuracy: float) -> tuple:
    """The hidden fair coin (:func:`exact.testing.models.hidden_coin`) read with the given accuracy at every step;
    the secret is "heads" (F_sec = F = {heads}); a memoryless controller over its one action."""
    product = hidden_coin(sensor_accuracy)
    return product, last_observations_controller(product.observations, ("look",), 0)


def test_joint_probability_has_no_division_by_p_o0():
    # Perfect sensor, horizon 0: y = (o_0, a_0), two sequences, P(y) = 1/2 each (by hand). The paper's Prop. 2
    # would give P(o_0|a_0) / P(o_0|a_0) * pi(a_0) = 1 for each, a total of 2.
    product, c = coin(1.0)
    ev = evaluate(
        product.with_convention(TimeConvention.OBSERVE_LAST), c, np.zeros(c.parameter_shape), 0, engine="tree"
    )
    assert ev.sequences == 2
    assert ev.total_probability == 1.0
    assert ev.entropy_bits == 0.0  # a perfect sensor reveals the secret


def test_entropy_is_non_negative_with_its_minus_sign():
    # Blind sensor (accuracy 1/2): P(Z = 1 | y) = 1/2 for every y, so H(Z|Y) = -2 * 1/2 log2 1/2 = 1 bit
    # (the paper's formula, without the minus, would give -1).
    product, c = coin(0.5)
    ev = evaluate(
        product.with_convention(TimeConvention.OBSERVE_LAST), c, np.zeros(c.parameter_shape), 3, engine="tree"
    )
    assert ev.entropy_bits == pytest.approx(1.0, abs=1e-15)
    # Accuracy 0.9, horizon 0: P(Z=1 | H) = 0.9, so H = h2(0.9) = -(0.9 log2 0.9 + 0.1 log2 0.1) (by hand).
    product, c = coin(0.9)
    ev = evaluate(
        product.with_convention(TimeConvention.OBSERVE_LAST), c, np.zeros(c.parameter_shape), 0, engine="tree"
    )
    assert ev.entropy_bits == pytest.approx(-(0.9 * np.log2(0.9) + 0.1 * np.log2(0.1)), abs=1e-15)


def test_task_gradient_uses_w_not_z():
    # Paper semantics: P(Z_T = 1) = 1/2 for every theta, so a "task gradient" built with Z would be 0.
    # The engine's success gradient is the gradient of P(W_T = 1): checked against a central difference.
    pr = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
    c = pr.controller()
    theta = np.random.default_rng(0).normal(size=c.parameter_shape)
    ev = evaluate(pr.product, c, theta, 3, engine="tree")
    x, a = np.unravel_index(np.argmax(np.abs(ev.success_gradient)), theta.shape)
    assert abs(ev.success_gradient[x, a]) > 1e-2
    h = 1e-5
    values = {}
    for sign in (+1, -1):
        shifted = theta.copy()
        shifted[x, a] += sign * h
        values[sign] = evaluate(pr.product, c, shifted, 3, engine="tree")
    fd_success = (values[1].success_probability - values[-1].success_probability) / (2 * h)
    fd_secret = (values[1].secret_probability - values[-1].secret_probability) / (2 * h)
    assert ev.success_gradient[x, a] == pytest.approx(fd_success, rel=1e-6)
    assert abs(fd_secret) < 1e-9
