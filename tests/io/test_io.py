"""Tests of the JSON model files, :mod:`exact.io.model_file`.

Where each expected number comes from:

- the shipped paper example: the built-in model of :mod:`exact.examples.uav_ground_robot` (a second construction of
  the same problem), compared with ``==``: the files store floats that read back bit for bit;
- the worked example of ``docs/model-format.md`` (read from the markdown itself): H, P, the sequence count and both
  gradients derived by hand in that document (the derivation is repeated in the test's docstring);
- round trips: the model that was written;
- error messages: the field each mutation breaks, written out here.
"""

from __future__ import annotations

import copy
import json
import math
import re
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from exact import evaluate
from exact.errors import InvalidModel, InvalidModelFile
from exact.examples import files as example_files
from exact.examples import load_example
from exact.io import model_file as io
from exact.logic.dfa import DFA
from exact.model.pomdp import LabeledPOMDP
from exact.model.time import TimeConvention
from exact.testing.strategies import all_labels, dfas, labeled_pomdps

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "exact" / "examples"
DOC = ROOT / "docs" / "model-format.md"
GOALS = ("overlapping", "disjoint")


def doc_example() -> dict:
    """The first ```json block of docs/model-format.md: the complete worked example."""
    match = re.search(r"```json\n(.*?)\n```", DOC.read_text(encoding="utf-8"), re.S)
    assert match, "docs/model-format.md has no ```json block"
    return json.loads(match.group(1))


def h2(z: float) -> float:
    """Binary entropy in bits."""
    return -z * math.log2(z) - (1 - z) * math.log2(1 - z)


# ----------------------------------------------------------------------------------------------------------------
# The shipped paper example


@pytest.mark.parametrize("goals", GOALS)
def test_shipped_file_gives_the_builtin_problem(goals):
    loaded = io.load_problem(EXAMPLES / f"uav-ground-robot-{goals}.json")
    builtin = load_example("uav-ground-robot", goals=goals, semantics="paper")
    # same reachable product, state for state, and smaller than the 72 x 5 = 360 pairs
    assert loaded.product.states == builtin.product.states
    assert loaded.product.n_states == builtin.product.n_states < 72 * 5
    assert loaded.product.origin == builtin.product.origin
    for mine, theirs in zip(loaded.product.transition, builtin.product.transition, strict=True):
        assert (mine != theirs).nnz == 0
    assert np.array_equal(loaded.product.emission, builtin.product.emission)
    assert np.array_equal(loaded.product.initial, builtin.product.initial)
    assert np.array_equal(loaded.product.final, builtin.product.final)
    assert np.array_equal(loaded.product.secret, builtin.product.secret)
    assert (loaded.name, loaded.description) == (builtin.name, builtin.description)
    assert loaded.convention is builtin.convention is TimeConvention.OBSERVE_LAST
    assert loaded.controller_actions == builtin.controller_actions
    for key in ("horizon", "memory", "alpha", "step", "iterations"):
        assert getattr(loaded, key) == getattr(builtin, key)

    controller = loaded.controller()
    assert controller.parameter_shape == builtin.controller().parameter_shape == (57, 3)
    for theta in (controller.zero_parameters(), np.random.default_rng(7).normal(size=controller.parameter_shape)):
        mine = evaluate(loaded.product, controller, theta, 4, engine="tree")
        theirs = evaluate(builtin.product, builtin.controller(), theta, 4, engine="tree")
        assert mine.entropy_nats == theirs.entropy_nats
        assert mine.success_probability == theirs.success_probability
        assert mine.secret_probability == theirs.secret_probability == pytest.approx(0.5)
        assert mine.sequences == theirs.sequences
        assert np.array_equal(mine.entropy_gradient_nats, theirs.entropy_gradient_nats)
        assert np.array_equal(mine.success_gradient, theirs.success_gradient)


@pytest.mark.parametrize("goals", GOALS)
def test_shipped_files_are_what_the_writer_writes(goals, tmp_path):
    shipped = EXAMPLES / f"uav-ground-robot-{goals}.json"
    assert json.loads(shipped.read_text()) == example_files.example_dict(goals)
    written = {p.name: p.read_text() for p in example_files.write_examples(tmp_path)}
    assert written[shipped.name] == shipped.read_text()


def test_reachable_sizes_stated_in_the_doc():
    """The doc says 59 and 68 of 360; the product of the shipped files has exactly these sizes."""
    text = DOC.read_text()
    assert "59 (overlapping) and 68 (disjoint) states" in text
    sizes = [io.load_problem(EXAMPLES / f"uav-ground-robot-{g}.json").product.n_states for g in GOALS]
    assert sizes == [59, 68]


# ----------------------------------------------------------------------------------------------------------------
# The worked example of docs/model-format.md


def test_doc_example_values_derived_by_hand():
    """docs/model-format.md, "A complete example, worked by hand": T = 1, observe-last, theta = 0, K = 1.

    P(W) = P(a_0 = go) * 1/2 = 1/4; P(Z) = 1/2; with h = binary entropy (bits), averaging over the four equally
    likely action pairs: (look, look) 5/8 h(1/10) + 3/8; (look, go) h(1/4); (go, look) 1/2 + 1/2 h(1/4);
    (go, go) 1, so H = 5/32 h(1/10) + 3/8 h(1/4) + 15/32; sequences 4 + 2 + 3 + 1 = 10. Gradient rows (-d, d) over
    (look, go): grad P row () = 1/8; d_0 = (H_go - H_look) / 4, d_1 = (h(1/4) - 5/8 h(1/10) - 3/8) / 16 for the
    rows (green) and (red), d_2 = (1 - h(1/4)) / 16 for the row (none).
    """
    problem = io.problem_from_dict(doc_example(), source="docs/model-format.md")
    assert problem.name == "look-or-go"
    assert problem.product.states == ("nominal|qn", "adversary|qa", "goal|fn", "goal|fa")
    assert problem.product.final.tolist() == [False, False, True, True]
    assert problem.product.secret.tolist() == [False, True, False, True]
    assert (problem.horizon, problem.memory, problem.alpha, problem.iterations) == (1, 1, 1.0, 200)

    controller = problem.controller()
    assert controller.memory_names == ((), ("green",), ("red",), ("none",))
    assert controller.actions == ("look", "go")
    ev = evaluate(problem.product, controller, controller.zero_parameters(), problem.horizon, engine="tree")
    h1, h4 = h2(0.1), h2(0.25)
    entropy = 5 / 32 * h1 + 3 / 8 * h4 + 15 / 32
    assert ev.entropy_bits == pytest.approx(entropy, abs=1e-12)
    assert ev.success_probability == pytest.approx(0.25, abs=1e-15)
    assert ev.secret_probability == pytest.approx(0.5, abs=1e-15)
    assert ev.sequences == 10

    h_look, h_go = 5 / 16 * h1 + 3 / 16 + h4 / 2, 3 / 4 + h4 / 4
    d = [(h_go - h_look) / 4, (h4 - 5 / 8 * h1 - 3 / 8) / 16, (h4 - 5 / 8 * h1 - 3 / 8) / 16, (1 - h4) / 16]
    np.testing.assert_allclose(ev.entropy_gradient_bits, [[-x, x] for x in d], atol=1e-12)
    np.testing.assert_allclose(ev.success_gradient, [[-1 / 8, 1 / 8], [0, 0], [0, 0], [0, 0]], atol=1e-15)

    # the doc prints the same numbers
    text = DOC.read_text()
    for value in (f"{entropy:.6f}", f"{d[0]:.6f}", f"{d[1]:.6f}", f"{d[2]:.6f}", f"{h1:.6f}", f"{h4:.6f}"):
        assert value in text, value


def exact_row(model, table: str, action: str | None = None, state: str | None = None) -> dict:
    """A row of ``model.exact`` (the file's Fractions) by names: ``table`` 'transition', 'emission' or 'initial'."""
    if table == "initial":
        return {model.states[s]: p for s, p in model.exact.initial}
    names = model.observations if table == "emission" else model.states
    rows = getattr(model.exact, table)[model.actions.index(action)][model.states.index(state)]
    return {names[j]: p for j, p in rows}


def test_doc_example_keeps_exact_fractions_and_expands_the_wildcard():
    spec = io.parse_model(doc_example())
    model = spec.model
    assert exact_row(model, "initial") == {"nominal": Fraction(1, 2), "adversary": Fraction(1, 2)}
    assert exact_row(model, "emission", "look", "adversary") == {"green": Fraction(1, 4), "red": Fraction(3, 4)}
    assert exact_row(model, "emission", "go", "nominal") == {"none": 1}  # from "*"
    assert exact_row(model, "transition", "look", "goal") == {"goal": 1}  # from "*"
    assert spec.labels == {"nominal": frozenset(), "adversary": frozenset({"tau"}), "goal": frozenset({"g"})}
    assert spec.automaton.transitions["qn"][0] == ((frozenset({"g"}), frozenset({"g", "tau"})), "fn")
    assert spec.model.emission[0, 0].tolist() == [0.75, 0.25, 0.0]


def test_decimal_numbers_and_strings_parse_to_the_same_fraction():
    data = doc_example()
    data["transitions"]["go"]["nominal"] = {"goal": 0.1, "nominal": "0.9"}
    data["emissions"]["look"]["nominal"] = {"green": "1/3", "red": "2/3"}
    spec = io.parse_model(data)
    assert exact_row(spec.model, "transition", "go", "nominal") == {"goal": Fraction(1, 10), "nominal": Fraction(9, 10)}
    assert sum(exact_row(spec.model, "emission", "look", "nominal").values()) == 1
    assert spec.model.emission[0, 0, 0] == 1 / 3


# ----------------------------------------------------------------------------------------------------------------
# Round trips


def small_model() -> tuple[LabeledPOMDP, DFA]:
    """Two states, two actions, one proposition; a DFA with a label-set guard and a formula guard."""
    model = LabeledPOMDP(
        states=("left", "right"),
        actions=("stay", "switch"),
        observations=("dark", "light"),
        transition=[[[1, 0], [0, 1]], [[0.3, 0.7], [1 / 3, 2 / 3]]],
        emission=[[[0.9, 0.1], [0.2, 0.8]], [[0.5, 0.5], [0.5, 0.5]]],
        initial=[0.25, 0.75],
        propositions=("lit",),
        labels=[(), ("lit",)],
    )
    dfa = DFA(
        states=("wait", "done"),
        initial="wait",
        transitions={"wait": [([["lit"]], "done"), ("!lit", "wait")], "done": [("true", "done")]},
        final={"done"},
        secret={"wait"},
        propositions=("lit",),
    )
    return model, dfa


def assert_same_model(a: LabeledPOMDP, b: LabeledPOMDP) -> None:
    assert (a.states, a.actions, a.observations, a.propositions, a.labels) == (
        b.states,
        b.actions,
        b.observations,
        b.propositions,
        b.labels,
    )
    assert np.array_equal(a.dense_transition(), b.dense_transition())
    assert np.array_equal(a.emission, b.emission)
    assert np.array_equal(a.initial, b.initial)


def assert_same_dfa(a: DFA, b: DFA) -> None:
    assert (a.states, a.initial, a.final, a.secret) == (b.states, b.initial, b.final, b.secret)
    for q in range(a.n_states):
        for label in all_labels(a.propositions):
            assert a.step(q, label) == b.step(q, label)


def test_round_trip_of_a_hand_written_model(tmp_path):
    model, dfa = small_model()
    path = io.dump_problem(
        tmp_path / "small.json",
        model,
        dfa,
        name="small",
        description="two rooms",
        convention="transition-last",
        controller_actions=["switch"],
        defaults={"horizon": 3, "memory": 0},
    )
    data = json.loads(path.read_text())
    assert data["transitions"]["switch"]["right"] == {"left": 1 / 3, "right": 2 / 3}
    assert "*" not in data["transitions"] and "*" not in data["emissions"]  # the two actions' tables differ
    assert data["labels"] == {"right": ["lit"]} and data["initial"] == {"left": 0.25, "right": 0.75}
    assert data["automaton"]["transitions"]["wait"] == [
        {"labels": [["lit"]], "to": "done"},
        {"guard": "!lit", "to": "wait"},
    ]

    problem = io.load_problem(path)
    assert_same_model(problem.model, model)
    assert_same_dfa(problem.dfa, dfa)
    assert (problem.name, problem.description, problem.convention) == (
        "small",
        "two rooms",
        TimeConvention.TRANSITION_LAST,
    )
    assert problem.controller_actions == ("switch",)
    assert (problem.horizon, problem.memory, problem.alpha, problem.step, problem.iterations) == (3, 0, 1.0, 0.5, 1000)
    # writing what was read gives the same file
    again = io.problem_to_dict(
        problem.model,
        problem.dfa,
        name="small",
        description="two rooms",
        convention=problem.convention,
        controller_actions=problem.controller_actions,
        defaults={"horizon": 3, "memory": 0},
    )
    assert again == data


def test_writer_uses_the_wildcard_for_the_largest_group_of_equal_tables():
    model, dfa = small_model()
    three = LabeledPOMDP(
        states=model.states,
        actions=("stay", "switch", "wait"),
        observations=model.observations,
        transition=np.concatenate([model.dense_transition(), model.dense_transition()[:1]]),
        emission=np.concatenate([model.emission, model.emission[1:]]),
        initial=model.initial,
        propositions=model.propositions,
        labels=model.labels,
    )
    data = io.problem_to_dict(three, dfa, name="three")
    assert set(data["transitions"]) == {"switch", "*"}  # stay and wait share their table
    assert set(data["emissions"]) == {"stay", "*"}  # switch and wait share theirs
    assert_same_model(io.problem_from_dict(data).model, three)


def test_writer_refuses_a_dfa_over_undeclared_propositions():
    model, _ = small_model()
    dfa = DFA(states=("q",), initial="q", transitions={"q": [("x | !x", "q")]}, final=(), secret=())
    with pytest.raises(InvalidModel, match="'x'"):
        io.problem_to_dict(model, dfa, name="bad")


@settings(max_examples=25)
@given(st.data())
def test_round_trip_of_random_models(data):
    model = data.draw(labeled_pomdps())
    dfa = data.draw(dfas(model.propositions))
    text = io.dumps(io.problem_to_dict(model, dfa, name="random"))
    problem = io.problem_from_dict(json.loads(text))
    assert_same_model(problem.model, model)
    assert_same_dfa(problem.dfa, dfa)


# ----------------------------------------------------------------------------------------------------------------
# Errors


def _set(path: tuple, value):
    def mutate(d):
        for key in path[:-1]:
            d = d[key]
        d[path[-1]] = value

    return mutate


def _delete(*path):
    def mutate(d):
        for key in path[:-1]:
            d = d[key]
        del d[path[-1]]

    return mutate


ERRORS = [
    (
        "row sum",
        _set(("transitions", "go", "nominal", "goal"), 0.4),
        "transitions.go.nominal: row sums to 0.9 (must be 1 within 1e-09)",
    ),
    ("missing row", _delete("transitions", "go", "goal"), "transitions.go: no row for state 'goal'"),
    (
        "missing wildcard row",
        _delete("emissions", "*", "goal"),
        "emissions.*: no row for state 'goal' (it stands for action go)",
    ),
    (
        "missing action",
        _delete("transitions", "*"),
        "transitions: no entry for action 'look', and no '*' entry for the actions not listed",
    ),
    (
        "unused wildcard",
        _set(("transitions", "look"), {"nominal": {"nominal": 1}, "adversary": {"adversary": 1}, "goal": {"goal": 1}}),
        "transitions.*: every action has its own entry, so this entry is never used",
    ),
    (
        "unknown initial state",
        _set(("initial", "x"), 0),
        "initial.x: unknown state 'x' (states: nominal, adversary, goal)",
    ),
    (
        "unknown next state",
        _set(("transitions", "go", "goal"), {"gaol": 1}),
        "transitions.go.goal.gaol: unknown state 'gaol'",
    ),
    ("unknown action", _set(("emissions", "jump"), {}), "emissions.jump: unknown action 'jump' (actions: look, go)"),
    ("unknown top-level key", _set(("transition",), {}), "transition: unknown key (did you mean 'transitions'?"),
    ("missing field", _delete("automaton"), "automaton: required field is missing"),
    ("format", _set(("format",), "exact-perception/2"), "format: unsupported format 'exact-perception/2'"),
    (
        "duplicate state",
        _set(("states",), ["nominal", "adversary", "goal", "goal"]),
        "states[3]: state 'goal' is declared twice",
    ),
    (
        "bad probability",
        _set(("emissions", "look", "nominal", "red"), "1/x"),
        "emissions.look.nominal.red: '1/x' is not a probability",
    ),
    (
        "negative probability",
        _set(("emissions", "look", "nominal", "red"), -0.25),
        "emissions.look.nominal.red: probability -0.25 is negative",
    ),
    ("boolean probability", _set(("initial", "nominal"), True), "initial.nominal: a probability must be a number"),
    ("empty row", _set(("emissions", "look", "goal"), {}), "emissions.look.goal: row is empty"),
    (
        "label proposition",
        _set(("labels", "goal"), ["h"]),
        "labels.goal[0]: unknown proposition 'h' (propositions: tau, g)",
    ),
    (
        "bad proposition name",
        _set(("propositions",), ["tau", "g", "2x"]),
        "propositions[2]: proposition '2x' cannot be",
    ),
    ("wildcard action", _set(("actions",), ["look", "go", "*"]), "actions[2]: '*' is reserved"),
    (
        "guard syntax",
        _set(("automaton", "transitions", "qa", 0, "guard"), "g &"),
        "automaton.transitions.qa[0].guard: guard 'g &': expected a proposition",
    ),
    (
        "guard proposition",
        _set(("automaton", "transitions", "qa", 0, "guard"), "g & z"),
        "automaton.transitions.qa[0].guard: guard 'g & z': unknown proposition 'z'",
    ),
    (
        "edge target",
        _set(("automaton", "transitions", "qa", 0, "to"), "q9"),
        "automaton.transitions.qa[0].to: unknown DFA state 'q9'",
    ),
    (
        "edge with both forms",
        _set(("automaton", "transitions", "qa", 0, "labels"), [["g"]]),
        "automaton.transitions.qa[0]: an edge needs exactly one of 'guard' (a formula) and 'labels'",
    ),
    (
        "edge key typo",
        _set(("automaton", "transitions", "qa", 0, "target"), "fa"),
        "automaton.transitions.qa[0].target: unknown key",
    ),
    (
        "label-set proposition",
        _set(("automaton", "transitions", "qn", 0, "labels"), [["g", "x"]]),
        "automaton.transitions.qn[0].labels[0][1]: unknown proposition 'x'",
    ),
    (
        "missing DFA state entry",
        _delete("automaton", "transitions", "fa"),
        "automaton.transitions: no entry for DFA state 'fa'",
    ),
    ("secret state", _set(("automaton", "secret"), ["qa", "fx"]), "automaton.secret[1]: unknown DFA state 'fx'"),
    (
        "not deterministic",
        _set(("automaton", "transitions", "qa", 0, "guard"), "g | tau"),
        "automaton.transitions.qa: DFA state 'qa' is not deterministic: guards 'g | tau' and '!g' overlap",
    ),
    (
        "not complete",
        _delete("automaton", "transitions", "qa", 1),
        "automaton.transitions.qa: DFA state 'qa' is not complete: no guard covers label {}",
    ),
    ("convention", _set(("convention",), "observe-first"), "convention: unknown convention 'observe-first'"),
    (
        "controller action",
        _set(("controller_actions",), ["look", "jump"]),
        "controller_actions[1]: unknown action 'jump'",
    ),
    ("horizon", _set(("defaults", "horizon"), -1), "defaults.horizon: -1 is not valid: must be a whole number >= 0"),
    ("step", _set(("defaults", "step"), 0), "defaults.step: 0 is not valid: must be a finite number > 0"),
    ("defaults typo", _set(("defaults", "horzon"), 1), "defaults.horzon: unknown key (did you mean 'horizon'?"),
    ("key with spaces", _set(("emissions", "look", "my state"), {}), 'emissions.look["my state"]: unknown state'),
    ("format not a string", _set(("format",), []), "format: must be a string, not an array"),
    # numbers, names and propositions that were silently accepted or crashed the reader
    (
        "above 1",
        _set(("transitions", "go", "nominal", "goal"), "1e999"),
        "transitions.go.nominal.goal: probability '1e999' is above 1",
    ),
    (
        "huge integer",
        _set(("transitions", "go", "nominal", "goal"), 10**400),
        "transitions.go.nominal.goal: probability an integer of about 401 digits is above 1",
    ),
    (
        "underflow",
        _set(("transitions", "go", "nominal", "goal"), "1e-400"),
        "transitions.go.nominal.goal: probability '1e-400' is positive but below the smallest float",
    ),
    (
        "entry above 1 within the tolerance",
        _set(("transitions", "*", "goal", "goal"), 1 + 1e-10),
        "transitions.*.goal.goal: probability 1.0000000001 is above 1",
    ),
    (
        "arabic digits",
        _set(("initial", "nominal"), "\u0661/\u0662"),
        "initial.nominal: '\u0661/\u0662' is not a probability",
    ),
    (
        "fullwidth digits",
        _set(("initial", "nominal"), "\uff11/\uff12"),
        "initial.nominal: '\uff11/\uff12' is not a probability",
    ),
    ("underscores", _set(("initial", "nominal"), "1_0/2_0"), "initial.nominal: '1_0/2_0' is not a probability"),
    ("spaces", _set(("initial", "nominal"), " 1/2"), "initial.nominal: ' 1/2' is not a probability"),
    ("huge exponent", _set(("initial", "nominal"), "1e-999999999"), "initial.nominal: '1e-999999999' is not a"),
    (
        "nested list as a number",
        _set(("defaults", "step"), [[[[0.5]]]]),
        "defaults.step: [[[[0.5]]]] is not valid: must be a finite number > 0",
    ),
    (
        "huge default",
        _set(("defaults", "horizon"), 10**400),
        "defaults.horizon: an integer of about 401 digits is not valid: must be a whole number >= 0",
    ),
    ("infinite alpha", _set(("defaults", "alpha"), float("inf")), "defaults.alpha: inf is not valid"),
    (
        "padded name",
        _set(("states",), ["nominal", "adversary", "goal "]),
        "states[2]: state name 'goal ' has leading or trailing whitespace",
    ),
    (
        "blank name",
        _set(("observations",), ["green", " ", "none"]),
        "observations[1]: observation name ' ' has leading or trailing whitespace",
    ),
    ("empty name", _set(("actions",), ["look", ""]), "actions[1]: action name '' is empty"),
    (
        "NUL in a name",
        _set(("actions",), ["look", "go\x00"]),
        "actions[1]: action name 'go\\x00' holds the non-printable character U+0000",
    ),
    (
        "lone surrogate",
        _set(("actions",), ["look", "go\ud800"]),
        "actions[1]: action name 'go\\ud800' holds the non-printable character U+D800",
    ),
    (
        "reserved proposition",
        _set(("propositions",), ["X", "g"]),
        "propositions[0]: proposition 'X' cannot be used in a guard or a formula",
    ),
    ("reserved proposition G", _set(("propositions",), ["tau", "G"]), "propositions[1]: proposition 'G' cannot"),
    (
        "format missing",
        lambda d: d.clear() or d.update(states=[]),
        'format: required field is missing (a model file has "format": "exact-perception/1")',
    ),
]


@pytest.mark.parametrize("name, mutate, expected", ERRORS, ids=[e[0] for e in ERRORS])
def test_errors_name_the_field(name, mutate, expected):
    data = copy.deepcopy(doc_example())
    mutate(data)
    with pytest.raises(InvalidModelFile) as err:
        io.problem_from_dict(data, source="m.json")
    assert str(err.value).startswith("m.json: " + expected), str(err.value)


def test_transition_last_needs_horizon_at_least_one():
    data = doc_example()
    data["convention"] = "transition-last"  # the doc example's horizon 1 is valid for it
    assert io.problem_from_dict(data).convention is TimeConvention.TRANSITION_LAST
    data["convention"], data["defaults"]["horizon"] = "transition-last", 0
    with pytest.raises(InvalidModelFile, match=r"^<dict>: defaults.horizon: 0 is not valid: .* >= 1 \(for transition"):
        io.problem_from_dict(data)


def test_invalid_json_reports_line_and_column(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text('{\n  "format": "exact-perception/1",\n  "states": ["a",]\n}')
    with pytest.raises(InvalidModelFile, match=rf"^{re.escape(str(path))}:3:18: invalid JSON: Expecting value$"):
        io.load_problem(path)


def test_repeated_key_in_a_file_is_an_error(tmp_path):
    path = tmp_path / "twice.json"
    path.write_text(json.dumps(doc_example()).replace('"labels": {', '"labels": {"goal": [], ', 1))
    with pytest.raises(InvalidModelFile, match=r"twice.json: labels.goal: key appears twice in this object$"):
        io.load_problem(path)


def test_non_finite_numbers_are_refused(tmp_path):
    path = tmp_path / "nan.json"
    path.write_text(json.dumps(doc_example()).replace('"adversary": 0.5', '"adversary": NaN', 1))
    with pytest.raises(InvalidModelFile, match="NaN is not a JSON number"):
        io.load_problem(path)


def test_missing_file_and_top_level_array(tmp_path):
    with pytest.raises(InvalidModelFile, match="nowhere.json: cannot read the model file"):
        io.load_problem(tmp_path / "nowhere.json")
    (tmp_path / "list.json").write_text("[]")
    with pytest.raises(InvalidModelFile, match=r"list.json: \(top level\): must be a JSON object, not an array"):
        io.load_problem(tmp_path / "list.json")


def test_file_name_is_the_default_name(tmp_path):
    data = doc_example()
    del data["name"]
    path = tmp_path / "unnamed-model.json"
    path.write_text(json.dumps(data))
    assert io.load_problem(path).name == "unnamed-model"


def test_every_message_in_the_doc_error_table_is_produced():
    """Each message the doc shows for the worked example (table "Errors") is the exact message of one case above."""
    produced = set()
    for _, mutate, _ in ERRORS:
        data = copy.deepcopy(doc_example())
        mutate(data)
        try:
            io.problem_from_dict(data, source="m.json")
        except InvalidModelFile as err:
            produced.add(str(err))
    section = DOC.read_text().split("## Errors", 1)[1]
    shown = [m.replace("\\|", "|") for m in re.findall(r"^\|[^|]*\| `(m\.json: [^`]*)`", section, re.M)]
    shown += re.findall(r"or `(m\.json: [^`]*)`", section)
    checked = [m for m in shown if not any(s in m for s in ("...", "cannot read", "appears twice"))]
    assert len(checked) >= 20
    missing = [m for m in checked if m not in produced]
    assert not missing, missing


def test_problems_carry_their_exact_numbers():
    # The shipped file (exact fractions) and the built-in example give the same exact P(W_3 = 1) in rational mode;
    # the built-in value is itself checked against the float engine and Storm in tests/engines/test_rational.py.
    from exact.engines.rational import evaluate_rational
    from exact.model.tabular import TabularController

    loaded = io.load_problem(EXAMPLES / "uav-ground-robot-overlapping.json")
    builtin = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
    values = []
    for problem in (loaded, builtin):
        uniform = TabularController.uniform(problem.controller())
        values.append(evaluate_rational(problem.exact_product(), uniform, 3))
    assert values[0].success_probability == values[1].success_probability
    assert isinstance(values[0].success_probability, Fraction)
    # a file whose rows are decimals that do not sum to exactly 1 has no exact numbers, and says so: small_model's
    # row (1/3, 2/3) is written as the floats 0.3333333333333333 and 0.6666666666666666, which sum to 0.9999999999999999
    model, dfa = small_model()
    problem = io.problem_from_dict(io.problem_to_dict(model, dfa, name="thirds"))
    assert problem.product.exact is None and problem.model.exact is None
    with pytest.raises(InvalidModel, match="no exact numbers for exact arithmetic"):
        problem.exact_product()


# ----------------------------------------------------------------------------------------------------------------
# Issue 14: files that crashed the reader, or were read wrong


def _write(tmp_path, text: str, name: str = "m.json"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_json_numbers_beyond_the_floats_are_refused_with_their_path(tmp_path):
    text = json.dumps(doc_example())
    # "1e999" as a JSON number reads as infinity; "1e-400" as 0.0: neither is taken as it reads
    huge = _write(tmp_path, text.replace('"adversary": 0.5}', '"adversary": 1e999}', 1))
    with pytest.raises(InvalidModelFile, match=r"m.json: initial.adversary: probability 1e999 is above 1$"):
        io.load_problem(huge)
    tiny = _write(tmp_path, text.replace('"adversary": 0.5}', '"adversary": 1e-400}', 1))
    with pytest.raises(InvalidModelFile, match=r"m.json: initial.adversary: probability 1e-400 is positive but below"):
        io.load_problem(tiny)
    # a 5000-digit literal: beyond Python's int-to-string limit, which the error message must not trip over
    digits = _write(tmp_path, text.replace('"adversary": 0.5}', '"adversary": ' + "7" * 5000 + "}", 1))
    with pytest.raises(
        InvalidModelFile,
        match=r"initial.adversary: a probability must be a number .*, not an "
        r"integer of 5000 digits$",
    ):
        io.load_problem(digits)
    horizon = _write(tmp_path, text.replace('"horizon": 1', '"horizon": 1' + "0" * 400, 1))
    with pytest.raises(InvalidModelFile, match=r"defaults.horizon: an integer of 401 digits is not valid"):
        io.load_problem(horizon)


def test_deep_nesting_is_refused_cleanly(tmp_path):
    """Issue 14: 100,000 nested '[' crashed the JSON reader with RecursionError."""
    deep = _write(tmp_path, "[" * 100_000 + "]" * 100_000, "deep.json")
    with pytest.raises(InvalidModelFile, match=r"deep.json: invalid JSON: arrays or objects nested too deeply"):
        io.load_problem(deep)
    data = doc_example()
    nested: list = []
    for _ in range(5000):
        nested = [nested]
    data["defaults"]["step"] = nested  # its repr would exceed the recursion limit
    with pytest.raises(InvalidModelFile, match=r"defaults.step: .* is not valid: must be a finite number > 0"):
        io.problem_from_dict(data)


def test_only_regular_files_are_read(tmp_path):
    """Issue 14: --model naming a FIFO hung (the read blocks until a writer comes)."""
    import os

    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(InvalidModelFile, match=r"fifo: not a regular file$"):
        io.load_problem(fifo)
    with pytest.raises(InvalidModelFile, match=r": not a regular file$"):
        io.load_problem(tmp_path)


def test_product_state_names_may_not_collide():
    """Issue 14: model state 'goal|x' with DFA state 'qn' and 'goal' with 'x|qn' are both the product state
    'goal|x|qn'; the refusal names the JSON path."""
    rows = {"goal|x": {"goal|x": 1}, "goal": {"goal": 1}}
    data = {
        "format": io.FORMAT,
        "states": ["goal|x", "goal"],
        "actions": ["a"],
        "observations": ["o"],
        "propositions": [],
        "initial": {"goal|x": 1},
        "transitions": {"a": rows},
        "emissions": {"a": {"goal|x": {"o": 1}, "goal": {"o": 1}}},
        "automaton": {
            "states": ["q0", "qn", "x|qn"],
            "initial": "q0",
            "final": [],
            "secret": [],
            "transitions": {q: [{"guard": "true", "to": q}] for q in ("q0", "qn", "x|qn")},
        },
    }
    with pytest.raises(
        InvalidModelFile,
        match=re.escape(
            "m.json: automaton.states[2]: DFA state 'x|qn' with model state 'goal' (states[1]) names the product state "
            "'goal|x|qn', as DFA state 'qn' does with model state 'goal|x' (states[0]); rename one of them"
        ),
    ):
        io.problem_from_dict(data, source="m.json")


def test_rows_within_the_tolerance_are_renormalised_and_recorded():
    """Issue 14: three rows off by +1e-10 gave sum_y P(y) = 1 + 3e-10 at T = 20. They are divided by their sum, so
    sum_y P(y) stays 1 to rounding, and the file's rows are named in Problem.renormalised."""
    data = doc_example()
    data["transitions"]["go"]["nominal"] = {"goal": 0.5 + 1e-10, "nominal": 0.5}
    data["transitions"]["go"]["adversary"] = {"goal": 0.5 + 1e-10, "adversary": 0.5}
    data["emissions"]["look"]["nominal"] = {"green": 0.75 + 1e-10, "red": 0.25}
    problem = io.problem_from_dict(data, source="m.json")
    assert problem.renormalised == ("transitions.go.nominal", "transitions.go.adversary", "emissions.look.nominal")
    model = problem.model
    assert model.transition[1][0].sum() == pytest.approx(1, abs=2e-16)  # go from nominal
    assert (model.emission <= 1).all() and abs(model.emission.sum(axis=2) - 1).max() <= 2.3e-16
    controller = problem.controller(1)
    ev = evaluate(problem.product, controller, controller.zero_parameters(), 20, convention=problem.convention)
    assert ev.total_probability <= 1 + 1e-15
    # the untouched file has nothing to record, and its numbers are the same floats as before
    assert io.problem_from_dict(doc_example()).renormalised == ()
    # the exact tables keep the rows as written: rational mode refuses them, naming the row
    with pytest.raises(InvalidModel, match="no exact numbers for exact arithmetic: .*not exactly 1"):
        problem.exact_product()


def test_float_arrays_within_the_tolerance_are_renormalised_by_the_model():
    from exact.model.pomdp import LabeledPOMDP

    model = LabeledPOMDP(
        states=("s", "t"),
        actions=("a",),
        observations=("o", "p"),
        transition=[[[0.5 + 1e-10, 0.5], [0.0, 1.0]]],
        emission=[[[1.0, 0.0], [0.3, 0.7]]],
        initial=[1.0, 0.0],
        propositions=(),
        labels=((), ()),
    )
    assert model.renormalised == ("transition row P(.|s='s', a='a')",)
    assert model.transition[0][[0], :].sum() == pytest.approx(1.0, abs=1e-16)
    with pytest.raises(InvalidModel, match=r"entry for 's' is 1.0000000001 \(a probability cannot exceed 1\)"):
        LabeledPOMDP(
            states=("s", "t"),
            actions=("a",),
            observations=("o",),
            transition=[[[1 + 1e-10, 0.0], [0.0, 1.0]]],
            emission=[[[1.0], [1.0]]],
            initial=[1.0, 0.0],
            propositions=(),
            labels=((), ()),
        )
