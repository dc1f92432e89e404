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

with D = ``convention.decisions(T)`` decisions (T + 1 under observe-last, whose last decision emits o_T and does
not move; T under transition-last, read on the state reached by the last move). The beliefs are the nodes of the
:class:`~exact.engines.graph.compiled.SequenceGraph` of the memoryless controller (K = 0: nodes = (t, belief),
observations merged where they lead to the same belief), whose groups (node, action) carry sum_o P(o | b, a) [.] as
a sparse row (``transition``) and, at the last decision, the leaf sums (``leaf``): the DP is one min-plus backward
pass over it.

Why determinism suffices: a randomised controller's value at a belief is a mixture, over its actions, of the
values-to-go of each action, and a mixture is never below its smallest term; so by induction from the last decision
no randomised or history-dependent controller beats the deterministic belief policy a*(t, b) = the argmin above.
Two histories that reach the same belief have the same future, so one decision per belief node is enough.

What the bound does not cover: controllers that see more than the observations (the state, say). For P alone,
:func:`~exact.optimize.success_optimum.fully_observable_success` bounds those (finite-horizon value iteration on
the product MDP); :func:`~exact.optimize.success_optimum.optimal_success_rational` is max P in exact arithmetic, and
:func:`~exact.optimize.entropy_bound.entropy_lower_bound` the bound on min H s.t. P >= p that these optima give.

Ties. Values within :data:`TIE_TOLERANCE` (absolute, in the objective's unit) of a node's best count as equal; among
them the *other* quantity decides (``"combined"`` and ``"entropy"``: the larger P; ``"success"``: the smaller H), then
the lowest action index in ``controller_actions``. So ``"success"`` gives, among the policies of largest P, one of
least H (and ``"entropy"`` among those of least H one of largest P): the two ends of the (P, H) front.

The optimal policy as a controller (:attr:`OptimalPolicy.policy`): memory = the belief node reached, (t, n); the
memory update maps (node, o) to the child reached by (node, a*(node), o) (an observation that cannot follow maps the
node to itself); a :class:`~exact.model.tabular.TabularController` of 0/1 Fractions. The engines accept it, and
evaluating it reproduces the DP's H and P.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from .._validation import entropy_unit as check_entropy_unit
from .._validation import real_number
from ..engines.dispatch import single_blas_thread
from ..engines.graph.budgets import DEFAULT_MAX_NODES
from ..engines.graph.compiled import SequenceGraph, compile_graph
from ..engines.result import LN2
from ..errors import InvalidArgument
from ..model.controllers import SoftmaxController, last_observations_controller
from ..model.product import ProductPOMDP
from ..model.tabular import TabularController
from ..model.time import TimeConvention, product_convention

OBJECTIVES = ("combined", "success", "entropy")
#: Values closer than this (absolute, in the objective's unit) are ties (module docstring).
TIE_TOLERANCE = 1e-12


@dataclass(frozen=True, eq=False)
class OptimalPolicy:
    """The optimum over all observation-based controllers and its deterministic belief policy.

    The result of :func:`optimal_policy`: J* = V_0(mu_0) of the belief DP (module docstring), with the decision
    a*(t, b) at every belief node.

    Attributes
    ----------
    objective : {"combined", "success", "entropy"}
        What was optimised.
    alpha : float
        The weight of P in the combined objective.
    entropy_unit : {"bits", "nats"}
        The unit of H in ``value`` and :attr:`entropy`.
    value : float
        The optimum: min H - alpha P (``"combined"``), max P(W_T = 1) (``"success"``) or min H(Z_T | Y)
        (``"entropy"``).
    entropy_nats, success_probability : float
        H(Z_T | Y) in nats and P(W_T = 1) of the optimal controller (:attr:`entropy_bits`, :attr:`entropy`).
    horizon, convention : int, TimeConvention
        T and the product's time convention.
    nodes : int
        Belief nodes over all decisions.
    actions : tuple of str
        The controller actions.
    decisions : tuple of ndarray
        ``decisions[t][n]`` = index into ``actions`` of the optimal action at node n of decision t (every node,
        reached by the optimal policy or not).
    to_go : tuple of ndarray
        ``to_go[t][n]`` = (H nats, P) to go from that node under the optimal policy, per unit mass.
    graph : SequenceGraph
        The belief graph (K = 0).

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> best = exact.optimal_policy(problem.product, 3, objective="success")
    >>> round(best.value, 6), round(best.entropy_bits, 6), best.nodes
    (0.66, 1.0, 28)
    >>> [(step["t"], step["action"]) for step in best.reached()][:3]
    [(0, 'b'), (1, 'c'), (2, 'b')]
    >>> ev = exact.evaluate(problem.product, best.policy, best.policy.zero_parameters(), 3)
    >>> round(ev.success_probability, 6)
    0.66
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
    decisions: tuple[NDArray[np.intp], ...] = field(repr=False)
    to_go: tuple[NDArray[np.float64], ...] = field(repr=False)
    graph: SequenceGraph = field(repr=False)

    @property
    def entropy_bits(self) -> float:
        """H(Z_T | Y) of the optimal controller in bits, H_nats / log 2."""
        return self.entropy_nats / LN2

    @property
    def entropy(self) -> float:
        """H(Z_T | Y) of the optimal controller in ``entropy_unit``."""
        return self.entropy_bits if self.entropy_unit == "bits" else self.entropy_nats

    @cached_property
    def policy(self) -> TabularController:
        """The optimal policy as a finite-state controller whose memory is the belief node reached (module
        docstring): memory names (t, n), 0/1 Fraction rows."""
        offsets = np.cumsum([0] + [layer.n_nodes for layer in self.graph.layers])
        n_memory, n_obs = int(offsets[-1]), self.graph.product.n_observations
        update = np.repeat(np.arange(n_memory, dtype=np.intp)[:, None], n_obs, axis=1)
        for t in range(len(self.graph.layers) - 1):
            chosen = _chosen_groups(self.graph, t, self.decisions[t])
            matrix, observation = _edges(self.graph, t)  # group g's edges: matrix.indptr[g]..indptr[g+1]
            starts, lengths = matrix.indptr[chosen], matrix.indptr[chosen + 1] - matrix.indptr[chosen]
            node = np.repeat(np.arange(len(chosen)), lengths)
            edge = np.repeat(starts - np.cumsum(lengths) + lengths, lengths) + np.arange(int(lengths.sum()))
            update[offsets[t] + node, observation[edge]] = offsets[t + 1] + matrix.indices[edge]
        names = tuple((t, n) for t, layer in enumerate(self.graph.layers) for n in range(layer.n_nodes))
        memory = SoftmaxController(
            memory_names=names, actions=self.actions, observations=self.graph.product.observations, memory_update=update
        )
        one, zero = Fraction(1), Fraction(0)
        width = len(self.actions)
        rows = tuple(
            tuple(one if i == a else zero for i in range(width))
            for decisions in self.decisions
            for a in decisions.tolist()
        )
        return TabularController(memory, rows)

    def reached(self) -> list[dict[str, object]]:
        """The nodes the optimal policy reaches with positive probability, decision by decision: ``t``, ``node``,
        ``action`` (name), ``probability`` of reaching the node, and ``prefix``, one observation-action history
        that reaches it, as [[action, observation], ...] (the first in (node, observation) order)."""
        product = self.graph.product
        last = len(self.graph.layers) - 1
        out: list[dict[str, object]] = []
        mass = {0: 1.0}
        prefix: dict[int, list[list[str]]] = {0: []}
        for t in range(last + 1):
            following: dict[int, float] = {}
            following_prefix: dict[int, list[list[str]]] = {}
            if t < last:
                matrix, observation = _edges(self.graph, t)
                chosen = _chosen_groups(self.graph, t, self.decisions[t])
            for n in sorted(mass):
                a = int(self.decisions[t][n])
                out.append({"t": t, "node": n, "action": self.actions[a], "probability": mass[n], "prefix": prefix[n]})
                if t == last:
                    continue
                g = int(chosen[n])
                for k in range(matrix.indptr[g], matrix.indptr[g + 1]):
                    child, q = int(matrix.indices[k]), float(matrix.data[k])
                    following[child] = following.get(child, 0.0) + mass[n] * q
                    if child not in following_prefix:
                        o = product.observations[int(observation[k])]
                        following_prefix[child] = prefix[n] + [[self.actions[a], o]]
            mass, prefix = following, following_prefix
        return out

    def to_dict(self) -> dict[str, object]:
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


def _transition(graph: SequenceGraph, t: int) -> sp.csr_array:
    """The transition matrix (groups x next nodes) of decision t < D - 1 of a belief graph."""
    matrix = graph.layers[t].transition
    if matrix is None:
        raise AssertionError(f"decision {t} of the belief graph has no transition matrix")
    return matrix


def _edges(graph: SequenceGraph, t: int) -> tuple[sp.csr_array, NDArray[np.intp]]:
    """The transition matrix of decision t < D - 1 of a belief graph and the observation of each stored edge."""
    observation = graph.layers[t].edge_observation
    if observation is None:
        raise InvalidArgument(
            "the belief graph has no edge observations (saved by an older version of "
            "exact.engines.graph.compiled); compile it again with belief_graph to name the policy's children"
        )
    return _transition(graph, t), observation


def _chosen_groups(graph: SequenceGraph, t: int, decisions: NDArray[np.intp]) -> NDArray[np.intp]:
    """The group of (node, chosen action) of every node of decision t of a K = 0 graph (keys are action indices)."""
    layer = graph.layers[t]
    groups = np.flatnonzero(layer.group_key == decisions[layer.group_node])
    if len(groups) != layer.n_nodes:  # every node has one group per action, and one is chosen
        raise AssertionError("a node without its chosen group")
    return groups


def controller_action_names(product: ProductPOMDP, controller_actions: Sequence[str] | None) -> tuple[str, ...]:
    """``controller_actions`` (default: all the product's) checked: not empty, each an action of the product, none
    twice; else :class:`~exact.errors.InvalidArgument` naming the culprit."""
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
    """The graph of beliefs merged without memory: :func:`~exact.engines.graph.compiled.compile_graph` under the
    memoryless controller (K = 0) over ``controller_actions`` (default: all the product's actions), within the
    budgets ``max_nodes`` and ``max_memory`` of :func:`~exact.engines.graph.compiled.compile_graph`."""
    actions = controller_action_names(product, controller_actions)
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
    """The exact optimum over all observation-based controllers, by dynamic programming over the beliefs.

    J(pi) = H(Z_T | Y) - alpha P(W_T = 1) (Problem 2) is the expected terminal cost of the belief MDP (Props. 1
    and 4), so, with D decisions,

        V_D-1(b) = min_a sum_o P(o | b, a) [h(z_{b,a,o}) - alpha w_{b,a,o}],   V_t(b) = min_a sum_o P(o | b, a)
        V_{t+1}(b'_{a,o}),   J* = V_0(mu_0)

    and a deterministic decision per belief node is optimal among all controllers, randomised and
    history-dependent ones too (module docstring).

    Parameters
    ----------
    product : ProductPOMDP
        The product POMDP (paper, Definition 4).
    horizon : int
        T.
    objective : {"combined", "success", "entropy"}, default "combined"
        ``"combined"``: min H - alpha P (H in ``entropy_unit``); ``"success"``: max P(W_T = 1) (ties: the least
        H); ``"entropy"``: min H(Z_T | Y) (ties: the largest P).
    alpha : float, default 1.0
        The weight of P in the combined objective.
    entropy_unit : {"bits", "nats"}, default "bits"
        The unit of H.
    controller_actions : sequence of str, optional
        The actions the controller chooses among (default: all the product's).
    max_nodes, max_memory : int or None, int or "auto" or None
        The budgets of a graph built here (:func:`~exact.engines.graph.compiled.compile_graph`).
    graph : SequenceGraph, optional
        A :func:`belief_graph` of the same product, horizon and actions, to reuse (e.g. for many alphas).

    Returns
    -------
    OptimalPolicy
        The optimum, the H and P of the optimal controller, and its decision at every belief node.

    Raises
    ------
    exact.errors.InvalidArgument
        An unknown objective, a non-finite alpha, an unknown entropy unit, a horizon out of range, controller
        actions the product lacks, or a ``graph`` that is not the belief graph of this problem.
    exact.errors.EnumerationTooLarge
        The belief graph exceeds ``max_nodes`` or ``max_memory``.

    Examples
    --------
    The paper's example at T = 3: min H - P, and the ends of the (P, H) front:

    >>> import exact
    >>> product = exact.load_example("uav-ground-robot").product
    >>> best = exact.optimal_policy(product, 3, alpha=1.0)
    >>> round(best.value, 6), round(best.entropy_bits, 6), round(best.success_probability, 6)
    (0.192505, 0.667505, 0.475)
    >>> for objective in ("entropy", "success"):
    ...     end = exact.optimal_policy(product, 3, objective=objective, graph=best.graph)
    ...     print(objective, round(end.entropy_bits, 6), round(end.success_probability, 6))
    entropy 0.647546 0.275
    success 1.0 0.66
    """
    if objective not in OBJECTIVES:
        raise InvalidArgument(f"unknown objective {objective!r} (known: {', '.join(OBJECTIVES)})")
    alpha = real_number(alpha, "alpha")
    check_entropy_unit(entropy_unit)
    horizon = product_convention(product).check_horizon(horizon)
    if graph is None:
        graph = belief_graph(
            product, horizon, controller_actions=controller_actions, max_nodes=max_nodes, max_memory=max_memory
        )
    else:
        _check_graph(graph, product, horizon, controller_action_names(product, controller_actions))
    scale = 1.0 / LN2 if entropy_unit == "bits" else 1.0
    # (score, tie-break) as linear forms in (H nats, P): minimised, lexicographically within TIE_TOLERANCE
    forms = {
        "combined": ((scale, -alpha), (0.0, -1.0)),
        "success": ((0.0, -1.0), (scale, 0.0)),
        "entropy": ((scale, 0.0), (0.0, -1.0)),
    }[objective]
    decisions, to_go = _backward_pass(graph, np.array(forms[0]), np.array(forms[1]))
    entropy_nats, success = (float(v) for v in to_go[0][0])
    value = {"combined": scale * entropy_nats - alpha * success, "success": success, "entropy": scale * entropy_nats}
    return OptimalPolicy(
        objective=objective,
        alpha=alpha,
        entropy_unit=entropy_unit,
        value=value[objective],
        entropy_nats=entropy_nats,
        success_probability=success,
        horizon=graph.horizon,
        convention=graph.convention,
        nodes=graph.nodes,
        actions=graph.controller.actions,
        decisions=decisions,
        to_go=to_go,
        graph=graph,
    )


def _check_graph(graph: SequenceGraph, product: ProductPOMDP, horizon: int, actions: tuple[str, ...]) -> None:
    if (
        graph.product is not product
        or graph.horizon != horizon
        or graph.controller.actions != actions
        or graph.controller.n_memory != 1
    ):
        raise InvalidArgument(
            "graph is not the belief graph (K = 0) of this product, horizon and controller "
            "actions; build it with belief_graph(product, horizon, controller_actions=...)"
        )


def _backward_pass(
    graph: SequenceGraph, score: NDArray[np.float64], tie: NDArray[np.float64]
) -> tuple[tuple[NDArray[np.intp], ...], tuple[NDArray[np.float64], ...]]:
    """The min-plus backward pass (module docstring): per decision, the chosen action of every node and its (H nats,
    P) to go, choosing per node the group of least ``score`` . (H, P), ties broken by ``tie`` . (H, P)."""
    n_actions = len(graph.controller.actions)
    decisions, to_go = [], []
    values: NDArray[np.float64] | None = None
    for t in reversed(range(len(graph.layers))):
        layer = graph.layers[t]
        if values is None:
            leaf = layer.leaf
            if leaf is None:
                raise AssertionError("the last decision of a belief graph without its leaf sums")
            group_values = leaf[:, :2]  # (H nats, P) per group
        else:
            group_values = _transition(graph, t) @ values
        chosen = _best_groups(graph, t, group_values @ score, group_values @ tie)
        values = group_values[chosen]
        decisions.append((layer.group_key[chosen] % n_actions).astype(np.intp))
        to_go.append(values)
    return tuple(reversed(decisions)), tuple(reversed(to_go))


def _best_groups(
    graph: SequenceGraph, t: int, score: NDArray[np.float64], tie: NDArray[np.float64]
) -> NDArray[np.intp]:
    """Per node of decision t, the group of least ``score``; within :data:`TIE_TOLERANCE` of it, of least ``tie``;
    then the first (the lowest action index: groups are sorted by node, then action)."""
    layer = graph.layers[t]
    starts = layer.group_start
    candidate = score <= np.minimum.reduceat(score, starts)[layer.group_node] + TIE_TOLERANCE
    masked = np.where(candidate, tie, np.inf)
    candidate &= masked <= np.minimum.reduceat(masked, starts)[layer.group_node] + TIE_TOLERANCE
    index = np.where(candidate, np.arange(layer.n_groups), layer.n_groups)
    return np.minimum.reduceat(index, starts)


__all__ = [
    "OBJECTIVES",
    "TIE_TOLERANCE",
    "OptimalPolicy",
    "belief_graph",
    "controller_action_names",
    "optimal_policy",
]
