"""Benchmark of the whole exact reproduction (``exact-perception reproduce``: 3 runs x 2 goal settings x 1000
iterations), against one exact value+gradient of the example timed in the same process.

Run:  python benchmarks/reproduce.py [--iterations 1000]
"""

from __future__ import annotations

import argparse
import time

from exact.engines.tree import evaluate_tree
from exact.examples import load_example
from exact.paper.reproduction import reproduce

PAPER_SECONDS_PER_ITERATION = 4.7  # the paper's footnote, sampled, M = 1000, on an i7-12700


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=1000)
    args = parser.parse_args()
    pr = load_example("uav-ground-robot", semantics="paper")
    c = pr.controller()
    evaluate_tree(pr.product, c, c.zero_parameters(), 5)
    t0 = time.perf_counter()
    for _ in range(20):
        evaluate_tree(pr.product, c, c.zero_parameters(), 5)
    baseline = (time.perf_counter() - t0) / 20
    t0 = time.perf_counter()
    reproduce(iterations=args.iterations)
    total = time.perf_counter() - t0
    steps = 6 * args.iterations
    print(f"baseline: one exact value+gradient of the tree engine, paper semantics, T = 5: {baseline * 1e3:.2f} ms")
    print(
        f"whole reproduction: {total:.2f} s for {steps} descent steps = {total / steps * 1e3:.2f} ms per step "
        f"= {total / steps / baseline:.2f} x the baseline"
    )
    print(
        f"the paper's sampled loop: {PAPER_SECONDS_PER_ITERATION} s per iteration; exact here: "
        f"{PAPER_SECONDS_PER_ITERATION / (total / steps):.0f} x faster per iteration"
    )
    print(f"goal for the whole reproduction: 60 s; measured {total:.1f} s = {total / 60:.2f} x the goal")


if __name__ == "__main__":
    main()
