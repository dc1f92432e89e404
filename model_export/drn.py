"""Storm's explicit DRN format for an induced DTMC and for a split product POMDP.

The states, their numbering and the probabilities are those of the exported object (:mod:`model_export.chain`,
:mod:`model_export.pomdp`): ``state i [{observation}] labels``, then one ``action`` block per choice (``action 0``
for the DTMC, the action's label for the POMDP, see :func:`~model_export.prism.action_identifiers`) with lines
``j : p``. State 0 carries the label ``init``. ``@value_type`` is ``rational`` for exact objects (probabilities
``n/d``) and ``double`` otherwise (shortest repr of each float). Returns text.
"""

from __future__ import annotations

from .chain import InducedDTMC
from .pomdp import SplitPOMDP
from .prism import action_identifiers
from .tables import probability_literal


def _drn(kind: str, comment: str, exact: bool, labels: dict, states) -> str:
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
    """The induced DTMC in DRN (module docstring); state i is ``dtmc.states[i]``."""
    comment = (
        f"DTMC induced by a finite-state controller, horizon T = {dtmc.horizon}, {dtmc.convention.value}, "
        f"D = {dtmc.decisions}; P(W_T=1) = {dtmc.formula('final')}; state i = (v, x, t) = InducedDTMC.states[i]"
    )
    return _drn("DTMC", comment, dtmc.exact, dtmc.labels, ((None, [(0, row)]) for row in dtmc.rows))


def pomdp_drn(pomdp: SplitPOMDP) -> str:
    """The split POMDP in DRN (module docstring); state i is ``pomdp.states[i]``, its observation class
    ``pomdp.observations[i]`` (named ``pomdp.observation_names``)."""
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
            (obs, [(label, row) for label, row in zip(labels, choices) if row is not None])
            for obs, choices in zip(pomdp.observations, pomdp.rows)
        ),
    )
