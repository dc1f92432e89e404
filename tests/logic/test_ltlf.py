"""LTLf tasks and secrets, :mod:`exact.logic.ltlf`: parser, semantics, translation to minimal DFAs, the paper's example.

Where each expected value comes from:

- parse trees and error positions: written out by hand from the precedence table of :mod:`exact.logic.ltlf.syntax`;
- the truth of formulas on traces: derived by hand from De Giacomo and Vardi's definitions (module docstring of
  :mod:`exact.logic.ltlf.semantics`), each case commented;
- our DFAs' languages: :func:`exact.logic.ltlf.satisfies` on every trace up to a stated length (a second algorithm:
  direct evaluation on the trace, no automaton), and MONA through ``ltlf2dfa`` 2.0.0 (a third: LTLf to first-order logic
  to MONA's minimal automaton) on >= 500 generated formulas, the paper's formula and every formula of docs/ltlf.md;
- minimality: pairwise distinguishability of the states by brute force over words (Myhill-Nerode), and the state
  count of MONA's minimal DFA for the same language;
- the paper's example from formulas: the hand-built DFA of Fig. 2 (``task_dfa``) and the engine on its product.

The MONA tests are skipped only when the ``mona`` binary is missing (``apt-get install mona``); with
``EXACT_REQUIRE_MONA=1`` (set by ``.ci/run``) a missing binary fails them instead.
"""

from __future__ import annotations

import fcntl
import itertools
import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import exact.logic.ltlf.translate as translate_module
from exact import evaluate
from exact.errors import InvalidAutomaton
from exact.examples import load_example
from exact.examples.uav_ground_robot import PROPOSITIONS, labeled_pomdp, task_dfa
from exact.logic._grammar import PROPOSITIONAL, Grammar
from exact.logic.dfa import DFA
from exact.logic.dfa_tables import TransitionTable, letters, minimal_table, shortest_difference, transition_table
from exact.logic.guards import compile_guard
from exact.logic.ltlf import (
    FALSE,
    TRUE,
    Formula,
    InvalidFormula,
    ltlf_dfa,
    parse_formula,
    proposition,
    satisfies,
    task_secret_dfa,
)
from exact.logic.ltlf.syntax import BOOLEAN_BINARY, LTLF, TEMPORAL_BINARY, UNARY
from exact.model.product import build_product

ROOT = Path(__file__).resolve().parents[2]
PAPER_TASK = "(!tau -> F a) & (tau -> F p)"
PAPER_SECRET = "tau"

a, b, c, p, tau = (proposition(n) for n in ("a", "b", "c", "p", "tau"))


def op(name: str, *args: Formula) -> Formula:
    return Formula(name, args)


# ----------------------------------------------------------------------------------------------------- parser


@pytest.mark.parametrize(
    "text, tree",
    [
        (PAPER_TASK, op("&", op("->", op("!", tau), op("F", a)), op("->", tau, op("F", p)))),
        # unary binds tightest, then U/R, then &, |, ->, <->
        ("!tau -> F a & b U c", op("->", op("!", tau), op("&", op("F", a), op("U", b, c)))),
        ("F a U b", op("U", op("F", a), b)),
        ("a | b & c", op("|", a, op("&", b, c))),
        ("a <-> b -> c", op("<->", a, op("->", b, c))),
        ("X a & WX b", op("&", op("X", a), op("WX", b))),
        # associativity: -> U R to the right, the others to the left
        ("a -> b -> c", op("->", a, op("->", b, c))),
        ("a U b U c", op("U", a, op("U", b, c))),
        ("a U b R c", op("U", a, op("R", b, c))),
        ("a & b & c", op("&", op("&", a, b), c)),
        ("a <-> b <-> c", op("<->", op("<->", a, b), c)),
        # sugar and atoms
        ("~a", op("!", a)),
        ("G !F (true)", op("G", op("!", op("F", TRUE)))),
        ("  ( a|false ) ", op("|", a, FALSE)),
        ("WX X a", op("WX", op("X", a))),
        ("Fa", proposition("Fa")),  # a word is read whole
    ],
)
def test_parse_trees_follow_the_precedence_table(text, tree):
    assert parse_formula(text) == tree


@pytest.mark.parametrize(
    "text, printed",
    [
        ("(a U b) U c", "(a U b) U c"),
        ("a U (b U c)", "a U b U c"),
        ("(a -> b) -> c", "(a -> b) -> c"),
        ("F (a & b)", "F (a & b)"),
        ("!(a | b) & (c <-> a)", "!(a | b) & (c <-> a)"),
        ("(((a)))", "a"),
    ],
)
def test_printer_writes_the_fewest_parentheses(text, printed):
    assert str(parse_formula(text)) == printed


def formulas(propositions, *, max_depth: int = 3, operators=UNARY + BOOLEAN_BINARY + TEMPORAL_BINARY):
    """LTLf formulas over ``propositions`` with the ``operators`` (every operator of the grammar by default), nested
    at most ``max_depth`` deep; below the top an operand is an atom one time in five, and an atom is true or false
    one time in 2 + 4 |P| (they make formulas collapse to a constant). Shrinks towards atoms."""
    atoms = st.sampled_from([proposition(n) for n in propositions] * 4 + [TRUE, FALSE])
    operators = st.sampled_from(operators)

    @st.composite
    def tree(draw, depth: int) -> Formula:
        if depth == 0 or draw(st.integers(0, 4)) == 0:
            return draw(atoms)
        name = draw(operators)
        return Formula(name, tuple(draw(tree(depth - 1)) for _ in range(1 if name in UNARY else 2)))

    return tree(max_depth)


@settings(max_examples=200)
@given(formulas(("a", "b", "c"), max_depth=4))
def test_printed_formulas_parse_back(formula):
    assert parse_formula(str(formula)) == formula


@pytest.mark.parametrize(
    "text, message",
    [
        (
            "(a U",
            r"expected a proposition, 'true', 'false', a prefix operator \(! X WX F G\) or '\(' at position 4, "
            r"found the end of the formula",
        ),
        ("a U U b", r"expected a proposition.* at position 4, found 'U'"),
        ("(a & b", r"expected '\)' or a binary operator at position 6, found the end of the formula"),
        ("a b", r"expected a binary operator \(<-> -> \| & U R\) or the end of the formula at position 2, found 'b'"),
        ("F", r"at position 1, found the end of the formula"),
        ("a $ b", r"unexpected character '\$' at position 2"),
        ("", r"expected a proposition.* at position 0"),
        ("a)", r"expected a binary operator .* at position 1, found '\)'"),
    ],
)
def test_syntax_errors_give_the_position_and_what_was_expected(text, message):
    with pytest.raises(InvalidFormula, match=message) as info:
        parse_formula(text)
    position = int(re.search(r"at position (\d+)", str(info.value)).group(1))
    pointer = str(info.value).splitlines()[-1]
    assert pointer.index("^") - 2 == position  # the caret line sits under the formula line, indented by 2


def test_unknown_propositions_are_named():
    with pytest.raises(
        InvalidFormula,
        match=r"unknown propositions 'x', 'y' at position 2 \(the propositions are: "
        r"a, p, tau\)",
    ):
        parse_formula("F x & G (y | x | a)", PROPOSITIONS)
    with pytest.raises(InvalidFormula, match=r"unknown proposition 'Fa' at position 0 .*did you mean 'F a'\?"):
        parse_formula("Fa", PROPOSITIONS)
    with pytest.raises(InvalidFormula, match=r"unknown proposition 'WXp'.*did you mean 'WX p'\?"):
        ltlf_dfa("a U WXp", PROPOSITIONS)
    with pytest.raises(InvalidFormula, match=r"unknown proposition 'b'"):
        ltlf_dfa(op("F", b), PROPOSITIONS)  # a Formula object is checked as well


def test_formula_errors_are_exact_errors():
    from exact.errors import ExactError, InvalidAutomaton

    assert issubclass(InvalidFormula, InvalidAutomaton) and issubclass(InvalidFormula, ExactError)
    with pytest.raises(InvalidFormula, match="non-empty traces"):
        satisfies("a", [])
    with pytest.raises(InvalidFormula, match="must be a string"):
        parse_formula(3)
    # parentheses alone add no depth: the iterative parser reads 5000 of them
    assert parse_formula("(" * 5000 + "a" + ")" * 5000) == a


@pytest.mark.parametrize(
    "text",
    ["X " * 500 + "a", " & ".join(["a"] * 500), "!" * 990 + "a", "a -> " * 990 + "a", "F (" * 101 + "a" + ")" * 101],
)
def test_formulas_nested_too_deep_are_refused_when_read(text):
    """500-990 levels are refused when read, before the passes (propositions, NNF, printing) that would recurse."""
    with pytest.raises(InvalidFormula, match=r"nests deeper than 100 levels \(the most a formula may have"):
        ltlf_dfa(text)


def test_the_deepest_accepted_formula_translates():
    deepest = "X " * 99 + "a"  # 100 levels: X 99 times over the atom
    assert parse_formula(deepest).op == "X"
    dfa = ltlf_dfa(deepest)  # a must hold at position 99: states 0..99, the accepting one and the sink
    assert dfa.n_states == 102
    deep = op("X", a)
    for _ in range(150):
        deep = op("X", deep)
    with pytest.raises(InvalidFormula, match="a formula object nests deeper than 100 levels"):
        ltlf_dfa(deep)


# ---------------------------------------------------------------------------- one parser for guards and LTLf
# A guard is parsed by the same precedence parser as LTLf (exact.logic._grammar) with the propositional grammar;
# the expected trees come from the drawn formula itself (printed, then read back by both languages) or from the
# other language, and the truth tables from exact.logic.ltlf.satisfies (direct semantics, no parser involved).

BOOLEAN_TOKENS = ("a", "b", "true", "false", "!", "~", "&", "|", "->", "<->", "(", ")", "$")
#: What each language says was expected, for the same kind of syntax error: guard wording -> LTLf wording.
SAME_EXPECTATION = {
    "a proposition, 'true', 'false', '!' or '('": (
        "a proposition, 'true', 'false', a prefix operator (! X WX F G) or '('"
    ),
    "')'": "')' or a binary operator",
    "an operator or the end of the guard": "a binary operator (<-> -> | & U R) or the end of the formula",
}


def postfix(formula: Formula) -> tuple:
    """The items of ``formula`` in postfix order, as a compiled guard's program, by an explicit-stack walk of the
    tree (no parser)."""
    out, stack = [], [(formula, False)]
    while stack:
        f, children_done = stack.pop()
        if f.op == "ap":
            out.append(("ap", f.name))
        elif not f.args or children_done:
            out.append((f.op,))
        else:
            stack.append((f, True))
            stack.extend((arg, False) for arg in reversed(f.args))
    return tuple(out)


def culprit(message: str) -> tuple:
    """What an error message names, in LTLf's words: ("expected", what, position, found token or "the end"),
    ("character", c, position) or ("unknown", first proposition named)."""
    line = message.splitlines()[0]
    if m := re.search(r"expected (.+) at position (\d+), found (.+)$", line):
        what, found = m.group(1), m.group(3)
        found = "the end" if found in ("'<end>'", "the end of the formula") else found
        return "expected", SAME_EXPECTATION.get(what, what), int(m.group(2)), found
    if m := re.search(r"unexpected character (.+) at position (\d+)$", line):
        return "character", m.group(1), int(m.group(2))
    m = re.search(r"unknown propositions? '(\w+)'", line)
    assert m, message
    return "unknown", m.group(1)


def read_both(text: str, propositions=None) -> tuple:
    """(guard or its error message, formula or its error message)."""
    try:
        guard = compile_guard(text, propositions)
    except InvalidAutomaton as error:
        guard = str(error)
    try:
        formula = parse_formula(text, propositions)
    except InvalidFormula as error:
        formula = str(error)
    return guard, formula


@settings(max_examples=400)
@given(
    st.lists(st.tuples(st.sampled_from(BOOLEAN_TOKENS), st.sampled_from(("", " ", "  "))), max_size=14),
    st.sampled_from([None, ("a",), ("a", "b")]),
)
def test_guards_and_ltlf_read_every_boolean_token_string_alike(pieces, propositions):
    """Both accept the same strings of Boolean tokens, with the same tree; on the others they name the same culprit
    (the same position and token, or the same first unknown proposition when the syntax is right)."""
    text = "".join(tok + space for tok, space in pieces)
    guard, formula = read_both(text, propositions)
    assert isinstance(guard, str) == isinstance(formula, str), (guard, formula)
    if isinstance(guard, str):
        assert culprit(guard) == culprit(formula)
    else:
        assert guard.program == postfix(formula)


@settings(max_examples=200)
@given(formulas(("a", "b", "c"), max_depth=5, operators=("!",) + BOOLEAN_BINARY))
def test_a_printed_boolean_formula_is_the_same_guard(formula):
    text = str(formula)
    guard = compile_guard(text)
    assert guard.program == postfix(formula)
    letters = [frozenset(n for j, n in enumerate("abc") if k >> j & 1) for k in range(8)]
    assert guard.table(("a", "b", "c")).tolist() == [satisfies(formula, [letter]) for letter in letters]


@settings(max_examples=150)
@given(
    formulas(("a", "b", "x", "y"), max_depth=4, operators=("!",) + BOOLEAN_BINARY),
    st.sets(st.sampled_from(("a", "b", "x", "y"))),
)
def test_guards_and_ltlf_name_the_same_unknown_proposition(formula, declared):
    text, declared = str(formula), tuple(sorted(declared))
    unknown = [
        (m.group(), m.start()) for m in re.finditer(r"\w+", text) if m.group() not in ("true", "false") + declared
    ]  # by hand: the words of the printed formula
    guard, formula_read = read_both(text, declared)
    if not unknown:
        assert guard.program == postfix(formula) and formula_read == formula
        return
    assert culprit(guard) == culprit(formula_read) == ("unknown", unknown[0][0])
    assert f"at position {unknown[0][1]} " in formula_read


@pytest.mark.parametrize("text, position", [("zz & (", 6), ("zz zz", 3), ("(a & zz", 7)])
def test_a_syntax_error_is_named_before_an_unknown_proposition(text, position):
    guard, formula = read_both(text, ("a",))
    assert culprit(guard) == culprit(formula) and culprit(guard)[2] == position


@pytest.mark.parametrize("text", ["X", "F & G", "U | R", "!WX"])
def test_ltlfs_operator_words_are_propositions_in_a_guard(text):
    """The one intended difference: the LTLf grammar reserves its operator words, the propositional one has none."""
    words = set(re.findall(r"\w+", text))
    guard, formula = read_both(text)
    assert guard.propositions == words
    assert "expected a proposition" in formula or "expected a binary operator" in formula


@pytest.mark.parametrize("depth, refused", [(100, False), (101, True)])
def test_guards_and_ltlf_nest_negations_to_the_same_limit(depth, refused):
    text = "!" * (depth - 1) + "a"  # depth - 1 negations over an atom: a tree of ``depth`` levels
    guard, formula = read_both(text)
    assert isinstance(guard, str) == isinstance(formula, str) == refused
    if refused:
        assert "nests deeper than 100 levels" in guard and "nests deeper than 100 levels" in formula


def test_a_grammar_refuses_operators_the_tokenizer_cannot_read_or_that_clash():
    with pytest.raises(ValueError, match="'%' is not one token"):
        Grammar(prefix=("%",), binary={})
    with pytest.raises(ValueError, match="'~' is not one token"):  # the tokenizer reads it as '!'
        Grammar(prefix=("~",), binary={})
    with pytest.raises(ValueError, match="'!' is both prefix and binary"):
        Grammar(prefix=("!",), binary={"!": (1, False)})
    with pytest.raises(ValueError, match="flat operator '[|]' is not a binary operator"):
        Grammar(prefix=("!",), binary={"&": (1, False)}, flat=frozenset({"|"}))
    assert LTLF.words == {"X", "WX", "F", "G", "U", "R"} and PROPOSITIONAL.words == frozenset()


# -------------------------------------------------------------------------------------------------- semantics

E, A, B, AB = frozenset(), frozenset("a"), frozenset("b"), frozenset("ab")


@pytest.mark.parametrize(
    "formula, trace, expected",
    [
        ("X a", [A], False),  # strong next: no next position
        ("WX a", [E], True),  # weak next: holds at the last position
        ("WX a", [E, E], False),
        ("X a", [E, A], True),
        ("F a", [E, E, A], True),
        ("F a", [E, E], False),
        ("G a", [A, A, E], False),
        ("a U b", [A, A, B], True),
        ("a U b", [A, A, A], False),  # b never comes
        ("a U b", [A, E, B], False),  # a fails before b
        ("a R b", [B, B, B], True),  # b to the end of the trace
        ("a R b", [B, AB, E], True),  # released at position 1
        ("a R b", [B, E, AB], False),
        ("G F a", [E, A, E], False),  # on finite traces: a at the last position
        ("G F a", [E, E, A], True),
        ("WX false", [E], True),  # "this is the last position"
        ("WX false", [E, E], False),
        (PAPER_TASK, [E, A], True),  # nominal robot (tau false at position 0), UAV reaches node 2
        (PAPER_TASK, [{"tau"}, {"a"}], False),  # an adversary needs p
    ],
)
def test_semantics_by_hand(formula, trace, expected):
    assert satisfies(formula, trace) is expected


def words(alphabet, max_length: int, *, min_length: int = 1):
    for n in range(min_length, max_length + 1):
        yield from itertools.product(alphabet, repeat=n)


def run(dfa: DFA, word) -> str:
    return dfa.states[dfa.run(word)]


@settings(max_examples=150)
@given(
    st.sampled_from([("a",), ("a", "b"), ("a", "b", "c")]).flatmap(
        lambda props: st.tuples(st.just(props), formulas(props))
    )
)
def test_dfa_accepts_exactly_the_satisfying_traces(case):
    """Every trace up to length 4 (3 for three propositions): accepted iff it satisfies the formula."""
    propositions, formula = case
    dfa = ltlf_dfa(formula, propositions)
    alphabet = letters(propositions)
    for word in words(alphabet, 4 if len(propositions) < 3 else 3):
        assert (run(dfa, word) in dfa.final) == satisfies(formula, word), (str(formula), word)


def distinguishable_by_brute_force(dfa: DFA) -> bool:
    """Myhill-Nerode on non-empty traces, by enumerating words: every two states are told apart by a word read from
    them (a non-empty word when one of them is iota and nothing re-enters iota, since its empty-word verdict is
    free); words up to length n suffice for n states."""
    table = transition_table(dfa)
    n = len(table.successors)
    iota = table.initial
    reentered = any(iota in row for row in table.successors)

    def verdicts(q: int, min_length: int) -> tuple[bool, ...]:
        out = []
        for word in words(range(len(table.letters)), n, min_length=min_length):
            r = q
            for k in word:
                r = table.successors[r][k]
            out.append(table.outputs[r])
        return tuple(out)

    plain = {q: verdicts(q, 0) for q in range(n)}
    nonempty = {q: v[1:] for q, v in plain.items()}  # drop the empty word (the first one enumerated)
    for q, r in itertools.combinations(range(n), 2):
        free = iota in (q, r) and not reentered
        if (nonempty if free else plain)[q] == (nonempty if free else plain)[r]:
            return False
    return True


@settings(max_examples=120)
@given(formulas(("a", "b")))
def test_dfas_are_complete_and_minimal(formula):
    dfa = ltlf_dfa(formula, ("a", "b"))
    table = transition_table(dfa, ("a", "b"))
    assert all(len(row) == 4 for row in table.successors)  # complete: a successor on every letter (DFA checks it too)
    if 4**dfa.n_states <= 5000:
        assert distinguishable_by_brute_force(dfa), str(formula)


# State counts derived by hand (each a minimal DFA over the formula's own propositions, iota included): the empty
# word is not a trace, so iota may share a state when its verdict does not matter.
HAND_COUNTS = {
    "true": 1,  # one accepting state, iota included
    "false": 1,
    "a": 3,  # iota, a seen at position 0 (accept forever), not seen (reject forever)
    "F a": 2,  # waiting (iota: the empty trace does not count), done
    "G a": 2,  # so far a (iota merged with it), failed
    "X a": 4,  # iota, one letter read, then accept / reject forever
    "WX false": 3,  # iota, exactly one letter (accept), more (reject)
    "a U b": 3,  # waiting with a, done, failed
    PAPER_TASK: 4,  # iota, nominal waiting for a, adversary waiting for p, done
    PAPER_SECRET: 3,
}


@pytest.mark.parametrize("formula, count", HAND_COUNTS.items())
def test_state_counts_by_hand(formula, count):
    assert ltlf_dfa(formula).n_states == count


def test_guards_and_names_of_the_paper_task():
    """Fig. 2 without the secret: q3 and q4 merge into one accepting sink; guards are shortest sums of products."""
    dfa = ltlf_dfa(PAPER_TASK)
    assert dfa.propositions == ("a", "p", "tau") and dfa.initial == "q0" and dfa.final == {"q2"}
    assert dfa.transitions == {
        "q0": [("!a & !tau", "q1"), ("a & !tau | p & tau", "q2"), ("!p & tau", "q3")],
        "q1": [("!a", "q1"), ("a", "q2")],
        "q2": [("true", "q2")],
        "q3": [("!p", "q3"), ("p", "q2")],
    }


def test_the_dfa_declares_the_models_propositions():
    dfa = ltlf_dfa("F a", ("a", "b", "c"))
    assert dfa.propositions == ("a", "b", "c")
    assert run(dfa, [{"b"}, {"a", "c"}]) in dfa.final and run(dfa, [{"b", "c"}]) not in dfa.final


def test_too_many_propositions_is_refused():
    text = " & ".join(f"F x{i}" for i in range(13))
    with pytest.raises(InvalidFormula, match="uses 13 propositions; .* at most 12"):
        ltlf_dfa(text)


# ------------------------------------------------------------------------------------------ task x secret, paper


def test_task_and_secret_give_the_dfa_of_fig_2():
    """task (!tau -> F a) & (tau -> F p), secret tau: the same states, F and F_sec as Fig. 2 after every word."""
    dfa = task_secret_dfa(PAPER_TASK, PAPER_SECRET, PROPOSITIONS)
    assert dfa.n_states == task_dfa().n_states == 5
    assert dfa.propositions == PROPOSITIONS
    assert shortest_difference(dfa, task_dfa(), compare=("final", "secret")) is None
    # and the comparison can fail: F_sec = {q2} alone differs after {tau, p}
    fig2_without_q4 = DFA(
        states=task_dfa().states,
        initial="q0",
        transitions=task_dfa().transitions,
        final={"q3", "q4"},
        secret={"q2"},
        propositions=PROPOSITIONS,
    )
    assert shortest_difference(dfa, fig2_without_q4, compare=("secret",)) == (frozenset({"p", "tau"}),)


@pytest.mark.parametrize("goals", ["overlapping", "disjoint"])
def test_paper_example_from_formulas_has_the_same_H_and_P(goals):
    """build_product(model, DFA from formulas) against the built-in problem (Fig. 2 DFA), paper semantics, T = 5."""
    builtin = load_example("uav-ground-robot", goals=goals, semantics="paper")
    product = build_product(labeled_pomdp(goals), task_secret_dfa(PAPER_TASK, PAPER_SECRET, PROPOSITIONS))
    assert product.n_states == builtin.product.n_states == {"overlapping": 59, "disjoint": 68}[goals]
    controller = builtin.controller()
    rng = np.random.default_rng(8)
    for theta in (controller.zero_parameters(), rng.normal(size=controller.parameter_shape)):
        ours = evaluate(product.with_convention(builtin.convention), controller, theta, 5, engine="tree")
        theirs = evaluate(builtin.product, controller, theta, 5, engine="tree")
        assert ours.sequences == theirs.sequences
        assert abs(ours.entropy_bits - theirs.entropy_bits) <= 1e-12
        assert abs(ours.success_probability - theirs.success_probability) <= 1e-12
        assert abs(ours.secret_probability - 0.5) <= 1e-12  # Z is the robot's type: P(Z_T = 1) = 1/2 (conventions.md)


def test_task_alone_has_no_secret_states():
    dfa = task_secret_dfa(PAPER_TASK)
    assert dfa.secret == frozenset() and dfa.n_states == 4


# ------------------------------------------------------------------------------------------ MONA via ltlf2dfa

REQUIRE_MONA = os.environ.get("EXACT_REQUIRE_MONA") == "1"
LOCK = Path(tempfile.gettempdir()) / "exact-ltlf2dfa.lock"


def ltlf2dfa_text(f: Formula) -> str:
    """``f`` fully parenthesised in ltlf2dfa's syntax (its precedence and associativity differ from ours)."""
    if f.op in ("true", "false"):
        return f.op
    if f.op == "ap":
        return f.name
    if len(f.args) == 1:
        return f"{f.op}({ltlf2dfa_text(f.args[0])})"
    return f"(({ltlf2dfa_text(f.args[0])}) {f.op} ({ltlf2dfa_text(f.args[1])}))"


def mona_table(output: str, propositions: tuple[str, ...]) -> tuple[TransitionTable, int]:
    """MONA's DFA (``mona -q -u -w`` output) as a table over our letters, and the state MONA's dummy initial state
    0 moves to on every letter (the real initial state, which reads L(s_0)); ltlf2dfa names the variables in upper
    case, and MONA leaves out those the automaton ignores."""
    names = re.search(r"DFA for formula with free variables:(.*)\n", output).group(1).split()
    variables = [n.lower() for n in names]
    assert set(variables) <= set(propositions), (variables, propositions)
    accepting = {int(s) for s in re.search(r"Accepting states:(.*)\n", output).group(1).split()}
    count = int(re.search(r"Automaton has (\d+) states?", output).group(1))
    edges: dict[int, list[tuple[str, int]]] = {q: [] for q in range(count)}
    for q, bits, target in re.findall(r"^State (\d+): ([01X]*) -> state (\d+)$", output, re.M):
        edges[int(q)].append((bits, int(target)))

    def successor(q: int, letter: frozenset) -> int:
        matches = [
            t
            for bits, t in edges[q]
            if all(x == "X" or (x == "1") == (v in letter) for x, v in zip(bits, variables, strict=True))
        ]
        assert len(matches) == 1, (q, letter, edges[q])
        return matches[0]

    alphabet = letters(propositions)
    table = TransitionTable(
        propositions=propositions,
        successors=tuple(tuple(successor(q, lab) for lab in alphabet) for q in range(count)),
        outputs=tuple((q in accepting, False) for q in range(count)),
        initial=0,
    )
    start = set(table.successors[0])
    assert len(start) == 1, f"MONA's state 0 is not a dummy: {table.successors[0]}"
    return table, start.pop()


@pytest.fixture(scope="module")
def mona():
    """Formula -> (MONA's table, its real initial state). ltlf2dfa writes one shared file in its install folder
    (automa.mona), so calls are serialised with a file lock across processes; without mona on the PATH ltlf2dfa
    returns an empty automaton instead of failing, so the binary is looked for first."""
    if shutil.which("mona") is None:
        message = "the MONA cross-check needs the mona binary on the PATH: apt-get install mona"
        if REQUIRE_MONA:
            pytest.fail(f"EXACT_REQUIRE_MONA=1, and {message}")
        pytest.skip(message)
    from ltlf2dfa.parser.ltlf import LTLfParser

    parser = LTLfParser()

    def translate(formula: Formula, propositions: tuple[str, ...]):
        with open(LOCK, "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            output = parser(ltlf2dfa_text(formula)).to_dfa(mona_dfa_out=True)
        assert output and "DFA for formula with free variables" in output, f"mona failed on {formula}: {output!r}"
        return mona_table(output, propositions)

    return translate


def reachable_count(table: TransitionTable, start: int) -> int:
    seen, order = {start}, [start]
    for q in order:
        for r in table.successors[q]:
            if r not in seen:
                seen.add(r)
                order.append(r)
    return len(order)


def count_with_empty_word(table: TransitionTable, accepted: bool) -> int:
    """States of the minimal DFA with the same non-empty words as ``table`` and the empty word ``accepted``."""
    n = len(table.successors)
    fresh = TransitionTable(
        table.propositions,
        table.successors + (table.successors[table.initial],),
        table.outputs + ((accepted, False),),
        n,
    )
    return len(minimal_table(fresh).successors)


def check_against_mona(mona, formula: Formula, propositions: tuple[str, ...]) -> None:
    """Same non-empty words as MONA's DFA; as many states as MONA's minimal DFA of the same language, empty word
    included (MONA's dummy state 0 left out); and ours is the smaller of the two empty-word choices."""
    ours = ltlf_dfa(formula, propositions)
    theirs, start = mona(formula, propositions)
    real = replace_initial(theirs, start)
    assert shortest_difference(ours, real) is None, (str(formula), shortest_difference(ours, real))
    mona_states = reachable_count(theirs, start)
    table = transition_table(ours, propositions)
    assert count_with_empty_word(table, real.outputs[start][0]) == mona_states, str(formula)
    assert ours.n_states == min(count_with_empty_word(table, v) for v in (False, True)) <= mona_states


def replace_initial(table: TransitionTable, initial: int) -> TransitionTable:
    return TransitionTable(table.propositions, table.successors, table.outputs, initial)


def test_paper_formula_matches_mona(mona):
    check_against_mona(mona, parse_formula(PAPER_TASK), ("a", "p", "tau"))
    check_against_mona(mona, parse_formula(PAPER_SECRET), ("tau",))
    theirs, start = mona(parse_formula(PAPER_TASK), ("a", "p", "tau"))
    assert reachable_count(theirs, start) == 4  # MONA: 5 states, the dummy state 0 and the 4 of the minimal DFA


def doc_formulas() -> list[str]:
    """Every formula of docs/ltlf.md and docs/model-format.md: the first column of the tables of ltlf.md, the
    formulas of its code examples (Python calls and command lines), and the "task" / "secret" fields shown."""
    ltlf = (ROOT / "docs" / "ltlf.md").read_text(encoding="utf-8")
    model_format = (ROOT / "docs" / "model-format.md").read_text(encoding="utf-8")
    found = re.findall(r"^\| `([^`]+)` \|", ltlf, re.M)
    found += re.findall(r'(?:ltlf_dfa|satisfies|task_secret_dfa)\("([^"]+)"', ltlf)
    found += re.findall(r'(?:dfa|--task|--secret) "([^"]+)"', ltlf) + re.findall(r"--secret (\w+)", ltlf)
    found += [f for f in re.findall(r'"(?:task|secret)": "([^"]+)"', model_format)]
    return list(dict.fromkeys(found))


def test_docs_list_formulas():
    formulas_shown = doc_formulas()
    assert PAPER_TASK in formulas_shown and "X F g" in formulas_shown and "F goal" in formulas_shown
    assert len(formulas_shown) >= 20


@pytest.mark.parametrize("formula", doc_formulas())
def test_doc_formulas_match_mona(mona, formula):
    parsed = parse_formula(formula)
    check_against_mona(mona, parsed, tuple(sorted(parsed.propositions)))


def test_doc_state_counts_are_the_translators():
    """The 'states' column of docs/ltlf.md is what ltlf_dfa builds."""
    text = (ROOT / "docs" / "ltlf.md").read_text(encoding="utf-8")
    rows = re.findall(r"^\| `([^`]+)` \| (\d+) \|", text, re.M)
    assert rows
    for formula, count in rows:
        assert ltlf_dfa(formula).n_states == int(count), formula


def test_generated_formulas_match_mona(mona):
    """>= 500 distinct generated formulas over 2 or 3 propositions (hypothesis, derandomised)."""
    seen: set[str] = set()

    @settings(max_examples=800)
    @given(
        st.sampled_from([("a", "b"), ("a", "b", "c")]).flatmap(lambda props: st.tuples(st.just(props), formulas(props)))
    )
    def check(case):
        propositions, formula = case
        key = f"{propositions} {formula}"
        if key not in seen:  # hypothesis draws some formulas more than once; each passing one is checked once
            check_against_mona(mona, formula, propositions)
            seen.add(key)

    check()
    assert len(seen) >= 500


# --------------------------------------------------------------------------------------- model files and the CLI


def worked_example() -> dict:
    """The worked example of docs/model-format.md (its first ```json block), hand-built automaton included."""
    import json

    text = (ROOT / "docs" / "model-format.md").read_text(encoding="utf-8")
    return json.loads(re.search(r"```json\n(.*?)\n```", text, re.S).group(1))


def with_formulas(data: dict, **fields) -> dict:
    data = {k: v for k, v in data.items() if k != "automaton"}
    data.update(fields)
    return data


def test_model_file_with_formulas_gives_the_hand_built_automaton():
    """The worked example's five-state DFA is 'X F g' (goal after the first position) x 'tau' (type at the first)."""
    from exact.io import model_file as io

    hand = io.problem_from_dict(worked_example())
    spec = io.parse_model(with_formulas(worked_example(), task="X F g", secret="tau"))
    assert (spec.task, spec.secret) == ("X F g", "tau") and spec.automaton.states == spec.dfa.states
    assert spec.dfa.n_states == hand.dfa.n_states == 5
    assert shortest_difference(spec.dfa, hand.dfa, compare=("final", "secret")) is None
    problem = spec.problem()
    controller = hand.controller()
    ours, theirs = (
        evaluate(
            pr.product.with_convention(hand.convention),
            controller,
            controller.zero_parameters(),
            hand.horizon,
            engine="tree",
        )
        for pr in (problem, hand)
    )
    assert (ours.entropy_bits, ours.success_probability) == (theirs.entropy_bits, theirs.success_probability)
    # written back, the file holds the translated automaton, which reads back to the same DFA
    again = io.problem_from_dict(io.problem_to_dict(problem.model, problem.dfa, name="again"))
    assert shortest_difference(again.dfa, problem.dfa, compare=("final", "secret")) is None


@pytest.mark.parametrize(
    "fields, message",
    [
        (
            {"automaton": {}, "task": "F g"},
            "m.json: task: the DFA is given twice: use either 'automaton' or the LTLf "
            "formulas 'task' (and 'secret'), not both",
        ),
        (
            {"secret": "tau"},
            "m.json: automaton: required field is missing (or give the task as an LTLf formula in 'task'",
        ),
        (
            {"task": "F (g"},
            "m.json: task: formula 'F (g': expected ')' or a binary operator at position 4, found the end",
        ),
        (
            {"task": "F g", "secret": "F x"},
            "m.json: secret: formula 'F x': unknown proposition 'x' at position 2 (the propositions are: tau, g)",
        ),
        ({"task": ["F g"]}, "m.json: task: must be a string, not an array"),
    ],
)
def test_model_file_formula_errors(fields, message):
    from exact.errors import InvalidModelFile
    from exact.io import model_file as io

    data = with_formulas(worked_example(), **fields)
    if "automaton" in fields:
        data["automaton"] = worked_example()["automaton"]
    with pytest.raises(InvalidModelFile) as info:
        io.problem_from_dict(data, source="m.json")
    assert str(info.value).startswith(message)


def test_cli_dfa_prints_states_guards_and_sets(capsys):
    from exact.cli import main

    assert main(["dfa", PAPER_TASK, "--secret", PAPER_SECRET]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[:6] == [
        f"task         {PAPER_TASK}",
        "secret       tau",
        "AP           a, p, tau",
        "states       5: q0, q1, q2, q3, q4 (initial q0)",
        "F            q2, q4   (the task holds)",
        "F_sec        q3, q4   (the secret holds)",
    ]
    assert "  q0 -> q4  on  p & tau" in out and "  q2 -> q2  on  true" in out and len(out) == 7 + 10


def test_cli_dfa_dot_and_json(capsys):
    import json

    from exact.cli import main

    assert main(["dfa", PAPER_TASK, "--secret", PAPER_SECRET, "--dot"]) == 0
    dot = capsys.readouterr().out
    assert dot.startswith('digraph "DFA" {') and dot.rstrip().endswith("}")
    assert '"q4" [shape=doublecircle, style=filled' in dot and '"q1" [shape=circle];' in dot
    assert '"q0" -> "q1" [label="!a & !tau"];' in dot and '__start -> "q0";' in dot
    assert main(["dfa", PAPER_TASK, "--secret", PAPER_SECRET, "--json"]) == 0
    automaton = json.loads(capsys.readouterr().out)
    dfa = DFA(
        states=automaton["states"],
        initial=automaton["initial"],
        final=automaton["final"],
        secret=automaton["secret"],
        propositions=PROPOSITIONS,
        transitions={q: [(e["guard"], e["to"]) for e in edges] for q, edges in automaton["transitions"].items()},
    )
    assert shortest_difference(dfa, task_dfa(), compare=("final", "secret")) is None


def test_cli_evaluate_with_task_and_secret_equals_the_builtin_example(capsys):
    import json

    from exact.cli import main

    assert main(["evaluate", "--task", PAPER_TASK, "--secret", PAPER_SECRET, "--horizon", "3", "--json"]) == 0
    ours = json.loads(capsys.readouterr().out)
    assert main(["evaluate", "--horizon", "3", "--json"]) == 0
    builtin = json.loads(capsys.readouterr().out)
    assert ours["product_states"] == builtin["product_states"] == 59
    assert abs(ours["entropy_bits"] - builtin["entropy_bits"]) <= 1e-12
    assert abs(ours["success_probability"] - builtin["success_probability"]) <= 1e-12
    assert ours["problem"] == f"uav-ground-robot/overlapping/paper [task {PAPER_TASK}, secret tau]"


@pytest.mark.parametrize(
    "argv, message",
    [
        (["evaluate", "--semantics", "authors-code", "--task", "F a"], "--task needs --semantics paper"),
        (["evaluate", "--secret", "tau"], "--secret needs --task"),
        (
            ["evaluate", "--task", "F q"],
            "formula 'F q': unknown proposition 'q' at position 2 (the propositions are: a, p, tau)",
        ),
        (["dfa", "F (a"], "formula 'F (a': expected ')' or a binary operator at position 4"),
        (["dfa", "F x", "--propositions", "a, b"], "unknown proposition 'x'"),
    ],
)
def test_cli_formula_errors(capsys, argv, message):
    from exact.cli import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_task_formula_keeps_a_model_files_convention(tmp_path, capsys):
    """--task rebuilds the product from the model file's labeled POMDP; the file says transition-last, and the
    rebuilt product must stay transition-last (T decisions, not T + 1): the same numbers as the file's own
    product evaluated under that convention with the same DFA."""
    import json

    from exact.cli import main
    from exact.io import model_file as io

    example = load_example("uav-ground-robot")
    path = io.dump_problem(tmp_path / "tl.json", example.model, example.dfa, name="tl", convention="transition-last")
    assert (
        main(
            [
                "evaluate",
                "--model",
                str(path),
                "--task",
                PAPER_TASK,
                "--secret",
                PAPER_SECRET,
                "--horizon",
                "3",
                "--json",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert out["convention"] == "transition-last"
    problem = io.load_problem(path)
    dfa = task_secret_dfa(PAPER_TASK, PAPER_SECRET, problem.model.propositions)
    product = build_product(problem.model, dfa, convention="transition-last")
    c = problem.controller()
    want = evaluate(product, c, c.zero_parameters(), 3, engine="tree")
    assert out["sequences"] == want.sequences and out["entropy_bits"] == pytest.approx(want.entropy_bits, abs=1e-14)


# ----------------------------------------------------------------------------------------------------- hangs


def test_seven_eventualities_finish_with_their_128_states():
    """F p0 & ... & F p6 takes > 15 s with one SAT call per pair of guards; its minimal DFA has one state
    per subset of the propositions already seen, 2^7 = 128 (by hand). The translation is bounded by its work
    budget (exact.logic.ltlf.translate.MAX_WORK: over it, it is refused), so a return to the costly algorithm fails this
    test instead of slowing it; its speed is benchmarks/ltlf_translation.py's to measure, not a timed assertion."""
    dfa = ltlf_dfa(" & ".join(f"F p{i}" for i in range(7)))
    assert dfa.n_states == 128 and len(dfa.final) == 1


def test_equivalence_chains_do_not_double_per_operator():
    """'a <-> ' * 19 + 'a' takes 16 s when NNF duplicates both sides of each <->. Left-associated, the chain
    of 20 a's is ((a <-> a) <-> a) ...: a <-> a is true, true <-> a is a, a <-> a is true, ...: 20 a's give true.
    It takes about a thousand work units; duplicating both sides of each <-> would need 2^19, so a budget of 2,000
    (monkeypatched MAX_WORK) catches that regression deterministically, without timing."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(translate_module, "MAX_WORK", 2_000)
        dfa = ltlf_dfa("a <-> " * 19 + "a")
    assert dfa.n_states == 1 and dfa.final == frozenset({"q0"})
    assert ltlf_dfa("a <-> " * 20 + "a").n_states == 3  # 21 a's: the formula a (initial, accepting, sink)


@pytest.mark.parametrize(
    "formula",
    [
        " U ".join(f"p{i}" for i in range(10)),
        " & ".join(f"G F p{i}" for i in range(10)),
        " <-> ".join(f"p{i}" for i in range(12)),
    ],
)
def test_costly_translations_are_refused_with_their_estimate(formula):
    """A chain such as p0 U p1 U ... U p9 would run for many seconds. Translations over the work budget are refused,
    naming what was explored or estimated: the refusal is bounded by the work budget
    (exact.logic.ltlf.translate.MAX_WORK), not timed."""
    with pytest.raises(InvalidFormula, match=r"its translation would take too long: ") as refused:
        ltlf_dfa(formula)
    message = str(refused.value)
    assert "work units" in message and re.search(r"2\^1[02] = [0-9,]+ letters", message)


def test_task_and_secret_over_too_many_propositions_together_are_refused():
    task = " | ".join(f"a{i}" for i in range(7))
    secret = " | ".join(f"b{i}" for i in range(7))
    with pytest.raises(InvalidFormula, match="use 14 propositions together; .* at most 12"):
        task_secret_dfa(task, secret)
