"""Product POMDP (paper, Definition 4): q0 = delta(iota, L(s0)), q' = delta(q, L(s')), reachable part only."""

from collections import deque

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from exact.errors import InvalidArgument, InvalidModel
from exact.examples.uav_ground_robot import labeled_pomdp, task_dfa
from exact.logic.dfa import DFA
from exact.model.pomdp import LabeledPOMDP
from exact.model.product import ProductPOMDP, build_product
from exact.testing.strategies import dfas, rational_labeled_pomdps


def tiny_model(propositions=("p",)):
    """Three states, labels L(s0) = {}, L(s1) = {p}, L(s2) = {}; mu_0 = (1/2, 1/2, 0).

    x: s0 -> s1 or s2 (1/2 each), s1 -> s0, s2 -> s2.   y: s0 -> s0, s1 -> s2, s2 -> s0.
    """
    x = [[0, 0.5, 0.5], [1, 0, 0], [0, 0, 1]]
    y = [[1, 0, 0], [0, 0, 1], [1, 0, 0]]
    emission = np.array(
        [
            [[1, 0], [0, 1], [0.5, 0.5]],  # x: s0 -> o0, s1 -> o1, s2 uniform
            [[0.5, 0.5], [1, 0], [0.5, 0.5]],  # y: s1 -> o0
        ]
    )
    return LabeledPOMDP(
        states=("s0", "s1", "s2"),
        actions=("x", "y"),
        observations=("o0", "o1"),
        transition=np.array([x, y], dtype=float),
        emission=emission,
        initial=[0.5, 0.5, 0],
        propositions=propositions,
        labels=(set(), {"p"}, set()),
    )


def counter_dfa():
    """Counts p up to two: q0 -p-> q1 -p-> q2 (absorbing); F = {q2}, F_sec = {q1}."""
    return DFA(
        states=("q0", "q1", "q2"),
        initial="q0",
        transitions={"q0": [("p", "q1"), ("!p", "q0")], "q1": [("p", "q2"), ("!p", "q1")], "q2": [("true", "q2")]},
        final={"q2"},
        secret={"q1"},
    )


def test_tiny_product_derived_by_hand():
    product = build_product(tiny_model(), counter_dfa())
    # By hand, breadth first; initial pairs read L(s0): s0 ({}) -> (s0,q0), s1 ({p}) -> (s1,q1).
    #   v0 (s0,q0): x -> s1 {p}: (s1,q1)=v1, s2: (s2,q0)=v2 (new); y -> (s0,q0)=v0
    #   v1 (s1,q1): x -> s0: (s0,q1)=v3 (new);                  y -> s2: (s2,q1)=v4 (new)
    #   v2 (s2,q0): x -> v2;                                     y -> v0
    #   v3 (s0,q1): x -> s1 {p}: (s1,q2)=v5 (new), s2: v4;       y -> v3
    #   v4 (s2,q1): x -> v4;                                     y -> v3
    #   v5 (s1,q2): x -> (s0,q2)=v6 (new);                       y -> (s2,q2)=v7 (new)
    #   v6 (s0,q2): x -> v5, v7;                                 y -> v6
    #   v7 (s2,q2): x -> v7;                                     y -> v6
    # 8 of the 9 pairs: (s1,q0) is unreachable, since entering s1 always reads p and leaves q0.
    assert product.n_states == 8
    assert product.states == ("s0|q0", "s1|q1", "s2|q0", "s0|q1", "s2|q1", "s1|q2", "s0|q2", "s2|q2")
    assert product.origin == ((0, 0), (1, 1), (2, 0), (0, 1), (2, 1), (1, 2), (0, 2), (2, 2))
    x = np.zeros((8, 8))
    x[0, 1] = x[0, 2] = 0.5
    x[1, 3] = x[2, 2] = 1
    x[3, 5] = x[3, 4] = 0.5
    x[4, 4] = x[5, 6] = 1
    x[6, 5] = x[6, 7] = 0.5
    x[7, 7] = 1
    y = np.zeros((8, 8))
    for v, v2 in [(0, 0), (1, 4), (2, 0), (3, 3), (4, 3), (5, 7), (6, 6), (7, 6)]:
        y[v, v2] = 1
    np.testing.assert_array_equal(product.dense_transition(), np.stack([x, y]))
    np.testing.assert_array_equal(product.initial, [0.5, 0.5, 0, 0, 0, 0, 0, 0])
    # F = S x {q2}: v5, v6, v7; F_sec = S x {q1}: v1, v3, v4
    np.testing.assert_array_equal(product.final, [0, 0, 0, 0, 0, 1, 1, 1])
    np.testing.assert_array_equal(product.secret, [0, 1, 0, 1, 1, 0, 0, 0])
    assert product.final.dtype == bool and product.secret.dtype == bool
    # E(o | (s, q), a) = E(o | s, a): row v is the model's row of s = origin[v][0]
    model = tiny_model()
    for v, (s, _) in enumerate(product.origin):
        np.testing.assert_array_equal(product.emission[:, v, :], model.emission[:, s, :])
    assert product.actions == ("x", "y") and product.observations == ("o0", "o1")


def test_product_ignores_model_propositions_the_dfa_does_not_read():
    # the model also declares r (never true); the DFA reads only p: the same 8 states
    model = tiny_model(propositions=("p", "r"))
    assert build_product(model, counter_dfa()).n_states == 8


def test_dfa_proposition_missing_from_the_model():
    dfa = DFA(
        states=("q0",), initial="q0", transitions={"q0": [("p | zz", "q0"), ("!p & !zz", "q0")]}, final=(), secret=()
    )
    with pytest.raises(
        InvalidModel, match=r"the DFA uses proposition 'zz', which the model does not declare \(model propositions: p\)"
    ):
        build_product(tiny_model(), dfa)
    with pytest.raises(InvalidArgument, match=r"build_product needs a DFA as its automaton; got str"):
        build_product(tiny_model(), "q0")
    with pytest.raises(InvalidArgument, match=r"build_product needs a LabeledPOMDP as its model; got dict"):
        build_product({}, counter_dfa())


def product_spec(**overrides):
    kwargs = dict(
        states=("v0", "v1"),
        actions=("a",),
        observations=("o",),
        transition=[sp.csr_array(np.array([[0.0, 1.0], [0.0, 1.0]]))],
        emission=np.ones((1, 2, 1)),
        initial=[1.0, 0.0],
        final=np.array([False, True]),
        secret=np.array([False, False]),
    )
    kwargs.update(overrides)
    return kwargs


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"transition": [np.array([[0.5, 0.0], [0.0, 1.0]])]}, r"transition row P\(\.\|v='v0', a='a'\) sums to 0\.5 "),
        ({"emission": np.array([[[1.0], [0.7]]])}, r"emission row E\(\.\|v='v1', a='a'\) sums to 0\.7 "),
        ({"initial": [0.5, 0.0]}, r"initial distribution mu_0 sums to 0\.5 "),
        ({"final": np.array([0, 1])}, r"final must be a boolean mask of shape \(2,\); got int64 \(2,\)"),
        ({"secret": np.array([True])}, r"secret must be a boolean mask of shape \(2,\); got bool \(1,\)"),
        ({"origin": ((0, 0),)}, r"origin has 1 entries; the product has 2 states"),
        ({"states": ("v0", "v0")}, r"state name 'v0' is declared twice"),
    ],
)
def test_malformed_product_is_named(overrides, message):
    with pytest.raises(InvalidModel, match=message):
        ProductPOMDP(**product_spec(**overrides))


def test_product_accepts_origin_as_any_sequence():
    product = ProductPOMDP(**product_spec(origin=np.array([[0, 0], [1, 0]])))
    assert len(product.origin) == 2
    assert ProductPOMDP(**product_spec()).origin == (None, None)


@pytest.mark.parametrize("goals, reachable", [("overlapping", 59), ("disjoint", 68)])
def test_paper_example_reachable_product_matches_an_independent_bfs(goals, reachable):
    model, dfa = labeled_pomdp(goals), task_dfa()
    # the full product S x Q: 72 * 5 = 360 states
    assert model.n_states * dfa.n_states == 360

    def decode(name):  # "g0u5t1" -> (0, 5, 1)
        return int(name[1]), int(name[3]), int(name[5])

    def label(g, u, tau):  # spec section 3, by hand: tau = adversary, a = UAV at node 2, p = same node
        return ({"tau"} if tau else set()) | ({"a"} if u == 2 else set()) | ({"p"} if g == u else set())

    def delta(q, lab):  # the DFA of Fig. 2 (checked against the spec's table in test_automaton.py)
        return dfa.states[dfa.step(dfa.index(q), lab)]

    index = {decode(name): i for i, name in enumerate(model.states)}
    dense = model.dense_transition()
    start = [((0, 5, tau), delta("q0", label(0, 5, tau))) for tau in (0, 1)]
    seen, queue = set(start), deque(start)
    while queue:
        (g, u, tau), q = queue.popleft()
        for a in range(3):
            for s2 in np.flatnonzero(dense[a, index[(g, u, tau)]] > 0):
                nxt = decode(model.states[s2])
                pair = (nxt, delta(q, label(*nxt)))
                if pair not in seen:
                    seen.add(pair)
                    queue.append(pair)

    product = build_product(model, dfa)
    got = {(decode(model.states[s]), dfa.states[q]) for s, q in product.origin}
    assert product.n_states == len(seen) < 360
    assert len(seen) == reachable  # the count the BFS above finds (pinned, so that a change to the example shows)
    assert got == seen
    # hand-derivable facts of the reachable set:
    # v_0: (g0,u5,nominal) reads {} -> q1; (g0,u5,adversary) reads {tau} -> q2 (g != u, so not p)
    assert [product.states[v] for v in np.flatnonzero(product.initial)] == ["g0u5t0|q1", "g0u5t1|q2"]
    np.testing.assert_array_equal(product.initial[product.initial > 0], [0.5, 0.5])
    # q0 is left on the first letter; the type never changes, so the nominal robot only meets q1/q3, the adversary q2/q4
    assert all(q in ({"q1", "q3"} if tau == 0 else {"q2", "q4"}) for (_, _, tau), q in got)
    # F = S x {q3, q4}, F_sec = S x {q2, q4}
    for v, (_, q) in enumerate(product.origin):
        assert product.final[v] == (dfa.states[q] in {"q3", "q4"})
        assert product.secret[v] == (dfa.states[q] in {"q2", "q4"})
    # every product row is a distribution and copies the model's row: Delta((s',q')|(s,q),a) = P(s'|s,a)
    pdense = product.dense_transition()
    for v, (s, _) in enumerate(product.origin):
        for a in range(3):
            out = {product.origin[v2][0]: pdense[a, v, v2] for v2 in np.flatnonzero(pdense[a, v])}
            assert out == {int(s2): dense[a, s, s2] for s2 in np.flatnonzero(dense[a, s])}


def test_product_state_names_that_collide_are_refused():
    """Model state 'goal|x' with DFA state 'qn' and model state 'goal' with DFA state 'x|qn' would both be the
    product state 'goal|x|qn', which is refused. The DFA moves to x|qn on p (true in 'goal') and stays in qn
    otherwise."""
    model = LabeledPOMDP(
        states=("goal|x", "goal"),
        actions=("a",),
        observations=("o",),
        transition=[[[0.5, 0.5], [0.0, 1.0]]],
        emission=[[[1.0], [1.0]]],
        initial=[1.0, 0.0],
        propositions=("p",),
        labels=((), ("p",)),
    )
    dfa = DFA(
        states=("qn", "x|qn"),
        initial="qn",
        transitions={"qn": [("p", "x|qn"), ("!p", "qn")], "x|qn": [("true", "x|qn")]},
        final=(),
        secret=(),
        propositions=("p",),
    )
    with pytest.raises(
        InvalidModel,
        match=r"model state 'goal' with DFA state 'x\|qn' and model state 'goal\|x' with "
        r"DFA state 'qn' both name the product state 'goal\|x\|qn'",
    ):
        build_product(model, dfa)


@settings(max_examples=60)
@given(st.data())
def test_build_product_carries_the_models_exact_rows(data):
    """Random models with exact rows (random fractions such as 2/7), random DFAs, sometimes an initial-state secret:
    the product's exact rows are the model's mapped through ``origin`` (Definition 4, recomputed here entry by
    entry: Delta((s2, q2) | (s, q), a) = P(s2 | s, a) with q2 = delta(q, L(s2)), E(. | (s, q), a) = E(. | s, a),
    mu_0 summed over the initial states that reach (s, q0)); every row sums to exactly 1; every float of the product
    is its Fraction rounded once."""
    model = data.draw(rational_labeled_pomdps())
    dfa = data.draw(dfas(model.propositions, max_states=3))
    initial = [s for s in range(model.n_states) if model.initial[s] > 0]
    classes = None
    if len(initial) >= 2 and data.draw(st.booleans()):
        classes = {"first": [model.states[initial[0]]], "rest": [model.states[s] for s in initial[1:]]}
    product = build_product(model, dfa, initial_classes=classes)
    exact, origin = product.exact, product.origin
    index = {name: v for v, name in enumerate(product.states)}

    def product_index(v_from: int, s2: int) -> int:
        name = f"{model.states[s2]}|{dfa.states[dfa.step(origin[v_from][1], model.labels[s2])]}"
        prefix = product.states[v_from].split(":")[0] + ":" if classes else ""
        return index[prefix + name]

    for a in range(model.n_actions):
        for v in range(product.n_states):
            s = origin[v][0]
            want = sorted((product_index(v, s2), p) for s2, p in model.exact.transition[a][s])
            assert list(exact.transition[a][v]) == want
            assert exact.emission[a][v] == model.exact.emission[a][s]
            assert sum(p for _, p in exact.transition[a][v]) == 1
            dense = product.transition[a].toarray()[v]
            assert {j: float(p) for j, p in exact.transition[a][v]} == {int(j): dense[j] for j in np.flatnonzero(dense)}
    mass = {}
    for s0, p in model.exact.initial:
        name = f"{model.states[s0]}|{dfa.states[dfa.step(dfa.index(dfa.initial), model.labels[s0])]}"
        prefix = ("first:" if model.states[s0] in classes["first"] else "rest:") if classes else ""
        mass[index[prefix + name]] = mass.get(index[prefix + name], 0) + p
    assert dict(exact.initial) == mass and sum(mass.values()) == 1
    assert all(float(p) == product.initial[v] for v, p in exact.initial)
