"""The CLI's outputs on the example and on seeded random models equal the files recorded under tests/golden/
(tools/golden.py): a refactor changes no number the package computes.

The expected files were written by ``python tools/golden.py tests/golden`` from main's code before issue 13's
refactor: first at 2fc3350, then again at 565ec2e, whose faster merged engine changed the last bits of the merged
engine's floats (the branch's tree at the merge gave the same 83 files as 565ec2e itself), and once more by issue 16,
whose outputs only gained keys (``observer``, ``controller``, ``policy``, ``class_probabilities``,
``class_probabilities_se``): every key of the earlier files kept its value exactly (compared as parsed JSON). A change that alters one
of them on purpose re-records them and says why in its commit.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent / "golden"
SCRIPT = Path(__file__).resolve().parent.parent / "tools" / "golden.py"


@pytest.fixture(scope="module")
def fresh() -> dict[str, str]:
    spec = importlib.util.spec_from_file_location("golden_outputs", SCRIPT)
    golden = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(golden)
    return golden.run_cases(ROOT)


def test_the_same_outputs_are_made(fresh):
    recorded = {p.name for p in (ROOT / "outputs").iterdir()}
    assert set(fresh) == recorded
    assert len(recorded) > 80  # every case of tools/golden.py: 34 files on the example, 8 per random model, symbolic


@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "outputs").iterdir()))
def test_output_is_identical(fresh, name):
    assert fresh[name] == (ROOT / "outputs" / name).read_text(), f"{name} differs from tests/golden/outputs/{name}"
