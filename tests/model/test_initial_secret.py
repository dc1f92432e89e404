"""Initial-state secrets: C = the class of s_0, recorded in the product by build_product's
``initial_classes`` so that every engine reads it on v_T unchanged.

Expected numbers: the brute-force oracle over state paths (exact.testing.oracles); the look-or-go example of
docs/model-format.md, whose DFA secret F_sec = {qa, fa} is the type, which is the initial state's class; the
information inequality H(C | Y_{0:T+1}) <= H(C | Y_{0:T}) (conditioning on more never increases entropy).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings

from exact import EngineOptions, evaluate
from exact.errors import InvalidModel
from exact.model.product import build_product
from exact.testing.oracles import assert_same_values, brute_force
from exact.testing.strategies import initial_secret_cases

TOL = dict(rtol=0.0, atol=1e-12)


@settings(max_examples=40)
@given(initial_secret_cases())
def test_initial_state_secret_equals_brute_force(case):
    model, dfa, classes, product, controller, theta, horizon = case
    want = brute_force(product, controller, theta, horizon)
    prior = [sum(model.initial[model.states.index(s)] for s in members) for members in classes.values()]
    np.testing.assert_allclose(want.class_probabilities, prior, **TOL)  # C is fixed at time 0
    plain = build_product(model, dfa, convention=product.convention)
    assert product.n_states <= len(classes) * plain.n_states
    for engine in ("tree", "merged"):
        assert_same_values(
            evaluate(product, controller, theta, horizon, engine=EngineOptions(engine=engine, max_sequences=None)), want
        )


@settings(max_examples=40)
@given(initial_secret_cases(max_horizon=3))
def test_conditioning_on_more_never_increases_the_initial_secrets_entropy(case):
    """H(C | Y_{0:T+1}) <= H(C | Y_{0:T}): Y_{0:T} is a function of Y_{0:T+1} and C does not depend on T."""
    _, _, _, product, controller, theta, horizon = case
    shorter = evaluate(product, controller, theta, horizon, engine="merged").entropy_nats
    longer = evaluate(product, controller, theta, horizon + 1, engine="merged").entropy_nats
    assert longer <= shorter + 1e-12


def test_initial_secret_of_the_look_or_go_example_is_its_dfa_secret():
    """In docs/model-format.md's example the DFA's F_sec = {qa, fa} holds exactly when s_0 = adversary, so the
    initial-state secret {nominal: [nominal], adversary: [adversary]} has the same H and P(C = adversary) = 1/2
    (the prior), and the product the same four states, renamed with their class."""
    from exact.io.model_file import problem_from_dict
    from exact.testing.fuzz import doc_example

    problem = problem_from_dict(doc_example())
    initial = build_product(
        problem.model, problem.dfa, initial_classes={"adversary": ["adversary"], "nominal": ["nominal", "goal"]}
    )
    assert initial.states == ("nominal:nominal|qn", "adversary:adversary|qa", "nominal:goal|fn", "adversary:goal|fa")
    controller = problem.controller(1)
    for horizon in (1, 2, 3):
        a = evaluate(problem.product, controller, controller.zero_parameters(), horizon)
        b = evaluate(initial, controller, controller.zero_parameters(), horizon)
        assert b.entropy_nats == pytest.approx(a.entropy_nats, abs=1e-15)
        assert b.class_probabilities == pytest.approx((0.5, 0.5), abs=1e-15)


@pytest.mark.parametrize(
    "classes, message",
    [
        ({"a": ["nominal"], "b": ["goal"]}, "do not cover the initial states: 'adversary' \\(mu_0 = 0.5\\) is in none"),
        (
            {"a": ["nominal", "adversary"], "b": ["adversary"]},
            "not mutually exclusive: model state 'adversary' is in class 'a' and in class 'b'",
        ),
        ({"a": ["nominal", "adversary"], "b": ["x"]}, "class 'b' names 'x', which is not a model state"),
        ({"a": ["nominal", "adversary"]}, "at least two classes"),
    ],
)
def test_bad_initial_classes_are_refused_by_name(classes, message):
    from exact.io.model_file import problem_from_dict
    from exact.testing.fuzz import doc_example

    problem = problem_from_dict(doc_example())
    with pytest.raises(InvalidModel, match=message):
        build_product(problem.model, problem.dfa, initial_classes=classes)


def test_model_file_initial_secret():
    """``"secret": {"initial": {...}}`` in a model file (with an automaton, whose F_sec it replaces; or with a
    task): the same numbers as the Python construction; malformed ones refused with the JSON path."""
    from exact.errors import InvalidModelFile
    from exact.io.model_file import problem_from_dict
    from exact.testing.fuzz import doc_example, task_example

    classes = {"adversary": ["adversary"], "nominal": ["nominal"]}
    for base in (doc_example, task_example):
        data = base()
        if "automaton" in data:
            with pytest.raises(
                InvalidModelFile,
                match="m.json: secret: the secret is given twice: the initial-state "
                "secret replaces the automaton's 'secret'",
            ):
                problem_from_dict({**data, "secret": {"initial": classes}}, source="m.json")
            data["automaton"]["secret"] = []
        data["secret"] = {"initial": classes}
        problem = problem_from_dict(data, source="m.json")
        assert problem.product.secret_classes.names == ("adversary", "nominal")
        controller = problem.controller(1)
        plain = problem_from_dict(doc_example())
        want = evaluate(plain.product, controller, controller.zero_parameters(), 2).entropy_nats
        assert evaluate(problem.product, controller, controller.zero_parameters(), 2).entropy_nats == pytest.approx(
            want, abs=1e-15
        )
    data = doc_example()
    data["secret"] = {"initial": {"adversary": ["adversary"], "nominal": ["goal"]}}
    with pytest.raises(
        InvalidModelFile,
        match="m.json: secret.initial: the initial secret classes do not cover the "
        "initial states: 'nominal' \\(initial probability 1/2\\)",
    ):
        problem_from_dict(data, source="m.json")
    data["secret"] = {"initial": {"adversary": ["adversary"], "nominal": ["nominal", "adversary"]}}
    with pytest.raises(
        InvalidModelFile,
        match="m.json: secret.initial.nominal: the initial secret classes are not "
        "mutually exclusive: state 'adversary'",
    ):
        problem_from_dict(data, source="m.json")
    data["secret"] = {"initial": {"adversary": ["adversary"], "nominal": ["nominl"]}}
    with pytest.raises(InvalidModelFile, match="m.json: secret.initial.nominal\\[0\\]: unknown state 'nominl'"):
        problem_from_dict(data, source="m.json")


def test_rational_engine_on_a_two_class_initial_secret():
    """The rational engine lifts the class-tagged product through its (s, q) origin: on the look-or-go example the
    initial-state secret {adversary, nominal} is the DFA's secret, so P(C = adversary) = 1/2 and H are exactly those
    of the plain file, and equal the float engine's to rounding."""
    from exact.engines.rational import evaluate_rational
    from exact.io.model_file import problem_from_dict
    from exact.model.tabular import TabularController
    from exact.testing.fuzz import doc_example

    data = doc_example()
    data["automaton"]["secret"] = []
    data["secret"] = {"initial": {"adversary": ["adversary"], "nominal": ["nominal"]}}
    initial, plain = problem_from_dict(data), problem_from_dict(doc_example())
    table = TabularController.uniform(initial.controller(1))
    got = evaluate_rational(initial.exact_product(), table, 2)
    want = evaluate_rational(plain.exact_product(), table, 2)
    assert got.secret_probability == want.secret_probability == 1 / 2 and got.entropy_nats == want.entropy_nats
    floats = evaluate(initial.product, table, table.zero_parameters(), 2)
    assert abs(floats.entropy_nats - float(got.entropy_nats)) <= 1e-14
