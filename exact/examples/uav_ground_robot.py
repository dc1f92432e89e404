"""The paper's UAV / ground-robot experiment (Section V; Figs. 1 and 2), as the authors' code defines it.

docs/reproduction.md lists every place where paper and code disagree (DIFF n / AMBIG n) and the test of each.

- Graph (Fig. 1, with DIFF 1 fixed): nodes 0..5, actions a, b, c (:data:`GRAPH`); the UAV and the robot move on it.
- Robot: deterministic greedy policy of value iteration (reward 1 in the type's goal nodes, discount 0.9, ties
  towards the earlier action); goal settings ``overlapping`` (nominal {3, 4}, adversary {4}) and ``disjoint``
  (nominal {3}, adversary {4}). The robot starts at node 0 and is not controlled.
- States (g, u, tau): robot node, UAV node, type (0 nominal, 1 adversary): 72 states, named ``"g0u5t1"``.
  Initial: g = 0, u = 5, tau uniform.
- Observations ``0..5`` and ``n``: when g == u, the robot's node with probability 0.9, else ``n``; the emission does
  not depend on the action.
- Propositions: ``tau`` (adversary), ``a`` (UAV at node 2), ``p`` (UAV and robot on the same node).
- DFA (Fig. 2, completed with its omitted self-loops): F = {q3, q4}, F_sec = {q2, q4}.

Two semantics:

- ``paper``: :func:`exact.model.product.build_product` (the DFA reads L(s') and starts at delta(iota, L(s_0))); 59
  (overlapping) / 68 (disjoint) reachable product states of the 72 x 5 = 360 pairs; time convention observe-last
  (T + 1 decisions, W and Z on v_T).
- ``authors-code``: the product the authors' code builds, directly: the DFA reads the label of the *current* state,
  (s, q) -> (s', delta(q, L(s))), and starts in q0 (DIFF 3); (s, q3) -> sink1 and (s, q4) -> sink3 under every
  action; sinks are absorbing and emit ``n`` (DIFF 6); a dummy action ``e`` maps (s, q2) -> sink2 and every other
  state to itself, emitting ``n``; F = {sink1, sink3}, F_sec = {sink2, sink3}; time convention transition-last
  (T real steps; the dummy pair (e, n) is not drawn from the policy). The controller chooses among a, b, c only.
"""

from __future__ import annotations

import itertools
import numbers
from collections import deque
from fractions import Fraction
from typing import cast

import numpy as np
import scipy.sparse as sp

from .._validation import choice
from ..errors import InvalidArgument
from ..logic.dfa import DFA
from ..model.pomdp import LabeledPOMDP
from ..model.problem import Problem
from ..model.product import ProductPOMDP, build_product
from ..model.tables import Number, Tables, decimal_fraction, exact_tables, float_arrays
from ..model.time import TimeConvention

NODES = 6
ACTIONS = ("a", "b", "c")
OBSERVATIONS = ("0", "1", "2", "3", "4", "5", "n")
PROPOSITIONS = ("a", "p", "tau")
#: Goal nodes of the (nominal, adversary) robot for each goal setting.
GOALS = {"overlapping": ({3, 4}, {4}), "disjoint": ({3}, {4})}
SEMANTICS = ("paper", "authors-code")

_HALF, _NINE_TENTHS, _TENTH = Fraction(1, 2), Fraction(9, 10), Fraction(1, 10)
#: The exact source of the graph: GRAPH_FRACTIONS[action][node] = {next node: P(next | node, action)} (Fig. 1 as the
#: authors' code defines it; DIFF 1: 3->2 and 4->2 are action b); c always stays.
GRAPH_FRACTIONS: tuple = tuple(
    tuple(
        rows[a] if a < 2 else {node: Fraction(1)}
        for node, rows in enumerate(
            [
                ({1: _HALF, 2: _HALF}, {1: _HALF, 2: _HALF}),
                ({3: _HALF, 4: _HALF}, {3: _HALF, 4: _HALF}),
                ({3: _HALF, 4: _HALF}, {3: _HALF, 4: _HALF}),
                ({5: Fraction(1)}, {1: _NINE_TENTHS, 2: _TENTH}),
                ({5: Fraction(1)}, {1: _TENTH, 2: _NINE_TENTHS}),
                ({3: _NINE_TENTHS, 4: _TENTH}, {3: _TENTH, 4: _NINE_TENTHS}),
            ]
        )
    )
    for a in range(3)
)
#: P(o = robot's node | co-located); n otherwise.
SENSOR_ACCURACY = _NINE_TENTHS

#: GRAPH[action, node, next node] = float(GRAPH_FRACTIONS[action][node][next node]) (each entry correctly rounded).
GRAPH = np.zeros((3, NODES, NODES))
for _a, _rows in enumerate(GRAPH_FRACTIONS):
    for _node, _row in enumerate(_rows):
        for _nxt, _p in _row.items():
            GRAPH[_a, _node, _nxt] = float(_p)


def robot_policy(goal_nodes: set[int], *, discount: float = 0.9) -> tuple[int, ...]:
    """Greedy action (index into a, b, c) at each node after value iteration to convergence for the reward
    1 in ``goal_nodes`` (any action), ties broken towards the earlier action."""
    reward = np.array([1.0 if n in goal_nodes else 0.0 for n in range(NODES)])
    value = np.zeros(NODES)
    for _ in range(10_000):
        new = reward + discount * np.max(GRAPH @ value, axis=0)
        if np.max(np.abs(new - value)) < 1e-15:
            break
        value = new
    q = np.round(reward[None, :] + discount * (GRAPH @ value), 12)  # (action, node); rounding makes near-ties ties
    return tuple(int(np.argmax(q[:, n])) for n in range(NODES))


def state_name(g: int, u: int, tau: int) -> str:
    return f"g{g}u{u}t{tau}"


def labeled_pomdp(goals: str = "overlapping", adversary_prior: float | Fraction = Fraction(1, 2)) -> LabeledPOMDP:
    """The 72-state labeled POMDP of the experiment (see the module docstring); ``adversary_prior`` is
    P(tau = 1) in mu_0 (the paper's mu_0 is 1/2; its single-type priors mu_0^0 and mu_0^1 are 0 and 1), a rational
    or a float read as the decimal it was written in (:func:`exact.model.tables.decimal_fraction`).

    The model carries its exact numbers (``exact``, :func:`model_tables`), and every float is the float nearest to
    its exact value, so that a model file written with the exact fractions reads back to this very model."""
    choice(goals, "goals", GOALS)
    prior = Fraction(adversary_prior) if isinstance(adversary_prior, numbers.Rational) else None
    if prior is None and isinstance(adversary_prior, numbers.Real) and not isinstance(adversary_prior, bool):
        prior = decimal_fraction(float(adversary_prior)) if np.isfinite(float(adversary_prior)) else None
    if prior is None or not 0 <= prior <= 1:
        raise InvalidArgument(f"adversary_prior must be a probability in [0, 1]; got {adversary_prior!r}")
    exact = model_tables(goals, prior)
    states = list(itertools.product(range(NODES), range(NODES), (0, 1)))
    transition, emission, initial = float_arrays(exact, len(states), len(OBSERVATIONS))
    labels = tuple(
        frozenset(({"tau"} if tau else set()) | ({"a"} if u == 2 else set()) | ({"p"} if g == u else set()))
        for g, u, tau in states
    )
    return LabeledPOMDP(
        states=tuple(state_name(*s) for s in states),
        actions=ACTIONS,
        observations=OBSERVATIONS,
        transition=transition,
        emission=emission,
        initial=initial,
        propositions=PROPOSITIONS,
        labels=labels,
        exact=exact,
    )


def model_tables(goals: str = "overlapping", adversary_prior: Fraction = Fraction(1, 2)) -> Tables:
    """The exact numbers of :func:`labeled_pomdp` as :class:`~exact.model.tables.Tables` of Fractions: P(s2|s,a) =
    chain_tau(g -> g2) * graph(u -> u2 | a) and the sensor, from :data:`GRAPH_FRACTIONS` and
    :data:`SENSOR_ACCURACY`; mu_0 puts ``adversary_prior`` = P(tau = 1) (a rational) on the adversary."""
    choice(goals, "goals", GOALS)
    robot = [robot_policy(g) for g in GOALS[goals]]  # robot[tau][g] = the robot's action at node g
    states = tuple(itertools.product(range(NODES), range(NODES), (0, 1)))
    transition = [
        [
            {
                state_name(g2, u2, tau): pg * pu
                for g2, pg in GRAPH_FRACTIONS[robot[tau][g]][g].items()
                for u2, pu in GRAPH_FRACTIONS[a][u].items()
            }
            for g, u, tau in states
        ]
        for a in range(len(ACTIONS))
    ]
    emission = [
        [{str(g): SENSOR_ACCURACY, "n": 1 - SENSOR_ACCURACY} if g == u else {"n": 1} for g, u, _ in states]
        for _ in ACTIONS
    ]
    prior = Fraction(adversary_prior)
    return exact_tables(
        tuple(state_name(*s) for s in states),
        ACTIONS,
        OBSERVATIONS,
        transition,
        emission,
        {state_name(0, 5, 0): 1 - prior, state_name(0, 5, 1): prior},
    )


def task_dfa() -> DFA:
    """The DFA of Fig. 2 with its omitted self-loops; F = {q3, q4}, F_sec = {q2, q4}."""
    return DFA(
        states=("q0", "q1", "q2", "q3", "q4"),
        initial="q0",
        transitions={
            "q0": [("!a & !tau", "q1"), ("!p & tau", "q2"), ("a & !tau", "q3"), ("p & tau", "q4")],
            "q1": [("a", "q3"), ("!a", "q1")],
            "q2": [("p", "q4"), ("!p", "q2")],
            "q3": [("true", "q3")],
            "q4": [("true", "q4")],
        },
        final=frozenset({"q3", "q4"}),
        secret=frozenset({"q2", "q4"}),
        propositions=PROPOSITIONS,
    )


#: A state of the authors' product: a pair (model state, DFA state) or the name of a sink.
_Key = tuple[int, int] | str
#: A transition of the authors' product: (v, v2, the float P, the exact P or None).
_Entry = tuple[int, int, float, Number | None]
#: The dummy action e, after a, b, c.
_DUMMY = 3


def authors_code_product(model: LabeledPOMDP, dfa: DFA) -> ProductPOMDP:
    """The product POMDP the authors' code builds (module docstring, ``authors-code``), reachable part only.

    Actions a, b, c and the dummy e; observations as the model's; states ``"s|q"`` and ``sink1..3``. The model's
    exact numbers (``model.exact``) are mapped with its floats into the product's ``exact`` (the sinks' and the
    dummy action's entries are 1).
    """
    order, index, entries = _authors_code_reach(model, dfa)
    N = len(order)
    transition = []
    for per_action in entries:
        rows, cols, probabilities, _ = zip(*per_action, strict=True)
        transition.append(sp.csr_array((probabilities, (rows, cols)), shape=(N, N)))
    n_obs = model.observations.index("n")
    emission = np.zeros((4, N, model.n_observations))
    emission[_DUMMY, :, n_obs] = 1.0
    for v, key in enumerate(order):
        if isinstance(key, str):
            emission[:_DUMMY, v, n_obs] = 1.0
        else:
            emission[:_DUMMY, v, :] = model.emission[:, key[0], :]
    q0 = dfa.index(dfa.initial)
    initial = np.zeros(N)
    for s0 in np.flatnonzero(model.initial > 0):
        initial[index[(int(s0), q0)]] = model.initial[s0]
    return ProductPOMDP(
        states=tuple(k if isinstance(k, str) else f"{model.states[k[0]]}|{dfa.states[k[1]]}" for k in order),
        actions=model.actions + ("e",),
        observations=model.observations,
        transition=tuple(transition),
        emission=emission,
        initial=initial,
        final=np.array([k in ("sink1", "sink3") for k in order], dtype=bool),
        secret=np.array([k in ("sink2", "sink3") for k in order], dtype=bool),
        origin=tuple(None if isinstance(k, str) else k for k in order),
        convention=TimeConvention.TRANSITION_LAST,
        exact=None if model.exact is None else _authors_code_tables(model.exact, order, index, entries, q0, n_obs),
    )


def _authors_code_reach(model: LabeledPOMDP, dfa: DFA) -> tuple[list[_Key], dict[_Key, int], list[list[_Entry]]]:
    """The reachable states of the authors' product in breadth-first order, their indices, and the transitions
    of each action (a, b, c, then e): (s, q) -> (s', delta(q, L(s))), the label of the current state; (s, q3) ->
    sink1 and (s, q4) -> sink3; e maps (s, q2) to sink2 and every other state to itself; sinks absorb."""
    q3, q4, q2 = dfa.index("q3"), dfa.index("q4"), dfa.index("q2")
    exact = model.exact
    one = Fraction(1)
    index: dict[_Key, int] = {}
    order: list[_Key] = []
    queue: deque[_Key] = deque()

    def visit(key: _Key) -> int:
        if key not in index:
            index[key] = len(order)
            order.append(key)
            queue.append(key)
        return index[key]

    q0 = dfa.index(dfa.initial)
    for s0 in np.flatnonzero(model.initial > 0):
        visit((int(s0), q0))
    entries: list[list[_Entry]] = [[] for _ in range(4)]
    while queue:
        key = queue.popleft()
        v = index[key]
        if isinstance(key, str):
            for per_action in entries:
                per_action.append((v, v, 1.0, one))
            continue
        s, q = key
        if q in (q3, q4):
            sink = visit("sink1" if q == q3 else "sink3")
            for a in range(_DUMMY):
                entries[a].append((v, sink, 1.0, one))
        else:
            q_next = dfa.step(q, model.labels[s])  # the label of the current state
            for a, mat in enumerate(model.transition):
                start, end = mat.indptr[s], mat.indptr[s + 1]
                exact_row = exact.transition[a][s] if exact is not None else [(None, None)] * (end - start)
                for s2, p, (_, q_exact) in zip(mat.indices[start:end], mat.data[start:end], exact_row, strict=True):
                    entries[a].append((v, visit((int(s2), q_next)), float(p), q_exact))
        entries[_DUMMY].append((v, visit("sink2") if q == q2 else v, 1.0, one))
    return order, index, entries


def _authors_code_tables(
    exact: Tables,
    order: list[_Key],
    index: dict[_Key, int],
    entries: list[list[_Entry]],
    q0: int,
    n_obs: int,
) -> Tables:
    """The exact numbers of the authors' product: its transitions' Fractions, the model's sensor on (s, q) under
    a, b, c, and ``n`` with probability 1 at the sinks and under e."""
    one = Fraction(1)
    rows: list[list[list[tuple[int, Number]]]] = [[[] for _ in order] for _ in entries]
    for a, per_action in enumerate(entries):
        for v, v2, _, p in per_action:
            rows[a][v].append((v2, cast(Number, p)))  # the model has exact numbers, so has every entry
    sensor = [
        [((n_obs, one),) if isinstance(key, str) or a == _DUMMY else exact.emission[a][key[0]] for key in order]
        for a in range(len(entries))
    ]
    return Tables(
        transition=tuple(tuple(tuple(sorted(row)) for row in per_action) for per_action in rows),
        emission=tuple(tuple(per_action) for per_action in sensor),
        initial=tuple(sorted((index[(s0, q0)], p) for s0, p in exact.initial)),
        exact=True,
    )


def uav_ground_robot(
    goals: str = "overlapping", semantics: str = "paper", adversary_prior: float | Fraction = Fraction(1, 2)
) -> Problem:
    """The paper's experiment as a :class:`~exact.model.problem.Problem` (defaults T = 5, K = 2, alpha = 1, step 0.5,
    1000 iterations); ``adversary_prior`` = P(tau = 1) (1/2 in the paper)."""
    choice(semantics, "semantics", SEMANTICS)
    model, dfa = labeled_pomdp(goals, adversary_prior), task_dfa()
    if semantics == "paper":
        product = build_product(model, dfa, convention=TimeConvention.OBSERVE_LAST)
    else:
        product = authors_code_product(model, dfa)
    return Problem(
        name=f"uav-ground-robot/{goals}/{semantics}",
        product=product,
        controller_actions=ACTIONS,
        model=model,
        dfa=dfa,
        description=f"UAV / ground robot (paper, Section V), {goals} goals, {semantics} semantics"
        + ("" if adversary_prior == 0.5 else f", P(adversary) = {float(adversary_prior):g}"),
    )
