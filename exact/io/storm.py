"""PRISM and DRN POMDPs through stormpy: :func:`from_prism`, :func:`from_drn` (and :func:`from_jani`, which can only
refuse: Storm 2.0 cannot build a POMDP from JANI, docs/real-models.md).

The model is built by Storm (exact arithmetic: ``build_model[stormpy.Rational]``, so PRISM's ``0.1`` is 1/10) with
choice labels, state valuations and observation valuations, and read into an
:class:`~exact.io.arrival.ArrivalPOMDP`:

- states are named from their valuations (``s=3,o=2``; DRN: the state number), observations from the observation
  valuations (``o=2``; by number for DRN, and where Storm's valuations do not tell observations apart, as it does
  for boolean ``observable "name" = ...`` declarations), actions from choice labels; a choice without a label is named
  by its index within its state, ``#0``, ``#1``, ...;
- the PRISM labels become propositions (except Storm's ``init``); ``labels={"name": "EXPR"}`` adds a proposition
  for a PRISM expression over the state variables, evaluated by Storm (the expression is the atom of a property
  ``P=? [X (EXPR)]`` the model is built for, so Storm labels the states where it holds; ``X`` because for ``F``
  Storm's builder would make those states terminal);
- per-observation action sets: the states with one observation must offer the same set of action labels (Storm
  requires it too); it becomes the model's ``available`` (:func:`exact.model.memory.availability_mask`);
- deadlock states (Storm's ``deadlock`` label, where Storm added a self-loop) become absorbing under every action of
  their observation, with one warning;
- reward models are not used (a warning says so when the model has some);
- Storm's timing: the agent sees the observation of the state it has *entered* before it acts, and the initial
  state's observation before its first action. The lookahead construction of :mod:`exact.io.arrival` with
  O(o | s', a) = 1[o = obs(s')] reproduces it exactly, and the initial observation becomes the controller's
  initial memory (:attr:`exact.model.problem.Problem.initial_observation`). A Storm policy that reads the current
  observation is our last-K controller with K = 1 (K = 0 is blind, and refused when no action is available after
  every observation); under the transition-last convention horizon T is Storm's ``F<=T``.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from fractions import Fraction
from pathlib import Path
from typing import Any, TypeVar

from ..errors import InvalidModelFile
from ..model.problem import Problem
from .arrival import ArrivalPOMDP, arrival_problem

#: What stormpy gives: the module, its programs and models (stormpy ships no type information).
StormObject = Any
T = TypeVar("T")

#: Storm's own labels that do not become propositions.
STORM_LABELS = ("init",)


def _stormpy() -> StormObject:
    import stormpy
    import stormpy.pomdp  # noqa: F401  (registers the POMDP model types)

    stormpy.developer.set_log_level(stormpy.developer.LogLevel.OFF)  # Storm logs to stdout; errors still raise
    return stormpy


def from_prism(
    path: str | Path,
    *,
    task: str,
    secret: str | None = None,
    constants: Mapping[str, object] | str | None = None,
    labels: Mapping[str, str] | None = None,
    horizon: int = 5,
    memory: int = 1,
) -> Problem:
    """Read a PRISM POMDP through stormpy into a :class:`~exact.model.problem.Problem`.

    Storm builds the model exactly (PRISM's ``0.1`` is 1/10); its emission on arrival, O(o | s', a) =
    1[o = obs(s')], becomes our emission on departure by the lookahead construction of :mod:`exact.io.arrival`,
    under the transition-last convention (horizon T is Storm's ``F<=T``). States are named by their valuations,
    actions by their choice labels, and the initial state's observation is the controller's initial memory.

    Parameters
    ----------
    path : str or pathlib.Path
        The PRISM program, of model type ``pomdp``.
    task, secret : str
        LTLf formulas over the propositions (the PRISM labels and ``labels``): W_T and Z_T.
    constants : mapping or str, optional
        Values of the program's undefined constants, ``{"N": 3}`` (Fractions allowed) or ``"N=3,p=0.5"``.
    labels : mapping, optional
        More propositions, ``{"name": "PRISM expression over the state variables"}``.
    horizon, memory : int
        The problem's default horizon T and controller memory K.

    Returns
    -------
    Problem
        The product of the converted model and the DFA of ``task`` and ``secret``, with exact numbers.

    Raises
    ------
    InvalidModelFile
        Naming the problem: a parse error, undefined constants, another model type, states of one observation that
        offer different actions.

    Examples
    --------
    A coin flipped once; both sides look the same:

    >>> import pathlib, tempfile
    >>> from exact import evaluate, from_prism
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "coin.prism"
    >>> _ = path.write_text('''pomdp
    ... observables seen endobservables
    ... module coin
    ...   s : [0..2] init 0;
    ...   seen : [0..1] init 0;
    ...   [flip] s=0 -> 1/2 : (s'=1) & (seen'=1) + 1/2 : (s'=2) & (seen'=1);
    ...   [stay] s>0 -> true;
    ... endmodule
    ... label "heads" = s=1;
    ... label "tails" = s=2;
    ... ''')
    >>> problem = from_prism(path, task="F (heads | tails)", secret="F heads", horizon=2)
    >>> problem.model.states, problem.model.actions
    (('s=0,seen=0', 's=1,seen=1', 's=2,seen=1'), ('flip', 'stay'))
    >>> controller = problem.controller(1)
    >>> ev = evaluate(problem.product, controller, controller.zero_parameters(), 2)
    >>> print(f"P = {ev.success_probability:.6f}, H = {ev.entropy_bits:.6f} bits")
    P = 1.000000, H = 1.000000 bits
    """
    stormpy = _stormpy()
    path = Path(path)
    program = _storm_call(path, "cannot parse the PRISM program", stormpy.parse_prism_program, str(path))
    if program.model_type != stormpy.io.PrismModelType.POMDP:
        raise InvalidModelFile(f"{path}: the program is a {program.model_type.name}, not a POMDP")
    if program.reward_models:
        names = ", ".join(repr(r.name) if r.name else "(unnamed)" for r in program.reward_models)
        warnings.warn(f"{path}: reward model {names} is not used (rewards play no part here)", stacklevel=2)
    return _prism_problem(stormpy, path, program, constants, labels, task, secret, horizon, memory)


#: The model types Storm 2.0's JANI parser accepts (storm/storage/jani/ModelType.cpp, ``getModelType``): no POMDP.
STORM_JANI_TYPES = ("lts", "dtmc", "ctmc", "mdp", "ctmdp", "ma", "ta", "pta", "sta", "ha", "pha", "sha")


def from_jani(path: str | Path) -> Problem:
    """JANI through stormpy: refused, because Storm 2.0 cannot build a POMDP from JANI (docs/real-models.md, "JANI").
    Its JANI model types (:data:`STORM_JANI_TYPES`) have no POMDP: a file of type ``"pomdp"`` stops its parser
    (``InvalidJaniException: Model type pomdp not recognized``), Storm's own conversion of a PRISM POMDP writes type
    ``"undefined"`` (refused the same way), and building that converted model in memory fails
    (``WrongFormatException: Invalid model type``). The file is parsed, so a syntax error is reported as such; a
    parsed model is refused naming its type. Raises :class:`~exact.errors.InvalidModelFile`."""
    stormpy = _stormpy()
    from stormpy.exceptions import StormError

    path = Path(path)
    try:
        model, _ = stormpy.parse_jani_model(str(path))
    except (RuntimeError, OSError, StormError) as err:
        if "Model type" in str(err) and "not recognized" in str(err):
            raise InvalidModelFile(
                f"{path}: Storm cannot read a JANI POMDP: its JANI parser knows the model types "
                f"{', '.join(STORM_JANI_TYPES)} only, and stops with: {str(err).rstrip('.')}; write the model in "
                f"PRISM or DRN (from_prism, from_drn)"
            ) from err
        raise InvalidModelFile(f"{path}: cannot parse the JANI model: {err}") from err
    raise InvalidModelFile(
        f"{path}: the model is a {model.model_type.name}, not a POMDP (Storm's JANI support has "
        f"no POMDP type; write the model in PRISM or DRN)"
    )


def from_drn(
    path: str | Path,
    *,
    task: str,
    secret: str | None = None,
    horizon: int = 5,
    memory: int = 1,
) -> Problem:
    """Read a POMDP in Storm's explicit DRN format into a :class:`~exact.model.problem.Problem`.

    States and observations are named by their numbers and the DRN labels are the propositions; the conversion is
    that of :func:`from_prism`. Probabilities are read exactly from their decimals; when a row does not then sum
    to exactly 1 (e.g. 13 x 0.07692307692), it is normalised for the float model and rational mode is refused,
    naming the row.

    Parameters
    ----------
    path : str or pathlib.Path
        The DRN file (``@type: POMDP``).
    task, secret : str
        LTLf formulas over the DRN labels: W_T and Z_T.
    horizon, memory : int
        The problem's default horizon T and controller memory K.

    Returns
    -------
    Problem
        The product of the converted model and the DFA of ``task`` and ``secret``.

    Raises
    ------
    InvalidModelFile
        When Storm cannot read the file, or it is no POMDP, or states of one observation offer different actions.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from exact import evaluate, from_drn
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "coin.drn"
    >>> _ = path.write_text('''@type: POMDP
    ... @value_type: rational
    ... @nr_states
    ... 3
    ... @nr_choices
    ... 3
    ... @model
    ... state 0 {0} init
    ...     action flip
    ...         1 : 1/2
    ...         2 : 1/2
    ... state 1 {1} heads
    ...     action stay
    ...         1 : 1
    ... state 2 {1} tails
    ...     action stay
    ...         2 : 1
    ... ''')
    >>> problem = from_drn(path, task="F (heads | tails)", secret="F heads", horizon=2)
    >>> problem.model.states, problem.model.observations
    (('0', '1', '2'), ('0', '1'))
    >>> controller = problem.controller(1)
    >>> ev = evaluate(problem.product, controller, controller.zero_parameters(), 2)
    >>> print(f"P = {ev.success_probability:.6f}, H = {ev.entropy_bits:.6f} bits")
    P = 1.000000, H = 1.000000 bits
    """
    stormpy = _stormpy()
    path = Path(path)
    options = stormpy.io.DirectEncodingParserOptions()
    options.build_choice_labeling = True
    model = _storm_call(
        path, "cannot read the DRN file", stormpy.build_model_from_drn[stormpy.Rational], str(path), options=options
    )
    arrival = storm_arrival(model, source=str(path))
    return arrival_problem(
        arrival,
        name=path.stem,
        task=task,
        secret=secret,
        horizon=horizon,
        memory=memory,
        description=f"{path.name} (Storm DRN)",
    )


def _storm_call(path: Path, what: str, function: Callable[..., T], *args: object, **kwargs: object) -> T:
    from stormpy.exceptions import StormError

    try:
        return function(*args, **kwargs)
    except (RuntimeError, OSError, StormError) as err:
        raise InvalidModelFile(f"{path}: {what}: {err}") from err


def _prism_problem(
    stormpy: StormObject,
    path: Path,
    program: StormObject,
    constants: Mapping[str, object] | str | None,
    labels: Mapping[str, str] | None,
    task: str,
    secret: str | None,
    horizon: int,
    memory: int,
) -> Problem:
    """Instantiate constants, build (exactly, with the label expressions), convert."""
    if constants:
        given = (
            constants
            if isinstance(constants, str)
            else {k: stormpy.Rational(v) if isinstance(v, Fraction) else v for k, v in constants.items()}
        )
        program, _ = _storm_call(path, "cannot define the constants", stormpy.instantiate_constants, program, given)
    undefined = [c.name for c in program.get_undefined_constants()]
    if undefined:
        raise InvalidModelFile(
            f"{path}: undefined constant{'s' if len(undefined) > 1 else ''} "
            f"{', '.join(undefined)}: give {'them' if len(undefined) > 1 else 'it'} a value "
            f"(constants={{{undefined[0]!r}: ...}})"
        )
    labels = dict(labels or {})
    formulas, atoms = [], {}
    for name, expression in labels.items():
        # built for X, not F: for F (and U) Storm's builder makes the states satisfying the atom terminal; the F
        # form only names the label (Storm names it after the atom, e.g. "(s = 3)")
        built, named = (
            _storm_call(
                path,
                f"label {name!r}: cannot parse the expression {expression!r}",
                stormpy.parse_properties,
                f"P=? [{op} ({expression})]",
                program,
            )[0]
            for op in ("X", "F")
        )
        formulas.append(built.get_raw_formula())
        atoms[name] = str(named.get_raw_formula().subformula.subformula)
    options = stormpy.BuilderOptions(formulas) if formulas else stormpy.BuilderOptions()
    options.set_build_all_labels()
    options.set_build_state_valuations()
    options.set_build_choice_labels()
    options.set_build_observation_valuations()
    model = _storm_call(path, "cannot build the model", stormpy.build_model[stormpy.Rational], program, options=options)
    arrival = storm_arrival(model, source=str(path), expressions=atoms)
    return arrival_problem(
        arrival,
        name=path.stem,
        task=task,
        secret=secret,
        horizon=horizon,
        memory=memory,
        description=f"{path.name} (Storm, exact build)",
    )


def _valuation(valuations: StormObject, entity: int) -> str:
    """``[s=3\t& o=2]`` -> ``s=3,o=2``."""
    return valuations.to_string(entity).strip("[]").replace("\t& ", ",").replace("\t", "")


def storm_arrival(
    model: StormObject, *, source: str = "<storm model>", expressions: Mapping[str, str] | None = None
) -> ArrivalPOMDP:
    """A built stormpy POMDP (exact or float) as an :class:`ArrivalPOMDP` (module docstring); ``expressions`` maps
    extra proposition names to the Storm labels of their expressions."""
    if not model.is_partially_observable:
        raise InvalidModelFile(f"{source}: the model is a {model.model_type.name}, not a POMDP")
    if len(model.initial_states) != 1:
        raise InvalidModelFile(
            f"{source}: the model has {len(model.initial_states)} initial states; Storm's POMDP "
            "semantics needs exactly one"
        )
    n = model.nr_states
    states, obs_of, obs_names = _names(model)
    storm_labels = model.labeling.get_labels()
    deadlocks = set(model.labeling.get_states("deadlock")) if "deadlock" in storm_labels else set()
    rows, available, actions = _choices(model, states, obs_of, obs_names, deadlocks, source)
    for s in deadlocks:
        rows[s] = {a: {states[s]: Fraction(1)} for a in actions}
    if deadlocks:
        warnings.warn(
            f"{source}: {len(deadlocks)} deadlock state(s) (first: {states[min(deadlocks)]!r}) made "
            f"absorbing: every action stays",
            stacklevel=3,
        )
    transition = {a: {states[s]: rows[s][a] for s in range(n) if a in rows[s]} for a in actions}
    observation = {a: {states[s]: {obs_names[obs_of[s]]: Fraction(1)} for s in range(n)} for a in actions}
    expressions = dict(expressions or {})
    own = [p for p in sorted(storm_labels) if p not in STORM_LABELS and p not in expressions.values()]
    propositions = tuple(own) + tuple(expressions)
    holds = {p: set(model.labeling.get_states(p)) for p in own}
    holds.update({name: set(model.labeling.get_states(label)) for name, label in expressions.items()})
    labels = {states[s]: frozenset(p for p in propositions if s in holds[p]) for s in range(n)}
    s0 = model.initial_states[0]
    return ArrivalPOMDP(
        states=tuple(states),
        actions=tuple(actions),
        observations=tuple(obs_names),
        transition=transition,
        observation=observation,
        initial={states[s0]: Fraction(1)},
        propositions=propositions,
        labels=labels,
        available={obs_names[o]: tuple(names) for o, (names, _) in available.items()},
        initial_observation=obs_names[obs_of[s0]],
    )


def _names(model: StormObject) -> tuple[list[str], list[int], list[str]]:
    """``(states, obs_of, observations)``: the state names (valuations, else numbers), each state's observation,
    and the observation names (valuations where they tell the observations apart, else numbers)."""
    n = model.nr_states
    states = [_valuation(model.state_valuations, s) if model.has_state_valuations() else str(s) for s in range(n)]
    obs_of = list(model.observations)
    obs_names = [
        _valuation(model.observation_valuations, o) if model.has_observation_valuations() else str(o)
        for o in range(model.nr_observations)
    ]
    if len(set(states)) < n:
        states = [str(s) for s in range(n)]
    if len(set(obs_names)) < len(obs_names) or "" in obs_names:  # Storm 1.x/2.0 mislabels boolean observables
        obs_names = [str(o) for o in range(model.nr_observations)]
    return states, obs_of, obs_names


def _choices(
    model: StormObject,
    states: Sequence[str],
    obs_of: Sequence[int],
    obs_names: Sequence[str],
    deadlocks: set[int],
    source: str,
) -> tuple[dict[int, dict[str, dict[str, Fraction]]], dict[int, tuple[list[str], int]], list[str]]:
    """``(rows, available, actions)``: each state's choices by name with their rows, each observation's actions
    with the first state offering them (the same for every state of the observation, deadlocks aside), and all
    the actions in order of appearance (``#0`` for a model without any)."""
    matrix = model.transition_matrix
    choice_labels = model.choice_labeling if model.has_choice_labeling() else None
    actions: list[str] = []
    rows: dict[int, dict[str, dict[str, Fraction]]] = {}
    available: dict[int, tuple[list[str], int]] = {}
    for s in range(model.nr_states):
        start, end = matrix.get_row_group_start(s), matrix.get_row_group_end(s)
        names = []
        for local, row in enumerate(range(start, end)):
            given = sorted(choice_labels.get_labels_of_choice(row)) if choice_labels else []
            names.append("+".join(given) if given else f"#{local}")
        if len(set(names)) < len(names):
            raise InvalidModelFile(
                f"{source}: state {states[s]!r} has two choices labelled "
                f"{next(a for a in names if names.count(a) > 1)!r}"
            )
        rows[s] = {
            a: {states[e.column]: Fraction(str(e.value)) for e in matrix.get_row(row)}
            for a, row in zip(names, range(start, end), strict=True)
        }
        if s in deadlocks:
            continue
        o = obs_of[s]
        if o not in available:
            available[o] = (names, s)
        elif set(available[o][0]) != set(names):
            other = available[o][1]
            raise InvalidModelFile(
                f"{source}: states {states[other]!r} and {states[s]!r} have the same observation {obs_names[o]!r} "
                f"but offer different actions ({', '.join(available[o][0])} / {', '.join(names)}): the agent could "
                f"tell them apart by their actions"
            )
        actions += [a for a in names if a not in actions]
    return rows, available, actions or ["#0"]


__all__: Sequence[str] = ("from_prism", "from_jani", "from_drn", "storm_arrival", "STORM_JANI_TYPES", "STORM_LABELS")
