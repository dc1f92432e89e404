"""The lookahead construction (:mod:`exact.io.arrival`) against a second algorithm: a brute force that walks the
*arrival* POMDP itself (s' ~ T(.|s,a), then o ~ O(.|s',a), seen before the next action; Storm's initial observation
seen before the first), with the last-observation controller's masked softmax computed here; its paths are grouped
and reduced to H, P and the gradients by the brute force's own functions (exact.testing.oracles). H, P and both
gradients of the engine on the converted problem must equal it, on random models (hypothesis)."""

from __future__ import annotations

from collections import defaultdict
from fractions import Fraction
from functools import partial

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from exact import evaluate
from exact.engines.result import Evaluation
from exact.errors import InvalidModel
from exact.io.arrival import ArrivalPOMDP, arrival_problem
from exact.testing.oracles import evaluation_of, masses_by_sequence, softmax_score
from exact.testing.strategies import parameters


@st.composite
def rows(draw, names, *, min_support=1):
    weights = [draw(st.integers(0, 3)) for _ in names]
    if sum(weights) == 0:
        weights[draw(st.integers(0, len(names) - 1))] = 1
    total = sum(weights)
    return {n: Fraction(w, total) for n, w in zip(names, weights, strict=True) if w}


@st.composite
def arrival_cases(draw):
    states = tuple(f"s{i}" for i in range(draw(st.integers(2, 3))))
    actions = ("a", "b")
    observations = tuple(f"o{i}" for i in range(draw(st.integers(1, 2))))
    storm = draw(st.booleans())  # Storm-like: deterministic obs(s'), an initial observation, per-obs action sets
    if storm:
        obs = {s: draw(st.sampled_from(observations)) for s in states}
        available = {o: tuple(draw(st.sampled_from([("a",), ("b",), ("a", "b")]))) for o in observations}
        observation = {a: {s: {obs[s]: Fraction(1)} for s in states} for a in actions}
        transition = {a: {s: draw(rows(states)) for s in states if a in available[obs[s]]} for a in actions}
        s0 = draw(st.sampled_from(states))
        initial, initial_observation = {s0: Fraction(1)}, obs[s0]
    else:
        available, initial_observation = None, None
        observation = {a: {s: draw(rows(observations)) for s in states} for a in actions}
        transition = {a: {s: draw(rows(states)) for s in states} for a in actions}
        initial = draw(rows(states))
    labels = {s: frozenset(p for p in ("g", "h") if draw(st.booleans())) for s in states}
    labels[states[0]] |= {"h"}  # h and g each hold somewhere and fail somewhere: Z and W are not constant
    labels[states[-1]] = labels[states[-1]] - {"h"} | {"g"}
    arrival = ArrivalPOMDP(
        states=states,
        actions=actions,
        observations=observations,
        transition=transition,
        observation=observation,
        initial=initial,
        propositions=("g", "h"),
        labels=labels,
        available=available,
        initial_observation=initial_observation,
    )
    return arrival, draw(st.integers(1, 3))


def arrival_oracle(arrival: ArrivalPOMDP, controller, theta: np.ndarray, horizon: int) -> Evaluation:
    """The arrival POMDP's own paths (its step, s' ~ T(.|s, a) then o ~ O(.|s', a), is not the product's, so the walk
    is here), summed and reduced by the brute force's grouping (:func:`exact.testing.oracles.masses_by_sequence`,
    :func:`~exact.testing.oracles.evaluation_of`); psi is the last-observation controller's masked softmax computed
    here by hand, Z = "h seen by T" (class 0 when true), W = "g seen by T"."""
    names = controller.memory_names
    psi = np.zeros(theta.shape)
    for x, seen in enumerate(names):  # memory () before any observation, (o,) after o
        acts = [
            i
            for i, a in enumerate(arrival.actions)
            if not seen or arrival.available is None or a in arrival.available[seen[-1]]
        ]
        z = np.exp(theta[x, acts])
        psi[x, acts] = z / z.sum()
    rows, memory_of = psi.tolist(), {name: x for x, name in enumerate(names)}
    paths: dict = defaultdict(float)  # (y, visits, class of Z, W) -> P

    def walk(t, s, prob, seen, acts, visits, g, h):
        g, h = g or "g" in arrival.labels[s], h or "h" in arrival.labels[s]
        if t == horizon:
            paths[((seen, acts), visits, 0 if h else 1, g)] += prob
            return
        x = memory_of[seen[-1:]]
        for i, a in enumerate(arrival.actions):
            if rows[x][i] == 0:
                continue
            for s2, p in arrival.transition[a][s].items():
                for o, q in arrival.observation[a][s2].items():
                    walk(
                        t + 1, s2, prob * rows[x][i] * float(p * q), seen + (o,), acts + (a,), visits + ((x, i),), g, h
                    )

    start = (arrival.initial_observation,) if arrival.initial_observation else ()
    for s, p in arrival.initial.items():
        walk(0, s, float(p), start, (), (), False, False)
    masses = masses_by_sequence(paths, classes=2)
    return evaluation_of(
        masses, partial(softmax_score, psi), shape=psi.shape, horizon=horizon, convention="transition-last"
    )


@settings(max_examples=80)
@given(arrival_cases(), st.data())
def test_converted_problem_equals_the_arrival_pomdp(case, data) -> None:
    arrival, horizon = case
    problem = arrival_problem(arrival, name="random", task="F g", secret="F h")
    controller = problem.controller(1)
    theta = data.draw(parameters(controller))
    want = arrival_oracle(arrival, controller, theta, horizon)
    ev = evaluate(problem.product, controller, theta, horizon, convention=problem.convention, engine="tree")
    tol = dict(rtol=0, atol=1e-12)
    np.testing.assert_allclose(ev.entropy_nats, want.entropy_nats, **tol)
    np.testing.assert_allclose(ev.success_probability, want.success_probability, **tol)
    np.testing.assert_allclose(ev.entropy_gradient_nats, want.entropy_gradient_nats, **tol)
    np.testing.assert_allclose(ev.success_gradient, want.success_gradient, **tol)
    n_pieces = {
        s: 1
        + sum(
            len({o for s2 in arrival.transition[a].get(s, {}) for o in arrival.observation[a][s2]}) - 1
            for a in arrival.actions
            if s in arrival.transition[a]
        )
        for s in arrival.states
    }
    assert problem.model.n_states <= sum(n_pieces.values())  # the size bound of the module docstring


def test_malformed_arrival_pomdps_are_refused_naming_the_culprit() -> None:
    one = Fraction(1)
    good = dict(
        states=("s",),
        actions=("a",),
        observations=("o",),
        transition={"a": {"s": {"s": one}}},
        observation={"a": {"s": {"o": one}}},
        initial={"s": one},
    )
    ArrivalPOMDP(**good)
    for change, message in [
        ({"transition": {"a": {"s": {"t": one}}}}, r"transition\['a'\]\['s'\]: unknown state 't'"),
        ({"observation": {"b": {}}}, "unknown action 'b'"),
        ({"initial": {"x": one}}, "initial: unknown state 'x'"),
        ({"initial_observation": "p"}, "initial observation 'p' is not an observation"),
        ({"available": {"o": ["z"]}}, "unknown action 'z' after observation 'o'"),
        ({"transition": {"a": {"s": {"s": 1.0}}}}, "must be Fractions"),
    ]:
        with pytest.raises(InvalidModel, match=message):
            ArrivalPOMDP(**{**good, **change})
