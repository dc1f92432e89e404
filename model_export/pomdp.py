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

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache

from exact._validation import whole_number
from exact.engines.closed_loop import observe_and_move
from exact.model.product import ProductPOMDP
from exact.model.tables import Tables, tables_of

from ._product import action_indices, states_in
from .tables import Labels, Number, Row

#: The observation names of the draw state and of the states (v_0, none) at time 0.
DRAW_OBSERVATION, START_OBSERVATION = "draw", "start"

#: A split state: (product state v, None for the draw state; the observation o that entered it, None at time 0;
#: the time t, None without a horizon).
SplitState = tuple[int | None, int | None, int | None]
#: The rows of one split state, one per action (None where the action is not available).
Choices = tuple[Row | None, ...]


@dataclass(frozen=True, eq=False)
class SplitPOMDP:
    """The product POMDP with its last observation moved into the state, for Storm (module docstring).

    P((v', o') | (v, o), a) = E(o' | v, a) Delta(v' | v, a); state (v, o) shows o; a draw state leads to (v_0, none)
    w.p. mu_0(v_0). Every probability of the product is preserved, and so are the best values over
    observation-based policies. Built by :func:`split_pomdp`.

    Attributes
    ----------
    states : tuple of (int or None, int or None, int or None)
        ``states[i] = (v, o, t)``: ``v`` and ``o`` None for the draw state 0, ``o`` None at time 0, ``t`` None
        without a horizon. Numbered breadth-first from the draw state, successors by (v', o').
    observations : tuple of int
        ``observations[i]``: the observation class of state i, named ``observation_names[c]`` (draw 0, start 1,
        then by (o, t)).
    observation_names : tuple of str
        The name of each observation class: ``draw``, ``start`` (``start@0`` with a horizon), then the product's
        observation symbol (``x@1`` with a horizon).
    actions : tuple of str
        The actions, in the order of the rows.
    rows : tuple of tuples of rows
        ``rows[i][k] = ((j, p), ...)`` under ``actions[k]``, targets increasing; None where the action is not
        available after the state's observation (``product.available``).
    labels : dict of str to frozenset of int
        The ids of the states labelled ``final`` (v in F), ``secret`` (v in F_sec) and ``read`` (t = H; empty
        without a horizon).
    horizon : int or None
        H, the layers of the unrolled model.
    exact : bool
        Whether every probability is a Fraction.
    state_names, observation_symbols : tuple of str
        The names of the v and o of ``states``.

    Examples
    --------
    The two-state drift model of the test kit, unrolled to H = 1: the draw state, the start state (A, none), and
    four read states (v', o'):

    >>> from exact.testing.models import drift_product
    >>> from model_export import split_pomdp
    >>> pomdp = split_pomdp(drift_product(), horizon=1)
    >>> pomdp.n_states, pomdp.n_choices, pomdp.steps
    (6, 12, 2)
    >>> pomdp.states[1], pomdp.observation_names
    ((0, None, 0), ('draw', 'start@0', 'x@1', 'y@1'))
    >>> dict(zip(pomdp.actions, pomdp.rows[1], strict=True))["stay"]
    ((2, 0.75), (3, 0.25))
    """

    states: tuple[SplitState, ...]
    observations: tuple[int, ...]
    observation_names: tuple[str, ...]
    actions: tuple[str, ...]
    rows: tuple[Choices, ...]
    labels: Labels
    horizon: int | None
    exact: bool
    state_names: tuple[str, ...]
    observation_symbols: tuple[str, ...]

    @property
    def n_states(self) -> int:
        """The number of states."""
        return len(self.states)

    @property
    def n_choices(self) -> int:
        """The number of (state, available action) pairs."""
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
    """The split POMDP of ``product``: its last emitted observation moved into the state (module docstring).

        P((v', o') | (v, o), a) = E(o' | v, a) Delta(v' | v, a),    draw state -> (v_0, none) w.p. mu_0(v_0)

    A Storm policy of the split model sees what our controllers see (paper, Definition 1: o_t is emitted by v_t
    under a_t), so every probability and every optimum over observation-based policies is the product's.

    Parameters
    ----------
    product : ProductPOMDP
        The product POMDP (paper, Definition 4).
    actions : tuple of str, optional
        The actions the policies choose among (default: all the product's; the paper example's controller has
        a, b, c but not the dummy e).
    horizon : int, optional
        Unroll to H >= 1 layers: states (v, o, t), layer H absorbing and labelled ``read``.
    exact : bool, default False
        Write the product's exact numbers (``product.exact``, :mod:`exact.model.tables`) instead of floats.

    Returns
    -------
    SplitPOMDP
        The states reachable from the draw state, their rows per action, observation classes and labels.

    Raises
    ------
    exact.errors.InvalidModel
        An action the product lacks.
    exact.errors.InvalidArgument
        A horizon that is not a whole number >= 1; ``exact`` for a product without exact numbers.

    Examples
    --------
    Without a horizon, the drift model of the test kit has the draw state, (A, none) and the four (v, o):

    >>> from exact.testing.models import drift_product
    >>> from model_export import split_pomdp
    >>> pomdp = split_pomdp(drift_product())
    >>> pomdp.states
    ((None, None, None), (0, None, None), (0, 0, None), (0, 1, None), (1, 0, None), (1, 1, None))
    >>> pomdp.observations, pomdp.observation_names
    ((0, 1, 2, 3, 2, 3), ('draw', 'start', 'x', 'y'))
    >>> sorted(pomdp.labels["final"]), sorted(pomdp.labels["read"])
    ([4, 5], [])
    """
    actions = tuple(product.actions if actions is None else actions)
    act = action_indices(product, actions)
    if horizon is not None:
        horizon = whole_number(horizon, "horizon", least=1, where="for the unrolled POMDP")
    states, rows = _explore(product, tables_of(product, exact), act, horizon)
    observations, names = _observation_classes(product, states)
    return SplitPOMDP(
        states=tuple(states),
        observations=observations,
        observation_names=names,
        actions=actions,
        rows=tuple(rows),
        labels={
            "final": states_in(states, product.final),
            "secret": states_in(states, product.secret),
            "read": frozenset(i for i, (_, _, t) in enumerate(states) if horizon is not None and t == horizon),
        },
        horizon=horizon,
        exact=exact,
        state_names=product.states,
        observation_symbols=product.observations,
    )


def _moves(tables: Tables, act: Sequence[int]) -> Callable[[int, int], dict[tuple[int, int], Number]]:
    """{(v', o'): probability} from v under the k-th action, cached."""

    @cache
    def move(v: int, k: int) -> dict[tuple[int, int], Number]:
        out: dict[tuple[int, int], Number] = {}
        for o, v2, p in observe_and_move(tables, act[k], v, True):
            out[(v2, o)] = out.get((v2, o), 0) + p
        return out

    return move


def _explore(
    product: ProductPOMDP, tables: Tables, act: list[int], horizon: int | None
) -> tuple[list[SplitState], list[Choices]]:
    """The split states breadth-first from the draw state (module docstring), with their rows per action."""
    available = product.available or {}
    names = [product.actions[a] for a in act]
    offered = [tuple(name in available.get(symbol, names) for name in names) for symbol in product.observations]
    move = _moves(tables, act)
    one = tables.one
    draw: SplitState = (None, None, None if horizon is None else 0)
    states, index = [draw], {draw: 0}
    rows: list[Choices] = []

    def state_id(state: SplitState) -> int:
        if state not in index:
            index[state] = len(states)
            states.append(state)
        return index[state]

    i = 0
    while i < len(states):
        v, o, t = states[i]
        if v is None:  # the draw state: every action draws v_0 ~ mu_0
            rows.append((tuple((state_id((v0, None, t)), mu) for v0, mu in tables.initial),) * len(act))
        elif horizon is not None and t == horizon:  # the read layer is absorbing
            rows.append((((i, one),),) * len(act))
        else:
            after = None if t is None else t + 1
            rows.append(
                tuple(
                    tuple(sorted((state_id((v2, o2, after)), p) for (v2, o2), p in sorted(move(v, k).items())))
                    if o is None or offered[o][k]
                    else None
                    for k in range(len(act))
                )
            )
        i += 1
    return states, rows


def _observation_classes(product: ProductPOMDP, states: list[SplitState]) -> tuple[tuple[int, ...], tuple[str, ...]]:
    """The observation class of every state and the name of every class: draw (0), start (1), then by (o, t)."""
    keys = sorted(
        {(o, t) for _, o, t in states[1:]},
        key=lambda key: (-1 if key[0] is None else key[0], -1 if key[1] is None else key[1]),
    )
    classes = {key: c + 1 for c, key in enumerate(keys)}
    names = (DRAW_OBSERVATION,) + tuple(
        (START_OBSERVATION if o is None else product.observations[o]) + ("" if t is None else f"@{t}") for o, t in keys
    )
    return (0,) + tuple(classes[(o, t)] for _, o, t in states[1:]), names
