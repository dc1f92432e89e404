"""The exact values as the oracle of your own tests: strategies, problems from arrays, statistical assertions and
Storm, with a pytest plugin (``exact_pytest``). The guide: docs/testing-your-estimator.md.

Public names (stable, see below):

- :mod:`exact.testing.strategies`: hypothesis strategies; :func:`~exact.testing.strategies.problems` draws whole
  problems with a secret of each kind and shrinks to small counterexamples, built from ``labeled_pomdps``,
  ``dfas``, ``products``, ``secret_partitions``, ``controllers``, ``finite_state_controllers`` and ``thetas``;
  ``ESTIMATOR_SETTINGS`` are the settings of an estimator test (needs ``hypothesis``);
- :func:`from_arrays`: a problem and its controller from numpy arrays (:class:`ArrayProblem`, whose ``evaluate``
  gives the exact values); :func:`product_arrays`: a product back as arrays; :func:`describe`: its arrays as text;
- :func:`assert_estimate_matches`, :func:`assert_gradient_matches`: an estimate against the exact value at a
  stated false-alarm rate (:func:`false_alarm_rate`);
- :func:`assert_storm_agrees`: Storm against the exact engine on the chain a controller induces (needs stormpy,
  imported on first use);
- :class:`ExactOracle`: all of the above on one object (the plugin's ``exact_oracle`` fixture);
- :func:`check_gradient`: central finite differences against a claimed gradient.

Stability: these names and their documented keywords keep their meaning within a major version of the package;
a change to one is announced in the changelog with a deprecation period of one minor version. New keywords may be
added (with defaults that keep today's behaviour). What the strategies draw may change between minor versions
(new kinds of models, different shrinking), so a test should not depend on a particular drawn example. The other
modules here (``models``, ``oracles``, ``fuzz``, ``gradients``' internals) serve the package's own test suite and
carry no such promise.

Importing :mod:`exact.testing` is cheap: each name loads its module on first use.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # what a type checker sees; at run time each name loads on first use
    from . import strategies
    from .arrays import ArrayProblem, ProductArrays, describe, from_arrays, product_arrays
    from .assertions import assert_estimate_matches, assert_gradient_matches, false_alarm_rate
    from .gradients import check_gradient
    from .oracle import ExactOracle
    from .storm import assert_storm_agrees

_NAMES = {
    "ArrayProblem": "arrays",
    "ProductArrays": "arrays",
    "describe": "arrays",
    "from_arrays": "arrays",
    "product_arrays": "arrays",
    "assert_estimate_matches": "assertions",
    "assert_gradient_matches": "assertions",
    "false_alarm_rate": "assertions",
    "assert_storm_agrees": "storm",
    "ExactOracle": "oracle",
    "check_gradient": "gradients",
}

__all__ = [
    "ArrayProblem",
    "ExactOracle",
    "ProductArrays",
    "assert_estimate_matches",
    "assert_gradient_matches",
    "assert_storm_agrees",
    "check_gradient",
    "describe",
    "false_alarm_rate",
    "from_arrays",
    "product_arrays",
    "strategies",
]


def __getattr__(name: str) -> Any:
    """Load a public name's module on first use (module docstring)."""
    if name == "strategies":
        return importlib.import_module(".strategies", __name__)
    if name in _NAMES:
        value = getattr(importlib.import_module(f".{_NAMES[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    """The module's names, the lazily loaded public ones included."""
    return sorted(set(globals()) | set(__all__))
