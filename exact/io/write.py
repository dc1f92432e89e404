"""JSON model files, writing: a labeled POMDP and its DFA as a model file (format ``exact-perception/1``,
``docs/model-format.md``), the reverse of :mod:`exact.io.model_file`.

Probabilities are written as JSON numbers that read back to the same floats, or, from exact tables, as fractions
(``"9/20"``); :func:`dumps` is the formatter (one line for every array or object that fits in the width).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InvalidArgument, InvalidModel
from ..logic.dfa import DFA
from ..model.pomdp import LabeledPOMDP
from ..model.tables import Row, exact_number
from ..model.time import TimeConvention
from .file_format import DEFAULT_FIELDS, FORMAT, WILDCARD

#: A sparse row by name: exact fractions as ``"n/d"`` (whole numbers as integers), or JSON numbers.
_Row = Mapping[str, int | float | str]


def problem_to_dict(
    model: LabeledPOMDP,
    dfa: DFA,
    *,
    name: str,
    description: str = "",
    convention: TimeConvention | str = TimeConvention.OBSERVE_LAST,
    controller_actions: Sequence[str] | None = None,
    defaults: Mapping[str, Any] | None = None,
    initial_observation: str | None = None,
    secret_classes: Mapping[str, Sequence[str]] | None = None,
    initial_classes: Mapping[str, Sequence[str]] | None = None,
    observer: str = "observations+actions",
    controller_reads: str = "observations",
) -> dict[str, Any]:
    """The model file (format :data:`FORMAT`) describing ``model`` and ``dfa``, as a JSON-ready dict.

    Probabilities are written as the model's exact numbers when it has them (``model.exact``,
    :mod:`exact.model.tables`: fractions ``"9/20"``, whole numbers as integers), so that the file serves exact
    arithmetic too and reads back to the same floats; else as JSON numbers that read back to the same floats; zero
    entries and empty labels are left out; in ``transitions`` and ``emissions`` the largest group of (at least two)
    actions with identical tables is written once under ``"*"``. ``controller_actions`` is written only when it
    differs from all actions; ``available`` (the model's) and ``initial_observation`` only when set (all rows are
    written, those of unavailable actions too). A categorical secret (docs/model-format.md): ``secret_classes`` =
    ``{class: DFA states}`` (the secret on DFA states, as :meth:`exact.model.product.ProductPOMDP.with_dfa_secret`
    takes it) or ``initial_classes`` = ``{class: model states}`` (the secret of the initial state, as
    :func:`exact.model.product.build_product` takes it); either replaces the automaton's F_sec, which is then
    written empty. ``observer`` and ``controller_reads`` (:class:`~exact.model.problem.Problem`) are written when
    they are not the paper's.
    Raises :class:`InvalidModel` when the DFA uses a proposition the model does not declare.
    """
    if secret_classes is not None and initial_classes is not None:
        raise InvalidArgument(
            "give secret_classes (a secret on DFA states) or initial_classes (a secret of the initial state), not both"
        )
    unknown = sorted(set(dfa.propositions or ()) - set(model.propositions))
    if unknown:
        raise InvalidModel(f"the DFA uses proposition {unknown[0]!r}, which the model does not declare")
    if defaults is not None:
        extra = sorted(set(defaults) - set(DEFAULT_FIELDS))
        if extra:
            raise InvalidModel(f"unknown default {extra[0]!r} (known: {', '.join(DEFAULT_FIELDS)})")
    initial, transitions, emissions = _rows(model)
    data: dict[str, Any] = {"format": FORMAT, "name": name}
    if description:
        data["description"] = description
    data.update(
        states=list(model.states),
        actions=list(model.actions),
        observations=list(model.observations),
        propositions=list(model.propositions),
        initial=initial,
        labels={s: sorted(lab) for s, lab in zip(model.states, model.labels, strict=True) if lab},
        transitions=_action_tables(model.actions, transitions),
        emissions=_action_tables(model.actions, emissions),
        automaton=automaton_to_dict(dfa),
        convention=TimeConvention(convention).value,
    )
    data.update(_secret(data["automaton"], secret_classes, initial_classes))
    data.update(_settings(model, controller_actions, defaults, initial_observation, observer, controller_reads))
    return data


def _rows(model: LabeledPOMDP) -> tuple[_Row, list[dict[str, _Row]], list[dict[str, _Row]]]:
    """``(initial, transitions, emissions)`` as sparse rows by name, ``transitions[a][s]``, ``emissions[a][s]``:
    the exact numbers when the model has them, else its floats."""
    exact = model.exact
    initial: _Row
    transitions: list[dict[str, _Row]]
    emissions: list[dict[str, _Row]]
    if exact is not None:
        initial = _exact_sparse_row(exact.initial, model.states)
        transitions = [
            {s: _exact_sparse_row(exact.transition[a][i], model.states) for i, s in enumerate(model.states)}
            for a in range(model.n_actions)
        ]
        emissions = [
            {s: _exact_sparse_row(exact.emission[a][i], model.observations) for i, s in enumerate(model.states)}
            for a in range(model.n_actions)
        ]
    else:
        dense = model.dense_transition()
        initial = _sparse_row(model.initial, model.states)
        transitions = [
            {s: _sparse_row(dense[a, i], model.states) for i, s in enumerate(model.states)}
            for a in range(model.n_actions)
        ]
        emissions = [
            {s: _sparse_row(model.emission[a, i], model.observations) for i, s in enumerate(model.states)}
            for a in range(model.n_actions)
        ]
    return initial, transitions, emissions


def _secret(
    automaton: dict[str, Any],
    secret_classes: Mapping[str, Sequence[str]] | None,
    initial_classes: Mapping[str, Sequence[str]] | None,
) -> dict[str, Any]:
    """The fields of a categorical secret (on DFA states, or of the initial state), which empties the automaton's
    F_sec."""
    data: dict[str, Any] = {}
    if secret_classes is not None or initial_classes is not None:
        automaton["secret"] = []
    if secret_classes is not None:
        data["secret_classes"] = {str(c): list(states) for c, states in secret_classes.items()}
    if initial_classes is not None:
        data["secret"] = {"initial": {str(c): list(states) for c, states in initial_classes.items()}}
    return data


def _settings(
    model: LabeledPOMDP,
    controller_actions: Sequence[str] | None,
    defaults: Mapping[str, Any] | None,
    initial_observation: str | None,
    observer: str,
    controller_reads: str,
) -> dict[str, Any]:
    """The optional fields that differ from what a reader assumes without them."""
    data: dict[str, Any] = {}
    if observer != "observations+actions":
        data["observer"] = observer
    if controller_reads != "observations":
        data["controller"] = controller_reads
    if controller_actions is not None and tuple(controller_actions) != model.actions:
        data["controller_actions"] = list(controller_actions)
    if model.available is not None:
        data["available"] = {o: list(acts) for o, acts in model.available.items()}
    if initial_observation is not None:
        data["initial_observation"] = initial_observation
    if defaults:
        data["defaults"] = {k: defaults[k] for k in DEFAULT_FIELDS if k in defaults}
    return data


def automaton_to_dict(dfa: DFA) -> dict:
    """The ``automaton`` object of a model file describing ``dfa``, as a JSON-ready dict."""
    return {
        "states": list(dfa.states),
        "initial": dfa.initial,
        "final": [q for q in dfa.states if q in dfa.final],
        "secret": [q for q in dfa.states if q in dfa.secret],
        "transitions": {q: [_edge(g, t) for g, t in dfa.transitions[q]] for q in dfa.states},
    }


def dump_problem(path: str | Path, model: LabeledPOMDP, dfa: DFA, **options: Any) -> Path:
    """Write :func:`problem_to_dict` ``(model, dfa, **options)`` to ``path`` (formatted by :func:`dumps`);
    returns the path."""
    path = Path(path)
    path.write_text(dumps(problem_to_dict(model, dfa, **options)), encoding="utf-8")
    return path


def dumps(data: Any, *, width: int = 110) -> str:
    """JSON text with every array or object that fits in ``width`` columns on one line, and a final newline."""
    return _format(data, 0, 0, width) + "\n"


def _format(value: Any, indent: int, column: int, width: int) -> str:
    flat = json.dumps(value, separators=(", ", ": "), ensure_ascii=False)
    if column + len(flat) <= width or not isinstance(value, (dict, list)) or not value:
        return flat
    pad = " " * (indent + 2)
    if isinstance(value, dict):
        items = []
        for k, v in value.items():
            key = json.dumps(k, ensure_ascii=False) + ": "
            items.append(pad + key + _format(v, indent + 2, indent + 2 + len(key), width))
        return "{\n" + ",\n".join(items) + "\n" + " " * indent + "}"
    if not any(isinstance(v, (dict, list)) for v in value):  # a long list of names: fill the lines
        lines, line = [], pad
        for v in value:
            item = json.dumps(v, ensure_ascii=False) + ","
            if line != pad and len(line) + 1 + len(item) > width:
                lines.append(line)
                line = pad
            line += ("" if line == pad else " ") + item
        return "[\n" + "\n".join(lines + [line])[:-1] + "\n" + " " * indent + "]"
    items = [pad + _format(v, indent + 2, indent + 2, width) for v in value]
    return "[\n" + ",\n".join(items) + "\n" + " " * indent + "]"


def _number(p: float) -> int | float:
    """A probability as a JSON number that reads back to the same float (whole numbers without '.0')."""
    p = float(p)
    return int(p) if p.is_integer() else p


def _sparse_row(row: np.ndarray, names: Sequence[str]) -> dict[str, int | float]:
    return {names[int(i)]: _number(row[i]) for i in np.flatnonzero(row)}


def _exact_sparse_row(row: Row, names: Sequence[str]) -> dict[str, int | str]:
    """An exact row ``((index, Fraction), ...)`` as ``{name: "n/d"}`` (whole numbers as integers), zeros left out;
    an entry that is not exact raises :class:`~exact.model.tables.NotRational` naming it."""
    entries = ((names[i], exact_number(p, f"the exact probability of {names[i]!r}")) for i, p in row)
    return {name: int(p) if p.denominator == 1 else f"{p.numerator}/{p.denominator}" for name, p in entries if p != 0}


def _action_tables(actions: Sequence[str], tables: list[dict]) -> dict:
    """``{action: table}``, with the largest group of >= 2 actions sharing one table written once under ``"*"``."""
    groups: list[list[int]] = []
    for a, table in enumerate(tables):
        for group in groups:
            if tables[group[0]] == table:
                group.append(a)
                break
        else:
            groups.append([a])
    shared = max(groups, key=len)
    if len(shared) < 2:
        shared = []
    out = {actions[a]: tables[a] for a in range(len(actions)) if a not in shared}
    if shared:
        out[WILDCARD] = tables[shared[0]]
    return out


def _edge(guard: str | Iterable[Iterable[str]], target: str) -> dict[str, object]:
    if isinstance(guard, str):
        return {"guard": guard, "to": str(target)}
    return {"labels": [sorted(str(p) for p in label) for label in guard], "to": str(target)}


__all__ = ["automaton_to_dict", "dump_problem", "dumps", "problem_to_dict"]
