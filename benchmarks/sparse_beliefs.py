"""Dense against sparse (CSR) belief rows in the compile path (exact.engines.operators and the graph's merge keys).

Run:  OMP_NUM_THREADS=1 python benchmarks/sparse_beliefs.py rule      [--rows 2000]
      OMP_NUM_THREADS=1 python benchmarks/sparse_beliefs.py models    [--grid 40] [--paynt DIR] [--quick]

``rule``: one layer's work (children, their normalisation and merge keys) on batches of random beliefs of N states
and s nonzero entries, on a synthetic ring product (each action moves to one of ``--successors`` nearby states,
4 observations): CPU seconds (time.process_time) of the dense and of the sparse path, and their ratio; the rule
:func:`exact.engines.operators.sparse_rows_pay` is read off this table.

``models``: whole compiles (:func:`exact.engines.graph.compiled.compile_graph`) with ``beliefs="dense"``, ``"sparse"``
and ``"auto"`` on the paper's example, random models, the POMDPs stormpy ships and (``--paynt DIR``) PAYNT's PRISM
files in DIR: CPU seconds, nodes per second, bytes per node (the compile's tracemalloc peak, numpy included,
divided by the nodes; a separate run, tracemalloc slows numpy down), and whether the dense and sparse graphs are
identical (same nodes, edges and observations; q and leaf values to 1e-15).
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from exact.engines.graph.compiled import compile_graph
from exact.engines.graph.layers import structure_weights
from exact.engines.graph.merge import merge_keys
from exact.engines.operators import (
    DENSE_ENTRY_COST,
    SPARSE_MIN_BATCH,
    SPARSE_ROW_COST,
    StepOperators,
    normalise_rows,
    sparse_rows_pay,
)
from exact.examples import load_example
from exact.model.controllers import last_observations_controller
from exact.model.product import ProductPOMDP


def ring_product(n_states: int, successors: int, seed: int = 0) -> ProductPOMDP:
    """N states on a ring; action a moves from v to v + a*k + j (j < successors) at random weights; the
    observation is v mod 4 with probability 0.9, another with 0.1."""
    rng = np.random.default_rng(seed)
    actions, observations = ("a", "b"), tuple(f"o{k}" for k in range(4))
    transition = []
    for a in range(len(actions)):
        rows = np.repeat(np.arange(n_states), successors)
        cols = (rows + 1 + a * successors + np.tile(np.arange(successors), n_states)) % n_states
        p = rng.random((n_states, successors)) + 0.1
        p /= p.sum(axis=1, keepdims=True)
        transition.append(sp.csr_array((p.ravel(), (rows, cols)), shape=(n_states, n_states)))
    emission = np.full((len(actions), n_states, 4), 0.1 / 3)
    emission[:, np.arange(n_states), np.arange(n_states) % 4] = 0.9
    states = tuple(f"v{k}" for k in range(n_states))
    return ProductPOMDP(
        states=states,
        actions=actions,
        observations=observations,
        transition=tuple(transition),
        emission=emission,
        initial=np.eye(n_states)[0],
        final=np.arange(n_states) % 7 == 0,
        secret=np.arange(n_states) % 2 == 0,
    )


def random_beliefs(rows: int, n_states: int, support: int, rng) -> np.ndarray:
    """``rows`` beliefs with ``support`` positive entries at contiguous positions from a random start."""
    out = np.zeros((rows, n_states))
    start = rng.integers(0, n_states, rows)
    cols = (start[:, None] + np.arange(support)) % n_states
    out[np.arange(rows)[:, None], cols] = rng.random((rows, support)) + 0.01
    return out / out.sum(axis=1, keepdims=True)


def layer_seconds(ops: StepOperators, beliefs, memory, repeat: int) -> float:
    best = np.inf
    for _ in range(repeat):
        gc.collect()
        t0 = time.process_time()
        parent, action, obs, child = ops.children(beliefs, memory, 0)
        normalise_rows(child)
        merge_keys(ops.update[memory[parent], obs], child)
        best = min(best, time.process_time() - t0)
    return best


def rule_table(args) -> None:
    print(
        f"rows per batch: {args.rows}; successors per state and action: {args.successors}; CPU seconds, best of "
        f"{args.repeat}; ratio = dense / sparse (> 1: sparse faster); rule: sparse iff rows x N >= "
        f"{SPARSE_MIN_BATCH:,} and {SPARSE_ROW_COST:g} + s <= {DENSE_ENTRY_COST:g} N"
    )
    print("| N | s | s/N | dense (ms) | sparse (ms) | dense/sparse | rule |")
    print("|---|---|---|---|---|---|---|")
    rng = np.random.default_rng(1)
    for n_states in args.states:
        product = ring_product(n_states, args.successors)
        controller = last_observations_controller(product.observations, product.actions, 1)
        weights = structure_weights(controller)
        dense = StepOperators(product, controller, weights, 3, "dense")
        sparse = StepOperators(product, controller, weights, 3, "sparse")
        memory = np.zeros(args.rows, dtype=np.intp)
        for fraction in args.fractions:
            support = max(1, min(n_states, round(fraction * n_states)))
            beliefs = random_beliefs(args.rows, n_states, support, rng)
            d = layer_seconds(dense, beliefs, memory, args.repeat)
            s = layer_seconds(sparse, sp.csr_array(beliefs), memory, args.repeat)
            pick = "sparse" if sparse_rows_pay(n_states, support, args.rows) else "dense"
            print(
                f"| {n_states} | {support} | {support / n_states:.3g} | {d * 1e3:.3g} | {s * 1e3:.3g} | "
                f"{d / s:.2f} | {pick} |",
                flush=True,
            )


def same_graph(one, two, tol: float = 1e-15) -> bool:
    """Same layers, nodes, groups, edges and observations; floats to ``tol``."""
    if len(one.layers) != len(two.layers):
        return False
    for a, b in zip(one.layers, two.layers, strict=True):
        x, y = a.arrays(), b.arrays()
        if x.keys() != y.keys():
            return False
        for name in x:
            if x[name].shape != y[name].shape:
                return False
            if x[name].dtype.kind == "f":
                if not np.allclose(x[name], y[name], rtol=0.0, atol=tol):
                    return False
            elif not np.array_equal(x[name], y[name]):
                return False
    return True


def compile_measured(problem, memory: int, horizon: int, beliefs: str, *, peak: bool):
    controller = problem.controller(memory)
    gc.collect()
    if peak:
        tracemalloc.start()
    t0 = time.process_time()
    graph = compile_graph(problem.product, controller, horizon, beliefs=beliefs, max_nodes=None, max_memory=None)
    seconds = time.process_time() - t0
    top = tracemalloc.get_traced_memory()[1] if peak else 0
    if peak:
        tracemalloc.stop()
    return graph, seconds, top


def storm_problems(args) -> dict:
    sys.path.insert(0, str(Path(__file__).parent))
    import real_models  # noqa: E402  (the stormpy-shipped models with their tasks and secrets)

    out = {name: real_models.load(name) for name in ("maze_2.prism", "3x3grid.prism", "maze-concise.prism")}
    if args.grid:
        out[f"grid{args.grid} (synthetic)"] = real_models.load_grid(args.grid)
    if args.paynt:
        out.update(real_models.load_paynt(Path(args.paynt)))
    return out


def models_table(args) -> None:
    cases = []  # (name, problem, memory, horizons)
    example = load_example("uav-ground-robot")
    cases += (
        []
        if args.skip_example
        else [
            ("uav-ground-robot", example, 2, (8, 10) if args.quick else (8, 10, 12)),
            ("uav-ground-robot", example, 0, (10,) if args.quick else (10, 12)),
        ]
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name, problem in storm_problems(args).items():
            cases.append((name, problem, 1, args.storm_horizons.get(name, (5, 8))))
    print(
        "| model | product states | K | T | nodes | mean support | dense s | sparse s | auto s | dense/sparse | "
        "nodes/s (auto) | dense B/node | sparse B/node | identical |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for name, problem, memory, horizons in cases:
        for horizon in horizons:
            graphs, seconds, peaks = {}, {}, {}
            for beliefs in ("dense", "sparse", "auto"):
                graphs[beliefs], seconds[beliefs], _ = compile_measured(problem, memory, horizon, beliefs, peak=False)
            for beliefs in ("dense", "sparse"):
                _, _, peaks[beliefs] = compile_measured(problem, memory, horizon, beliefs, peak=True)
            g = graphs["sparse"]
            support = mean_graph_support(problem, memory, horizon)
            same = same_graph(graphs["dense"], g) and same_graph(graphs["auto"], g)
            print(
                f"| {name} | {problem.product.n_states} | {memory} | {horizon} | {g.nodes:,} | {support:.1f} | "
                f"{seconds['dense']:.3g} | {seconds['sparse']:.3g} | {seconds['auto']:.3g} | "
                f"{seconds['dense'] / seconds['sparse']:.2f} | {g.nodes / seconds['auto']:,.0f} | "
                f"{peaks['dense'] / g.nodes:,.0f} | {peaks['sparse'] / g.nodes:,.0f} | {'yes' if same else 'NO'} |",
                flush=True,
            )


def mean_graph_support(problem, memory: int, horizon: int) -> float:
    """The mean support of the beliefs of the last built layer (the largest), through the sparse path."""
    controller = problem.controller(memory)
    ops = StepOperators(problem.product, controller, structure_weights(controller), horizon, "sparse")
    beliefs, mem = sp.csr_array(problem.product.initial[None, :]), np.array([controller.initial_memory])
    for t in range(ops.decisions - 1):
        parent, action, obs, child = ops.children(beliefs, mem, t)
        normalise_rows(child)
        child_memory = ops.update[mem[parent], obs]
        _, first = merge_keys(child_memory, child)
        beliefs, mem = child[first], child_memory[first]
    return beliefs.nnz / beliefs.shape[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=("rule", "models"))
    parser.add_argument("--skip-example", action="store_true", help="models: not the paper's example")
    parser.add_argument("--rows", type=int, default=2000)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--successors", type=int, default=3)
    parser.add_argument("--states", type=int, nargs="+", default=[16, 32, 64, 128, 256, 1024, 4096])
    parser.add_argument("--fractions", type=float, nargs="+", default=[0.02, 0.05, 0.1, 0.25, 0.5, 1.0])
    parser.add_argument("--grid", type=int, metavar="N", help="also real_models.py's synthetic N x N grid")
    parser.add_argument("--paynt", metavar="DIR", help="also the PAYNT PRISM files of real_models.PAYNT in DIR")
    parser.add_argument("--quick", action="store_true", help="fewer horizons")
    args = parser.parse_args()
    args.storm_horizons = {
        "maze_2.prism": (10, 20),
        "3x3grid.prism": (10, 20),
        "maze-concise.prism": (8, 10),
        f"grid{args.grid} (synthetic)": (6, 8),
        "crypt3.prism": (5, 8),
    }
    rule_table(args) if args.what == "rule" else models_table(args)


if __name__ == "__main__":
    main()
