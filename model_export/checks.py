"""Storm's verdict on our probabilities: P(W_T = 1) and P(Z_T = 1) of a controller, and bounds on P(W_T = 1).

:func:`crosscheck` makes these comparisons (each a :class:`Comparison`; all must hold for ``CrossCheck.agrees``):

1. float: the exact engine's P(W_T = 1) and P(Z_T = 1) (:func:`exact.engines.dispatch.evaluate`, the tree engine
   by default) against Storm's ``P=? [F<=D ("read" & "final")]`` and ``... "secret"`` on the float induced DTMC
   (:mod:`model_export.chain`), within :data:`FLOAT_TOLERANCE`, for each export format; Storm's state count
   against the chain's;
2. exact, when the policy and the model are rational (:mod:`model_export.tables`): the exact forward pass over the
   rational DTMC against Storm's rational value, equal to the last digit, for each format; against the rational
   engine (:func:`exact.engines.rational.evaluate_rational`, a second exact algorithm), equal too; and against the
   float engine, within :data:`FLOAT_TOLERANCE`;
3. when F (or F_sec) is absorbing under the controller's actions: the engine's value against Storm's classic
   ``P=? [F<=D "final"]`` on the float chain (a general F is not absorbing, and then that formula is not
   P(W_T = 1));
4. bounds (:mod:`model_export.bounds`): P(W_T = 1) <= the observation-based optimum (belief unfolding, when it
   completes) <= the fully observable MDP's optimum, within :data:`BOUND_TOLERANCE` for float bounds.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np
from numpy.typing import NDArray

from exact.engines.dispatch import evaluate
from exact.engines.options import EngineOptions, as_engine_options
from exact.engines.rational import evaluate_rational
from exact.errors import InvalidModel
from exact.model.controllers import SoftmaxController
from exact.model.product import ProductPOMDP, decimal_product
from exact.model.tabular import TabularController
from exact.model.time import TimeConvention, product_convention

from .bounds import StormBounds, storm_bounds
from .chain import InducedDTMC, forward_probabilities, induced_dtmc, is_absorbing
from .drn import dtmc_drn
from .prism import dtmc_prism
from .storm import FORMATS, build_model
from .tables import Number

#: Largest difference accepted between two floating-point computations of one probability.
FLOAT_TOLERANCE = 1e-12
#: Slack on "P <= bound" for bounds computed in floating point (Storm's value iteration on the belief MDP).
BOUND_TOLERANCE = 1e-9
ARITHMETICS = ("auto", "exact", "float")
_WRITERS = {"prism": dtmc_prism, "drn": dtmc_drn}

#: A value to put before Storm: (quantity, its source, the value, the PCTL formula of Storm's value).
Check = tuple[str, str, Number, str]
#: The engine's value per label: label -> (quantity, value).
EngineValues = dict[str, tuple[str, Number]]


@dataclass(frozen=True)
class Comparison:
    """One of our numbers against a judge's: ``ours`` (by ``source``) ``relation`` ``judge`` (by ``judge_source``).

    ``'=='`` holds when |judge - ours| <= ``tolerance`` (0: identical Fractions), ``'<='`` when
    ours <= judge + ``tolerance``.

    Attributes
    ----------
    quantity : str
        What is compared, e.g. ``P(W_T=1)``, ``states``, ``P(W_T=1) bound``.
    source, judge_source : str
        Who computed ``ours`` and ``judge`` (an engine, the exact forward pass, Storm with its formula).
    ours, judge : float or Fraction
        The two numbers.
    relation : {"==", "<="}
        The relation that must hold.
    tolerance : float
        The slack of the relation.

    Examples
    --------
    >>> from fractions import Fraction
    >>> from model_export import Comparison
    >>> c = Comparison("P(W_T=1)", "ours", Fraction(1, 3), "Storm", Fraction(1, 3), tolerance=0)
    >>> c.agrees, c.difference
    (True, Fraction(0, 1))
    >>> Comparison("P(W_T=1) bound", "ours", 0.5, "Storm", 0.4, "<=").agrees
    False
    """

    quantity: str
    source: str
    ours: Number
    judge_source: str
    judge: Number
    relation: str = "=="
    tolerance: float = FLOAT_TOLERANCE

    @property
    def difference(self) -> Number:
        """judge - ours (exact when both are Fractions)."""
        if isinstance(self.ours, Fraction) and isinstance(self.judge, Fraction):
            return self.judge - self.ours
        return float(self.judge) - float(self.ours)

    @property
    def agrees(self) -> bool:
        """Whether the relation holds within the tolerance."""
        if self.relation == "<=":
            return self.difference >= -self.tolerance
        return -self.tolerance <= self.difference <= self.tolerance

    def to_dict(self) -> dict[str, object]:
        """The comparison as a JSON-ready dict: floats, and the exact ``n/d`` beside each Fraction."""
        out: dict[str, object] = {
            "quantity": self.quantity,
            "source": self.source,
            "ours": float(self.ours),
            "judge_source": self.judge_source,
            "judge": float(self.judge),
            "relation": self.relation,
            "difference": float(self.difference),
            "tolerance": self.tolerance,
            "agrees": self.agrees,
        }
        for key in ("ours", "judge", "difference"):
            value = getattr(self, key)
            if isinstance(value, Fraction):
                out[f"{key}_exact"] = str(value)
        return out


@dataclass(frozen=True)
class CrossCheck:
    """Storm's verdict on a controller's P(W_T = 1) and P(Z_T = 1): the result of :func:`crosscheck`.

    ``agrees`` when every comparison holds (module docstring: the engine against Storm on the float and the exact
    induced DTMC, against the exact forward pass and the rational engine, and below Storm's bounds).

    Attributes
    ----------
    horizon : int
        T.
    convention : TimeConvention
        The product's time convention.
    success_probability, secret_probability : float
        The engine's P(W_T = 1) and P(Z_T = 1).
    dtmc_states : int
        The states of the induced DTMC.
    comparisons : tuple of Comparison
        Every comparison made.
    exact : bool
        Whether the exact comparisons ran; ``exact_skipped`` says why not.
    exact_skipped : str or None
        The reason the exact comparisons did not run.
    bounds : StormBounds or None
        Storm's bounds (None when not asked).

    Examples
    --------
    The uniform policy on the drift model of the test kit moves v alone: P(W_2 = 1) = (1 - 1/4) / 2 = 3/8.

    >>> from exact.model.controllers import last_observations_controller
    >>> from exact.testing.models import drift_product
    >>> from model_export import crosscheck
    >>> product = drift_product()
    >>> controller = last_observations_controller(product.observations, product.actions, 1)
    >>> check = crosscheck(product, controller, None, 2, bounds=False)
    >>> check.agrees, check.exact, check.dtmc_states, len(check.comparisons)
    (True, True, 13, 16)
    >>> [(c.judge_source, c.judge) for c in check.comparisons if c.quantity == "P(W_T=1)"][-1]
    ('Storm exact DRN P=? [F<=3 ("read" & "final")]', Fraction(3, 8))
    """

    horizon: int
    convention: TimeConvention
    success_probability: float
    secret_probability: float
    dtmc_states: int
    comparisons: tuple[Comparison, ...]
    exact: bool
    exact_skipped: str | None
    bounds: StormBounds | None

    @property
    def agrees(self) -> bool:
        """Whether every comparison holds."""
        return all(c.agrees for c in self.comparisons)

    def to_dict(self) -> dict[str, object]:
        """The outcome as a JSON-ready dict, with every comparison."""
        return {
            "horizon": self.horizon,
            "convention": self.convention.value,
            "success_probability": self.success_probability,
            "secret_probability": self.secret_probability,
            "dtmc_states": self.dtmc_states,
            "exact": self.exact,
            "exact_skipped": self.exact_skipped,
            "agrees": self.agrees,
            "comparisons": [c.to_dict() for c in self.comparisons],
            "bounds": None if self.bounds is None else self.bounds.to_dict(),
        }


def _storm_comparisons(
    dtmc: InducedDTMC, checks: list[Check], formats: tuple[str, ...], tolerance: float
) -> list[Comparison]:
    """For each format, Storm's state count against the chain's, and for each ``(quantity, source, value, formula)``
    of ``checks`` the value against Storm's value of the formula on that export of ``dtmc``."""
    kind = "exact" if dtmc.exact else "float"
    out = []
    for model_format in formats:
        model = build_model(_WRITERS[model_format](dtmc), model_format, exact=dtmc.exact)
        judge = f"Storm {kind} {model_format.upper()}"
        out.append(Comparison("states", "induced DTMC", dtmc.n_states, judge, model.n_states, tolerance=0))
        out += [
            Comparison(quantity, source, value, f"{judge} {formula}", model.check(formula), tolerance=tolerance)
            for quantity, source, value, formula in checks
        ]
    return out


def exact_inputs(
    product: ProductPOMDP,
    controller: SoftmaxController | None = None,
    theta: NDArray[np.float64] | None = None,
    *,
    arithmetic: str = "auto",
) -> tuple[TabularController | None, ProductPOMDP | None, str | None]:
    """``(policy, exact_product, skipped)`` for exact arithmetic: the softmax at ``theta`` as exact fractions
    (:meth:`~exact.model.tabular.TabularController.from_softmax`; None without a controller) and the product
    with exact numbers (its own ``exact``, else its floats read as decimals,
    :func:`~exact.model.product.decimal_product`); or ``(None, None, reason)`` when ``arithmetic`` is 'float', or
    is 'auto' and an input is not rational, which 'exact' refuses instead (the error names the theta row or the
    model row)."""
    if arithmetic not in ARITHMETICS:
        raise InvalidModel(f"unknown arithmetic {arithmetic!r} (known: {', '.join(ARITHMETICS)})")
    if arithmetic == "float":
        return None, None, "float arithmetic was asked for"
    policy = None
    try:  # a bad theta raises InvalidArgument; InvalidModel here is a theta row or a model row that is not rational
        if controller is not None:
            checked = controller.check_parameters(controller.zero_parameters() if theta is None else theta)
            policy = TabularController.from_softmax(controller, checked)
        return policy, decimal_product(product), None
    except InvalidModel as err:
        if arithmetic == "exact":
            raise
        return None, None, str(err)


def crosscheck(
    product: ProductPOMDP,
    controller: SoftmaxController,
    theta: NDArray[np.float64] | None,
    horizon: int,
    *,
    convention: TimeConvention | str | None = None,
    arithmetic: str = "auto",
    formats: tuple[str, ...] = FORMATS,
    bounds: bool = True,
    belief: bool = True,
    engine: str | EngineOptions = "tree",
) -> CrossCheck:
    """Storm's verdict on the P(W_T = 1) and P(Z_T = 1) an exact engine gives for a softmax controller.

    The engine's values must equal Storm's ``P=? [F<=D ("read" & "final")]`` and ``... "secret"`` on the induced
    DTMC (:func:`~model_export.induced_dtmc`) exported in each format, and, in exact arithmetic, the exact forward
    pass, the rational engine and Storm's rational values; and

        P_theta(W_T = 1) <= observation-based optimum <= fully observable optimum

    for Storm's bounds (:func:`~model_export.storm_bounds`). The comparisons are listed in the module docstring.

    Parameters
    ----------
    product : ProductPOMDP
        The product POMDP.
    controller : SoftmaxController
        The softmax controller.
    theta : ndarray or None
        Its parameters (None: zero, the uniform policy).
    horizon : int
        T.
    convention : TimeConvention or str, optional
        A check only: it must agree with ``product.convention``.
    arithmetic : {"auto", "exact", "float"}, default "auto"
        ``"auto"`` adds the exact comparisons when the policy (every row of theta constant) and the model (its
        exact numbers ``product.exact``, or else its floats read as decimals) are rational; ``"exact"`` requires
        them; ``"float"`` skips them.
    formats : tuple of str, default ("prism", "drn")
        The export formats Storm reads.
    bounds : bool, default True
        Compute Storm's bounds and compare the engine's P(W_T = 1) with them.
    belief : bool, default True
        Run Storm's belief unfolding among the bounds.
    engine : str or EngineOptions, default "tree"
        The exact engine and its budgets, as for :func:`exact.engines.dispatch.evaluate` (default the tree
        engine, the enumeration oracle).

    Returns
    -------
    CrossCheck
        The engine's values, every comparison and whether all agree, and the bounds.

    Raises
    ------
    exact.errors.InvalidModel
        ``arithmetic="exact"`` with an input that is not rational (the message names the theta row or the model
        row), or an unknown ``arithmetic``.
    exact.errors.InvalidArgument
        A horizon, theta or convention the engines refuse.
    StormFailure
        Storm refused a model or a formula.

    Examples
    --------
    The paper's example at T = 2 under the uniform memoryless controller:

    >>> import exact
    >>> from model_export import crosscheck
    >>> problem = exact.load_example("uav-ground-robot")
    >>> check = crosscheck(problem.product, problem.controller(0), None, 2)
    >>> check.agrees, round(check.success_probability, 6), round(check.secret_probability, 6)
    (True, 0.166667, 0.5)
    >>> check.bounds.fully_observable, round(check.bounds.observation_based, 6)
    (Fraction(33, 50), 0.41)
    """
    convention = product_convention(product, convention)
    theta = controller.zero_parameters() if theta is None else controller.check_parameters(theta)
    policy, exact_product, skipped = exact_inputs(product, controller, theta, arithmetic=arithmetic)
    ev = evaluate(product, controller, theta, horizon, engine=engine)
    source = f"{as_engine_options(engine).engine} engine"
    engine_values: EngineValues = {
        "final": ("P(W_T=1)", ev.success_probability),
        "secret": ("P(Z_T=1)", ev.secret_probability),
    }
    dtmc = induced_dtmc(product, controller, theta, horizon)
    checks = [(quantity, source, value, dtmc.formula(label)) for label, (quantity, value) in engine_values.items()]
    checks += [
        (f"P(C={name})", source, value, dtmc.formula(f"class{c}"))  # a categorical secret's classes (none for a bit)
        for c, (name, value) in enumerate(zip(dtmc.class_names, ev.class_probabilities, strict=False))
    ]
    checks += [
        (engine_values[label][0], source, engine_values[label][1], dtmc.visit_formula(label))
        for label, mask in (("final", product.final), ("secret", product.secret))
        if is_absorbing(product, mask, controller.actions)
    ]
    comparisons = _storm_comparisons(dtmc, checks, formats, FLOAT_TOLERANCE)
    if exact_product is not None and policy is not None:
        comparisons += _exact_comparisons(
            exact_product, policy, horizon, engine_values, source, ev.class_probabilities, formats
        )
    found = None
    if bounds:
        found = storm_bounds(
            product if exact_product is None else exact_product,
            controller.actions,
            horizon,
            exact=exact_product is not None,
            belief=belief,
        )
        comparisons += _bound_comparisons(found, source, ev.success_probability)
    return CrossCheck(
        horizon=dtmc.horizon,
        convention=convention,
        success_probability=ev.success_probability,
        secret_probability=ev.secret_probability,
        dtmc_states=dtmc.n_states,
        comparisons=tuple(comparisons),
        exact=exact_product is not None,
        exact_skipped=skipped,
        bounds=found,
    )


def _exact_comparisons(
    exact_product: ProductPOMDP,
    policy: TabularController,
    horizon: int,
    engine_values: EngineValues,
    source: str,
    engine_classes: tuple[float, ...],
    formats: tuple[str, ...],
) -> list[Comparison]:
    """The exact forward pass over the rational DTMC against the engine's values (within :data:`FLOAT_TOLERANCE`;
    ``engine_classes`` = its P(C = c)), the rational engine and Storm's rational values (equal)."""
    exact_dtmc = induced_dtmc(exact_product, policy, None, horizon, exact=True)
    forward = dict(zip(("final", "secret"), forward_probabilities(exact_dtmc), strict=True))
    comparisons = []
    rational = None
    if exact_product.secret_classes.k == 2:  # the rational engine's entropy is the bit's (exact.engines.rational)
        result = evaluate_rational(exact_product, policy, horizon)
        rational = {"final": result.success_probability, "secret": result.secret_probability}
    for label, (quantity, value) in engine_values.items():
        comparisons.append(Comparison(quantity, "exact forward pass", forward[label], source, value))
        if rational is not None:
            comparisons.append(
                Comparison(
                    quantity, "exact forward pass", forward[label], "rational engine", rational[label], tolerance=0
                )
            )
    checks = [
        (engine_values[label][0], "exact forward pass", forward[label], exact_dtmc.formula(label)) for label in forward
    ]
    classes = tuple(f"class{c}" for c in range(len(exact_dtmc.class_names)))
    class_values = forward_probabilities(exact_dtmc, classes)
    for c, (name, value) in enumerate(zip(exact_dtmc.class_names, class_values, strict=True)):
        comparisons.append(Comparison(f"P(C={name})", "exact forward pass", value, source, engine_classes[c]))
        checks.append((f"P(C={name})", "exact forward pass", value, exact_dtmc.formula(f"class{c}")))
    return comparisons + _storm_comparisons(exact_dtmc, checks, formats, 0)


def _bound_comparisons(found: StormBounds, source: str, success: float) -> list[Comparison]:
    """P(W_T = 1) <= the observation-based optimum (when the unfolding completed) <= the fully observable one."""
    quantity, observable = "P(W_T=1) bound", "Storm fully observable MDP Pmax"
    tolerance = 0 if found.exact else BOUND_TOLERANCE
    comparisons = [Comparison(quantity, source, success, observable, found.fully_observable, "<=", tolerance)]
    if found.observation_based is not None:
        unfolding = "Storm belief unfolding Pmax"
        comparisons += [
            Comparison(quantity, source, success, unfolding, found.observation_based, "<=", BOUND_TOLERANCE),
            Comparison(
                quantity, unfolding, found.observation_based, observable, found.fully_observable, "<=", BOUND_TOLERANCE
            ),
        ]
    return comparisons
