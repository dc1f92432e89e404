"""The workers of a distributed graph: a Ray cluster, local or remote, and one actor a worker process.

Ray is imported only here, and only when a cluster is used (``pip install 'exact-perception[distributed]'``);
docs/distributed.md says why Ray (a measured comparison with Dask) and how to run on a real cluster.
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

import numpy as np

from ...errors import ExactError, InvalidArgument
from ...model.controllers import FiniteStateController
from ...model.product import ProductPOMDP
from ..sampled import Sampler
from .shard import FloatArray, GraphShard

#: A shard of a graph on a worker: (the worker's actor, the graph's key there).
Handle = tuple[Any, int]


class WorkerLost(ExactError):
    """A worker of the cluster died (or became unreachable) while it held part of a graph: the graph is gone.

    Attributes: ``layer`` (the layer being built or passed; None outside the layers), ``worker`` (its index),
    ``phase``."""

    def __init__(self, message: str, *, layer: int | None, worker: int, phase: str) -> None:
        super().__init__(message)
        self.layer, self.worker, self.phase = layer, worker, phase


class RayCluster:
    """Workers for distributed graphs: a local Ray cluster of ``workers`` processes started here (and stopped by
    :meth:`close`), or an existing cluster at ``address`` (``HOST:PORT``, or ``"auto"``), which :meth:`close`
    only disconnects from. Ray allows one connection a process: when this process is already connected, the
    connection is used as it is (and left open by :meth:`close`). Use as a context manager."""

    def __init__(self, workers: int | None = None, *, address: str | None = None) -> None:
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
        options: dict[str, Any] = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)
        if not self.owned:
            pass
        elif workers is not None:
            ray.init(num_cpus=int(workers), **options)
        else:
            try:
                ray.init(address=address, **options)
            except ConnectionError as err:
                raise InvalidArgument(f"address {address!r}: no Ray cluster there ({err})") from None
        self.default_workers = (
            int(workers) if workers is not None else max(1, int(ray.cluster_resources().get("CPU", 1)))
        )
        self._ray: ModuleType | None = ray
        self._workers: list[Any] = []
        self._graphs = 0

    @property
    def ray(self) -> ModuleType:
        """The connected ``ray`` module."""
        if self._ray is None:
            raise InvalidArgument("this cluster was closed")
        return self._ray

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

    def __exit__(self, *exc: object) -> None:
        self.close()

    # the backend interface of DistributedGraph: start, call, put, get, lost, discard, release

    def _pool(self, workers: int) -> list[Any]:
        """The first ``workers`` worker processes (Ray actors), started when missing; they outlive a graph, so
        compiling again does not pay their start-up (each one imports this package)."""
        if len(self._workers) < workers:
            actor = self.ray.remote(num_cpus=0, max_restarts=0)(_Worker)
            strategy = "DEFAULT" if self.local else "SPREAD"
            self._workers += [
                actor.options(scheduling_strategy=strategy).remote() for _ in range(workers - len(self._workers))
            ]
        return self._workers[:workers]

    def warm_up(self, workers: int) -> None:
        """Start ``workers`` worker processes now (a timed compile then does not include their start-up)."""
        self.ray.get([actor.drop.remote(-1) for actor in self._pool(workers)])

    def start(self, workers: int, *args: object) -> list[Handle]:
        """A new graph's shards, ``GraphShard(w, workers, *args)`` on worker w."""
        self._graphs += 1
        handles = [(actor, self._graphs) for actor in self._pool(workers)]
        self.ray.get([actor.create.remote(key, w, workers, *args) for w, (actor, key) in enumerate(handles)])
        return handles

    def call(self, handle: Handle, method: str, *args: object, returns: int = 1) -> list[Any]:
        """``shard.method(*args)`` on the shard ``handle``: ``returns`` object refs."""
        actor, key = handle
        if returns == 1:
            return [actor.call.remote(key, method, *args)]
        return list(actor.call.options(num_returns=returns).remote(key, method, *args))

    def put(self, value: object) -> Any:
        """``value`` in the object store, once for every call that passes it."""
        return self.ray.put(value)

    def get(self, handles: list[Any]) -> list[Any]:
        """The values of object refs."""
        return list(self.ray.get(list(handles)))

    def lost(self, err: BaseException) -> bool:
        """Whether ``err`` says a worker died or became unreachable."""
        exceptions = self.ray.exceptions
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
            self.ray.kill(actor)
        self._workers = []

    def release(self, handles: list[Handle]) -> None:
        """Drop a graph's shards (and their spilled files) from its workers."""
        alive = set(map(id, self._workers))
        refs = [actor.drop.remote(key) for actor, key in handles if id(actor) in alive]
        try:
            self.ray.get(refs)
        except Exception:  # a worker lost meanwhile: nothing of it to drop
            pass

    def map(self, method: str, arguments: list[tuple[Any, ...]], shared: tuple[Any, ...] = ()) -> list[Any]:
        """``[worker_w.method(*shared, *arguments[w])]`` on the first len(arguments) workers (``shared`` put in the
        object store once)."""
        refs = [self.ray.put(value) for value in shared]
        pool = self._pool(len(arguments))
        return list(
            self.ray.get([getattr(actor, method).remote(*refs, *a) for actor, a in zip(pool, arguments, strict=True)])
        )


class _Worker:
    """A worker process of a :class:`RayCluster`: the :class:`~exact.engines.distributed.shard.GraphShard` of each
    graph it holds part of, by key."""

    def __init__(self) -> None:
        self.shards: dict[int, GraphShard] = {}

    def create(self, key: int, *args: Any) -> None:
        self.shards[key] = GraphShard(*args)

    def call(self, key: int, method: str, *args: object) -> Any:
        return getattr(self.shards[key], method)(*args)

    def drop(self, key: int) -> None:
        shard = self.shards.pop(key, None)
        if shard is not None:
            shard.remove_spill()

    def draw_chunks(
        self,
        product: ProductPOMDP,
        controller: FiniteStateController,
        horizon: int,
        theta: FloatArray,
        streams: list[Any],
    ) -> list[dict[str, Any]]:
        """The chunks of ``streams`` (:func:`~exact.engines.sampled.sample_streams`), drawn."""
        return Sampler(product, controller, horizon).draw_chunks(theta, streams)


def _import_ray() -> ModuleType:
    try:
        import ray
    except ImportError:
        raise InvalidArgument("the distributed engine needs Ray: pip install 'exact-perception[distributed]'") from None
    return ray


__all__ = ["RayCluster", "WorkerLost"]
