"""Strategies of models: probability rows, labeled POMDPs, their products with a DFA and categorical secrets."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TypedDict, TypeVar

import numpy as np
from hypothesis import strategies as st
from numpy.typing import NDArray

from ...errors import InvalidArgument
from ...model.pomdp import LabeledPOMDP
from ...model.product import ProductPOMDP, build_product
from ...model.secret import SecretPartition
from ._dfas import dfas

W = TypeVar("W", int, float)

#: Smallest positive weight drawn before normalisation; keeps positive probabilities well away from 0.
MIN_WEIGHT = 0.05


class Names(TypedDict):
    """The name keywords of a model or product."""

    states: tuple[str, ...]
    actions: tuple[str, ...]
    observations: tuple[str, ...]


class PomdpArrays(Names):
    """The keywords shared by :class:`~exact.model.pomdp.LabeledPOMDP` and
    :class:`~exact.model.product.ProductPOMDP`."""

    transition: tuple[NDArray[np.float64], ...]
    emission: NDArray[np.float64]
    initial: NDArray[np.float64]


@st.composite
def stochastic_rows(
    draw: st.DrawFn,
    shape: int | Sequence[int],
    *,
    sparse: bool = True,
    min_weight: float = MIN_WEIGHT,
    levels: int | None = None,
) -> NDArray[np.float64]:
    """Arrays of ``shape`` whose rows along the last axis are probability vectors.

    Each entry is a weight w in ``[min_weight, 1]`` or, when ``sparse``, an exact zero (about one entry in four); a
    row of zeros gets one positive entry; each row is then divided by its sum, p_i = w_i / sum_j w_j (it sums to 1
    within a few ulps). The simplest row, what a failing example shrinks to, is uniform.

    ``levels`` = L draws each entry with one integer choice i in 0..L instead of a float and a zero flag: weight
    ``min_weight ** (i / (L - 1))`` for i < L (1 down to ``min_weight``, geometrically; i = 0, the simplest, is 1),
    and an exact zero for i = L when ``sparse``. Half the choices, and integers shrink fast: a failing property
    test over whole problems shrinks several times faster.

    Parameters
    ----------
    shape : int or sequence of int
        The array's shape; the last axis holds the rows (at least one entry).
    sparse : bool
        Whether entries may be exact zeros.
    min_weight : float
        Smallest positive weight before normalisation (default :data:`MIN_WEIGHT`).
    levels : int, optional
        Draw weights on L >= 2 geometric levels instead of as floats.

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of float arrays of ``shape``.

    Raises
    ------
    InvalidArgument
        When drawn, if the last axis is empty or ``levels`` is below 2.

    Examples
    --------
    >>> from hypothesis import given, settings
    >>> @settings(max_examples=20, derandomize=True, database=None)
    ... @given(stochastic_rows((2, 3), levels=4))
    ... def test_rows_are_distributions(rows):
    ...     assert rows.shape == (2, 3) and (rows >= 0).all()
    ...     assert abs(rows.sum(axis=-1) - 1).max() < 1e-12
    >>> test_rows_are_distributions()
    """
    shape = (int(shape),) if isinstance(shape, int) else tuple(int(n) for n in shape)
    width = shape[-1]
    if width < 1:
        raise InvalidArgument(f"a probability row needs at least one entry; shape {shape}")
    rows = []
    for _ in range(math.prod(shape[:-1])):
        if levels is None:
            weights = row_weights(draw, width, st.floats(min_weight, 1.0), sparse)
        else:
            weights = _level_weights(draw, width, levels, min_weight, sparse)
        row = np.array(weights, dtype=float)
        rows.append(row / row.sum())
    return np.array(rows).reshape(shape)


def _level_weights(draw: st.DrawFn, width: int, levels: int, min_weight: float, sparse: bool) -> list[float]:
    """``width`` weights of one row, one integer choice each (:func:`stochastic_rows` with ``levels``)."""
    if levels < 2:
        raise InvalidArgument(f"levels must be at least 2; got {levels}")
    top = levels if sparse else levels - 1
    picks = [draw(st.integers(0, top)) for _ in range(width)]
    weights = [0.0 if i == levels else min_weight ** (i / (levels - 1)) for i in picks]
    if not any(weights):
        weights[draw(st.integers(0, width - 1))] = 1.0
    return weights


def row_weights(draw: st.DrawFn, width: int, positive: st.SearchStrategy[W], sparse: bool = True) -> list[W]:
    """``width`` weights of one probability row before normalisation, each drawn from ``positive`` or, when
    ``sparse``, an exact 0 about one time in four (drawn on a value other than hypothesis's simplest one, which it
    draws often); a row of zeros gets a 1 at a random place."""
    weights: list[W] = [0 if sparse and draw(st.integers(0, 3)) == 3 else draw(positive) for _ in range(width)]
    if not any(weights):
        weights[draw(st.integers(0, width - 1))] = 1
    return weights


def name_keywords(n_states: int, n_actions: int, n_observations: int, state_prefix: str = "v") -> Names:
    """The ``states`` (``<state_prefix>0..``), ``actions`` (``a0..``) and ``observations`` (``o0..``) keywords of a
    model or product."""
    return Names(
        states=tuple(f"{state_prefix}{i}" for i in range(n_states)),
        actions=tuple(f"a{i}" for i in range(n_actions)),
        observations=tuple(f"o{i}" for i in range(n_observations)),
    )


def two_sided_mask(draw: st.DrawFn, n_states: int) -> list[bool]:
    """A random state mask with a state in and a state out whenever there are two states or more."""
    mask = [draw(st.booleans()) for _ in range(n_states)]
    if n_states > 1 and (all(mask) or not any(mask)):
        mask[draw(st.integers(0, n_states - 1))] ^= True
    return mask


@st.composite
def pomdp_arrays(
    draw: st.DrawFn,
    *,
    max_states: int = 4,
    max_actions: int = 2,
    max_observations: int = 3,
    min_states: int = 1,
    min_actions: int = 1,
    min_observations: int = 1,
    sparse: bool = True,
    state_prefix: str = "s",
    min_weight: float = MIN_WEIGHT,
    levels: int | None = None,
) -> PomdpArrays:
    """The keyword arguments shared by :class:`~exact.model.pomdp.LabeledPOMDP` and
    :class:`~exact.model.product.ProductPOMDP`: names, transition, emission and initial rows.

    The sizes are drawn first, in min..max; then the names (``<state_prefix>0..``, ``a0..``, ``o0..``) and the
    :func:`stochastic_rows`: one (S, S) matrix P(s' | s, a) for each action, the (A, S, O) emission E(o | s, a) and
    the (S,) initial distribution mu_0.

    Parameters
    ----------
    max_states, max_actions, max_observations : int
        Largest sizes.
    min_states, min_actions, min_observations : int
        Smallest sizes.
    sparse : bool
        Whether probabilities may be exact zeros.
    state_prefix : str
        The prefix of the state names.
    min_weight, levels : float, int or None
        The weights of the rows (:func:`stochastic_rows`).

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of dicts with the keys ``states``, ``actions``, ``observations``, ``transition``, ``emission`` and
        ``initial``.

    Examples
    --------
    >>> from hypothesis import given, settings
    >>> from exact.model.product import ProductPOMDP
    >>> @settings(max_examples=10, derandomize=True, database=None)
    ... @given(pomdp_arrays(max_states=3, state_prefix="v"))
    ... def test_shapes_and_rows(arrays):
    ...     n, a, o = len(arrays["states"]), len(arrays["actions"]), len(arrays["observations"])
    ...     assert len(arrays["transition"]) == a and all(p.shape == (n, n) for p in arrays["transition"])
    ...     assert arrays["emission"].shape == (a, n, o) and arrays["initial"].shape == (n,)
    ...     assert all(abs(p.sum(axis=1) - 1).max() < 1e-12 for p in arrays["transition"])
    ...     mask = np.zeros(n, dtype=bool)
    ...     assert ProductPOMDP(final=mask, secret=mask, **arrays).n_states == n  # valid keywords
    >>> test_shapes_and_rows()
    """
    n_states = draw(st.integers(min_states, max_states))
    n_actions = draw(st.integers(min_actions, max_actions))
    n_observations = draw(st.integers(min_observations, max_observations))

    def rows(shape: tuple[int, ...]) -> NDArray[np.float64]:
        return draw(stochastic_rows(shape, sparse=sparse, min_weight=min_weight, levels=levels))

    return PomdpArrays(
        **name_keywords(n_states, n_actions, n_observations, state_prefix),
        transition=tuple(rows((n_actions, n_states, n_states))),  # one (S, S) matrix per action
        emission=rows((n_actions, n_states, n_observations)),
        initial=rows((n_states,)),
    )


@st.composite
def labeled_pomdps(
    draw: st.DrawFn,
    *,
    max_states: int = 4,
    max_actions: int = 2,
    max_observations: int = 3,
    max_propositions: int = 2,
    min_propositions: int = 0,
    min_states: int = 1,
    min_actions: int = 1,
    min_observations: int = 1,
    sparse: bool = True,
    min_weight: float = MIN_WEIGHT,
    levels: int | None = None,
) -> LabeledPOMDP:
    """Labeled POMDPs with states ``s0..``, actions ``a0..``, observations ``o0..`` and propositions ``p0..``.

    The sizes are drawn first, then the rows (:func:`stochastic_rows`: the transition P(s' | s, a), the emission
    E(o | s, a) and mu_0), then a random label L(s), a subset of the propositions, for each state.

    Parameters
    ----------
    max_states, max_actions, max_observations, max_propositions : int
        Largest sizes.
    min_propositions, min_states, min_actions, min_observations : int
        Smallest sizes.
    sparse : bool
        Whether probabilities may be exact zeros.
    min_weight, levels : float, int or None
        The weights of the rows (:func:`stochastic_rows`).

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of :class:`~exact.model.pomdp.LabeledPOMDP`.

    Examples
    --------
    >>> from hypothesis import given, settings
    >>> @settings(max_examples=10, derandomize=True, database=None)
    ... @given(labeled_pomdps(max_states=3, max_propositions=1))
    ... def test_names_and_labels(model):
    ...     assert model.states == tuple(f"s{i}" for i in range(len(model.states)))
    ...     assert all(label <= set(model.propositions) for label in model.labels)
    ...     assert abs(model.initial.sum() - 1) < 1e-12
    >>> test_names_and_labels()
    """
    arrays = draw(
        pomdp_arrays(
            max_states=max_states,
            max_actions=max_actions,
            max_observations=max_observations,
            min_states=min_states,
            min_actions=min_actions,
            min_observations=min_observations,
            sparse=sparse,
            min_weight=min_weight,
            levels=levels,
        )
    )
    propositions = tuple(f"p{i}" for i in range(draw(st.integers(min_propositions, max_propositions))))
    labels = []
    for _ in arrays["states"]:
        bits = draw(st.lists(st.booleans(), min_size=len(propositions), max_size=len(propositions)))
        labels.append(frozenset(p for p, bit in zip(propositions, bits, strict=True) if bit))
    return LabeledPOMDP(propositions=propositions, labels=tuple(labels), **arrays)


@st.composite
def products(
    draw: st.DrawFn,
    *,
    max_states: int = 3,
    max_actions: int = 2,
    max_observations: int = 3,
    max_dfa_states: int = 2,
    min_dfa_states: int = 1,
    min_states: int = 1,
    min_actions: int = 1,
    min_observations: int = 1,
    max_propositions: int = 2,
    min_propositions: int = 0,
    sparse: bool = True,
) -> ProductPOMDP:
    """Reachable products of a :func:`labeled_pomdps` model and a :func:`dfas` automaton over its propositions.

    The product (the paper's Definition 4, :func:`~exact.model.product.build_product`) has at most
    ``max_states * max_dfa_states`` states v = (s, q).

    Parameters
    ----------
    max_states, max_actions, max_observations : int
        Largest model (:func:`labeled_pomdps`).
    max_dfa_states, min_dfa_states : int
        Bounds on the DFA's states.
    min_states, min_actions, min_observations, max_propositions, min_propositions : int
        The other sizes of the model.
    sparse : bool
        Whether probabilities may be exact zeros.

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of :class:`~exact.model.product.ProductPOMDP`.

    Examples
    --------
    >>> from hypothesis import given, settings
    >>> @settings(max_examples=10, derandomize=True, database=None)
    ... @given(products(max_states=2, max_dfa_states=2))
    ... def test_at_most_four_states(product):
    ...     assert 1 <= product.n_states <= 4 and product.convention.value == "observe-last"
    >>> test_at_most_four_states()
    """
    model = draw(
        labeled_pomdps(
            max_states=max_states,
            max_actions=max_actions,
            max_observations=max_observations,
            max_propositions=max_propositions,
            min_propositions=min_propositions,
            min_states=min_states,
            min_actions=min_actions,
            min_observations=min_observations,
            sparse=sparse,
        )
    )
    dfa = draw(dfas(model.propositions, max_states=max_dfa_states, min_states=min_dfa_states))
    return build_product(model, dfa)


@st.composite
def product_pomdps(
    draw: st.DrawFn,
    *,
    max_states: int = 4,
    max_actions: int = 2,
    max_observations: int = 3,
    min_states: int = 1,
    min_actions: int = 1,
    min_observations: int = 1,
    sparse: bool = True,
) -> ProductPOMDP:
    """A random :class:`~exact.model.product.ProductPOMDP` drawn directly, without a model or a DFA.

    Its arrays are :func:`pomdp_arrays` (states ``v0..``, sizes in min..max); its final set F and secret set F_sec
    are random masks, each with a state in and a state out whenever there are two states or more (so W_T and Z_T
    are never constant by construction).

    Parameters
    ----------
    max_states, max_actions, max_observations : int
        Largest sizes.
    min_states, min_actions, min_observations : int
        Smallest sizes.
    sparse : bool
        Whether probabilities may be exact zeros.

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of :class:`~exact.model.product.ProductPOMDP` (the default convention, observe-last).

    Examples
    --------
    >>> from hypothesis import given, settings
    >>> @settings(max_examples=10, derandomize=True, database=None)
    ... @given(product_pomdps(min_states=2, max_states=3))
    ... def test_masks_have_both_sides(product):
    ...     assert product.states == tuple(f"v{i}" for i in range(product.n_states))
    ...     assert 0 < product.final.sum() < product.n_states and 0 < product.secret.sum() < product.n_states
    >>> test_masks_have_both_sides()
    """
    arrays = draw(
        pomdp_arrays(
            max_states=max_states,
            max_actions=max_actions,
            max_observations=max_observations,
            min_states=min_states,
            min_actions=min_actions,
            min_observations=min_observations,
            sparse=sparse,
            state_prefix="v",
        )
    )
    final, secret = (np.array(two_sided_mask(draw, len(arrays["states"]))) for _ in ("final", "secret"))
    return ProductPOMDP(final=final, secret=secret, **arrays)


@st.composite
def secret_partitions(draw: st.DrawFn, product: ProductPOMDP, *, max_classes: int = 4) -> SecretPartition:
    """Categorical secrets on ``product``: k in 2..``max_classes`` classes ``c0..``, each state in a random class.

    The secret C is then the class of the last product state v_T (classes may be empty).

    Parameters
    ----------
    product : ProductPOMDP
        The product whose states are classed.
    max_classes : int
        Largest k (at least 2).

    Returns
    -------
    hypothesis.strategies.SearchStrategy
        Of :class:`~exact.model.secret.SecretPartition`.

    Examples
    --------
    >>> from exact import load_example
    >>> product = load_example("type-inference").product
    >>> from hypothesis import given, settings
    >>> @settings(max_examples=10, derandomize=True, database=None)
    ... @given(secret_partitions(product, max_classes=3))
    ... def test_a_class_per_state(secret):
    ...     assert secret.names in (("c0", "c1"), ("c0", "c1", "c2"))
    ...     assert secret.class_of.shape == (product.n_states,) and secret.class_of.max() < len(secret.names)
    >>> test_a_class_per_state()
    """
    k = draw(st.integers(2, max_classes))
    class_of = np.array([draw(st.integers(0, k - 1)) for _ in product.states], dtype=np.intp)
    return SecretPartition(tuple(f"c{i}" for i in range(k)), class_of)
