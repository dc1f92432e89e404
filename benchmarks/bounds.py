"""Certified intervals beyond the exact reach (exact.engines.bounds.compiled): width against N against time.

Run:  OMP_NUM_THREADS=1 python benchmarks/bounds.py [--quick] [--out FILE.json]
      OMP_NUM_THREADS=1 python benchmarks/bounds.py row PROBLEM THETA T N RULE   (one row, printed as JSON)

Rows, each in a fresh process (its peak resident memory, ru_maxrss, is the row's own):

- the authors' grid (``active-perception``, K = 2) at T = 9..20 under the controller ``optimize`` finds at T = 6
  from theta = 0 (L-BFGS-B, exact gradients: "opt") and under theta = 0, N = 2,000, 20,000 (and 40,000 and
  80,000 at T = 9, 10, 12);
- the paper's example (``uav-ground-robot``, K = 2) at T = 10..20 under the controller optimised at T = 8 and under
  theta = 0, N = 2,000 and 20,000.

For each: the interval (bits), its width, the residual (cut) mass, the CPU seconds (time.process_time) of compile +
evaluate, the nodes kept and the peak RSS. Where the exact graph fits (the example at T <= 12) the row also runs
it in the same process: the exact value (the interval must contain it) and the ratio of the bounded run's CPU time
to the exact one's. The width and mass rules are compared at the same N (their width ratio).
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from exact import evaluate, load_example
from exact.engines.bounds.build import compile_bounded
from exact.engines.dispatch import single_blas_thread
from exact.optimize.minimize import minimize_objective

PROBLEMS = {"grid": ("active-perception", 6), "example": ("uav-ground-robot", 8)}


def problem_and_controller(name: str):
    problem = load_example(PROBLEMS[name][0])
    return problem, problem.controller(2)


def optimised_theta(name: str) -> np.ndarray:
    """theta of ``optimize`` at the problem's optimisation horizon, K = 2, from 0 (exact L-BFGS-B)."""
    problem, controller = problem_and_controller(name)
    return minimize_objective(problem.product, controller, PROBLEMS[name][1], alpha=problem.alpha).x


def row(name: str, theta_file: str, horizon: int, bound: int, rule: str) -> dict:
    problem, controller = problem_and_controller(name)
    theta = controller.zero_parameters() if theta_file == "zero" else np.load(theta_file)
    with single_blas_thread():
        start = time.process_time()
        graph = compile_bounded(problem.product, controller, horizon, bound, theta=theta, rule=rule)
        ev = graph.evaluate(theta, alpha=problem.alpha)
        seconds = time.process_time() - start
        out = {
            "problem": name,
            "theta": "zero" if theta_file == "zero" else "opt",
            "T": horizon,
            "N": bound,
            "rule": rule,
            "lower": ev.entropy_bits_lower,
            "upper": ev.entropy_bits_upper,
            "width": ev.width,
            "residual": ev.residual_mass,
            "width_lower_zero": ev.residual_entropy_nats / math.log(2),
            "exact_graph": ev.exact,
            "nodes": ev.nodes,
            "seconds": seconds,
            "graph_mb": graph.nbytes / 2**20,
            "projected_mb": None if graph.projected_bytes is None else graph.projected_bytes / 2**20,
        }
        out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # before the exact run
        if name == "example" and horizon <= 12:
            start = time.process_time()
            want = evaluate(problem.product, controller, theta, horizon, alpha=problem.alpha)
            exact_seconds = time.process_time() - start
            out.update(
                exact=want.entropy_bits,
                contains=bool(ev.entropy_bits_lower <= want.entropy_bits + 1e-12 <= ev.entropy_bits_upper + 2e-12),
                exact_seconds=exact_seconds,
                time_ratio=seconds / exact_seconds,
                exact_peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            )
    return out


def plan(quick: bool) -> list[tuple]:
    rows = []
    grid_t = (9, 12, 15) if quick else (9, 10, 12, 15, 20)
    example_t = (10, 12) if quick else (10, 12, 14, 16, 20)
    for T in grid_t:
        for N in (20_000,) if quick else (2_000, 20_000):
            rows.append(("grid", "opt", T, N, "width"))
        rows.append(("grid", "zero", T, 20_000, "width"))
    if not quick:
        rows += [
            ("grid", "opt", 9, 20_000, "mass"),
            ("grid", "opt", 15, 20_000, "mass"),
            ("grid", "zero", 9, 20_000, "mass"),
        ]
        rows += [("grid", "zero", T, N, "width") for T in (9, 10, 12) for N in (40_000, 80_000)]
    for T in example_t:
        for theta in ("opt", "zero"):
            for N in (2_000,) if quick else (2_000, 20_000):
                rows.append(("example", theta, T, N, "width"))
    rows += [("example", "zero", 12, 2_000, "mass")]
    return rows


def projection(r: dict) -> str:
    """The projected peak over the measured one."""
    return "-" if r.get("projected_mb") is None else f"{r['projected_mb'] / r['peak_rss_mb']:.2f}x"


def table(results: list[dict]) -> str:
    head = (
        f"{'problem':<8} {'theta':<5} {'T':>3} {'N':>7} {'rule':<5} {'lower':>10} {'upper':>10} {'width':>9} "
        f"{'residual':>8} {'CPU s':>7} {'RSS MB':>7} {'proj.':>6}  exact (ratio)"
    )
    lines = [head]
    for r in results:
        extra = ""
        if "exact" in r:
            extra = (
                f"{r['exact']:.6f} {'in' if r['contains'] else 'OUT'} ({r['time_ratio']:.2f}x exact's time, "
                f"exact's peak {r['exact_peak_rss_mb']:.0f} MB)"
            )
        lines.append(
            f"{r['problem']:<8} {r['theta']:<5} {r['T']:>3} {r['N']:>7,} {r['rule']:<5} {r['lower']:>10.6f} "
            f"{r['upper']:>10.6f} {r['width']:>9.2e} {r['residual']:>8.3f} {r['seconds']:>7.1f} "
            f"{r['peak_rss_mb']:>7.0f} {projection(r):>6}  {extra}"
        )
    by_key = {(r["problem"], r["theta"], r["T"], r["N"], r["rule"]): r for r in results}
    for key, r in by_key.items():
        if key[4] == "mass" and key[:4] + ("width",) in by_key:
            w = by_key[key[:4] + ("width",)]["width"]
            lines.append(
                f"rule ratio {key[:4]}: mass width / width-rule width = {r['width'] / w:.3g}"
                if w > 0
                else f"rule ratio {key[:4]}: width rule 0, mass {r['width']:.2e}"
            )
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", type=Path)
    args, rest = parser.parse_known_args(argv)
    if rest and rest[0] == "row":
        name, theta, T, N, rule = rest[1:6]
        print(json.dumps(row(name, theta, int(T), int(N), rule)))
        return 0
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        thetas = {}
        for name in PROBLEMS:
            thetas[name] = str(Path(tmp) / f"{name}.npy")
            np.save(thetas[name], optimised_theta(name))
        for name, theta, T, N, rule in plan(args.quick):
            arg = thetas[name] if theta == "opt" else "zero"
            done = subprocess.run(
                [sys.executable, __file__, "row", name, arg, str(T), str(N), rule], capture_output=True, text=True
            )
            if done.returncode != 0:
                print(f"row {name} {theta} T={T} N={N} {rule} failed:\n{done.stderr[-2000:]}", file=sys.stderr)
                continue
            results.append(json.loads(done.stdout.strip().splitlines()[-1]))
            print(table(results[-1:]).splitlines()[-1], flush=True)
    print(table(results))
    if args.out is not None:
        args.out.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
