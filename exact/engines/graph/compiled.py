"""The compiled sequence graph: built once per (product, controller memory, horizon), evaluated at any theta.

A node of decision t is (memory x_t, normalised forward vector b_t). The belief b_t is the posterior over product
states given the observed actions and observations: the policy's factors psi(a|x) cancel in its normalisation, and
x_t is a function of the observations. So the graph -- nodes, their (action) groups, the observation edges with
q = P(o | b, a) = sum_v E(o|v,a) b(v) and the children's beliefs b' = (b * E(o|.,a)) T^a / q (Prop. 1) -- and the
leaf data depend on the product, the controller's memory structure, the horizon and the convention only. Theta
enters through psi_theta(a | x) on the groups. Children with the same memory and belief are merged (as in
:func:`~exact.engines.graph.merge.merge_keys`), so the graph has as many nodes as there are distinct (t, x, b), not
one per sequence.

The arrays of a decision: :class:`~exact.engines.graph.layers.GraphLayer`; the build, chunk by chunk:
:mod:`exact.engines.graph.build`; its budgets: :mod:`exact.engines.graph.budgets`; the merge of floating-point
beliefs (by their rounded rows, every hash match verified): :mod:`exact.engines.graph.merge`; the saved file:
:mod:`exact.engines.graph.store`.

Evaluation at theta (:meth:`SequenceGraph.evaluate`): with p_g = psi(a_g | x_g),

    forward:  m(root) = 1,  M_g = m(parent_g) p_g,  m(c) = sum_g M_g Q[g, c]           (masses of prefixes)
    leaves:   H = sum_g M_g h_g,  P(W_T=1) = sum_g M_g w_g,  P(Z_T=1), sum_y P(y) likewise
    backward: S_g = sum_c Q[g, c] V(c),  V(n) = sum_{g of n} p_g S_g  (values-to-go per unit mass)
    gradient: sum_g M_g S_g grad log psi(a_g | x_g)   (Lemma 1, Props. 3 and 5, grouped by (memory, action))

which is the merged-prefix form of the tree engine's sums (:mod:`exact.engines.tree`, the oracle this module is
tested against). Every pass is a few sparse products and segment sums over stored integer arrays.

Controllers whose action probabilities can be exactly 0 (a :class:`~exact.model.tabular.TabularController`),
and softmax rows that underflow, keep their groups with zero mass: the graph never depends on theta. Actions a
controller declares unavailable (an optional boolean ``action_mask[x, a]``) have no groups.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...errors import InvalidArgument
from ...model.controllers import FiniteStateController
from ...model.product import ProductPOMDP
from ...model.time import TimeConvention, product_convention
from ..operators import check_engine_arguments, controller_action_indices
from ..result import Evaluation
from .budgets import (
    DEFAULT_MAX_NODES,
    check_budget_arguments,
    check_memory_budget,
    check_node_budget,
    memory_budget,
)
from .build import LayerBuild
from .expand import CHUNK_BYTES
from .layers import (
    Aranges,
    Array,
    GraphLayer,
    count_children,
    exact_sum,
    graph_evaluation,
    index_dtype,
    key_sums,
    node_sums,
    stored,
    times_into,
    transpose_times,
)
from .store import fingerprint, read_graph, write_graph


class SequenceGraph:
    """The theta-independent graph of merged (memory, belief) prefixes of one problem, evaluated at any theta.

    Decision t's nodes are the distinct (memory x_t, belief b_t) over the observation-action prefixes of length t,
    with b' = (b * E(o|., a)) T^a / q and q = P(o | b, a) on the edges (Prop. 1); the last decision holds each
    group's leaf sums (Prop. 4). :meth:`evaluate` computes H(C | Y), P(W_T = 1) and both gradients (Lemma 1,
    Props. 3 and 5) by one forward and one backward pass over the stored layers (module docstring).

    Built by :func:`compile_graph` (or :meth:`from_build`), saved by :meth:`save` and read back by
    :func:`load_graph`.

    Parameters
    ----------
    product : ProductPOMDP
        The product the graph was built for (in its own convention).
    controller : FiniteStateController
        A controller of the memory structure the graph was built for.
    horizon : int
        T.
    layers : list of GraphLayer
        One per decision, the last with its leaf sums.
    node_sequences : ndarray
        The sequences through each node of the last decision, every action possible (exact: Python ints as
        objects once float64 could round).
    fingerprint_ : dict
        What the graph depends on (:func:`fingerprint`).

    Attributes
    ----------
    nodes, groups : int
        The (t, memory, belief) nodes and (node, action) groups over all decisions.
    nbytes : int
        Bytes of the stored arrays.
    convention : TimeConvention
        The product's convention.

    See Also
    --------
    exact.evaluate : one call that compiles and evaluates.
    exact.evaluate_values : the values only, without a graph.

    Examples
    --------
    >>> import exact
    >>> from exact.engines.graph.compiled import compile_graph
    >>> problem = exact.load_example("uav-ground-robot")
    >>> controller = problem.controller()
    >>> graph = compile_graph(problem.product, controller, 3)
    >>> graph.nodes, graph.groups, [layer.n_nodes for layer in graph.layers]
    (28, 84, [1, 3, 5, 19])
    >>> ev = graph.evaluate(controller.zero_parameters())
    >>> print(f"{ev.entropy_bits:.6f} {ev.success_probability:.6f} {ev.objective:.6f}")
    0.843755 0.296296 0.547459
    >>> ev.sequences, ev.entropy_gradient_bits.shape == controller.zero_parameters().shape
    (294, True)
    """

    def __init__(
        self,
        product: ProductPOMDP,
        controller: FiniteStateController,
        horizon: int,
        layers: list[GraphLayer],
        node_sequences: Array,
        fingerprint_: dict[str, Any],
    ):
        self.product = product
        self.controller = controller
        self.horizon = int(horizon)
        self.convention = TimeConvention(product.convention)
        self.layers = layers
        self.fingerprint = fingerprint_
        self._node_sequences = node_sequences  # sequences through each last-layer node, all actions possible
        last = layers[-1]
        self._all_sequences = exact_sum(node_sequences[last.group_node], stored(last.leaf_sequences, "leaf_sequences"))
        self._n_keys = controller.n_memory * len(controller.actions)
        # derived, for the passes (:meth:`_passes`): 0, 1, ..., groups of the largest layer, per index dtype
        # and every group's key and the layers' slices of them (the groups of all layers in one array)
        self._aranges: Aranges = {}
        self._node_indptr = [
            np.append(layer.group_start, layer.n_groups).astype(layer.group_start.dtype) for layer in layers
        ]
        for layer in layers:
            for dtype in (layer.group_key.dtype, layer.group_start.dtype):
                if len(self._aranges.get(dtype, ())) < layer.n_groups + 1:
                    self._aranges[dtype] = np.arange(layer.n_groups + 1, dtype=dtype)
        ends = np.cumsum([0] + [layer.n_groups for layer in layers])
        self._spans = list(zip(ends[:-1].tolist(), ends[1:].tolist(), strict=True))
        key_type = index_dtype(max(int(ends[-1]) + 1, self._n_keys))
        self._keys: NDArray[np.integer[Any]] = np.concatenate([layer.group_key for layer in layers]).astype(key_type)
        if len(self._aranges.get(np.dtype(key_type), ())) < ends[-1] + 1:
            self._aranges[np.dtype(key_type)] = np.arange(ends[-1] + 1, dtype=key_type)

    @classmethod
    def from_build(cls, build: LayerBuild) -> SequenceGraph:
        """The graph of a :class:`~exact.engines.graph.build.LayerBuild` whose every step is done."""
        if not build.done:
            raise InvalidArgument(f"the build has done {build.t} of its {build.decisions - 1} steps")
        return cls(
            build.product,
            build.controller,
            build.horizon,
            build.layers,
            build.counts,
            fingerprint(build.product, build.controller, build.horizon),
        )

    @property
    def nodes(self) -> int:
        """Number of (t, memory, belief) nodes over all decisions."""
        return sum(layer.n_nodes for layer in self.layers)

    @property
    def groups(self) -> int:
        """Number of (node, action) groups over all decisions."""
        return sum(layer.n_groups for layer in self.layers)

    @property
    def nbytes(self) -> int:
        """Bytes of the stored arrays (what the passes read)."""
        return sum(layer.nbytes for layer in self.layers) + self._node_sequences.nbytes

    def __repr__(self) -> str:
        return (
            f"SequenceGraph(horizon={self.horizon}, convention={self.convention.value!r}, "
            f"decisions={len(self.layers)}, nodes={self.nodes:,}, groups={self.groups:,}, "
            f"nbytes={self.nbytes:,})"
        )

    def with_controller(self, controller: FiniteStateController) -> SequenceGraph:
        """This graph for another controller of the same memory structure (actions, memory update, initial memory,
        action mask), e.g. a :class:`~exact.model.tabular.TabularController` on this one's memory; refused
        (:class:`~exact.errors.InvalidArgument`) for any other."""
        own = self.fingerprint["controller memory"]
        if fingerprint(self.product, controller, self.horizon)["controller memory"] != own:
            raise InvalidArgument(
                "the controller's memory structure (actions, memory update, initial memory, action "
                "mask) is not the one this graph was compiled for"
            )
        return SequenceGraph(
            self.product, controller, self.horizon, self.layers, self._node_sequences, self.fingerprint
        )

    # ------------------------------------------------------------------------------------------------ evaluation

    def evaluate(
        self,
        theta: NDArray[np.float64],
        *,
        alpha: float = 1.0,
        entropy_unit: str = "bits",
        gradient: str = "true",
    ) -> Evaluation:
        """H(Z_T|Y), P(W_T=1), P(Z_T=1), both gradients and the objective H - alpha P at ``theta`` (the passes of
        the module docstring); the same :class:`~exact.engines.result.Evaluation` as the tree engine,
        ``engine="merged"``. ``gradient="biased"`` (transition-last only) gives the exact expectation of the
        authors' estimator."""
        check_engine_arguments(self.product, None, self.horizon, alpha, entropy_unit, gradient)
        psi = self.controller.action_probabilities(theta)
        entropy, success, tables, last_mass = self._passes(psi)
        last = self.layers[-1]
        classes, total = last.class_sums(last_mass)
        biased = None
        if gradient == "biased":
            biased = (
                transpose_times(last.leaf_memory_entropy, last_mass),
                transpose_times(last.leaf_memory_success, last_mass),
            )
        return graph_evaluation(
            self,
            theta,
            psi,
            (entropy, success, float(classes[0]), total),
            tables,
            biased,
            alpha=alpha,
            entropy_unit=entropy_unit,
            gradient=gradient,
            engine="merged",
            class_probabilities=tuple(classes.tolist()),
        )

    def _passes(
        self, psi: NDArray[np.float64]
    ) -> tuple[float, float, tuple[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]:
        """The forward and backward passes at action probabilities ``psi`` (module docstring): H in nats, P(W_T=1),
        the weight tables sum_g M_g S_g of (H, P) per (memory, action), and the last decision's group masses.

        Every step is one compiled sparse product over a layer (the graph is memory-bound on large layers and
        call-bound on small ones, and each product is one pass with no temporary of the layer's size):

            M = diag(p) N m              group masses, N the (groups x nodes) incidence of each group's node
            m' = Q^T M                   masses of the next layer's nodes
            S = Q V'                     values-to-go (H, P) per unit mass of each group (the leaf data at the end)
            V = N^T diag(p) S            values-to-go of the nodes
            tables += K diag(M) S        K the (keys x groups) incidence of each group's key x * A + a

        N, N^T and K are never stored: their CSR/CSC arrays are the layer's ``group_node``, ``group_start`` and
        ``group_key`` and a shared ``arange``. S and V are row-major (rows, 2) arrays."""
        K = self._n_keys
        layers, spans, indptrs, aranges = self.layers, self._spans, self._node_indptr, self._aranges
        p_all = psi.ravel()[self._keys]
        m_all = np.empty(len(p_all))
        inner = spans[-1][0]  # the groups of the non-last decisions come first
        s_all = np.zeros((inner, 2))
        mass = np.ones(1)
        for layer, (lo, hi) in zip(layers, spans, strict=True):
            np.multiply(layer.node_values(mass), p_all[lo:hi], out=m_all[lo:hi])
            if layer.transition is not None:
                mass = transpose_times(layer.transition, m_all[lo:hi])
        last, (lo, hi) = layers[-1], spans[-1]
        last_mass, leaf = m_all[lo:hi], stored(last.leaf, "leaf")
        leaf_tables = key_sums(last.group_key, last_mass, leaf, K, aranges[last.group_key.dtype])  # (K, 2)
        entropy, success = leaf_tables.sum(axis=0).tolist()
        to_go = node_sums(indptrs[-1], p_all[lo:hi], leaf, aranges)
        for t in range(len(layers) - 2, -1, -1):
            lo, hi = spans[t]
            times_into(layers[t].transition, to_go, s_all[lo:hi])  # S = Q V', (groups, 2)
            to_go = node_sums(indptrs[t], p_all[lo:hi], s_all[lo:hi], aranges)
        tables = leaf_tables + key_sums(self._keys[:inner], m_all[:inner], s_all, K, aranges[self._keys.dtype])
        return entropy, success, (tables[:, 0].reshape(psi.shape), tables[:, 1].reshape(psi.shape)), last_mass

    def sequences(self, psi: NDArray[np.float64] | None = None) -> int:
        """The number of observation-action sequences of positive probability under action probabilities ``psi``
        (all the graph's sequences when None, or when no action probability is 0), as an exact integer."""
        flat = None if psi is None else np.asarray(psi).ravel()
        if flat is None or flat.all():  # no action probability is 0
            return self._all_sequences
        counts = np.ones(1)
        for layer in self.layers[:-1]:
            active = (flat[layer.group_key] > 0).astype(float)
            counts = count_children(layer, counts, active)
        last = self.layers[-1]
        active = flat[last.group_key] > 0
        return exact_sum(counts[last.group_node], stored(last.leaf_sequences, "leaf_sequences") * active)

    # ------------------------------------------------------------------------------------------------ files

    def save(self, path: str | Path) -> Path:
        """Write the graph to one ``.npz`` file (:mod:`exact.engines.graph.store`), with its :func:`fingerprint`,
        so that :func:`load_graph` can refuse it for another problem; returns the path."""
        return write_graph(path, self.layers, self._node_sequences, self.fingerprint)


def compile_graph(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    *,
    max_nodes: int | None = DEFAULT_MAX_NODES,
    max_memory: int | str | None = "auto",
    progress: Callable[[int, int], None] | None = None,
    beliefs: str = "auto",
    chunk_bytes: int = CHUNK_BYTES,
    spill_directory: str | Path | None = None,
    spill_after: int | None = None,
    workers: int = 1,
) -> SequenceGraph:
    """Build the :class:`SequenceGraph` of a problem once, to evaluate it at any theta.

    Decision t + 1's nodes are the distinct (x', b') among the children of decision t's, with
    b' = (b * E(o|., a)) T^a / q and q = P(o | b, a) (Prop. 1), merged to
    :data:`~exact.engines.graph.merge.MERGE_TOLERANCE`; the last decision keeps each group's leaf sums (Prop. 4).
    The build is chunked (:class:`~exact.engines.graph.build.LayerBuild`): a layer's parents are expanded in chunks
    of about ``chunk_bytes`` of child rows, and the children merged into the next layer's nodes as they arrive; the
    graph is the same for every chunk size and every number of ``workers``, array for array.

    Parameters
    ----------
    product : ProductPOMDP
        The product POMDP, in its own convention.
    controller : FiniteStateController
        The controller whose memory structure (actions, memory update, initial memory, action mask) the graph is
        built for; any theta of it, or of a controller of the same structure, evaluates on the graph.
    horizon : int
        T.
    max_nodes : int or None, optional
        Budget on the nodes over all decisions (None: no budget).
    max_memory : int, "auto" or None, optional
        Budget on the projected peak bytes of the build and one evaluation (bytes held when spilling is on);
        ``"auto"``: :data:`~exact.engines.graph.budgets.MEMORY_FRACTION` of the memory available at the start.
    progress : callable, optional
        ``progress(layer, nodes)``, called after each decision is built.
    beliefs : {"auto", "dense", "sparse"}, optional
        The representation of the belief rows (:class:`~exact.engines.operators.StepOperators`: ``"auto"``
        chooses by the measured rule, once a layer); the graph is the same up to the order of float sums (nodes
        and edges equal, numbers to 1e-15).
    chunk_bytes : int, optional
        Bytes of child rows computed at once.
    spill_directory, spill_after : optional
        Once the graph and the belief rows held exceed ``spill_after`` bytes, new layers and belief rows are
        written to memory-mapped files in ``spill_directory`` (default: a temporary directory).
    workers : int, optional
        Threads that build a layer together: with k > 1, k - 1 threads expand the next chunks of parents (and
        compute the new last-decision nodes' leaf sums) while this one merges; the graph is the same bit for bit.

    Returns
    -------
    SequenceGraph
        The graph; :meth:`SequenceGraph.evaluate` gives the values and gradients at a theta.

    Raises
    ------
    EnumerationTooLarge
        As soon as the decisions are projected (:func:`~exact.engines.graph.budgets.project_build`) to exceed
        ``max_nodes`` or ``max_memory``, and always once what was built exceeds one; the message names the
        estimate, the budget and the ways out.
    InvalidArgument
        A horizon, budget, chunk size or number of workers out of range.

    See Also
    --------
    exact.project_compile : what a compile is projected to need, from a dry run.
    load_graph : a graph saved with :meth:`SequenceGraph.save`.

    Examples
    --------
    >>> import exact
    >>> from exact.engines.graph.compiled import compile_graph
    >>> problem = exact.load_example("uav-ground-robot")
    >>> controller = problem.controller()
    >>> graph = compile_graph(problem.product, controller, 2)
    >>> [layer.n_nodes for layer in graph.layers], graph.sequences()
    ([1, 3, 5], 51)
    >>> print(f"{graph.evaluate(controller.zero_parameters()).entropy_bits:.6f}")
    1.000000
    >>> compile_graph(problem.product, controller, 3, max_nodes=5)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    exact.errors.EnumerationTooLarge: the sequence graph at horizon 3 would have about 9 nodes ... budget of 5 ...
    """
    horizon = product_convention(product).check_horizon(horizon)
    check_budget_arguments(max_nodes, chunk_bytes, spill_after)
    budget = memory_budget(max_memory)
    if isinstance(workers, bool) or not isinstance(workers, int | np.integer) or workers < 1:
        raise InvalidArgument(f"workers must be a whole number >= 1; got {workers!r}")
    build = LayerBuild(
        product,
        controller,
        horizon,
        beliefs=beliefs,
        chunk_bytes=chunk_bytes,
        spill_directory=spill_directory,
        spill_after=spill_after,
        workers=int(workers),
    )
    while not build.done:
        build.step()
        if progress is not None:
            progress(build.t, build.sizes[-1])
        if not build.done:
            check_node_budget(
                build.sizes, build.decisions - 1 - build.t, max_nodes, horizon=horizon, layers=build.decisions - 1
            )
            if budget is not None:
                check_memory_budget(build, budget)
    return SequenceGraph.from_build(build)


def load_graph(path: str | Path, product: ProductPOMDP, controller: FiniteStateController) -> SequenceGraph:
    """Read a graph written by :meth:`SequenceGraph.save`, checked against the problem it is loaded for.

    The file's fingerprint (:func:`fingerprint`: hashes of the product's tables and names, the controller's memory
    structure, the horizon, the convention and the merge tolerance) must equal the given product and controller's.

    Parameters
    ----------
    path : str or Path
        The ``.npz`` file.
    product : ProductPOMDP
        The product the graph was compiled for.
    controller : FiniteStateController
        A controller of the memory structure the graph was compiled for (its parameters may differ).

    Returns
    -------
    SequenceGraph
        The graph, at the horizon it was compiled for.

    Raises
    ------
    InvalidArgument
        The file is not a saved graph, or it was compiled for another product, controller memory, horizon or
        convention (the message names what differs).

    Examples
    --------
    >>> import tempfile
    >>> from pathlib import Path
    >>> import exact
    >>> from exact.engines.graph.compiled import compile_graph
    >>> problem = exact.load_example("uav-ground-robot")
    >>> controller = problem.controller()
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     path = compile_graph(problem.product, controller, 3).save(Path(folder) / "graph.npz")
    ...     graph = exact.load_graph(path, problem.product, controller)
    >>> graph.horizon, graph.nodes
    (3, 28)
    >>> print(f"{graph.evaluate(controller.zero_parameters()).entropy_bits:.6f}")
    0.843755
    """
    saved, layers, counts = read_graph(path)
    horizon = int(saved["horizon"])
    controller_action_indices(product, controller)
    here = fingerprint(product, controller, horizon)
    differ = [name for name in here if here[name] != saved.get(name)]
    if differ:
        raise InvalidArgument(
            f"{path}: the graph was compiled for another problem: its {', '.join(differ)} "
            f"differ{'s' if len(differ) == 1 else ''} from the given product and controller's"
        )
    return SequenceGraph(product, controller, horizon, layers, counts, here)


__all__ = ["SequenceGraph", "compile_graph", "load_graph"]
