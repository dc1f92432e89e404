"""The strategy of whole problems, the one to test an estimator with, and the settings of an estimator test."""

from __future__ import annotations

from collections.abc import Sequence

from hypothesis import HealthCheck, Phase, settings
from hypothesis import strategies as st

from ...engines.tree import estimate_sequences
from ...errors import InvalidArgument
from ...model.controllers import last_observations_controller
from ...model.problem import Problem
from ...model.product import build_product
from ...model.time import TimeConvention
from ..arrays import describe
from ._dfas import dfas
from ._models import labeled_pomdps, secret_partitions

#: The kinds of secret :func:`problems` draws: the bit Z_T = 1[v_T in F_sec] of the DFA's secret states, a
#: categorical class of the final product state, and the class of the initial model state (H(C(s_0) | Y)).
SECRET_KINDS = ("final", "categorical", "initial")

#: The hypothesis settings for estimator tests (the pytest plugin's marker ``exact_estimator`` applies them):
#: seeded (``derandomize``: the examples are a function of the test), hypothesis's default budget of 100
#: examples, no example database, no deadline (sampling time varies with the drawn model), and no ``explain``
#: phase (after shrinking it reruns the test on variations of the counterexample, which multiplies the time of a
#: failing estimator test for a report the shrunk example already gives).
ESTIMATOR_SETTINGS = settings(
    max_examples=100,
    derandomize=True,
    database=None,
    deadline=None,
    print_blob=False,
    phases=[Phase.explicit, Phase.reuse, Phase.generate, Phase.target, Phase.shrink],
    suppress_health_check=[HealthCheck.too_slow],
)


@st.composite
def problems(
    draw: st.DrawFn,
    *,
    max_states: int = 3,
    max_actions: int = 2,
    max_observations: int = 2,
    max_horizon: int = 3,
    secrets: Sequence[str] = SECRET_KINDS,
    conventions: Sequence[TimeConvention | str] = (TimeConvention.OBSERVE_LAST, TimeConvention.TRANSITION_LAST),
    max_memory: int = 1,
    max_dfa_states: int = 2,
    max_sequences: int = 2000,
    min_weight: float = 0.01,
    levels: int = 8,
) -> Problem:
    """A random :class:`~exact.model.problem.Problem`: a model, a DFA, their product with a secret, a horizon and K.

    Drawn in this order, so that a failing example shrinks towards the first secret kind and convention listed,
    one state, one action, one observation, uniform rows, K = 0 and the least horizon:

    1. the secret kind among ``secrets`` (:data:`SECRET_KINDS`) and the convention among ``conventions``;
    2. a :func:`labeled_pomdps` model of 1..``max_states`` states, 1..``max_actions`` actions,
       1..``max_observations`` observations and 0..2 propositions, its positive probabilities drawn as weights in
       [``min_weight``, 1] on ``levels`` geometric levels before normalisation (:func:`stochastic_rows`; skewed
       rows: priors and readings far from uniform), and a :func:`dfas` automaton of
       1..``max_dfa_states`` states over them;
    3. the secret: ``"final"``, the DFA's secret states (the bit Z_T); ``"categorical"``, a
       :func:`secret_partitions` class of the final product state (2..3 classes); ``"initial"``, each model
       state in one of 2..3 classes, the secret being the class of s_0 (``build_product(initial_classes=...)``);
    4. K in 0..``max_memory`` (the controller is ``problem.controller()``, last-K softmax over every action) and
       a horizon up to ``max_horizon``, lowered while the tree of sequences at theta = 0 would exceed
       ``max_sequences`` (:func:`~exact.engines.tree.estimate_sequences`), so the exact engines stay fast.

    Parameters
    ----------
    max_states, max_actions, max_observations : int
        Largest model sizes (at least 1 each).
    max_horizon : int
        Largest horizon T (at least the convention's least horizon).
    secrets : sequence of str
        The secret kinds to draw from, a non-empty subset of :data:`SECRET_KINDS`.
    conventions : sequence of TimeConvention or str
        The time conventions to draw from.
    max_memory : int
        Largest K of the last-K controller.
    max_dfa_states : int
        Largest DFA.
    max_sequences : int
        Budget on the tree of sequences at theta = 0.
    min_weight : float
        Smallest weight of a positive entry before its row is normalised.
    levels : int
        Number of weight levels (one integer choice an entry, :func:`stochastic_rows`).

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of :class:`~exact.model.problem.Problem`; ``name`` is ``"random-<kind>"`` and ``description`` the
        :func:`exact.testing.describe` text of its product.

    Raises
    ------
    InvalidArgument
        When drawn, if ``secrets`` is empty or names a kind not in :data:`SECRET_KINDS`.

    Examples
    --------
    The conditional entropy of a secret of k classes is at most log2(k) bits, on every drawn problem:

    >>> import math
    >>> import exact
    >>> from hypothesis import given, settings
    >>> @settings(max_examples=5, derandomize=True, database=None)
    ... @given(problems(secrets=("initial", "categorical"), max_horizon=1))
    ... def test_entropy_at_most_log_k(problem):
    ...     controller = problem.controller()
    ...     ev = exact.evaluate(problem.product, controller, controller.zero_parameters(), problem.horizon)
    ...     k = len(problem.product.secret_classes.names)
    ...     assert problem.name in ("random-initial", "random-categorical") and k in (2, 3)
    ...     assert 0 <= ev.entropy_bits <= math.log2(k) + 1e-9
    >>> test_entropy_at_most_log_k()
    """
    unknown = [kind for kind in secrets if kind not in SECRET_KINDS]
    if not secrets or unknown:
        raise InvalidArgument(f"secrets must be a non-empty subset of {SECRET_KINDS}; got {tuple(secrets)!r}")
    kind = draw(st.sampled_from(tuple(secrets)))
    convention = TimeConvention(draw(st.sampled_from([TimeConvention(c) for c in conventions])))
    model = draw(
        labeled_pomdps(
            max_states=max_states,
            max_actions=max_actions,
            max_observations=max_observations,
            min_weight=min_weight,
            levels=levels,
        )
    )
    dfa = draw(dfas(model.propositions, max_states=max_dfa_states))
    if kind == "initial":
        k = draw(st.integers(2, 3))
        class_of = [draw(st.integers(0, k - 1)) for _ in model.states]
        classes = {
            f"c{c}": [s for s, label in zip(model.states, class_of, strict=True) if label == c] for c in range(k)
        }
        product = build_product(model, dfa, convention=convention, initial_classes=classes)
    else:
        product = build_product(model, dfa, convention=convention)
        if kind == "categorical":
            product = product.with_secret(draw(secret_partitions(product, max_classes=3)))
    memory = draw(st.integers(0, max_memory))
    controller = last_observations_controller(product.observations, model.actions, memory)
    lowest = convention.least_horizon
    horizon = draw(st.integers(lowest, max(lowest, max_horizon)))
    while (
        horizon > lowest
        and estimate_sequences(product, controller, controller.zero_parameters(), horizon)[0] > max_sequences
    ):
        horizon -= 1
    return Problem(
        name=f"random-{kind}",
        product=product,
        controller_actions=model.actions,
        horizon=horizon,
        memory=memory,
        model=model,
        dfa=dfa,
        description=describe(product),
    )
