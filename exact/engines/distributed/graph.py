"""The sequence graph sharded over the workers of a cluster: built once, evaluated at any theta.

The graph is :mod:`exact.engines.graph.compiled`'s (same nodes, groups, edges, leaf sums, merge rule); only where its
arrays live changes: each worker holds a :class:`~exact.engines.distributed.shard.GraphShard` (its nodes of every
layer, their edges, and its share of each pass), and the layers are built and passed with one exchange a layer.

Evaluation at theta (the passes of :mod:`exact.engines.graph.compiled`, one exchange a layer each way):

    forward:  worker w: M_g = m(parent_g) psi(a_g|x_g),  partial_w = Q_w^T M  -> slice d to worker d,
              worker d: m(c) = sum_s sum over s's rows r that became c of partial_s[r]
    backward: worker d sends V(c) of the rows of each sender s; worker s: S_g = Q_s V, V(n) = sum_g psi S_g
    sums:     H, P, P(Z_T=1), sum_y P(y) and the gradient tables sum_g M_g S_g are each worker's sums, added

Cost model (per layer t, n_t nodes, e_t edges, N product states, W workers): construction computes e_t child
beliefs (8 N bytes each) and sends the distinct ones, u_t <= e_t rows of 8 N + 8 bytes, (W - 1) / W of them to other
workers; each evaluation sends 8 bytes a distinct row forward and 16 back. A worker's memory bounds its share of
the layer under construction (2 x e_t / W x 8 N bytes: the children and their merge grid), not the graph: once
its resident layers exceed half its budget (``max_memory``), the edges of each new layer are written to memory-
mapped ``.npy`` files in ``spill_directory`` (the passes read them from there).

The workers are a :class:`~exact.engines.distributed.cluster.RayCluster`'s (or any :class:`Backend`); this module
needs no Ray to import.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from ..._validation import whole_number
from ...errors import EnumerationTooLarge, InvalidArgument
from ...model.controllers import FiniteStateController
from ...model.product import ProductPOMDP
from ...model.time import TimeConvention, product_convention
from ..graph.budgets import DEFAULT_MAX_NODES, MEMORY_FRACTION, check_node_budget, format_bytes, log_projection
from ..graph.layers import graph_evaluation, structure_weights
from ..graph.store import fingerprint
from ..operators import check_engine_arguments, controller_action_indices
from ..result import Evaluation
from .cluster import WorkerLost
from .shard import FloatArray


class Backend(Protocol):
    """What a distributed graph needs of its workers (:class:`~exact.engines.distributed.cluster.RayCluster`):
    shards started on them, calls on a shard that return handles of their results, values put once for many calls,
    the values of handles, whether an error says a worker was lost, and the release of a graph's shards."""

    default_workers: int

    def start(self, workers: int, *args: object) -> list[Any]: ...

    def call(self, handle: Any, method: str, *args: object, returns: int = 1) -> list[Any]: ...

    def put(self, value: object) -> Any: ...

    def get(self, handles: list[Any]) -> list[Any]: ...

    def lost(self, err: BaseException) -> bool: ...

    def discard(self) -> None: ...

    def release(self, handles: list[Any]) -> None: ...


#: One call of a pass: (the layer, the worker, the handle of its result).
Call = tuple[int | None, int, Any]


@dataclass
class LayerReport:
    """What building layer ``layer`` did: ``nodes`` per worker, the ``edges`` built, the ``bytes`` sent between
    workers (``rows``: the distinct child rows among them; each evaluation then sends 8 bytes a row forward and 16
    back), the ``seconds`` (wall), and each worker's ``peak_rss`` (bytes) so far and process id (``pids``)."""

    layer: int
    nodes: list[int]
    edges: int
    bytes: int
    rows: int
    seconds: float
    peak_rss: list[int]
    pids: list[int]


class DistributedGraph:
    """A :class:`~exact.engines.graph.compiled.SequenceGraph` whose layers are sharded over a cluster's workers
    (module docstring); built by :func:`compile_distributed_graph`, evaluated at any theta by :meth:`evaluate`;
    :meth:`close` frees the workers. ``reports``: a :class:`LayerReport` per layer built."""

    def __init__(
        self,
        backend: Backend,
        shards: list[Any],
        product: ProductPOMDP,
        controller: FiniteStateController,
        horizon: int,
        fingerprint_: dict[str, str | int],
    ) -> None:
        self.backend, self.shards = backend, shards
        self.product, self.controller = product, controller
        self.horizon = int(horizon)
        self.convention = TimeConvention(product.convention)
        self.decisions = self.convention.decisions(self.horizon)
        self.fingerprint = fingerprint_
        self.workers = len(shards)
        self.reports: list[LayerReport] = []
        self.layer_nodes: list[list[int]] = [[1] + [0] * (self.workers - 1)]
        self.groups = 0
        self._all_sequences: int | None = None

    @property
    def nodes(self) -> int:
        return sum(sum(layer) for layer in self.layer_nodes)

    def with_controller(self, controller: FiniteStateController) -> DistributedGraph:
        """This graph (the same shards) for another controller of the same memory structure, as
        :meth:`exact.engines.graph.compiled.SequenceGraph.with_controller`: what the optimizers use to evaluate a
        rounded policy."""
        if (
            fingerprint(self.product, controller, self.horizon)["controller memory"]
            != self.fingerprint["controller memory"]
        ):
            raise InvalidArgument(
                "the controller's memory structure (actions, memory update, initial memory, action "
                "mask) is not the one this graph was compiled for"
            )
        twin = copy.copy(self)
        twin.controller = controller
        return twin

    @property
    def evaluation_bytes(self) -> int:
        """The array bytes one evaluation sends between workers: 8 a row sent forward, 16 back."""
        return 24 * sum(report.rows for report in self.reports)

    def __repr__(self) -> str:
        return (
            f"DistributedGraph(horizon={self.horizon}, convention={self.convention.value!r}, "
            f"workers={self.workers}, decisions={self.decisions}, nodes={self.nodes:,})"
        )

    def close(self) -> None:
        """Free the workers' parts of the graph (and their spilled files)."""
        if self.shards:
            self.backend.release(self.shards)
        self.shards = []

    def _run(self, calls: list[Call], phase: str) -> list[Any]:
        """The values of ``calls`` (each (layer, worker, handle)), in order; a lost worker is reported as
        :class:`WorkerLost` naming the first call it broke (the layer, the worker)."""
        try:
            return self.backend.get([handle for _, _, handle in calls])
        except Exception as err:
            if not self.backend.lost(err):
                raise
            first: BaseException = err
        broken = calls[-1]
        for call in calls:  # which call broke first
            try:
                self.backend.get([call[2]])
            except Exception as err:
                if not self.backend.lost(err):
                    raise
                first, broken = err, call
                break
        layer, worker, _ = broken
        self.backend.discard()
        self.shards = []
        where = "" if layer is None else f" during layer {layer} of the {phase}"
        raise WorkerLost(
            f"worker {worker} of {self.workers} was lost{where} ({type(first).__name__}); the "
            f"distributed graph is gone: compile it again",
            layer=layer,
            worker=worker,
            phase=phase,
        ) from None

    def stats(self) -> list[dict[str, Any]]:
        """Per worker: :meth:`~exact.engines.distributed.shard.GraphShard.stats` (peak and current resident bytes,
        CPU seconds, bytes spilled)."""
        return self._run([(None, w, self.backend.call(s, "stats")[0]) for w, s in enumerate(self.shards)], "statistics")

    # ------------------------------------------------------------------------------------------------ passes

    def _count(self, flat_psi: Any) -> int:
        """The number of sequences (of positive probability under ``flat_psi``, a handle of the flat psi; all when
        None), exactly."""
        b, W = self.backend, self.workers
        pieces: list[list[Any]] = [[] for _ in range(W)]
        calls: list[Call] = []
        for t in range(self.decisions):
            outs = [b.call(s, "count", t, flat_psi, *pieces[w], returns=W + 1) for w, s in enumerate(self.shards)]
            calls += [(t, w, o[W]) for w, o in enumerate(outs)]
            pieces = [[outs[s][d] for s in range(W)] for d in range(W)]
        return sum(int(r) for r in self._run(calls, "sequence count")[-W:])

    def sequences(self, psi: FloatArray | None = None) -> int:
        """As :meth:`exact.engines.graph.compiled.SequenceGraph.sequences`."""
        if psi is None or not np.any(np.asarray(psi) == 0):
            if self._all_sequences is None:
                self._all_sequences = self._count(None)
            return self._all_sequences
        return self._count(self.backend.put(np.asarray(psi, dtype=float).ravel()))

    def evaluate(
        self, theta: FloatArray, *, alpha: float = 1.0, entropy_unit: str = "bits", gradient: str = "true"
    ) -> Evaluation:
        """As :meth:`exact.engines.graph.compiled.SequenceGraph.evaluate` (the same
        :class:`~exact.engines.result.Evaluation`, with ``engine="distributed"``): the forward and backward passes
        shard by shard, one exchange a layer each way."""
        if not self.shards:
            raise InvalidArgument("this distributed graph was closed: compile it again")
        check_engine_arguments(self.product, None, self.horizon, alpha, entropy_unit, gradient)
        psi = self.controller.action_probabilities(theta)
        flat = self.backend.put(psi.ravel())
        b, W, D = self.backend, self.workers, self.decisions
        calls: list[Call] = []
        pieces: list[list[Any]] = [[] for _ in range(W)]
        for t in range(D - 1):
            outs = [b.call(s, "forward", t, flat, *pieces[w], returns=W + 1) for w, s in enumerate(self.shards)]
            calls += [(t, w, o[W]) for w, o in enumerate(outs)]
            pieces = [[outs[s][d] for s in range(W)] for d in range(W)]
        outs = [b.call(s, "leaf", flat, gradient, *pieces[w], returns=W + 1) for w, s in enumerate(self.shards)]
        calls += [(D - 1, w, o[W]) for w, o in enumerate(outs)]
        for t in reversed(range(D - 1)):
            pieces = [[outs[d][w] for d in range(W)] for w in range(W)]  # what each d holds for sender w
            outs = [b.call(s, "backward", t, *pieces[w], returns=W + 1) for w, s in enumerate(self.shards)]
            calls += [(t, w, o[W]) for w, o in enumerate(outs)]
        sums = self._run(calls, "evaluation")[-W:]  # the last calls' (layer 0's) sums, one dict per worker
        return self._evaluation(theta, psi, sums, alpha, entropy_unit, gradient)

    def _evaluation(
        self,
        theta: FloatArray,
        psi: FloatArray,
        sums: list[dict[str, FloatArray]],
        alpha: float,
        entropy_unit: str,
        gradient: str,
    ) -> Evaluation:
        """The :class:`~exact.engines.result.Evaluation` of the workers' ``sums``, added."""
        entropy, success, secret, total = np.sum([s["totals"] for s in sums], axis=0).tolist()
        classes = np.sum([s["classes"] for s in sums], axis=0).tolist()
        shape = psi.shape
        tables = tuple(np.sum([s[name] for s in sums], axis=0).reshape(shape) for name in ("entropy", "success"))
        biased = None
        if gradient == "biased":
            biased = tuple(np.sum([s[name] for s in sums], axis=0) for name in ("biased_entropy", "biased_success"))
        return graph_evaluation(
            self,
            theta,
            psi,
            (entropy, success, secret, total),
            tables,
            biased,
            alpha=alpha,
            entropy_unit=entropy_unit,
            gradient=gradient,
            engine="distributed",
            class_probabilities=tuple(classes),
        )


def compile_distributed_graph(
    product: ProductPOMDP,
    controller: FiniteStateController,
    horizon: int,
    cluster: Backend,
    *,
    workers: int | None = None,
    max_nodes: int | None = DEFAULT_MAX_NODES,
    max_memory: int | str | None = "auto",
    spill_directory: str | Path | None = None,
    spill_after: int | None = None,
    progress: Callable[[LayerReport], None] | None = None,
) -> DistributedGraph:
    """Build the sequence graph of :func:`exact.engines.graph.compiled.compile_graph` sharded over ``workers``
    workers of ``cluster`` (a :class:`~exact.engines.distributed.cluster.RayCluster`; ``workers`` defaults to its
    size), once; evaluate it at any theta with :meth:`DistributedGraph.evaluate`.

    Budgets (``None`` lifts one; refused with :class:`~exact.errors.EnumerationTooLarge` as in ``compile_graph``):
    ``max_nodes`` bounds the nodes over all layers and workers; ``max_memory`` is *per worker* (bytes, or
    ``"auto"``: :data:`~exact.engines.graph.budgets.MEMORY_FRACTION` of its host's available memory shared by the
    workers on that host): the build is refused when the busiest worker's share of the largest layer's
    construction (its children's beliefs and their merge grid) is projected past it, and each worker spills the
    edges of new layers to memory-mapped files in ``spill_directory`` (default: a temporary directory on the
    worker) once its resident layers exceed ``spill_after`` bytes (default: half its budget; None with no budget:
    never).
    ``progress(report)`` is called with a :class:`LayerReport` after each layer.
    """
    convention = product_convention(product)
    horizon = convention.check_horizon(horizon)
    if max_nodes is not None and (
        isinstance(max_nodes, bool) or not isinstance(max_nodes, (int, np.integer)) or max_nodes < 1
    ):
        raise InvalidArgument(f"max_nodes must be a whole number >= 1 or None; got {max_nodes!r}")
    if max_memory not in ("auto", None) and (
        isinstance(max_memory, bool) or not isinstance(max_memory, (int, np.integer)) or max_memory < 1
    ):
        raise InvalidArgument(f"max_memory must be a number of bytes >= 1, 'auto' or None; got {max_memory!r}")
    W = whole_number(cluster.default_workers if workers is None else workers, "workers", least=1)
    if spill_after is not None and (
        isinstance(spill_after, bool) or not isinstance(spill_after, (int, np.integer)) or spill_after < 0
    ):
        raise InvalidArgument(f"spill_after must be a number of bytes >= 0 or None; got {spill_after!r}")
    structure_weights(controller)  # a malformed action mask is refused here, not on a worker
    controller_action_indices(product, controller)  # so is a controller on the states (beliefs depend on theta)
    shards = cluster.start(W, product, controller, horizon, None if spill_directory is None else str(spill_directory))
    graph = DistributedGraph(cluster, shards, product, controller, horizon, fingerprint(product, controller, horizon))
    try:
        budgets = _worker_budgets(graph, max_memory, spill_after)
        _build(graph, budgets, max_nodes, progress)
        graph._all_sequences = graph._count(None)
    except BaseException:
        graph.close()
        raise
    return graph


def _worker_budgets(graph: DistributedGraph, max_memory: int | str | None, spill_after: int | None) -> list[int | None]:
    """Each worker's memory budget (``max_memory``, or its share of its host's, see compile_distributed_graph);
    each worker is given its spill threshold (``spill_after``, or half its budget)."""
    b = graph.backend
    hosts = graph._run([(None, w, b.call(s, "host")[0]) for w, s in enumerate(graph.shards)], "start")
    budgets: list[int | None]
    if max_memory is None:
        budgets = [None] * graph.workers
    elif max_memory == "auto":
        per_host: dict[str, int] = {}
        for h in hosts:
            per_host[h["host"]] = per_host.get(h["host"], 0) + 1
        budgets = [
            None if h["available"] is None else int(MEMORY_FRACTION * h["available"] / per_host[h["host"]])
            for h in hosts
        ]
    else:
        budgets = [int(max_memory)] * graph.workers
    thresholds = [spill_after if spill_after is not None or budget is None else budget // 2 for budget in budgets]
    graph._run(
        [
            (None, w, b.call(s, "set_spill_threshold", threshold)[0])
            for w, (s, threshold) in enumerate(zip(graph.shards, thresholds, strict=True))
        ],
        "start",
    )
    return budgets


def _build(
    graph: DistributedGraph,
    budgets: list[int | None],
    max_nodes: int | None,
    progress: Callable[[LayerReport], None] | None,
) -> None:
    """Every layer, one exchange each: expanded on their owners, sent, merged by the children's owners."""
    b, W, N = graph.backend, graph.workers, graph.product.n_states
    total_sizes = [1]
    for t in range(graph.decisions - 1):
        start = time.perf_counter()
        outs = [b.call(s, "expand", t, returns=W + 1) for s in graph.shards]
        merges = [b.call(s, "merge", t, *[outs[src][d] for src in range(W)]) for d, s in enumerate(graph.shards)]
        expanded = graph._run([(t + 1, w, o[W]) for w, o in enumerate(outs)], "construction")
        merged = graph._run([(t + 1, w, m[0]) for w, m in enumerate(merges)], "construction")
        nodes = [m["nodes"] for m in merged]
        graph.layer_nodes.append(nodes)
        graph.groups += sum(e["groups"] for e in expanded)
        total_sizes.append(sum(nodes))
        report = LayerReport(
            layer=t + 1,
            nodes=nodes,
            edges=sum(e["edges"] for e in expanded),
            bytes=sum(e["bytes_sent"] for e in expanded),
            rows=sum(e["rows_sent"] for e in expanded),
            seconds=time.perf_counter() - start,
            peak_rss=[max(e["peak_rss"], m["peak_rss"]) for e, m in zip(expanded, merged, strict=True)],
            pids=[e["pid"] for e in expanded],
        )
        graph.reports.append(report)
        if progress is not None:
            progress(report)
        _check_budgets(graph, total_sizes, budgets, max_nodes, report, N)
    finished = graph._run(
        [(graph.decisions - 1, w, b.call(s, "finish")[0]) for w, s in enumerate(graph.shards)], "construction"
    )
    graph.groups += sum(f["groups"] for f in finished)


def _check_budgets(
    graph: DistributedGraph,
    sizes: list[int],
    budgets: list[int | None],
    max_nodes: int | None,
    report: LayerReport,
    N: int,
) -> None:
    """The budgets of :func:`compile_distributed_graph` after layer ``report.layer``: nodes over all workers as in
    :func:`exact.engines.graph.compiled.compile_graph`; the busiest worker's share of the largest layer's
    construction."""
    t = report.layer - 1
    n = sizes[-1]
    remaining = graph.decisions - 2 - t
    check_node_budget(
        sizes,
        remaining,
        max_nodes,
        horizon=graph.horizon,
        layers=graph.decisions - 1,
        where=f" over {graph.workers} workers",
        advice="more workers' budget",
    )
    known = [budget for budget in budgets if budget is not None]
    if not known or remaining <= 0:
        return
    busiest = max(report.nodes) / max(n, 1)  # the busiest worker's share of a layer
    edges_per_node = report.edges / max(sizes[-2], 1)
    log_last = log_projection(sizes, remaining, last=True) if n >= 1000 else math.log(max(n, 1))
    log_peak = log_last + math.log(busiest * 2 * edges_per_node * N * 8 + 1)
    budget = min(known)
    if log_peak > math.log(budget):
        raise EnumerationTooLarge(
            f"building the sequence graph at horizon {graph.horizon} would need about "
            f"{format_bytes(math.exp(min(log_peak, 709)))} on its busiest worker (layer {report.layer} of "
            f"{graph.decisions - 1} has {n:,} nodes, {busiest:.0%} of them on the busiest of {graph.workers} "
            f"workers, {edges_per_node:.1f} edges of {N} states per node to build), over the per-worker memory "
            f"budget of {format_bytes(budget)} (max_memory); use more workers, a smaller horizon or memory, or "
            f"raise max_memory (None lifts it)",
            estimate=math.exp(min(log_peak, 709)),
            budget=budget,
        )


__all__ = ["Backend", "compile_distributed_graph", "DistributedGraph", "LayerReport"]
