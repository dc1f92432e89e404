"""Storm's explicit DRN format for an induced DTMC and for a split product POMDP.

The states, their numbering and the probabilities are those of the exported object (:mod:`model_export.chain`,
:mod:`model_export.pomdp`): ``state i [{observation}] labels``, then one ``action`` block per choice (``action 0``
for the DTMC, the action's label for the POMDP, see :func:`~model_export.prism.action_identifiers`) with lines
``j : p``. State 0 carries the label ``init``. ``@value_type`` is ``rational`` for exact objects (probabilities
``n/d``) and ``double`` otherwise (shortest repr of each float). Returns text.
"""

from __future__ import annotations

from collections.abc import Iterable

from .chain import InducedDTMC
from .pomdp import SplitPOMDP
from .prism import action_identifiers
from .tables import Labels, Row, probability_literal

#: One state as the DRN writer reads it: its observation class (None for a DTMC) and its (action label, row)s.
DrnState = tuple[int | None, list[tuple[str | int, Row]]]


def _drn(kind: str, comment: str, exact: bool, labels: Labels, states: Iterable[DrnState]) -> str:
    """``states`` yields (observation or None, [(action label, row), ...]) per state, in id order."""
    states = list(states)
    lines = [
        f"// {comment}",
        f"@type: {kind}",
        f"@value_type: {'rational' if exact else 'double'}",
        "@parameters",
        "",
        "@reward_models",
        "",
        "@nr_states",
        str(len(states)),
        "@nr_choices",
        str(sum(len(choices) for _, choices in states)),
        "@model",
    ]
    for i, (observation, choices) in enumerate(states):
        names = (["init"] if i == 0 else []) + [name for name in labels if i in labels[name]]
        lines.append(" ".join([f"state {i}"] + ([f"{{{observation}}}"] if observation is not None else []) + names))
        for action, row in choices:
            lines.append(f"\taction {action}")
            lines += [f"\t\t{j} : {probability_literal(p)}" for j, p in row]
    return "\n".join(lines) + "\n"


def dtmc_drn(dtmc: InducedDTMC) -> str:
    """The induced DTMC in Storm's explicit DRN format: state i is ``dtmc.states[i]``, one ``action 0`` per state.

    Each row ``((j, p), ...)`` of the chain is written as the lines ``j : p`` (``n/d`` and ``@value_type:
    rational`` for an exact chain); the labels are the chain's, with ``init`` on state 0 (module docstring).

    Parameters
    ----------
    dtmc : InducedDTMC
        The chain (:func:`~model_export.induced_dtmc`).

    Returns
    -------
    str
        The DRN text.

    Examples
    --------
    >>> from exact.model.controllers import last_observations_controller
    >>> from exact.testing.models import drift_product
    >>> from model_export import dtmc_drn, induced_dtmc
    >>> product = drift_product()
    >>> controller = last_observations_controller(product.observations, product.actions, 0)
    >>> text = dtmc_drn(induced_dtmc(product, controller, controller.zero_parameters(), 1))
    >>> print(text[text.index("@model") : text.index("state 3")].expandtabs(4))
    @model
    state 0 init
        action 0
            1 : 0.75
            2 : 0.25
    state 1 secret
        action 0
            3 : 1.0
    state 2 final
        action 0
            4 : 1.0
    <BLANKLINE>
    """
    comment = (
        f"DTMC induced by a finite-state controller, horizon T = {dtmc.horizon}, {dtmc.convention.value}, "
        f"D = {dtmc.decisions}; P(W_T=1) = {dtmc.formula('final')}; state i = (v, x, t) = InducedDTMC.states[i]"
    )
    return _drn("DTMC", comment, dtmc.exact, dtmc.labels, ((None, [(0, row)]) for row in dtmc.rows))


def pomdp_drn(pomdp: SplitPOMDP) -> str:
    """The split POMDP in Storm's explicit DRN format: state i is ``pomdp.states[i]``, with its observation class.

    State i is written ``state i {c} labels`` with c = ``pomdp.observations[i]`` (named
    ``pomdp.observation_names[c]``), then one ``action`` block per available action, labelled by its PRISM
    identifier (:func:`~model_export.prism.action_identifiers`), with the lines ``j : p`` (module docstring).

    Parameters
    ----------
    pomdp : SplitPOMDP
        The split POMDP (:func:`~model_export.split_pomdp`).

    Returns
    -------
    str
        The DRN text.

    Raises
    ------
    ExportError
        Action names that give colliding PRISM identifiers.

    Examples
    --------
    >>> from exact.testing.models import drift_product
    >>> from model_export import pomdp_drn, split_pomdp
    >>> text = pomdp_drn(split_pomdp(drift_product(), horizon=1))
    >>> print(text[text.index("state 1") : text.index("state 2")].expandtabs(4))
    state 1 {1} secret
        action stay
            2 : 0.75
            3 : 0.25
        action swap
            2 : 0.25
            3 : 0.25
            4 : 0.25
            5 : 0.25
    <BLANKLINE>
    """
    labels = action_identifiers(pomdp.actions)
    comment = (
        f"split product POMDP{'' if pomdp.horizon is None else f', unrolled to horizon {pomdp.horizon}'}; "
        f"state i = (v, o, t) = SplitPOMDP.states[i]; actions {', '.join(labels)}"
    )
    return _drn(
        "POMDP",
        comment,
        pomdp.exact,
        pomdp.labels,
        (
            (obs, [(label, row) for label, row in zip(labels, choices, strict=True) if row is not None])
            for obs, choices in zip(pomdp.observations, pomdp.rows, strict=True)
        ),
    )
