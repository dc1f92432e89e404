"""Per-observation action availability: :func:`exact.model.memory.availability_mask`, the masked softmax, and
the engines.

Where each expected number comes from: the brute force over state paths (:mod:`exact.testing.oracles`) run with a
psi derived here, which puts mass only on the actions available after the last observation (the rule derived by
hand for the last-K controller: K = 1 reads ``available[last observation]``, every action before the first
observation; K = 0 intersects the sets of all observations), psi = exp(theta) / sum over the available actions,
and the softmax score by hand; it sums H, P and the score function over the paths. The engines must equal it on random
models with random availability patterns.
"""

from __future__ import annotations

from fractions import Fraction
from functools import partial

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from exact import evaluate
from exact.engines.result import Evaluation
from exact.errors import InvalidModel, InvalidModelFile
from exact.io.model_file import parse_model, problem_from_dict, problem_to_dict
from exact.model.controllers import last_observations_controller
from exact.model.memory import availability_mask
from exact.model.product import ProductPOMDP
from exact.model.tabular import TabularController
from exact.model.time import TimeConvention
from exact.testing.oracles import evaluation_of, sequence_masses, softmax_score
from exact.testing.strategies import parameters, product_pomdps


def available_actions(product: ProductPOMDP, available: dict, memory: int, observations: tuple) -> list[int]:
    """The actions the controller may take after ``observations`` (the hand-derived rule, see the module docstring)."""
    every = list(range(product.n_actions))
    if memory == 0:
        keep = set(every)
        for o in product.observations:
            keep &= {product.actions.index(a) for a in available.get(o, product.actions)}
        return sorted(keep)
    if not observations:
        return every
    last = product.observations[observations[-1]]
    return [product.actions.index(a) for a in available.get(last, product.actions)]


def oracle_over_available_actions(product, available, memory, theta, horizon) -> Evaluation:
    """The one brute force over state paths (:mod:`exact.testing.oracles`) with psi = exp(theta) / sum over the
    actions the hand-derived rule allows (the memory of the last-K controller without availability names the last K
    observations, which is all the rule reads), and the softmax score by hand."""
    memory_only = last_observations_controller(product.observations, product.actions, memory)
    psi = np.zeros(theta.shape)
    for x, seen in enumerate(memory_only.memory_names):
        acts = available_actions(product, available, memory, tuple(product.observations.index(o) for o in seen))
        z = np.exp(theta[x, acts])
        psi[x, acts] = z / z.sum()
    masses = sequence_masses(product, memory_only, psi, horizon)
    return evaluation_of(
        masses, partial(softmax_score, psi), shape=psi.shape, horizon=horizon, convention=product.convention
    )


@st.composite
def availability_cases(draw):
    product = draw(product_pomdps(max_states=3, max_actions=3, max_observations=2))
    available = {}
    for o in product.observations:
        if draw(st.booleans()):
            keep = draw(st.lists(st.sampled_from(product.actions), min_size=1, unique=True))
            available[o] = keep
    memory = draw(st.integers(0, 1))
    convention = draw(st.sampled_from(list(TimeConvention)))
    horizon = draw(st.integers(1, 3))
    return product, available, memory, convention, horizon


@settings(max_examples=100)
@given(availability_cases(), st.data())
def test_engines_equal_a_brute_force_over_the_available_actions(case, data) -> None:
    product, available, memory, convention, horizon = case
    product = ProductPOMDP(**{**product.__dict__, "available": available, "convention": convention})
    try:
        controller = last_observations_controller(
            product.observations, product.actions, memory, available=product.available
        )
    except InvalidModel as err:  # K = 0 with disjoint sets: refused, naming the observations
        assert memory == 0 and "have none in common" in str(err)
        assert not available_actions(product, available, 0, ())
        return
    theta = data.draw(parameters(controller))
    want = oracle_over_available_actions(product, available, memory, theta, horizon)
    for engine in ("tree", "merged"):
        got = evaluate(product, controller, theta, horizon, engine=engine, convention=convention)
        tol = dict(rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(got.entropy_nats, want.entropy_nats, **tol)
        np.testing.assert_allclose(got.success_probability, want.success_probability, **tol)
        np.testing.assert_allclose(got.entropy_gradient_nats, want.entropy_gradient_nats, **tol)
        np.testing.assert_allclose(got.success_gradient, want.success_gradient, **tol)
        assert got.sequences == want.sequences
        assert np.all(got.entropy_gradient_nats[~controller.action_mask] == 0.0)


def test_masked_softmax_is_exactly_zero_and_renormalised() -> None:
    """By hand: observations {x, y}; after 'y' only 'b' and 'c' are available; theta = 0 gives 1/2, 1/2 there."""
    c = last_observations_controller(("x", "y"), ("a", "b", "c"), 1, available={"y": ["c", "b"]})
    assert c.memory_names == ((), ("x",), ("y",))
    assert c.action_mask.tolist() == [[True, True, True], [True, True, True], [False, True, True]]
    psi = c.action_probabilities(np.array([[0.0] * 3, [0.0] * 3, [50.0, 0.0, 0.0]]))
    assert psi[2].tolist() == [0.0, 0.5, 0.5]
    np.testing.assert_allclose(psi[0], [1 / 3] * 3, rtol=0, atol=1e-15)
    grad = c.score_gradient(np.zeros((3, 3)), np.ones((3, 3)))
    assert grad[2, 0] == 0.0
    table = TabularController.uniform(c)
    assert table.probabilities[2] == (0, Fraction(1, 2), Fraction(1, 2))


def test_initial_observation_starts_the_memory_after_it() -> None:
    c = last_observations_controller(("x", "y"), ("a", "b"), 1, available={"y": ["b"]}, initial_observation="y")
    assert c.memory_names[c.initial_memory] == ("y",)
    assert c.action_mask[c.initial_memory].tolist() == [False, True]


def test_k0_with_disjoint_sets_is_refused_naming_the_observations() -> None:
    with pytest.raises(InvalidModel, match=r"memory \(\).*'x', 'y'.*none in common"):
        last_observations_controller(("x", "y"), ("a", "b"), 0, available={"x": ["a"], "y": ["b"]})


def test_tabular_probability_on_an_unavailable_action_is_refused() -> None:
    c = last_observations_controller(("x",), ("a", "b"), 1, available={"x": ["a"]})
    with pytest.raises(InvalidModel, match=r"psi\('b' \| memory \('x',\)\).*not available"):
        TabularController(c, ((Fraction(1, 2),) * 2, (Fraction(1, 2),) * 2))


def test_general_memory_intersects_the_observations_leading_to_it() -> None:
    """Memory 1 follows 'x' and 'y' (update table below); 'x' allows {a, b}, 'y' allows {b, c}: only b is safe."""
    update = np.array([[1, 1], [1, 0]])
    mask = availability_mask(update, 0, ("x", "y"), ("a", "b", "c"), {"x": ["a", "b"], "y": ["b", "c"]})
    assert mask.tolist() == [[False, True, True], [False, True, False]]


# ----------------------------------------------------------------------------------------------------------------
# The model-file field


def availability_file() -> dict:
    """Two rooms; 'go' from r0 emits o1 (a door opens) and leads to r1, where only 'stay' is available after o1;
    so r1, entered only after o1, needs no 'go' row (the start is r0, where every action is available)."""
    return {
        "format": "exact-perception/1",
        "states": ["r0", "r1"],
        "actions": ["go", "stay"],
        "observations": ["o0", "o1"],
        "propositions": ["in1"],
        "initial": {"r0": 1},
        "labels": {"r1": ["in1"]},
        "available": {"o1": ["stay"]},
        "transitions": {"go": {"r0": {"r1": 1}}, "stay": {"r0": {"r0": 1}, "r1": {"r1": 1}}},
        "emissions": {"go": {"r0": {"o1": 1}}, "stay": {"r0": {"o0": 1}, "r1": {"o1": 1}}},
        "task": "F in1",
        "convention": "transition-last",
    }


def test_model_files_need_no_rows_for_unavailable_actions() -> None:
    problem = problem_from_dict(availability_file())
    assert dict(problem.product.available) == {"o1": ("stay",)}
    controller = problem.controller(1)
    assert controller.action_mask[controller.memory_names.index(("o1",))].tolist() == [False, True]
    model = problem.model
    r1 = model.states.index("r1")
    assert model.transition[0][r1, r1] == 1.0  # the filled self-loop of the unavailable 'go'
    # theta = 0, T = 2: a_0 in {go, stay} 1/2 each; W = in1 reached by s_2 iff a_0 = go or (stay then go): 3/4
    ev = evaluate(problem.product, controller, controller.zero_parameters(), 2, convention=problem.convention)
    assert ev.success_probability == pytest.approx(0.75, abs=1e-15)
    back = parse_model(problem_to_dict(model, problem.dfa, name="rooms", convention="transition-last"))
    assert dict(back.model.available) == {"o1": ("stay",)}


def test_a_missing_row_of_an_available_action_is_named_with_its_reason() -> None:
    data = availability_file()
    data["available"] = {"o1": ["go", "stay"]}
    with pytest.raises(
        InvalidModelFile,
        match=r"transitions\.go\.r1: no row for state 'r1': action 'go' is "
        r"available there \(after observation 'o1'\)",
    ):
        problem_from_dict(data)
