"""A problem: a product POMDP together with its time convention, controller actions and default settings.

Built-in examples (:mod:`exact.examples`) and JSON model files (:mod:`exact.io.model_file`) both produce one; the CLI and the
notebooks consume it.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import InvalidModel
from ..logic.dfa import DFA
from .controllers import SoftmaxController, last_observations_controller, state_controller
from .pomdp import LabeledPOMDP
from .product import ProductPOMDP
from .time import TimeConvention


@dataclass(frozen=True, eq=False)
class Problem:
    """Everything needed to evaluate or optimise: ``product`` (which carries its time convention); the controller
    chooses among ``controller_actions``; ``horizon``, ``memory`` (K), ``alpha``, ``step`` and ``iterations`` are the defaults;
    the product carries its exact numbers (``product.exact``, :mod:`exact.model.tables`) when they are known, for exact
    arithmetic; ``exact_missing`` says why not."""

    name: str
    product: ProductPOMDP
    controller_actions: tuple[str, ...]
    horizon: int = 5
    memory: int = 2
    alpha: float = 1.0
    step: float = 0.5
    iterations: int = 1000
    model: LabeledPOMDP | None = None
    dfa: DFA | None = None
    description: str = ""
    #: why ``product.exact`` is None, when that is known (e.g. the file row that does not sum to exactly 1)
    exact_missing: str = ""
    #: an observation the controller knows before its first action (Storm's models: the initial state's), or None
    initial_observation: str | None = None

    @property
    def convention(self) -> TimeConvention:
        """The product's time convention (``product.convention``)."""
        return self.product.convention

    #: the rows of the model (JSON paths in its file) that were divided by their sum (off from 1 within the tolerance)
    renormalised: tuple[str, ...] = ()
    #: what the observer sees, "observations+actions" (the paper's) or "observations" (:mod:`exact.engines.percall`)
    observer: str = "observations+actions"
    #: what the controller reads: "observations" (the last-K controller) or "state" (a state controller)
    controller_reads: str = "observations"

    def exact_product(self) -> ProductPOMDP:
        """The product, checked to carry its exact numbers (``product.exact``: the built-in examples have them, and
        model files whose probabilities are exact fractions summing to 1), for exact arithmetic; raises
        :class:`~exact.errors.InvalidModel` saying why when it has none."""
        if self.product.exact is None:
            why = self.exact_missing or (
                "its numbers were given as floats (a model file needs its probabilities as "
                'fractions or decimals, e.g. "1/3", with every row summing to exactly 1; '
                "in Python, exact.model.tables.exact_tables gives a model its exact numbers)"
            )
            raise InvalidModel(f"{self.name}: no exact numbers for exact arithmetic: {why}")
        return self.product

    def controller(self, memory: int | None = None) -> SoftmaxController:
        """The paper's last-K-observations softmax controller over this problem's observations and actions, with the
        product's action availability and the problem's initial observation; with ``controller_reads == "state"``,
        the softmax :class:`~exact.model.controllers.StateController` on the product's states (``memory`` unused)."""
        if self.controller_reads == "state":
            if self.product.available is not None:
                raise InvalidModel(
                    f"{self.name}: per-observation action sets ('available') restrict controllers "
                    f"on observations; a state controller cannot use them"
                )
            return state_controller(self.product, self.controller_actions)
        return last_observations_controller(
            self.product.observations,
            self.controller_actions,
            self.memory if memory is None else memory,
            available=self.product.available,
            initial_observation=self.initial_observation,
        )
