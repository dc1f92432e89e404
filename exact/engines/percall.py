"""The per-call engines: exact H(C | Y), P(W_T = 1) and their gradients when the observer's beliefs depend on theta.
Derivation: docs/secrets.md, "Beliefs that depend on theta".

Two settings make the observer's posterior a function of theta, so that no graph can be compiled once:

- ``observer="observations"``: Y is the observation sequence only; the actions are hidden and summed over;
- a controller on the product state (:class:`~exact.model.controllers.StateController`, psi_theta(a | v)): the factor
  psi(a | v) does not cancel in the posterior, in either observer mode.

A node of decision t is (memory x, unnormalised forward vector f) (x = 0 for a state controller; for a
finite-state controller x is a function of the observations, so the observer knows it). One step maps f, for the
observer's symbol y_t = (a, o) or o, to

    f' = sum_{a in A(y_t)} (f * w_a * E(o | ., a)) T^a       (no T^a at the last decision under observe-last)

with w_a = psi(a | x) (a number) or psi(a | .) (a vector over states), A(y_t) = {a} or every action. At a leaf the
read vector r = f' gives V(r) = -sum_c m_c log(m_c / sum m) (m_c = r's mass in class c) and P(W, y) = r . F.

Every map is linear in f and V is homogeneous of degree one in r, so the value-to-go of a node is homogeneous of
degree one in f and its gradient (the adjoint) homogeneous of degree zero: prefixes with the same memory and
the same normalised belief share their adjoint, and the merged engine (``merge=True``, engine ``"per-call"``)
merges them as :func:`exact.engines.graph.merge.merge_keys` does, at each call (the beliefs are theta's). The
reverse pass carries the adjoints g = dV / d f:

    g(node) = sum_{edges} sum_{a in A(y)} w_a * E(o | ., a) * (T^a g(child)),
    dV / d psi(a | x) += sum_{edges at x} (f * E(o | ., a)) . (T^a g(child))       (finite-state controller)
    dV / d psi(a | v) += sum_{edges} f(v) E(o | v, a) (T^a g(child))(v)             (state controller)

with the leaf adjoints dV / dr(v) = -log p_{c(v)} (0 where p_c = 0) and d(r . F) / dr = F, and the gradient in
theta is ``controller.score_gradient(theta, psi * dV/dpsi)`` (d psi(a|r) / d theta = psi(a|r) d log psi(a|r) / d
theta). ``merge=False`` (engine ``"per-call-tree"``) keeps one node per prefix: the same passes without merging.
In the paper's setting (actions observed, a finite-state controller) both equal the compiled graph.
"""

from __future__ import annotations

import math

import numpy as np

from .._validation import parameter_array, shown, whole_number
from ..errors import EnumerationTooLarge, InvalidArgument
from ..model.controllers import FiniteStateController
from ..model.product import ProductPOMDP
from ..model.tabular import controller_reads
from ..model.time import TimeConvention
from .graph.budgets import DEFAULT_MAX_NODES, log_total_nodes
from .graph.merge import merge_keys
from .operators import (
    ClosedLoopOperators,
    FloatArray,
    IndexArray,
    categorical_entropy_nats,
    check_engine_arguments,
    format_log_size,
)
from .result import Evaluation

OBSERVERS = ("observations+actions", "observations")
DEFAULT_OBSERVER = "observations+actions"
#: One layer of a pass: ``beliefs``, ``mass``, ``memory`` of its nodes; ``parent``, ``symbol`` (and ``child``) of
#: its edges.
Layer = dict[str, np.ndarray]


def check_observer(observer: object) -> str:
    """``observer`` if it is one of :data:`OBSERVERS`, else :class:`~exact.errors.InvalidArgument` naming them."""
    if not isinstance(observer, str) or observer not in OBSERVERS:
        raise InvalidArgument(f"observer must be one of {', '.join(map(repr, OBSERVERS))}; got {shown(observer)}")
    return observer


def beliefs_depend_on_theta(controller: FiniteStateController, observer: str) -> bool:
    """Whether the observer's posterior depends on theta: hidden actions, or a controller on the product state."""
    return check_observer(observer) == "observations" or controller_reads(controller) == "state"


class PerCallPasses(ClosedLoopOperators):
    """The forward and reverse passes of one (product, controller, horizon, observer) (module docstring), on the
    operators of :class:`~exact.engines.operators.ClosedLoopOperators`."""

    def __init__(
        self,
        product: ProductPOMDP,
        controller: FiniteStateController,
        horizon: int,
        observer: str,
        merge: bool,
        max_nodes: int | None,
    ) -> None:
        super().__init__(product, controller, horizon, allow_state=True)
        self.product, self.controller, self.observer, self.merge = product, controller, observer, merge
        self.by_state = controller_reads(controller) == "state"
        self.class_of = product.secret_classes.class_of
        self.masks = self.read_masks.T  # (N, k + 1)
        self.final = product.final.astype(float)
        self.max_nodes = max_nodes
        # the observer's symbols: (action i, o) or o alone; symbol_actions[s] = the actions it sums over
        A = len(self.act)
        if observer == "observations+actions":
            self.symbol_obs = np.tile(np.arange(self.O), A)
            self.symbol_actions = [[i] for i in range(A) for _ in range(self.O)]
        else:
            self.symbol_obs = np.arange(self.O)
            self.symbol_actions = [list(range(A))] * self.O

    def weights(self, psi: FloatArray, memory: IndexArray, i: int) -> FloatArray:
        """w_{a_i} per node: psi(a_i | x_n) as an (n, 1) column, or psi(a_i | .) as a (1, N) row."""
        return psi[None, :, i] if self.by_state else psi[memory, i][:, None]

    def pushed(self, beliefs: FloatArray, memory: IndexArray, psi: FloatArray, t: int, s: int) -> FloatArray:
        """L_y(b) for symbol s and every row b of ``beliefs``: sum_{a in A(s)} (b * w_a * E(o|., a)) T^a."""
        moves = self.moves(t)
        o = self.symbol_obs[s]
        child = np.zeros_like(beliefs)
        for i in self.symbol_actions[s]:
            a = self.act[i]
            block = beliefs * self.weights(psi, memory, i) * self.emission_rows[a, o]
            child += self.moved(block, a) if moves else block
        return child

    def step(self, beliefs: FloatArray, memory: IndexArray, psi: FloatArray, t: int) -> FloatArray:
        """child[n, s] = the unnormalised child of node n's belief under symbol s (per unit mass of node n)."""
        return np.stack([self.pushed(beliefs, memory, psi, t, s) for s in range(len(self.symbol_obs))], axis=1)

    def symbol_of(self, actions: IndexArray, observations: IndexArray) -> IndexArray:
        """The observer's symbol of each (controller action index, observation) pair."""
        return actions * self.O + observations if self.observer == "observations+actions" else observations

    def forward(self, psi: FloatArray) -> tuple[list[Layer], FloatArray, np.ndarray]:
        """The layers (beliefs, masses, memory, edges (parent, symbol, child node)), the read vectors r of the
        last layer's edges (per unit parent mass) and the sequence counts of its nodes."""
        beliefs = self.product.initial[None, :].copy()
        mass: np.ndarray = np.ones(1)
        counts: np.ndarray = np.ones(1)
        memory = np.array([0 if self.by_state else self.controller.initial_memory])
        layers: list[Layer] = []
        sizes = [1]
        for t in range(self.decisions):
            child = self.step(beliefs, memory, psi, t)
            q = child.sum(axis=2)
            parent, symbol = np.nonzero(q > 0)
            vectors = child[parent, symbol]
            if t == self.decisions - 1:
                layers.append(dict(beliefs=beliefs, mass=mass, memory=memory, parent=parent, symbol=symbol))
                return layers, vectors, counts
            vectors /= q[parent, symbol][:, None]
            obs = self.symbol_obs[symbol]
            child_memory = (
                np.zeros(len(parent), dtype=np.intp)
                if self.by_state
                else self.controller.memory_update[memory[parent], obs]
            )
            if self.merge:
                node, first = merge_keys(child_memory, vectors)
            else:
                node, first = np.arange(len(parent)), np.arange(len(parent))
            n = len(first)
            layers.append(dict(beliefs=beliefs, mass=mass, memory=memory, parent=parent, symbol=symbol, child=node))
            mass = np.bincount(node, weights=mass[parent] * q[parent, symbol], minlength=n)
            counts = np.bincount(node, weights=counts[parent], minlength=n)
            beliefs, memory = vectors[first], child_memory[first]
            sizes.append(n)
            self.check_budget(sizes, t)
        raise AssertionError("unreachable")  # pragma: no cover

    def check_budget(self, sizes: list[int], t: int) -> None:
        """Raise :class:`~exact.errors.EnumerationTooLarge` when the layers built (``sizes``) and those projected
        after decision t exceed ``max_nodes``."""
        if self.max_nodes is None:
            return
        log_total = log_total_nodes(sizes, self.decisions - 2 - t)
        if sum(sizes) > self.max_nodes or log_total > math.log(self.max_nodes):
            raise EnumerationTooLarge(
                f"the per-call engine at horizon {self.decisions} decisions would build about "
                f"{format_log_size(log_total)} nodes (layer {t + 1} has {sizes[-1]:,}), over the budget of "
                f"{self.max_nodes:,} (max_nodes); use a smaller horizon or memory, the sampled estimators, or "
                f"raise max_nodes (None lifts it)",
                estimate=math.exp(min(log_total, 709)),
                budget=self.max_nodes,
            )

    def read(self, reads: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """For read vectors r (rows): their mass m_c in each class, in F and in all, and the adjoint of V(r) =
        -sum_c m_c log(m_c / sum m), dV/dr(v) = -log p_{c(v)} (0 where p_c = 0), as (rows, N)."""
        split = reads @ self.masks  # (E, k + 1): per class, then F
        classes, final = split[:, : self.classes], split[:, self.classes]
        total = classes.sum(axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            log_posterior = np.where(classes > 0, np.log(classes / total[:, None]), 0.0)  # (E, k)
        return classes, final, total, -log_posterior[:, self.class_of]

    def along(
        self, psi: FloatArray, symbols: IndexArray, observations: IndexArray
    ) -> tuple[list[Layer], FloatArray, FloatArray]:
        """The forward pass restricted to M given sequences (``symbols[k, t]``, ``observations[k, t]``), one node
        each: the layers, each with its mass P(y_{0:t-1}) / P(y) (so that :meth:`backward` gives d/dtheta [.] /
        P(y)), the steps P(y_t | y_{0:t-1}) as (D, M) and the read vectors r of the sequences."""
        M, D = symbols.shape
        beliefs = np.broadcast_to(self.product.initial, (M, self.N)).copy()
        memory = np.full(M, 0 if self.by_state else self.controller.initial_memory, dtype=np.intp)
        layers: list[Layer] = []
        steps = []
        for t in range(D):
            child = np.zeros_like(beliefs)
            for symbol in np.unique(symbols[:, t]):
                rows = symbols[:, t] == symbol
                child[rows] = self.pushed(beliefs[rows], memory[rows], psi, t, int(symbol))
            layers.append(
                dict(beliefs=beliefs, memory=memory, parent=np.arange(M), symbol=symbols[:, t], child=np.arange(M))
            )
            steps.append(child.sum(axis=1))  # P(y_t | y_{0:t-1})
            if t < D - 1:
                beliefs = child / steps[-1][:, None]
                if not self.by_state:
                    memory = self.controller.memory_update[memory, observations[:, t]]
        table = np.array(steps)
        if np.any(table <= 0):
            raise InvalidArgument("a given sequence has probability 0 under theta")
        to_go = np.cumprod(table[::-1], axis=0)[::-1]  # prod_{s >= t} P(y_s | y_{0:s-1}) = P(y) / P(y_{0:t-1})
        for layer, rest in zip(layers, to_go, strict=True):
            layer["mass"] = 1.0 / rest
        return layers, table, child

    def backward(
        self, psi: FloatArray, layers: list[Layer], child_adjoint: FloatArray, *, per_node: bool = False
    ) -> FloatArray:
        """dV/dpsi for J values V (e.g. H and P(W)) from their adjoints at the last layer's edges (edges, N, J):
        the reverse pass of the module docstring. Returns (rows of psi, actions, J); with ``per_node`` (layers of
        one node a sequence, as :func:`sequence_terms` builds), the table of each node apart, (nodes, rows,
        actions, J)."""
        J = child_adjoint.shape[2]
        grad_psi = np.zeros(((len(layers[0]["beliefs"]),) if per_node else ()) + psi.shape + (J,))
        for t in range(len(layers) - 1, -1, -1):
            layer = layers[t]
            moves = self.moves(t)
            parent, symbol = layer["parent"], layer["symbol"]
            g = child_adjoint if t == len(layers) - 1 else child_adjoint[layer["child"]]
            beliefs, mass, memory = layer["beliefs"], layer["mass"], layer["memory"]
            adjoint = np.zeros((len(beliefs), self.N, J))
            obs = self.symbol_obs[symbol]
            for i in range(len(self.act)):
                edges = np.flatnonzero([i in self.symbol_actions[s] for s in symbol])
                if not edges.size:
                    continue
                p = parent[edges]
                emitted = self.emission_rows[self.act[i], obs[edges]]  # (E, N)
                moved = self.moved_back(g[edges], self.act[i]) if moves else g[edges]
                back = moved * emitted[:, :, None]  # E(o|v,a) (T^a g)(v)
                w = self.weights(psi, memory[p], i)
                np.add.at(adjoint, p, w[:, :, None] * back)
                forward = beliefs[p] * mass[p][:, None]  # (E, N)
                if per_node and self.by_state:
                    np.add.at(grad_psi[:, :, i], p, forward[:, :, None] * back)
                elif per_node:
                    np.add.at(grad_psi[:, :, i], (p, memory[p]), np.einsum("ev,evk->ek", forward, back))
                elif self.by_state:
                    grad_psi[:, i] += np.einsum("ev,evk->vk", forward, back)
                else:
                    per_edge = np.einsum("ev,evk->ek", forward, back)
                    for j in range(J):
                        grad_psi[:, i, j] += np.bincount(memory[p], weights=per_edge[:, j], minlength=psi.shape[0])
            child_adjoint = adjoint
        return grad_psi


def evaluate_per_call(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: FloatArray,
    horizon: int,
    *,
    observer: str = DEFAULT_OBSERVER,
    merge: bool = True,
    convention: TimeConvention | str | None = None,
    alpha: float = 1.0,
    entropy_unit: str = "bits",
    gradient: str = "true",
    max_nodes: int | None = DEFAULT_MAX_NODES,
) -> Evaluation:
    """H(C | Y), P(W_T = 1), P(C = c), both gradients and the objective where the observer's beliefs depend on theta.

    A forward pass over the observer's symbols y_t, f' = sum_{a in A(y_t)} (f * psi(a | .) * E(o | ., a)) T^a, reads
    V(r) = -sum_c m_c log(m_c / sum m) and P(W, y) = r . F at the leaves, and a reverse pass carries the adjoints
    dV / df to dV / dpsi, then to theta by ``controller.score_gradient`` (module docstring; docs/secrets.md).

    Parameters
    ----------
    product : ProductPOMDP
        The product; its time convention is used.
    controller : FiniteStateController
        A finite-state controller, or one on the product's states (:class:`~exact.model.controllers.StateController`).
    theta : numpy.ndarray
        Its parameters.
    horizon : int
        T.
    observer : {'observations+actions', 'observations'}
        What Y holds: the paper's observations and actions, or the observations only (the actions hidden).
    merge : bool
        Merge the prefixes with the same memory and normalised belief (engine ``"per-call"``), or keep one node
        per prefix (``"per-call-tree"``).
    convention : TimeConvention, str or None
        A check only: it must be the product's.
    alpha : float
        The weight of P in the objective H - alpha P (eq. 3).
    entropy_unit : {'bits', 'nats'}
        The unit of H in ``entropy`` and ``objective``.
    gradient : {'true'}
        Only the true gradient (the authors' biased one is defined for the paper's observer and controller).
    max_nodes : int or None
        A bound on the nodes built over all layers, refused with the projection as the compiled graph's budget;
        None lifts it.

    Returns
    -------
    Evaluation
        The values and gradients, with ``observer`` and ``nodes`` (the nodes of all layers).

    Raises
    ------
    EnumerationTooLarge
        The projected nodes exceed ``max_nodes``.
    InvalidArgument
        A bad observer, horizon, unit or convention, or ``gradient='biased'``.
    InvalidModel
        A controller that does not fit the product.

    Examples
    --------
    With the actions hidden from the observer, at horizon 3 on the paper's example:

    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> c = problem.controller()
    >>> ev = evaluate_per_call(problem.product, c, c.zero_parameters(), 3, observer="observations")
    >>> print(f"{ev.entropy_bits:.6f} {ev.success_probability:.6f} {ev.sequences}")
    0.883333 0.296296 9
    """
    _, horizon = check_engine_arguments(product, convention, horizon, alpha, entropy_unit, gradient)
    check_observer(observer)
    if gradient != "true":
        raise InvalidArgument(
            "gradient='biased' (the authors' estimator) is defined for the paper's observer and "
            "controller only: use the compiled graph or the tree engine"
        )
    if max_nodes is not None:
        whole_number(max_nodes, "max_nodes", least=1)
    theta = parameter_array(theta)
    passes = PerCallPasses(product, controller, horizon, observer, bool(merge), max_nodes)
    psi = controller.action_probabilities(theta)
    layers, reads, counts = passes.forward(psi)
    last = layers[-1]
    mass = last["mass"][last["parent"]]
    classes, success, total, entropy_adjoint = passes.read(reads)
    entropy = total * categorical_entropy_nats(classes)
    leaf_adjoint = np.stack([entropy_adjoint, np.broadcast_to(passes.final, reads.shape)], axis=2)  # (E, N, 2)
    grad_psi = passes.backward(psi, layers, leaf_adjoint)
    tables = [grad_psi[..., j] * psi for j in range(2)]
    entropy_gradient, success_gradient = (controller.score_gradient(theta, w) for w in tables)
    return Evaluation(
        entropy_nats=float(mass @ entropy),
        success_probability=float(mass @ success),
        secret_probability=float(mass @ classes[:, 0]),
        entropy_gradient_nats=entropy_gradient,
        success_gradient=success_gradient,
        sequences=int(round(float(counts[last["parent"]].sum()))),
        total_probability=float(mass @ total),
        horizon=horizon,
        convention=passes.convention,
        alpha=float(alpha),
        entropy_unit=entropy_unit,
        engine="per-call" if merge else "per-call-tree",
        nodes=sum(len(layer["beliefs"]) for layer in layers),
        class_probabilities=tuple((mass @ classes).tolist()),
        class_names=product.secret_classes.names,
        observer=observer,
    )


def sequence_terms(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: FloatArray,
    horizon: int,
    observations: IndexArray,
    actions: IndexArray,
    *,
    observer: str = DEFAULT_OBSERVER,
) -> dict[str, np.ndarray]:
    """The per-sequence terms of the sampled estimators where beliefs depend on theta (:mod:`exact.engines.sampled`),
    for M sequences given by ``observations[k, t]`` and ``actions[k, t]`` (controller action indices, read only when
    the observer sees them): the passes of the module docstring restricted to these sequences, one node each.

    Returns arrays with one row per sequence k: ``class_posterior`` P(C = c | y_k), ``success_posterior``
    P(W_T = 1 | y_k), ``entropy_nats`` H(C | y_k), ``log_probability`` log P_theta(y_k), and, flattened over theta,
    ``score`` s_k = grad log P_theta(y_k) (the score of the observer's y, the actions summed over where hidden),
    ``entropy_gradient`` grad H(C | y_k) and ``success_gradient`` grad P(W_T = 1 | y_k) (the terms through the
    posterior). So grad_theta [P(y) H(C|y)] / P(y) = H(C|y_k) s_k + grad H(C|y_k), whose mean over y_k ~ P_theta is
    grad H(C | Y)."""
    passes = PerCallPasses(product, controller, int(horizon), check_observer(observer), False, None)
    psi = controller.action_probabilities(theta)
    observations, actions = np.asarray(observations, dtype=np.intp), np.asarray(actions, dtype=np.intp)
    M, D = observations.shape
    if D != passes.decisions or actions.shape != (M, D):
        raise InvalidArgument(
            f"sequence_terms needs (sequences, {passes.decisions}) observations and actions; got "
            f"{observations.shape} and {actions.shape}"
        )
    layers, steps, reads = passes.along(psi, passes.symbol_of(actions, observations), observations)
    classes, final, total, entropy_adjoint = passes.read(reads)
    adjoint = np.stack(
        [entropy_adjoint, np.broadcast_to(passes.final, reads.shape), np.ones_like(reads)], axis=2
    )  # dV/dr, dW/dr, d(sum r)/dr
    tables = passes.backward(psi, layers, adjoint, per_node=True) * psi[None, :, :, None]
    entropy_term, success_term, score = (_scores(controller, theta, tables[..., j]) for j in range(3))
    entropy = categorical_entropy_nats(classes)
    success = final / total
    return dict(
        class_posterior=classes / total[:, None],
        success_posterior=success,
        entropy_nats=entropy,
        log_probability=np.log(steps).sum(axis=0),
        score=score,
        entropy_gradient=entropy_term - entropy[:, None] * score,
        success_gradient=success_term - success[:, None] * score,
    )


def _scores(controller: FiniteStateController, theta: FloatArray, tables: FloatArray) -> FloatArray:
    """``controller.score_gradient(theta, w)`` for each table w of ``tables`` (one per sequence), flattened: one
    call of ``score_gradients`` where the controller has it."""
    many = getattr(controller, "score_gradients", None)
    if many is not None:
        grads = many(theta, tables)
    else:
        grads = np.stack([controller.score_gradient(theta, w) for w in tables])
    return np.asarray(grads).reshape(len(tables), -1)


__all__ = [
    "DEFAULT_OBSERVER",
    "OBSERVERS",
    "beliefs_depend_on_theta",
    "check_observer",
    "evaluate_per_call",
    "sequence_terms",
]
