"""PRISM programs of an induced DTMC (``dtmc``) and of a split product POMDP (``pomdp`` with ``observables``).

Both programs are explicit: one command per state (per state and action for the POMDP), guarded by the full state
valuation, so Storm builds exactly the states of the exported object (its reachable part, no more). Probabilities
are written by :func:`~model_export.tables.probability_literal`: ``n/d`` for exact objects (Storm reads them as
rationals in an exact build, and as the nearest double in a float build), a float's shortest repr otherwise.

DTMC variables: ``v`` (product state, -1 in the start state before v_0 is drawn), ``x`` (memory state), ``t``
(decisions taken, 0..D). POMDP variables: ``v`` (hidden; -1 in the draw state), ``o`` (the last emitted
observation, -1 at time 0, -2 in the draw state) and, when unrolled, ``t``; ``observables o[, t]``. Labels
``final``, ``secret``, ``read`` as in the exported object (:mod:`model_export.chain`, :mod:`model_export.pomdp`);
Storm adds ``init`` itself. Header comments map every v, x and o value back to its name. Returns text; writing a
file is the caller's business.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Collection, Iterable

from .chain import InducedDTMC
from .errors import ExportError
from .pomdp import SplitPOMDP
from .tables import Row, probability_literal

#: The values of a state's variables, in PRISM's order: variable name -> value.
Valuation = dict[str, int]

#: Words PRISM reserves; an action name among them, or not an identifier, is written ``act<k>`` instead.
RESERVED = frozenset(
    "A C E F G I P Pmax Pmin R S U W X bool clock const ctmc ctmdp double dtmc endinit endinvariant endmodule "
    "endobservables endplayer endrewards endsystem false filter formula func global init invariant label mdp max "
    "min module nondeterministic observable observables of player pomdp popta prob probabilistic pta rate rewards "
    "smg stochastic system true".split()
)
#: PRISM's identifier syntax (its manual, "Identifiers"): PRISM's grammar, not ours, though it reads like
#: exact.logic._grammar.PROPOSITION; if either language changes, the other must not follow.
_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def action_identifiers(actions: tuple[str, ...]) -> tuple[str, ...]:
    """The PRISM (and DRN) label of each action: its name if it is a PRISM identifier and not reserved, else
    ``act<k>``; refuses names that would collide."""
    out = tuple(a if _IDENTIFIER.fullmatch(a) and a not in RESERVED else f"act{k}" for k, a in enumerate(actions))
    if len(set(out)) != len(out):
        raise ExportError(f"the action names {', '.join(actions)} give colliding PRISM labels {', '.join(out)}")
    return out


def _comment_map(title: str, names: Iterable[object]) -> list[str]:
    return [f"// {title}:"] + [f"//   {i} = {json.dumps(str(name))}" for i, name in enumerate(names)]


def _label_line(name: str, states: Collection[int], valuation: Callable[[int], str]) -> str:
    terms = sorted({valuation(i) for i in states})
    return f'label "{name}" = {" | ".join(terms) if terms else "false"};'


def _update(assignments: Valuation) -> str:
    return "&".join(f"({var}'={value})" for var, value in assignments.items())


def _distribution(row: Row, assignments: Callable[[int], Valuation]) -> str:
    return " + ".join(f"{probability_literal(p)}:{_update(assignments(j))}" for j, p in row)


def dtmc_prism(dtmc: InducedDTMC) -> str:
    """The induced DTMC as a PRISM ``dtmc`` program: one command per state, guarded by its full valuation.

    State i = (v, x, t) of ``dtmc.states`` is the valuation ``v=v & x=x & t=t`` (v = -1 in the start state), and its
    row ``((j, p), ...)`` the command ``p:(v'=..)&(x'=..)&(t'=..) + ...``, so Storm builds exactly the chain's
    states and P(W_T = 1) = ``P=? [F<=D ("read" & "final")]`` (module docstring).

    Parameters
    ----------
    dtmc : InducedDTMC
        The chain (:func:`~model_export.induced_dtmc`).

    Returns
    -------
    str
        The program, with header comments that name every v and x.

    Examples
    --------
    >>> from exact.model.controllers import last_observations_controller
    >>> from exact.testing.models import drift_product
    >>> from model_export import dtmc_prism, induced_dtmc
    >>> product = drift_product()
    >>> controller = last_observations_controller(product.observations, product.actions, 0)
    >>> text = dtmc_prism(induced_dtmc(product, controller, controller.zero_parameters(), 1))
    >>> for line in text.splitlines():
    ...     if line.startswith(("  [", "label")):
    ...         print(line)
      [] v=-1 & x=0 & t=0 -> 0.75:(v'=0)&(x'=0)&(t'=1) + 0.25:(v'=1)&(x'=0)&(t'=1);
      [] v=0 & x=0 & t=1 -> 1.0:(v'=0)&(x'=0)&(t'=2);
      [] v=1 & x=0 & t=1 -> 1.0:(v'=1)&(x'=0)&(t'=2);
      [] t=2 -> true;
    label "final" = v=1;
    label "secret" = v=0;
    label "read" = t=2;
    """

    def values(i: int) -> Valuation:
        v, x, t = dtmc.states[i]
        return {"v": -1 if v is None else v, "x": x, "t": t}

    def guard(i: int) -> str:
        return " & ".join(f"{var}={value}" for var, value in values(i).items())

    read = dtmc.labels["read"]
    lines = [
        f"// DTMC induced by a finite-state controller on a product POMDP: horizon T = {dtmc.horizon}, "
        f"{dtmc.convention.value}, D = {dtmc.decisions} decisions, {dtmc.n_states} states",
        f"// P(W_T=1) = {dtmc.formula('final')};  P(Z_T=1) = {dtmc.formula('secret')}",
        "// state (v, x, t): product state v (-1: v_0 not yet drawn from mu_0), memory x, decisions taken t",
        *_comment_map("product states v", dtmc.state_names),
        *_comment_map("memory states x", dtmc.memory_names),
        *(_comment_map("secret classes (labels class0..)", dtmc.class_names) if dtmc.class_names else []),
        "dtmc",
        "",
        "module closed_loop",
        f"  v : [-1..{len(dtmc.state_names) - 1}] init -1;",
        f"  x : [0..{len(dtmc.memory_names) - 1}] init {dtmc.states[0][1]};",
        f"  t : [0..{dtmc.decisions}] init 0;",
    ]
    lines += [f"  [] {guard(i)} -> {_distribution(row, values)};" for i, row in enumerate(dtmc.rows) if i not in read]
    lines += [f"  [] t={dtmc.decisions} -> true;", "endmodule", ""]
    lines += [
        _label_line(name, dtmc.labels[name], lambda i: f"v={dtmc.states[i][0]}")
        for name in dtmc.labels
        if name != "read"
    ]
    lines.append(f'label "read" = t={dtmc.decisions};')
    return "\n".join(lines) + "\n"


def pomdp_prism(pomdp: SplitPOMDP) -> str:
    """The split POMDP as a PRISM ``pomdp`` program with ``observables o[, t]``: one command per state and action.

    State i = (v, o, t) of ``pomdp.states`` is the valuation ``v=v & o=o & t=t`` (the draw state v = -1, o = -2;
    o = -1 before the first observation), and its row under an action the command labelled with the action's
    PRISM identifier (:func:`action_identifiers`); the observables make a Storm policy see o (and t), exactly
    what the split model shows (module docstring).

    Parameters
    ----------
    pomdp : SplitPOMDP
        The split POMDP (:func:`~model_export.split_pomdp`).

    Returns
    -------
    str
        The program, with header comments that name every v, o and action.

    Raises
    ------
    ExportError
        Action names that give colliding PRISM identifiers.

    Examples
    --------
    >>> from exact.testing.models import drift_product
    >>> from model_export import pomdp_prism, split_pomdp
    >>> text = pomdp_prism(split_pomdp(drift_product(), horizon=1))
    >>> for line in text.splitlines():
    ...     if line.startswith(("  [stay]", "observables")):
    ...         print(line)
    observables o, t endobservables
      [stay] v=-1 & o=-2 & t=0 -> 1.0:(v'=0)&(o'=-1)&(t'=0);
      [stay] v=0 & o=-1 & t=0 -> 0.75:(v'=0)&(o'=0)&(t'=1) + 0.25:(v'=0)&(o'=1)&(t'=1);
      [stay] t=1 -> true;
    """
    timed = pomdp.horizon is not None

    def values(i: int) -> Valuation:
        v, o, t = pomdp.states[i]
        out = {"v": -1 if v is None else v, "o": -2 if v is None else -1 if o is None else o}
        return {**out, "t": t} if t is not None else out

    def guard(i: int) -> str:
        return " & ".join(f"{var}={value}" for var, value in values(i).items())

    labels = action_identifiers(pomdp.actions)
    read = pomdp.labels["read"]
    header = "split product POMDP" + (f" unrolled to horizon {pomdp.horizon}" if timed else "")
    lines = [
        f"// {header}: {pomdp.n_states} states (v, o{', t' if timed else ''}); o = the observation emitted by the step "
        f"that entered v (-1: none yet); v = -1, o = -2: the draw state, every action draws v_0 ~ mu_0",
        *_comment_map("product states v", pomdp.state_names),
        *_comment_map("observations o", pomdp.observation_symbols),
        *_comment_map("actions", [f"{label} = {name}" for label, name in zip(labels, pomdp.actions, strict=True)]),
        "pomdp",
        "",
        f"observables o{', t' if timed else ''} endobservables",
        "",
        "module split",
        f"  v : [-1..{len(pomdp.state_names) - 1}] init -1;",
        f"  o : [-2..{len(pomdp.observation_symbols) - 1}] init -2;",
    ]
    if timed:
        lines.append(f"  t : [0..{pomdp.horizon}] init 0;")
    for i, choices in enumerate(pomdp.rows):
        if i not in read:
            lines += [
                f"  [{label}] {guard(i)} -> {_distribution(row, values)};"
                for label, row in zip(labels, choices, strict=True)
                if row is not None
            ]
    if timed:
        lines += [f"  [{label}] t={pomdp.horizon} -> true;" for label in labels]
    lines += ["endmodule", ""]
    lines += [
        _label_line(name, pomdp.labels[name], lambda i: f"v={pomdp.states[i][0]}") for name in ("final", "secret")
    ]
    if timed:
        lines.append(f'label "read" = t={pomdp.horizon};')
    return "\n".join(lines) + "\n"
