"""Benchmark of the exact tree engine on the paper's example: sequences, seconds per value+gradient and sequences
per second at T = 3..8 under both semantics.

Run:  python benchmarks/exact_engine.py [--max-horizon 8] [--repeats 5]

Every time is also printed as a ratio to a calibration workload run in the same process (a fixed dense numpy
product of the same shape the engine uses), so that figures from different machines can be compared, and the
T = 5 figure as a ratio to the 5 ms target.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from exact.enumeration import evaluate
from exact.examples import load_example

TARGET_T5_SECONDS = 0.005


def best_time(fn, repeats: int) -> float:
    fn()  # warm-up
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def calibration(repeats: int) -> float:
    """A fixed workload: 10 products of a (7644 x 64) block with a (64 x 64) matrix, as in one T = 5 layer."""
    rng = np.random.default_rng(0)
    block, op = rng.random((7644, 64)), rng.random((64, 64))
    return best_time(lambda: [block @ op for _ in range(10)], repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-horizon", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    base = calibration(args.repeats)
    print(f"calibration workload: {base * 1e3:.3f} ms (ratios below are engine time / this)")
    print("| semantics | T | sequences | ms per value+gradient | sequences/s | ratio to calibration |")
    print("|---|---|---|---|---|---|")
    for semantics in ("paper", "authors-code"):
        problem = load_example("uav-ground-robot", goals="overlapping", semantics=semantics)
        controller = problem.controller()
        theta = np.random.default_rng(0).normal(size=controller.parameter_shape)
        for horizon in range(3, args.max_horizon + 1):
            result = {}

            def run():
                result["ev"] = evaluate(problem.product, controller, theta, horizon, convention=problem.convention,
                                        max_sequences=None)

            seconds = best_time(run, args.repeats if horizon < 8 else 1)
            n = result["ev"].sequences
            print(f"| {semantics} | {horizon} | {n} | {seconds * 1e3:.2f} | {n / seconds:.3g} | {seconds / base:.2f} |")
            if semantics == "paper" and horizon == 5:
                t5 = seconds
    print(f"\npaper semantics, T = 5: {t5 * 1e3:.2f} ms = {t5 / TARGET_T5_SECONDS:.2f} x the 5 ms target")


if __name__ == "__main__":
    main()
