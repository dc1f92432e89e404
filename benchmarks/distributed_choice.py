"""The measured choice of a distributed engine (issue 17): Ray against Dask on the per-layer exchange.

Run:  OMP_NUM_THREADS=1 python benchmarks/distributed_choice.py [--example-horizon 10] [--sensing-horizon 6]

Both frameworks drive the same worker code, :class:`exact.engines.distributed.shard.GraphShard` (one per worker process:
it expands its nodes, routes each distinct child row to the owner of its merge key, merges what it receives, and runs
its share of the passes), through the same driver, :func:`exact.engines.distributed.graph.compile_distributed_graph`;
only the backend differs:

- Ray (:class:`exact.engines.distributed.cluster.RayCluster`): one actor a worker; the pieces of each exchange are
  object refs that go from actor to actor through the object store (the driver only passes the refs; a whole pass is
  submitted at once and Ray orders it by the refs);
- Dask (:class:`DaskBackend` below): one actor a worker of a ``LocalCluster`` (``distributed`` actors, one thread a
  worker); an actor's results come back to the client, which hands each piece to the actor it is for, so every
  exchanged byte travels worker -> client -> worker, and each layer waits for the one before.

Workload: the paper's example (paper semantics, overlapping goals, K = 2) and the seeded random sensing model of
``benchmarks/sensing_model.py`` (32 positions x 3 types, 5 actions, K = 2), with 1 and 2 local workers. For each:
the cluster's start-up, the compile (wall, the largest layer's wall time, and the CPU seconds of the driver and of
every process of the cluster, from psutil), one evaluation (value and both gradients; best of 3, wall and CPU),
the bytes moved between workers (construction and per evaluation), and each worker's peak resident memory; the
single-process engine in the same process is the baseline. The machine has 2 cores shared with other agents:
wall times measure them too, CPU times less so.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import sys
import time

import numpy as np
import psutil

HERE = os.path.dirname(os.path.abspath(__file__))
# benchmarks/distributed.py would shadow Dask's package `distributed`: this folder leaves the path (also in Dask's
# worker processes, which import this script again), and benchmarks/sensing_model.py is loaded from its file.
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != HERE]
_spec = importlib.util.spec_from_file_location("sensing_model", os.path.join(HERE, "sensing_model.py"))
_sensing = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_sensing)
sensing_model, sensing_controller = _sensing.sensing_model, _sensing.sensing_controller

# Imported once this folder has left sys.path (above).
from exact import EngineOptions, compile_graph, load_example  # noqa: E402
from exact.engines.dispatch import single_blas_thread  # noqa: E402
from exact.engines.distributed.cluster import RayCluster  # noqa: E402
from exact.engines.distributed.graph import compile_distributed_graph  # noqa: E402
from exact.engines.distributed.shard import GraphShard  # noqa: E402


class _Part:
    """Item ``index`` (None: all) of a Dask actor call's result, fetched once."""

    def __init__(self, future, index):
        self.future, self.index = future, index

    def value(self):
        result = self.future.result()
        return result if self.index is None else result[self.index]


class DaskBackend:
    """The backend interface of :class:`exact.engines.distributed.graph.DistributedGraph` on a Dask ``LocalCluster``."""

    def __init__(self, workers: int):
        from distributed import Client, LocalCluster

        self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
        self.client = Client(self.cluster)
        self.default_workers = workers

    def start(self, workers: int, *args) -> list:
        addresses = sorted(self.client.scheduler_info()["workers"])
        futures = [
            self.client.submit(GraphShard, w, workers, *args, actor=True, workers=[addresses[w]], pure=False)
            for w in range(workers)
        ]
        return [future.result() for future in futures]

    def call(self, handle, method: str, *args, returns: int = 1) -> list:
        args = [a.value() if isinstance(a, _Part) else a for a in args]
        future = getattr(handle, method)(*args)
        return [_Part(future, None)] if returns == 1 else [_Part(future, i) for i in range(returns)]

    def put(self, value):
        return value

    def get(self, handles: list) -> list:
        return [h.value() for h in handles]

    def lost(self, err: BaseException) -> bool:
        return isinstance(err, OSError)

    def discard(self) -> None:
        pass

    def release(self, handles: list) -> None:
        for handle in handles:
            handle.remove_spill().result()

    def close(self) -> None:
        self.client.close()
        self.cluster.close()


def cluster_cpu() -> float:
    """CPU seconds (user + system) of this process and every process it started (the cluster's)."""
    me = psutil.Process()
    total = sum(me.cpu_times()[:2])
    for child in me.children(recursive=True):
        try:
            total += sum(child.cpu_times()[:2])
        except psutil.Error:
            pass
    return total


def workloads(example_horizon: int, sensing_horizon: int):
    problem = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
    yield f"paper example, T = {example_horizon}", problem.product, problem.controller(), example_horizon
    product = sensing_model()
    yield f"sensing model, T = {sensing_horizon}", product, sensing_controller(product), sensing_horizon


def measure(backend, workers: int, product, controller, horizon: int, theta) -> dict:
    cpu, wall = cluster_cpu(), time.perf_counter()
    graph = compile_distributed_graph(
        product, controller, horizon, backend, workers=workers, max_nodes=None, max_memory=None
    )
    compile_wall, compile_cpu = time.perf_counter() - wall, cluster_cpu() - cpu
    evaluations = []
    for _ in range(3):
        cpu, wall = cluster_cpu(), time.perf_counter()
        value = graph.evaluate(theta)
        evaluations.append((time.perf_counter() - wall, cluster_cpu() - cpu))
    stats = graph.stats()
    out = dict(
        nodes=graph.nodes,
        value=value,
        compile_wall=compile_wall,
        compile_cpu=compile_cpu,
        largest_layer=max(r.seconds for r in graph.reports),
        eval_wall=min(e[0] for e in evaluations),
        eval_cpu=min(e[1] for e in evaluations),
        construction_bytes=sum(r.bytes for r in graph.reports),
        evaluation_bytes=graph.evaluation_bytes,
        peak_rss=[s["peak_rss"] for s in stats],
    )
    graph.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--example-horizon", type=int, default=10)
    parser.add_argument("--sensing-horizon", type=int, default=6)
    args = parser.parse_args()
    print(f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}, {os.cpu_count()} cores")
    cases = list(workloads(args.example_horizon, args.sensing_horizon))
    baselines = {}
    for name, product, controller, horizon in cases:
        theta = np.random.default_rng(0).normal(size=controller.parameter_shape)
        with single_blas_thread():
            cpu, wall = time.process_time(), time.perf_counter()
            graph = compile_graph(product, controller, horizon, engine=EngineOptions(max_nodes=None, max_memory=None))
            compile_wall, compile_cpu = time.perf_counter() - wall, time.process_time() - cpu
            cpu, wall = time.process_time(), time.perf_counter()
            value = graph.evaluate(theta)
            baselines[name] = (
                compile_wall,
                compile_cpu,
                time.perf_counter() - wall,
                time.process_time() - cpu,
                value,
                graph.nodes,
            )
        del graph
    print(
        "| framework | workers | start s | workload | nodes | compile wall s | compile CPU s | largest layer s "
        "| eval wall ms | eval CPU ms | bytes moved (compile) | bytes / eval | peak RSS per worker MB "
        "| |H - H_single| |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, (cw, cc, ew, ec, _value, nodes) in baselines.items():
        print(
            f"| single process | - | 0 | {name} | {nodes:,} | {cw:.2f} | {cc:.2f} | - | {ew * 1e3:.1f} "
            f"| {ec * 1e3:.1f} | 0 | 0 | - | 0 |"
        )
    for framework in ("ray", "dask"):
        for workers in (1, 2):
            wall = time.perf_counter()
            backend = RayCluster(workers) if framework == "ray" else DaskBackend(workers)
            start = time.perf_counter() - wall
            try:
                for name, product, controller, horizon in cases:
                    theta = np.random.default_rng(0).normal(size=controller.parameter_shape)
                    r = measure(backend, workers, product, controller, horizon, theta)
                    error = abs(r["value"].entropy_nats - baselines[name][4].entropy_nats)
                    rss = ", ".join(f"{b / 2**20:.0f}" for b in r["peak_rss"])
                    print(
                        f"| {framework} | {workers} | {start:.1f} | {name} | {r['nodes']:,} | {r['compile_wall']:.2f} "
                        f"| {r['compile_cpu']:.2f} | {r['largest_layer']:.2f} | {r['eval_wall'] * 1e3:.1f} "
                        f"| {r['eval_cpu'] * 1e3:.1f} | {r['construction_bytes'] / 2**20:.1f} MB "
                        f"| {r['evaluation_bytes'] / 2**10:.0f} KB | {rss} | {error:.1e} |",
                        flush=True,
                    )
            finally:
                backend.close()


if __name__ == "__main__":
    main()
