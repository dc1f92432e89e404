"""Benchmark and gap table of the belief DP (exact.optimize.belief_dp) on the paper's example.

Run:  python benchmarks/optimum.py timings [--max-horizon 12] [--repeats 3]
      python benchmarks/optimum.py policy [--max-horizon 10] [--repeats 3]
      python benchmarks/optimum.py gaps [--horizon 5] [--max-memory 3] [--starts 4]

``timings``: the DP at T = 5..max-horizon under both semantics (overlapping goals, objective H - P): belief nodes,
seconds (belief graph + DP pass, and the DP pass alone), peak memory (tracemalloc, numpy's allocations included),
beside one evaluation of the K = 2 controller by the default engine at the same T (graph compile + one evaluation,
``exact.evaluate``), and the ratio of the two, timed in the same process.

``gaps``: for the paper's four settings (goals x semantics), the optimum over all observation-based controllers of
H - P (alpha = 1) and of P alone, beside the best last-K controllers (K = 0..max-memory) that
``minimize_objective`` / ``maximize_success`` find with ``starts`` starts (seed 0), and their gaps.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from timing import best_time, peak_memory, timed_runs  # benchmarks/timing.py (warm-up, best of repeats)

from exact import EngineOptions, evaluate, load_example, maximize_success, minimize_objective
from exact.optimize.belief_dp import belief_graph, optimal_policy

SETTINGS = [(g, s) for s in ("paper", "authors-code") for g in ("overlapping", "disjoint")]
TARGET_T10_SECONDS = 2.0


def timings(max_horizon: int, repeats: int) -> None:
    print(
        "| semantics | T | belief nodes | DP s (graph + pass) | DP pass s | peak MiB | K = 2 evaluation s "
        "| ratio DP / evaluation |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for semantics in ("paper", "authors-code"):
        problem = load_example("uav-ground-robot", goals="overlapping", semantics=semantics)
        actions = problem.controller_actions
        controller = problem.controller(2)
        theta = np.zeros(controller.parameter_shape)
        for horizon in range(5, max_horizon + 1):
            runs = repeats if horizon <= 10 else 1

            def dp():
                return optimal_policy(problem.product, horizon, controller_actions=actions, max_nodes=None)

            seconds = best_time(dp, runs)
            graph = belief_graph(problem.product, horizon, controller_actions=actions, max_nodes=None)
            pass_seconds = best_time(
                lambda: optimal_policy(problem.product, horizon, controller_actions=actions, graph=graph), runs
            )
            peak, result = peak_memory(dp)
            evaluation = best_time(
                lambda: evaluate(problem.product, controller, theta, horizon, engine=EngineOptions(max_nodes=None)),
                runs,
            )
            print(
                f"| {semantics} | {horizon} | {result.nodes:,} | {seconds:.3f} | {pass_seconds:.3f} | {peak:.1f} "
                f"| {evaluation:.3f} | {seconds / evaluation:.2f} |"
            )
            if semantics == "paper" and horizon == 10:
                verdict = "meets" if seconds <= TARGET_T10_SECONDS else "misses"
                print(f"|  | (T = 10 {verdict} the target DP <= {TARGET_T10_SECONDS} s) | | | | | | |")


def policy_timings(max_horizon: int, repeats: int) -> None:
    """OptimalPolicy.policy (the optimal policy as a TabularController, one memory state per belief node) beside
    the DP that found it, CPU seconds, in the same process."""
    print("| T | memory states | DP s | policy s | ratio policy / DP |")
    print("|---|---|---|---|---|")
    problem = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
    actions = problem.controller_actions
    for horizon in range(6, max_horizon + 1, 2):
        dp, result = timed_runs(
            lambda: optimal_policy(problem.product, horizon, controller_actions=actions, max_nodes=None),
            repeats,
            time.process_time,
        )
        policy, table = timed_runs(lambda: type(result).policy.func(result), repeats, time.process_time)
        print(f"| {horizon} | {table.memory.n_memory:,} | {dp:.3f} | {policy:.3f} | {policy / dp:.2f} |")


def gaps(horizon: int, max_memory: int, starts: int) -> None:
    print(
        "| goals | semantics | objective | optimum (all controllers) | "
        + " | ".join(f"K = {k} (gap)" for k in range(max_memory + 1))
        + " |"
    )
    print("|---|---|---|---|" + "---|" * (max_memory + 1))
    for goals, semantics in SETTINGS:
        problem = load_example("uav-ground-robot", goals=goals, semantics=semantics)
        actions = problem.controller_actions
        for objective in ("combined", "success"):
            best = optimal_policy(problem.product, horizon, objective=objective, controller_actions=actions)
            cells = []
            for k in range(max_memory + 1):
                controller = problem.controller(k)
                if objective == "combined":
                    value = minimize_objective(problem.product, controller, horizon, starts=starts, seed=0).fun
                    gap = value - best.value
                else:
                    value = maximize_success(
                        problem.product, controller, horizon, starts=starts, seed=0
                    ).success_probability
                    gap = best.value - value
                cells.append(f"{value:.6f} ({gap:.2g})")
            label = "H - P" if objective == "combined" else "max P"
            print(
                f"| {goals} | {semantics} | {label} | {best.value:.6f} (H = {best.entropy_bits:.4f}, "
                f"P = {best.success_probability:.4f}) | " + " | ".join(cells) + " |",
                flush=True,
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="part", required=True)
    t = sub.add_parser("timings")
    t.add_argument("--max-horizon", type=int, default=12)
    t.add_argument("--repeats", type=int, default=3)
    p = sub.add_parser("policy")
    p.add_argument("--max-horizon", type=int, default=10)
    p.add_argument("--repeats", type=int, default=3)
    g = sub.add_parser("gaps")
    g.add_argument("--horizon", type=int, default=5)
    g.add_argument("--max-memory", type=int, default=3)
    g.add_argument("--starts", type=int, default=4)
    args = parser.parse_args()
    if args.part == "timings":
        timings(args.max_horizon, args.repeats)
    elif args.part == "policy":
        policy_timings(args.max_horizon, args.repeats)
    else:
        gaps(args.horizon, args.max_memory, args.starts)


if __name__ == "__main__":
    main()
