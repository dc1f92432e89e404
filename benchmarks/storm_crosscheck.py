"""Benchmark of the Storm cross-check on the paper's example: export + build + check of P(W_T = 1) against our own
exact evaluation of the same number, T = 5..8, both semantics, overlapping goals, K = 2.

Run:  python benchmarks/storm_crosscheck.py [--min-horizon 5] [--max-horizon 8] [--repeats 3]

Columns (best of ``--repeats`` runs, seconds; every ratio divides by the baseline measured in the same process, the
tree engine's ``evaluate_tree`` at the same T, which also returns H and both gradients):

- ``engine``: :func:`exact.engines.tree.evaluate_tree` (the baseline), at a seeded random theta;
- ``merged``: the merged-prefix engine (:func:`exact.engines.dispatch.evaluate` with ``engine="merged"``, the default);
- ``chain``: :func:`model_export.induced_dtmc` + :func:`model_export.forward_probabilities` in floats (our number
  the cheap way, no Storm);
- ``storm DRN`` / ``storm PRISM``: induced DTMC + text + Storm build + Storm check of P(W_T = 1), floats;
- ``storm exact``: at theta = 0, the rational chain (the example's own fractions) + DRN + Storm's exact build and
  check (our exact forward pass included, as the cross-check runs it);

and the difference |Storm - engine| in floats, to show the number is the same.

BLAS runs on one thread (unless the environment says otherwise): with its default threads on the shared 2-core
machines, identical tree-engine calls at T = 5 took 12 to 50 ms, against a steady 2.5 ms on one thread.
"""

from __future__ import annotations

import argparse
import os

for _variable in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_variable, "1")  # before numpy is imported (module docstring)

import numpy as np  # noqa: E402
from timing import timed_runs  # noqa: E402  (benchmarks/timing.py)

from exact import EngineOptions  # noqa: E402
from exact.engines.dispatch import evaluate as evaluate_with  # noqa: E402
from exact.engines.tree import evaluate_tree  # noqa: E402
from exact.examples import load_example  # noqa: E402
from exact.model.tabular import TabularController  # noqa: E402
from model_export import build_model, dtmc_drn, dtmc_prism, forward_probabilities, induced_dtmc  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--min-horizon", type=int, default=5)
    parser.add_argument("--max-horizon", type=int, default=8)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(
        "| semantics | T | DTMC states | engine s | merged s (ratio) | chain s (ratio) | storm DRN s (ratio) | "
        "storm PRISM s (ratio) | storm exact s (ratio) | abs(Storm - engine) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for semantics in ("paper", "authors-code"):
        problem = load_example("uav-ground-robot", goals="overlapping", semantics=semantics)
        product, controller = problem.product, problem.controller()
        theta = np.random.default_rng(0).normal(size=controller.parameter_shape)
        uniform = TabularController.uniform(controller)
        for horizon in range(args.min_horizon, args.max_horizon + 1):
            engine, ev = timed_runs(
                lambda: evaluate_tree(product, controller, theta, horizon, max_sequences=None), args.repeats
            )

            merged, _ = timed_runs(
                lambda: evaluate_with(
                    product, controller, theta, horizon, engine=EngineOptions(engine="merged", max_nodes=None)
                ),
                args.repeats,
            )

            def chain():
                return induced_dtmc(product, controller, theta, horizon)

            def storm(writer, model_format, exact=False):
                dtmc = induced_dtmc(product, uniform, None, horizon, exact=True) if exact else chain()
                if exact:
                    forward_probabilities(dtmc)
                return dtmc.n_states, build_model(writer(dtmc), model_format, exact=exact).check(dtmc.formula("final"))

            ours, _ = timed_runs(lambda: forward_probabilities(chain()), args.repeats)
            drn, (states, value) = timed_runs(lambda: storm(dtmc_drn, "drn"), args.repeats)
            prism, _ = timed_runs(lambda: storm(dtmc_prism, "prism"), args.repeats)
            exact, _ = timed_runs(lambda: storm(dtmc_drn, "drn", exact=True), args.repeats)
            cells = [f"{t:.4f} ({t / engine:.2f})" for t in (merged, ours, drn, prism, exact)]
            print(
                f"| {semantics} | {horizon} | {states} | {engine:.4f} | {' | '.join(cells)} | "
                f"{abs(value - ev.success_probability):.1e} |"
            )


if __name__ == "__main__":
    main()
