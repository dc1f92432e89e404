"""Benchmark of issue 16 ("Beyond one bit"): a seeded random sensing model with an initial-state secret among three
types, evaluated by every engine at T = 5..9, with the nodes each builds and how the merged layers grow.

(Named beyond_one_bit.py, not secrets.py as the issue has it: a script's folder comes first on sys.path, and a
benchmarks/secrets.py would shadow the standard library module that numpy imports.)

Run:  OMP_NUM_THREADS=1 python benchmarks/beyond_one_bit.py [--horizons 5 9] [--seed 16] [--repeats 3]

The model (:func:`sensing_model`, seeded): 32 states in three type blocks (11, 11, 10 states; the type never
changes), a random walk inside each block (two successors of probability 1/2 each, the same under every action:
the actions only sense), initial state the first of each block with prior (1/2, 3/10, 1/5); five sensing actions,
each asking about one random type with a random accuracy 0.7 or 0.9 (observations ``yes``/``no``); a task "reach a
state labelled g" (every seventh state). The secret is the initial type (``initial_classes``: the product records
it, 39 product states), the controller the last-observation softmax (K = 1, 3 memory states), theta random
(seeded). Observe-last.

Every time is this process's CPU time (``time.process_time``; the machine is shared), best of ``--repeats`` after a
warm-up, one BLAS thread; ratios are against the compiled graph's evaluation in the same process. Engines:

- ``graph``: :func:`exact.engines.graph.compiled.compile_graph` once (its seconds apart), then
  ``SequenceGraph.evaluate`` (value and both gradients); the baseline;
- ``tree``: the tree engine, where its sequences are within its default budget (5,000,000), else its estimate;
- ``per-call``: :func:`exact.engines.percall.evaluate_per_call` in the paper's setting (it equals the graph there), with
  the actions hidden (``observer="observations"``), and with a state controller (``state_controller``) seen with
  and without its actions;
- ``per-call-tree``: the same passes without merging (hidden actions), while its nodes stay under 300,000.

The per-call engine runs with a budget of :data:`PER_CALL_NODES` nodes; where it refuses, the table shows its
projection. A state controller seen with its actions makes every belief distinct (psi(a | v) weighs the states
differently for every action sequence), so its layers grow like the tree's.
"""

from __future__ import annotations

import argparse
import time
from functools import partial
from itertools import pairwise

import numpy as np
from timing import best_time  # benchmarks/timing.py: best of n runs after a warm-up

from exact import EngineOptions
from exact.engines.dispatch import evaluate, single_blas_thread
from exact.engines.graph.compiled import compile_graph
from exact.engines.percall import PerCallPasses
from exact.engines.tree import DEFAULT_MAX_SEQUENCES, estimate_sequences
from exact.errors import EnumerationTooLarge
from exact.logic.dfa import DFA
from exact.model.controllers import last_observations_controller, state_controller
from exact.model.pomdp import LabeledPOMDP
from exact.model.product import build_product

CLOCK = time.process_time
#: The per-call engine's budget here (its refusal, with the projected size, is what the table then shows).
PER_CALL_NODES = 300_000


def sensing_model(seed: int = 16):
    """The product of the module docstring, its last-observation controller and a theta (all seeded)."""
    rng = np.random.default_rng(seed)
    n_states, n_actions = 32, 5
    blocks = np.array_split(np.arange(n_states), 3)
    kind = np.repeat(np.arange(3), [len(b) for b in blocks])
    walk = np.zeros((n_states, n_states))
    for block in blocks:
        for s in block:
            walk[s, rng.choice(block, size=2, replace=False)] = 0.5
    target, accuracy = rng.integers(0, 3, size=n_actions), rng.choice([0.7, 0.9], size=n_actions)
    emission = np.zeros((n_actions, n_states, 2))
    for a in range(n_actions):
        hit = kind == target[a]
        emission[a, hit] = [accuracy[a], 1 - accuracy[a]]
        emission[a, ~hit] = [1 - accuracy[a], accuracy[a]]
    initial = np.zeros(n_states)
    initial[[b[0] for b in blocks]] = [0.5, 0.3, 0.2]
    states = tuple(f"s{i}" for i in range(n_states))
    model = LabeledPOMDP(
        states=states,
        actions=tuple(f"sense{a}" for a in range(n_actions)),
        observations=("yes", "no"),
        transition=np.stack([walk] * n_actions),
        emission=emission,
        initial=initial,
        propositions=("g",),
        labels=tuple(("g",) if s % 7 == 3 else () for s in range(n_states)),
    )
    dfa = DFA(
        states=("q0", "q1"),
        initial="q0",
        transitions={"q0": [("g", "q1"), ("!g", "q0")], "q1": [("true", "q1")]},
        final=frozenset({"q1"}),
        secret=frozenset(),
        propositions=("g",),
    )
    product = build_product(
        model, dfa, initial_classes={f"type{i}": [states[s] for s in b] for i, b in enumerate(blocks)}
    )
    controller = last_observations_controller(product.observations, product.actions, 1)
    theta = rng.normal(size=controller.parameter_shape)
    return product, controller, theta, (target, accuracy)


def per_call_layers(product, controller, theta, horizon, observer) -> list[int]:
    """The nodes of each layer the merged per-call engine builds at theta."""
    passes = PerCallPasses(product, controller, horizon, observer, True, None)
    layers, _, _ = passes.forward(controller.action_probabilities(theta))
    return [len(layer["beliefs"]) for layer in layers]


def growth(sizes: list[int]) -> str:
    return ", ".join(f"{b / a:.2f}" for a, b in pairwise(sizes))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--horizons", type=int, nargs=2, default=(5, 9))
    parser.add_argument("--seed", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    product, controller, theta, (target, accuracy) = sensing_model(args.seed)
    states = state_controller(product)
    state_theta = np.random.default_rng(args.seed + 1).normal(size=states.parameter_shape)
    print(
        f"sensing model (seed {args.seed}): {product.n_states} product states, {product.secret_classes.k} "
        f"classes, actions ask about types {target.tolist()} with accuracies {accuracy.tolist()}; K = 1; "
        f"CPU seconds (process_time), best of {args.repeats}"
    )
    print(
        "| T | graph nodes | compile s | graph eval ms | tree sequences | tree s (ratio) | per-call paper "
        "nodes | s (ratio) | hidden actions nodes | s (ratio) | state ctrl nodes | s (ratio) | state ctrl, hidden "
        "nodes | s (ratio) | per-call-tree hidden nodes | s |"
    )
    print("|" + "---|" * 16)
    reps = args.repeats
    with single_blas_thread():
        for horizon in range(args.horizons[0], args.horizons[1] + 1):
            t0 = CLOCK()
            graph = compile_graph(product, controller, horizon, max_nodes=None, max_memory=None)
            compile_seconds = CLOCK() - t0
            base = best_time(lambda: graph.evaluate(theta), max(reps, 10), CLOCK)
            count, _ = estimate_sequences(product, controller, theta, horizon)
            if count <= DEFAULT_MAX_SEQUENCES:
                tree = best_time(lambda: evaluate(product, controller, theta, horizon, engine="tree"), 1, CLOCK)
                tree_cell = f"{tree:.2f} ({tree / base:.0f}x)"
            else:
                tree_cell = "over budget"
            cells = []
            for ctrl, th, observer in (
                (controller, theta, "observations+actions"),
                (controller, theta, "observations"),
                (states, state_theta, "observations+actions"),
                (states, state_theta, "observations"),
            ):
                try:
                    t0 = CLOCK()
                    ev = evaluate(
                        product,
                        ctrl,
                        th,
                        horizon,
                        engine=EngineOptions(engine="per-call", observer=observer, max_nodes=PER_CALL_NODES),
                    )
                    first = CLOCK() - t0
                except EnumerationTooLarge as refused:
                    cells += [f"refused (~{refused.estimate:.2g})", "-"]
                    continue
                seconds = (
                    first
                    if first > 2
                    else min(
                        first,
                        best_time(
                            lambda: evaluate(
                                product,
                                ctrl,
                                th,
                                horizon,
                                engine=EngineOptions(engine="per-call", observer=observer, max_nodes=None),
                            ),
                            reps,
                            CLOCK,
                        ),
                    )
                )
                cells += [f"{ev.nodes:,}", f"{seconds:.3f} ({seconds / base:.0f}x)"]
            if 2 ** (horizon + 1) * controller.n_memory < 300_000:
                tree_run = partial(
                    evaluate,
                    product,
                    controller,
                    theta,
                    horizon,
                    engine="per-call-tree",
                    observer="observations",
                    max_nodes=300_000,
                )
                ev = tree_run()
                seconds = best_time(tree_run, 1, CLOCK)
                tree_hidden = [f"{ev.nodes:,}", f"{seconds:.2f}"]
            else:
                tree_hidden = ["-", "-"]
            print(
                f"| {horizon} | {graph.nodes:,} | {compile_seconds:.2f} | {base * 1e3:.2f} | "
                f"{count:,.0f} | {tree_cell} | " + " | ".join(cells + tree_hidden) + " |"
            )
        last = args.horizons[1]
        graph = compile_graph(product, controller, last, max_nodes=None, max_memory=None)
        sizes = [layer.n_nodes for layer in graph.layers]
        print(f"\nlayers at T = {last} (nodes per decision, then the growth ratios):")
        print(f"- compiled graph: {sizes}; growth {growth(sizes)}")
        for name, ctrl, th, observer, horizon in (
            ("per-call, hidden actions", controller, theta, "observations", last),
            ("per-call, state controller (at T = 5)", states, state_theta, "observations+actions", 5),
            ("per-call, state controller, hidden actions", states, state_theta, "observations", last),
        ):
            sizes = per_call_layers(product, ctrl, th, horizon, observer)
            print(f"- {name}: {sizes}; growth {growth(sizes)}")


if __name__ == "__main__":
    main()
