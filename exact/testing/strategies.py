"""Hypothesis strategies for random, valid inputs of the exact engines.

Every strategy is a :func:`hypothesis.strategies.composite` that draws its sizes first and its entries next, so a
failing example shrinks towards few states, few actions, uniform rows and theta = 0. Sizes are small by
default: the exact engines enumerate sequences, and horizons up to 3 stay fast.

- :func:`stochastic_rows`: arrays whose last axis are probability vectors (with exact zeros sometimes);
- :func:`pomdp_arrays`: names and rows shared by models and products;
- :func:`labeled_pomdps`: :class:`~exact.model.pomdp.LabeledPOMDP` with names ``s0..``, ``a0..``, ``o0..``, ``p0..``;
- :func:`dfas`: complete, deterministic :class:`~exact.logic.dfa.DFA` over given propositions, guards given as
  explicit label sets that partition 2^AP in every state, random final and secret sets;
- :func:`products`: :func:`~exact.model.product.build_product` of the two;
- :func:`product_pomdps`: a product POMDP drawn directly (random rows and final / secret masks), no DFA;
- :func:`secret_partitions`: a categorical secret (k classes) on a product;
- :func:`controllers`: :func:`~exact.model.controllers.last_observations_controller` for a product;
- :func:`finite_state_controllers`: softmax controllers with a random memory update and initial memory;
- :func:`parameters`: theta arrays for a controller, entries in ``[-bound, bound]``;
- :func:`conventions`: the two time conventions;
- :func:`eighths_products`: product POMDPs whose probabilities are multiples of 1/8 (exact short decimals);
- :func:`rational_labeled_pomdps`: a labeled POMDP with random exact numbers (``model.exact``);
- :func:`rational_products`, :func:`rational_cases`: products with random rational numbers (``product.exact``) with random rational
  rows, and whole cases for the rational engine (with a tabular controller of rational rows);
- :func:`initial_secret_cases`: an :class:`InitialSecretCase`, a product whose secret is the class of the initial
  state (``build_product``'s ``initial_classes``) with a controller, theta and horizon;
- :func:`evaluation_cases`: a whole :class:`EvaluationCase` (product, controller, theta, horizon, convention), the
  horizon lowered until the exact engine visits at most ``max_sequences`` sequences;
- :func:`problems`: a whole :class:`~exact.model.problem.Problem` (model, DFA, product, controller settings and horizon)
  with a secret of a chosen kind (:data:`SECRET_KINDS`: the bit Z_T at the end, a categorical class of the final
  state, or the class of the initial state), the strategy to test an estimator with; :func:`thetas` draws its
  controller's parameters.

Stability: :func:`problems`, :func:`thetas`, :func:`labeled_pomdps`, :func:`dfas`, :func:`products`,
:func:`secret_partitions`, :func:`controllers`, :func:`finite_state_controllers`, :func:`parameters`,
:func:`conventions`, :func:`stochastic_rows` and :data:`ESTIMATOR_SETTINGS` are public (``exact.testing``'s stability
note); the other strategies serve the package's own tests and may change.

Example::

    @given(st.data())
    def test_something(data):
        problem = data.draw(problems(secrets=("initial",)))
        controller = problem.controller()
        theta = data.draw(thetas(controller))
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from fractions import Fraction
from typing import NamedTuple

import numpy as np
from hypothesis import HealthCheck, Phase, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ..engines.tree import estimate_sequences
from ..logic.dfa import DFA
from ..model.controllers import (
    FiniteStateController,
    SoftmaxController,
    TabularController,
    last_observations_controller,
)
from ..model.pomdp import LabeledPOMDP
from ..model.problem import Problem
from ..model.product import ProductPOMDP, build_product, product_from_exact
from ..model.secret import SecretPartition
from ..model.tables import exact_tables, float_arrays
from ..model.time import TimeConvention
from .arrays import describe

#: Smallest positive weight drawn before normalisation; keeps positive probabilities well away from 0.
MIN_WEIGHT = 0.05


@st.composite
def stochastic_rows(
    draw, shape: int | Sequence[int], *, sparse: bool = True, min_weight: float = MIN_WEIGHT, levels: int | None = None
) -> np.ndarray:
    """An array of ``shape`` whose rows along the last axis are probability vectors.

    Each entry is a weight in ``[min_weight, 1]`` (default :data:`MIN_WEIGHT`) or, when ``sparse``, an exact zero
    (about one entry in four); a row of zeros gets one positive entry; rows are then normalised (they sum to 1
    within a few ulps). A zero is drawn on a value other than hypothesis's simplest one, which it draws often: the
    simplest row is uniform.

    ``levels`` = L draws each entry with one integer choice i in 0..L instead of a float and a zero flag: weight
    ``min_weight ** (i / (L - 1))`` for i < L (1 down to ``min_weight``, geometrically; i = 0, the simplest, is 1),
    and an exact zero for i = L when ``sparse``. Half the choices, and integers shrink fast: a failing property
    test over whole problems shrinks several times faster.
    """
    shape = (int(shape),) if np.ndim(shape) == 0 else tuple(int(n) for n in shape)
    width = shape[-1]
    if width < 1:
        raise ValueError(f"a probability row needs at least one entry; shape {shape}")
    rows = []
    for _ in range(math.prod(shape[:-1])):
        if levels is None:
            weights = _weights(draw, width, st.floats(min_weight, 1.0), sparse)
        else:
            weights = _level_weights(draw, width, levels, min_weight, sparse)
        row = np.array(weights, dtype=float)
        rows.append(row / row.sum())
    return np.array(rows).reshape(shape)


def _level_weights(draw, width: int, levels: int, min_weight: float, sparse: bool) -> list:
    """``width`` weights of one row, one integer choice each (:func:`stochastic_rows` with ``levels``)."""
    if levels < 2:
        raise ValueError(f"levels must be at least 2; got {levels}")
    top = levels if sparse else levels - 1
    picks = [draw(st.integers(0, top)) for _ in range(width)]
    weights = [0.0 if i == levels else min_weight ** (i / (levels - 1)) for i in picks]
    if not any(weights):
        weights[draw(st.integers(0, width - 1))] = 1.0
    return weights


def _weights(draw, width: int, positive: st.SearchStrategy, sparse: bool = True) -> list:
    """``width`` weights of one probability row before normalisation, each drawn from ``positive`` or, when
    ``sparse``, an exact 0 about one time in four (drawn on a value other than hypothesis's simplest one, which it
    draws often); a row of zeros gets a 1 at a random place."""
    weights = [0 if sparse and draw(st.integers(0, 3)) == 3 else draw(positive) for _ in range(width)]
    if not any(weights):
        weights[draw(st.integers(0, width - 1))] = 1
    return weights


def _names(n_states: int, n_actions: int, n_observations: int, state_prefix: str = "v") -> dict:
    """The ``states`` (``<state_prefix>0..``), ``actions`` (``a0..``) and ``observations`` (``o0..``) keywords of a
    model or product."""
    return dict(
        states=tuple(f"{state_prefix}{i}" for i in range(n_states)),
        actions=tuple(f"a{i}" for i in range(n_actions)),
        observations=tuple(f"o{i}" for i in range(n_observations)),
    )


def _two_sided_mask(draw, n_states: int) -> list[bool]:
    """A random state mask with a state in and a state out whenever there are two states or more."""
    mask = [draw(st.booleans()) for _ in range(n_states)]
    if n_states > 1 and (all(mask) or not any(mask)):
        mask[draw(st.integers(0, n_states - 1))] ^= True
    return mask


@st.composite
def pomdp_arrays(
    draw,
    *,
    max_states: int = 4,
    max_actions: int = 2,
    max_observations: int = 3,
    min_states: int = 1,
    min_actions: int = 1,
    min_observations: int = 1,
    sparse: bool = True,
    state_prefix: str = "s",
    min_weight: float = MIN_WEIGHT,
    levels: int | None = None,
) -> dict:
    """The keyword arguments shared by :class:`~exact.model.pomdp.LabeledPOMDP` and :class:`~exact.model.product.ProductPOMDP`:
    names (``s0..`` or ``<state_prefix>0..``, ``a0..``, ``o0..``), transition, emission and initial rows (with exact
    zeros when ``sparse``, weights down to ``min_weight``, on ``levels`` when given, see :func:`stochastic_rows`);
    sizes drawn in min..max first."""
    n_states = draw(st.integers(min_states, max_states))
    n_actions = draw(st.integers(min_actions, max_actions))
    n_observations = draw(st.integers(min_observations, max_observations))
    return dict(
        **_names(n_states, n_actions, n_observations, state_prefix),
        transition=draw(
            stochastic_rows((n_actions, n_states, n_states), sparse=sparse, min_weight=min_weight, levels=levels)
        ),
        emission=draw(
            stochastic_rows((n_actions, n_states, n_observations), sparse=sparse, min_weight=min_weight, levels=levels)
        ),
        initial=draw(stochastic_rows(n_states, sparse=sparse, min_weight=min_weight, levels=levels)),
    )


@st.composite
def labeled_pomdps(
    draw,
    *,
    max_states: int = 4,
    max_actions: int = 2,
    max_observations: int = 3,
    max_propositions: int = 2,
    min_propositions: int = 0,
    **bounds,
) -> LabeledPOMDP:
    """A random labeled POMDP: :func:`pomdp_arrays` (``bounds`` are its other keywords: ``min_states``,
    ``min_actions``, ``min_observations``, ``sparse``), propositions ``p0..`` and random labels."""
    arrays = draw(
        pomdp_arrays(max_states=max_states, max_actions=max_actions, max_observations=max_observations, **bounds)
    )
    propositions = tuple(f"p{i}" for i in range(draw(st.integers(min_propositions, max_propositions))))
    labels = []
    for _ in arrays["states"]:
        bits = draw(st.lists(st.booleans(), min_size=len(propositions), max_size=len(propositions)))
        labels.append(frozenset(p for p, bit in zip(propositions, bits) if bit))
    return LabeledPOMDP(propositions=propositions, labels=tuple(labels), **arrays)


def all_labels(propositions: Sequence[str]) -> list[frozenset]:
    """2^AP as a list of labels, by size, then in the order of ``propositions``."""
    return [frozenset(c) for r in range(len(propositions) + 1) for c in itertools.combinations(propositions, r)]


@st.composite
def dfas(draw, propositions: Sequence[str], *, max_states: int = 3, min_states: int = 1) -> DFA:
    """A complete, deterministic DFA over 2^``propositions`` with states ``q0..`` (initial ``q0``): in every state
    each label gets a random target, and the labels with one target form that edge's guard (an explicit label set),
    so the guards partition 2^AP. Final and secret sets are random subsets."""
    propositions = tuple(propositions)
    n_states = draw(st.integers(min_states, max_states))
    names = tuple(f"q{i}" for i in range(n_states))
    labels = all_labels(propositions)
    transitions = {}
    for q in names:
        targets: dict[int, list[list[str]]] = {}
        for label in labels:
            targets.setdefault(draw(st.integers(0, n_states - 1)), []).append(sorted(label))
        transitions[q] = [(guard, names[target]) for target, guard in sorted(targets.items())]
    final = {q for q in names if draw(st.booleans())}
    secret = {q for q in names if draw(st.booleans())}
    return DFA(
        states=names, initial=names[0], transitions=transitions, final=final, secret=secret, propositions=propositions
    )


@st.composite
def products(
    draw, *, max_states: int = 3, max_dfa_states: int = 2, min_dfa_states: int = 1, **bounds: int
) -> ProductPOMDP:
    """The (reachable) product of a :func:`labeled_pomdps` model and a :func:`dfas` automaton over its
    propositions; at most ``max_states * max_dfa_states`` states. ``bounds``: the other ``min_*`` / ``max_*``
    keywords of :func:`labeled_pomdps`."""
    model = draw(labeled_pomdps(max_states=max_states, **bounds))
    dfa = draw(dfas(model.propositions, max_states=max_dfa_states, min_states=min_dfa_states))
    return build_product(model, dfa)


@st.composite
def product_pomdps(draw, **bounds) -> ProductPOMDP:
    """A random :class:`~exact.model.product.ProductPOMDP` drawn directly, without a model or a DFA: :func:`pomdp_arrays`
    (``bounds`` are its keywords) and random final and secret masks, each with a state in and a state out whenever
    there are two states or more (so W and Z are never constant by construction)."""
    arrays = draw(pomdp_arrays(state_prefix="v", **bounds))
    final, secret = (np.array(_two_sided_mask(draw, len(arrays["states"]))) for _ in ("final", "secret"))
    return ProductPOMDP(final=final, secret=secret, **arrays)


@st.composite
def secret_partitions(draw, product: ProductPOMDP, *, max_classes: int = 4) -> SecretPartition:
    """A categorical secret on ``product``: k in 2..``max_classes`` classes ``c0..``, each state in a random class
    (classes may be empty)."""
    k = draw(st.integers(2, max_classes))
    class_of = np.array([draw(st.integers(0, k - 1)) for _ in product.states], dtype=np.intp)
    return SecretPartition(tuple(f"c{i}" for i in range(k)), class_of)


def _controller_actions(draw, product: ProductPOMDP, subset: bool) -> tuple[str, ...]:
    """All the product's actions, or a non-empty subset of them in a random order."""
    if not subset:
        return product.actions
    count = draw(st.integers(1, product.n_actions))
    return tuple(draw(st.permutations(product.actions)))[:count]


@st.composite
def controllers(draw, product: ProductPOMDP, *, max_memory: int = 1, subset: bool = False) -> SoftmaxController:
    """A last-K-observations softmax controller (K in 0..``max_memory``) over the product's observations. It chooses
    among all the product's actions, in their order, or, when ``subset``, among a non-empty subset of them in a
    random order (as in the authors-code example, whose dummy action is not the controller's)."""
    memory = draw(st.integers(0, max_memory))
    return last_observations_controller(product.observations, _controller_actions(draw, product, subset), memory)


@st.composite
def finite_state_controllers(
    draw, product: ProductPOMDP, *, max_memory_states: int = 3, subset: bool = False
) -> SoftmaxController:
    """A softmax controller with an arbitrary deterministic memory: 1..``max_memory_states`` memory states
    ``m0..``, a random update table T(x, o) and a random initial memory; actions as in :func:`controllers`."""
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
def parameters(draw, controller: FiniteStateController, *, bound: float = 2.0) -> np.ndarray:
    """A theta array of the controller's ``parameter_shape``, every entry a float in ``[-bound, bound]``."""
    elements = st.floats(-bound, bound, allow_nan=False, allow_infinity=False, allow_subnormal=False)
    return draw(hnp.arrays(np.float64, controller.parameter_shape, elements=elements))


def _small_controller(draw, product: ProductPOMDP, subset: bool) -> SoftmaxController:
    """Of :func:`controllers` (K <= 1) or :func:`finite_state_controllers` (up to 3 memory states), one at random."""
    if draw(st.booleans()):
        return draw(controllers(product, max_memory=1, subset=subset))
    return draw(finite_state_controllers(product, max_memory_states=3, subset=subset))


def conventions() -> st.SearchStrategy[TimeConvention]:
    """Either time convention (observe-last first, so it is what failures shrink to)."""
    return st.sampled_from([TimeConvention.OBSERVE_LAST, TimeConvention.TRANSITION_LAST])


class EvaluationCase(NamedTuple):
    """Everything one call of an engine or estimator needs."""

    product: ProductPOMDP
    controller: SoftmaxController
    theta: np.ndarray
    horizon: int
    convention: TimeConvention


@st.composite
def evaluation_cases(
    draw,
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
    sizes = dict(
        max_states=max_states,
        min_states=min_states,
        min_actions=min_actions,
        min_observations=min_observations,
        sparse=draw(st.booleans()),
    )
    if draw(st.booleans()):
        product = draw(products(max_dfa_states=3, min_dfa_states=2, min_propositions=1, **sizes))
    else:
        product = draw(product_pomdps(**sizes))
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


#: The kinds of secret :func:`problems` draws: the bit Z_T = 1[v_T in F_sec] of the DFA's secret states, a
#: categorical class of the final product state, and the class of the initial model state (H(C(s_0) | Y)).
SECRET_KINDS = ("final", "categorical", "initial")

#: The hypothesis settings for estimator tests (the pytest plugin's marker ``exact_estimator`` applies them):
#: seeded (``derandomize``: the examples are a function of the test), hypothesis's default budget of 100
#: examples, no example database, no deadline (sampling time varies with the drawn model), and no ``explain``
#: phase (after shrinking it reruns the test on variations of the counterexample: on an estimator test it
#: multiplied the time of a failing run by 2.6, 6.4 -> 16.5 CPU s, for a report the shrunk example already gives).
ESTIMATOR_SETTINGS = settings(
    max_examples=100,
    derandomize=True,
    database=None,
    deadline=None,
    print_blob=False,
    phases=[Phase.explicit, Phase.reuse, Phase.generate, Phase.target, Phase.shrink],
    suppress_health_check=[HealthCheck.too_slow],
)


@st.composite
def problems(
    draw,
    *,
    max_states: int = 3,
    max_actions: int = 2,
    max_observations: int = 2,
    max_horizon: int = 3,
    secrets: Sequence[str] = SECRET_KINDS,
    conventions: Sequence[TimeConvention | str] = (TimeConvention.OBSERVE_LAST, TimeConvention.TRANSITION_LAST),
    max_memory: int = 1,
    max_dfa_states: int = 2,
    max_sequences: int = 2000,
    min_weight: float = 0.01,
    levels: int = 8,
) -> Problem:
    """A random :class:`~exact.model.problem.Problem`: a model, a DFA, their product with a secret, a horizon and K.

    Drawn in this order, so that a failing example shrinks towards the first secret kind and convention listed,
    one state, one action, one observation, uniform rows, K = 0 and the least horizon:

    1. the secret kind among ``secrets`` (:data:`SECRET_KINDS`) and the convention among ``conventions``;
    2. a :func:`labeled_pomdps` model of 1..``max_states`` states, 1..``max_actions`` actions,
       1..``max_observations`` observations and 0..2 propositions, its positive probabilities drawn as weights in
       [``min_weight``, 1] on ``levels`` geometric levels before normalisation (:func:`stochastic_rows`; skewed
       rows: priors and readings far from uniform), and a :func:`dfas` automaton of
       1..``max_dfa_states`` states over them;
    3. the secret: ``"final"``, the DFA's secret states (the bit Z_T); ``"categorical"``, a
       :func:`secret_partitions` class of the final product state (2..3 classes); ``"initial"``, each model
       state in one of 2..3 classes, the secret being the class of s_0 (``build_product(initial_classes=...)``);
    4. K in 0..``max_memory`` (the controller is ``problem.controller()``, last-K softmax over every action) and
       a horizon up to ``max_horizon``, lowered while the tree of sequences at theta = 0 would exceed
       ``max_sequences`` (:func:`~exact.engines.tree.estimate_sequences`), so the exact engines stay fast.

    Parameters
    ----------
    max_states, max_actions, max_observations : int
        Largest model sizes (at least 1 each).
    max_horizon : int
        Largest horizon T (at least the convention's least horizon).
    secrets : sequence of str
        The secret kinds to draw from, a non-empty subset of :data:`SECRET_KINDS`.
    conventions : sequence of TimeConvention or str
        The time conventions to draw from.
    max_memory : int
        Largest K of the last-K controller.
    max_dfa_states : int
        Largest DFA.
    max_sequences : int
        Budget on the tree of sequences at theta = 0.
    min_weight : float
        Smallest weight of a positive entry before its row is normalised.
    levels : int
        Number of weight levels (one integer choice an entry, :func:`stochastic_rows`).

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of :class:`~exact.model.problem.Problem`; ``name`` is ``"random-<kind>"`` and ``description`` the
        :func:`exact.testing.describe` text of its product.

    Examples
    --------
    What every example shrinks towards (hypothesis's ``find`` returns the simplest example that satisfies it):

    >>> from hypothesis import find, settings
    >>> small = find(problems(secrets=("initial",)), lambda p: True, settings=settings(database=None))
    >>> small.name, small.product.n_states, small.product.secret_classes.names, small.horizon, small.memory
    ('random-initial', 1, ('c0', 'c1'), 0, 0)
    """
    unknown = [kind for kind in secrets if kind not in SECRET_KINDS]
    if not secrets or unknown:
        raise ValueError(f"secrets must be a non-empty subset of {SECRET_KINDS}; got {tuple(secrets)!r}")
    kind = draw(st.sampled_from(tuple(secrets)))
    convention = TimeConvention(draw(st.sampled_from([TimeConvention(c) for c in conventions])))
    model = draw(
        labeled_pomdps(
            max_states=max_states,
            max_actions=max_actions,
            max_observations=max_observations,
            min_weight=min_weight,
            levels=levels,
        )
    )
    dfa = draw(dfas(model.propositions, max_states=max_dfa_states))
    if kind == "initial":
        k = draw(st.integers(2, 3))
        class_of = [draw(st.integers(0, k - 1)) for _ in model.states]
        classes = {f"c{c}": [s for s, label in zip(model.states, class_of) if label == c] for c in range(k)}
        product = build_product(model, dfa, convention=convention, initial_classes=classes)
    else:
        product = build_product(model, dfa, convention=convention)
        if kind == "categorical":
            product = product.with_secret(draw(secret_partitions(product, max_classes=3)))
    memory = draw(st.integers(0, max_memory))
    controller = last_observations_controller(product.observations, model.actions, memory)
    lowest = convention.least_horizon
    horizon = draw(st.integers(lowest, max(lowest, max_horizon)))
    while (
        horizon > lowest
        and estimate_sequences(product, controller, controller.zero_parameters(), horizon)[0] > max_sequences
    ):
        horizon -= 1
    return Problem(
        name=f"random-{kind}",
        product=product,
        controller_actions=model.actions,
        horizon=horizon,
        memory=memory,
        model=model,
        dfa=dfa,
        description=describe(product),
    )


def thetas(controller: FiniteStateController, *, bound: float = 2.0) -> st.SearchStrategy[np.ndarray]:
    """Parameters for ``controller``, every entry a float in ``[-bound, bound]`` (shrinking to theta = 0, the
    uniform policy): :func:`parameters` under the name :func:`problems` pairs with.

    Parameters
    ----------
    controller : FiniteStateController
        The controller (e.g. ``problem.controller()``); theta has its ``parameter_shape``.
    bound : float
        Largest magnitude of an entry.

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of float arrays.
    """
    return parameters(controller, bound=bound)


class InitialSecretCase(NamedTuple):
    """A model, a DFA, the initial-state classes ``{class: model states}``, their product and one evaluation."""

    model: LabeledPOMDP
    dfa: DFA
    classes: dict
    product: ProductPOMDP
    controller: SoftmaxController
    theta: np.ndarray
    horizon: int


@st.composite
def initial_secret_cases(draw, *, max_horizon: int = 2) -> InitialSecretCase:
    """A :func:`labeled_pomdps` model (2..3 states, 2 observations or more) and a :func:`dfas` automaton, k in 2..3
    initial-state classes (each state in a random one), a convention, a last-K controller (K <= 1), theta and a
    horizon in 1..``max_horizon``."""
    model = draw(labeled_pomdps(max_states=3, min_states=2, min_observations=2))
    dfa = draw(dfas(model.propositions, max_states=2))
    k = draw(st.integers(2, 3))
    classes: dict = {f"c{i}": [] for i in range(k)}
    for s in model.states:
        classes[f"c{draw(st.integers(0, k - 1))}"].append(s)
    convention = draw(st.sampled_from(["observe-last", "transition-last"]))
    product = build_product(model, dfa, convention=convention, initial_classes=classes)
    controller = last_observations_controller(product.observations, product.actions, draw(st.integers(0, 1)))
    theta = draw(parameters(controller))
    horizon = draw(st.integers(1, max_horizon))
    return InitialSecretCase(model, dfa, classes, product, controller, theta, horizon)


__all__ = [
    "ESTIMATOR_SETTINGS",
    "EvaluationCase",
    "InitialSecretCase",
    "MIN_WEIGHT",
    "SECRET_KINDS",
    "all_labels",
    "controllers",
    "conventions",
    "dfas",
    "evaluation_cases",
    "finite_state_controllers",
    "initial_secret_cases",
    "labeled_pomdps",
    "parameters",
    "pomdp_arrays",
    "problems",
    "product_pomdps",
    "products",
    "secret_partitions",
    "stochastic_rows",
    "thetas",
]


@st.composite
def eighths_products(draw) -> ProductPOMDP:
    """A product POMDP whose every probability is a multiple of 1/8 (an exact short decimal, e.g. 0.375)."""

    def row(width):
        cuts = sorted(draw(st.lists(st.integers(0, 8), min_size=width - 1, max_size=width - 1)))
        return [(b - a) / 8 for a, b in zip([0] + cuts, cuts + [8])]

    n, actions, observations = draw(st.integers(1, 3)), draw(st.integers(1, 2)), draw(st.integers(1, 3))
    mask = lambda: np.array([draw(st.booleans()) for _ in range(n)])  # noqa: E731
    return ProductPOMDP(
        **_names(n, actions, observations),
        transition=np.array([[row(n) for _ in range(n)] for _ in range(actions)]),
        emission=np.array([[row(observations) for _ in range(n)] for _ in range(actions)]),
        initial=np.array(row(n)),
        final=mask(),
        secret=mask(),
    )


def _rational_rows(draw, count: int, width: int) -> list[list[Fraction]]:
    """``count`` probability rows of ``width`` Fractions, integer weights 1..6 over their sum, a zero one time in
    four (a row of zeros gets one positive entry)."""
    rows = []
    for _ in range(count):
        weights = _weights(draw, width, st.integers(1, 6))
        rows.append([Fraction(w, sum(weights)) for w in weights])
    return rows


@st.composite
def rational_labeled_pomdps(
    draw, *, max_states: int = 4, max_actions: int = 2, max_observations: int = 3, max_propositions: int = 2
) -> LabeledPOMDP:
    """A random labeled POMDP with exact numbers (``model.exact``, rows of :func:`_rational_rows`; floats rounded
    once from them), propositions ``p0..`` and random labels."""
    S, A, O = (draw(st.integers(lo, hi)) for lo, hi in ((1, max_states), (1, max_actions), (1, max_observations)))
    names = _names(S, A, O, state_prefix="s")
    exact = exact_tables(
        names["states"],
        names["actions"],
        names["observations"],
        [_rational_rows(draw, S, S) for _ in range(A)],
        [_rational_rows(draw, S, O) for _ in range(A)],
        _rational_rows(draw, 1, S)[0],
    )
    transition, emission, initial = float_arrays(exact, S, O)
    propositions = tuple(f"p{i}" for i in range(draw(st.integers(0, max_propositions))))
    labels = tuple(frozenset(p for p in propositions if draw(st.booleans())) for _ in range(S))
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
def rational_products(draw, *, max_states: int = 3, max_actions: int = 2, max_observations: int = 3):
    """A random product with exact numbers (:func:`exact.model.product.product_from_exact`; 2..max states, actions,
    observations), masks with a state in and out."""
    N = draw(st.integers(2, max_states))
    A = draw(st.integers(1, max_actions))
    O = draw(st.integers(2, max_observations))
    final, secret = (_two_sided_mask(draw, N) for _ in ("final", "secret"))
    return product_from_exact(
        **_names(N, A, O),
        transition=[_rational_rows(draw, N, N) for _ in range(A)],
        emission=[_rational_rows(draw, N, O) for _ in range(A)],
        initial=_rational_rows(draw, 1, N)[0],
        final=final,
        secret=secret,
    )


@st.composite
def rational_cases(draw, *, max_horizon: int = 3):
    """(product with exact numbers, a tabular controller with random rational rows on a last-K or random memory,
    horizon, convention)."""
    product = draw(rational_products())
    subset = draw(st.integers(0, 3)) == 1
    memory = _small_controller(draw, product, subset)
    controller = TabularController(memory, _rational_rows(draw, memory.n_memory, len(memory.actions)))
    convention = draw(conventions())
    horizon = draw(st.integers(convention.least_horizon, max_horizon))
    return product, controller, horizon, convention
