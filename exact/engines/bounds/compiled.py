"""Certified intervals beyond the exact reach: H(C | Y) between two bounds, P(W_T = 1) and P(C = c) exact.

The sequence graph (:mod:`exact.engines.graph.compiled`) is built layer by layer, but at most N nodes a layer are
kept; the others are *cut* (:func:`~exact.engines.bounds.build.compile_bounded`, the choice in
:mod:`exact.engines.bounds.cut`). A cut node r of decision t is a set of prefixes y_{0:t-1} with one (memory,
belief) (x_r, b_r) and probability p_r. Grouping the sequences y by their prefix,

    H(C | Y) = sum_{kept leaves y} P(y) H(C | y) + sum_{cut r} p_r H(C | Y, r),

    L_r <= H(C | Y, r) <= U_r = H(C | r)         (conditioning on the later observations cannot raise the entropy)

so [exact part + sum p_r L_r, exact part + sum p_r U_r] contains H(C | Y). The linear quantities are exact: P(W_T =
1), P(C = c) and the class distribution behind U_r follow from b_r through the closed-loop chain without branching
on observations, and L_r is the best lower term known for the secret (:mod:`exact.engines.bounds.reads`).

Merging cut prefixes keeps validity by concavity (one prefix set of equal belief is one cut node here), and keeping
more only narrows the interval: a kept node's children refine its prefix (the upper terms fall, the lower rise).
With the cut set fixed at compile time the bounds are valid at every theta (a cut is a cut, and the beliefs do not
depend on theta): :meth:`BoundedGraph.evaluate` gives the interval at any theta, and the gradient of the upper
bound of H - alpha P (the masses through the kept graph, by Lemma 1, and Phi, by the adjoint of its recursion).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ...errors import InvalidArgument
from ...model.controllers import FiniteStateController
from ...model.product import ProductPOMDP
from ...model.time import TimeConvention
from ..graph.layers import GraphLayer, transpose_times
from ..operators import StepOperators, check_engine_arguments
from ..result import LN2, ResultFields
from .cut import CutLayer
from .reads import (
    ClosedLoopReads,
    FloatArray,
    IndexArray,
    closed_loop_reads,
    lump_matrix,
    read_masks,
    select_rows,
    unit_terms,
)


@dataclass(frozen=True)
class BoundedEvaluation(ResultFields[float]):
    """A certified interval for H(C | Y) and the exact linear quantities at one theta, from a bounded graph.

    lower <= H(C | Y) <= upper, with lower = the exact part + sum_r p_r L_r and upper = the exact part + sum_r p_r
    H(C | r) over the cut nodes r (module docstring); P(W_T = 1) and P(C = c) are exact to float rounding.

    Attributes
    ----------
    entropy_nats_lower, entropy_nats_upper : float
        The interval for H(C | Y), in nats (``entropy_lower`` / ``entropy_upper``: in ``entropy_unit``).
    success_probability : float
        P(W_T = 1).
    secret_probability : float
        P(C = class 0) (P(Z_T = 1) for the bit).
    class_probabilities, class_names : tuple
        P(C = c) per class, and the classes' names.
    residual_mass : float
        The probability of the cut prefixes.
    total_probability : float
        sum_y P(y) over kept and cut prefixes (1 up to rounding).
    horizon, convention
        T and the :class:`~exact.model.time.TimeConvention`.
    bound, kept_per_layer : int
        The N asked for and the nested level used (:func:`~exact.engines.bounds.cut.nested_levels`).
    nodes, cut_nodes : int
        The kept and the cut nodes.
    exact : bool
        Nothing was cut: lower = upper = the exact value.
    rule : str
        The cut rule.
    residual_entropy_nats : float
        sum_r p_r H(C | r): what the cut nodes add to the upper bound (the width a lower term of 0 would give).
    alpha, entropy_unit
        The objective's weight and the unit of ``entropy_lower``, ``width`` and the objectives.
    entropy_gradient_nats_upper, success_gradient : ndarray or None
        The gradients of the upper bound of H (nats) and of P (None when not asked for).

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> controller = problem.controller(1)
    >>> graph = exact.compile_bounded(problem.product, controller, 3, 4)
    >>> ev = graph.evaluate(controller.zero_parameters())
    >>> print(f"{ev.entropy_bits_lower:.6f} <= H <= {ev.entropy_bits_upper:.6f}, P = {ev.success_probability:.6f}")
    0.742003 <= H <= 0.853115, P = 0.296296
    >>> print(f"width {ev.width:.6f} bits, cut mass {ev.residual_mass:.6f}, exact: {ev.exact}")
    width 0.111111 bits, cut mass 0.111111, exact: False
    """

    entropy_nats_lower: float
    entropy_nats_upper: float
    residual_mass: float
    total_probability: float
    bound: int
    kept_per_layer: int
    nodes: int
    cut_nodes: int
    exact: bool
    rule: str
    residual_entropy_nats: float = 0.0
    entropy_gradient_nats_upper: np.ndarray | None = field(default=None, repr=False)
    success_gradient: np.ndarray | None = field(default=None, repr=False)

    @property
    def entropy_bits_lower(self) -> float:
        return self.entropy_nats_lower / LN2

    @property
    def entropy_bits_upper(self) -> float:
        return self.entropy_nats_upper / LN2

    def _unit(self, nats: float) -> float:
        return nats / LN2 if self.entropy_unit == "bits" else nats

    @property
    def entropy_lower(self) -> float:
        """The lower bound in ``entropy_unit``."""
        return self._unit(self.entropy_nats_lower)

    @property
    def entropy_upper(self) -> float:
        return self._unit(self.entropy_nats_upper)

    @property
    def width(self) -> float:
        """upper - lower in ``entropy_unit``."""
        return self.entropy_upper - self.entropy_lower

    @property
    def objective_lower(self) -> float:
        """H - alpha P with H at its lower bound (P exact)."""
        return self.entropy_lower - self.alpha * self.success_probability

    @property
    def objective_upper(self) -> float:
        return self.entropy_upper - self.alpha * self.success_probability

    @property
    def objective_gradient_upper(self) -> np.ndarray | None:
        """grad (upper H - alpha P), H in ``entropy_unit``, where the gradients were computed."""
        if self.entropy_gradient_nats_upper is None or self.success_gradient is None:
            return None
        scale = 1 / LN2 if self.entropy_unit == "bits" else 1.0
        return self.entropy_gradient_nats_upper * scale - self.alpha * self.success_gradient

    def to_dict(self) -> dict:
        """Plain JSON-ready dict."""
        out = {
            "entropy_bits_lower": self.entropy_bits_lower,
            "entropy_bits_upper": self.entropy_bits_upper,
            "entropy_nats_lower": self.entropy_nats_lower,
            "entropy_nats_upper": self.entropy_nats_upper,
            "width": self.width,
            "objective_lower": self.objective_lower,
            "objective_upper": self.objective_upper,
            "success_probability": self.success_probability,
            "secret_probability": self.secret_probability,
            "class_probabilities": dict(zip(self.class_names, self.class_probabilities, strict=True)),
            "residual_mass": self.residual_mass,
            "residual_entropy_nats": self.residual_entropy_nats,
            "total_probability": self.total_probability,
            "exact": self.exact,
            "bound": self.bound,
            "kept_per_layer": self.kept_per_layer,
            "nodes": self.nodes,
            "cut_nodes": self.cut_nodes,
            "rule": self.rule,
            "alpha": self.alpha,
            "entropy_unit": self.entropy_unit,
            "horizon": self.horizon,
            "convention": self.convention.value,
            "engine": "bounded",
        }
        gradient = self.objective_gradient_upper
        if gradient is not None:
            out["objective_gradient_upper"] = gradient.tolist()
        return out


@dataclass
class _Sums:
    """What the forward pass of :meth:`BoundedGraph.evaluate` adds up: the cut nodes' terms (``lower``, ``upper``,
    ``success``, ``classes``, ``residual`` mass), and per layer the group masses, the cut masses and their terms."""

    lower: float = 0.0
    upper: float = 0.0
    success: float = 0.0
    residual: float = 0.0
    classes: FloatArray = field(default_factory=lambda: np.zeros(0))
    group_masses: list[FloatArray] = field(default_factory=list)
    cut_masses: list[FloatArray] = field(default_factory=list)
    terms: list[dict[str, FloatArray]] = field(default_factory=list)


class BoundedGraph:
    """A bounded sequence graph: the kept layers and the cut nodes, evaluated at any theta.

    The kept layers are :class:`~exact.engines.graph.compiled.GraphLayer` s (the last with its leaf sums); the cut
    nodes are a :class:`~exact.engines.bounds.cut.CutLayer` per decision 1..last-1. Built by
    :func:`~exact.engines.bounds.build.compile_bounded`; :meth:`evaluate` gives the certified interval
    lower <= H(C | Y) <= upper (module docstring) with P(W_T = 1) and P(C = c) exact.

    Parameters
    ----------
    product : ProductPOMDP
        The product POMDP.
    controller : FiniteStateController
        The controller whose memory structure the graph follows.
    horizon : int
        The horizon T.
    layers : list of GraphLayer
        The kept layers, the last with its leaf sums.
    cuts : list of CutLayer
        The cut nodes of decisions 1 .. last - 1.
    bound, kept : int
        The N asked for and the nodes a layer kept (the nested level used).
    rule : str
        The cut rule that chose the kept nodes.
    lumps : ndarray or None
        The lump of each product state for an initial-state secret
        (:func:`~exact.engines.bounds.reads.initial_secret_lumps`).
    ops : StepOperators
        The operators of the build.
    lower_depth : int
        The decisions an end secret's lower terms solve exactly.

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> controller = problem.controller(1)
    >>> graph = exact.compile_bounded(problem.product, controller, 3, 4)
    >>> graph
    BoundedGraph(horizon=3, convention='observe-last', bound=4, kept_per_layer=4, nodes=25, cut_nodes=1)
    >>> ev = graph.evaluate(controller.zero_parameters(), gradient=True)
    >>> print(f"[{ev.entropy_bits_lower:.6f}, {ev.entropy_bits_upper:.6f}] bits")
    [0.742003, 0.853115] bits
    >>> ev.objective_gradient_upper.shape == controller.parameter_shape
    True
    """

    def __init__(
        self,
        product: ProductPOMDP,
        controller: FiniteStateController,
        horizon: int,
        layers: list[GraphLayer],
        cuts: list[CutLayer],
        *,
        bound: int,
        kept: int,
        rule: str,
        lumps: IndexArray | None,
        ops: StepOperators,
        lower_depth: int = 0,
    ) -> None:
        self.product, self.controller, self.horizon = product, controller, int(horizon)
        self.convention = TimeConvention(product.convention)
        self.layers, self.cuts = layers, cuts
        self.bound, self.kept_per_layer, self.rule = bound, kept, rule
        self.lumps = lumps
        self.lower_depth = lower_depth
        self._ops = ops
        #: the build's projected peak resident bytes, the process's own at the start included (None when no layer
        #: had :data:`~exact.engines.bounds.build.PROJECT_FROM_PARENTS` parents)
        self.projected_bytes: float | None = None
        self._class_masks = np.ascontiguousarray(read_masks(product)[:-1].T)
        self._lump_matrix = lump_matrix(lumps)

    @property
    def nodes(self) -> int:
        """The kept nodes, over all layers."""
        return sum(layer.n_nodes for layer in self.layers)

    @property
    def cut_nodes(self) -> int:
        """The cut nodes, over all layers."""
        return sum(cut.n_nodes for cut in self.cuts)

    @property
    def exact(self) -> bool:
        """Whether nothing was cut (the interval is then the exact value)."""
        return self.cut_nodes == 0

    @property
    def nbytes(self) -> int:
        """The bytes of the stored arrays."""
        return sum(a.nbytes for layer in self.layers for a in layer.arrays().values()) + sum(
            cut.nbytes for cut in self.cuts
        )

    def __repr__(self) -> str:
        return (
            f"BoundedGraph(horizon={self.horizon}, convention={self.convention.value!r}, bound={self.bound:,}, "
            f"kept_per_layer={self.kept_per_layer:,}, nodes={self.nodes:,}, cut_nodes={self.cut_nodes:,})"
        )

    def reads(self, psi: FloatArray) -> ClosedLoopReads:
        """Phi and ell at action probabilities ``psi`` (:func:`~exact.engines.bounds.reads.closed_loop_reads`)."""
        return closed_loop_reads(
            self._ops,
            self.product,
            self.controller,
            self.horizon,
            psi,
            initial_secret=self.lumps is not None,
            lower_depth=self.lower_depth,
        )

    def cut_terms(self, t: int, cut: CutLayer, reads: ClosedLoopReads | None) -> dict[str, FloatArray]:
        """Per unit mass of each cut node of decision t: ``classes`` (n, k), ``success``, ``upper``, ``lower``."""
        if cut.beliefs is not None:
            return unit_terms(cut.beliefs, cut.memory, t, reads, self._class_masks, self._lump_matrix)
        if cut.classes is None or cut.upper is None or cut.lower is None:
            raise InvalidArgument("a cut layer holds either its nodes' beliefs or their classes, upper and lower terms")
        return {"classes": cut.classes, "success": np.zeros(cut.n_nodes), "upper": cut.upper, "lower": cut.lower}

    def evaluate(
        self, theta: FloatArray, *, alpha: float = 1.0, entropy_unit: str = "bits", gradient: bool = False
    ) -> BoundedEvaluation:
        """The interval for H(C | Y) and the exact P(W_T = 1) and P(C = c) at ``theta``.

        Parameters
        ----------
        theta : ndarray
            The controller's parameters.
        alpha : float
            The weight of P in the objective H - alpha P.
        entropy_unit : {"bits", "nats"}
            The unit of the evaluation's ``entropy_lower``, ``width`` and objectives.
        gradient : bool
            Also the gradients of the upper bound of H and of P.

        Returns
        -------
        BoundedEvaluation
        """
        check_engine_arguments(self.product, None, self.horizon, alpha, entropy_unit, "true")
        psi = self.controller.action_probabilities(theta)
        needs_reads = any(cut.beliefs is not None for cut in self.cuts) or gradient
        reads = self.reads(psi) if needs_reads and self.cuts and self.cut_nodes else None
        sums = self._forward(psi.ravel(), reads)
        last = self.layers[-1]
        leaf, leaf_classes = last.leaf_totals(sums.group_masses[-1])
        exact_h = float(leaf[0])
        classes = sums.classes + leaf_classes
        grad_h = grad_p = None
        if gradient:
            grad_h, grad_p = self._gradients(theta, psi, sums, reads)
        return BoundedEvaluation(
            entropy_nats_lower=exact_h + sums.lower,
            entropy_nats_upper=exact_h + sums.upper,
            success_probability=sums.success + float(leaf[1]),
            secret_probability=float(classes[0]),
            class_probabilities=tuple(classes.tolist()),
            class_names=self.product.secret_classes.names,
            residual_mass=sums.residual,
            total_probability=float(leaf[3]) + sums.residual,
            horizon=self.horizon,
            convention=self.convention,
            bound=self.bound,
            kept_per_layer=self.kept_per_layer,
            nodes=self.nodes,
            cut_nodes=self.cut_nodes,
            exact=self.exact,
            rule=self.rule,
            residual_entropy_nats=sums.upper,
            alpha=float(alpha),
            entropy_unit=entropy_unit,
            entropy_gradient_nats_upper=grad_h,
            success_gradient=grad_p,
        )

    def _forward(self, flat: FloatArray, reads: ClosedLoopReads | None) -> _Sums:
        """The masses through the kept layers, and the cut nodes' terms added at their masses."""
        sums = _Sums(classes=np.zeros(self.product.secret_classes.k))
        mass = np.ones(1)
        for t, (layer, cut) in enumerate(zip(self.layers[:-1], self.cuts, strict=True)):
            M = layer.node_values(mass) * flat[layer.group_key]
            sums.group_masses.append(M)
            m, terms = np.zeros(0), {}
            if cut.n_nodes:
                m = transpose_times(cut.transition, M)
                terms = self.cut_terms(t + 1, cut, reads)
                sums.lower += float(m @ terms["lower"])
                sums.upper += float(m @ terms["upper"])
                sums.success += float(m @ terms["success"])
                sums.classes += m @ terms["classes"]
                sums.residual += float(m.sum())
            sums.cut_masses.append(m)
            sums.terms.append(terms)
            mass = transpose_times(layer.transition, M)
        last = self.layers[-1]
        sums.group_masses.append(last.node_values(mass) * flat[last.group_key])
        return sums

    def _gradients(
        self, theta: FloatArray, psi: FloatArray, sums: _Sums, reads: ClosedLoopReads | None
    ) -> tuple[FloatArray, FloatArray]:
        """grad of the upper bound of H (nats) and of P(W_T = 1): Lemma 1 on the kept graph, whose cut children
        carry their per-unit (upper, success), plus the adjoint of Phi for the cut terms' own dependence on theta."""
        flat = psi.ravel()
        last = self.layers[-1]
        tables = np.zeros((flat.size, 2))
        leaf_values = last.leaf  # (q H nats, P(W_T = 1)) per group
        assert leaf_values is not None  # the last layer holds its leaf sums
        np.add.at(tables, last.group_key, sums.group_masses[-1][:, None] * leaf_values)
        to_go = np.zeros((last.n_nodes, 2))
        np.add.at(to_go, last.group_node, flat[last.group_key][:, None] * leaf_values)
        for t in range(len(self.layers) - 2, -1, -1):
            layer, cut, terms = self.layers[t], self.cuts[t], sums.terms[t]
            assert layer.transition is not None  # a layer before the last has its edges
            S = np.asarray(layer.transition @ to_go)
            if cut.n_nodes:
                S = S + np.asarray(cut.transition @ np.column_stack([terms["upper"], terms["success"]]))
            np.add.at(tables, layer.group_key, sums.group_masses[t][:, None] * S)
            to_go = np.zeros((layer.n_nodes, 2))
            np.add.at(to_go, layer.group_node, flat[layer.group_key][:, None] * S)
        weights_h = tables[:, 0].reshape(psi.shape)
        weights_p = tables[:, 1].reshape(psi.shape)
        if reads is not None and any(cut.beliefs is not None and cut.n_nodes for cut in self.cuts):
            adj_h, adj_p = self._read_adjoints(sums, reads)
            weights_h = weights_h + reads.psi_weights(adj_h)
            weights_p = weights_p + reads.psi_weights(adj_p)
        if hasattr(self.controller, "score_gradients"):
            grad_h, grad_p = self.controller.score_gradients(theta, [weights_h, weights_p], psi=psi)
            return grad_h, grad_p
        return self.controller.score_gradient(theta, weights_h), self.controller.score_gradient(theta, weights_p)

    def _read_adjoints(
        self, sums: _Sums, reads: ClosedLoopReads
    ) -> tuple[list[FloatArray | None], list[FloatArray | None]]:
        """d(sum_r m_r U_r) / d Phi_t and d(sum_r m_r w_r) / d Phi_t per decision (None where nothing is cut)."""
        D = len(self.layers)
        M, N = reads.psi.shape[0], self.product.n_states
        k = self.product.secret_classes.k
        J = k + 1
        adj_h: list[FloatArray | None] = [None] * D
        adj_p: list[FloatArray | None] = [None] * D
        for t, (cut, m, terms) in enumerate(zip(self.cuts, sums.cut_masses, sums.terms, strict=True)):
            if not cut.n_nodes or cut.beliefs is None:
                continue
            g = np.zeros((cut.n_nodes, J))
            p = terms["classes"]
            if self._lump_matrix is None:
                with np.errstate(divide="ignore"):
                    g[:, :k] = np.where(p > 0, -np.log(np.where(p > 0, p, 1.0)) - 1.0, 0.0)
            g *= m[:, None]
            gp = np.zeros((cut.n_nodes, J))
            gp[:, k] = m
            ah, ap = np.zeros((M, N, J)), np.zeros((M, N, J))
            for x in np.unique(cut.memory):
                rows = np.flatnonzero(cut.memory == x)
                B = select_rows(cut.beliefs, rows)
                ah[x] = np.asarray(B.T @ g[rows])
                ap[x] = np.asarray(B.T @ gp[rows])
            adj_h[t + 1], adj_p[t + 1] = ah, ap
        return adj_h, adj_p


__all__ = ["BoundedEvaluation", "BoundedGraph"]
