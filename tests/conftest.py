"""Shared by every test module: the hypothesis profile and the fixtures that several modules use.

Hand models and oracles that tests import live in :mod:`exact.testing` (``models``, ``oracles``, ``strategies``),
not here and not in another test module, so every test module imports only the package.
"""

from __future__ import annotations

import json

import pytest
from hypothesis import HealthCheck, settings

#: The one hypothesis profile: seeded (``derandomize``: the examples are a function of the test), no example
#: database, no deadline (the exact engines' cost varies with the drawn model), and bounded: a test names its own
#: ``max_examples`` where it differs from this default.
settings.register_profile(
    "exact",
    deadline=None,
    derandomize=True,
    database=None,
    max_examples=50,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("exact")


@pytest.fixture
def run_json(capsys):
    """``run_json(*argv)``: run the command line on ``argv`` (each item made a string), check that it returns 0,
    and return the JSON object it printed."""
    from exact.cli import main

    def run(*argv) -> dict:
        assert main([str(a) for a in argv]) == 0
        return json.loads(capsys.readouterr().out)

    return run
