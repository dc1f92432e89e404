"""The strategy of DFAs: complete, deterministic automata over 2^AP with random final and secret sets."""

from __future__ import annotations

import itertools
from collections.abc import Sequence

from hypothesis import strategies as st

from ...logic.dfa import DFA


def all_labels(propositions: Sequence[str]) -> list[frozenset[str]]:
    """2^AP as a list of labels: every subset of ``propositions``, by size, then in the order of ``propositions``.

    Parameters
    ----------
    propositions : sequence of str
        AP.

    Returns
    -------
    list of frozenset of str
        The 2^|AP| labels, the empty one first and AP itself last.

    Examples
    --------
    >>> [sorted(label) for label in all_labels(["p", "q"])]
    [[], ['p'], ['q'], ['p', 'q']]
    >>> len(all_labels(["a", "b", "c"])) == 2**3
    True
    """
    return [frozenset(c) for r in range(len(propositions) + 1) for c in itertools.combinations(propositions, r)]


@st.composite
def dfas(draw: st.DrawFn, propositions: Sequence[str], *, max_states: int = 3, min_states: int = 1) -> DFA:
    """Complete, deterministic DFAs over 2^``propositions`` with states ``q0..`` (initial ``q0``).

    In every state each label gets a random target, and the labels with one target form that edge's guard (an
    explicit label set), so the guards partition 2^AP. The final set F and the secret set F_sec are random subsets.

    Parameters
    ----------
    propositions : sequence of str
        AP.
    max_states, min_states : int
        Bounds on the number of DFA states.

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of :class:`~exact.logic.dfa.DFA`.

    Examples
    --------
    >>> from hypothesis import given, settings
    >>> @settings(max_examples=10, derandomize=True, database=None)
    ... @given(dfas(["p", "q"], max_states=3))
    ... def test_complete(dfa):  # every label has a successor in every state
    ...     labels = [frozenset(), frozenset({"p"}), frozenset({"q"}), frozenset({"p", "q"})]
    ...     assert all(0 <= dfa.step(q, label) < len(dfa.states) for q in range(len(dfa.states)) for label in labels)
    >>> test_complete()
    """
    propositions = tuple(propositions)
    n_states = draw(st.integers(min_states, max_states))
    states = tuple(f"q{i}" for i in range(n_states))
    labels = all_labels(propositions)
    transitions = {}
    for q in states:
        targets: dict[int, list[list[str]]] = {}
        for label in labels:
            targets.setdefault(draw(st.integers(0, n_states - 1)), []).append(sorted(label))
        transitions[q] = [(guard, states[target]) for target, guard in sorted(targets.items())]
    final = frozenset(q for q in states if draw(st.booleans()))
    secret = frozenset(q for q in states if draw(st.booleans()))
    return DFA(
        states=states, initial=states[0], transitions=transitions, final=final, secret=secret, propositions=propositions
    )
