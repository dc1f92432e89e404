"""The pytest plugin of exact-perception: the exact oracle in your estimator's tests.

Installed with the package (entry point ``exact-perception`` in the group ``pytest11``), and off unless a test
uses it: at start-up it registers one marker and imports nothing but pytest (not the package, not hypothesis), so
it adds nothing to the start-up time of other test suites.

- fixture ``exact_oracle`` (session scope, so hypothesis tests may use it): an :class:`exact.testing.ExactOracle`,
  exact values and the statistical and Storm assertions;
- fixture ``exact_estimator_settings``: :data:`exact.testing.strategies.ESTIMATOR_SETTINGS`, the seeded, bounded
  hypothesis settings of an estimator test;
- marker ``exact_estimator``: on a hypothesis test, applies those settings (keywords of the marker override
  them: ``@pytest.mark.exact_estimator(max_examples=30)``); a test's own ``@settings`` wins.

Example::

    @pytest.mark.exact_estimator
    @given(strategies.problems(secrets=("initial",)))
    def test_my_estimator(problem, exact_oracle):
        exact = exact_oracle.evaluate(problem)
        ...
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from hypothesis import settings

    from exact.testing.oracle import ExactOracle

MARKER = "exact_estimator"


def pytest_configure(config: pytest.Config) -> None:
    """Register the marker."""
    config.addinivalue_line(
        "markers",
        f"{MARKER}(**settings): a hypothesis test of an estimator against exact-perception's exact "
        f"values; runs it under exact.testing.strategies.ESTIMATOR_SETTINGS (seeded, 100 examples, no "
        f"database, no deadline), updated by the marker's keywords",
    )


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Apply the estimator settings to the marked hypothesis tests (module docstring)."""
    marked = [(item, mark) for item in items if (mark := item.get_closest_marker(MARKER)) is not None]
    if not marked:
        return
    from hypothesis import settings

    from exact.testing.strategies import ESTIMATOR_SETTINGS

    done: set[int] = set()
    for item, mark in marked:
        function = getattr(getattr(item, "obj", None), "__func__", getattr(item, "obj", None))
        handle = getattr(function, "hypothesis", None)
        if handle is None or id(function) in done:
            continue
        done.add(id(function))
        if getattr(handle.inner_test, "_hypothesis_internal_settings_applied", False) or getattr(
            function, "_hypothesis_internal_settings_applied", False
        ):
            continue  # the test's own @settings
        settings(ESTIMATOR_SETTINGS, **mark.kwargs)(function)


@pytest.fixture(scope="session")
def exact_oracle() -> ExactOracle:
    """An :class:`exact.testing.ExactOracle`: exact values of problems and the assertions against them."""
    from exact.testing.oracle import ExactOracle

    return ExactOracle()


@pytest.fixture(scope="session")
def exact_estimator_settings() -> settings:
    """The hypothesis settings of an estimator test, :data:`exact.testing.strategies.ESTIMATOR_SETTINGS`."""
    from exact.testing.strategies import ESTIMATOR_SETTINGS

    return ESTIMATOR_SETTINGS
