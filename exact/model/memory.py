"""The memory of a finite-state controller: the last K observations, and the actions each memory state allows.

:func:`last_observations_memory` builds the memory of the paper's controller (Section V): the observation strings of
length at most K, with the update T(x, o) = suffix^{=K}(x . o). :func:`availability_mask` derives a controller's
action mask from a model's per-observation action sets (``available``). The controllers themselves:
:mod:`exact.model.controllers`.
"""

from __future__ import annotations

import itertools
from collections.abc import Hashable, Mapping, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import check_names, whole_number
from ..errors import InvalidArgument, InvalidModel

#: Largest number of memory states :func:`last_observations_memory` builds (sum of O^k, k <= K).
MAX_MEMORY_STATES = 1_000_000


def last_observations_memory(
    observations: Sequence[str], memory: int, *, initial_observation: str | None = None
) -> tuple[tuple[tuple[str, ...], ...], NDArray[np.intp], int]:
    """``(names, update, initial)``: the memory of the last ``memory`` (= K >= 0) observations.

    Memory states are the observation strings of length <= K, ordered by length, then lexicographically in the
    order of ``observations`` (for 7 observations and K = 2: the empty string, 7 singles, 49 pairs = 57 states);
    ``names[x]`` is a tuple of observation names, ``update[x, o]`` = T(x, o) = suffix^{=K}(x . o), and
    ``initial`` = x_0, the empty string, or T((), o) when ``initial_observation`` o is known before the first action.
    Raises :class:`~exact.errors.InvalidArgument` beyond :data:`MAX_MEMORY_STATES` states, and
    :class:`~exact.errors.InvalidModel` for an unknown initial observation.
    """
    K = whole_number(memory, "memory length K", least=0)
    observations = check_names("observation", observations)
    n_obs = len(observations)
    count, layer = 1, 1
    for _ in range(K):
        layer *= n_obs
        count += layer
        if count > MAX_MEMORY_STATES:
            raise InvalidArgument(
                f"memory length K = {K} over {n_obs} observations gives more than {MAX_MEMORY_STATES} memory "
                f"states; use a smaller K"
            )
    words = [w for k in range(K + 1) for w in itertools.product(range(n_obs), repeat=k)]
    # The word w of length k has index offset[k] + (w read as a base-O number): appending o gives the number
    # n * O + o at length k + 1, or, at length K, (n mod O^(K-1)) * O + o (the oldest observation drops out).
    offset = np.cumsum([0] + [n_obs**k for k in range(K + 1)])
    update = np.zeros((len(words), n_obs), dtype=np.intp)
    for k in range(K + 1):
        n = np.arange(n_obs**k)[:, None]
        if K == 0:
            target = np.zeros((1, n_obs), dtype=np.intp)
        elif k < K:
            target = offset[k + 1] + n * n_obs + np.arange(n_obs)
        else:
            target = offset[K] + (n % n_obs ** (K - 1)) * n_obs + np.arange(n_obs)
        update[offset[k] : offset[k + 1]] = target
    names = tuple(tuple(observations[o] for o in w) for w in words)
    initial = 0
    if initial_observation is not None:
        _check_observation(initial_observation, observations)
        initial = int(update[0, observations.index(initial_observation)])
    return names, update, initial


def _check_observation(observation: str, observations: Sequence[str]) -> None:
    """Refuse an initial observation that is not one of ``observations``."""
    if observation not in observations:
        raise InvalidModel(
            f"initial observation {observation!r} is not an observation (observations: {', '.join(observations)})"
        )


def checked_mask(given: ArrayLike, memory_names: Sequence[Hashable], actions: Sequence[str]) -> NDArray[np.bool_]:
    """``given`` as a read-only boolean (memory states, actions) array with at least one True per row."""
    mask = np.asarray(given)
    if mask.shape != (len(memory_names), len(actions)) or mask.dtype != bool:
        raise InvalidModel(
            f"action_mask must be a boolean array of shape (memory states, actions) = "
            f"{(len(memory_names), len(actions))}; got {mask.dtype} {mask.shape}"
        )
    empty = np.flatnonzero(~mask.any(axis=1))
    if empty.size:
        raise InvalidModel(f"action_mask leaves memory {memory_names[int(empty[0])]!r} without any action")
    mask = mask.copy()
    mask.setflags(write=False)
    return mask


def availability_mask(
    memory_update: ArrayLike,
    initial_memory: int,
    observations: Sequence[str],
    actions: Sequence[str],
    available: Mapping[str, Sequence[str]] | None,
    *,
    initial_observation: str | None = None,
    memory_names: Sequence[Hashable] | None = None,
) -> NDArray[np.bool_] | None:
    """The action mask of a controller on a model with per-observation action sets.

    ``available[o]`` lists the actions available right after observation ``o`` was emitted (an observation not
    listed allows every action). A memory state x can follow every observation o with T(x', o) = x for some x';
    the initial memory x_0 also stands for the start, where ``initial_observation`` (if given) is known and every
    action is available otherwise. The rule: m[x, a] = 1 iff ``a`` is available after every observation x can
    follow (and at the start, if x = x_0): the controller may be in any state those observations lead to, so only
    actions available in all of them are safe. For the last-K controller with K >= 1 this is available[last
    observation of x]; for K = 0 it is the intersection over all observations. Returns None when ``available`` is
    None; raises :class:`InvalidModel` naming the observations when a memory state is left with no action.
    """
    if available is None:
        return None
    actions = tuple(actions)
    update = np.asarray(memory_update)
    X = update.shape[0]
    names = memory_names if memory_names is not None else tuple(range(X))
    allowed = np.array([[a in available.get(o, actions) for a in actions] for o in observations], dtype=bool)
    mask = np.ones((X, len(actions)), dtype=bool)
    for i in range(len(observations)):  # vectorised over memory states: every x that observation i leads to
        mask[np.unique(update[:, i])] &= allowed[i]
    if initial_observation is not None:
        if initial_observation not in observations:
            raise InvalidModel(
                f"initial observation {initial_observation!r} is not an observation "
                f"(observations: {', '.join(observations)})"
            )
        mask[initial_memory] &= allowed[list(observations).index(initial_observation)]
    empty = np.flatnonzero(~mask.any(axis=1))
    if empty.size:
        x = int(empty[0])
        seen = [o for i, o in enumerate(observations) if (update[:, i] == x).any()]
        seen += [initial_observation] if x == initial_memory and initial_observation else []
        raise InvalidModel(
            f"no action is available in memory {names[x]!r}: it follows observations {', '.join(map(repr, seen))}, "
            f"whose available actions have none in common (controller actions: {', '.join(actions)}); the "
            f"controller cannot tell these observations apart: give it more memory (K >= 1)"
        )
    return mask


__all__ = ["MAX_MEMORY_STATES", "availability_mask", "checked_mask", "last_observations_memory"]
