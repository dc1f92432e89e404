"""Fuzzing every surface, bounded and seeded: each hostile input of :mod:`exact.testing.fuzz` is accepted
with a result that passes its check (finite values, sum_y P(y) = 1, the engines agree, a DFA that agrees with the
direct LTLf semantics or with sympy on its guard) or refused with the package's error; a crash (any other exception)
or a wrong result fails the test. ``tools/fuzz.py`` runs the same surfaces at 10,000 inputs each
(docs/reliability.md)."""

from __future__ import annotations

import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from exact.testing.fuzz import SURFACES

#: Inputs per surface: the whole module stays under a minute on one core.
EXAMPLES = {
    "model files (text)": 200,
    "model files (dict)": 200,
    "LTLf formulas": 100,
    "DFA guards": 60,
    "engine arguments": 200,
    "theta files": 50,
    "command lines": 40,
}


@pytest.mark.parametrize("surface", list(SURFACES))
def test_every_input_is_accepted_correctly_or_refused_cleanly(surface):
    outcomes = []

    @settings(max_examples=EXAMPLES[surface], suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(st.integers(0, 2**32))
    def run(seed):  # a seed rather than st.randoms(): hypothesis's own draws shrink to the same few inputs
        outcomes.append(SURFACES[surface].check(SURFACES[surface].generate(random.Random(seed))))

    run()
    assert set(outcomes) <= {"accepted", "refused"} and len(outcomes) >= EXAMPLES[surface] // 2
    assert "refused" in outcomes  # every surface's generator reaches the refusals


def _text(value) -> str:
    try:
        return repr(value)
    except RecursionError:  # a deeply nested input: compare its type only
        return type(value).__name__


def test_the_generators_are_reproducible():
    for surface in SURFACES.values():
        first = [_text(surface.generate(random.Random(f"0/{surface.name}/{i}"))) for i in range(5)]
        again = [_text(surface.generate(random.Random(f"0/{surface.name}/{i}"))) for i in range(5)]
        assert first == again
