"""A small opacity example: a state-based policy, an observer who sees noisy observations and
no actions, and the secret "which DFA state the run is in at T" (language-based opacity; docs/secrets.md, worked
by hand).

- States: ``home``, ``left``, ``right``; the robot starts at home. Action ``L`` moves it to left, ``R`` to right
  (from left and right both actions stay). At home it shows ``h``; at left ``l`` with probability 3/4 (``r`` 1/4),
  at right ``r`` with probability 3/4 (``l`` 1/4), whatever the action.
- Propositions ``left``, ``right``; the DFA remembers which side was entered first: q0 -> qL on left, q0 -> qR on
  right, qL and qR absorbing. F = {qL} (the task: go left); the secret is the DFA state at T, classes
  {q0}, {qL}, {qR}.
- The controller is a softmax policy on the product state (``controller_reads="state"``); the observer sees the
  observations only (``observer="observations"``); observe-last, T = 1.

With p = psi(L | home): H(C | Y) = h(p) + h(1/4) - h(1/4 + p/2) (h the binary entropy): h(1/4) = 0.811278... bits at
p = 1/2, the uniform policy; an observer who also saw the actions would know the side, H = 0.
"""

from __future__ import annotations

from fractions import Fraction

from ..logic.dfa import DFA
from ..model.pomdp import LabeledPOMDP
from ..model.problem import Problem
from ..model.product import build_product
from ..model.tables import exact_tables, float_arrays
from ..model.time import TimeConvention

STATES = ("home", "left", "right")
ACTIONS = ("L", "R")
OBSERVATIONS = ("h", "l", "r")
#: probability that the side is shown correctly
ACCURACY = Fraction(3, 4)


def opacity() -> Problem:
    """The example of the module docstring (defaults T = 1, alpha = 0; the secret classes are the DFA states); the
    model carries its exact numbers (``model.exact``), its floats are those rounded once."""
    stay = {"left": {"left": 1}, "right": {"right": 1}}
    sensor = {"home": {"h": 1}, "left": {"l": ACCURACY, "r": 1 - ACCURACY}, "right": {"r": ACCURACY, "l": 1 - ACCURACY}}
    exact = exact_tables(
        STATES,
        ACTIONS,
        OBSERVATIONS,
        {"L": {"home": {"left": 1}, **stay}, "R": {"home": {"right": 1}, **stay}},
        {"L": sensor, "R": sensor},
        {"home": 1},
    )
    transition, emission, initial = float_arrays(exact, len(STATES), len(OBSERVATIONS))
    model = LabeledPOMDP(
        states=STATES,
        actions=ACTIONS,
        observations=OBSERVATIONS,
        transition=transition,
        emission=emission,
        initial=initial,
        propositions=("left", "right"),
        labels=(frozenset(), frozenset({"left"}), frozenset({"right"})),
        exact=exact,
    )
    dfa = DFA(
        states=("q0", "qL", "qR"),
        initial="q0",
        transitions={
            "q0": [("left", "qL"), ("right & !left", "qR"), ("!left & !right", "q0")],
            "qL": [("true", "qL")],
            "qR": [("true", "qR")],
        },
        final=frozenset({"qL"}),
        secret=frozenset(),
        propositions=("left", "right"),
    )
    product = build_product(model, dfa, convention=TimeConvention.OBSERVE_LAST)
    product = product.with_dfa_secret(dfa.states, {"q0": ["q0"], "qL": ["qL"], "qR": ["qR"]})
    return Problem(
        name="opacity",
        product=product,
        controller_actions=ACTIONS,
        horizon=1,
        memory=0,
        alpha=0.0,
        model=model,
        dfa=dfa,
        observer="observations",
        controller_reads="state",
        description="opacity: a state policy, noisy observations, no actions seen; secret = q_T",
    )
