"""Policy files: a fixed policy by names, ``{"memory or state name": {"action": probability, ...}, ...}``, read into
a :class:`~exact.model.tabular.TabularController` (``docs/model-format.md``, "Policy files")."""

from __future__ import annotations

from collections.abc import Hashable, Mapping, Sequence
from fractions import Fraction
from pathlib import Path

from ..errors import InvalidModel, InvalidModelFile
from ..model.controllers import FiniteStateController
from ..model.problem import Problem
from ..model.tabular import TabularController, controller_reads
from ._json import JSONReader, join, json_file
from .file_format import WILDCARD

#: A row of the table: exact Fractions when they sum to exactly 1, else floats.
Row = tuple[Fraction, ...] | tuple[float, ...]


def memory_label(name: Hashable) -> str:
    """A memory state's name as policy files write it: a tuple of observation names (a last-K memory) as
    ``"(o1, o2)"`` (``"()"`` for the empty one), any other name as ``str(name)``."""
    return "(" + ", ".join(map(str, name)) + ")" if isinstance(name, tuple) else str(name)


def load_policy(
    path: str | Path, controller: FiniteStateController, problem: Problem | None = None
) -> TabularController:
    """Read a fixed policy by names from the JSON file at ``path``.

    The file gives psi(a | x) for every memory state x of ``controller`` (or every product or model state of a
    :class:`~exact.model.controllers.StateController`), ``{"x": {"a": probability, ...}, ...}``, with ``"*"`` for
    the rows not listed; see :func:`policy_from_dict` for the rules.

    Parameters
    ----------
    path : str or pathlib.Path
        The policy file (JSON, ``docs/model-format.md``, "Policy files").
    controller : FiniteStateController
        The controller whose memory (names, update, initial memory and actions) the table is put on.
    problem : Problem, optional
        The problem whose model names the states, needed only for rows keyed by model state.

    Returns
    -------
    TabularController
        The fixed action probabilities on ``controller``'s memory; exact Fractions where a row sums to exactly 1.

    Raises
    ------
    InvalidModelFile
        When the file cannot be read or is not valid JSON, or a row is missing, unknown, or not a distribution over
        the controller's actions; the message names the file and the key at fault.

    Examples
    --------
    >>> import json, pathlib, tempfile
    >>> from exact import evaluate, load_example, load_policy
    >>> problem = load_example("uav-ground-robot")
    >>> controller = problem.controller(0)  # K = 0: one memory state, "()"
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "policy.json"
    >>> _ = path.write_text(json.dumps({"()": {"a": "1/2", "b": "1/2"}}))
    >>> policy = load_policy(path, controller, problem)
    >>> policy.probabilities
    ((Fraction(1, 2), Fraction(1, 2), Fraction(0, 1)),)
    >>> ev = evaluate(problem.product, policy, policy.zero_parameters(), 3)
    >>> print(f"{ev.entropy_bits:.6f} {ev.success_probability:.6f}")
    0.870467 0.250000
    """
    path = Path(path)
    return policy_from_dict(json_file(path, "policy file", nesting=2), controller, problem, source=str(path))


def policy_from_dict(
    data: object, controller: FiniteStateController, problem: Problem | None = None, *, source: str = "<dict>"
) -> TabularController:
    """The :class:`~exact.model.tabular.TabularController` on ``controller``'s memory given by names,
    ``{"memory or state name": {"action": probability, ...}, ...}`` (docs/model-format.md, "Policy files"):

    - keys are memory names as :func:`memory_label` writes them (``"()"``, ``"(green)"``, ``"(green, none)"`` for
      the last-K controller), or, for a :class:`~exact.model.controllers.StateController`, product state names
      (``"s|q"``) or model state names (the row then holds for every product state (s, q) of that s; needs
      ``problem``, whose model and product name them); ``"*"`` is the row of every memory or state not listed; a
      row not given (and no ``"*"``) is an error;
    - probabilities as in model files (numbers, or strings ``"1/3"``), each row summing to 1 within 1e-9 over the
      controller's actions (actions not listed have probability 0). Rows that sum to exactly 1 stay exact
      Fractions, so the rational engine can use the table.

    Raises :class:`InvalidModelFile` naming ``source`` and the key at fault."""
    reader = JSONReader(source)
    given = reader.obj(data, "")
    names = [memory_label(n) for n in getattr(controller, "memory_names", range(controller.n_memory))]
    index = _rows_of_names(names, controller, problem)
    rows: dict[int, Row] = {}
    default: Row | None = None
    for key, value in given.items():
        row = reader.distribution(value, join("", key), controller.actions, "action")
        entries: Row = tuple(row.get(a, Fraction(0)) for a in controller.actions)
        if sum(entries) != 1:  # within the tolerance only: floats (the table then sums within it)
            entries = tuple(float(p) for p in entries)
        if key == WILDCARD:
            default = entries
            continue
        if key not in index:
            kind = "state" if controller_reads(controller) == "state" else "memory state"
            known = ", ".join(names[:8]) + (", ..." if len(names) > 8 else "")
            raise reader.fail(join("", key), f"unknown {kind} {key!r} (the controller's: {known})")
        for x in index[key]:
            if x in rows:
                raise reader.fail(
                    join("", key), f"the row of {names[x]!r} is given twice (by name and by its model state)"
                )
            rows[x] = entries
    table = _complete(reader, names, rows, default)
    try:
        return TabularController(controller, table)
    except InvalidModel as err:
        raise InvalidModelFile(f"{source}: {err}") from None


def _rows_of_names(
    names: Sequence[str], controller: FiniteStateController, problem: Problem | None
) -> dict[str, list[int]]:
    """``{key: rows}``: each memory name keys its own row; for a state controller on a problem with a model, a
    model state's name also keys the rows of its product states (a product state's own name wins)."""
    index = {name: [x] for x, name in enumerate(names)}
    if controller_reads(controller) == "state" and problem is not None and problem.model is not None:
        for x, pair in enumerate(problem.product.origin):
            model_state = problem.model.states[pair[0]] if pair is not None else None
            if model_state is not None and model_state not in names:
                index.setdefault(model_state, []).append(x)
    return index


def _complete(
    reader: JSONReader, names: Sequence[str], rows: Mapping[int, Row], default: Row | None
) -> tuple[Row, ...]:
    """The table, the rows not given taken from ``default`` (the ``"*"`` row); none missing without it."""
    missing = [names[x] for x in range(len(names)) if x not in rows]
    if not missing:
        return tuple(rows[x] for x in range(len(names)))
    if default is None:
        raise reader.fail(
            "",
            f"no row for {missing[0]!r}"
            + (f" and {len(missing) - 1} more" if len(missing) > 1 else "")
            + ' (give every row, or a default "*")',
        )
    return tuple(rows.get(x, default) for x in range(len(names)))


__all__ = ["load_policy", "memory_label", "policy_from_dict"]
