"""Benchmark of rational mode against the float engines on the paper's example (overlapping goals, K = 2, theta = 0).

Run:  python benchmarks/rational.py [--max-horizon 5] [--repeats 5]

For each semantics and T = 3..max-horizon: the rational engine (:func:`exact.engines.rational.evaluate_rational`, the
uniform policy as Fractions, P exact and the law of the posterior from which H is a closed form), its per-sequence
variant (:func:`exact.engines.rational.sequence_posteriors`, no merging), and, as the baseline in the same process, the
float engines at theta = 0 (:func:`exact.engines.tree.evaluate_tree`, the tree; :func:`exact.engines.dispatch.evaluate`
with ``engine="merged"``, compile + evaluate), each one value+gradient call (the product carries its exact numbers, so
there is nothing to convert). The rational time excludes the digits of H (reported at T = 5). Best of ``repeats`` runs
after a warm-up.
"""

from __future__ import annotations

import argparse

from timing import best_time  # benchmarks/timing.py: best of n runs after a warm-up

from exact.engines.dispatch import evaluate as evaluate_engine
from exact.engines.rational import evaluate_rational, sequence_posteriors
from exact.engines.tree import evaluate_tree
from exact.examples import load_example
from exact.model.tabular import TabularController


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-horizon", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(
        "| semantics | T | sequences | rational nodes | float tree (ms) | float merged (ms) | rational (ms) | "
        "rational per-sequence (ms) | rational / tree | rational / merged | P(W_T = 1) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for semantics in ("paper", "authors-code"):
        problem = load_example("uav-ground-robot", goals="overlapping", semantics=semantics)
        softmax = problem.controller()
        theta = softmax.zero_parameters()
        exact = problem.exact_product()  # the product carries its exact numbers (exact.model.tables)
        uniform = TabularController.uniform(softmax)
        for horizon in range(3, args.max_horizon + 1):
            out = {}
            tree = best_time(lambda: evaluate_tree(problem.product, softmax, theta, horizon), args.repeats)
            merged = best_time(
                lambda: evaluate_engine(problem.product, softmax, theta, horizon, engine="merged"), args.repeats
            )
            rational = best_time(lambda: out.update(ev=evaluate_rational(exact, uniform, horizon)), args.repeats)
            listed = best_time(lambda: sequence_posteriors(exact, uniform, horizon), args.repeats)
            ev = out["ev"]
            print(
                f"| {semantics} | {horizon} | {ev.sequences} | {ev.nodes} | {tree * 1e3:.2f} | {merged * 1e3:.2f} | "
                f"{rational * 1e3:.1f} | {listed * 1e3:.1f} | {rational / tree:.0f} | {rational / merged:.0f} | "
                f"{ev.success_probability} |"
            )
        digits = best_time(lambda: out["ev"].entropy_digits(30), args.repeats)
        print(
            f"\n{semantics}: H to 30 digits at "
            f"T = {args.max_horizon}: {digits * 1e3:.1f} ms ({len(out['ev'].log_coefficients())} terms c_r log r)\n"
        )


if __name__ == "__main__":
    main()
