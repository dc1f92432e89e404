"""Strategies of controllers and their parameters: last-K and finite-state softmax controllers, theta, conventions."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from numpy.typing import NDArray

from ...model.controllers import FiniteStateController, SoftmaxController, last_observations_controller
from ...model.product import ProductPOMDP
from ...model.time import TimeConvention


def _controller_actions(draw: st.DrawFn, product: ProductPOMDP, subset: bool) -> tuple[str, ...]:
    """All the product's actions, or a non-empty subset of them in a random order."""
    if not subset:
        return product.actions
    count = draw(st.integers(1, product.n_actions))
    return tuple(draw(st.permutations(product.actions)))[:count]


@st.composite
def controllers(
    draw: st.DrawFn, product: ProductPOMDP, *, max_memory: int = 1, subset: bool = False
) -> SoftmaxController:
    """Last-K-observations softmax controllers (K in 0..``max_memory``) over the product's observations.

    The memory x_t is the last K observations (:func:`~exact.model.controllers.last_observations_controller`) and
    psi(a | x) = exp(theta[x, a]) / sum_b exp(theta[x, b]).

    Parameters
    ----------
    product : ProductPOMDP
        The product the controller acts on.
    max_memory : int
        Largest K.
    subset : bool
        Choose among a non-empty subset of the product's actions in a random order (as in the authors-code example,
        whose dummy action is not the controller's) instead of all of them in their order.

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of :class:`~exact.model.controllers.SoftmaxController`.

    Examples
    --------
    >>> from exact import load_example
    >>> product = load_example("type-inference").product
    >>> from hypothesis import given, settings
    >>> @settings(max_examples=5, derandomize=True, database=None)
    ... @given(controllers(product, max_memory=1, subset=True))
    ... def test_shape(controller):
    ...     assert controller.n_memory in (1, 1 + product.n_observations)
    ...     assert controller.parameter_shape == (controller.n_memory, len(controller.actions))
    ...     assert set(controller.actions) <= set(product.actions)
    >>> test_shape()
    """
    memory = draw(st.integers(0, max_memory))
    return last_observations_controller(product.observations, _controller_actions(draw, product, subset), memory)


@st.composite
def finite_state_controllers(
    draw: st.DrawFn, product: ProductPOMDP, *, max_memory_states: int = 3, subset: bool = False
) -> SoftmaxController:
    """Softmax controllers with an arbitrary deterministic memory update x' = T(x, o).

    1..``max_memory_states`` memory states ``m0..``, a random update table T(x, o) and a random initial memory
    x_0; actions as in :func:`controllers`.

    Parameters
    ----------
    product : ProductPOMDP
        The product the controller acts on.
    max_memory_states : int
        Largest number of memory states.
    subset : bool
        As in :func:`controllers`.

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of :class:`~exact.model.controllers.SoftmaxController`.

    Examples
    --------
    >>> from exact import load_example
    >>> product = load_example("type-inference").product
    >>> from hypothesis import given, settings
    >>> @settings(max_examples=10, derandomize=True, database=None)
    ... @given(finite_state_controllers(product, max_memory_states=3))
    ... def test_update_stays_in_memory(controller):
    ...     update = controller.memory_update
    ...     assert update.shape == (controller.n_memory, product.n_observations)
    ...     assert 0 <= update.min() and update.max() < controller.n_memory
    >>> test_update_stays_in_memory()
    """
    n_memory = draw(st.integers(1, max_memory_states))
    update = np.array(
        [[draw(st.integers(0, n_memory - 1)) for _ in product.observations] for _ in range(n_memory)], dtype=np.intp
    )
    return SoftmaxController(
        memory_names=tuple(f"m{i}" for i in range(n_memory)),
        actions=_controller_actions(draw, product, subset),
        observations=product.observations,
        memory_update=update,
        initial_memory=draw(st.integers(0, n_memory - 1)),
    )


@st.composite
def parameters(draw: st.DrawFn, controller: FiniteStateController, *, bound: float = 2.0) -> NDArray[np.float64]:
    """Theta arrays of the controller's ``parameter_shape``, every entry a float in ``[-bound, bound]``.

    They shrink to theta = 0, the uniform policy.

    Parameters
    ----------
    controller : FiniteStateController
        The controller; theta has its ``parameter_shape``.
    bound : float
        Largest magnitude of an entry.

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of float arrays.

    Examples
    --------
    >>> from exact import load_example
    >>> controller = load_example("type-inference").controller(0)
    >>> from hypothesis import given, settings
    >>> @settings(max_examples=20, derandomize=True, database=None)
    ... @given(parameters(controller, bound=1.0))
    ... def test_in_bounds(theta):
    ...     assert theta.shape == controller.parameter_shape == (1, 2) and abs(theta).max() <= 1.0
    >>> test_in_bounds()
    """
    elements = st.floats(-bound, bound, allow_nan=False, allow_infinity=False, allow_subnormal=False)
    return draw(hnp.arrays(np.float64, controller.parameter_shape, elements=elements))


def thetas(controller: FiniteStateController, *, bound: float = 2.0) -> st.SearchStrategy[NDArray[np.float64]]:
    """Parameters for ``controller``, every entry a float in ``[-bound, bound]``: :func:`parameters` under the name
    :func:`~exact.testing.strategies.problems` pairs with.

    Parameters
    ----------
    controller : FiniteStateController
        The controller (e.g. ``problem.controller()``); theta has its ``parameter_shape``.
    bound : float
        Largest magnitude of an entry.

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of float arrays, shrinking to theta = 0 (the uniform policy).

    Examples
    --------
    >>> from hypothesis import given, settings
    >>> from exact import load_example
    >>> controller = load_example("type-inference").controller(1)
    >>> @settings(max_examples=20, derandomize=True, database=None)
    ... @given(thetas(controller, bound=0.5))
    ... def test_in_bounds(theta):
    ...     assert theta.shape == controller.parameter_shape and abs(theta).max() <= 0.5
    >>> test_in_bounds()
    """
    return parameters(controller, bound=bound)


def conventions() -> st.SearchStrategy[TimeConvention]:
    """Either time convention, observe-last first (what a failing example shrinks to).

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of :class:`~exact.model.time.TimeConvention`.

    Examples
    --------
    >>> from hypothesis import given, settings
    >>> @settings(max_examples=10, derandomize=True, database=None)
    ... @given(conventions())
    ... def test_least_horizon(convention):
    ...     assert convention.least_horizon == {"observe-last": 0, "transition-last": 1}[convention.value]
    >>> test_least_horizon()
    """
    return st.sampled_from([TimeConvention.OBSERVE_LAST, TimeConvention.TRANSITION_LAST])
