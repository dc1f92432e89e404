"""Reach: the chunked build on the authors' grid, the paper's example and imported real models, each row in a fresh
subprocess so that its peak memory is its own.

Run:  OMP_NUM_THREADS=1 python benchmarks/reach.py [--rows grid:6-9 example:8-14 real] [--values grid:9-10]
      [--project grid:10] [--no-budgets]

Per row (value and both gradients, theta = 0, K = 2, single BLAS thread): nodes per layer, the measured peak
resident memory of the subprocess (``resource.getrusage(RUSAGE_SELF).ru_maxrss``: RSS, the interpreter included),
the projection a dry run makes before building (:func:`exact.project_compile`, in another fresh subprocess: its peak
and its ratio to the measured one), compile CPU seconds and one evaluation's CPU seconds (``time.process_time``).
``--values``: the value-only pass (:func:`exact.evaluate_values`) with its peak and CPU seconds, against its dry
run's projection (:func:`exact.engines.graph.forward.project_value_pass`). ``--project``:
the dry run only (rows too large to run here). Default budgets throughout (no ``max_nodes=None``): a refusal is
printed as such, unless ``--no-budgets`` lifts them (``max_nodes`` and ``max_memory`` None): run it under a cap,
e.g. ``prlimit --as=$((17 * 2**30))``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

REAL = ("maze_2.prism", "3x3grid.prism", "maze-concise.prism")


def child(kind: str, name: str, horizon: int, budgets: str = "default") -> None:
    """Run one row in this process and print its JSON."""
    import resource
    import time

    import numpy as np

    from exact import EngineOptions, compile_graph, evaluate_values, load_example, project_compile
    from exact.engines.dispatch import single_blas_thread
    from exact.engines.graph.forward import project_value_pass
    from exact.errors import EnumerationTooLarge

    if name in REAL:
        sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
        from real_models import load

        problem = load(name)
        controller = problem.controller(2)
    else:
        problem = load_example(name)
        controller = problem.controller(2)
    theta = np.zeros(controller.parameter_shape)
    out: dict = {"kind": kind, "name": name, "horizon": horizon}
    with single_blas_thread():
        start = time.process_time()
        try:
            if kind == "project":
                projection = project_compile(problem.product, controller, horizon)
                out.update(projection.to_dict())
            elif kind == "vproject":
                out.update(project_value_pass(problem.product, controller, theta, horizon).to_dict())
            elif kind == "values":
                ev = evaluate_values(
                    problem.product, controller, theta, horizon, **({"max_memory": None} if budgets == "none" else {})
                )
                out.update(entropy_bits=ev.entropy_bits, nodes=ev.nodes)
            else:
                lifted = {"max_nodes": None, "max_memory": None} if budgets == "none" else {}
                graph = compile_graph(problem.product, controller, horizon, engine=EngineOptions(**lifted))
                out["compile_seconds"] = time.process_time() - start
                start = time.process_time()
                ev = graph.evaluate(theta)
                out.update(
                    evaluation_seconds=time.process_time() - start,
                    entropy_bits=ev.entropy_bits,
                    seconds_both=out["compile_seconds"] + time.process_time() - start,
                    nodes=graph.nodes,
                    layers=[layer.n_nodes for layer in graph.layers],
                    graph_bytes=graph.nbytes,
                )
        except EnumerationTooLarge as err:
            out["refused"] = str(err)
    out["seconds"] = time.process_time() - start
    out["peak_bytes"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(json.dumps(out))


def run(kind: str, name: str, horizon: int, budgets: str = "default") -> dict:
    result = subprocess.run(
        [sys.executable, __file__, "--child", kind, name, str(horizon), budgets], capture_output=True, text=True
    )
    if result.returncode != 0:
        return {"kind": kind, "name": name, "horizon": horizon, "error": result.stderr.strip().splitlines()[-1:]}
    return json.loads(result.stdout.strip().splitlines()[-1])


def rows(spec: str) -> list[tuple[str, int]]:
    """``grid:6-9`` -> the grid at T = 6..9; ``example:8-14``; ``real`` -> the three real models at T = 6."""
    if spec == "real":
        return [(name, 6) for name in REAL]
    name, span = spec.split(":")
    lo, hi = (int(x) for x in span.split("-")) if "-" in span else (int(span), int(span))
    model = {"grid": "active-perception", "example": "uav-ground-robot"}[name]
    return [(model, t) for t in range(lo, hi + 1)]


def gb(x: float) -> str:
    return f"{x / 2**30:.2f}"


def refused(name: str, horizon: int, measured: dict, projection: dict) -> bool:
    """Print the row of a refused (or failed) run, with the projection's peak and nodes; whether it was."""
    if "refused" not in measured and "error" not in measured:
        return False
    print(
        f"| {name} | {horizon} | refused: {measured.get('refused', measured.get('error'))} | | "
        f"{gb(projection.get('projected_peak_bytes', 0))} | projected nodes {projection.get('projected_nodes')} |"
    )
    return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", nargs="*", default=["grid:6-9", "example:8-14", "real"])
    parser.add_argument("--values", nargs="*", default=["grid:9-10"])
    parser.add_argument("--project", nargs="*", default=["grid:10"])
    parser.add_argument("--no-budgets", action="store_true", help="max_nodes and max_memory None")
    parser.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        child(args.child[0], args.child[1], int(args.child[2]), args.child[3])
        return
    print(
        "| model | T | nodes | nodes per layer (last 3) | peak GB (RSS) | projected GB | ratio | projected nodes "
        "| compile s | evaluation s | projected s | ratio |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for spec in args.rows:
        for name, horizon in rows(spec):
            projection = run("project", name, horizon)
            measured = run("graph", name, horizon, "none" if args.no_budgets else "default")
            if refused(name, horizon, measured, projection):
                continue
            ratio = projection["projected_peak_bytes"] / measured["peak_bytes"]
            last3 = ", ".join(f"{n:,}" for n in measured["layers"][-3:])
            print(
                f"| {name} | {horizon} | {measured['nodes']:,} | {last3}"
                f" | {gb(measured['peak_bytes'])} | {gb(projection['projected_peak_bytes'])} | {ratio:.2f} | "
                f"{projection['projected_nodes']:,} | {measured['compile_seconds']:.2f} | "
                f"{measured['evaluation_seconds']:.3f} | {projection['projected_seconds']:.2f} | "
                f"{projection['projected_seconds'] / measured['seconds_both']:.2f} |",
                flush=True,
            )
    if args.values:
        print(
            "\n| value-only | T | merged nodes | peak GB (RSS) | projected GB | ratio | CPU s | projected s | ratio |"
        )
        print("|---|---|---|---|---|---|---|---|---|")
    for spec in args.values:
        for name, horizon in rows(spec):
            projection = run("vproject", name, horizon)
            measured = run("values", name, horizon, "none" if args.no_budgets else "default")
            if refused(name, horizon, measured, projection):
                continue
            print(
                f"| {name} | {horizon} | {measured['nodes']:,} | {gb(measured['peak_bytes'])} | "
                f"{gb(projection['projected_peak_bytes'])} | "
                f"{projection['projected_peak_bytes'] / measured['peak_bytes']:.2f} | {measured['seconds']:.2f} | "
                f"{projection['projected_seconds']:.2f} | "
                f"{projection['projected_seconds'] / measured['seconds']:.2f} |",
                flush=True,
            )
    for spec in args.project:
        for name, horizon in rows(spec):
            print(f"dry run {name} T = {horizon}: {json.dumps(run('project', name, horizon))}", flush=True)


if __name__ == "__main__":
    main()
