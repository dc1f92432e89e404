"""The binary secret (Z_T = "v_T in F_sec") reproduces, bit for bit, the numbers the engines gave before secrets
became partitions (issue 16: "k = 2 reproduces today's binary numbers bit for bit").

Expected numbers: ``tests/data/binary_reference.json``, written by ``python tests/test_binary_reference.py
--record`` on main at commit 5c9e31a (before the change; re-recorded on main after each merge that changes the
compiled graph's summation order), as ``float.hex`` strings, for the paper's example (both goal
settings, both semantics) and seeded random products, through the tree engine, the compiled graph and the sampled
estimator. The sampled entries were re-recorded on branch s3-issue-17, whose sampled estimators draw each chunk of
samples from its own SeedSequence.spawn stream (one seed, the same samples for any number of workers); the tree
and graph entries are unchanged.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from exact import evaluate
from exact.estimators import estimate
from exact.examples import load_example
from exact.policy import last_observations_controller
from exact.product import ProductPOMDP

REFERENCE = Path(__file__).parent / "data" / "binary_reference.json"


def random_product(seed: int, convention: str) -> ProductPOMDP:
    """A seeded random product: 3-5 states, 2-3 actions, 2-3 observations, sparse rows, random F and F_sec."""
    rng = np.random.default_rng(seed)
    N, A, O = rng.integers(3, 6), rng.integers(2, 4), rng.integers(2, 4)

    def rows(shape):
        weights = rng.random(shape) * (rng.random(shape) < 0.7)
        weights[..., 0] += (weights.sum(axis=-1) == 0)
        return weights / weights.sum(axis=-1, keepdims=True)

    secret = rng.random(N) < 0.5
    secret[0], secret[1] = True, False
    return ProductPOMDP(
        states=tuple(f"v{i}" for i in range(N)), actions=tuple(f"a{i}" for i in range(A)),
        observations=tuple(f"o{i}" for i in range(O)), transition=tuple(rows((A, N, N))), emission=rows((A, N, O)),
        initial=rows(N), final=rng.random(N) < 0.5, secret=secret, convention=convention)


def cases():
    """(name, product, controller, theta, horizon) for every recorded case."""
    out = []
    for goals in ("overlapping", "disjoint"):
        for semantics in ("paper", "authors-code"):
            problem = load_example("uav-ground-robot", goals=goals, semantics=semantics)
            controller = problem.controller(memory=1)
            theta = np.random.default_rng(1).normal(size=controller.parameter_shape)
            out.append((f"uav-{goals}-{semantics}", problem.product, controller, theta, 3))
    for seed in range(8):
        product = random_product(seed, ("observe-last", "transition-last")[seed % 2])
        controller = last_observations_controller(product.observations, product.actions, seed % 3)
        theta = np.random.default_rng(100 + seed).normal(size=controller.parameter_shape)
        out.append((f"random-{seed}", product, controller, theta, 3))
    return out


def outputs(product, controller, theta, horizon) -> dict:
    """Every number of the binary path, as float.hex strings."""
    def hexes(values):
        return [float(v).hex() for v in np.ravel(values)]

    out = {}
    for engine in ("tree", "merged"):
        result = evaluate(product, controller, theta, horizon, engine=engine, max_sequences=None)
        out[engine] = {name: hexes(getattr(result, name)) for name in (
            "entropy_nats", "success_probability", "secret_probability", "total_probability",
            "entropy_gradient_nats", "success_gradient")}
    sampled = estimate(product, controller, theta, horizon, samples=500, rng=7)
    out["sampled"] = {name: hexes(getattr(sampled, name)) for name in (
        "entropy_nats", "secret_probability", "entropy_gradient_nats", "entropy_nats_se")}
    return out


def record() -> None:
    data = {name: outputs(*case) for name, *case in cases()}
    REFERENCE.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")


@pytest.mark.parametrize("case", cases(), ids=lambda case: case[0])
def test_binary_secret_is_bit_for_bit_unchanged(case):
    name, *arguments = case
    expected = json.loads(REFERENCE.read_text())[name]
    assert outputs(*arguments) == expected


if __name__ == "__main__" and sys.argv[1:] == ["--record"]:
    record()
