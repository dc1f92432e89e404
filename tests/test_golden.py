"""The CLI's outputs on the example and on seeded random models match the files recorded under tests/golden/
(tools/golden.py): a refactor changes no number the package computes.

The recorded files were made on another machine (``tests/golden/outputs/environment.json`` says which), so floats
compare under :data:`exact.testing.recorded.RECORDED_TOLERANCE` (``|fresh - expected| <= 1e-12 * max(1,
|expected|)``: the last bits of a sum belong to the CPU's vector unit and the BLAS kernel, not to the package) and
everything else -- keys, integers, strings, the lines and words of exported files -- exactly. A change that alters
an output on purpose re-records them (``python tools/golden.py tests/golden``) and says why in its commit.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from exact.testing.recorded import environment

ROOT = Path(__file__).resolve().parent / "golden"
SCRIPT = Path(__file__).resolve().parent.parent / "tools" / "golden.py"


@pytest.fixture(scope="module")
def golden():
    spec = importlib.util.spec_from_file_location("golden_outputs", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def fresh(golden) -> dict[str, str]:
    return golden.run_cases(ROOT)


@pytest.fixture(scope="module")
def recorded(golden) -> dict[str, str]:
    return golden.recorded_outputs(ROOT / "outputs")


def test_the_same_outputs_are_made(fresh, recorded):
    assert set(fresh) == set(recorded)
    assert len(recorded) > 80  # every case of tools/golden.py: 34 files on the example, 8 per random model, symbolic


@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "outputs").iterdir() if p.name != "environment.json"))
def test_output_matches_the_recorded_one(golden, fresh, recorded, name):
    found = golden.compare(name, recorded[name], fresh[name])
    where = json.dumps(
        {"recorded on": json.loads((ROOT / "outputs" / "environment.json").read_text()), "computed on": environment()},
        indent=1,
    )
    assert not found, "\n".join([*found[:20], where])


def _perturbed(text: str, relative: float) -> tuple[str, float]:
    """``text`` (a golden JSON output) with its largest float in absolute value changed by ``relative``."""
    data = json.loads(text)
    places = []

    def walk(value, setter):
        if isinstance(value, float):
            places.append((abs(value), value, setter))
        elif isinstance(value, dict):
            for key in value:
                walk(value[key], lambda v, d=value, k=key: d.__setitem__(k, v))
        elif isinstance(value, list):
            for i, item in enumerate(value):
                walk(item, lambda v, d=value, k=i: d.__setitem__(k, v))

    walk(data, None)
    size, value, setter = max(places, key=lambda place: place[0])
    setter(value * (1 + relative))
    return json.dumps(data), value


@pytest.mark.parametrize("name", ["example-overlapping-paper-merged.json", "random-1300-optimize.json"])
def test_the_tolerance_sees_a_change_of_1e_9_and_forgives_1e_15(golden, recorded, name):
    """The comparison itself: one recorded float changed by 1e-9 of itself fails, by 1e-15 of itself passes."""
    text = recorded[name]
    changed, value = _perturbed(text, 1e-9)
    assert abs(value) > 1e-2  # a change of 1e-9 of it is over 1e-11, above the tolerance's floor of 1e-12
    assert len(golden.compare(name, text, changed)) == 1
    forgiven, _ = _perturbed(text, 1e-15)
    assert forgiven != json.dumps(json.loads(text))  # the change is real, not rounded away
    assert golden.compare(name, text, forgiven) == []


def test_an_exported_files_numbers_compare_under_the_tolerance_and_its_words_exactly(golden, recorded):
    name = "example-overlapping-paper-export-dtmc-drn-float.drn"
    text = recorded[name]
    assert golden.compare(name, text, text) == []
    line = next(i for i, row in enumerate(text.splitlines()) if "0." in row and ":" in row)
    rows = text.splitlines()
    token = next(t for t in rows[line].split() if "." in t)
    number = float(token)
    for relative, found in ((1e-15, 0), (1e-9, 1)):
        changed = rows.copy()
        changed[line] = rows[line].replace(token, repr(number * (1 + relative)), 1)
        assert len(golden.compare(name, text, "\n".join(changed) + "\n")) == found
    words = rows.copy()
    words[0] = words[0] + " extra"
    assert golden.compare(name, text, "\n".join(words) + "\n")
