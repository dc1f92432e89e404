"""DFA over 2^AP (paper, Definition 2): guard syntax and semantics, completeness/determinism checks, run on words."""

import itertools

import pytest

from exact.automaton import DFA, label_set_guard, parse_guard
from exact.errors import InvalidAutomaton
from exact.examples.uav_ground_robot import task_dfa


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
        DFA(states=("q0",), initial="q0", transitions={"q0": [("x | !x", "q0")]}, final=(), secret=(),
            propositions=("p",))


def two_state(transitions, **kw):
    args = dict(states=("q0", "q1"), initial="q0", transitions=transitions, final={"q1"}, secret=(),
                propositions=("p", "q"))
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
        DFA(states=("q",), initial="q", transitions={"q": [("x", "q"), ("x & y", "q"), ("!x", "q")]}, final=(), secret=())
    # explicit label sets overlapping on {q}
    with pytest.raises(InvalidAutomaton, match=r"guards \"labels \[\['q'\]\]\" and 'q' overlap, e.g. on label \{q\}"):
        two_state({"q0": [([["q"]], "q1"), ("q", "q1"), ("!q", "q0")], "q1": [("true", "q1")]})


@pytest.mark.parametrize(
    "kw, message",
    [
        ({"transitions": {"q0": [("true", "q9")], "q1": [("true", "q1")]}},
         r"transition from 'q0' on 'true': unknown DFA state 'q9' \(states: q0, q1\)"),
        ({"transitions": {"q0": [("true", "q1")], "q1": [("true", "q1")], "q7": [("true", "q0")]}},
         r"transitions: unknown DFA state 'q7'"),
        ({"transitions": {"q0": [("true", "q1")]}},
         r"DFA state 'q1' has no outgoing transitions"),
        ({"transitions": {"q0": [(3, "q1")], "q1": [("true", "q1")]}},
         r"transition from 'q0' to 'q1': guard 3 is neither a formula string nor a collection of labels"),
        ({"transitions": {"q0": [(True, "q1")], "q1": [("true", "q1")]}},
         r"guard True is neither a formula string nor a collection of labels"),
        ({"transitions": {"q0": [(["p", "q"], "q1")], "q1": [("true", "q1")]}},
         r"label 'p' is a string; write each label as a collection of proposition names, e.g. \[\['p'\]\]"),
        ({"transitions": {"q0": [([3], "q1")], "q1": [("true", "q1")]}},
         r"label must be a proposition name or a collection of proposition names; got 3"),
        ({"transitions": {"q0": ["true"], "q1": [("true", "q1")]}},
         r"transitions of DFA state 'q0': 'true' is not a \(guard, target\) pair"),
        ({"transitions": {"q0": [("true", "q1", "extra")], "q1": [("true", "q1")]}},
         r"is not a \(guard, target\) pair"),
        ({"transitions": {"q0": "true", "q1": [("true", "q1")]}},
         r"transitions of DFA state 'q0' must be a list of \(guard, target\) pairs"),
        ({"transitions": [("q0", "true", "q1")]}, r"transitions must be a mapping"),
        ({"transitions": {"q0": [([["p", "x"]], "q1"), ("true", "q0")], "q1": [("true", "q1")]}},
         r"label set \['p', 'x'\] uses unknown proposition 'x' \(declared: p, q\)"),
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
    dfa = two_state({"q0": [([[], ["p"]], "q0"), ([["q"], ["p", "q"]], "q1")], "q1": [([[]], "q0"), ("!(!p & !q)", "q1")]})
    assert [dfa.step(0, lab) for lab in (set(), {"p"}, {"q"}, {"p", "q"})] == [0, 0, 1, 1]
    assert [dfa.step(1, lab) for lab in (set(), {"p"}, {"q"}, {"p", "q"})] == [0, 1, 1, 1]
    # a generator of labels and a set of frozensets are accepted too
    dfa = two_state({"q0": [(iter([frozenset(), frozenset({"p"})]), "q0"), ({frozenset({"q"}), frozenset({"p", "q"})}, "q1")],
                     "q1": [("true", "q1")]})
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
    dfa = DFA(states=("a",), initial="a",
              transitions={"a": [("z & b", "a"), ([["m"]], "a"), ("!(z & b) & !(m & !b & !z)", "a")]},
              final=(), secret=())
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
    with pytest.raises(InvalidAutomaton, match=r"letter 1 of the word, \['x'\], uses proposition 'x', which the DFA does not declare"):
        dfa.run([set(), {"x"}])
    with pytest.raises(InvalidAutomaton, match=r"a word must be a sequence of labels"):
        dfa.run("tau")
    with pytest.raises(InvalidAutomaton, match=r"letter 0 of the word: label must be a proposition name or a collection of proposition names; got 7"):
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
    with pytest.raises(InvalidAutomaton, match=r"step: label must be a proposition name or a collection of proposition names; got 5"):
        task_dfa().step(0, 5)
    assert task_dfa().step(0, "a") == task_dfa().index("q3")  # a plain string is one proposition
