"""Storm (stormpy 2.0) as the independent judge: build exported text, check a PCTL formula at the initial state.

Two steps, each testable alone: :func:`build_model` turns PRISM or DRN text into a :class:`StormModel` (float, or
exact with ``stormpy.Rational``), :meth:`StormModel.check` returns the value at its single initial state (a float,
or a :class:`fractions.Fraction` for exact models). PRISM must be parsed from a file, so the text goes through a
temporary one. Exact PRISM builds run Storm's exploration checks (they refuse a row that does not sum to 1 or an
update out of range; float builds with checks reject valid rows, docs/storm.md). Storm's log
goes to stdout and is silenced when this module is imported. Every Storm error is re-raised as
:class:`~model_export.errors.StormFailure` with Storm's message.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from fractions import Fraction
from typing import Protocol, SupportsFloat

import stormpy
import stormpy.pomdp

from .errors import ExportError, StormFailure
from .tables import Number

stormpy.developer.set_log_level(stormpy.developer.LogLevel.OFF)

#: The formats :func:`build_model` reads.
FORMATS = ("prism", "drn")
_STORM_ERRORS = (RuntimeError, stormpy.exceptions.StormError)


class SparseModel(Protocol):
    """What this module reads of a model Storm built (``stormpy.SparseDtmc``, ``SparsePomdp``, their exact twins)."""

    @property
    def nr_states(self) -> int: ...

    @property
    def initial_states(self) -> Iterable[int]: ...


@dataclass(frozen=True, eq=False)
class StormModel:
    """A model built by Storm from exported text, ready to check formulas at its initial state.

    The value of a PCTL formula phi is Storm's P(phi) at the single initial state, in floats or (``exact``) in
    Storm's rationals, returned as a Fraction. Built by :func:`build_model`.

    Attributes
    ----------
    model : SparseModel
        Storm's sparse model (a DTMC or a POMDP).
    program : stormpy.PrismProgram or None
        The parsed PRISM program, needed to parse formulas over its labels; None for DRN.
    exact : bool
        Whether the model holds rationals.

    Examples
    --------
    The drift model of the test kit, uniform policy, T = 2: P(W_2 = 1) = P(v_2 = B) = (1 - 1/4) / 2 = 3/8:

    >>> import exact
    >>> from exact.model.controllers import last_observations_controller
    >>> from exact.model.tabular import TabularController
    >>> from exact.testing.models import drift_product
    >>> from model_export import build_model, dtmc_prism, induced_dtmc
    >>> product = exact.decimal_product(drift_product())
    >>> controller = last_observations_controller(product.observations, product.actions, 0)
    >>> dtmc = induced_dtmc(product, TabularController.uniform(controller), None, 2, exact=True)
    >>> model = build_model(dtmc_prism(dtmc), "prism", exact=True)
    >>> model.n_states, model.check(dtmc.formula("final"))
    (7, Fraction(3, 8))
    """

    model: SparseModel
    program: object | None
    exact: bool

    @property
    def n_states(self) -> int:
        """The number of states Storm built."""
        return self.model.nr_states

    def _property(self, formula: str) -> object:
        if self.program is None:
            return stormpy.parse_property(formula)
        return stormpy.parse_properties(formula, self.program)[0]

    def _value(self, value: SupportsFloat) -> Number:
        """Storm's number as ours: an exact model's ``stormpy.Rational`` by its text ``n/d``, else a float."""
        return Fraction(str(value)) if self.exact else float(value)

    def check(self, formula: str, *, force_fully_observable: bool = False) -> Number:
        """The value of ``formula`` at the initial state; ``force_fully_observable`` checks a POMDP as its MDP.

        Raises :class:`~model_export.errors.StormFailure` with Storm's message when Storm refuses the formula.
        """
        try:
            result = stormpy.model_checking(
                self.model,
                self._property(formula),
                only_initial_states=True,
                force_fully_observable=force_fully_observable,
            )
            return self._value(result.get_value(self._initial_state()))
        except _STORM_ERRORS as err:
            raise StormFailure(f"Storm could not check {formula}: {err}") from err

    def belief_unfolding(self, formula: str, *, max_exploration_time: int | None = None) -> tuple[Number, bool, int]:
        """Storm's belief unfolding of a POMDP for an unbounded ``Pmax`` formula: (value, whether the exploration
        completed, number of belief MDP states). A completed unfolding is the optimum over observation-based policies;
        an incomplete one only a lower bound of it."""
        try:
            result = stormpy.pomdp.verify_with_belief_unfolding(
                self.model, self._property(formula), max_exploration_time=max_exploration_time
            )
        except _STORM_ERRORS as err:
            raise StormFailure(f"Storm's belief unfolding failed on {formula}: {err}") from err
        return self._value(result.value), bool(result.completed_exploration), int(result.statistics.belief_mdp_states)

    def belief_discretization(self, formula: str, *, resolution: int) -> tuple[Number, bool, int]:
        """Storm's belief discretization (Freudenthal triangulation at ``resolution``) of a POMDP for an unbounded
        ``Pmax`` formula: (value, whether the exploration of the discretized MDP completed, its number of states).
        The value is an upper bound of the optimum over observation-based policies."""
        try:
            result = stormpy.pomdp.verify_with_belief_discretization(self.model, self._property(formula), resolution)
        except _STORM_ERRORS as err:
            raise StormFailure(f"Storm's belief discretization failed on {formula}: {err}") from err
        return self._value(result.value), bool(result.completed_exploration), int(result.statistics.belief_mdp_states)

    def _initial_state(self) -> int:
        initial = list(self.model.initial_states)
        if len(initial) != 1:
            raise StormFailure(f"the model has {len(initial)} initial states; the exports have exactly one")
        return initial[0]


def _temporary(text: str, suffix: str) -> str:
    with tempfile.NamedTemporaryFile("w", suffix=suffix, delete=False, encoding="utf-8") as f:
        f.write(text)
    return f.name


def build_model(text: str, model_format: str, *, exact: bool, pomdp: bool = False) -> StormModel:
    """Storm's model of exported PRISM or DRN ``text``, all labels kept.

    The text is parsed and built by Storm as written (exact builds with ``stormpy.Rational`` numbers, PRISM ones
    with Storm's exploration checks, which refuse a row that does not sum to 1); no number is repaired.

    Parameters
    ----------
    text : str
        A PRISM program or a DRN file (:func:`~model_export.dtmc_prism`, :func:`~model_export.pomdp_drn`, ...).
    model_format : {"prism", "drn"}
        The format of ``text``.
    exact : bool
        Build with rationals (the values are then Fractions).
    pomdp : bool, default False
        Keep the choice labels Storm's POMDP analyses need.

    Returns
    -------
    StormModel
        The built model.

    Raises
    ------
    ExportError
        An unknown ``model_format``.
    StormFailure
        Storm refused the text; the message carries Storm's.

    Examples
    --------
    >>> from exact.model.controllers import last_observations_controller
    >>> from exact.testing.models import drift_product
    >>> from model_export import build_model, dtmc_drn, induced_dtmc
    >>> product = drift_product()
    >>> controller = last_observations_controller(product.observations, product.actions, 0)
    >>> dtmc = induced_dtmc(product, controller, controller.zero_parameters(), 2)
    >>> model = build_model(dtmc_drn(dtmc), "drn", exact=False)
    >>> model.n_states == dtmc.n_states, round(model.check(dtmc.formula("final")), 6)
    (True, 0.375)
    >>> build_model("dtmc garbage", "prism", exact=False)
    Traceback (most recent call last):
    ...
    model_export.errors.StormFailure: Storm could not build the PRISM model: ...
    """
    if model_format not in FORMATS:
        raise ExportError(f"unknown model format {model_format!r} (known: {', '.join(FORMATS)})")
    value_type = stormpy.Rational if exact else float
    path = _temporary(text, f".{model_format}")
    try:
        if model_format == "drn":
            options = stormpy.io.DirectEncodingParserOptions()
            options.build_choice_labeling = pomdp
            return StormModel(stormpy.build_model_from_drn[value_type](path, options=options), None, exact)
        program = stormpy.parse_prism_program(path)
        options = stormpy.BuilderOptions()
        options.set_build_all_labels()
        if pomdp:
            options.set_build_choice_labels()
        if exact:
            options.set_exploration_checks(True)
        return StormModel(stormpy.build_model[value_type](program, options=options), program, exact)
    except _STORM_ERRORS as err:
        raise StormFailure(f"Storm could not build the {model_format.upper()} model: {err}") from err
    finally:
        os.unlink(path)
