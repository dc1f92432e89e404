"""Benchmark of the distributed engine (issue 17) against the single-process engine, on one machine.

Run:  OMP_NUM_THREADS=1 python benchmarks/distributed.py [--example 12 13 14] [--sensing 7 8 9] [--workers 1 2]

For the paper's example (paper semantics, overlapping goals, K = 2) and the seeded sensing model of
``benchmarks/sensing_model.py`` (K = 2), at each horizon:

- single process: compile + one evaluation in a fresh Python process (so its peak resident memory, ru_maxrss, is the
  engine's alone), wall and CPU seconds;
- the distributed engine with W local workers (Ray, fresh worker processes for each case): compile + one
  evaluation (wall), the CPU seconds of the driver and of every worker, each worker's peak resident memory, the
  bytes exchanged between workers in the construction and in each evaluation.

The issue's targets: peak memory per worker with 2 workers <= 60% of the single-process peak, and the time of 2
local workers <= 2x that of one process at the largest size. The machine has 2 cores shared with other agents:
wall times carry their load; the CPU columns less so. A case whose single-process run is projected past the memory
this machine has free is skipped, and said so.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from sensing_model import sensing_controller, sensing_model  # noqa: E402  (benchmarks/sensing_model.py)

from exact import load_example  # noqa: E402
from exact.engines.distributed.cluster import RayCluster  # noqa: E402
from exact.engines.distributed.graph import compile_distributed_graph  # noqa: E402
from exact.engines.graph.budgets import available_memory  # noqa: E402

SINGLE = """
import json, resource, sys, time
import numpy as np
sys.path.insert(0, {here!r})
from exact import compile_graph
from exact.engines.dispatch import single_blas_thread
from distributed import problem
product, controller = problem({model!r})
theta = np.random.default_rng(0).normal(size=controller.parameter_shape)
with single_blas_thread():
    cpu, wall = time.process_time(), time.perf_counter()
    graph = compile_graph(product, controller, {horizon}, max_nodes=None, max_memory=None)
    value = graph.evaluate(theta)
    out = dict(wall=time.perf_counter() - wall, cpu=time.process_time() - cpu, nodes=graph.nodes,
               entropy=value.entropy_nats, peak=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
print(json.dumps(out))
"""


def problem(model: str):
    if model == "example":
        p = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
        return p.product, p.controller()
    product = sensing_model()
    return product, sensing_controller(product)


def single_process(model: str, horizon: int, timeout: float) -> dict | None:
    code = SINGLE.format(here=HERE, model=model, horizon=horizon)
    env = dict(os.environ, OMP_NUM_THREADS="1")
    try:
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=timeout)
    except subprocess.TimeoutExpired:
        return None
    if done.returncode != 0:
        print(f"  single process failed: {done.stderr.strip().splitlines()[-1:]}", file=sys.stderr)
        return None
    return json.loads(done.stdout.strip().splitlines()[-1])


def distributed(model: str, horizon: int, workers: int) -> dict:
    product, controller = problem(model)
    theta = np.random.default_rng(0).normal(size=controller.parameter_shape)
    with RayCluster(workers) as cluster:  # within this process's Ray connection: fresh worker processes
        cluster.warm_up(workers)
        cpu, wall = time.process_time(), time.perf_counter()
        graph = compile_distributed_graph(
            product, controller, horizon, cluster, workers=workers, max_nodes=None, max_memory=None
        )
        value = graph.evaluate(theta)
        seconds = time.perf_counter() - wall
        driver_cpu = time.process_time() - cpu
        wall = time.perf_counter()
        graph.evaluate(theta)
        evaluation = time.perf_counter() - wall
        stats = graph.stats()
        out = dict(
            wall=seconds,
            cpu=driver_cpu + sum(s["cpu"] for s in stats),
            nodes=graph.nodes,
            entropy=value.entropy_nats,
            peaks=[s["peak_rss"] for s in stats],
            construction_bytes=sum(r.bytes for r in graph.reports),
            evaluation_bytes=graph.evaluation_bytes,
            evaluation=evaluation,
            driver_cpu=driver_cpu,
        )
        graph.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--example", type=int, nargs="*", default=[12, 13, 14])
    parser.add_argument("--sensing", type=int, nargs="*", default=[7, 8, 9])
    parser.add_argument("--workers", type=int, nargs="*", default=[1, 2])
    parser.add_argument("--timeout", type=float, default=1800, help="seconds for one single-process case")
    args = parser.parse_args()
    print(
        f"OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}, {os.cpu_count()} cores, "
        f"{(available_memory() or 0) / 2**30:.1f} GB available at the start"
    )
    print(
        "| model | T | nodes | engine | wall s | CPU s | peak RSS MB (per worker) | peak / single | bytes moved "
        "(compile) | bytes / evaluation | evaluation s | time / single |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    with RayCluster(max(args.workers)):
        for model, horizons in (("example", args.example), ("sensing", args.sensing)):
            for horizon in horizons:
                single = single_process(model, horizon, args.timeout)
                name = "paper example" if model == "example" else "sensing model"
                if single is None:
                    print(
                        f"| {name} | {horizon} | - | single process | not run (over {args.timeout:.0f} s or out of "
                        f"memory) | | | | | | | |",
                        flush=True,
                    )
                else:
                    print(
                        f"| {name} | {horizon} | {single['nodes']:,} | single process | {single['wall']:.1f} "
                        f"| {single['cpu']:.1f} | {single['peak'] / 2**20:.0f} | 1 | 0 | 0 | - | 1 |",
                        flush=True,
                    )
                for workers in args.workers:
                    try:
                        r = distributed(model, horizon, workers)
                    except Exception as err:  # e.g. a worker out of memory: said, and the next case runs
                        print(
                            f"| {name} | {horizon} | - | {workers} workers | failed: {type(err).__name__}: "
                            f"{str(err)[:120]} | | | | | | | |",
                            flush=True,
                        )
                        continue
                    peaks = ", ".join(f"{p / 2**20:.0f}" for p in r["peaks"])
                    ratio = f"{max(r['peaks']) / single['peak']:.2f}" if single else "-"
                    slower = f"{r['wall'] / single['wall']:.2f}" if single else "-"
                    agree = "" if single is None else f" (dH {abs(r['entropy'] - single['entropy']):.0e})"
                    print(
                        f"| {name} | {horizon} | {r['nodes']:,} | {workers} workers{agree} | {r['wall']:.1f} "
                        f"| {r['cpu']:.1f} | {peaks} | {ratio} | {r['construction_bytes'] / 2**20:.0f} MB "
                        f"| {r['evaluation_bytes'] / 2**20:.1f} MB | {r['evaluation']:.2f} | {slower} |",
                        flush=True,
                    )


if __name__ == "__main__":
    main()
