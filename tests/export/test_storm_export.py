"""Exported PRISM and DRN text read by Storm: what it builds (states, transitions, observations) and the values it
computes, on models small enough to derive everything by hand.

Where each expected number comes from: by hand, in the docstrings (the drift model of test_export_chain, whose chain
is derived there, and a hidden coin read by a noisy peek); Storm is the judge of the files.
"""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from exact.errors import InvalidArgument, InvalidModel
from exact.examples import load_example
from exact.io.model_file import parse_model
from exact.model.controllers import last_observations_controller
from exact.model.product import ProductPOMDP, decimal_product
from exact.model.tabular import TabularController
from exact.model.time import TimeConvention
from exact.testing.models import drift_policy, drift_product, peek_coin, thirds_file
from exact.testing.oracles import reachable_layer_sizes
from model_export import (
    ExportError,
    StormFailure,
    build_model,
    dtmc_drn,
    dtmc_prism,
    induced_dtmc,
    pomdp_drn,
    pomdp_prism,
    split_pomdp,
    storm_bounds,
)
from model_export.prism import action_identifiers
from model_export.tables import probability_literal

OBSERVE_LAST, TRANSITION_LAST = TimeConvention.OBSERVE_LAST, TimeConvention.TRANSITION_LAST
DTMC_WRITERS = {"prism": dtmc_prism, "drn": dtmc_drn}
POMDP_WRITERS = {"prism": pomdp_prism, "drn": pomdp_drn}


def uniform(product, controller, horizon, convention):
    """The exact chain of the uniform policy (theta = 0) on the product's floats read as decimals."""
    return induced_dtmc(
        decimal_product(product).with_convention(convention),
        TabularController.uniform(controller),
        None,
        horizon,
        exact=True,
    )


@pytest.mark.parametrize("convention, states, transitions", [(TRANSITION_LAST, 7, 12), (OBSERVE_LAST, 11, 20)])
@pytest.mark.parametrize("model_format", ["prism", "drn"])
def test_drift_dtmc_files(model_format, convention, states, transitions):
    """The drift chain of test_export_chain (7 / 11 states, P(W_2 = 1) = 1/4, P(Z_2 = 1) = 3/4). Transitions,
    transition-last: start 2; (A,x) 4 (swap reaches all four (v, o), stay two of them); (A,y) 2 (stays, shows x or
    y); four self-loops: 12. Observe-last: the four layer-2 states each observe x or y without moving (8) and
    layer 3 loops (4): 2 + 4 + 2 + 8 + 4 = 20. The bounded and the unbounded formula agree (read is hit at step D
    only); the float build gives the same numbers to 1e-12."""
    product = drift_product()
    controller = last_observations_controller(product.observations, product.actions, 1)
    dtmc = induced_dtmc(
        decimal_product(product).with_convention(convention), drift_policy(controller), None, 2, exact=True
    )
    text = DTMC_WRITERS[model_format](dtmc)
    model = build_model(text, model_format, exact=True)
    assert model.n_states == states and model.model.nr_transitions == transitions == dtmc.n_transitions
    assert model.check(dtmc.formula("final")) == Fraction(1, 4)
    assert model.check(dtmc.formula("secret")) == Fraction(3, 4)
    assert model.check('P=? [F ("read" & "final")]') == Fraction(1, 4)
    floats = build_model(text, model_format, exact=False)
    assert floats.check(dtmc.formula("final")) == pytest.approx(0.25, abs=1e-12)


@pytest.mark.parametrize("model_format", ["prism", "drn"])
def test_visiting_a_set_that_is_not_absorbing_is_not_reading_it(model_format):
    """Uniform drift from A, T = 2, transition-last: P(v_2 = B) = 3/8, but P(B visited by step 2) =
    1 - P(A, A, A) = 1 - (3/4)^2 = 7/16: ``F<=D "final"`` is W_T only for absorbing F."""
    product = drift_product()
    controller = last_observations_controller(product.observations, product.actions, 0)
    dtmc = uniform(product, controller, 2, TRANSITION_LAST)
    model = build_model(DTMC_WRITERS[model_format](dtmc), model_format, exact=True)
    assert model.check(dtmc.formula("final")) == Fraction(3, 8)
    assert model.check(dtmc.visit_formula("final")) == Fraction(7, 16)


@pytest.mark.parametrize("model_format", ["prism", "drn"])
@pytest.mark.parametrize("horizon, states, observations", [(None, 6, 4), (2, 10, 6)])
def test_split_drift_pomdp_files(model_format, horizon, states, observations):
    """Split drift from A: the draw state leads to (A, none), which reaches (A,x), (A,y) by stay and all four
    (v, o) by swap: 6 states, observations draw, start, x, y; unrolled to 2: draw + 1 + 4 + 4 = 10 states,
    observations draw, start@0, x@1, y@1, x@2, y@2. Both actions everywhere: 2 choices a state."""
    pomdp = split_pomdp(decimal_product(drift_product()), horizon=horizon, exact=True)
    model = build_model(POMDP_WRITERS[model_format](pomdp), model_format, exact=True, pomdp=True)
    assert pomdp.n_states == model.n_states == states
    assert model.model.nr_observations == len(pomdp.observation_names) == observations
    assert model.model.nr_choices == pomdp.n_choices == 2 * states


def test_drift_bounds():
    """Unrolled to T = 2. Seeing the state: swap at A (to B w.p. 1/2), stay at B; again at t = 1: 1/2 + 1/4 = 3/4.
    Seeing only the observations: after the first step the policy knows v only through o_0; swap shows nothing, so
    after swap the belief is (1/2, 1/2) and either action gives 1/2; after stay v = A surely and a swap gives 1/2.
    The best observation-based value is 1/2."""
    bounds = storm_bounds(decimal_product(drift_product()), ("stay", "swap"), 2, exact=True)
    assert bounds.exact and bounds.fully_observable == Fraction(3, 4)
    assert bounds.belief_complete and bounds.observation_based == pytest.approx(0.5, abs=1e-12)


@pytest.mark.parametrize("horizon, expected", [(1, 0.5), (2, 0.75), (3, 0.75), (4, 27 / 32)])
def test_peek_coin_bounds(horizon, expected):
    """The peek-coin optimum of the docstring of :func:`peek_coin`; the fully observable MDP guesses right: 1."""
    product = peek_coin()
    bounds = storm_bounds(decimal_product(product), product.actions, horizon, exact=True)
    assert bounds.fully_observable == 1
    assert bounds.belief_complete and bounds.observation_based == pytest.approx(expected, abs=1e-12)


def test_literals_and_action_labels():
    assert probability_literal(Fraction(3, 8)) == "3/8" and probability_literal(Fraction(1)) == "1"
    assert probability_literal(0.1) == "0.1" and float(probability_literal(1 / 3)) == 1 / 3
    assert action_identifiers(("a", "go-left", "init", "Pmax")) == ("a", "act1", "act2", "act3")
    with pytest.raises(ExportError, match="colliding PRISM labels"):
        action_identifiers(("act1", "x-y"))


def test_renamed_actions_reach_storm():
    """Actions that are not PRISM identifiers are written act<k>: the POMDP still builds, with those labels."""
    base = drift_product()
    product = ProductPOMDP(
        states=base.states,
        actions=("stay here", "init"),
        observations=base.observations,
        transition=base.transition,
        emission=base.emission,
        initial=base.initial,
        final=base.final,
        secret=base.secret,
    )
    pomdp = split_pomdp(product)
    for model_format in ("prism", "drn"):
        model = build_model(POMDP_WRITERS[model_format](pomdp), model_format, exact=False, pomdp=True).model
        assert model.choice_labeling.get_labels() == {"act0", "act1"}


def test_a_file_whose_fractions_do_not_sum_to_one_is_refused_before_export():
    """0.3333333333 three times sums to 1 - 10^-10, inside the float tolerance (the file loads), but not 1: exact
    arithmetic refuses it, naming the row; float export works."""
    data = {
        **thirds_file(),
        "transitions": {
            "go": {
                **thirds_file()["transitions"]["go"],
                "s0": {"s0": "0.3333333333", "s1": "0.3333333333", "s2": "0.3333333333"},
            }
        },
    }
    spec = parse_model(data, source="almost.json")
    problem = spec.problem()
    product = problem.product
    assert spec.model.exact is None and product.exact is None
    with pytest.raises(
        InvalidModel,
        match=r"transition row P\(\.\|s='s0', a='go'\) sums to 9999999999/10000000000, "
        r"not exactly 1",
    ):
        problem.exact_product()
    with pytest.raises(InvalidArgument, match="this product has no exact numbers"):
        split_pomdp(product, exact=True)
    controller = last_observations_controller(product.observations, product.actions, 0)
    text = dtmc_drn(induced_dtmc(product, controller, controller.zero_parameters(), 2))
    assert build_model(text, "drn", exact=False).n_states > 1


def test_storm_errors_are_reported_with_storms_message():
    """A hand-written substochastic command: Storm's exploration checks (exact builds) refuse it."""
    text = "dtmc\nmodule m\n  s : [0..1] init 0;\n  [] s=0 -> 1/2:(s'=1);\n  [] s=1 -> true;\nendmodule\n"
    with pytest.raises(StormFailure, match="Storm could not build the PRISM model: .*"):
        build_model(text, "prism", exact=True)
    with pytest.raises(ExportError, match="unknown model format 'jani'"):
        build_model(text, "jani", exact=True)
    controller = last_observations_controller(("x", "y"), ("stay", "swap"), 0)
    model = build_model(dtmc_drn(uniform(drift_product(), controller, 1, OBSERVE_LAST)), "drn", exact=True)
    with pytest.raises(StormFailure, match="unknown label 'goal'"):
        model.check('P=? [F "goal"]')


def split_state_count(product, actions, horizon=None) -> int:
    """Oracle: the draw state plus the (v, o[, t]) reachable from (v_0, none[, 0]), by a plain search over the
    supports of E and Delta (independent of model_export.pomdp)."""
    frontier = {(int(v), None, 0) for v in np.flatnonzero(product.initial > 0)}
    seen = set(frontier)
    while frontier:
        frontier = {
            (int(v2), int(o), t + 1)
            for v, _, t in frontier
            if horizon is None or t < horizon
            for a in (product.actions.index(name) for name in actions)
            for o in np.flatnonzero(product.emission[a, v] > 0)
            for v2 in product.transition[a][[v]].indices
        }
        frontier = {s if horizon is not None else (s[0], s[1], 0) for s in frontier} - seen
        seen |= frontier
    return 1 + len(seen)


@pytest.mark.parametrize(
    "semantics, goals, dtmc_states, split_states, unrolled_states",
    [
        ("paper", "overlapping", 373, 88, 199),
        ("paper", "disjoint", 383, 109, 198),
        ("authors-code", "overlapping", 256, 87, 199),
        ("authors-code", "disjoint", 272, 101, 200),
    ],
)
def test_example_prism_files_build_to_the_expected_sizes(semantics, goals, dtmc_states, split_states, unrolled_states):
    """T = 5, K = 2, theta = 0. The chain sizes are the reachability oracle's (exact.testing.oracles), the split POMDP
    sizes (time-free, and unrolled to 5) :func:`split_state_count`'s; Storm builds the PRISM programs to them."""
    problem = load_example("uav-ground-robot", semantics=semantics, goals=goals)
    controller, actions = problem.controller(), problem.controller_actions
    assert sum(reachable_layer_sizes(problem.product, controller, 5, problem.convention)) == dtmc_states
    dtmc = uniform(problem.product, controller, 5, problem.convention)
    assert build_model(dtmc_prism(dtmc), "prism", exact=True).n_states == dtmc_states
    for horizon, states in ((None, split_states), (5, unrolled_states)):
        assert split_state_count(problem.product, actions, horizon) == states
        pomdp = split_pomdp(problem.product, actions, horizon=horizon)
        assert build_model(pomdp_prism(pomdp), "prism", exact=False, pomdp=True).n_states == states
