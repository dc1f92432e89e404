"""The binary secret (Z_T = "v_T in F_sec") keeps its numbers, and a two-class partition is the bit, bit for bit.

Two claims, checked two ways:

- **The numbers are kept.** ``tests/data/binary_reference.json`` (written by ``python tests/test_binary_reference.py
  --record``, as ``float.hex`` strings, first on main at 5c9e31a before secrets became partitions) holds every number
  of the binary path for the paper's example (both goal settings, both semantics) and seeded random products, through
  the tree engine, the compiled graph and the sampled estimator. It was recorded on another machine (its
  ``environment`` entry), so the floats compare under :data:`exact.testing.recorded.RECORDED_TOLERANCE`.
- **k = 2 reproduces the binary path bit for bit.** The same product with its secret given as an explicit
  two-class partition ``(F_sec, not F_sec)`` gives identical bits through every engine: both sides run here, in the
  same process.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from exact import EngineOptions, evaluate
from exact.engines.sampled import estimate
from exact.examples import load_example
from exact.model.controllers import last_observations_controller
from exact.model.product import ProductPOMDP
from exact.testing.recorded import differences, environment

REFERENCE = Path(__file__).parent / "data" / "binary_reference.json"


def random_product(seed: int, convention: str) -> ProductPOMDP:
    """A seeded random product: 3-5 states, 2-3 actions, 2-3 observations, sparse rows, random F and F_sec."""
    rng = np.random.default_rng(seed)
    N, A, n_obs = rng.integers(3, 6), rng.integers(2, 4), rng.integers(2, 4)

    def rows(shape):
        weights = rng.random(shape) * (rng.random(shape) < 0.7)
        weights[..., 0] += weights.sum(axis=-1) == 0
        return weights / weights.sum(axis=-1, keepdims=True)

    secret = rng.random(N) < 0.5
    secret[0], secret[1] = True, False
    return ProductPOMDP(
        states=tuple(f"v{i}" for i in range(N)),
        actions=tuple(f"a{i}" for i in range(A)),
        observations=tuple(f"o{i}" for i in range(n_obs)),
        transition=tuple(rows((A, N, N))),
        emission=rows((A, N, n_obs)),
        initial=rows(N),
        final=rng.random(N) < 0.5,
        secret=secret,
        convention=convention,
    )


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
        result = evaluate(product, controller, theta, horizon, engine=EngineOptions(engine=engine, max_sequences=None))
        out[engine] = {
            name: hexes(getattr(result, name))
            for name in (
                "entropy_nats",
                "success_probability",
                "secret_probability",
                "total_probability",
                "entropy_gradient_nats",
                "success_gradient",
            )
        }
    sampled = estimate(product, controller, theta, horizon, samples=500, rng=7)
    out["sampled"] = {
        name: hexes(getattr(sampled, name))
        for name in ("entropy_nats", "secret_probability", "entropy_gradient_nats", "entropy_nats_se")
    }
    return out


def record() -> None:
    data = {name: outputs(*case) for name, *case in cases()}
    data["environment"] = environment()
    REFERENCE.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")


def as_floats(hexes: dict) -> dict:
    """The recorded ``float.hex`` strings of :func:`outputs` read back as floats."""
    return {
        engine: {name: [float.fromhex(h) for h in values] for name, values in numbers.items()}
        for engine, numbers in hexes.items()
    }


@pytest.mark.parametrize("case", cases(), ids=lambda case: case[0])
def test_binary_secret_keeps_its_recorded_numbers(case):
    name, *arguments = case
    recorded = json.loads(REFERENCE.read_text())
    found = differences(as_floats(recorded[name]), as_floats(outputs(*arguments)))
    assert not found, "\n".join([*found, f"recorded on {recorded.get('environment')}", f"computed on {environment()}"])


@pytest.mark.parametrize("case", cases(), ids=lambda case: case[0])
def test_a_two_class_partition_is_the_bit_bit_for_bit(case):
    name, product, controller, theta, horizon = case
    classes = {
        "secret": [v for v, s in zip(product.states, product.secret, strict=True) if s],
        "public": [v for v, s in zip(product.states, product.secret, strict=True) if not s],
    }
    two_classes = product.with_secret(classes)
    assert two_classes.partition.k == 2 and not two_classes.partition.is_binary
    assert outputs(two_classes, controller, theta, horizon) == outputs(product, controller, theta, horizon)


if __name__ == "__main__" and sys.argv[1:] == ["--record"]:
    record()
