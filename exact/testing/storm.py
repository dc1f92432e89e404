"""Storm as a judge: P(F<=T goal) on the DTMC a memoryless choice induces on Storm's own model of a PRISM (or
DRN) file, built with stormpy (the import tests), and Storm against the exact engine on a problem.

- :data:`MAZE`, :data:`GRID`, :data:`CONCISE`: PRISM POMDPs shipped with stormpy; :data:`GOAL` their goal labels;
- :func:`storm_value`, :func:`uniform_choice`;
- :func:`assert_storm_agrees`: Storm against the exact engine on the DTMC a controller induces on a problem
  (:func:`model_export.crosscheck`).
"""

from __future__ import annotations

from collections.abc import Callable
from fractions import Fraction
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import stormpy
import stormpy.examples.files as storm_files
from numpy.typing import ArrayLike
from stormpy import datastructures as D
from stormpy import models as M

from ..engines.options import EngineOptions

POMDPS = Path(storm_files.prism_pomdp_maze).parent
MAZE, GRID, CONCISE = str(POMDPS / "maze_2.prism"), str(POMDPS / "3x3grid.prism"), str(POMDPS / "maze-concise.prism")
GOAL = {MAZE: {}, GRID: {}, CONCISE: {"goal": "goal"}}  # maze-concise has goal as a formula, not a label
#: A memoryless choice: ``choose(model, state, choice labels) -> {choice: weight}`` on Storm's model.
Choice = Callable[[Any, int, list[list[str]]], dict[int, Any]]

if TYPE_CHECKING:
    from model_export.checks import CrossCheck

    from ..model.controllers import SoftmaxController
    from ..model.problem import Problem


def storm_value(path: str, horizon: int, choose: Choice, *, exact: bool) -> Fraction | float:
    """Storm's P(F<=T goal) on the DTMC induced by ``choose(model, state, choice labels) -> {choice: weight}``,
    built from Storm's model of the PRISM file at ``path``."""
    value_type = stormpy.Rational if exact else float
    if path.endswith(".drn"):
        options = stormpy.io.DirectEncodingParserOptions()
        options.build_choice_labeling = True
        model = stormpy.build_model_from_drn[value_type](path, options=options)
        prop = stormpy.parse_property(f'P=? [F<={horizon} "goal"]')
    else:
        program = stormpy.parse_prism_program(path)
        goal = GOAL[path].get("goal", '"goal"')
        prop = stormpy.parse_properties(f"P=? [F<={horizon} {goal}]", program)[0]
        options = stormpy.BuilderOptions([prop])
        options.set_build_all_labels()
        options.set_build_choice_labels()
        options.set_build_observation_valuations()
        model = stormpy.build_model[value_type](program, options=options)
    matrix = model.transition_matrix
    n = model.nr_states
    builder = D.SparseMatrixBuilder[value_type](rows=n, columns=n, entries=0, force_dimensions=False)
    for s in range(n):
        start, end = matrix.get_row_group_start(s), matrix.get_row_group_end(s)
        names = [sorted(model.choice_labeling.get_labels_of_choice(r)) for r in range(start, end)]
        row: dict[int, Any] = {}
        for local, weight in choose(model, s, names).items():
            for e in matrix.get_row(start + local):
                row[e.column] = row.get(e.column, 0) + weight * e.value
        for column in sorted(row):
            builder.add_next_value(s, column, row[column])
    dtmc = M.SparseDtmc[value_type](
        M.SparseModelComponents[value_type](transition_matrix=builder.build(), state_labeling=model.labeling)
    )
    result = stormpy.model_checking(dtmc, prop)
    value = result.get_value(model.initial_states[0])
    return Fraction(str(value)) if exact else value


def uniform_choice(model: Any, s: int, names: list[list[str]]) -> dict[int, Any]:
    """The uniform choice among the choices of state ``s`` (Storm rationals on an exact model)."""
    k = len(names)
    return {i: (stormpy.Rational(Fraction(1, k)) if model.is_exact else 1 / k) for i in range(k)}


def assert_storm_agrees(
    problem: Problem,
    controller: SoftmaxController | None = None,
    theta: ArrayLike | None = None,
    horizon: int | None = None,
    *,
    arithmetic: str = "auto",
    formats: tuple[str, ...] = ("prism", "drn"),
    engine: str | EngineOptions = "tree",
) -> CrossCheck:
    """Raise AssertionError unless Storm, on the DTMC the controller induces, agrees with the exact engine.

    :func:`model_export.crosscheck` exports the induced chain on (memory, product state) pairs as PRISM and DRN,
    has stormpy build and check each, and compares Storm's P(F<=D ("read" & "final")), P(... "secret") and
    P(C = c) with the engine's P(W_T = 1), P(Z_T = 1) and class probabilities: within 1e-12 in floats, and equal
    to the last digit in exact arithmetic when the model and the policy are rational (``arithmetic="auto"``;
    ``"exact"`` requires it, ``"float"`` skips it). Storm checks probabilities; the entropy is not a Storm
    property, so H(C | Y) is checked by the engines' own oracles.

    Parameters
    ----------
    problem : Problem
        The problem (e.g. of :func:`exact.testing.from_arrays`, or a drawn
        :func:`~exact.testing.strategies.problems`).
    controller : SoftmaxController, optional
        Default ``problem.controller()``.
    theta : array_like, optional
        Default 0 (uniform).
    horizon : int, optional
        Default ``problem.horizon``.
    arithmetic : {"auto", "exact", "float"}
        Whether to add the exact comparisons.
    formats : tuple of str
        The export formats Storm reads, ``"prism"`` and/or ``"drn"``.
    engine : str or EngineOptions
        The exact engine and its budgets, as for :func:`exact.evaluate` (default the tree engine).

    Returns
    -------
    model_export.checks.CrossCheck
        Every comparison, for a report.

    Raises
    ------
    AssertionError
        Naming each comparison that does not hold.

    Examples
    --------
    >>> from exact import load_example
    >>> check = assert_storm_agrees(load_example("type-inference"))
    >>> check.agrees, check.exact
    (True, True)
    """
    from model_export import crosscheck  # the exporters sit beside exact; only this judge needs them

    chosen = problem.controller() if controller is None else controller
    horizon = problem.horizon if horizon is None else horizon
    result = crosscheck(
        problem.product,
        chosen,
        None if theta is None else np.asarray(theta, dtype=float),
        horizon,
        arithmetic=arithmetic,
        formats=formats,
        bounds=False,
        engine=engine,
    )
    failed = [c for c in result.comparisons if not c.agrees]
    if failed:
        lines = "; ".join(
            f"{c.quantity}: {c.source} {float(c.ours):.15g} vs {c.judge_source} {float(c.judge):.15g}" for c in failed
        )
        raise AssertionError(f"Storm disagrees with the exact engine on {problem.name!r} at T = {horizon}: {lines}")
    return result
