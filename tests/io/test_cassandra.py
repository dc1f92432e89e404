"""Cassandra's ``.pomdp`` format: every documented form parses to the hand-written tables, errors name line and
column, the arrival-to-departure construction reproduces Cassandra's timing (numbers derived by hand in each test),
and export -> import round trips give the same numbers.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from exact import evaluate, evaluate_rational
from exact.errors import InvalidModelFile
from exact.examples import load_example
from exact.io.arrival import arrival_problem
from exact.io.cassandra import cassandra_from_model, cassandra_text, parse_cassandra
from exact.model.controllers import last_observations_controller
from exact.model.product import build_product
from exact.model.tabular import TabularController
from exact.model.time import TimeConvention
from exact.testing.models import GUESS_POMDP

F = Fraction
TIGER = """\
# the tiger problem, written with every form of T: and O:
discount: 0.95
values: reward
states: tiger-left tiger-right
actions: listen open-left open-right
observations: hear-left hear-right
start: uniform
T: listen
identity
T: open-left uniform
T: open-right : *
0.5 0.5
O: listen : tiger-left 0.85 0.15
O: listen : tiger-right : hear-left 0.15
O: listen : 1 : 1 0.85       # by number: tiger-right, hear-right
O: open-left uniform
O: open-right
0.5 0.5
0.5 0.5
R: listen : * : * : * -1
R: open-left : tiger-left : * : * -100
"""


def test_every_form_of_t_and_o_gives_the_hand_tables() -> None:
    c = parse_cassandra(TIGER)
    half = {"tiger-left": F(1, 2), "tiger-right": F(1, 2)}
    assert c.states == ("tiger-left", "tiger-right") and c.observations == ("hear-left", "hear-right")
    assert c.start == half
    assert c.transition["listen"] == {"tiger-left": {"tiger-left": 1}, "tiger-right": {"tiger-right": 1}}
    assert c.transition["open-left"] == c.transition["open-right"] == {"tiger-left": half, "tiger-right": half}
    assert c.observation["listen"] == {
        "tiger-left": {"hear-left": F(17, 20), "hear-right": F(3, 20)},
        "tiger-right": {"hear-left": F(3, 20), "hear-right": F(17, 20)},
    }
    assert c.observation["open-left"]["tiger-left"] == {"hear-left": F(1, 2), "hear-right": F(1, 2)}
    assert c.discount == F(19, 20) and c.values == "reward" and c.rewards == 2


COUNTS = """\
states: 3
actions: 2
observations: 2
{start}
T: * identity
T: 1 : 0 reset
T: 1 : 2 : 0 0.25
T: 1 : 2 : 2 0.75
O: * uniform
O: 0 : 2 1 0
"""


@pytest.mark.parametrize(
    "start, expected",
    [
        ("start: 0.2 0.3 0.5", {"0": F(1, 5), "1": F(3, 10), "2": F(1, 2)}),
        ("start: uniform", {"0": F(1, 3), "1": F(1, 3), "2": F(1, 3)}),
        ("", {"0": F(1, 3), "1": F(1, 3), "2": F(1, 3)}),
        ("start: 2", {"2": F(1)}),
        ("start include: 0 2", {"0": F(1, 2), "2": F(1, 2)}),
        ("start exclude: 1", {"0": F(1, 2), "2": F(1, 2)}),
    ],
)
def test_start_forms_and_counts(start: str, expected: dict) -> None:
    c = parse_cassandra(COUNTS.format(start=start))
    assert c.states == ("0", "1", "2") and c.actions == ("0", "1")
    assert c.start == expected
    assert c.transition["1"]["0"] == expected  # reset: the start distribution
    assert c.transition["1"]["2"] == {"2": F(3, 4), "0": F(1, 4)}  # single entries override the identity row
    assert c.observation["0"]["2"] == {"0": 1} and c.observation["1"]["2"] == {"0": F(1, 2), "1": F(1, 2)}


@pytest.mark.parametrize(
    "text, where, message",
    [
        ("states: 2\nactions: 1\nobservations: 1\nT: 0 : 5 : 0 1", "4:8", "unknown state '5'"),
        ("states: 2\nactions: 1\nobservations: 1\nT: 0 : 0 0.5\nT: 0 : 1 0 1\nO: 0 uniform", "4:8", "needs 2 numbers"),
        (
            "states: 2\nactions: 1\nobservations: 1\nT: 0 identity\nO: 0 : 0 : 0 0.5\nO: 0 : 1 1",
            "5:14",
            r"O\(.\|0, 0\) sums to 0.5",
        ),
        ("states: 2\nactions: 1\nobservations: 1\nO: 0 uniform", "5:1", r"T\(.\|0, 0\) is never given"),
        ("states: 2\nactions: 1\nobservations: 1\nT: 0 identity\nO: 0 : 0 : 0 x", "5:14", "'x' is not a number"),
        ("states: 2\nactions: 1\nobservations: 1\nT: 0 : 0 : 0 1.5", "4:14", r"1.5 is not in \[0, 1\]"),
        ("hello\nstates: 2", "1:1", "unexpected 'hello'"),
        ("states: 2\nstates: 3", "2:1", "declared twice"),
        ("states: a b a", "1:13", "state 'a' is declared twice"),
        ("states: L R", "1:11", "'R' is a keyword"),
        ("values: gain", "1:9", "values: must be 'reward' or 'cost'"),
        ("discount: x", "1:11", "'x' is not a number"),
        ("states: 2\nactions: 1\nobservations: 1\nT: 0\n1 0 0", "4:1", r"the matrix of T: \(2 x 2\) needs 4 numbers"),
        ("states: 2\nactions: 1\nobservations: 1\nT: 0 : 0", "4:8", "needs a row of 2 numbers"),
        ("states: 2\nactions: 1\nobservations: 1\nR: 0 : 7 : * : * 1", "4:8", "unknown state '7'"),
        (
            "states: 2\nactions: 1\nobservations: 1\nO: 0 identity",
            "4:6",
            "'identity' cannot stand for the matrix of O:",
        ),
        ("states: 2\nactions: 1\nobservations: 1\nO: 0 : 0 reset", "4:10", "'reset' cannot stand for a row of O:"),
        ("states: 2\nactions: 1\nobservations: 1\nT: 0 identity\nstates: 3", "5:1", "must come before"),
        ("states: 2\nactions: 1\nT: 0 identity", "4:1", "no 'observations:' declaration"),
        ("states: 2\nactions: 1\nobservations: 1\nstart: 0.5 0.6", "4:1", "start distribution sums to 1.1"),
    ],
)
def test_malformed_files_name_line_and_column(text: str, where: str, message: str) -> None:
    with pytest.raises(InvalidModelFile, match=rf"^bad.pomdp:{where}: .*{message}"):
        parse_cassandra(text, source="bad.pomdp")


def h2(p: float) -> float:
    return -sum(q * math.log2(q) for q in (p, 1 - p) if q > 0)


def guess_problem():
    c = parse_cassandra(GUESS_POMDP)
    return arrival_problem(c.to_arrival({"left": ["Left"], "won": ["win"]}), name="guess", task="F won", secret="left")


def test_the_next_action_knows_the_observation_of_arrival() -> None:
    """By hand, Cassandra's semantics: a_0 = listen; o_1 reports the side with probability 17/20; a_1 guesses it.
    P(win by T = 2) = 17/20 exactly, and H(Z|Y) = h(0.85) bits (the side is known to 0.85 after o_1; o_2 = none)."""
    problem = guess_problem()
    assert problem.convention is TimeConvention.TRANSITION_LAST
    memory = problem.controller(1)
    assert memory.memory_names[memory.initial_memory] == ()
    choice = {(): "listen", ("hl",): "guessL", ("hr",): "guessR", ("none",): "listen"}
    table = TabularController(
        memory, tuple(tuple(F(int(a == choice[x])) for a in memory.actions) for x in memory.memory_names)
    )
    exact = evaluate_rational(problem.exact_product(), table, 2, convention=problem.convention)
    assert exact.success_probability == F(17, 20)
    ev = evaluate(problem.product, table, table.zero_parameters(), 2, convention=problem.convention)
    assert ev.success_probability == pytest.approx(0.85, abs=1e-15)
    assert ev.entropy_bits == pytest.approx(h2(0.85), abs=1e-12)


def test_construction_size_and_uniform_policy_by_hand() -> None:
    """Sizes: L and R each split in 2 (listen cuts [0, 1) at 0.85, resp. 0.15; a guess surely shows 'none'); win and
    lose stay single. theta = 0, T = 1: a_0 is listen w.p. 1/3 (posterior 0.85 after o_1: H = h(0.85)), else a
    guess (o_1 = none, H = 1 bit): H = (h(0.85) + 2) / 3 bits; nobody has won before the guess lands: P(F won) at T=1
    = 2/3 * 1/2 = 1/3."""
    problem = guess_problem()
    assert problem.model.states == ("Left~0", "Left~1", "Right~0", "Right~1", "win", "lose")
    ev = evaluate(
        problem.product,
        problem.controller(1),
        np.zeros(problem.controller(1).parameter_shape),
        1,
        convention=problem.convention,
    )
    assert ev.entropy_bits == pytest.approx((h2(0.85) + 2) / 3, abs=1e-12)
    assert ev.success_probability == pytest.approx(1 / 3, abs=1e-15)


def test_text_round_trip_gives_the_same_tables() -> None:
    for text in (TIGER, GUESS_POMDP, COUNTS.format(start="start: 0.2 0.3 0.5")):
        c = parse_cassandra(text)
        back = parse_cassandra(cassandra_text(c))
        assert (back.states, back.actions, back.observations) == (c.states, c.actions, c.observations)
        for table in ("transition", "observation"):
            assert getattr(back, table) == getattr(c, table)
        assert back.start == c.start


def test_export_of_our_model_imports_back_to_the_same_values() -> None:
    """The paper's model (departure emission) -> Cassandra (states (v, o)) -> text -> import (lookahead): the same
    H and P under transition-last, since both describe the same process (a second algorithm: the original model)."""
    problem = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
    model = problem.model
    pomdp, origin = cassandra_from_model(model)
    back = parse_cassandra(cassandra_text(pomdp))
    labels = {
        p: [x for x, (v, _) in zip(pomdp.states, origin, strict=True) if p in model.labels[model.states.index(v)]]
        for p in model.propositions
    }
    arrival = back.to_arrival(labels)
    departure = arrival.to_departure()
    imported = build_product(departure.model, problem.dfa, convention="transition-last")
    for memory in (0, 1):
        ours = last_observations_controller(model.observations, model.actions, memory)
        theirs = last_observations_controller(departure.model.observations, model.actions, memory)
        rng = np.random.default_rng(memory)
        theta = rng.normal(size=ours.parameter_shape)
        a = evaluate(problem.product.with_convention("transition-last"), ours, theta, 3)
        b = evaluate(imported, theirs, theta, 3)
        assert b.entropy_nats == pytest.approx(a.entropy_nats, abs=1e-12)
        assert b.success_probability == pytest.approx(a.success_probability, abs=1e-12)
        np.testing.assert_allclose(b.entropy_gradient_nats, a.entropy_gradient_nats, rtol=0, atol=1e-12)


def test_a_model_of_floats_is_written_by_its_decimals():
    """A model built from floats (no exact numbers): each float is read as the decimal it stands for (0.1, not the
    55 digits of its binary fraction), so the file's products E * Delta are short exact decimals (0.9 * 0.7 = 0.63,
    0.1 * 0.7 = 0.07, by hand), and reading the file back gives the same table."""
    from exact.model.pomdp import LabeledPOMDP

    model = LabeledPOMDP(
        states=("s0", "s1"),
        actions=("a",),
        observations=("x", "y"),
        transition=np.array([[[0.9, 0.1], [0.0, 1.0]]]),
        emission=np.array([[[0.7, 0.3], [0.2, 0.8]]]),
        initial=np.array([1.0, 0.0]),
        propositions=(),
        labels=((), ()),
    )
    assert model.exact is None
    pomdp, _ = cassandra_from_model(model)
    text = cassandra_text(pomdp)
    numbers = [word for line in text.splitlines() if line.startswith("T:") for word in line.split()[4:]]
    assert {"0.63", "0.07", "0.27", "0.03"} <= set(numbers) and max(len(w) for w in numbers) <= 4
    back = parse_cassandra(text)
    assert back.transition == pomdp.transition and back.start == pomdp.start
    assert {p for rows in pomdp.transition.values() for row in rows.values() for p in row.values()} >= {
        Fraction(9, 10) * Fraction(7, 10),
        Fraction(1, 10) * Fraction(7, 10),
    }
