"""The sequence graph sharded over the workers of a Ray cluster: built once, evaluated at any theta.

The graph is :mod:`exact.engines.graph.compiled`'s (same nodes, groups, edges, leaf sums, merge rule); only where its arrays live
changes. Layer t's nodes are partitioned over W workers by a hash of their merge key (:func:`owners`: memory x and
the belief rounded as :func:`~exact.engines.graph.compiled.merge_keys` rounds it): rows that merge have equal keys, so they always
meet on one worker, and merging never depends on how the graph was split. Belief rows travel dense or CSR, as
:meth:`~exact.engines.operators.StepOperators.children` made them.

Construction, layer by layer (one exchange a layer), by the single-process build's pieces: each worker expands the
nodes it owns in chunks (:func:`~exact.engines.graph.compiled.expand_layer`), merges its own children as they arrive (a
:class:`~exact.engines.graph.merge.MergeTable`, which only reduces what is sent), and sends each distinct child row (belief,
memory) to the owner of its key; each owner merges what it received, sender after sender (a
:class:`~exact.engines.graph.merge.MergeTable` again), into its part of layer t + 1. The sender keeps the
layer's edges: a CSR matrix Q_w (its groups x the distinct rows it sent, ordered by destination); the owner keeps,
per sender s, the node each of s's rows became (``incoming``). The last layer's leaf sums are each worker's own.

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

Floating point: the representative belief of a merged node is the first row in the order the owner received them
(by sender, then the sender's order), not the single-process engine's first occurrence; merged rows agree to
:data:`~exact.engines.graph.compiled.MERGE_TOLERANCE` and in practice to a few ulps, and the sums are added in another order, so
values and gradients agree with the single-process engine to about 1e-15 (tests: 1e-12).

Ray is imported only here, and only when a cluster is used (``pip install 'exact-perception[distributed]'``);
docs/distributed.md says why Ray (a measured comparison with Dask) and how to run on a real cluster.
"""

from __future__ import annotations

import copy
import math
import os
import resource
import shutil
import socket
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from ...errors import EnumerationTooLarge, ExactError, InvalidArgument
from ...model.controllers import FiniteStateController
from ...model.product import ProductPOMDP
from ...model.time import TimeConvention, product_convention
from ..graph.budgets import (
    DEFAULT_MAX_NODES,
    MEMORY_FRACTION,
    available_memory,
    check_node_budget,
    format_bytes,
    log_projection,
)
from ..graph.expand import CHUNK_BYTES, expand_layer
from ..graph.layers import (
    GraphLayer,
    count_children,
    exact_sum,
    graph_evaluation,
    group_edges,
    index_dtype,
    leaf_layer,
    node_sums,
    structure_weights,
    times_into,
    transpose_times,
)
from ..graph.merge import MERGE_TOLERANCE, GrowArray, MergeTable, RowStore
from ..graph.store import fingerprint
from ..operators import StepOperators, as_rows, check_engine_arguments, controller_action_indices, take_rows
from ..result import Evaluation
from ..sampled import SampleBatch, SampledEvaluation, Sampler, sample_streams

#: Sequence counts added in float64 are exact below this (as in :mod:`exact.engines.graph.compiled`).
_EXACT_FLOAT_COUNT = 2.0**53


class WorkerLost(ExactError):
    """A worker of the cluster died (or became unreachable) while it held part of a graph: the graph is gone.

    Attributes: ``layer`` (the layer being built or passed), ``worker`` (its index), ``phase``."""

    def __init__(self, message: str, *, layer: int, worker: int, phase: str):
        super().__init__(message)
        self.layer, self.worker, self.phase = layer, worker, phase


#: Seed of the routing hash's multipliers (fixed: a key's owner never changes).
_ROUTING_SEED = 20261215


def owners(memory: np.ndarray, belief, workers: int) -> np.ndarray:
    """The worker owning each row (dense or canonical CSR): a hash of its merge key, the key of
    :func:`~exact.engines.graph.compiled.merge_keys` (memory x and grid_j = rint(b_j / MERGE_TOLERANCE) + [b_j > 0]), as
    sum_j bits(grid_j) c_j + x c modulo 2^64, reduced modulo ``workers``. Integer arithmetic is exact in any order
    and zero entries add nothing, so rows that merge hash alike in either representation, on any machine."""
    n = belief.shape[0]
    if workers == 1 or n == 0:
        return np.zeros(n, dtype=np.intp)
    multipliers = np.random.default_rng(_ROUTING_SEED).integers(
        1, 2**63, size=belief.shape[1] + 1, dtype=np.uint64
    ) | np.uint64(1)
    values = belief.data if sp.issparse(belief) else belief
    grid = np.multiply(values, 1.0 / MERGE_TOLERANCE)
    np.rint(grid, out=grid)
    grid += values > 0
    bits = np.ascontiguousarray(grid).view(np.uint64)  # whole numbers: equal grids, equal bits
    with np.errstate(over="ignore"):
        if sp.issparse(belief):
            digest = np.add.reduceat(bits * multipliers[belief.indices], belief.indptr[:-1].astype(np.intp))
        else:
            digest = bits @ multipliers[:-1]
        digest += memory.astype(np.uint64) * multipliers[-1]
    return ((digest >> np.uint64(32)) % np.uint64(workers)).astype(np.intp)


def _nbytes(rows) -> int:
    return rows.data.nbytes + rows.indices.nbytes + rows.indptr.nbytes if sp.issparse(rows) else rows.nbytes


def _per_node(layer: GraphLayer, group_psi: np.ndarray, values: np.ndarray) -> np.ndarray:
    """sum over each node's groups g of ``group_psi[g] * values[g]`` (values: (groups, 2)), the graph's kernel."""
    indptr = np.append(layer.group_start, layer.n_groups).astype(layer.group_start.dtype)
    aranges = {indptr.dtype: np.arange(layer.n_groups + 1, dtype=indptr.dtype)}
    return node_sums(indptr, group_psi, np.ascontiguousarray(values), aranges)


def _peak_rss() -> int:
    """The peak resident memory of this process, in bytes (Linux reports KB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _current_rss() -> int:
    try:
        with open("/proc/self/statm") as handle:
            return int(handle.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


class GraphShard:
    """Worker ``index`` of ``workers``' part of a distributed sequence graph (module docstring). Plain Python:
    the cluster runs one in each worker process (a Ray actor); every method takes and returns numpy arrays.

    Per non-last layer t: ``layers[t]`` (a :class:`~exact.engines.graph.compiled.GraphLayer` whose ``transition`` columns are the
    distinct child rows this worker sent, ordered by destination: destination d's are ``bounds[t][d]`` to
    ``bounds[t][d + 1]``), ``incoming[t + 1][s]`` (the node of layer t + 1 each row from worker s became)."""

    def __init__(
        self,
        index: int,
        workers: int,
        product: ProductPOMDP,
        controller: FiniteStateController,
        horizon: int,
        spill_directory: str | None = None,
    ):
        self.index, self.workers = index, workers
        self.controller = controller
        self.ops = StepOperators(product, controller, structure_weights(controller), horizon)
        self.n_actions = len(controller.actions)
        self.n_keys = controller.n_memory * self.n_actions
        root = index == 0  # layer 0 (the root) lives on worker 0
        self.beliefs = product.initial[None, :].copy() if root else np.zeros((0, product.n_states))
        self.memory = np.array([controller.initial_memory] if root else [], dtype=np.intp)
        self.layers: list[GraphLayer] = []
        self.bounds: list[np.ndarray] = []
        self.incoming: list[list[np.ndarray] | None] = [None]
        self.spill_directory = spill_directory
        self.spill_threshold: int | None = None
        self.chunk_bytes = CHUNK_BYTES
        self.resident_bytes = 0
        self.spilled_bytes = 0
        self._passes: dict = {}
        self._cpu_start = time.process_time()

    # ------------------------------------------------------------------------------------------------ set-up

    def host(self) -> dict:
        """This worker's host name, pid and available memory (for the per-worker budgets)."""
        return {"host": socket.gethostname(), "pid": os.getpid(), "available": available_memory()}

    def set_spill_threshold(self, threshold: int | None) -> None:
        self.spill_threshold = threshold

    def stats(self) -> dict:
        """Peak and current resident memory, CPU seconds since the shard started, bytes stored and spilled."""
        return {
            "peak_rss": _peak_rss(),
            "rss": _current_rss(),
            "cpu": time.process_time() - self._cpu_start,
            "resident_bytes": self.resident_bytes,
            "spilled_bytes": self.spilled_bytes,
            "nodes": [layer.n_nodes for layer in self.layers]
            + ([len(self.memory)] if self.beliefs is not None else []),
        }

    # ------------------------------------------------------------------------------------------------ construction

    def expand(self, t: int) -> list:
        """Build this worker's layer t (its edges) and return, per destination d, the distinct child rows owned by d
        (``{"belief", "memory"}``), then a stats dict (rows, bytes sent to others, edges)."""
        ops = self.ops
        store = RowStore.of(self.beliefs)
        sparse = ops.sparse_batch(len(store), store.mean_support())
        table = MergeTable(ops.N, RowStore(ops.N, sparse))  # local merge, chunk by chunk: fewer rows to send
        parts = {
            name: GrowArray(dtype)
            for name, dtype in (("parent", np.int64), ("action", np.int16), ("q", np.float64), ("key", np.int64))
        }
        for i, parent, _, child, child_memory, q in expand_layer(ops, store, self.memory, t, sparse, self.chunk_bytes):
            key, _ = table.add(child_memory, child)
            for name, values in (
                ("parent", parent),
                ("action", np.full(len(parent), i, dtype=np.int16)),
                ("q", q),
                ("key", key),
            ):
                parts[name].append(values)
        parent, action, q, key = (parts[name].finish() for name in ("parent", "action", "q", "key"))
        rows, rows_memory = table.store.finish().all(), table.memory.finish()
        distinct = table.n
        del store, table
        owner = owners(rows_memory, rows, self.workers)
        by_owner = np.argsort(owner, kind="stable")
        column = np.empty(distinct, dtype=np.intp)
        column[by_owner] = np.arange(distinct)
        bounds = np.searchsorted(owner[by_owner], np.arange(self.workers + 1))
        order, group, starts, group_node, group_key, group_start = group_edges(
            parent, action, self.memory, len(self.memory), self.n_actions
        )
        itype = index_dtype(max(distinct, len(order)))
        transition = sp.csr_array(
            (q[order], column[key[order]].astype(itype), np.append(starts, len(order)).astype(itype)),
            shape=(len(starts), distinct),
        )
        layer = GraphLayer(
            memory=self.memory.astype(index_dtype(self.controller.n_memory)),
            group_node=group_node,
            group_key=group_key,
            group_start=group_start,
            transition=transition,
        )
        self.layers.append(self._keep(layer, t))
        self.bounds.append(bounds)
        packages, sent, sent_rows = [], 0, 0
        for d in range(self.workers):
            chosen = by_owner[bounds[d] : bounds[d + 1]]
            package = {"belief": take_rows(rows, chosen) if sparse else rows[chosen], "memory": rows_memory[chosen]}
            packages.append(package)
            if d != self.index:
                sent += _nbytes(package["belief"]) + package["memory"].nbytes
                sent_rows += len(chosen)
        self.beliefs = self.memory = None
        return packages + [
            {
                "rows": distinct,
                "edges": len(order),
                "groups": layer.n_groups,
                "bytes_sent": sent,
                "rows_sent": sent_rows,
                "peak_rss": _peak_rss(),
                "pid": os.getpid(),
            }
        ]

    def merge(self, t: int, *packages: dict) -> dict:
        """Merge the rows every worker sent (in worker order) into this worker's part of layer t + 1."""
        sparse = any(sp.issparse(p["belief"]) for p in packages)  # senders may choose differently: one for all
        table = MergeTable(self.ops.N, RowStore(self.ops.N, sparse))  # the single-process engine's merge rule
        self.incoming.append([table.add(p["memory"], as_rows(p["belief"], sparse))[0] for p in packages])
        self.beliefs = table.store.finish().all()
        self.memory = table.memory.finish()
        return {"nodes": table.n, "received": sum(len(p["memory"]) for p in packages), "peak_rss": _peak_rss()}

    def finish(self) -> dict:
        """The last layer's leaf sums (Prop. 4) from this worker's nodes."""
        layer = leaf_layer(self.ops, self.beliefs, self.memory, self.controller, self.n_actions)
        self.layers.append(layer)
        self.beliefs = self.memory = None
        return {"nodes": layer.n_nodes, "groups": layer.n_groups, "peak_rss": _peak_rss()}

    def _keep(self, layer: GraphLayer, t: int) -> GraphLayer:
        """``layer`` as is, or, once the resident layers exceed the spill threshold, its arrays written to
        memory-mapped ``.npy`` files and read back from them."""
        size = sum(a.nbytes for a in layer.arrays().values())
        if self.spill_threshold is None or self.resident_bytes + size <= self.spill_threshold:
            self.resident_bytes += size
            return layer
        if self.spill_directory is None:
            self.spill_directory = tempfile.mkdtemp(prefix="exact-graph-")
        folder = Path(self.spill_directory) / f"worker{self.index}" / f"layer{t}"
        folder.mkdir(parents=True, exist_ok=True)
        mapped = {}
        for name, array in layer.arrays().items():
            path = folder / f"{name}.npy"
            np.save(path, array)
            mapped[name] = np.load(path, mmap_mode="r")
        self.spilled_bytes += size
        return GraphLayer.from_arrays(mapped)

    def remove_spill(self) -> None:
        """Delete this worker's spilled files (the graph can no longer be evaluated)."""
        if self.spill_directory is not None:
            shutil.rmtree(Path(self.spill_directory) / f"worker{self.index}", ignore_errors=True)

    # ------------------------------------------------------------------------------------------------ passes

    def _gather(self, t: int, pieces: tuple, counts: bool = False) -> np.ndarray:
        """Layer t's per-node sums of the pieces the workers sent (piece s: one value per row s sent here); for
        ``counts``, exact: Python ints once float64 could round (as :func:`exact.engines.graph.compiled.count_children`)."""
        n = self.layers[t].n_nodes if t < len(self.layers) else len(self.memory)
        if t == 0:
            return np.ones(n)
        index = self.incoming[t]
        if not counts or all(p.dtype != object for p in pieces):
            out = np.zeros(n)
            for rows, piece in zip(index, pieces):
                out += np.bincount(rows, weights=piece, minlength=n)
            if not counts or float(out.max(initial=0)) < _EXACT_FLOAT_COUNT:
                return out
        out = np.zeros(n, dtype=object)
        for rows, piece in zip(index, pieces):
            np.add.at(out, rows, np.array([int(v) for v in piece.tolist()], dtype=object))
        return out

    def _scatter(self, t: int, columns: np.ndarray) -> list:
        """Per destination d, the slice of a per-column array of layer t for d's rows."""
        bounds = self.bounds[t]
        return [columns[bounds[d] : bounds[d + 1]] for d in range(self.workers)]

    def count(self, t: int, flat_psi: np.ndarray | None, *pieces: np.ndarray) -> list:
        """Sequence counts, forward: the counts of layer t's nodes (from the pieces) pushed along the edges of the
        groups whose action probability is positive (all, when ``flat_psi`` is None): per destination its piece,
        then None; at the last layer, W Nones and this worker's number of sequences (an exact int)."""
        layer = self.layers[t]
        counts = self._gather(t, pieces, counts=True)
        active = np.ones(layer.n_groups) if flat_psi is None else (flat_psi[layer.group_key] > 0).astype(float)
        if layer.transition is None:
            return [None] * self.workers + [
                exact_sum(counts[layer.group_node], layer.leaf_sequences * active.astype(np.int64))
            ]
        return self._scatter(t, count_children(layer, counts, active)) + [None]

    def forward(self, t: int, flat_psi: np.ndarray, *pieces: np.ndarray) -> list:
        """The forward pass at non-last layer t: group masses M_g, kept for the backward pass; returns per
        destination the masses M Q it sends (module docstring), then None."""
        layer = self.layers[t]
        p = flat_psi[layer.group_key]
        m = layer.node_values(self._gather(t, pieces)) * p
        self._passes[t] = (p, m)
        return self._scatter(t, transpose_times(layer.transition, m)) + [None]

    def leaf(self, flat_psi: np.ndarray, gradient: str, *pieces: np.ndarray) -> list:
        """The last layer: per sender s, the values-to-go V of the rows s sent here (``(rows, 2)``: H and W), then
        None; when the last layer is the first, W Nones and this worker's sums: ``{"totals": (H nats, P(W), P(Z),
        sum P(y)), "classes" (P(C = c) per class), "entropy", "success" (gradient tables
        by group key), "biased_entropy", "biased_success" (with ``gradient="biased"``)}`` (otherwise
        :meth:`backward` at layer 0 returns them)."""
        t = len(self.layers) - 1
        layer = self.layers[t]
        p = flat_psi[layer.group_key]
        m = layer.node_values(self._gather(t, pieces)) * p
        values = layer.leaf
        totals, classes = layer.leaf_totals(m)
        sums = {
            "totals": totals,
            "classes": classes,
            "entropy": np.bincount(layer.group_key, weights=m * values[:, 0], minlength=self.n_keys),
            "success": np.bincount(layer.group_key, weights=m * values[:, 1], minlength=self.n_keys),
        }
        if gradient == "biased":
            sums["biased_entropy"] = transpose_times(layer.leaf_memory_entropy, m)
            sums["biased_success"] = transpose_times(layer.leaf_memory_success, m)
        self._passes["sums"] = sums
        if t == 0:
            return [None] * self.workers + [self._passes.pop("sums")]
        to_go = _per_node(layer, p, values)
        return [to_go[rows] for rows in self.incoming[t]] + [None]

    def backward(self, t: int, *pieces: np.ndarray) -> list:
        """The backward pass at non-last layer t, from the values-to-go of the rows this worker sent (one piece
        per destination, in worker order); returns per sender of layer t the values-to-go of its rows (at t = 0:
        this worker's sums, :meth:`leaf`)."""
        layer = self.layers[t]
        p, m = self._passes.pop(t)
        down = np.zeros((layer.n_groups, 2))
        times_into(layer.transition, np.ascontiguousarray(np.concatenate(pieces)).reshape(-1, 2), down)
        sums = self._passes["sums"]
        sums["entropy"] += np.bincount(layer.group_key, weights=m * down[:, 0], minlength=self.n_keys)
        sums["success"] += np.bincount(layer.group_key, weights=m * down[:, 1], minlength=self.n_keys)
        to_go = _per_node(layer, p, down)
        if t == 0:
            return [None] * self.workers + [self._passes.pop("sums")]
        return [to_go[rows] for rows in self.incoming[t]] + [None]


# ------------------------------------------------------------------------------------------------ the cluster


class RayCluster:
    """Workers for distributed graphs: a local Ray cluster of ``workers`` processes started here (and stopped by
    :meth:`close`), or an existing cluster at ``address`` (``HOST:PORT``, or ``"auto"``), which :meth:`close`
    only disconnects from. Ray allows one connection a process: when this process is already connected, the
    connection is used as it is (and left open by :meth:`close`). Use as a context manager."""

    def __init__(self, workers: int | None = None, *, address: str | None = None):
        if (workers is None) == (address is None):
            raise InvalidArgument(
                "give either workers (a local cluster of that many processes) or address (an "
                "existing Ray cluster), not both or neither"
            )
        if workers is not None and (
            isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1
        ):
            raise InvalidArgument(f"workers must be a whole number >= 1; got {workers!r}")
        ray = _import_ray()
        self.local = address is None
        self.owned = not ray.is_initialized()
        options = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)
        if not self.owned:
            pass
        elif self.local:
            ray.init(num_cpus=int(workers), **options)
        else:
            try:
                ray.init(address=address, **options)
            except ConnectionError as err:
                raise InvalidArgument(f"address {address!r}: no Ray cluster there ({err})") from None
        self.default_workers = (
            int(workers) if workers is not None else max(1, int(ray.cluster_resources().get("CPU", 1)))
        )
        self._ray = ray
        self._workers: list = []
        self._graphs = 0

    def close(self) -> None:
        """Stop the workers, and the local cluster if it was started here."""
        if self._ray is not None and self._ray.is_initialized():
            for actor in self._workers:
                self._ray.kill(actor)
            if self.owned:
                self._ray.shutdown()
        self._workers = []
        self._ray = None

    def __enter__(self) -> RayCluster:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # the backend interface of DistributedGraph: start, call, put, get, lost, release

    def _pool(self, workers: int) -> list:
        """The first ``workers`` worker processes (Ray actors), started when missing; they outlive a graph, so
        compiling again does not pay their start-up (each one imports this package)."""
        if len(self._workers) < workers:
            actor = self._ray.remote(num_cpus=0, max_restarts=0)(_Worker)
            strategy = "DEFAULT" if self.local else "SPREAD"
            self._workers += [
                actor.options(scheduling_strategy=strategy).remote() for _ in range(workers - len(self._workers))
            ]
        return self._workers[:workers]

    def warm_up(self, workers: int) -> None:
        """Start ``workers`` worker processes now (a timed compile then does not include their start-up)."""
        self._ray.get([actor.drop.remote(-1) for actor in self._pool(workers)])

    def start(self, workers: int, *args) -> list:
        self._graphs += 1
        handles = [(actor, self._graphs) for actor in self._pool(workers)]
        self._ray.get([actor.create.remote(key, w, workers, *args) for w, (actor, key) in enumerate(handles)])
        return handles

    def call(self, handle, method: str, *args, returns: int = 1) -> list:
        actor, key = handle
        if returns == 1:
            return [actor.call.remote(key, method, *args)]
        return list(actor.call.options(num_returns=returns).remote(key, method, *args))

    def put(self, value):
        return self._ray.put(value)

    def get(self, handles: list) -> list:
        return self._ray.get(list(handles))

    def lost(self, err: BaseException) -> bool:
        """Whether ``err`` says a worker died or became unreachable."""
        exceptions = self._ray.exceptions
        return isinstance(
            err,
            (
                exceptions.RayActorError,
                exceptions.ObjectLostError,
                exceptions.OwnerDiedError,
                exceptions.WorkerCrashedError,
            ),
        )

    def discard(self) -> None:
        """Let every worker go (after one was lost: the graphs they hold parts of are incomplete); the next graph
        starts fresh ones."""
        for actor in self._workers:
            self._ray.kill(actor)
        self._workers = []

    def release(self, handles: list) -> None:
        """Drop a graph's shards (and their spilled files) from its workers."""
        alive = set(map(id, self._workers))
        refs = [actor.drop.remote(key) for actor, key in handles if id(actor) in alive]
        try:
            self._ray.get(refs)
        except Exception:  # a worker lost meanwhile: nothing of it to drop
            pass

    def map(self, method: str, arguments: list[tuple], shared: tuple = ()) -> list:
        """``[worker_w.method(*shared, *arguments[w])]`` on the first len(arguments) workers (``shared`` put in the
        object store once)."""
        refs = [self._ray.put(value) for value in shared]
        pool = self._pool(len(arguments))
        return self._ray.get([getattr(actor, method).remote(*refs, *a) for actor, a in zip(pool, arguments)])


class _Worker:
    """A worker process of a :class:`RayCluster`: the :class:`GraphShard` of each graph it holds part of, by key."""

    def __init__(self):
        self.shards: dict[int, GraphShard] = {}

    def create(self, key: int, *args) -> None:
        self.shards[key] = GraphShard(*args)

    def call(self, key: int, method: str, *args):
        return getattr(self.shards[key], method)(*args)

    def drop(self, key: int) -> None:
        shard = self.shards.pop(key, None)
        if shard is not None:
            shard.remove_spill()

    def draw_chunks(self, product, controller, horizon: int, theta: np.ndarray, streams: list) -> list[dict]:
        """The chunks of ``streams`` (:func:`~exact.engines.sampled.sample_streams`), drawn."""
        return Sampler(product, controller, horizon).draw_chunks(theta, streams)


def _import_ray():
    try:
        import ray
    except ImportError:
        raise InvalidArgument("the distributed engine needs Ray: pip install 'exact-perception[distributed]'") from None
    return ray


# ------------------------------------------------------------------------------------------------ sampling


def estimate_distributed(
    product: ProductPOMDP,
    controller: FiniteStateController,
    theta: np.ndarray,
    horizon: int,
    cluster: RayCluster,
    *,
    workers: int | None = None,
    samples: int = 1000,
    rng: np.random.Generator | int | None = None,
    **options,
) -> SampledEvaluation:
    """:func:`exact.engines.sampled.estimate` with the M samples drawn by ``workers`` tasks on ``cluster``: the chunks
    of :func:`~exact.engines.sampled.sample_streams` (each its own ``SeedSequence.spawn`` stream) are shared out in
    contiguous runs and put back in order, so the same seed gives byte-identical estimates for any number of
    workers (and the single-process estimate's). ``options`` as for ``estimate``."""
    sampler = Sampler(product, controller, horizon)
    W = cluster.default_workers if workers is None else workers
    if isinstance(W, bool) or not isinstance(W, (int, np.integer)) or W < 1:
        raise InvalidArgument(f"workers must be a whole number >= 1; got {workers!r}")

    def draw(point: np.ndarray, count: int, seed) -> SampleBatch:
        streams = sample_streams(count, seed)
        cuts = np.linspace(0, len(streams), min(int(W), len(streams)) + 1).round().astype(int)
        parts = cluster.map(
            "draw_chunks",
            [(streams[a:b],) for a, b in zip(cuts, cuts[1:])],
            shared=(product, controller, sampler.horizon, point),
        )
        return sampler.batch(point, [chunk for part in parts for chunk in part])

    return sampler.estimate(theta, samples, rng, draw=draw, **options)


# ------------------------------------------------------------------------------------------------ the graph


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
    """A :class:`~exact.engines.graph.compiled.SequenceGraph` whose layers are sharded over a cluster's workers (module docstring);
    built by :func:`compile_distributed_graph`, evaluated at any theta by :meth:`evaluate`; :meth:`close` frees the
    workers. ``reports``: a :class:`LayerReport` per layer built."""

    def __init__(
        self,
        backend,
        shards: list,
        product: ProductPOMDP,
        controller: FiniteStateController,
        horizon: int,
        fingerprint_: dict,
    ):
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
        :meth:`exact.engines.graph.compiled.SequenceGraph.with_controller`: what the optimizers use to evaluate a rounded policy."""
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

    def _run(self, calls: list, phase: str) -> list:
        """The values of ``calls`` (each (layer, worker, handle)), in order; a lost worker is reported as
        :class:`WorkerLost` naming the first call it broke (the layer, the worker)."""
        try:
            return self.backend.get([handle for _, _, handle in calls])
        except Exception as err:
            if not self.backend.lost(err):
                raise
            first = err
        for layer, worker, handle in calls:  # which call broke first
            try:
                self.backend.get([handle])
            except Exception as err:
                if not self.backend.lost(err):
                    raise
                first = err
                break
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

    def stats(self) -> list[dict]:
        """Per worker: :meth:`GraphShard.stats` (peak and current resident bytes, CPU seconds, bytes spilled)."""
        return self._run([(None, w, self.backend.call(s, "stats")[0]) for w, s in enumerate(self.shards)], "statistics")

    # ------------------------------------------------------------------------------------------------ passes

    def _count(self, flat_psi) -> int:
        """The number of sequences (of positive probability under ``flat_psi``; all when None), exactly."""
        b, W = self.backend, self.workers
        pieces: list[list] = [[] for _ in range(W)]
        calls = []
        for t in range(self.decisions):
            outs = [b.call(s, "count", t, flat_psi, *pieces[w], returns=W + 1) for w, s in enumerate(self.shards)]
            calls += [(t, w, o[W]) for w, o in enumerate(outs)]
            pieces = [[outs[s][d] for s in range(W)] for d in range(W)]
        return sum(int(r) for r in self._run(calls, "sequence count")[-W:])

    def sequences(self, psi: np.ndarray | None = None) -> int:
        """As :meth:`exact.engines.graph.compiled.SequenceGraph.sequences`."""
        if psi is None or not np.any(np.asarray(psi) == 0):
            return self._all_sequences
        return self._count(self.backend.put(np.asarray(psi, dtype=float).ravel()))

    def evaluate(
        self, theta: np.ndarray, *, alpha: float = 1.0, entropy_unit: str = "bits", gradient: str = "true"
    ) -> Evaluation:
        """As :meth:`exact.engines.graph.compiled.SequenceGraph.evaluate` (the same :class:`~exact.engines.result.Evaluation`, with
        ``engine="distributed"``): the forward and backward passes shard by shard, one exchange a layer each way."""
        if not self.shards:
            raise InvalidArgument("this distributed graph was closed: compile it again")
        check_engine_arguments(self.product, None, self.horizon, alpha, entropy_unit, gradient)
        psi = self.controller.action_probabilities(theta)
        flat = self.backend.put(psi.ravel())
        b, W, D = self.backend, self.workers, self.decisions
        calls = []
        pieces: list[list] = [[] for _ in range(W)]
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

    def _evaluation(self, theta, psi, sums: list[dict], alpha, entropy_unit, gradient) -> Evaluation:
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
    cluster,
    *,
    workers: int | None = None,
    max_nodes: int | None = DEFAULT_MAX_NODES,
    max_memory: int | str | None = "auto",
    spill_directory: str | Path | None = None,
    spill_after: int | None = None,
    progress: Callable[[LayerReport], None] | None = None,
) -> DistributedGraph:
    """Build the sequence graph of :func:`exact.engines.graph.compiled.compile_graph` sharded over ``workers`` workers of
    ``cluster`` (a :class:`RayCluster`; ``workers`` defaults to its size), once; evaluate it at any theta with
    :meth:`DistributedGraph.evaluate`.

    Budgets (``None`` lifts one; refused with :class:`~exact.errors.EnumerationTooLarge` as in ``compile_graph``):
    ``max_nodes`` bounds the nodes over all layers and workers; ``max_memory`` is *per worker* (bytes, or
    ``"auto"``: :data:`~exact.engines.graph.compiled.MEMORY_FRACTION` of its host's available memory shared by the workers on that
    host): the build is refused when the busiest worker's share of the largest layer's construction (its children's
    beliefs and their merge grid) is projected past it, and each worker spills the edges of new layers to
    memory-mapped files in ``spill_directory`` (default: a temporary directory on the worker) once its resident
    layers exceed ``spill_after`` bytes (default: half its budget; None with no budget: never).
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
    W = cluster.default_workers if workers is None else workers
    if isinstance(W, bool) or not isinstance(W, (int, np.integer)) or W < 1:
        raise InvalidArgument(f"workers must be a whole number >= 1; got {workers!r}")
    W = int(W)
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


def _worker_budgets(graph: DistributedGraph, max_memory, spill_after) -> list[int | None]:
    """Each worker's memory budget (``max_memory``, or its share of its host's, see compile_distributed_graph);
    each worker is given its spill threshold (``spill_after``, or half its budget)."""
    b = graph.backend
    hosts = graph._run([(None, w, b.call(s, "host")[0]) for w, s in enumerate(graph.shards)], "start")
    if max_memory is None:
        budgets = [None] * graph.workers
    elif max_memory == "auto":
        per_host = {}
        for h in hosts:
            per_host[h["host"]] = per_host.get(h["host"], 0) + 1
        budgets = [
            None if h["available"] is None else int(MEMORY_FRACTION * h["available"] / per_host[h["host"]])
            for h in hosts
        ]
    else:
        budgets = [int(max_memory)] * graph.workers
    thresholds = [
        spill_after if spill_after is not None else None if budget is None else budget // 2 for budget in budgets
    ]
    graph._run(
        [
            (None, w, b.call(s, "set_spill_threshold", threshold)[0])
            for w, (s, threshold) in enumerate(zip(graph.shards, thresholds))
        ],
        "start",
    )
    return budgets


def _build(graph: DistributedGraph, budgets: list, max_nodes, progress) -> None:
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
            peak_rss=[max(e["peak_rss"], m["peak_rss"]) for e, m in zip(expanded, merged)],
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
    graph: DistributedGraph, sizes: list[int], budgets: list, max_nodes, report: LayerReport, N: int
) -> None:
    """The budgets of :func:`compile_distributed_graph` after layer ``report.layer``: nodes over all workers as
    in :func:`exact.engines.graph.compiled.compile_graph`; the busiest worker's share of the largest layer's construction."""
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


__all__ = [
    "DistributedGraph",
    "GraphShard",
    "LayerReport",
    "RayCluster",
    "WorkerLost",
    "compile_distributed_graph",
    "estimate_distributed",
    "owners",
]
