"""Whole cases for the package's own tests: an engine call's arguments, initial-state secrets, exact numbers."""

from __future__ import annotations

from fractions import Fraction
from typing import NamedTuple

import numpy as np
from hypothesis import strategies as st
from numpy.typing import NDArray

from ...engines.tree import estimate_sequences
from ...logic.dfa import DFA
from ...model.controllers import SoftmaxController, last_observations_controller
from ...model.pomdp import LabeledPOMDP
from ...model.product import ProductPOMDP, build_product, product_from_exact
from ...model.tables import exact_tables, float_arrays
from ...model.tabular import TabularController
from ...model.time import TimeConvention
from ._controllers import controllers, conventions, finite_state_controllers, parameters
from ._dfas import dfas
from ._models import labeled_pomdps, name_keywords, product_pomdps, products, row_weights, two_sided_mask


def _small_controller(draw: st.DrawFn, product: ProductPOMDP, subset: bool) -> SoftmaxController:
    """Of :func:`controllers` (K <= 1) or :func:`finite_state_controllers` (up to 3 memory states), one at random."""
    if draw(st.booleans()):
        return draw(controllers(product, max_memory=1, subset=subset))
    return draw(finite_state_controllers(product, max_memory_states=3, subset=subset))


class EvaluationCase(NamedTuple):
    """Everything one call of an engine or estimator needs: ``evaluate(product, controller, theta, horizon)``.

    Parameters
    ----------
    product : ProductPOMDP
        The product, already under ``convention``.
    controller : SoftmaxController
        The controller.
    theta : ndarray of float
        Its parameters, of ``controller.parameter_shape``.
    horizon : int
        T.
    convention : TimeConvention
        The product's time convention.

    Examples
    --------
    The last-K controller of the paper's example at theta = 0 (it acts uniformly) and horizon 3:

    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> controller = problem.controller()
    >>> case = EvaluationCase(problem.product, controller, controller.zero_parameters(), 3, problem.product.convention)
    >>> case.horizon, case.convention.value, case.theta.shape == controller.parameter_shape
    (3, 'observe-last', True)
    >>> ev = exact.evaluate(case.product, case.controller, case.theta, case.horizon)
    >>> print(f"{ev.entropy_bits:.6f} {ev.success_probability:.6f}")
    0.843755 0.296296
    """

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
    """A random :class:`EvaluationCase`, small enough for the exact engines.

    Drawn in order: a :func:`products` product (at least two DFA states and one proposition) or a
    :func:`product_pomdps` one, sparse or dense rows; a :func:`controllers` or :func:`finite_state_controllers`
    controller, choosing among a subset of the actions one time in four; :func:`parameters` in ``[-bound, bound]``;
    a convention, and a horizon up to ``max_horizon``, lowered while
    :func:`~exact.engines.tree.estimate_sequences` exceeds ``max_sequences`` (so the exact engine stays fast).

    Parameters
    ----------
    max_horizon : int
        Largest horizon T.
    max_sequences : int
        Budget on the estimated number of sequences; the horizon is lowered (down to the convention's least) until
        the estimate is within it.
    max_states, min_states, min_actions, min_observations : int
        The sizes of the model (or of the product drawn directly).
    bound : float
        The parameters lie in ``[-bound, bound]``.

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of :class:`EvaluationCase`.

    Examples
    --------
    >>> import exact
    >>> from exact.engines.tree import estimate_sequences
    >>> from hypothesis import given, settings
    >>> @settings(max_examples=5, derandomize=True, database=None)
    ... @given(evaluation_cases(max_horizon=2, max_sequences=200))
    ... def test_within_budget_and_probabilities(case):
    ...     product, controller, theta, horizon, convention = case
    ...     least = convention.least_horizon
    ...     assert product.convention is convention and least <= horizon <= max(least, 2)
    ...     assert horizon == least or estimate_sequences(product, controller, theta, horizon)[0] <= 200
    ...     ev = exact.evaluate(product, controller, theta, horizon)
    ...     assert abs(ev.total_probability - 1) < 1e-9 and -1e-12 <= ev.success_probability <= 1 + 1e-12
    ...     assert -1e-12 <= ev.entropy_bits <= 1 + 1e-12  # a one-bit secret
    >>> test_within_budget_and_probabilities()
    """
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
    """A model, a DFA, the initial-state classes ``{class: model states}``, their product and one evaluation.

    The secret is C = the class of the initial model state s_0 (``build_product``'s ``initial_classes``).

    Parameters
    ----------
    model : LabeledPOMDP
        The model.
    dfa : DFA
        The automaton.
    classes : dict of str to list of str
        ``{class name: the model states in it}``, every state in one class.
    product : ProductPOMDP
        ``build_product(model, dfa, initial_classes=classes)`` (under some convention).
    controller : SoftmaxController
        The controller.
    theta : ndarray of float
        Its parameters.
    horizon : int
        T.

    Examples
    --------
    The secret of the paper's example is the target's type, the last letter of the model's state names:

    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> model, dfa = problem.model, problem.dfa
    >>> classes = {t: [s for s in model.states if s.endswith(t)] for t in ("t0", "t1")}
    >>> product = exact.build_product(model, dfa, initial_classes=classes)
    >>> controller = exact.last_observations_controller(product.observations, product.actions, 1)
    >>> case = InitialSecretCase(model, dfa, classes, product, controller, controller.zero_parameters(), 3)
    >>> case.product.secret_classes.names, len(case.classes["t0"]) == len(model.states) // 2
    (('t0', 't1'), True)
    >>> ev = exact.evaluate(case.product, case.controller, case.theta, case.horizon)
    >>> print(f"{ev.entropy_bits:.6f}", [round(p, 6) for p in ev.class_probabilities])
    0.843755 [0.5, 0.5]
    """

    model: LabeledPOMDP
    dfa: DFA
    classes: dict[str, list[str]]
    product: ProductPOMDP
    controller: SoftmaxController
    theta: NDArray[np.float64]
    horizon: int


@st.composite
def initial_secret_cases(draw: st.DrawFn, *, max_horizon: int = 2) -> InitialSecretCase:
    """A random :class:`InitialSecretCase`: a product whose secret is the class of the initial model state.

    Drawn in order: a :func:`labeled_pomdps` model (2..3 states, 2 observations or more) and a :func:`dfas`
    automaton, k in 2..3 initial-state classes (each state in a random one), a convention, a last-K controller
    (K <= 1), theta and a horizon in 1..``max_horizon``.

    Parameters
    ----------
    max_horizon : int
        Largest horizon T.

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of :class:`InitialSecretCase`.

    Examples
    --------
    Observing never adds uncertainty: H(C | Y) is at most the entropy of the classes' prior, sum mu_0 over each:

    >>> import math
    >>> import exact
    >>> from hypothesis import given, settings
    >>> @settings(max_examples=5, derandomize=True, database=None)
    ... @given(initial_secret_cases())
    ... def test_observing_never_adds_uncertainty(case):
    ...     model, _, classes, product, controller, theta, horizon = case
    ...     prior = [sum(model.initial[model.states.index(s)] for s in members) for members in classes.values()]
    ...     ev = exact.evaluate(product, controller, theta, horizon)
    ...     assert ev.class_names == tuple(classes) and 1 <= horizon <= 2
    ...     assert ev.entropy_bits <= -sum(p * math.log2(p) for p in prior if p > 0) + 1e-9
    >>> test_observing_never_adds_uncertainty()
    """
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
    """A product POMDP whose every probability is a multiple of 1/8 (an exact short decimal, e.g. 0.375).

    1..3 states ``v0..``, 1..2 actions and 1..3 observations; each row is cut at random eighths, and the final and
    secret masks are random. Multiples of 1/8 are exact binary floats, so every row sums to exactly 1 in floats.

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of :class:`~exact.model.product.ProductPOMDP`.

    Examples
    --------
    >>> import numpy as np
    >>> from hypothesis import given, settings
    >>> @settings(max_examples=10, derandomize=True, database=None)
    ... @given(eighths_products())
    ... def test_eighths_sum_exactly(product):
    ...     for table in (product.dense_transition(), product.emission, product.initial):
    ...         assert (table * 8 == np.round(table * 8)).all() and (table.sum(axis=-1) == 1).all()
    >>> test_eighths_sum_exactly()
    """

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
    """A random labeled POMDP with exact numbers: ``model.exact`` holds Fraction rows, the floats are rounded once
    from them.

    The sizes are drawn in 1..max; each row is integer weights 1..6 over their sum, with a zero about one time in
    four (:func:`_rational_rows`); propositions ``p0..`` and random labels.

    Parameters
    ----------
    max_states, max_actions, max_observations, max_propositions : int
        Largest sizes.

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of :class:`~exact.model.pomdp.LabeledPOMDP` with ``exact`` tables.

    Examples
    --------
    >>> from hypothesis import given, settings
    >>> @settings(max_examples=10, derandomize=True, database=None)
    ... @given(rational_labeled_pomdps(max_states=3))
    ... def test_exact_rows_sum_to_one(model):
    ...     rows = [*model.exact.transition, *model.exact.emission]
    ...     assert all(sum(p for _, p in row) == 1 for table in rows for row in table)
    ...     assert all(model.initial[s] == float(p) for s, p in model.exact.initial)  # floats rounded once
    >>> test_exact_rows_sum_to_one()
    """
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
    """A random product with exact numbers (:func:`exact.model.product.product_from_exact`).

    2..``max_states`` states ``v0..``, 1..``max_actions`` actions and 2..``max_observations`` observations; rows of
    Fractions as in :func:`rational_labeled_pomdps`; final and secret masks each with a state in and a state out.

    Parameters
    ----------
    max_states, max_actions, max_observations : int
        Largest sizes.

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of :class:`~exact.model.product.ProductPOMDP` with ``exact`` tables.

    Examples
    --------
    >>> from hypothesis import given, settings
    >>> @settings(max_examples=10, derandomize=True, database=None)
    ... @given(rational_products())
    ... def test_exact_with_two_sided_masks(product):
    ...     assert sum(p for _, p in product.exact.initial) == 1
    ...     assert 0 < product.final.sum() < product.n_states and 0 < product.secret.sum() < product.n_states
    >>> test_exact_with_two_sided_masks()
    """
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
    """A product with exact numbers, a tabular controller of rational rows, a horizon and a convention.

    The rational engine's arguments: ``evaluate_rational(product.with_convention(convention), controller,
    horizon)``.

    Parameters
    ----------
    product : ProductPOMDP
        The product, with ``exact`` tables and a one-bit secret.
    controller : TabularController
        Fixed rational action probabilities on a controller's memory.
    horizon : int
        T.
    convention : TimeConvention
        The convention to evaluate under.

    Examples
    --------
    The uniform controller on the paper's example at horizon 3, in exact numbers:

    >>> import exact
    >>> from exact.engines.rational import evaluate_rational
    >>> problem = exact.load_example("uav-ground-robot")
    >>> controller = exact.TabularController.uniform(problem.controller())
    >>> case = RationalCase(problem.product, controller, 3, problem.product.convention)
    >>> ev = evaluate_rational(case.product.with_convention(case.convention), case.controller, case.horizon)
    >>> ev.success_probability, ev.entropy_digits(6)
    (Fraction(8, 27), '0.843755')
    """

    product: ProductPOMDP
    controller: TabularController
    horizon: int
    convention: TimeConvention


@st.composite
def rational_cases(draw: st.DrawFn, *, max_horizon: int = 3) -> RationalCase:
    """A random :class:`RationalCase`: a :func:`rational_products` product, a tabular controller, a horizon and a
    convention.

    The controller's memory is a :func:`controllers` (K <= 1) or :func:`finite_state_controllers` one, choosing
    among a subset of the actions one time in four; its rows are random Fractions. The horizon is in the
    convention's least horizon..``max_horizon``.

    Parameters
    ----------
    max_horizon : int
        Largest horizon T.

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of :class:`RationalCase`.

    Examples
    --------
    >>> from fractions import Fraction
    >>> from hypothesis import given, settings
    >>> from exact.engines.rational import evaluate_rational
    >>> @settings(max_examples=5, derandomize=True, database=None)
    ... @given(rational_cases(max_horizon=2))
    ... def test_exact_probabilities(case):
    ...     product, controller, horizon, convention = case
    ...     ev = evaluate_rational(product.with_convention(convention), controller, horizon)
    ...     assert ev.total_probability == 1 and 0 <= ev.success_probability <= 1
    ...     assert isinstance(ev.success_probability, Fraction) and ev.sequences >= 1
    >>> test_exact_probabilities()
    """
    product = draw(rational_products())
    subset = draw(st.integers(0, 3)) == 1
    memory = _small_controller(draw, product, subset)
    controller = TabularController(memory, _rational_rows(draw, memory.n_memory, len(memory.actions)))
    convention = draw(conventions())
    horizon = draw(st.integers(convention.least_horizon, max_horizon))
    return RationalCase(product, controller, horizon, convention)
