"""Storm's verdict on our probabilities: P(W_T = 1) and P(Z_T = 1) of a controller, and bounds on P(W_T = 1).

:func:`crosscheck` makes these comparisons (each a :class:`Comparison`; all must hold for ``CrossCheck.agrees``):

1. float: the exact engine's P(W_T = 1) and P(Z_T = 1) (:func:`exact.engines.dispatch.evaluate`, the tree engine by
   default) against Storm's ``P=? [F<=D ("read" & "final")]`` and ``... "secret"`` on the float induced DTMC
   (:mod:`model_export.chain`), within :data:`FLOAT_TOLERANCE`, for each export format; Storm's state count
   against the chain's;
2. exact, when the policy and the model are rational (:mod:`model_export.tables`): the exact forward pass over the
   rational DTMC against Storm's rational value, equal to the last digit, for each format; against the rational
   engine (:func:`exact.engines.rational.evaluate_rational`, a second exact algorithm), equal too; and against the float
   engine, within :data:`FLOAT_TOLERANCE`;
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

from exact.engines.dispatch import evaluate
from exact.engines.options import EngineOptions, as_engine_options
from exact.engines.rational import evaluate_rational
from exact.errors import InvalidModel
from exact.model.controllers import SoftmaxController, TabularController
from exact.model.product import ProductPOMDP, decimal_product
from exact.model.time import TimeConvention, product_convention

from .bounds import StormBounds, storm_bounds
from .chain import forward_probabilities, induced_dtmc, is_absorbing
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


@dataclass(frozen=True)
class Comparison:
    """``ours`` (computed by ``source``) against ``judge`` (computed by ``judge_source``): ``relation`` '==' holds when
    they differ by at most ``tolerance`` (0: identical Fractions), '<=' when ``ours <= judge + tolerance``."""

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
        if self.relation == "<=":
            return self.difference >= -self.tolerance
        return abs(self.difference) <= self.tolerance

    def to_dict(self) -> dict:
        out = {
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
    """The outcome of :func:`crosscheck`: the engine's ``success_probability`` = P(W_T = 1) and
    ``secret_probability`` = P(Z_T = 1), the ``comparisons``, the induced chain's size ``dtmc_states``, ``exact``
    (whether the exact comparisons ran; ``exact_skipped`` says why not) and the ``bounds`` (None when not asked)."""

    horizon: int
    convention: TimeConvention
    success_probability: float
    secret_probability: float
    dtmc_states: int
    comparisons: tuple
    exact: bool
    exact_skipped: str | None
    bounds: StormBounds | None

    @property
    def agrees(self) -> bool:
        return all(c.agrees for c in self.comparisons)

    def to_dict(self) -> dict:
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


def _storm_comparisons(dtmc, checks: list, formats, tolerance: float) -> list[Comparison]:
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
    theta: np.ndarray | None = None,
    *,
    arithmetic: str = "auto",
) -> tuple:
    """``(policy, exact_product, skipped)`` for exact arithmetic: the softmax at ``theta`` as exact fractions
    (:meth:`~exact.model.controllers.TabularController.from_softmax`; None without a controller) and the product with exact
    numbers (its own ``exact``, else its floats read as decimals, :func:`~exact.model.product.decimal_product`); or
    ``(None, None, reason)`` when
    ``arithmetic`` is 'float', or is 'auto' and an input is not rational, which 'exact' refuses instead (the error
    names the theta row or the model row)."""
    if arithmetic not in ARITHMETICS:
        raise InvalidModel(f"unknown arithmetic {arithmetic!r} (known: {', '.join(ARITHMETICS)})")
    if arithmetic == "float":
        return None, None, "float arithmetic was asked for"
    if controller is not None:
        theta = controller.check_parameters(controller.zero_parameters() if theta is None else theta)
    try:  # theta and the product are valid: what can fail here is rationality (a theta row, a model row)
        policy = None if controller is None else TabularController.from_softmax(controller, theta)
        return policy, decimal_product(product), None
    except InvalidModel as err:
        if arithmetic == "exact":
            raise
        return None, None, str(err)


def crosscheck(
    product: ProductPOMDP,
    controller: SoftmaxController,
    theta: np.ndarray | None,
    horizon: int,
    *,
    convention: TimeConvention | str | None = None,
    arithmetic: str = "auto",
    formats: tuple[str, ...] = FORMATS,
    bounds: bool = True,
    belief: bool = True,
    engine: str | EngineOptions = "tree",
) -> CrossCheck:
    """Run the comparisons of the module docstring for the softmax controller at ``theta`` (None = 0).

    ``arithmetic``: 'auto' adds the exact comparisons when the policy (every row of theta constant) and the model
    (its exact numbers ``product.exact``, or else its floats read as decimals) are rational; 'exact' requires
    them (raises :class:`~exact.errors.InvalidModel` naming what is not); 'float' skips them. ``bounds`` /
    ``belief``: compute the Storm bounds / the belief unfolding among them. ``engine`` chooses the exact engine and its budgets
    (a name or an :class:`~exact.engines.options.EngineOptions`, as for :func:`exact.engines.dispatch.evaluate`;
    default 'tree', the enumeration oracle).
    """
    convention = product_convention(product, convention)
    theta = controller.zero_parameters() if theta is None else controller.check_parameters(theta)
    policy, exact_product, skipped = exact_inputs(product, controller, theta, arithmetic=arithmetic)
    ev = evaluate(product, controller, theta, horizon, engine=engine)
    source = f"{as_engine_options(engine).engine} engine"
    engine_values = {"final": ("P(W_T=1)", ev.success_probability), "secret": ("P(Z_T=1)", ev.secret_probability)}
    dtmc = induced_dtmc(product, controller, theta, horizon)
    checks = [(quantity, source, value, dtmc.formula(label)) for label, (quantity, value) in engine_values.items()]
    checks += [
        (f"P(C={name})", source, value, dtmc.formula(f"class{c}"))  # a categorical secret's classes
        for c, (name, value) in enumerate(zip(dtmc.class_names, ev.class_probabilities))
    ]
    checks += [
        (engine_values[label][0], source, engine_values[label][1], dtmc.visit_formula(label))
        for label, mask in (("final", product.final), ("secret", product.secret))
        if is_absorbing(product, mask, controller.actions)
    ]
    comparisons = _storm_comparisons(dtmc, checks, formats, FLOAT_TOLERANCE)

    if exact_product is not None:
        exact_dtmc = induced_dtmc(exact_product, policy, None, horizon, exact=True)
        forward = dict(zip(("final", "secret"), forward_probabilities(exact_dtmc)))
        rational = None
        if product.secret_classes.k == 2:  # the rational engine's entropy is the bit's (exact.engines.rational)
            rational = evaluate_rational(exact_product, policy, horizon)
            rational = {"final": rational.success_probability, "secret": rational.secret_probability}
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
        for c, (name, value) in enumerate(zip(exact_dtmc.class_names, forward_probabilities(exact_dtmc, classes))):
            comparisons.append(
                Comparison(f"P(C={name})", "exact forward pass", value, source, ev.class_probabilities[c])
            )
            checks.append((f"P(C={name})", "exact forward pass", value, exact_dtmc.formula(f"class{c}")))
        comparisons += _storm_comparisons(exact_dtmc, checks, formats, 0)

    found = None
    if bounds:
        found = storm_bounds(
            product if exact_product is None else exact_product,
            controller.actions,
            horizon,
            exact=exact_product is not None,
            belief=belief,
        )
        tolerance = 0 if found.exact else BOUND_TOLERANCE
        comparisons.append(
            Comparison(
                "P(W_T=1) bound",
                source,
                ev.success_probability,
                "Storm fully observable MDP Pmax",
                found.fully_observable,
                "<=",
                tolerance,
            )
        )
        if found.observation_based is not None:
            comparisons.append(
                Comparison(
                    "P(W_T=1) bound",
                    source,
                    ev.success_probability,
                    "Storm belief unfolding Pmax",
                    found.observation_based,
                    "<=",
                    BOUND_TOLERANCE,
                )
            )
            comparisons.append(
                Comparison(
                    "P(W_T=1) bound",
                    "Storm belief unfolding Pmax",
                    found.observation_based,
                    "Storm fully observable MDP Pmax",
                    found.fully_observable,
                    "<=",
                    BOUND_TOLERANCE,
                )
            )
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
