"""Initial-type inference: a hidden type among three, with a non-uniform prior, and two sensing
actions; the secret is the type, an initial-state secret H(C(s_0) | Y) (docs/secrets.md, worked by hand).

- States: the types ``A``, ``B``, ``C`` (they never change); mu_0 = (1/2, 1/3, 1/6).
- Actions: ``ab`` (which of A and B: type A shows ``a``, type B ``b``, type C either with probability 1/2) and
  ``c`` (whether C: type C shows ``c``, A and B show ``n``). The emission does not depend on anything else.
- Propositions: none; the DFA has one state and no final state (no task: P(W_T = 1) = 0).
- Secret: ``initial_classes`` {A: [A], B: [B], C: [C]}; observe-last; the controller is the last-K softmax.

At T = 0 the uniform policy has H = (7/12 h(1/7) + 5/12 h(1/5) + 5/6 h(2/5)) / 2 = 0.727536 bits (h the binary
entropy); at T = 1 the deterministic policy "c, then ab after n" reveals the type: H = 0.
"""

from __future__ import annotations

from fractions import Fraction

from ..logic.dfa import DFA
from ..model.pomdp import LabeledPOMDP
from ..model.problem import Problem
from ..model.product import build_product
from ..model.tables import exact_tables, float_arrays
from ..model.time import TimeConvention

TYPES = ("A", "B", "C")
ACTIONS = ("ab", "c")
OBSERVATIONS = ("a", "b", "c", "n")
PRIOR = (Fraction(1, 2), Fraction(1, 3), Fraction(1, 6))
#: EMISSION[action][type] = {observation: probability}
EMISSION = {
    "ab": {"A": {"a": Fraction(1)}, "B": {"b": Fraction(1)}, "C": {"a": Fraction(1, 2), "b": Fraction(1, 2)}},
    "c": {"A": {"n": Fraction(1)}, "B": {"n": Fraction(1)}, "C": {"c": Fraction(1)}},
}


def type_inference() -> Problem:
    """The example of the module docstring (defaults T = 1, K = 1, alpha = 0); the model carries its exact numbers
    (``model.exact``), its floats are those rounded once."""
    exact = exact_tables(
        TYPES,
        ACTIONS,
        OBSERVATIONS,
        {a: {t: {t: 1} for t in TYPES} for a in ACTIONS},
        EMISSION,
        dict(zip(TYPES, PRIOR, strict=True)),
    )
    transition, emission, initial = float_arrays(exact, len(TYPES), len(OBSERVATIONS))
    model = LabeledPOMDP(
        states=TYPES,
        actions=ACTIONS,
        observations=OBSERVATIONS,
        transition=transition,
        emission=emission,
        initial=initial,
        propositions=(),
        labels=(frozenset(),) * len(TYPES),
        exact=exact,
    )
    dfa = DFA(
        states=("q",),
        initial="q",
        transitions={"q": [("true", "q")]},
        final=frozenset(),
        secret=frozenset(),
        propositions=(),
    )
    product = build_product(model, dfa, convention=TimeConvention.OBSERVE_LAST, initial_classes={t: [t] for t in TYPES})
    return Problem(
        name="type-inference",
        product=product,
        controller_actions=ACTIONS,
        horizon=1,
        memory=1,
        alpha=0.0,
        model=model,
        dfa=dfa,
        description="a hidden type among three (prior 1/2, 1/3, 1/6), sensed by 'ab' and 'c'",
    )
