"""Benchmark of the sampled estimators on the paper's example: seconds per iteration of the sampled descent at
M = 1000, T = 5 (the paper's setting), and samples per second at M = 10^5, under both semantics.

Run:  python benchmarks/sampled.py [--repeats 5] [--iterations 50]

One iteration = M fresh sequences drawn, H, P, P(Z), both gradients and the standard errors estimated, one step
of eq. (3): ``minimize_objective(method="fixed-step", estimator="sampled")`` timed over ``--iterations`` steps,
divided by its evaluations.
Every time is also printed as a ratio to two baselines timed in the same process: the calibration workload of
benchmarks/exact_engine.py, and one exact value+gradient of the tree engine at the same T (the exact alternative).
The paper's 4.7 s per iteration (i7-12700) and the authors' loop at 12.5 s on these machines are quoted, not run.
"""

from __future__ import annotations

import argparse

import numpy as np
from exact_engine import calibration  # benchmarks/exact_engine.py: a fixed workload
from timing import best_time  # benchmarks/timing.py: best of n runs after a warm-up

from exact.engines.options import SamplingOptions
from exact.engines.sampled import Sampler
from exact.engines.tree import evaluate_tree
from exact.examples import load_example
from exact.optimize.minimize import minimize_objective

TARGET_ITERATION_SECONDS = 0.010
PAPER_SECONDS, AUTHORS_LOOP_SECONDS = 4.7, 12.5


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--iterations", type=int, default=50)
    args = parser.parse_args()
    base = calibration(args.repeats)
    print(f"calibration workload: {base * 1e3:.3f} ms")
    print(
        "| semantics | gradient | ms per iteration (M = 1000, T = 5) | x target 10 ms | ratio to calibration "
        "| ratio to exact tree T = 5 | samples/s drawn (M = 1e5) | samples/s estimated (M = 1e5) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for semantics, gradients in (("paper", ("true",)), ("authors-code", ("true", "biased"))):
        problem = load_example("uav-ground-robot", semantics=semantics)
        controller = problem.controller()
        theta = np.random.default_rng(0).normal(size=controller.parameter_shape)
        product = problem.product
        tree = best_time(lambda: evaluate_tree(product, controller, theta, 5), args.repeats)
        sampler = Sampler(product, controller, 5)
        for gradient in gradients:

            def descend():
                return minimize_objective(
                    product,
                    controller,
                    5,
                    theta0=theta,
                    method="fixed-step",
                    options={"maxiter": args.iterations},
                    sampling=SamplingOptions(samples=1000, rng=1),
                    gradient=gradient,
                )

            iteration = best_time(descend, args.repeats) / (args.iterations + 1)
            drawn = best_time(lambda: sampler.draw(theta, 100_000, 2), args.repeats)
            estimated = best_time(lambda: sampler.estimate(theta, 100_000, 2, gradient=gradient), args.repeats)
            print(
                f"| {semantics} | {gradient} | {iteration * 1e3:.2f} | {iteration / TARGET_ITERATION_SECONDS:.2f} "
                f"| {iteration / base:.3f} | {iteration / tree:.2f} | {1e5 / drawn:.3g} | {1e5 / estimated:.3g} |"
            )
            if semantics == "authors-code" and gradient == "biased":
                print(
                    f"\nauthors' algorithm (authors-code, biased, M = 1000, T = 5): {iteration * 1e3:.2f} ms per "
                    f"iteration = 1/{AUTHORS_LOOP_SECONDS / iteration:.0f} of their loop on these machines "
                    f"({AUTHORS_LOOP_SECONDS} s), 1/{PAPER_SECONDS / iteration:.0f} of the paper's {PAPER_SECONDS} s"
                )


if __name__ == "__main__":
    main()
