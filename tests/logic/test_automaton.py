"""DFA over 2^AP (paper, Definition 3): guard syntax and semantics, completeness/determinism checks, run on words."""

import itertools

import pytest

from exact.errors import InvalidAutomaton
from exact.examples.uav_ground_robot import task_dfa
from exact.logic.dfa import DFA, label_set_guard, parse_guard


def all_labels(propositions):
    return [frozenset(c) for k in range(len(propositions) + 1) for c in itertools.combinations(propositions, k)]


def true_on(guard, propositions=("p", "q", "r")):
    """The labels on which the guard holds, decided by a one-state DFA with the guard and its negation."""
    dfa = DFA(
        states=("yes", "no"),
        initial="yes",
        transitions={"yes": [(guard, "yes"), (f"!({guard})", "no")], "no": [("true", "no")]},
        final=(),
        secret=(),
        propositions=propositions,
    )
    return {lab for lab in all_labels(propositions) if dfa.step(0, lab) == 0}


def holds(predicate, propositions=("p", "q", "r")):
    """The labels on which a Python predicate of (p, q, r) holds: the hand-written truth table."""
    return {lab for lab in all_labels(propositions) if predicate(*(x in lab for x in propositions))}


def implies(x, y):
    return (not x) or y


@pytest.mark.parametrize(
    "guard, predicate",
    [
        ("p & !q", lambda p, q, r: p and not q),
        ("~p", lambda p, q, r: not p),
        ("p | q & r", lambda p, q, r: p or (q and r)),  # & binds tighter than |
        ("!p & q", lambda p, q, r: (not p) and q),  # ! binds tighter than &
        ("!(p & q)", lambda p, q, r: not (p and q)),
        ("p -> q", lambda p, q, r: implies(p, q)),
        # right-associative: p -> (q -> r); (p -> q) -> r differs on the empty label (True vs False)
        ("p -> q -> r", lambda p, q, r: implies(p, implies(q, r))),
        ("(p -> q) -> r", lambda p, q, r: implies(implies(p, q), r)),
        ("p <-> q", lambda p, q, r: p == q),
        ("p -> q <-> r", lambda p, q, r: implies(p, q) == r),  # <-> binds loosest
        ("p | q <-> q | p", lambda p, q, r: True),
        ("true", lambda p, q, r: True),
        ("false", lambda p, q, r: False),
        ("p & true | false", lambda p, q, r: p),
        ("  ( p&q )|r ", lambda p, q, r: (p and q) or r),
    ],
)
def test_guard_semantics(guard, predicate):
    assert true_on(guard) == holds(predicate)


def test_right_associativity_witness():
    # on the empty label p -> (q -> r) is true and (p -> q) -> r is false: the two parses differ there
    assert frozenset() in true_on("p -> q -> r")
    assert frozenset() not in true_on("(p -> q) -> r")


@pytest.mark.parametrize(
    "guard, message",
    [
        ("p & & q", r"guard 'p & & q': expected a proposition, 'true', 'false', '!' or '\(' at position 4, found '&'"),
        ("(p", r"guard '\(p': expected '\)' at position 2, found '<end>'"),
        ("p $ q", r"guard 'p \$ q': unexpected character '\$' at position 2"),
        ("p - q", r"unexpected character '-' at position 2"),
        ("p q", r"expected an operator or the end of the guard at position 2, found 'q'"),
        ("p &", r"expected a proposition.* at position 3, found '<end>'"),
        ("", r"expected a proposition.* at position 0, found '<end>'"),
        ("p)", r"expected an operator or the end of the guard at position 1, found '\)'"),
    ],
)
def test_guard_syntax_errors_give_the_position(guard, message):
    with pytest.raises(InvalidAutomaton, match=message):
        parse_guard(guard)


def test_unknown_proposition_in_a_guard():
    with pytest.raises(InvalidAutomaton, match=r"guard 'p & x': unknown proposition 'x' \(declared: p, q\)"):
        parse_guard("p & x", ("p", "q"))
    with pytest.raises(InvalidAutomaton, match=r"unknown proposition 'x'"):
        DFA(
            states=("q0",),
            initial="q0",
            transitions={"q0": [("x | !x", "q0")]},
            final=(),
            secret=(),
            propositions=("p",),
        )


def two_state(transitions, **kw):
    args = dict(
        states=("q0", "q1"), initial="q0", transitions=transitions, final={"q1"}, secret=(), propositions=("p", "q")
    )
    args.update(kw)
    return DFA(**args)


def test_incomplete_state_names_a_witness_label():
    # q0's guards cover p & q and !p; the only label left is {p} (p true, q false)
    with pytest.raises(InvalidAutomaton, match=r"DFA state 'q0' is not complete: no guard covers label \{p\}$"):
        two_state({"q0": [("p & q", "q1"), ("!p", "q0")], "q1": [("true", "q1")]})
    # q1 covers only q: the missing labels are those with q false; the witness must be one of them
    with pytest.raises(InvalidAutomaton, match=r"DFA state 'q1' is not complete: no guard covers label \{(p)?\}$"):
        two_state({"q0": [("true", "q1")], "q1": [("q", "q1")]})


def test_overlapping_guards_name_both_guards_and_a_witness():
    # p and p | q overlap exactly where p holds: the witness is {p} or {p, q}, and both guards hold on it
    with pytest.raises(
        InvalidAutomaton,
        match=r"DFA state 'q0' is not deterministic: guards 'p' and 'p \| q' overlap, e.g. on label \{p(, q)?\}$",
    ) as info:
        two_state({"q0": [("!p & !q", "q0"), ("p", "q1"), ("p | q", "q0")], "q1": [("true", "q1")]})
    witness = frozenset(info.value.args[0].split("{")[1].rstrip("}").split(", "))
    assert witness in true_on("p", ("p", "q")) & true_on("p | q", ("p", "q"))
    # three-way: only the first overlapping pair is reported; x & y overlaps with x exactly on {x, y}
    with pytest.raises(InvalidAutomaton, match=r"guards 'x' and 'x & y' overlap, e.g. on label \{x, y\}$"):
        DFA(
            states=("q",),
            initial="q",
            transitions={"q": [("x", "q"), ("x & y", "q"), ("!x", "q")]},
            final=(),
            secret=(),
        )
    # explicit label sets overlapping on {q}
    with pytest.raises(InvalidAutomaton, match=r"guards \"labels \[\['q'\]\]\" and 'q' overlap, e.g. on label \{q\}"):
        two_state({"q0": [([["q"]], "q1"), ("q", "q1"), ("!q", "q0")], "q1": [("true", "q1")]})


@pytest.mark.parametrize(
    "kw, message",
    [
        (
            {"transitions": {"q0": [("true", "q9")], "q1": [("true", "q1")]}},
            r"transition from 'q0' on 'true': unknown DFA state 'q9' \(states: q0, q1\)",
        ),
        (
            {"transitions": {"q0": [("true", "q1")], "q1": [("true", "q1")], "q7": [("true", "q0")]}},
            r"transitions: unknown DFA state 'q7'",
        ),
        ({"transitions": {"q0": [("true", "q1")]}}, r"DFA state 'q1' has no outgoing transitions"),
        (
            {"transitions": {"q0": [(3, "q1")], "q1": [("true", "q1")]}},
            r"transition from 'q0' to 'q1': guard 3 is neither a formula string nor a collection of labels",
        ),
        (
            {"transitions": {"q0": [(True, "q1")], "q1": [("true", "q1")]}},
            r"guard True is neither a formula string nor a collection of labels",
        ),
        (
            {"transitions": {"q0": [(["p", "q"], "q1")], "q1": [("true", "q1")]}},
            r"label 'p' is a string; write each label as a collection of proposition names, e.g. \[\['p'\]\]",
        ),
        (
            {"transitions": {"q0": [([3], "q1")], "q1": [("true", "q1")]}},
            r"label must be a proposition name or a collection of proposition names; got 3",
        ),
        (
            {"transitions": {"q0": ["true"], "q1": [("true", "q1")]}},
            r"transitions of DFA state 'q0': 'true' is not a \(guard, target\) pair",
        ),
        (
            {"transitions": {"q0": [("true", "q1", "extra")], "q1": [("true", "q1")]}},
            r"is not a \(guard, target\) pair",
        ),
        (
            {"transitions": {"q0": "true", "q1": [("true", "q1")]}},
            r"transitions of DFA state 'q0' must be a list of \(guard, target\) pairs",
        ),
        ({"transitions": [("q0", "true", "q1")]}, r"transitions must be a mapping"),
        (
            {"transitions": {"q0": [([["p", "x"]], "q1"), ("true", "q0")], "q1": [("true", "q1")]}},
            r"label set \['p', 'x'\] uses unknown proposition 'x' \(declared: p, q\)",
        ),
        ({"initial": "q5"}, r"initial state: unknown DFA state 'q5'"),
        ({"final": {"q1", "q3"}}, r"final set F: unknown DFA state 'q3'"),
        ({"final": "q3"}, r"final set F: unknown DFA state 'q3'"),
        ({"final": 1}, r"final set F must be a state name or a collection of state names; got 1"),
        ({"secret": ["qx"]}, r"secret set F_sec: unknown DFA state 'qx'"),
        ({"states": ("q0", "q0")}, r"DFA state name 'q0' is declared twice"),
        ({"states": ()}, r"at least one DFA state is needed"),
        ({"states": "q0"}, r"DFA state names must be a sequence of names, not the single string 'q0'"),
        ({"propositions": "pq"}, r"DFA proposition names must be a sequence of names, not the single string 'pq'"),
        ({"propositions": ("p", "q", "p")}, r"DFA proposition name 'p' is declared twice"),
    ],
)
def test_malformed_dfa_is_named(kw, message):
    args = {"transitions": {"q0": [("p", "q1"), ("!p", "q0")], "q1": [("true", "q1")]}}
    args.update(kw)
    with pytest.raises(InvalidAutomaton, match=message):
        two_state(**args)


def test_final_and_secret_as_a_single_name():
    dfa = two_state({"q0": [("p", "q1"), ("!p", "q0")], "q1": [("true", "q1")]}, final="q1", secret="q0")
    assert dfa.final == frozenset({"q1"}) and dfa.secret == frozenset({"q0"})


def test_explicit_label_set_guards():
    # q0 stays on {} and {p}, moves to q1 on {q} and {p, q}: i.e. the guard q, given by its labels
    dfa = two_state(
        {"q0": [([[], ["p"]], "q0"), ([["q"], ["p", "q"]], "q1")], "q1": [([[]], "q0"), ("!(!p & !q)", "q1")]}
    )
    assert [dfa.step(0, lab) for lab in (set(), {"p"}, {"q"}, {"p", "q"})] == [0, 0, 1, 1]
    assert [dfa.step(1, lab) for lab in (set(), {"p"}, {"q"}, {"p", "q"})] == [0, 1, 1, 1]
    # a generator of labels and a set of frozensets are accepted too
    dfa = two_state(
        {
            "q0": [(iter([frozenset(), frozenset({"p"})]), "q0"), ({frozenset({"q"}), frozenset({"p", "q"})}, "q1")],
            "q1": [("true", "q1")],
        }
    )
    assert dfa.step(0, {"q"}) == 1
    # an empty label set is the guard false: it may stand beside a complete set of guards
    dfa = two_state({"q0": [([], "q1"), ("true", "q0")], "q1": [("true", "q1")]})
    assert dfa.step(0, {"p", "q"}) == 0
    # label_set_guard([[], ['p', 'q']]) is true on exactly the labels {} and {p, q} (of the four over p, q)
    expr = label_set_guard([[], ["p", "q"]], ("p", "q"))
    p, q = sorted(expr.free_symbols, key=str)
    truth = {lab: bool(expr.xreplace({p: "p" in lab, q: "q" in lab})) for lab in all_labels(("p", "q"))}
    assert {lab for lab, v in truth.items() if v} == {frozenset(), frozenset({"p", "q"})}


def test_propositions_are_inferred_from_guards_in_sorted_order():
    # the label set [['m']] is the single label {m}: m & !b & !z; the third guard is the rest
    dfa = DFA(
        states=("a",),
        initial="a",
        transitions={"a": [("z & b", "a"), ([["m"]], "a"), ("!(z & b) & !(m & !b & !z)", "a")]},
        final=(),
        secret=(),
    )
    assert dfa.propositions == ("b", "m", "z")


def test_run_on_words_of_the_paper_dfa():
    dfa = task_dfa()
    q = {name: dfa.index(name) for name in dfa.states}
    # Fig. 2 by hand: q0 -{}-> q1 (not a, not tau) -{a}-> q3
    assert dfa.run([set(), {"a"}]) == q["q3"]
    # q0 -{tau}-> q2 -{tau}-> q2 -{p, tau}-> q4 -{}-> q4
    assert dfa.run([{"tau"}, {"tau"}, {"p", "tau"}, set()]) == q["q4"]
    assert dfa.run([{"a"}]) == q["q3"]  # a & !tau
    assert dfa.run([{"p", "tau"}]) == q["q4"]  # p & tau
    assert dfa.run([{"a", "p"}, set()]) == q["q3"]  # a & !tau, then absorbing
    assert dfa.run([{"p"}, {"p"}, {"p", "tau"}]) == q["q1"]  # q1 waits for a; p and tau are irrelevant there
    assert dfa.run([]) == q["q0"]  # the empty word: iota
    assert dfa.run(["tau", ["p", "tau"]]) == q["q4"]  # a plain-string letter is one proposition
    assert dfa.final == frozenset({"q3", "q4"}) and dfa.secret == frozenset({"q2", "q4"})


def test_run_rejects_letters_outside_ap_but_step_ignores_them():
    dfa = task_dfa()
    with pytest.raises(
        InvalidAutomaton, match=r"letter 1 of the word, \['x'\], uses proposition 'x', which the DFA does not declare"
    ):
        dfa.run([set(), {"x"}])
    with pytest.raises(InvalidAutomaton, match=r"a word must be a sequence of labels"):
        dfa.run("tau")
    with pytest.raises(
        InvalidAutomaton,
        match=r"letter 0 of the word: label must be a proposition name or a collection of proposition names; got 7",
    ):
        dfa.run([7])
    # step is what the product uses: the model's labels may carry propositions the DFA does not read
    assert dfa.step(dfa.index("q0"), {"x", "a"}) == dfa.index("q3")
    with pytest.raises(InvalidAutomaton, match=r"step: 9 is not a DFA state index \(0..4\)"):
        dfa.step(9, set())
    with pytest.raises(InvalidAutomaton, match=r"unknown DFA state 'q9' \(states: q0, q1, q2, q3, q4\)"):
        dfa.index("q9")


def test_the_paper_dfa_matches_fig_2_on_every_label():
    dfa = task_dfa()

    def fig2(q, lab):  # the table of the spec, section 4
        a, p, tau = "a" in lab, "p" in lab, "tau" in lab
        if q == "q0":
            return "q1" if not a and not tau else "q2" if not p and tau else "q3" if a and not tau else "q4"
        if q == "q1":
            return "q3" if a else "q1"
        if q == "q2":
            return "q4" if p else "q2"
        return q

    for q in dfa.states:
        for lab in all_labels(("a", "p", "tau")):
            assert dfa.states[dfa.step(dfa.index(q), lab)] == fig2(q, lab), (q, lab)


def test_step_rejects_a_non_collection_label():
    with pytest.raises(
        InvalidAutomaton, match=r"step: label must be a proposition name or a collection of proposition names; got 5"
    ):
        task_dfa().step(0, 5)
    assert task_dfa().step(0, "a") == task_dfa().index("q3")  # a plain string is one proposition


# ------------------------------------------------------------------------------------------ explicit tables
# minimisation, products of DFAs, language comparison, guards and dot output (exact.logic.dfa); each is
# checked against brute force over words (runs of the DFAs themselves) or a hand-written answer.

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from exact.logic.dfa import to_dot  # noqa: E402
from exact.logic.dfa_tables import (  # noqa: E402
    TransitionTable,
    dfa_from_table,
    guard_text,
    minimal_table,
    minimize,
    product_dfa,
    shortest_difference,
    transition_table,
)
from exact.testing.strategies import dfas  # noqa: E402

AP2 = ("p", "q")


def outputs_after(dfa, word):
    q = dfa.states[dfa.run(word)]
    return (q in dfa.final, q in dfa.secret)


def words_up_to(n, propositions=AP2, *, min_length=0):
    alphabet = all_labels(propositions)
    for length in range(min_length, n + 1):
        yield from itertools.product(alphabet, repeat=length)


@settings(max_examples=60)
@given(dfas(AP2, max_states=5), st.booleans())
def test_minimize_keeps_f_and_f_sec_after_every_word(dfa, ignore_empty_word):
    small = minimize(dfa, ignore_empty_word=ignore_empty_word)
    assert small.n_states <= dfa.n_states and small.propositions == dfa.propositions
    for word in words_up_to(4, min_length=1 if ignore_empty_word else 0):  # 5 states: words up to 4 tell them apart
        assert outputs_after(small, word) == outputs_after(dfa, word), word
    assert minimize(small, ignore_empty_word=ignore_empty_word).n_states == small.n_states


def test_minimize_by_hand():
    """Two accepting sinks merge; a rejecting iota that nothing re-enters merges with the sink once the empty word
    is free (the DFA of 'non-empty words' has 2 states, 1 when the empty word does not count)."""
    dfa = DFA(
        states=("i", "s1", "s2"),
        initial="i",
        final={"s1", "s2"},
        secret=(),
        propositions=("p",),
        transitions={"i": [("p", "s1"), ("!p", "s2")], "s1": [("true", "s2")], "s2": [("true", "s1")]},
    )
    assert minimize(dfa).n_states == 2
    assert minimize(dfa, ignore_empty_word=True).n_states == 1
    re_entered = DFA(
        states=("i", "s"),
        initial="i",
        final={"s"},
        secret=(),
        propositions=("p",),
        transitions={"i": [("p", "s"), ("!p", "i")], "s": [("true", "s")]},
    )  # F p: iota is "waiting"
    assert minimize(re_entered, ignore_empty_word=True).n_states == 2


@settings(max_examples=60)
@given(dfas(AP2, max_states=3), dfas(("q", "r"), max_states=3))
def test_product_dfa_reads_f_of_the_task_and_f_of_the_secret(task, secret):
    joint = product_dfa(task, secret)
    assert joint.propositions == ("p", "q", "r")
    for word in words_up_to(3, ("p", "q", "r"), min_length=1):
        task_word = [label - {"r"} for label in word]
        secret_word = [label - {"p"} for label in word]
        q, r = task.states[task.run(task_word)], secret.states[secret.run(secret_word)]
        assert outputs_after(joint, word) == (q in task.final, r in secret.final), word


@settings(max_examples=60)
@given(
    dfas(AP2, max_states=3), dfas(AP2, max_states=2), st.sampled_from([("final",), ("secret",), ("final", "secret")])
)
def test_shortest_difference_is_the_first_differing_word(first, second, compare):
    """Against all words by length: a first difference lies within 6 letters (at most 3 x 2 pairs of states)."""
    picks = [("final", "secret").index(c) for c in compare]

    def seen(dfa, q):
        return [(dfa.states[q] in dfa.final, dfa.states[q] in dfa.secret)[j] for j in picks]

    level = [((), first.index(first.initial), second.index(second.initial))]
    differing = []
    for _ in range(6):
        level = [(w + (lab,), first.step(q, lab), second.step(r, lab)) for w, q, r in level for lab in all_labels(AP2)]
        differing += [w for w, q, r in level if seen(first, q) != seen(second, r)]
    found = shortest_difference(first, second, compare=compare)
    if found is None:
        assert not differing
    else:
        assert found in differing and len(found) == len(differing[0])


def test_shortest_difference_by_hand():
    """F p and G p first differ on two letters: each one-letter word is in both ({p}) or in neither ({}); ({}, {p})
    is in F p and not in G p, and comes first (letters in the order {}, {p})."""
    f_p = DFA(
        states=("w", "d"),
        initial="w",
        final={"d"},
        secret=(),
        propositions=("p",),
        transitions={"w": [("p", "d"), ("!p", "w")], "d": [("true", "d")]},
    )
    g_p = DFA(
        states=("ok", "x"),
        initial="ok",
        final={"ok"},
        secret=(),
        propositions=("p",),
        transitions={"ok": [("p", "ok"), ("!p", "x")], "x": [("true", "x")]},
    )
    assert shortest_difference(f_p, g_p) == (frozenset(), frozenset({"p"}))
    assert shortest_difference(f_p, g_p, include_empty_word=True) == ()  # iota: rejecting vs accepting
    assert shortest_difference(f_p, f_p) is None
    with pytest.raises(InvalidAutomaton, match="compare must name 'final' and/or 'secret'"):
        shortest_difference(f_p, g_p, compare=("accepting",))


@pytest.mark.parametrize(
    "labels, text",
    [
        ([{"p"}], "p & !q"),
        ([{"p"}, {"p", "q"}], "p"),
        ([set(), {"p"}, {"q"}, {"p", "q"}], "true"),
        ([], "false"),
        ([set(), {"p", "q"}], "!p & !q | p & q"),
        ([set(), {"p"}, {"q"}], "!p | !q"),
    ],
)
def test_guard_text_by_hand(labels, text):
    assert guard_text([frozenset(x) for x in labels], AP2) == text
    if text != "false":
        assert true_on(text, AP2) == {frozenset(x) for x in labels}


@settings(max_examples=40)
@given(dfas(AP2, max_states=4))
def test_dfa_from_table_round_trip(dfa):
    table = transition_table(dfa, AP2)
    again = transition_table(dfa_from_table(table), AP2)
    assert again == TransitionTable(AP2, table.successors, table.outputs, table.initial)
    assert minimal_table(table).outputs[0] == table.outputs[table.initial]


def test_to_dot_by_hand():
    dfa = DFA(
        states=("w", "d"),
        initial="w",
        final={"d"},
        secret={"d"},
        propositions=("p",),
        transitions={"w": [("p", "d"), ("!p", "w")], "d": [("true", "d")]},
    )
    assert to_dot(dfa, name="F p") == "\n".join(
        [
            'digraph "F p" {',
            "  rankdir=LR;",
            '  __start [shape=point, label=""];',
            '  "w" [shape=circle];',
            '  "d" [shape=doublecircle, style=filled, fillcolor="#f4c7c3"];',
            '  __start -> "w";',
            '  "w" -> "d" [label="p"];',
            '  "w" -> "w" [label="!p"];',
            '  "d" -> "d" [label="true"];',
            "}",
            "",
        ]
    )


# ---------------------------------------------------------------------------------------------------- limits


@pytest.mark.parametrize("guard", ["(" * 165 + "a" + ")" * 165, " & ".join(["a"] * 990), " | ".join(["a"] * 990)])
def test_guards_nested_in_parentheses_or_long_chains_parse(guard):
    """165 parentheses parse (the parser is iterative), and a chain of & (or |) is one n-ary level."""
    dfa = DFA(states=("q",), initial="q", transitions={"q": [(guard, "q"), (f"!({guard})", "q")]}, final=(), secret=())
    assert dfa.step(0, {"a"}) == 0 and dfa.propositions == ("a",)
    assert parse_guard(guard) == parse_guard("a")  # sympy folds a & a & ... to a


@pytest.mark.parametrize("guard", ["!" * 990 + "a", "a -> " * 990 + "a", "a <-> " * 101 + "a"])
def test_guards_nested_too_deep_are_refused_with_the_limit(guard):
    with pytest.raises(InvalidAutomaton, match=r"guard '.*\.\.\..*': nests deeper than 100 levels"):
        parse_guard(guard)


def test_sixteen_term_equivalence_guard_is_checked_on_its_truth_table():
    """A 16-term <-> guard is decided on its 2^16 letters, not by sympy's SAT check (which hangs on it). The chain
    p0 <-> ... <-> p15 (left-associated) holds iff an even number of the 16 propositions is false. (A return to
    the SAT check would show as a hang of the suite; no timed assertion here.)"""
    props = [f"p{i}" for i in range(16)]
    guard = " <-> ".join(props)
    dfa = DFA(
        states=("even", "odd"),
        initial="even",
        transitions={"even": [(guard, "even"), (f"!({guard})", "odd")], "odd": [("true", "odd")]},
        final=(),
        secret=(),
    )
    for label in (set(), {"p0"}, {"p0", "p1"}, set(props), set(props[1:])):
        assert dfa.step(0, label) == (0 if (16 - len(label)) % 2 == 0 else 1)
    with pytest.raises(InvalidAutomaton, match=r"DFA state 'even' is not complete: no guard covers label \{\}"):
        DFA(states=("even",), initial="even", transitions={"even": [(f"!({guard})", "even")]}, final=(), secret=())
