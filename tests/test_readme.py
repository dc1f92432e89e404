"""The README's python block runs as written, through the public API, and its comments tell the truth.

Where each expected number comes from: the README itself (the numbers its comments state are parsed from it, so
editing either the code or the README without the other fails here); the numbers were computed by the merged
engine, which tests/engines/test_graph.py checks against the tree engine, and that against brute force.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parent.parent / "README.md"
#: a stated value: digits with an optional decimal part, optionally cut short with "..."
NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:\.\.\.)?")


def python_block() -> str:
    match = re.search(r"```python\n(.*?)```", README.read_text(), re.S)
    assert match, "README.md has no ```python block"
    return match.group(1)


@pytest.fixture(scope="module")
def namespace() -> dict:
    names: dict = {}
    exec(compile(python_block(), str(README), "exec"), names)
    return names


def agrees(value, stated: str) -> bool:
    """``value`` equals the stated number, or starts with its digits when it ends in '...'."""
    if stated.endswith("..."):
        digits = stated[:-3]
        return f"{value:.{len(digits.split('.')[1])}f}" == digits or str(value).startswith(digits)
    return value == (float(stated) if "." in stated else int(stated))


def test_the_stated_values(namespace):
    """``ev.entropy_bits, ev.success_probability, ev.sequences  # 0.7383..., 0.4793..., 7644 (merged engine, 375
    nodes)``: each value as stated, and the engine and node count of the parenthesis."""
    line = next(line for line in python_block().splitlines() if line.startswith("ev.entropy_bits"))
    expression, comment = line.split("#", 1)
    values = eval(expression, namespace)
    stated = NUMBER.findall(comment.split("(")[0])
    assert len(stated) == len(values) == 3
    for value, text in zip(values, stated, strict=True):
        assert agrees(value, text), f"README states {text}, the code gives {value}"
    engine, nodes = re.search(r"\((\w+) engine, (\d+) nodes\)", comment).groups()
    ev = namespace["ev"]
    assert ev.engine == engine and ev.nodes == int(nodes)


def test_the_stated_shapes_and_equalities(namespace):
    shape = re.search(r"theta shape \((\d+), (\d+)\)", python_block()).groups()
    assert namespace["controller"].parameter_shape == tuple(int(n) for n in shape)
    zero = namespace["controller"].zero_parameters()
    assert namespace["graph"].evaluate(zero).objective == namespace["ev"].objective  # "the same Evaluation"
    result, constrained = namespace["result"], namespace["constrained"]
    assert result.success and len(result.runs) == 5 and result.fun <= namespace["ev"].objective
    assert constrained.success_probability >= 0.7 - 1e-8  # "min H s.t. P >= 0.7"
    policy = namespace["policy"]
    assert all(set(row) <= {0, 1} for row in policy.probabilities)  # "an exact 0/1 TabularController"
