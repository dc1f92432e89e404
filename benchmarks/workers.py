"""Threads over a layer's chunks: compile_graph(..., workers=k) against workers=1 on the authors' grid, in one
process, with the graphs compared array for array.

Run:  OMP_NUM_THREADS=1 python benchmarks/workers.py [--horizons 8 9] [--workers 1 2] [--repeats 1]

Per horizon and number of workers: the wall seconds (``time.perf_counter``) and CPU seconds of this process (all its
threads, ``time.process_time``) of the compile, best of ``--repeats``, the speed-up in wall time against one worker
and whether the graph equals the one worker's bit for bit. Wall time is what threads can shorten; on a machine
shared with other work, the wall times measure the others too (the CPU seconds say how much work was done).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from exact import load_example
from exact.engines.dispatch import single_blas_thread
from exact.engines.graph.compiled import compile_graph


def same_graph(a, b) -> bool:
    """Every stored array of every layer equal (dtype, shape, values) and the sequence counts equal."""
    if len(a.layers) != len(b.layers):
        return False
    for x, y in zip(a.layers, b.layers, strict=True):
        u, v = x.arrays(), y.arrays()
        if u.keys() != v.keys() or any(u[k].dtype != v[k].dtype or not np.array_equal(u[k], v[k]) for k in u):
            return False
    return bool(np.array_equal(a._node_sequences, b._node_sequences))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizons", type=int, nargs="*", default=[8, 9])
    parser.add_argument("--workers", type=int, nargs="*", default=[1, 2])
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    problem = load_example("active-perception")
    c = problem.controller(2)
    print("| T | nodes | workers | wall s | CPU s | wall speed-up | same graph as 1 worker |")
    print("|---|---|---|---|---|---|---|")
    for horizon in args.horizons:
        reference = None
        base_wall = None
        for workers in args.workers:
            wall = cpu = float("inf")
            for _ in range(args.repeats):
                with single_blas_thread():
                    w0, c0 = time.perf_counter(), time.process_time()
                    graph = compile_graph(problem.product, c, horizon, workers=workers)
                    wall, cpu = min(wall, time.perf_counter() - w0), min(cpu, time.process_time() - c0)
            if reference is None:
                reference, base_wall = graph, wall
            same = same_graph(reference, graph)
            print(
                f"| {horizon} | {graph.nodes:,} | {workers} | {wall:.2f} | {cpu:.2f} | {base_wall / wall:.2f}x | "
                f"{'yes' if same else 'NO'} |",
                flush=True,
            )
            del graph
        del reference


if __name__ == "__main__":
    main()
