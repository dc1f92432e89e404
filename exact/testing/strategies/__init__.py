"""Hypothesis strategies for random, valid inputs of the exact engines.

Every strategy is a :func:`hypothesis.strategies.composite` that draws its sizes first and its entries next, so a
failing example shrinks towards few states, few actions, uniform rows and theta = 0. Sizes are small by
default: the exact engines enumerate sequences, and horizons up to 3 stay fast.

Whole problems (``_problems``), the strategy to test an estimator with:

- :func:`problems`: a whole :class:`~exact.model.problem.Problem` (model, DFA, product, controller settings and
  horizon) with a secret of a chosen kind (:data:`SECRET_KINDS`: the bit Z_T at the end, a categorical class of the
  final state, or the class of the initial state); :func:`thetas` draws its controller's parameters, and
  :data:`ESTIMATOR_SETTINGS` are the settings of an estimator test.

Models (``_models``, and ``_dfas`` for the automata):

- :func:`stochastic_rows`: arrays whose last axis are probability vectors (with exact zeros sometimes);
- :func:`pomdp_arrays`: names and rows shared by models and products;
- :func:`labeled_pomdps`: :class:`~exact.model.pomdp.LabeledPOMDP` with names ``s0..``, ``a0..``, ``o0..``, ``p0..``;
- :func:`dfas`: complete, deterministic :class:`~exact.logic.dfa.DFA` over given propositions, guards given as
  explicit label sets that partition 2^AP (:func:`all_labels`) in every state, random final and secret sets;
- :func:`products`: :func:`~exact.model.product.build_product` of the two;
- :func:`product_pomdps`: a product POMDP drawn directly (random rows and final / secret masks), no DFA;
- :func:`secret_partitions`: a categorical secret (k classes) on a product.

Controllers (``_controllers``):

- :func:`controllers`: :func:`~exact.model.controllers.last_observations_controller` for a product;
- :func:`finite_state_controllers`: softmax controllers with a random memory update and initial memory;
- :func:`parameters` (and :func:`thetas`): theta arrays for a controller, entries in ``[-bound, bound]``;
- :func:`conventions`: the two time conventions.

Cases for the package's own tests (``_cases``):

- :func:`evaluation_cases`: a whole :class:`EvaluationCase` (product, controller, theta, horizon, convention), the
  horizon lowered until the exact engine visits at most ``max_sequences`` sequences;
- :func:`initial_secret_cases`: an :class:`InitialSecretCase`, a product whose secret is the class of the initial
  state (``build_product``'s ``initial_classes``) with a controller, theta and horizon;
- :func:`eighths_products`: product POMDPs whose probabilities are multiples of 1/8 (exact short decimals);
- :func:`rational_labeled_pomdps`: a labeled POMDP with random exact numbers (``model.exact``);
- :func:`rational_products`, :func:`rational_cases`: products with random rational numbers (``product.exact``),
  and whole cases for the rational engine (:class:`RationalCase`, with a tabular controller of rational rows).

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

from ._cases import (
    EvaluationCase,
    InitialSecretCase,
    RationalCase,
    eighths_products,
    evaluation_cases,
    initial_secret_cases,
    rational_cases,
    rational_labeled_pomdps,
    rational_products,
)
from ._controllers import controllers, conventions, finite_state_controllers, parameters, thetas
from ._dfas import all_labels, dfas
from ._models import (
    MIN_WEIGHT,
    labeled_pomdps,
    pomdp_arrays,
    product_pomdps,
    products,
    secret_partitions,
    stochastic_rows,
)
from ._problems import ESTIMATOR_SETTINGS, SECRET_KINDS, problems

__all__ = [
    # whole problems
    "ESTIMATOR_SETTINGS",
    "SECRET_KINDS",
    "problems",
    # models
    "MIN_WEIGHT",
    "all_labels",
    "dfas",
    "labeled_pomdps",
    "pomdp_arrays",
    "product_pomdps",
    "products",
    "secret_partitions",
    "stochastic_rows",
    # controllers
    "controllers",
    "conventions",
    "finite_state_controllers",
    "parameters",
    "thetas",
    # cases for the package's own tests
    "EvaluationCase",
    "InitialSecretCase",
    "RationalCase",
    "eighths_products",
    "evaluation_cases",
    "initial_secret_cases",
    "rational_cases",
    "rational_labeled_pomdps",
    "rational_products",
]
