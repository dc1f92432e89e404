"""Whole cases for the package's own tests: an engine call's arguments, initial-state secrets, exact numbers."""

from __future__ import annotations

from fractions import Fraction
from typing import NamedTuple

import numpy as np
from hypothesis import strategies as st
from numpy.typing import NDArray

from ...engines.tree import estimate_sequences
from ...logic.dfa import DFA
from ...model.controllers import SoftmaxController, TabularController, last_observations_controller
from ...model.pomdp import LabeledPOMDP
from ...model.product import ProductPOMDP, build_product, product_from_exact
from ...model.tables import exact_tables, float_arrays
from ...model.time import TimeConvention
from ._controllers import controllers, conventions, finite_state_controllers, parameters
from ._models import dfas, labeled_pomdps, name_keywords, product_pomdps, products, row_weights, two_sided_mask


def _small_controller(draw: st.DrawFn, product: ProductPOMDP, subset: bool) -> SoftmaxController:
    """Of :func:`controllers` (K <= 1) or :func:`finite_state_controllers` (up to 3 memory states), one at random."""
    if draw(st.booleans()):
        return draw(controllers(product, max_memory=1, subset=subset))
    return draw(finite_state_controllers(product, max_memory_states=3, subset=subset))


class EvaluationCase(NamedTuple):
    """Everything one call of an engine or estimator needs."""

    product: ProductPOMDP
    controller: SoftmaxController
    theta: NDArray[np.float64]
    horizon: int
    convention: TimeConvention


@st.composite
def evaluation_cases(
    draw: st.DrawFn,
    *,
    max_horizon: int = 3,
    max_sequences: int = 2000,
    max_states: int = 3,
    min_states: int = 2,
    min_actions: int = 2,
    min_observations: int = 2,
    bound: float = 2.0,
) -> EvaluationCase:
    """A random :class:`EvaluationCase`: a :func:`products` product (at least two DFA states and one proposition)
    or a :func:`product_pomdps` one, sparse or dense rows; a :func:`controllers` or :func:`finite_state_controllers`
    controller, choosing among a subset of the actions one time in four; :func:`parameters` in ``[-bound, bound]``;
    a convention, and a horizon up to ``max_horizon``, lowered while
    :func:`~exact.engines.tree.estimate_sequences` exceeds ``max_sequences`` (so the exact engine stays fast)."""
    sparse = draw(st.booleans())
    if draw(st.booleans()):
        product = draw(
            products(
                max_states=max_states,
                min_states=min_states,
                min_actions=min_actions,
                min_observations=min_observations,
                sparse=sparse,
                max_dfa_states=3,
                min_dfa_states=2,
                min_propositions=1,
            )
        )
    else:
        product = draw(
            product_pomdps(
                max_states=max_states,
                min_states=min_states,
                min_actions=min_actions,
                min_observations=min_observations,
                sparse=sparse,
            )
        )
    subset = draw(st.integers(0, 3)) == 3  # not 0: hypothesis draws the simplest value often
    controller = _small_controller(draw, product, subset)
    theta = draw(parameters(controller, bound=bound))
    convention = draw(conventions())
    product = product.with_convention(convention)
    lowest = convention.least_horizon
    horizon = draw(st.integers(lowest, max(lowest, max_horizon)))
    while horizon > lowest and estimate_sequences(product, controller, theta, horizon)[0] > max_sequences:
        horizon -= 1
    return EvaluationCase(product, controller, theta, horizon, convention)


class InitialSecretCase(NamedTuple):
    """A model, a DFA, the initial-state classes ``{class: model states}``, their product and one evaluation."""

    model: LabeledPOMDP
    dfa: DFA
    classes: dict[str, list[str]]
    product: ProductPOMDP
    controller: SoftmaxController
    theta: NDArray[np.float64]
    horizon: int


@st.composite
def initial_secret_cases(draw: st.DrawFn, *, max_horizon: int = 2) -> InitialSecretCase:
    """A :func:`labeled_pomdps` model (2..3 states, 2 observations or more) and a :func:`dfas` automaton, k in 2..3
    initial-state classes (each state in a random one), a convention, a last-K controller (K <= 1), theta and a
    horizon in 1..``max_horizon``."""
    model = draw(labeled_pomdps(max_states=3, min_states=2, min_observations=2))
    dfa = draw(dfas(model.propositions, max_states=2))
    k = draw(st.integers(2, 3))
    classes: dict[str, list[str]] = {f"c{i}": [] for i in range(k)}
    for s in model.states:
        classes[f"c{draw(st.integers(0, k - 1))}"].append(s)
    convention = draw(st.sampled_from(["observe-last", "transition-last"]))
    product = build_product(model, dfa, convention=convention, initial_classes=classes)
    controller = last_observations_controller(product.observations, product.actions, draw(st.integers(0, 1)))
    theta = draw(parameters(controller))
    horizon = draw(st.integers(1, max_horizon))
    return InitialSecretCase(model, dfa, classes, product, controller, theta, horizon)


@st.composite
def eighths_products(draw: st.DrawFn) -> ProductPOMDP:
    """A product POMDP whose every probability is a multiple of 1/8 (an exact short decimal, e.g. 0.375)."""

    def row(width: int) -> list[float]:
        cuts = sorted(draw(st.lists(st.integers(0, 8), min_size=width - 1, max_size=width - 1)))
        return [(b - a) / 8 for a, b in zip([0] + cuts, cuts + [8], strict=True)]

    n, actions, observations = draw(st.integers(1, 3)), draw(st.integers(1, 2)), draw(st.integers(1, 3))
    mask = lambda: np.array([draw(st.booleans()) for _ in range(n)])  # noqa: E731
    return ProductPOMDP(
        **name_keywords(n, actions, observations),
        transition=tuple(np.array([row(n) for _ in range(n)]) for _ in range(actions)),
        emission=np.array([[row(observations) for _ in range(n)] for _ in range(actions)]),
        initial=np.array(row(n)),
        final=mask(),
        secret=mask(),
    )


def _rational_rows(draw: st.DrawFn, count: int, width: int) -> tuple[tuple[Fraction, ...], ...]:
    """``count`` probability rows of ``width`` Fractions, integer weights 1..6 over their sum, a zero one time in
    four (a row of zeros gets one positive entry)."""
    rows = []
    for _ in range(count):
        weights = row_weights(draw, width, st.integers(1, 6))
        rows.append(tuple(Fraction(w, sum(weights)) for w in weights))
    return tuple(rows)


@st.composite
def rational_labeled_pomdps(
    draw: st.DrawFn, *, max_states: int = 4, max_actions: int = 2, max_observations: int = 3, max_propositions: int = 2
) -> LabeledPOMDP:
    """A random labeled POMDP with exact numbers (``model.exact``, rows of :func:`_rational_rows`; floats rounded
    once from them), propositions ``p0..`` and random labels."""
    n_states, n_actions, n_observations = (
        draw(st.integers(lo, hi)) for lo, hi in ((1, max_states), (1, max_actions), (1, max_observations))
    )
    names = name_keywords(n_states, n_actions, n_observations, state_prefix="s")
    exact = exact_tables(
        names["states"],
        names["actions"],
        names["observations"],
        [_rational_rows(draw, n_states, n_states) for _ in range(n_actions)],
        [_rational_rows(draw, n_states, n_observations) for _ in range(n_actions)],
        _rational_rows(draw, 1, n_states)[0],
    )
    transition, emission, initial = float_arrays(exact, n_states, n_observations)
    propositions = tuple(f"p{i}" for i in range(draw(st.integers(0, max_propositions))))
    labels = tuple(frozenset(p for p in propositions if draw(st.booleans())) for _ in range(n_states))
    return LabeledPOMDP(
        **names,
        transition=transition,
        emission=emission,
        initial=initial,
        propositions=propositions,
        labels=labels,
        exact=exact,
    )


@st.composite
def rational_products(
    draw: st.DrawFn, *, max_states: int = 3, max_actions: int = 2, max_observations: int = 3
) -> ProductPOMDP:
    """A random product with exact numbers (:func:`exact.model.product.product_from_exact`; 2..max states, actions,
    observations), masks with a state in and out."""
    n_states = draw(st.integers(2, max_states))
    n_actions = draw(st.integers(1, max_actions))
    n_observations = draw(st.integers(2, max_observations))
    final, secret = (two_sided_mask(draw, n_states) for _ in ("final", "secret"))
    return product_from_exact(
        **name_keywords(n_states, n_actions, n_observations),
        transition=[_rational_rows(draw, n_states, n_states) for _ in range(n_actions)],
        emission=[_rational_rows(draw, n_states, n_observations) for _ in range(n_actions)],
        initial=_rational_rows(draw, 1, n_states)[0],
        final=final,
        secret=secret,
    )


class RationalCase(NamedTuple):
    """A product with exact numbers, a tabular controller of rational rows, a horizon and a convention."""

    product: ProductPOMDP
    controller: TabularController
    horizon: int
    convention: TimeConvention


@st.composite
def rational_cases(draw: st.DrawFn, *, max_horizon: int = 3) -> RationalCase:
    """(product with exact numbers, a tabular controller with random rational rows on a last-K or random memory,
    horizon, convention)."""
    product = draw(rational_products())
    subset = draw(st.integers(0, 3)) == 1
    memory = _small_controller(draw, product, subset)
    controller = TabularController(memory, _rational_rows(draw, memory.n_memory, len(memory.actions)))
    convention = draw(conventions())
    horizon = draw(st.integers(convention.least_horizon, max_horizon))
    return RationalCase(product, controller, horizon, convention)
