"""Rational mode (:mod:`exact.engines.rational`): exact P(W_T = 1), P(y), posteriors, and H(Z_T | Y) in closed form.

Where each expected number comes from:

- a hidden coin whose posteriors and closed form are derived by hand in the docstrings below;
- the brute-force oracle over state paths :func:`exact.testing.oracles.sequence_masses` in Fractions: every state
  path v_0..v_T multiplied out entry by entry, grouped by y, with no beliefs and no merging;
- the float engine ``exact.evaluate(..., engine="tree")`` (itself checked against a float brute force in
  tests/engines/test_enumeration.py), to 1e-12, on random rational models and on the paper's example;
- the paper example's P(W_5 = 1) = 8/27 under authors-code, derived by hand in tests/examples/test_examples.py, and
  P(Z_T = 1) = 1/2 under paper semantics (the type prior, docs/conventions.md);
- sympy's own evaluation of the closed form (``evalf``), against the mpmath digits;
- Storm's exact (rational) model checking of the induced DTMC (``model_export``), equal as Fractions.
"""

from __future__ import annotations

import dataclasses
import json
from fractions import Fraction

import mpmath
import numpy as np
import pytest
import sympy
from hypothesis import given, settings

from exact import evaluate
from exact.cli import main
from exact.engines.rational import (
    NotRational,
    decimal_digits,
    evaluate_rational,
    exact_number,
    sequence_posteriors,
)
from exact.errors import EnumerationTooLarge, ExactError, InvalidArgument, InvalidModel
from exact.examples import load_example
from exact.examples.uav_ground_robot import labeled_pomdp, model_tables
from exact.io.model_file import read_model
from exact.model.controllers import SoftmaxController, last_observations_controller
from exact.model.product import product_from_exact
from exact.model.tables import decimal_tables, exact_tables, float_arrays
from exact.model.tabular import TabularController
from exact.model.time import TimeConvention
from exact.testing.models import hidden_coin_file, hidden_coin_rational
from exact.testing.oracles import sequence_masses
from exact.testing.strategies import rational_cases
from model_export import build_model, dtmc_drn, dtmc_prism, induced_dtmc

OBSERVE_LAST, TRANSITION_LAST = TimeConvention.OBSERVE_LAST, TimeConvention.TRANSITION_LAST
F = Fraction


# ----------------------------------------------------------------------------------------------------------------
# Random rational models
# ----------------------------------------------------------------------------------------------------------------


def assert_rational_equals_float(product, controller, horizon, convention):
    """The rational engine's values (on the product's exact numbers) equal the float engine's (on its floats) to
    1e-12; sum_y P(y) = 1 exactly. Returns the rational result."""
    got = evaluate_rational(product.with_convention(convention), controller, horizon)
    want = evaluate(
        product.with_convention(convention), controller, controller.zero_parameters(), horizon, engine="tree"
    )
    assert got.total_probability == 1
    assert abs(float(got.success_probability) - want.success_probability) <= 1e-12
    assert abs(float(got.secret_probability) - want.secret_probability) <= 1e-12
    assert abs(got.entropy_nats - want.entropy_nats) <= 1e-12
    assert abs(got.entropy_bits - want.entropy_bits) <= 1e-12
    assert got.sequences == want.sequences
    assert sum(got.posterior_law.values()) == 1
    return got


# ----------------------------------------------------------------------------------------------------------------
# Hand-derived: a hidden coin
# ----------------------------------------------------------------------------------------------------------------
# exact.testing.models.hidden_coin_rational(prior_heads=1/3, accuracy=3/4): a coin that never changes, heads with
# probability prior_heads; look reads it correctly with probability accuracy (h, t); F = F_sec = {heads}.


def one_state_memory(actions=("look",), observations=("h", "t")) -> SoftmaxController:
    return last_observations_controller(observations, actions, 0)


@pytest.mark.parametrize("convention, horizon", [(OBSERVE_LAST, 0), (TRANSITION_LAST, 1)])
def test_coin_closed_form_by_hand(convention, horizon) -> None:
    """One look (observe-last T = 0, or transition-last T = 1: the move is the identity). By hand:
    P(h) = 1/3 * 3/4 + 2/3 * 1/4 = 5/12, P(heads | h) = (1/4) / (5/12) = 3/5; P(t) = 7/12, P(heads | t) = 1/7.
    H = 5/12 h(3/5) + 7/12 h(1/7), i.e. c_{3/5} = -5/12 * 3/5 = -1/4, c_{2/5} = -1/6, c_{1/7} = -1/12,
    c_{6/7} = -1/2; P(W_T = 1) = P(Z_T = 1) = 1/3."""
    ev = evaluate_rational(
        hidden_coin_rational().with_convention(convention), TabularController.uniform(one_state_memory()), horizon
    )
    assert ev.success_probability == F(1, 3) and ev.secret_probability == F(1, 3) and ev.total_probability == 1
    assert ev.posterior_law == {F(1, 7): F(7, 12), F(3, 5): F(5, 12)}
    assert ev.log_coefficients() == {F(1, 7): F(-1, 12), F(2, 5): F(-1, 6), F(3, 5): F(-1, 4), F(6, 7): F(-1, 2)}
    log, R = sympy.log, sympy.Rational
    hand = -R(1, 4) * log(R(3, 5)) - R(1, 6) * log(R(2, 5)) - R(1, 12) * log(R(1, 7)) - R(1, 2) * log(R(6, 7))
    assert sympy.expand(ev.entropy_expression("nats") - hand) == 0
    assert sympy.expand(ev.entropy_expression("bits") - hand / log(2)) == 0
    assert ev.sequences == 2


def test_digits_equal_sympy_evaluation_of_the_closed_form() -> None:
    """mpmath digits of H (bits and nats) = sympy's evalf of the closed form, at 30 and 60 digits."""
    ev = evaluate_rational(hidden_coin_rational(F(2, 7), F(5, 9)), TabularController.uniform(one_state_memory()), 0)
    for unit in ("bits", "nats"):
        for digits in (30, 60):
            text = ev.entropy_digits(digits, unit)
            assert len(text.replace("0.", "", 1).lstrip("0")) == digits
            with mpmath.workdps(digits + 20):
                reference = mpmath.mpf(str(sympy.N(ev.entropy_expression(unit), digits + 15)))
                assert abs(mpmath.mpf(text) - reference) <= mpmath.mpf(10) ** (-digits) * reference
    assert decimal_digits(F(8, 27), 12) == "0.296296296296"


def test_objective_is_h_minus_alpha_p_exactly() -> None:
    """H - alpha P with alpha = 1/2: the coin's H (bits, hand form above) minus 1/6, to 40 digits."""
    ev = evaluate_rational(hidden_coin_rational(), TabularController.uniform(one_state_memory()), 0, alpha=F(1, 2))
    expected = sympy.N(ev.entropy_expression("bits") - sympy.Rational(1, 6), 50)
    with mpmath.workdps(50):
        assert abs(ev.objective_value(40) - mpmath.mpf(str(expected))) <= mpmath.mpf(10) ** -40
    assert ev.objective == float(ev.objective_value(20)) and ev.objective_digits(40) == decimal_digits(
        ev.objective_value(40), 40
    )
    with pytest.raises(InvalidArgument, match="alpha is the float 0.5"):
        evaluate_rational(hidden_coin_rational(), TabularController.uniform(one_state_memory()), 0, alpha=0.5)


# ----------------------------------------------------------------------------------------------------------------
# Random rational models: rational = float engine, per-sequence values = exact brute force
# ----------------------------------------------------------------------------------------------------------------


def test_rational_equals_float_engine_on_random_rational_models() -> None:
    seen = {"entropy": 0, "cases": 0, "merged": 0}

    @settings(max_examples=150)
    @given(rational_cases())
    def run(case) -> None:
        got = assert_rational_equals_float(*case)
        seen["entropy"] += got.entropy_nats > 1e-9
        seen["merged"] += got.nodes < got.sequences
        seen["cases"] += 1

    run()
    # floors against vacuous draws (hypothesis's draws vary with the modules loaded before)
    assert seen["entropy"] >= 0.3 * seen["cases"] and seen["merged"] >= 0.15 * seen["cases"]


def test_every_sequence_equals_exact_brute_force_on_random_models() -> None:
    """sequence_posteriors lists exactly the oracle's sequences, with P(y), P(Z_T=1|y), P(W_T=1|y) equal as
    Fractions; the merged engine's posterior law is the per-sequence one grouped by z."""

    @settings(max_examples=80)
    @given(rational_cases(max_horizon=2))
    def run(case) -> None:
        product, controller, horizon, convention = case
        oracle = sequence_masses(
            product.with_convention(convention), controller, controller.probabilities, horizon, exact=True
        )
        listed = sequence_posteriors(product.with_convention(convention), controller, horizon)
        assert len(listed) == len(oracle)
        law: dict = {}
        for seq in listed:
            mass = oracle[(seq.observations, seq.actions)]
            p_y, p_z, p_w = mass.probability, mass.classes[0], mass.success
            assert isinstance(p_y, Fraction) and isinstance(p_z, Fraction) and isinstance(p_w, Fraction)
            assert seq.probability == p_y and seq.secret_posterior == p_z / p_y and seq.success_posterior == p_w / p_y
            assert seq.memories[0] == controller.initial_memory
            law[seq.secret_posterior] = law.get(seq.secret_posterior, 0) + seq.probability
        assert evaluate_rational(product.with_convention(convention), controller, horizon).posterior_law == law

    run()


def test_float_tabular_controller_in_the_float_engine() -> None:
    """A TabularController holding floats runs in the float engine (empty gradients) and equals the rational engine
    run with the same probabilities as Fractions."""
    product = hidden_coin_rational()
    memory = last_observations_controller(("h", "t"), ("look",), 1)
    exact = TabularController(memory, [[1], [1], [1]])
    floats = TabularController(memory, [[1.0], [1.0], [1.0]])
    got = evaluate(product, floats, floats.zero_parameters(), 2, engine="tree")
    want = evaluate_rational(product, exact, 2)
    assert abs(got.entropy_nats - want.entropy_nats) <= 1e-14 and got.entropy_gradient_nats.shape == (0,)
    with pytest.raises(NotRational, match=r"psi\('look' \| memory \(\)\) is the float 1.0"):
        evaluate_rational(product, floats, 2)


# ----------------------------------------------------------------------------------------------------------------
# The paper's example at theta = 0
# ----------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("goals", ["overlapping", "disjoint"])
@pytest.mark.parametrize("semantics", ["paper", "authors-code"])
def test_paper_example_at_theta_zero_equals_float_engine(semantics: str, goals: str) -> None:
    """T = 5, K = 2, the uniform policy: rational = float to 1e-12; authors-code P(W_5 = 1) = 8/27 and (overlapping)
    P(Z_5 = 1) = 11/54 by hand (tests/examples/test_examples.py); paper P(Z_5 = 1) = 1/2 (the type prior)."""
    problem = load_example("uav-ground-robot", goals=goals, semantics=semantics)
    controller = TabularController.uniform(problem.controller())
    got = assert_rational_equals_float(problem.exact_product(), controller, 5, problem.convention)
    softmax = problem.controller()
    float_run = evaluate(problem.product, softmax, softmax.zero_parameters(), 5, engine="tree")
    assert abs(got.entropy_bits - float_run.entropy_bits) <= 1e-12
    if semantics == "authors-code":
        assert got.success_probability == F(8, 27)
        if goals == "overlapping":
            assert got.secret_probability == F(11, 54)
    else:
        assert got.secret_probability == F(1, 2)
    assert got.nodes < got.sequences / 3  # merging pays off


@pytest.mark.parametrize("semantics", ["paper", "authors-code"])
def test_example_product_carries_the_model_rows_forward(semantics: str) -> None:
    """The product's exact rows are the model's own, mapped through origin (Definition 4 for paper, the authors'
    construction with its sinks and dummy action e for authors-code): Delta((s2, .) | (s, q), a) = P(s2 | s, a),
    E(. | (s, q), a) = E(. | s, a), mu_0 likewise; every other entry (sinks, e) is exactly 1; each row sums to
    exactly 1; and the floats are those numbers rounded once (no tolerance)."""
    problem = load_example("uav-ground-robot", goals="overlapping", semantics=semantics)
    product, model = problem.product, problem.model
    exact = product.exact
    origin = product.origin
    for a, name in enumerate(product.actions):
        for v in range(product.n_states):
            row = exact.transition[a][v]
            assert sum(p for _, p in row) == 1 and [j for j, _ in row] == sorted(j for j, _ in row)
            if origin[v] is None or name not in model.actions:
                assert all(p == 1 for _, p in row) and all(p == 1 for _, p in exact.emission[a][v])
                continue
            s = origin[v][0]
            moved = {origin[v2][0]: p for v2, p in row if origin[v2] is not None}
            sink = [p for v2, p in row if origin[v2] is None]
            assert (moved == dict(model.exact.transition[a][s])) or sink == [1]
            assert exact.emission[a][v] == model.exact.emission[a][s]
    assert {origin[v][0]: p for v, p in exact.initial} == dict(model.exact.initial)
    transition, emission, initial = float_arrays(exact, product.n_states, product.n_observations)
    assert all((m != f).nnz == 0 for m, f in zip(product.transition, transition, strict=True))
    assert (product.emission == emission).all() and (product.initial == initial).all()


# ----------------------------------------------------------------------------------------------------------------
# Storm's exact model checking (model_export)
# ----------------------------------------------------------------------------------------------------------------


def storm_exact(
    product, controller: TabularController, horizon, convention, model_format: str = "drn"
) -> tuple[Fraction, Fraction]:
    """Storm's rational P(W_T = 1), P(Z_T = 1): model_export's induced DTMC of the closed loop over the product's
    exact numbers, exported (DRN or PRISM), built and checked by Storm in exact arithmetic."""
    dtmc = induced_dtmc(product.with_convention(convention), controller, None, horizon, exact=True)
    model = build_model((dtmc_drn if model_format == "drn" else dtmc_prism)(dtmc), model_format, exact=True)
    assert dtmc.exact and model.n_states == dtmc.n_states
    return model.check(dtmc.formula("final")), model.check(dtmc.formula("secret"))


@pytest.mark.parametrize("goals", ["overlapping", "disjoint"])
@pytest.mark.parametrize("semantics", ["paper", "authors-code"])
def test_storm_exact_equals_rational_engine_on_paper_example(semantics: str, goals: str) -> None:
    """T = 5, theta = 0. The carried exact numbers equal the product's floats read as decimals
    (``decimal_tables``, a second route to them) row by row; on a product holding those decimals, Storm's
    P(W_T = 1) and P(Z_T = 1) equal the rational engine's (on the carried numbers) as Fractions (DRN and PRISM)."""
    problem = load_example("uav-ground-robot", goals=goals, semantics=semantics)
    exact = problem.exact_product().exact
    controller = TabularController.uniform(problem.controller())
    ev = evaluate_rational(problem.product, controller, 5)
    decimals = decimal_tables(problem.product)
    assert (decimals.transition, decimals.emission, decimals.initial) == (
        exact.transition,
        exact.emission,
        exact.initial,
    )
    from_decimals = dataclasses.replace(problem.product, exact=decimals)
    for model_format in ("drn", "prism"):
        storm = storm_exact(from_decimals, controller, 5, problem.convention, model_format)
        assert storm == (ev.success_probability, ev.secret_probability)


def test_storm_exact_equals_rational_engine_on_random_rational_models() -> None:
    """Random fractions such as 1/3 (not decimals), random rational policies: Storm's exact values = ours."""

    @settings(max_examples=15)
    @given(rational_cases(max_horizon=2))
    def run(case) -> None:
        product, controller, horizon, convention = case
        ev = evaluate_rational(product.with_convention(convention), controller, horizon)
        assert storm_exact(product, controller, horizon, convention) == (ev.success_probability, ev.secret_probability)

    run()


# ----------------------------------------------------------------------------------------------------------------
# Model files with fractions
# ----------------------------------------------------------------------------------------------------------------


def coin_file(tmp_path, prior: str = "1/3", accuracy: str = "3/4", wrong: str = "1/4"):
    """The hidden coin (:func:`exact.testing.models.hidden_coin_file`) written to a file, probabilities as
    fraction strings."""
    path = tmp_path / "coin.json"
    path.write_text(json.dumps(hidden_coin_file(prior, accuracy, wrong)))
    return path


def test_model_file_with_fraction_strings(tmp_path) -> None:
    """The coin as a JSON file with "1/3", "3/4": the same exact values as the hand derivation."""
    spec = read_model(coin_file(tmp_path))
    problem = spec.problem()
    ev = evaluate_rational(problem.exact_product(), TabularController.uniform(problem.controller()), 0)
    assert ev.success_probability == F(1, 3) and ev.posterior_law == {F(1, 7): F(7, 12), F(3, 5): F(5, 12)}


@pytest.mark.parametrize("goals", ["overlapping", "disjoint"])
def test_shipped_example_files_hold_the_exact_fractions(goals) -> None:
    """The shipped example files are written with the example's exact fractions (e.g. "9/20" = 1/2 * 9/10): read
    exactly they give the built-in rational model, table for table."""
    spec = read_model(f"exact/examples/uav-ground-robot-{goals}.json")
    from_file, builtin = spec.model.exact, model_tables(goals)
    assert from_file.transition == builtin.transition
    assert from_file.emission == builtin.emission
    assert from_file.initial == builtin.initial


# ----------------------------------------------------------------------------------------------------------------
# Refusals
# ----------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "value, kind",
    [
        (0.5, "the float 0.5"),
        (np.float64(0.5), "the float 0.5"),
        (sympy.Float(0.5), "the float 0.5"),
        ("1/2", "not a number: '1/2'"),
    ],
)
def test_float_entries_are_refused_naming_the_row_and_entry(value, kind) -> None:
    emission = [[[F(3, 4), F(1, 4)], [value, F(1, 2)]]]
    with pytest.raises(NotRational, match=rf"emission row E\(\.\|v='tails', a='look'\): entry for 'h' is {kind}"):
        product_from_exact(
            states=("heads", "tails"),
            actions=("look",),
            observations=("h", "t"),
            transition=[[[1, 0], [0, 1]]],
            emission=emission,
            initial=[F(1, 3), F(2, 3)],
            final=[True, False],
            secret=[True, False],
        )


def test_exact_numbers_accepted() -> None:
    assert exact_number(sympy.Rational(2, 3), "x") == F(2, 3) and exact_number(np.int64(1), "x") == 1
    assert isinstance(exact_number(3, "x"), Fraction)
    with pytest.raises(NotRational, match="x is the float 1.0"):
        exact_number(1.0, "x")
    with pytest.raises(NotRational, match="x is not a number: True"):
        exact_number(True, "x")


def test_rows_must_sum_to_exactly_one() -> None:
    with pytest.raises(InvalidModel, match=r"initial distribution mu_0 sums to 999/1000, not exactly 1"):
        exact_tables(
            states=("s",),
            actions=("a",),
            observations=("o",),
            transition=[[[1]]],
            emission=[[[1]]],
            initial={"s": F(999, 1000)},
        )
    with pytest.raises(InvalidModel, match=r"transition row P\(\.\|s='s', a='a'\): unknown entry 'z'"):
        exact_tables(
            states=("s",), actions=("a",), observations=("o",), transition=[[{"z": 1}]], emission=[[[1]]], initial=[1]
        )
    with pytest.raises(
        InvalidModel, match="transition must be a mapping by action name or a sequence in action order; got str"
    ):
        exact_tables(states=("s",), actions=("a",), observations=("o",), transition="a", emission=[[[1]]], initial=[1])
    with pytest.raises(
        InvalidModel,
        match=r"transition row P\(\.\|s='s', a='a'\) must be a mapping \{name: "
        r"probability\} or a sequence of 1 probabilities; got int",
    ):
        exact_tables(
            states=("s",), actions=("a",), observations=("o",), transition=[[5]], emission=[[[1]]], initial=[1]
        )
    with pytest.raises(InvalidModel, match="transition has no entry for action .a."):
        exact_tables(
            states=("s",), actions=("a",), observations=("o",), transition={"b": [[1]]}, emission=[[[1]]], initial=[1]
        )


def test_softmax_controller_and_varying_theta_are_refused() -> None:
    memory = one_state_memory(("look", "skip"))
    product = product_from_exact(
        states=("s",),
        actions=("look", "skip"),
        observations=("h", "t"),
        transition=[[[1]], [[1]]],
        emission=[[[1, 0]], [[0, 1]]],
        initial=[1],
        final=[True],
        secret=[False],
    )
    with pytest.raises(NotRational, match="a SoftmaxController has none in general"):
        evaluate_rational(product, memory, 1)
    with pytest.raises(InvalidModel, match=r"theta row 0 \(memory \(\)\) is not constant"):
        TabularController.from_softmax(memory, [[0.0, 1.0]])
    assert TabularController.from_softmax(memory, [[2.5, 2.5]]).probabilities == ((F(1, 2), F(1, 2)),)


def test_tabular_controller_checks_its_table() -> None:
    memory = one_state_memory(("look", "skip"))
    with pytest.raises(InvalidModel, match=r"memory \(\) sum to 2/3 \(must be exactly 1\)"):
        TabularController(memory, [[F(1, 3), F(1, 3)]])
    with pytest.raises(InvalidModel, match=r"psi\('skip' \| memory \(\)\) is -1"):
        TabularController(memory, [[2, -1]])
    with pytest.raises(InvalidModel, match="1 entries; the controller has 2 actions"):
        TabularController(memory, [[1]])
    with pytest.raises(InvalidArgument, match="theta must be empty"):
        TabularController.uniform(memory).action_probabilities(np.zeros((1, 2)))
    mixed = TabularController(memory, [[sympy.Rational(1, 3), 2 / 3]])
    assert mixed.probabilities == ((F(1, 3), 2 / 3),)
    # equal rows are checked once, but a float row equal in value to an exact one stays float (refused exactly)
    two = last_observations_controller(("h", "t"), ("look", "skip"), 1)
    rows = TabularController(two, [[1, 0], [1.0, 0.0], [1, 0]]).probabilities
    assert [type(p) for row in rows for p in row] == [Fraction, Fraction, float, float, Fraction, Fraction]


def test_exact_numbers_of_another_model_are_refused() -> None:
    """The disjoint-goal tables are not the overlapping-goal model's numbers: at node 4 the nominal robot stays
    (action c, goals {3, 4}) in one and moves to 5 (action a, goal {3}) in the other, so the first entry in state
    order that differs, g4u0 -> g4u1 (the robot stays at 4, the UAV 0 -> 1 with 1/2 under a), has probability 0.5
    in the floats and 0 in the tables: refused at construction, named."""
    model = labeled_pomdp("overlapping")
    with pytest.raises(
        InvalidModel,
        match=r"P\('g4u1t0' \| s='g4u0t0', a='a'\) is 0.5 in the floats but 0 in the exact "
        r"tables \(nearest float 0.0\): the exact tables are not this model's numbers",
    ):
        dataclasses.replace(model, exact=model_tables("disjoint"))
    product = load_example("uav-ground-robot", goals="overlapping", semantics="paper").product
    with pytest.raises(InvalidModel, match=r"E\('0' \| v='g0u5t0\|q1', a='a'\) is 0.0 in the floats but 1/10 "):
        product.with_exact(
            dataclasses.replace(
                product.exact,
                emission=tuple(tuple(((0, F(1, 10)), (6, F(9, 10))) for _ in rows) for rows in product.exact.emission),
            )
        )


def test_horizon_and_budget_are_checked() -> None:
    controller = TabularController.uniform(one_state_memory())
    with pytest.raises(InvalidArgument, match="horizon must be a whole number >= 1 for transition-last"):
        evaluate_rational(hidden_coin_rational().with_convention(TRANSITION_LAST), controller, 0)
    with pytest.raises(EnumerationTooLarge, match="more than 3 \\(memory, belief\\) nodes") as refused:
        evaluate_rational(hidden_coin_rational(), controller, 5, max_nodes=3)
    assert refused.value.budget == 3
    with pytest.raises(InvalidArgument, match=r"this product has no exact numbers \(product.exact is None\)"):
        evaluate_rational(dataclasses.replace(hidden_coin_rational(), exact=None), controller, 1)


# ----------------------------------------------------------------------------------------------------------------
# Command line
# ----------------------------------------------------------------------------------------------------------------


def test_cli_exact_prints_the_fraction_and_30_digits(capsys) -> None:
    """authors-code, T = 5, theta = 0: P = 8/27 (by hand), H to 30 digits as the library computes it."""
    assert main(["evaluate", "--exact", "--semantics", "authors-code"]) == 0
    out = capsys.readouterr().out
    problem = load_example("uav-ground-robot", semantics="authors-code")
    ev = evaluate_rational(problem.exact_product(), TabularController.uniform(problem.controller()), 5)
    assert "P(W_T = 1)     8/27   (= 0.296296296296296296296296296296)" in out
    assert f"H(Z_T | Y)     {ev.entropy_digits(30)} bits" in out and len(ev.entropy_digits(30)) == 32


def test_cli_exact_json_and_model_file(capsys, tmp_path) -> None:
    assert main(["evaluate", "--exact", "--model", str(coin_file(tmp_path)), "--digits", "40", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["success_probability_exact"] == "1/3" and out["total_probability_exact"] == "1"
    assert out["engine"] == "rational" and out["sequences"] == 2
    hand = 5 / 12 * _h(3 / 5) + 7 / 12 * _h(1 / 7)
    assert abs(out["entropy_nats"] - hand) <= 1e-15 and len(out["entropy_nats_digits"]) == 42
    assert abs(float(out["objective_digits"]) - (hand / np.log(2) - 1 / 3)) <= 1e-15


def _h(z: float) -> float:
    return float(-z * np.log(z) - (1 - z) * np.log(1 - z))


def test_cli_exact_refuses_a_varying_theta(capsys, tmp_path) -> None:
    theta = np.zeros((57, 3))
    theta[3, 1] = 0.5
    np.save(tmp_path / "theta.npy", theta)
    assert main(["evaluate", "--exact", "--theta", str(tmp_path / "theta.npy")]) == 2
    assert "theta row 3 (memory ('2',)) is not constant" in capsys.readouterr().err


def test_errors_are_exact_errors() -> None:
    assert issubclass(NotRational, ExactError) and issubclass(NotRational, ValueError)
