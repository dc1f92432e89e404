"""The best any observation-based controller can do: exact dynamic programming over beliefs.

Objective (Problem 2): J(pi) = H(Z_T | Y) - alpha P(W_T = 1) over *all* controllers that see the observations
(and their own actions): any memory, history-dependent, randomised or not. Both terms are expectations of a
function of the final belief b_T(.) = P(v_T = . | y) (Prop. 4):

    H(Z_T | Y) = E_y h(P(Z_T = 1 | y)),  h(z) = -z log z - (1 - z) log(1 - z);   P(W_T = 1) = E_y P(W_T = 1 | y)

and the belief after (a, o) depends on the belief before and (a, o) only (Prop. 1: b' = (b * E(o|.,a)) Delta^a /
P(o | b, a)). So J is the expected terminal cost of the belief MDP, and finite-horizon dynamic programming over the
beliefs reachable in t steps is exact:

    V_D-1(b) = min_a sum_o P(o | b, a) [h(z_{b,a,o}) / log 2 - alpha w_{b,a,o}]            (the last decision)
    V_t(b)   = min_a sum_o P(o | b, a) V_{t+1}(b'_{a,o}),     J* = V_0(mu_0)

with D = ``convention.decisions(T)`` decisions (T + 1 under observe-last, whose last decision emits o_T and does not
move; T under transition-last, read on the state reached by the last move). The beliefs are the nodes of the
:class:`~exact.engines.graph.compiled.SequenceGraph` of the memoryless controller (K = 0: nodes = (t, belief), observations merged
where they lead to the same belief), whose groups (node, action) carry sum_o P(o | b, a) [.] as a sparse row
(``transition``) and, at the last decision, the leaf sums (``leaf``): the DP is one min-plus backward pass over it.

Why determinism suffices: a randomised controller's value at a belief is a mixture, over its actions, of the
values-to-go of each action, and a mixture is never below its smallest term; so by induction from the last decision
no randomised or history-dependent controller beats the deterministic belief policy a*(t, b) = the argmin above.
Two histories that reach the same belief have the same future, so one decision per belief node is enough.

What the bound does not cover: controllers that see more than the observations (the state, say). For P alone,
:func:`fully_observable_success` bounds those (finite-horizon value iteration on the product MDP).

Ties. Values within :data:`TIE_TOLERANCE` (absolute, in the objective's unit) of a node's best count as equal; among
them the *other* quantity decides (``"combined"`` and ``"entropy"``: the larger P; ``"success"``: the smaller H), then
the lowest action index in ``controller_actions``. So ``"success"`` gives, among the policies of largest P, one of
least H (and ``"entropy"`` among those of least H one of largest P): the two ends of the (P, H) front.

The optimal policy as a controller (:attr:`OptimalPolicy.policy`): memory = the belief node reached, (t, n); the
memory update maps (node, o) to the child reached by (node, a*(node), o) (an observation that cannot follow maps the
node to itself); a :class:`~exact.model.controllers.TabularController` of 0/1 Fractions. The engines accept it, and evaluating
it reproduces the DP's H and P.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from functools import cached_property

import numpy as np

from ..engines.closed_loop import observation_children
from ..engines.dispatch import single_blas_thread
from ..engines.graph.budgets import DEFAULT_MAX_NODES
from ..engines.graph.compiled import SequenceGraph, compile_graph
from ..engines.operators import check_engine_arguments
from ..engines.rational import RATIONAL_MAX_NODES, exact_tables_of
from ..engines.result import LN2, Evaluation
from ..errors import EnumerationTooLarge, InvalidArgument
from ..model.controllers import SoftmaxController, TabularController, last_observations_controller
from ..model.product import ProductPOMDP
from ..model.time import TimeConvention

OBJECTIVES = ("combined", "success", "entropy")
#: Values closer than this (absolute, in the objective's unit) are ties (module docstring).
TIE_TOLERANCE = 1e-12


@dataclass(frozen=True, eq=False)
class OptimalPolicy:
    """The result of :func:`optimal_policy`.

    ``value``: the optimum (``"combined"``: min H - alpha P with H in ``entropy_unit``; ``"success"``: max
    P(W_T = 1); ``"entropy"``: min H in ``entropy_unit``); ``entropy_nats`` / :attr:`entropy_bits` and
    ``success_probability`` of the optimal controller; ``nodes`` = belief nodes over all decisions; ``actions`` =
    the controller actions; ``decisions[t][n]`` = index into ``actions`` of the optimal action at node n of
    decision t (every node, reached by the optimal policy or not); ``to_go[t][n]`` = (H nats, P) to go from that
    node under the optimal policy, per unit mass; ``graph`` = the belief graph (K = 0).
    """

    objective: str
    alpha: float
    entropy_unit: str
    value: float
    entropy_nats: float
    success_probability: float
    horizon: int
    convention: TimeConvention
    nodes: int
    actions: tuple[str, ...]
    decisions: tuple = field(repr=False)
    to_go: tuple = field(repr=False)
    graph: SequenceGraph = field(repr=False)

    entropy_bits = Evaluation.entropy_bits  # the result protocol's unit rules (exact.engines.result), not a copy
    entropy = Evaluation.entropy

    @cached_property
    def policy(self) -> TabularController:
        """The optimal policy as a finite-state controller whose memory is the belief node reached (module
        docstring): memory names (t, n), 0/1 Fraction rows."""
        self._check_edge_observations()
        offsets = np.cumsum([0] + [layer.n_nodes for layer in self.graph.layers])
        n_memory, n_obs = int(offsets[-1]), self.graph.product.n_observations
        update = np.repeat(np.arange(n_memory, dtype=np.intp)[:, None], n_obs, axis=1)
        for t, layer in enumerate(self.graph.layers[:-1]):
            chosen = _chosen_groups(layer, self.decisions[t])
            matrix = layer.transition  # group g's edges are matrix.indptr[g]..indptr[g+1], one per observation
            starts, lengths = matrix.indptr[chosen], matrix.indptr[chosen + 1] - matrix.indptr[chosen]
            node = np.repeat(np.arange(len(chosen)), lengths)
            edge = np.repeat(starts - np.cumsum(lengths) + lengths, lengths) + np.arange(int(lengths.sum()))
            update[offsets[t] + node, layer.edge_observation[edge]] = offsets[t + 1] + matrix.indices[edge]
        names = tuple((t, n) for t, layer in enumerate(self.graph.layers) for n in range(layer.n_nodes))
        memory = SoftmaxController(
            memory_names=names, actions=self.actions, observations=self.graph.product.observations, memory_update=update
        )
        one, zero = Fraction(1), Fraction(0)
        width = len(self.actions)
        rows = [
            tuple(one if i == a else zero for i in range(width))
            for decisions in self.decisions
            for a in decisions.tolist()
        ]
        return TabularController(memory, rows)

    def _check_edge_observations(self) -> None:
        if any(layer.edge_observation is None for layer in self.graph.layers[:-1]):
            raise InvalidArgument(
                "the belief graph has no edge observations (saved by an older version of "
                "exact.engines.graph.compiled); compile it again with belief_graph to name the policy's children"
            )

    def reached(self) -> list[dict]:
        """The nodes the optimal policy reaches with positive probability, decision by decision: ``t``, ``node``,
        ``action`` (name), ``probability`` of reaching the node, and ``prefix``, one observation-action history
        that reaches it, as [[action, observation], ...] (the first in (node, observation) order)."""
        self._check_edge_observations()
        product = self.graph.product
        layers = self.graph.layers
        out = []
        mass = {0: 1.0}
        prefix = {0: []}
        for t, layer in enumerate(layers):
            following: dict[int, float] = {}
            following_prefix: dict[int, list] = {}
            last = t == len(layers) - 1
            chosen = None if last else _chosen_groups(layer, self.decisions[t])
            for n in sorted(mass):
                a = int(self.decisions[t][n])
                out.append({"t": t, "node": n, "action": self.actions[a], "probability": mass[n], "prefix": prefix[n]})
                if last:
                    continue
                matrix, g = layer.transition, int(chosen[n])
                for k in range(matrix.indptr[g], matrix.indptr[g + 1]):
                    child, q = int(matrix.indices[k]), float(matrix.data[k])
                    following[child] = following.get(child, 0.0) + mass[n] * q
                    if child not in following_prefix:
                        o = product.observations[int(layer.edge_observation[k])]
                        following_prefix[child] = prefix[n] + [[self.actions[a], o]]
            mass, prefix = following, following_prefix
        return out

    def to_dict(self) -> dict:
        """The figures as a JSON-ready dict (without the per-node decisions: see :meth:`reached`)."""
        return {
            "objective": self.objective,
            "alpha": self.alpha,
            "entropy_unit": self.entropy_unit,
            "value": self.value,
            "entropy_bits": self.entropy_bits,
            "entropy_nats": self.entropy_nats,
            "success_probability": self.success_probability,
            "horizon": self.horizon,
            "convention": self.convention.value,
            "nodes": self.nodes,
            "actions": list(self.actions),
            "tie_tolerance": TIE_TOLERANCE,
        }


def _chosen_groups(layer, decisions: np.ndarray) -> np.ndarray:
    """The group of (node, chosen action) of every node of a K = 0 layer (keys are action indices)."""
    groups = np.flatnonzero(layer.group_key == decisions[layer.group_node])
    if len(groups) != layer.n_nodes:  # every node has one group per action, and one is chosen
        raise AssertionError("a node without its chosen group")
    return groups


def _check_objective(objective: str, alpha) -> float:
    if objective not in OBJECTIVES:
        raise InvalidArgument(f"unknown objective {objective!r} (known: {', '.join(OBJECTIVES)})")
    if isinstance(alpha, bool) or not isinstance(alpha, (int, float, np.floating)) or not math.isfinite(alpha):
        raise InvalidArgument(f"alpha must be a finite number; got {alpha!r}")
    return float(alpha)


def _controller_actions(product: ProductPOMDP, controller_actions) -> tuple[str, ...]:
    actions = tuple(product.actions if controller_actions is None else controller_actions)
    if not actions:
        raise InvalidArgument("controller_actions is empty; the controller needs at least one action")
    for name in actions:
        if name not in product.actions:
            raise InvalidArgument(
                f"controller action {name!r} is not an action of the product (product actions: "
                f"{', '.join(product.actions)})"
            )
    if len(set(actions)) != len(actions):
        raise InvalidArgument(f"controller_actions names an action twice: {actions}")
    return actions


def belief_graph(
    product: ProductPOMDP,
    horizon: int,
    *,
    controller_actions: Sequence[str] | None = None,
    max_nodes: int | None = DEFAULT_MAX_NODES,
    max_memory: int | str | None = "auto",
) -> SequenceGraph:
    """The graph of beliefs merged without memory: :func:`~exact.engines.graph.compiled.compile_graph` under the memoryless
    controller (K = 0) over ``controller_actions`` (default: all the product's actions), within the budgets
    ``max_nodes`` and ``max_memory`` of :func:`~exact.engines.graph.compiled.compile_graph`."""
    actions = _controller_actions(product, controller_actions)
    controller = last_observations_controller(product.observations, actions, 0)
    with single_blas_thread():
        return compile_graph(product, controller, horizon, max_nodes=max_nodes, max_memory=max_memory)


def optimal_policy(
    product: ProductPOMDP,
    horizon: int,
    *,
    objective: str = "combined",
    alpha: float = 1.0,
    entropy_unit: str = "bits",
    controller_actions: Sequence[str] | None = None,
    max_nodes: int | None = DEFAULT_MAX_NODES,
    max_memory: int | str | None = "auto",
    graph: SequenceGraph | None = None,
) -> OptimalPolicy:
    """The exact optimum over all observation-based controllers (module docstring) of ``objective``:
    ``"combined"`` min H - alpha P (H in ``entropy_unit``), ``"success"`` max P(W_T = 1), ``"entropy"`` min
    H(Z_T | Y); with the optimal deterministic decision at every belief node. ``controller_actions``: the actions
    the controller chooses among (default all the product's). ``graph``: a :func:`belief_graph` of the same
    product, horizon and actions, to reuse (e.g. for many alphas); ``max_nodes`` and ``max_memory`` bound a graph
    built here."""
    alpha = _check_objective(objective, alpha)
    check_engine_arguments(product, None, horizon, alpha, entropy_unit, "true")
    if graph is None:
        graph = belief_graph(
            product, horizon, controller_actions=controller_actions, max_nodes=max_nodes, max_memory=max_memory
        )
    else:
        actions = _controller_actions(product, controller_actions)
        if (
            graph.product is not product
            or graph.horizon != int(horizon)
            or graph.controller.actions != actions
            or graph.controller.n_memory != 1
        ):
            raise InvalidArgument(
                "graph is not the belief graph (K = 0) of this product, horizon and controller "
                "actions; build it with belief_graph(product, horizon, controller_actions=...)"
            )
    scale = 1.0 / LN2 if entropy_unit == "bits" else 1.0
    # (score, tie-break) as linear forms in (H nats, P): minimised, lexicographically within TIE_TOLERANCE
    forms = {
        "combined": ((scale, -alpha), (0.0, -1.0)),
        "success": ((0.0, -1.0), (scale, 0.0)),
        "entropy": ((scale, 0.0), (0.0, -1.0)),
    }[objective]
    score, tie = (np.array(f) for f in forms)
    A = len(graph.controller.actions)
    decisions, to_go = [], []
    values = None
    for layer in reversed(graph.layers):
        group_values = layer.leaf[:, :2] if values is None else layer.transition @ values  # (H nats, P) per group
        chosen = _best_groups(layer, group_values @ score, group_values @ tie)
        values = group_values[chosen]
        decisions.append((layer.group_key[chosen] % A).astype(np.intp))
        to_go.append(values)
    entropy_nats, success = (float(v) for v in values[0])
    value = {"combined": scale * entropy_nats - alpha * success, "success": success, "entropy": scale * entropy_nats}[
        objective
    ]
    return OptimalPolicy(
        objective=objective,
        alpha=alpha,
        entropy_unit=entropy_unit,
        value=value,
        entropy_nats=entropy_nats,
        success_probability=success,
        horizon=graph.horizon,
        convention=graph.convention,
        nodes=graph.nodes,
        actions=graph.controller.actions,
        decisions=tuple(reversed(decisions)),
        to_go=tuple(reversed(to_go)),
        graph=graph,
    )


def _best_groups(layer, score: np.ndarray, tie: np.ndarray) -> np.ndarray:
    """Per node, the group of least ``score``; within :data:`TIE_TOLERANCE` of it, of least ``tie``; then the first
    (the lowest action index: groups are sorted by node, then action)."""
    starts = layer.group_start
    candidate = score <= np.minimum.reduceat(score, starts)[layer.group_node] + TIE_TOLERANCE
    masked = np.where(candidate, tie, np.inf)
    candidate &= masked <= np.minimum.reduceat(masked, starts)[layer.group_node] + TIE_TOLERANCE
    index = np.where(candidate, np.arange(layer.n_groups), layer.n_groups)
    return np.minimum.reduceat(index, starts)


def fully_observable_success(
    product: ProductPOMDP, horizon: int, *, controller_actions: Sequence[str] | None = None, exact: bool = False
) -> float | Fraction:
    """max P(W_T = 1) over the policies that see the product state (finite-horizon MDP value iteration):

        U_T = 1_F,   U_t(v) = max_a sum_v' Delta(v' | v, a) U_{t+1}(v'),   bound = sum_v mu_0(v) U_0(v)

    T moves under both conventions (the observe-last convention's last decision does not move), over
    ``controller_actions`` (default all). An upper bound of the observation-based optimum; with ``exact``, a
    Fraction, from the product's exact numbers (``product.exact``, :mod:`exact.model.tables`)."""
    convention = TimeConvention(product.convention)
    horizon = convention.check_horizon(horizon)
    act = [product.actions.index(a) for a in _controller_actions(product, controller_actions)]
    if exact:
        tables = exact_tables_of(product)
        to_go = [Fraction(int(f)) for f in product.final]
        for _ in range(horizon):
            to_go = [
                max(sum((p * to_go[w] for w, p in tables.transition[a][v]), Fraction(0)) for a in act)
                for v in range(product.n_states)
            ]
        return sum((mu * to_go[v] for v, mu in tables.initial), Fraction(0))
    to_go = product.final.astype(float)
    for _ in range(horizon):
        to_go = np.max([product.transition[a] @ to_go for a in act], axis=0)
    return float(product.initial @ to_go)


@dataclass(frozen=True)
class RationalOptimum:
    """:func:`optimal_success_rational`: ``value`` = max P(W_T = 1) over observation-based controllers as a
    Fraction; ``nodes`` = exact belief nodes over all decisions."""

    value: Fraction
    nodes: int
    horizon: int
    convention: TimeConvention


def optimal_success_rational(
    product: ProductPOMDP,
    horizon: int,
    *,
    controller_actions: Sequence[str] | None = None,
    max_nodes: int | None = RATIONAL_MAX_NODES,
) -> RationalOptimum:
    """max P(W_T = 1) over all observation-based controllers in exact arithmetic: the DP of the module docstring
    with objective ``"success"`` on exact beliefs (tuples of Fractions, merged when equal), from the product's
    exact numbers (``product.exact``, :mod:`exact.model.tables`). ``max_nodes``: refuse
    (:class:`~exact.errors.EnumerationTooLarge`) once more belief nodes have been expanded; ``None`` lifts it."""
    tables = exact_tables_of(product)
    convention = TimeConvention(product.convention)
    horizon = convention.check_horizon(horizon)
    decisions = convention.decisions(horizon)
    act = [product.actions.index(a) for a in _controller_actions(product, controller_actions)]
    final = product.final.tolist()
    cache: list[dict] = [{} for _ in range(decisions)]
    expanded = [0]

    def value(t: int, belief: tuple) -> Fraction:
        if belief in cache[t]:
            return cache[t][belief]
        expanded[0] += 1
        if max_nodes is not None and expanded[0] > max_nodes:
            raise EnumerationTooLarge(
                f"the rational belief DP at horizon {horizon} needs more than {max_nodes:,} exact belief nodes "
                f"(reached at decision {t}); use a smaller horizon, the float optimum (optimal_policy), or raise "
                f"max_nodes",
                estimate=expanded[0],
                budget=max_nodes,
            )
        best = None
        for a in act:  # the closed-loop step (exact.engines.closed_loop), one child per observation
            children = observation_children(tables, belief, a, convention.moves(t, decisions))
            if t == decisions - 1:  # the F-mass of the read vectors, summed over o (moved under transition-last)
                total = sum((r for _, _, read in children for v, r in read.items() if final[v]), Fraction(0))
            else:
                total = Fraction(0)
                for _, q, read in children:
                    child = tuple(sorted((w, u / q) for w, u in read.items()))
                    total += q * value(t + 1, child)
            best = total if best is None or total > best else best
        cache[t][belief] = best
        return best

    optimum = value(0, tuple(tables.initial))
    return RationalOptimum(value=optimum, nodes=sum(len(c) for c in cache), horizon=horizon, convention=convention)


@dataclass(frozen=True)
class EntropyLowerBound:
    """:func:`entropy_lower_bound`: the lower convex envelope of the (P, H) points of the belief-DP optima.

    ``vertices`` = ((P, H), ...) sorted by P (H in ``entropy_unit``): the left end is the least H (and, among
    those, the largest P), the right end the largest P (and, among those, the least H); ``alphas`` = the slopes
    of the segments between them (the alpha at which both ends are optimal); ``evaluations`` = DP runs."""

    vertices: tuple
    alphas: tuple
    entropy_unit: str
    evaluations: int

    def at(self, p: float) -> float:
        """The bound on min H s.t. P(W_T = 1) >= p: H of the left end for p at or below its P, the envelope
        between the vertices, ``inf`` above the largest P (no controller reaches it)."""
        ps = [v[0] for v in self.vertices]
        hs = [v[1] for v in self.vertices]
        if p > ps[-1] + TIE_TOLERANCE:
            return math.inf
        return float(np.interp(p, ps, hs))

    def achieved(self, p: float) -> float:
        """The least H of a vertex with P >= p (``inf`` if none): a deterministic belief policy reaches it, so the
        optimum of min H s.t. P >= p, over deterministic and randomised controllers alike, lies in
        [:meth:`at`, :meth:`achieved`]."""
        return min((h for q, h in self.vertices if q >= p - TIE_TOLERANCE), default=math.inf)


def entropy_lower_bound(
    product: ProductPOMDP,
    horizon: int,
    *,
    entropy_unit: str = "bits",
    controller_actions: Sequence[str] | None = None,
    max_nodes: int | None = DEFAULT_MAX_NODES,
    max_memory: int | str | None = "auto",
) -> EntropyLowerBound:
    """A lower bound of min H(Z_T | Y) s.t. P(W_T = 1) >= p over all observation-based controllers, for every p
    (Lagrangian duality): for alpha >= 0 and any controller with P >= p,

        H >= min_pi (H - alpha P) + alpha P >= J*(alpha) + alpha p,   so   H >= max_alpha [J*(alpha) + alpha p]

    which is the lower convex envelope of the (P, H) points of the deterministic belief policies. Its vertices are
    found exactly by the bisection of slopes: between two vertices, the DP at the slope alpha of their segment
    either finds a point below it (a new vertex) or certifies the segment.

    Exactness: H(Z_T | Y) = sum_y P(y) h(z_y) with z_y the same under every controller, so (H, P) is linear in the
    law of Y, and a controller that flips a hidden coin once and follows one of two policies reaches every point of
    the segment between theirs. The envelope is therefore the optimum over randomised controllers (with enough
    memory); over deterministic ones (or a restricted class, such as last-K controllers) it can be strictly lower,
    between vertices, where their front is not convex."""
    graph = belief_graph(
        product, horizon, controller_actions=controller_actions, max_nodes=max_nodes, max_memory=max_memory
    )
    common = dict(entropy_unit=entropy_unit, controller_actions=controller_actions, graph=graph)
    left = optimal_policy(product, horizon, objective="entropy", **common)
    right = optimal_policy(product, horizon, objective="success", **common)
    points = {(left.success_probability, left.entropy), (right.success_probability, right.entropy)}
    runs = [2]

    def refine(lo: tuple, hi: tuple) -> None:
        if hi[0] - lo[0] <= TIE_TOLERANCE:
            return
        alpha = max(0.0, (hi[1] - lo[1]) / (hi[0] - lo[0]))
        found = optimal_policy(product, horizon, objective="combined", alpha=alpha, **common)
        runs[0] += 1
        if found.value < lo[1] - alpha * lo[0] - 1e3 * TIE_TOLERANCE:
            middle = (found.success_probability, found.entropy)
            points.add(middle)
            refine(lo, middle)
            refine(middle, hi)

    ends = sorted(points)
    if len(ends) == 2:
        refine(*ends)
    vertices = tuple(sorted(points))
    alphas = tuple((b[1] - a[1]) / (b[0] - a[0]) for a, b in zip(vertices, vertices[1:]))
    return EntropyLowerBound(vertices=vertices, alphas=alphas, entropy_unit=entropy_unit, evaluations=runs[0])


__all__ = [
    "EntropyLowerBound",
    "OBJECTIVES",
    "OptimalPolicy",
    "RationalOptimum",
    "TIE_TOLERANCE",
    "belief_graph",
    "entropy_lower_bound",
    "fully_observable_success",
    "optimal_policy",
    "optimal_success_rational",
]
