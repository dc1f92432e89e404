"""Categorical secrets (exact.model.secret): a partition of the product's states into k named classes.

Expected numbers: the brute-force oracle over state paths (exact.testing.oracles.brute_force, which multiplies mu_0,
psi, E and Delta entry by entry and groups paths by y); central finite differences of the engines' own values;
hand derivations in the docstrings of the small cases.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from exact import EngineOptions, evaluate
from exact.errors import InvalidModel
from exact.examples import load_example
from exact.model.product import ProductPOMDP
from exact.model.secret import BINARY_CLASSES, SecretPartition, binary_partition
from exact.testing import check_gradient
from exact.testing.oracles import assert_same_values, brute_force
from exact.testing.strategies import evaluation_cases, secret_partitions

TOL = dict(rtol=0.0, atol=1e-12)


@settings(max_examples=40)
@given(st.data())
def test_categorical_secret_equals_brute_force_over_state_paths(data):
    case = data.draw(evaluation_cases(max_horizon=3, max_sequences=800))
    product = case.product.with_secret(data.draw(secret_partitions(case.product)))
    want = brute_force(product, case.controller, case.theta, case.horizon)
    assert abs(sum(want.class_probabilities) - 1.0) <= 1e-12
    assert -1e-15 <= want.entropy_nats <= math.log(product.secret_classes.k) + 1e-12
    for engine in ("tree", "merged"):
        got = evaluate(
            product, case.controller, case.theta, case.horizon, engine=EngineOptions(engine=engine, max_sequences=None)
        )
        assert_same_values(got, want)


@settings(max_examples=20)
@given(st.data())
def test_categorical_entropy_gradient_equals_finite_differences(data):
    case = data.draw(evaluation_cases(max_horizon=3, max_sequences=500))
    product = case.product.with_secret(data.draw(secret_partitions(case.product)))
    got = evaluate(product, case.controller, case.theta, case.horizon, engine="merged")

    def entropy(theta):
        return evaluate(product, case.controller, theta, case.horizon, engine="merged").entropy_nats

    error, _ = check_gradient(entropy, got.entropy_gradient_nats, case.theta, step=1e-6, floor=1e-6)
    assert error < 1e-5


def test_binary_secret_is_the_two_class_partition_bit_for_bit():
    """The bit as an explicit partition (F_sec, not F_sec), under other class names, gives the same floats: the
    arithmetic does not depend on how the partition was given."""
    problem = load_example("uav-ground-robot")
    controller = problem.controller(memory=1)
    theta = np.random.default_rng(3).normal(size=controller.parameter_shape)
    plain = problem.product
    named = plain.with_secret(SecretPartition(("adversary", "nominal"), binary_partition(plain.secret).class_of))
    for engine in ("tree", "merged"):
        a = evaluate(plain, controller, theta, 3, engine=engine)
        b = evaluate(named, controller, theta, 3, engine=engine)
        assert a.entropy_nats == b.entropy_nats and a.secret_probability == b.secret_probability
        assert np.array_equal(a.entropy_gradient_nats, b.entropy_gradient_nats)
        assert a.class_names == BINARY_CLASSES and b.class_names == ("adversary", "nominal")
        assert a.class_probabilities == b.class_probabilities


def three_state_product() -> ProductPOMDP:
    """Three states, one action, two observations; the initial state is uniform and never moves; v0 emits o0
    surely, v1 and v2 emit o0 or o1 with probability 1/2 each."""
    emission = np.array([[[1.0, 0.0], [0.5, 0.5], [0.5, 0.5]]])
    return ProductPOMDP(
        states=("v0", "v1", "v2"),
        actions=("a",),
        observations=("o0", "o1"),
        transition=(np.eye(3),),
        emission=emission,
        initial=np.full(3, 1 / 3),
        final=np.array([True, False, False]),
        secret=np.array([True, False, False]),
        convention="observe-last",
    )


def test_three_classes_by_hand():
    """Horizon 0 (one observation), classes {v0}, {v1}, {v2}. P(o0) = 1/3 + 1/6 + 1/6 = 2/3 with posterior
    (1/2, 1/4, 1/4): entropy 1.5 bits; P(o1) = 1/3 with posterior (0, 1/2, 1/2): 1 bit. H = 2/3 * 1.5 + 1/3 * 1
    = 4/3 bits; P(C = c) = 1/3 each."""
    from exact.model.controllers import last_observations_controller

    product = three_state_product().with_secret({"first": ["v0"], "second": ["v1"], "third": ["v2"]})
    controller = last_observations_controller(product.observations, product.actions, 0)
    for engine in ("tree", "merged"):
        result = evaluate(product, controller, controller.zero_parameters(), 0, engine=engine)
        assert result.entropy_bits == pytest.approx(4 / 3, abs=1e-14)
        assert result.class_probabilities == pytest.approx((1 / 3,) * 3, abs=1e-15)
        assert result.class_names == ("first", "second", "third")


@pytest.mark.parametrize(
    "classes, message",
    [
        (
            {"a": ["v0", "v1"], "b": ["v1", "v2"]},
            "not mutually exclusive: product state 'v1' is in class 'a' and in class 'b'",
        ),
        ({"a": ["v0"], "b": ["v1"]}, "do not cover every product state: 'v2' is in none of 'a', 'b'"),
        ({"a": ["v0", "v1", "v2"]}, "at least two classes"),
        ({"a": ["v0"], "b": ["v1", "w"]}, "class 'b' names 'w', which is not a product state"),
    ],
)
def test_bad_partitions_are_refused_naming_the_state(classes, message):
    with pytest.raises(InvalidModel, match=message.replace("(", r"\(")):
        three_state_product().with_secret(classes)


def test_dfa_state_secret_names_the_offending_dfa_state():
    problem = load_example("uav-ground-robot")
    states = problem.dfa.states
    with pytest.raises(InvalidModel, match="do not cover every DFA state: 'q4' is in none"):
        problem.product.with_dfa_secret(states, {"early": ["q0", "q1"], "late": ["q2", "q3"]})
    opacity = problem.product.with_dfa_secret(states, {"q0/q1": ["q0", "q1"], "q2": ["q2"], "q3/q4": ["q3", "q4"]})
    assert opacity.secret_classes.k == 3
    q_of = [problem.dfa.states[q] for _, q in opacity.origin]
    assert [opacity.secret_classes.names[c] for c in opacity.secret_classes.class_of] == [
        {"q0": "q0/q1", "q1": "q0/q1", "q2": "q2", "q3": "q3/q4", "q4": "q3/q4"}[q] for q in q_of
    ]


def test_rational_engine_refuses_categorical_secrets():
    from exact.engines.rational import evaluate_rational
    from exact.errors import InvalidArgument
    from exact.model.tabular import TabularController

    problem = load_example("uav-ground-robot")
    opacity = problem.product.with_dfa_secret(problem.dfa.states, {"a": ["q0", "q1"], "b": ["q2"], "c": ["q3", "q4"]})
    assert opacity.exact is problem.product.exact  # the exact numbers stay with the product
    with pytest.raises(InvalidArgument, match="one-bit secret's entropy only; this product's secret has 3 classes"):
        evaluate_rational(opacity, TabularController.uniform(problem.controller()), 1)


# ----------------------------------------------------------------------------------------------------------------
# Model files: "secret" as a list of formulas or of DFA-state lists, "secret_classes"


def doc_problem(**changes):
    from exact.io.model_file import problem_from_dict
    from exact.testing.fuzz import doc_example, task_example

    data = task_example() if "task" in changes.get("base", "") else doc_example()
    changes.pop("base", None)
    for key, value in changes.items():
        if key == "automaton_secret":
            data["automaton"]["secret"] = value
        else:
            data[key] = value
    return problem_from_dict(data, source="m.json")


def doc_values(problem, horizon=1):
    controller = problem.controller(1)
    return evaluate(problem.product, controller, controller.zero_parameters(), horizon, engine="merged")


@pytest.mark.parametrize("form", ["secret_classes", "automaton lists", "formula list"])
def test_model_file_two_class_secret_forms_give_the_binary_numbers(form):
    """The worked example of docs/model-format.md (secret = the type) with its secret given as two classes: the
    same H and P(Z = 1) as the binary file (whose numbers tests/io/test_io.py derives by hand)."""
    binary = doc_values(doc_problem())
    if form == "secret_classes":
        problem = doc_problem(
            automaton_secret=[], secret_classes={"adversary": ["qa", "fa"], "nominal": ["q0", "qn", "fn"]}
        )
    elif form == "automaton lists":
        problem = doc_problem(automaton_secret=[["qa", "fa"], ["q0", "qn", "fn"]])
    else:
        problem = doc_problem(base="task", secret=["tau", "!tau"])
    got = doc_values(problem)
    assert got.entropy_nats == pytest.approx(binary.entropy_nats, abs=1e-15)
    assert got.class_probabilities == pytest.approx(binary.class_probabilities, abs=1e-15)
    assert got.class_names[0] in ("adversary", "{qa, fa}", "tau")


def test_model_file_three_formula_classes_equal_brute_force():
    """Three classes by LTLf formulas on the worked example (the type, and for the nominal type whether the goal
    is reached); the engines equal the oracle over state paths at T = 2."""
    problem = doc_problem(base="task", secret=["tau", "!tau & F g", "!tau & !F g"])
    assert problem.product.secret_classes.names == ("tau", "!tau & F g", "!tau & !F g")
    controller = problem.controller(1)
    theta = np.random.default_rng(5).normal(size=controller.parameter_shape)
    want = brute_force(problem.product, controller, theta, 2)
    for engine in ("tree", "merged"):
        assert_same_values(evaluate(problem.product, controller, theta, 2, engine=engine), want)
    assert want.class_probabilities[0] == pytest.approx(0.5, abs=1e-15)


@pytest.mark.parametrize(
    "changes, message",
    [
        (
            dict(automaton_secret=[], secret_classes={"a": ["qa", "fa"], "b": ["q0", "qn", "fn", "fa"]}),
            "m.json: secret_classes: the secret classes are not mutually exclusive: DFA state 'fa' is in class 'a' and "
            "in class 'b'",
        ),
        (
            dict(automaton_secret=[], secret_classes={"a": ["qa", "fa"], "b": ["q0", "qn"]}),
            "m.json: secret_classes: the secret classes do not cover every DFA state: 'fn' is in none of 'a', 'b'",
        ),
        (
            dict(secret_classes={"a": ["qa", "fa"], "b": ["q0", "qn", "fn"]}),
            "m.json: secret_classes: the secret is given twice",
        ),
        (
            dict(automaton_secret=[["qa", "fa"], ["q0", "qn"]]),
            "m.json: automaton.secret: the secret classes do not cover every DFA state: 'fn' is in none",
        ),
        (
            dict(base="task", secret=["tau", "F g"]),
            "m.json: secret: the secret classes are not mutually exclusive and covering: after the trace {}, none of "
            "the secret formulas holds",
        ),
        (
            dict(base="task", secret=["tau", "!tau", "g"]),
            "m.json: secret: the secret classes are not mutually exclusive and covering: after the trace {g}, the "
            "secret formulas '!tau', 'g' all hold",
        ),
        (
            dict(base="task", secret=["tau & g", "!tau"]),
            "m.json: secret: the secret classes are not mutually exclusive and covering: after the trace {tau}, none "
            "of the secret formulas holds",
        ),
        (dict(base="task", secret=["tau"]), "m.json: secret: a list of secret formulas needs at least two"),
        (
            dict(base="task", secret=["tau", "!tau"], secret_classes={"a": ["q0"]}),
            "m.json: secret_classes: secret classes on DFA states need the DFA as 'automaton'",
        ),
    ],
)
def test_model_file_bad_secret_classes_are_refused_by_name(changes, message):
    from exact.errors import InvalidModelFile

    with pytest.raises(InvalidModelFile) as err:
        doc_problem(**changes)
    assert str(err.value).startswith(message)


def test_saved_graph_keeps_the_classes(tmp_path):
    """A compiled graph of a categorical secret saved and loaded gives the same H and P(C = c); a graph of the
    binary product is refused for the categorical one (the fingerprint includes the partition)."""
    from exact.engines.graph.compiled import compile_graph, load_graph
    from exact.errors import InvalidArgument

    problem = load_example("uav-ground-robot")
    opacity = problem.product.with_dfa_secret(problem.dfa.states, {"a": ["q0", "q1"], "b": ["q2"], "c": ["q3", "q4"]})
    controller = problem.controller(memory=1)
    theta = np.random.default_rng(2).normal(size=controller.parameter_shape)
    graph = compile_graph(opacity, controller, 2)
    path = graph.save(tmp_path / "g.npz")
    again = load_graph(path, opacity, controller).evaluate(theta)
    first = graph.evaluate(theta)
    assert again.entropy_nats == first.entropy_nats and again.class_probabilities == first.class_probabilities
    assert len(first.class_probabilities) == 3
    compile_graph(problem.product, controller, 2).save(tmp_path / "binary.npz")
    with pytest.raises(InvalidArgument, match="product differs"):
        load_graph(tmp_path / "binary.npz", opacity, controller)
