"""The product POMDP with state-based observations, for Storm: the observation-splitting encoding.

Storm's POMDPs have deterministic observations, a function of the state, which the policy sees before it acts. Ours
are random and depend on the action: v_t emits o_t ~ E(. | v_t, a_t) when it is left (paper, Definition 1). The
encoding moves the last emitted observation into the state:

    split state (v, o): product state v, entered by a step that emitted o; its observation is o
    P((v', o') | (v, o), a) = E(o' | v, a) Delta(v' | v, a)
    (v_0, none): the state at time 0, observation "start" (nothing emitted yet)
    draw state: the single initial state Storm needs; every action leads to (v_0, none) w.p. mu_0(v_0)

Why every probability is preserved: after the draw step and t moves the split model is in (v_t, o_{t-1}) (in
(v_0, none) for t = 0), and both models draw (o_t, v_{t+1}) given the past and a_t with the same law
E(o_t | v_t, a_t) Delta(v_{t+1} | v_t, a_t). When it chooses a_t, a Storm policy has seen the observations start,
o_0, ..., o_{t-1} of the states visited (and "draw", the same for every run), which is exactly what our controller
has seen (its memory x_t is a function of o_0..o_{t-1}). So a policy of either model is one of the other, the joint
law of (v_{0:T}, o_{0:T-1}, a_{0:T-1}) is the same under both, and so is every probability: P(v_T in F) =
P(W_T = 1), P(v_T in F_sec) = P(Z_T = 1), and the best values over observation-based policies. The action taken in
the draw state changes nothing. The last decision of the observe-last convention (emit o_T, do not move) changes
neither v_T nor these probabilities, so T moving steps represent both conventions. The draw step is a step of its
own (rather than mixed into the first move) so that a policy that sees the state sees v_0 too: the fully observable
MDP of the split model is then the product MDP itself.

With a ``horizon`` H the model is unrolled: states (v, o, t) with t = 0..H, observation (o, t) (a policy knows the
time anyway), layer H absorbing under every action and labelled ``read``; the draw state has t = 0 and does not count
as a move, so "read" is reached at step :attr:`SplitPOMDP.steps` = H + 1 exactly. Then ``Pmax=? [F ("read" &
"final")]`` is the largest P(W_H = 1) over observation-based policies (Storm's belief unfolding), and ``Pmax=?
[F<=H+1 ("read" & "final")]`` on the fully observable MDP (Storm's ``force_fully_observable``) the largest over all
policies: an upper bound for every observation-based one. Without a horizon there is no time and no ``read`` label:
that is the product POMDP itself, as exported by ``exact-perception export --what pomdp``.

Per-observation action sets (``product.available``): a split state (v, o, t) offers only the actions available
after o (``rows[i][k]`` is None for the others), which all states of its observation class share, as Storm requires;
the draw state, the start states and the read layer offer every action (at the start every action is available).

States are numbered in breadth-first order from the draw state (state 0), successors by (v', o'); observation
classes are numbered draw (0), start (1), then by (o, t).
"""

from __future__ import annotations

from dataclasses import dataclass

from exact._validation import whole_number
from exact.engines.closed_loop import observe_and_move
from exact.errors import InvalidModel
from exact.model.product import ProductPOMDP
from exact.model.tables import tables_of

#: The observation names of the draw state and of the states (v_0, none) at time 0.
DRAW_OBSERVATION, START_OBSERVATION = "draw", "start"


@dataclass(frozen=True, eq=False)
class SplitPOMDP:
    """The split POMDP of the module docstring.

    ``states[i] = (v, o, t)`` (``v`` and ``o`` None for the draw state 0, ``o`` None at time 0, ``t`` None without a
    horizon);
    ``observations[i]`` = the observation class of state i, named ``observation_names[c]``; ``rows[i][k] =
    ((j, p), ...)`` under ``actions[k]``, targets increasing (None where the action is not available); ``labels`` = frozensets of state ids for ``final``
    (v in F), ``secret`` (v in F_sec) and ``read`` (t = H; empty without a horizon); ``exact`` when every p is a
    Fraction; ``state_names`` and ``observation_symbols`` name the v and o of ``states``.
    """

    states: tuple
    observations: tuple
    observation_names: tuple
    actions: tuple
    rows: tuple
    labels: dict
    horizon: int | None
    exact: bool
    state_names: tuple
    observation_symbols: tuple

    @property
    def n_states(self) -> int:
        return len(self.states)

    @property
    def n_choices(self) -> int:
        return sum(row is not None for rows in self.rows for row in rows)

    @property
    def steps(self) -> int | None:
        """Steps from the draw state to the read layer: H + 1 (None without a horizon)."""
        return None if self.horizon is None else self.horizon + 1


def split_pomdp(
    product: ProductPOMDP,
    actions: tuple[str, ...] | None = None,
    *,
    horizon: int | None = None,
    exact: bool = False,
) -> SplitPOMDP:
    """The split POMDP of ``product`` over ``actions`` (default: all the product's; the example's controller has
    a, b, c but not the dummy e), unrolled to ``horizon`` H >= 1 if given, in floats, or with ``exact`` in the
    product's exact numbers (``product.exact``, :mod:`exact.model.tables`)."""
    actions = tuple(product.actions if actions is None else actions)
    for name in actions:
        if name not in product.actions:
            raise InvalidModel(f"unknown action {name!r} (product actions: {', '.join(product.actions)})")
    if horizon is not None:
        horizon = whole_number(horizon, "horizon", least=1, where="for the unrolled POMDP")
    tables = tables_of(product, exact)
    act = [product.actions.index(name) for name in actions]
    available = product.available or {}
    offered = {
        o: tuple(name in available.get(symbol, actions) for name in actions)
        for o, symbol in enumerate(product.observations)
    }
    moves: dict = {}

    def move(v: int, k: int) -> dict:
        """{(v', o'): probability} from v under actions[k]."""
        if (v, k) not in moves:
            out = {}
            for o, v2, p in observe_and_move(tables, act[k], v, True):
                out[(v2, o)] = out.get((v2, o), 0) + p
            moves[(v, k)] = out
        return moves[(v, k)]

    one = 1 if exact else 1.0
    draw = (None, None, None if horizon is None else 0)
    states, index, rows = [draw], {draw: 0}, []

    def state_id(state: tuple) -> int:
        if state not in index:
            index[state] = len(states)
            states.append(state)
        return index[state]

    i = 0
    while i < len(states):
        v, o, t = states[i]
        if v is None:
            row = tuple((state_id((v0, None, t)), mu) for v0, mu in tables.initial)
            rows.append((row,) * len(actions))
        elif horizon is not None and t == horizon:
            rows.append((((i, one),),) * len(actions))
        else:
            after = None if t is None else t + 1
            rows.append(
                tuple(
                    tuple(sorted((state_id((v2, o2, after)), p) for (v2, o2), p in sorted(move(v, k).items())))
                    if o is None or offered[o][k]
                    else None
                    for k in range(len(actions))
                )
            )
        i += 1
    keys = sorted(
        {(o, t) for _, o, t in states[1:]},
        key=lambda key: (-1 if key[0] is None else key[0], -1 if key[1] is None else key[1]),
    )
    classes = {key: c + 1 for c, key in enumerate(keys)}
    names = (DRAW_OBSERVATION,) + tuple(
        (START_OBSERVATION if o is None else product.observations[o]) + ("" if t is None else f"@{t}") for o, t in keys
    )
    labels = {
        "final": frozenset(i for i, (v, _, _) in enumerate(states) if v is not None and product.final[v]),
        "secret": frozenset(i for i, (v, _, _) in enumerate(states) if v is not None and product.secret[v]),
        "read": frozenset(i for i, (_, _, t) in enumerate(states) if horizon is not None and t == horizon),
    }
    return SplitPOMDP(
        states=tuple(states),
        observations=(0,) + tuple(classes[(o, t)] for _, o, t in states[1:]),
        observation_names=names,
        actions=actions,
        rows=tuple(rows),
        labels=labels,
        horizon=horizon,
        exact=exact,
        state_names=product.states,
        observation_symbols=product.observations,
    )
