"""Benchmark of the compiled sequence graph (issue "Compile once, evaluate many") on the paper's example.

Run:  python benchmarks/compiled_graph.py [--max-horizon 12] [--repeats 20] [--skip-front] [--clock cpu]
      [--baseline CHECKOUT [--baseline-only]]

``--clock cpu`` times the evaluations and compiles by this process's CPU time (``time.process_time``) instead of
wall time: on a machine shared with other work, wall time measures the others too. Single BLAS thread throughout.

1. Value + both gradients on a compiled graph (paper semantics, overlapping goals, K = 2), T = 5..max-horizon,
   against the per-call engine in the same process (``exact.evaluate(..., engine="merged")``: compile + evaluate,
   what every optimizer iteration cost before) and the tree engine where it is affordable; compile time, graph
   bytes and peak memory of the compile (tracemalloc).
2. The 1000-iteration fixed-step descent at T = 10 (compile included).
3. L-BFGS-B against 1000 fixed steps on the four settings at T = 5: the evaluations L-BFGS-B needs to reach the
   fixed step's final objective, and where each ends.
4. The exact H-P front of one setting (paper, overlapping, T = 5, 21 points of the constrained form): seconds.

``--baseline CHECKOUT`` (a checkout of another commit, e.g. ``git worktree add /tmp/base b41745c``) first times the
compile and one evaluation at ``--max-horizon`` of that checkout's package (copied and imported as
``exact_baseline``) and of this one, alternately in this process, and prints their ratios; ``--baseline-only``
stops there.

Targets (2-core machine): T = 5 <= 0.3 ms, T = 10 <= 15 ms, T = 12 <= 80 ms per value + gradients; compile at
T = 12 <= 5 s with the graph <= 300 MB; 1000 fixed steps at T = 10 <= 30 s; L-BFGS-B within 100 evaluations on all
four settings; the front (>= 20 points) <= 60 s. Each line says whether its target was met.
"""

from __future__ import annotations

import argparse
import functools
import time
import tracemalloc

import numpy as np
from timing import best_time  # benchmarks/timing.py: best of n runs after a warm-up

from exact import EngineOptions, compile_graph, evaluate, load_example, minimize_objective
from exact.engines.dispatch import single_blas_thread

EVALUATION_TARGETS = {5: 0.3e-3, 10: 15e-3, 12: 80e-3}


def verdict(ok: bool) -> str:
    return "met" if ok else "NOT met"


def evaluation_table(max_horizon: int, repeats: int, clock) -> None:
    print(f"1. value + both gradients, paper semantics, overlapping goals, K = 2 ({clock.__name__})")
    print(
        "| T | nodes | groups | graph MB | compile s | compile peak MB | graph eval ms | per-call engine ms "
        "| ratio | tree ms | target |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    problem = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
    c = problem.controller()
    theta = np.random.default_rng(0).normal(size=c.parameter_shape)
    for horizon in range(5, max_horizon + 1):
        with single_blas_thread():
            tracemalloc.start()
            t0 = clock()
            graph = compile_graph(problem.product, c, horizon, engine=EngineOptions(max_nodes=None, max_memory=None))
            compile_seconds = clock() - t0
            peak = tracemalloc.get_traced_memory()[1] / 2**20
            tracemalloc.stop()
            reps = repeats if horizon <= 10 else max(3, repeats // 4)
            graph_seconds = best_time(lambda: graph.evaluate(theta), reps, clock)
        per_call = best_time(
            lambda: evaluate(problem.product, c, theta, horizon, engine=EngineOptions(max_nodes=None, max_memory=None)),
            max(1, reps // 4) if horizon < 11 else 1,
            clock,
        )
        tree = (
            best_time(lambda: evaluate(problem.product, c, theta, horizon, engine="tree"), 3, clock)
            if horizon <= 7
            else None
        )
        target = EVALUATION_TARGETS.get(horizon)
        mark = f"<= {target * 1e3:g} ms: {verdict(graph_seconds <= target)}" if target else "-"
        if horizon == 12:
            mark += (
                f"; compile <= 5 s: {verdict(compile_seconds <= 5)}; graph <= 300 MB: "
                f"{verdict(graph.nbytes <= 300 * 2**20)}"
            )
        print(
            f"| {horizon} | {graph.nodes:,} | {graph.groups:,} | {graph.nbytes / 2**20:.1f} | {compile_seconds:.3f} "
            f"| {peak:.0f} | {graph_seconds * 1e3:.3f} | {per_call * 1e3:.2f} | {per_call / graph_seconds:.0f}x | "
            f"{f'{tree * 1e3:.2f}' if tree else '-'} | {mark} |"
        )


def against_baseline(checkout: str, horizon: int, repeats: int, clock) -> None:
    """Compile and one evaluation at ``horizon`` (paper, overlapping, K = 2), this package against ``checkout``'s,
    in this process: the best of ``repeats`` alternate runs of each."""
    import importlib
    import shutil
    import sys
    import tempfile
    from pathlib import Path

    folder = Path(tempfile.mkdtemp(prefix="exact-baseline-"))
    shutil.copytree(Path(checkout) / "exact", folder / "exact_baseline")
    sys.path.insert(0, str(folder))
    packages = {"baseline": importlib.import_module("exact_baseline"), "this": importlib.import_module("exact")}
    best: dict = {name: [float("inf"), float("inf")] for name in packages}
    nodes = {}
    for _ in range(repeats):
        for name, package in packages.items():
            problem = package.load_example("uav-ground-robot", goals="overlapping", semantics="paper")
            c = problem.controller()
            theta = np.random.default_rng(0).normal(size=c.parameter_shape)
            with single_blas_thread():
                t0 = clock()
                unbounded = dict(max_nodes=None, max_memory=None)
                if hasattr(package, "EngineOptions"):  # a baseline from before EngineOptions takes the keywords
                    unbounded = dict(engine=package.EngineOptions(**unbounded))
                graph = package.compile_graph(problem.product, c, horizon, **unbounded)
                t1 = clock()
                graph.evaluate(theta)
                evaluation = best_time(functools.partial(graph.evaluate, theta), 10, clock)
            best[name][0] = min(best[name][0], t1 - t0)
            best[name][1] = min(best[name][1], evaluation)
            nodes[name] = graph.nodes
            del graph
    shutil.rmtree(folder)
    print(
        f"0. T = {horizon}, {nodes['this']:,} nodes (baseline {nodes['baseline']:,}), best of {repeats} "
        f"alternate runs ({clock.__name__})"
    )
    print("| package | compile s | evaluation ms |")
    print("|---|---|---|")
    for name in packages:
        print(f"| {name} | {best[name][0]:.3f} | {best[name][1] * 1e3:.2f} |")
    print(
        f"| ratio this / baseline | {best['this'][0] / best['baseline'][0]:.3f} | "
        f"{best['this'][1] / best['baseline'][1]:.3f} |"
    )
    print(
        f"targets: compile <= 2.5 s: {verdict(best['this'][0] <= 2.5)}; evaluation <= 35 ms: "
        f"{verdict(best['this'][1] <= 35e-3)}\n"
    )


def fixed_step_descent() -> None:
    problem = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
    c = problem.controller()
    t0 = time.perf_counter()
    res = minimize_objective(problem.product, c, 10, method="fixed-step")
    seconds = time.perf_counter() - t0
    print(
        f"\n2. 1000 fixed steps at T = 10 (compile included): {seconds:.1f} s, objective {res.fun:.6f} "
        f"(target <= 30 s: {verdict(seconds <= 30)})"
    )


def lbfgsb_against_fixed_step() -> None:
    print("\n3. L-BFGS-B (from theta = 0) against 1000 fixed steps of 0.5, T = 5, K = 2, alpha = 1")
    print(
        "| semantics | goals | fixed-step objective | fixed-step s | L-BFGS-B objective | evaluations | "
        "evaluations to reach the fixed step | L-BFGS-B s | <= 100: |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for semantics in ("paper", "authors-code"):
        for goals in ("overlapping", "disjoint"):
            problem = load_example("uav-ground-robot", goals=goals, semantics=semantics)
            c = problem.controller()
            t0 = time.perf_counter()
            fixed = minimize_objective(problem.product, c, 5, method="fixed-step")
            t1 = time.perf_counter()
            lbfgsb = minimize_objective(problem.product, c, 5)
            t2 = time.perf_counter()
            reach = next((h["evaluation"] + 1 for h in lbfgsb.history if h["objective"] <= fixed.fun), None)
            print(
                f"| {semantics} | {goals} | {fixed.fun:.4f} | {t1 - t0:.2f} | {lbfgsb.fun:.4f} | {lbfgsb.nfev} | "
                f"{reach if reach else 'never'} | {t2 - t1:.2f} | {verdict(reach is not None and reach <= 100)} |"
            )


def front_timing() -> None:
    from exact.optimize.front import trace_front

    problem = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
    t0 = time.perf_counter()
    front = trace_front(problem.product, problem.controller(), 5, points=21)
    seconds = time.perf_counter() - t0
    print(
        f"\n4. the exact H-P front, paper / overlapping, T = 5, 21 levels of p: {len(front.points)} non-dominated "
        f"points in {seconds:.1f} s (target <= 60 s with >= 20 points: "
        f"{verdict(seconds <= 60 and len(front.points) >= 20)})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max-horizon", type=int, default=12)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--skip-front", action="store_true")
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall")
    parser.add_argument("--baseline", help="a checkout of another commit to time against, in this process")
    parser.add_argument("--baseline-only", action="store_true")
    args = parser.parse_args()
    clock = time.process_time if args.clock == "cpu" else time.perf_counter
    if args.baseline:
        against_baseline(args.baseline, args.max_horizon, max(1, args.repeats // 4), clock)
        if args.baseline_only:
            return
    evaluation_table(args.max_horizon, args.repeats, clock)
    fixed_step_descent()
    lbfgsb_against_fixed_step()
    if not args.skip_front:
        front_timing()


if __name__ == "__main__":
    main()
