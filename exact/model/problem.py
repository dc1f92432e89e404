"""A problem: a product POMDP together with its time convention, controller actions and default settings.

Built-in examples (:mod:`exact.examples`) and JSON model files (:mod:`exact.io.model_file`) both produce one; the
CLI and the notebooks consume it.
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
    """Everything needed to evaluate or optimise H(Z_T | Y) - alpha P(W_T = 1) (paper, Problem 2).

    The product carries its time convention and, when they are known, its exact numbers (``product.exact``);
    the other fields are the defaults of a run.

    Parameters
    ----------
    name : str
        The problem's name.
    product : ProductPOMDP
        What the engines evaluate.
    controller_actions : tuple of str
        The actions the controller chooses among.
    horizon, memory, alpha, step, iterations : optional
        Default horizon T, memory length K, weight alpha, fixed step and iteration count.
    model, dfa : optional
        The labeled POMDP and DFA the product was built from, when there are such.
    description : str, optional
        One paragraph for people.
    exact_missing : str, optional
        Why ``product.exact`` is None, when that is known.
    initial_observation : str, optional
        An observation the controller knows before its first action.
    renormalised : tuple of str, optional
        The model's rows that were divided by their sum.
    observer : str, optional
        What the observer sees: ``"observations+actions"`` (the paper's) or ``"observations"``.
    controller_reads : str, optional
        ``"observations"`` (the last-K controller) or ``"state"`` (a state controller).

    Examples
    --------
    >>> import exact
    >>> problem = exact.load_example("uav-ground-robot")
    >>> problem.horizon, problem.memory, problem.convention.value
    (5, 2, 'observe-last')
    >>> problem.controller().n_memory
    57
    >>> problem.exact_product() is problem.product
    True
    """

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
