"""The memory K as a setting to explore: the best objective H - alpha P and the largest P(W_T = 1) that the
last-K-observations controllers reach, K = 0..4, on the four settings of the paper's experiment (T = 5, alpha = 1).

Run:  python benchmarks/memory.py [--max-memory 4] [--starts 5] [--seed 0]

Each figure is the best of ``--starts`` L-BFGS-B runs on exact gradients (theta = 0 first, then seeded random
starts; max P also from the objective's optimum); local optima, so lower bounds on what the class can do (the
belief dynamic programme of exact.optimize.belief_dp gives the other side). Also printed: graph nodes and parameters per
K, and seconds per setting.
"""

from __future__ import annotations

import argparse
import time

from exact import load_example, maximize_success, minimize_objective


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-memory", type=int, default=4)
    parser.add_argument("--starts", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--horizon", type=int, default=5)
    args = parser.parse_args()
    print(f"T = {args.horizon}, alpha = 1, best of {args.starts} L-BFGS-B starts (seed {args.seed})")
    print("| semantics | goals | K | parameters | graph nodes | best H - P | its H | its P | max P | seconds |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for semantics in ("paper", "authors-code"):
        for goals in ("overlapping", "disjoint"):
            problem = load_example("uav-ground-robot", goals=goals, semantics=semantics)
            for memory in range(args.max_memory + 1):
                c = problem.controller(memory)
                t0 = time.perf_counter()
                best = minimize_objective(problem.product, c, args.horizon, starts=args.starts, seed=args.seed)
                # max P: the better of the multi-start from theta = 0 and one run from the objective's optimum
                most = max(
                    (
                        maximize_success(problem.product, c, args.horizon, starts=args.starts, seed=args.seed),
                        maximize_success(problem.product, c, args.horizon, theta0=best.x),
                    ),
                    key=lambda r: r.success_probability,
                )
                seconds = time.perf_counter() - t0
                print(
                    f"| {semantics} | {goals} | {memory} | {c.parameter_shape[0] * c.parameter_shape[1]} | "
                    f"{best.evaluation.nodes:,} | {best.fun:.4f} | {best.entropy:.4f} | "
                    f"{best.success_probability:.4f} | {most.success_probability:.4f} | {seconds:.1f} |",
                    flush=True,
                )


if __name__ == "__main__":
    main()
