"""Benchmark of the exact engines on the paper's example (overlapping goals, K = 2, 171 parameters).

Run:  python benchmarks/exact_engine.py [--tree-max 8] [--merged-max 12] [--repeats 5]

1. The tree engine (the oracle) under both semantics, T = 3..tree-max: sequences, ms per value+gradient,
   sequences per second.
2. Both engines side by side under paper semantics, T = 3..merged-max: merged nodes, seconds, peak memory
   (tracemalloc, numpy's allocations included), and the ratio tree time / merged time where the tree still runs.

Every time is also given as a ratio to a calibration workload timed in the same process (a fixed dense numpy
product), so that figures from different machines can be compared.
"""

from __future__ import annotations

import argparse

import numpy as np
from timing import best_time, peak_memory  # benchmarks/timing.py

from exact import EngineOptions
from exact.engines.dispatch import evaluate as evaluate_engine
from exact.engines.tree import evaluate_tree
from exact.examples import load_example

TARGETS = {5: 0.005, 10: 1.0, 12: 10.0}  # seconds per value+gradient, merged engine, paper semantics


def calibration(repeats: int) -> float:
    """A fixed workload: 10 products of a (7644 x 64) block with a (64 x 64) matrix."""
    rng = np.random.default_rng(0)
    block, op = rng.random((7644, 64)), rng.random((64, 64))
    return best_time(lambda: [block @ op for _ in range(10)], repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tree-max", type=int, default=8)
    parser.add_argument("--merged-max", type=int, default=12)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    base = calibration(args.repeats)
    print(f"calibration workload: {base * 1e3:.3f} ms (ratios are engine time / this)\n")

    print("1. tree engine")
    print("| semantics | T | sequences | ms per value+gradient | sequences/s | ratio to calibration |")
    print("|---|---|---|---|---|---|")
    tree_seconds = {}
    for semantics in ("paper", "authors-code"):
        problem = load_example("uav-ground-robot", goals="overlapping", semantics=semantics)
        controller = problem.controller()
        theta = np.random.default_rng(0).normal(size=controller.parameter_shape)
        for horizon in range(3, args.tree_max + 1):
            out = {}

            def run():
                out["ev"] = evaluate_tree(problem.product, controller, theta, horizon, max_sequences=None)

            seconds = best_time(run, args.repeats if horizon < 8 else 1)
            n = out["ev"].sequences
            if semantics == "paper":
                tree_seconds[horizon] = seconds
            print(f"| {semantics} | {horizon} | {n} | {seconds * 1e3:.2f} | {n / seconds:.3g} | {seconds / base:.2f} |")

    print("\n2. merged engine vs tree engine, paper semantics")
    print("| T | sequences | merged nodes | merged s | peak MiB | tree s | tree / merged | ratio to calibration |")
    print("|---|---|---|---|---|---|---|---|")
    problem = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
    controller = problem.controller()
    theta = np.random.default_rng(0).normal(size=controller.parameter_shape)
    for horizon in range(3, args.merged_max + 1):

        def run():
            return evaluate_engine(
                problem.product, controller, theta, horizon, engine=EngineOptions(engine="merged", max_nodes=None)
            )

        seconds = best_time(run, args.repeats if horizon < 10 else 1)
        peak, ev = peak_memory(run)
        tree = tree_seconds.get(horizon)
        ratio = f"{tree / seconds:.1f}" if tree else "-"
        print(
            f"| {horizon} | {ev.sequences:.3g} | {ev.nodes} | {seconds:.4f} | {peak:.1f} | "
            f"{f'{tree:.4f}' if tree else '-'} | {ratio} | {seconds / base:.2f} |"
        )
        if horizon in TARGETS:
            print(f"|   | target <= {TARGETS[horizon]} s: {seconds / TARGETS[horizon]:.2f} x the target |||||||")


if __name__ == "__main__":
    main()
