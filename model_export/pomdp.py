"""The product POMDP with state-based observations, for Storm: the observation-splitting encoding.

Storm's POMDPs have deterministic observations, a function of the state, which the policy sees before it acts. Ours
are random and depend on the action: v_t emits o_t ~ E(. | v_t, a_t) when it is left (paper, Definition 1). The
encoding moves the last emitted observation into the state:

    split state (v, o): product state v, entered by a step that emitted o; its observation is o
    P((v', o') | (v, o), a) = E(o' | v, a) Delta(v' | v, a)
    start state: observation "start" (nothing emitted yet), P((v', o') | start, a) = sum_v mu_0(v) E(o' | v, a) Delta(v' | v, a)

Why every probability is preserved: after t steps the split model is in (v_t, o_{t-1}) (the start for t = 0), and
both models draw (o_t, v_{t+1}) given the past and a_t with the same law E(o_t | v_t, a_t) Delta(v_{t+1} | v_t, a_t).
When it chooses a_t, a Storm policy has seen the observations start, o_0, ..., o_{t-1} of the states visited, which
is exactly what our controller has seen (its memory x_t is a function of o_0..o_{t-1}). So a policy of either model is
one of the other, the joint law of (v_{0:T}, o_{0:T-1}, a_{0:T-1}) is the same under both, and so is every
probability: P(v_T in F) = P(W_T = 1), P(v_T in F_sec) = P(Z_T = 1), and the best values over observation-based
policies. The last decision of the observe-last convention (emit o_T, do not move) changes neither v_T nor these
probabilities, so T moving steps represent both conventions.

With a ``horizon`` H the model is unrolled: states (v, o, t) with t = 1..H, observation (o, t) (a policy knows the
time anyway), layer H absorbing under every action and labelled ``read``. Then ``Pmax=? [F ("read" & "final")]`` is
the largest P(W_H = 1) over observation-based policies (Storm's belief unfolding), and the same formula bounded by H
on the fully observable MDP (Storm's ``force_fully_observable``) is the largest over all policies: an upper bound for
every observation-based one. Without a horizon there is no time and no ``read`` label: that is the product POMDP
itself, as exported by ``exact-perception export --what pomdp``.

States are numbered in breadth-first order from the start (state 0), successors by (v', o'); observation classes
are numbered with the start first, then by (o, t).
"""

from __future__ import annotations

from dataclasses import dataclass

from exact.errors import InvalidModel
from exact.product import ProductPOMDP

from .tables import ProbabilityTables, float_tables

#: The observation name of the start state.
START_OBSERVATION = "start"


@dataclass(frozen=True, eq=False)
class SplitPOMDP:
    """The split POMDP of the module docstring.

    ``states[i] = (v, o, t)`` (``v`` and ``o`` None for the start state 0, ``t`` None without a horizon);
    ``observations[i]`` = the observation class of state i, named ``observation_names[c]``; ``rows[i][k] =
    ((j, p), ...)`` under ``actions[k]``, targets increasing; ``labels`` = frozensets of state ids for ``final``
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
        return len(self.states) * len(self.actions)


def split_pomdp(
    product: ProductPOMDP,
    actions: tuple[str, ...] | None = None,
    *,
    horizon: int | None = None,
    tables: ProbabilityTables | None = None,
) -> SplitPOMDP:
    """The split POMDP of ``product`` over ``actions`` (default: all the product's; the example's controller has
    a, b, c but not the dummy e), unrolled to ``horizon`` H >= 1 if given, with ``tables`` (default: floats)."""
    actions = tuple(product.actions if actions is None else actions)
    for name in actions:
        if name not in product.actions:
            raise InvalidModel(f"unknown action {name!r} (product actions: {', '.join(product.actions)})")
    if horizon is not None and (isinstance(horizon, bool) or int(horizon) != horizon or horizon < 1):
        raise InvalidModel(f"the unrolled POMDP needs a whole horizon >= 1; got {horizon!r}")
    tables = float_tables(product) if tables is None else tables
    act = [product.actions.index(name) for name in actions]
    moves: dict = {}

    def move(v: int | None, k: int) -> dict:
        """{(v', o'): probability} under actions[k] from v (None: from mu_0)."""
        if (v, k) not in moves:
            a, out = act[k], {}
            for v0, mu in ((v, 1),) if v is not None else tables.initial:
                for o, e in tables.emission[a][v0]:
                    for v2, d in tables.transition[a][v0]:
                        out[(v2, o)] = out.get((v2, o), 0) + mu * e * d
            moves[(v, k)] = out
        return moves[(v, k)]

    start = (None, None, None if horizon is None else 0)
    states, index, rows = [start], {start: 0}, []
    i = 0
    while i < len(states):
        v, o, t = states[i]
        if horizon is not None and t == horizon:
            rows.append(tuple(((i, 1 if tables.exact else 1.0),) for _ in actions))
        else:
            choices = []
            for k in range(len(actions)):
                row = []
                for (v2, o2), p in sorted(move(v, k).items()):
                    target = (v2, o2, None if t is None else t + 1)
                    if target not in index:
                        index[target] = len(states)
                        states.append(target)
                    row.append((index[target], p))
                choices.append(tuple(sorted(row)))
            rows.append(tuple(choices))
        i += 1
    keys = sorted({(o, t) for _, o, t in states[1:]}, key=lambda key: (key[0], -1 if key[1] is None else key[1]))
    classes = {key: c + 1 for c, key in enumerate(keys)}
    names = (START_OBSERVATION,) + tuple(
        product.observations[o] if t is None else f"{product.observations[o]}@{t}" for o, t in keys
    )
    labels = {
        "final": frozenset(i for i, (v, _, _) in enumerate(states) if v is not None and product.final[v]),
        "secret": frozenset(i for i, (v, _, _) in enumerate(states) if v is not None and product.secret[v]),
        "read": frozenset(i for i, (_, _, t) in enumerate(states) if horizon is not None and t == horizon),
    }
    return SplitPOMDP(
        states=tuple(states), observations=(0,) + tuple(classes[(o, t)] for _, o, t in states[1:]),
        observation_names=names, actions=actions, rows=tuple(rows), labels=labels, horizon=horizon,
        exact=tables.exact, state_names=product.states, observation_symbols=product.observations,
    )
