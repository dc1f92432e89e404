"""Finite-state controllers (paper, Section V): pi = <X, O, A, T, psi_theta, x_0>.

What every controller provides (the :class:`FiniteStateController` protocol), and all the engines use:

- ``actions``: the names of the product actions it chooses among (a subset of the product's actions, in its own order);
- ``n_memory``, ``initial_memory`` (x_0) and ``memory_update[x, o]`` = T(x, o), a deterministic update on the
  observation index ``o`` of the product;
- ``parameter_shape`` and ``action_probabilities(theta)[x, a]`` = psi_theta(a | x);
- ``score_gradient(theta, weights)`` = sum_{x,a} weights[x, a] * grad_theta log psi_theta(a | x), an array of
  ``parameter_shape``. Every gradient in the paper (Lemma 1, Props. 3 and 5) is of this form once the sum over
  sequences has been grouped by the (memory, action) pairs the sequences pass through.

The action at step t is drawn with the memory of o_0..o_{t-1}: x_t = T(...T(x_0, o_0)..., o_{t-1}).
"""

from __future__ import annotations

import itertools
import numbers
from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np

from .errors import InvalidModel
from .model import _float_array, _names

#: Largest number of memory states :func:`last_observations_controller` builds (sum of O^k, k <= K).
MAX_MEMORY_STATES = 1_000_000


class FiniteStateController(Protocol):
    actions: tuple[str, ...]
    n_memory: int
    initial_memory: int
    memory_update: np.ndarray
    parameter_shape: tuple[int, ...]

    def action_probabilities(self, theta: np.ndarray) -> np.ndarray: ...

    def score_gradient(self, theta: np.ndarray, weights: np.ndarray) -> np.ndarray: ...

    # optional, for the authors' biased estimator only: outside_action_score(theta, weights_per_memory)


@dataclass(frozen=True, eq=False)
class SoftmaxController:
    """A finite-state controller with a softmax output, psi_theta(a|x) = exp(theta[x, a]) / sum_b exp(theta[x, b]).

    ``theta`` has shape ``(n_memory, n_actions)``: row ``x`` is the memory state ``memory_names[x]``, column ``a`` the
    action ``actions[a]``. theta = 0 is the uniform policy.
    """

    memory_names: tuple
    actions: tuple[str, ...]
    observations: tuple[str, ...]
    memory_update: np.ndarray
    initial_memory: int = 0

    def __post_init__(self) -> None:
        actions = _names("controller action", self.actions)
        observations = _names("controller observation", self.observations)
        names = tuple(self.memory_names)
        if not names:
            raise InvalidModel("a controller needs at least one memory state")
        seen: set = set()
        for name in names:
            if name in seen:
                raise InvalidModel(f"memory state {name!r} is declared twice")
            seen.add(name)
        X, O = len(names), len(observations)
        update = np.asarray(self.memory_update)
        if update.shape != (X, O):
            raise InvalidModel(
                f"memory_update has shape {update.shape}; expected (memory states, observations) = {(X, O)}"
            )
        if not np.issubdtype(update.dtype, np.integer):
            raise InvalidModel(f"memory_update must hold integer memory indices; got dtype {update.dtype}")
        outside = (update < 0) | (update >= X)
        if outside.any():
            x, o = (int(i) for i in np.argwhere(outside)[0])
            raise InvalidModel(
                f"memory_update[{x}, {o}] (memory {names[x]!r}, observation {observations[o]!r}) is {update[x, o]}, "
                f"not one of the {X} memory indices 0..{X - 1}"
            )
        initial = self.initial_memory
        if isinstance(initial, bool) or not isinstance(initial, (int, np.integer)) or not 0 <= initial < X:
            raise InvalidModel(f"initial_memory {initial!r} is not one of the {X} memory indices 0..{X - 1}")
        update = update.astype(np.intp)
        update.setflags(write=False)
        object.__setattr__(self, "memory_update", update)
        object.__setattr__(self, "actions", actions)
        object.__setattr__(self, "observations", observations)
        object.__setattr__(self, "memory_names", names)
        object.__setattr__(self, "initial_memory", int(initial))

    @property
    def n_memory(self) -> int:
        return len(self.memory_names)

    @property
    def parameter_shape(self) -> tuple[int, int]:
        return (self.n_memory, len(self.actions))

    def zero_parameters(self) -> np.ndarray:
        """theta = 0: the uniform policy, the default start."""
        return np.zeros(self.parameter_shape)

    def check_parameters(self, theta) -> np.ndarray:
        """theta as a float array, checked to have :attr:`parameter_shape` and finite entries."""
        return self._check_table(theta, "theta")

    def _check_table(self, table, what: str) -> np.ndarray:
        table = _float_array(table, what)
        if table.shape != self.parameter_shape:
            raise InvalidModel(
                f"{what} has shape {table.shape}; this controller expects {self.parameter_shape} "
                f"= (memory states, actions)"
            )
        if not np.all(np.isfinite(table)):
            x, a = np.argwhere(~np.isfinite(table))[0]
            raise InvalidModel(
                f"{what}[{x}, {a}] (memory {self.memory_names[x]!r}, action {self.actions[a]!r}) is "
                f"{table[x, a]} (must be finite)"
            )
        return table

    def action_probabilities(self, theta: np.ndarray) -> np.ndarray:
        """psi_theta(a|x) for all (x, a), shape ``(n_memory, n_actions)`` (paper, Section V)."""
        theta = self.check_parameters(theta)
        z = np.exp(theta - theta.max(axis=1, keepdims=True))
        return z / z.sum(axis=1, keepdims=True)

    def score_gradient(self, theta: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """sum_{x,a} weights[x,a] grad_theta log psi(a|x); for the softmax,
        d log psi(a|x) / d theta[x, b] = 1[a = b] - psi(b|x), hence ``W[x,b] - psi(b|x) * sum_a W[x,a]``."""
        psi = self.action_probabilities(theta)
        weights = self._check_table(weights, "weights")
        return weights - psi * weights.sum(axis=1, keepdims=True)

    def outside_action_score(self, theta: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """sum_x weights[x] * "grad log psi(e|x)" for an action e outside the controller's actions, computed as the
        authors' code does (the indicator 1[e = b] is 0 for every real action b): ``-psi(b|x) * weights[x]``.
        This is their spurious term (spec DIFF 8); it is no gradient of anything."""
        psi = self.action_probabilities(theta)
        weights = np.asarray(weights, dtype=float)
        if weights.shape != (self.n_memory,):
            raise InvalidModel(f"weights has shape {weights.shape}; expected ({self.n_memory},) = (memory states,)")
        return -psi * weights[:, None]


def last_observations_controller(
    observations: Sequence[str], actions: Sequence[str], memory: int
) -> SoftmaxController:
    """The paper's controller: memory = the last ``memory`` (= K >= 0) observations, softmax output.

    Memory states are the observation strings of length <= K, ordered by length, then lexicographically in the
    order of ``observations`` (for 7 observations and K = 2: the empty string, 7 singles, 49 pairs = 57 states).
    Each memory name is a tuple of observation names. T(x, o) = suffix^{=K}(x . o).
    """
    if isinstance(memory, bool) or not isinstance(memory, numbers.Real) or not float(memory).is_integer() or memory < 0:
        raise InvalidModel(f"memory length K must be a whole number >= 0; got {memory!r}")
    K = int(memory)
    observations = _names("observation", observations)
    O = len(observations)
    count, layer = 1, 1
    for _ in range(K):
        layer *= O
        count += layer
        if count > MAX_MEMORY_STATES:
            break
    if count > MAX_MEMORY_STATES:
        raise InvalidModel(
            f"memory length K = {K} over {O} observations gives more than {MAX_MEMORY_STATES} memory states; "
            f"use a smaller K"
        )
    words = [w for k in range(K + 1) for w in itertools.product(range(O), repeat=k)]
    index = {w: i for i, w in enumerate(words)}
    update = np.zeros((len(words), O), dtype=np.intp)
    for w, i in index.items():
        for o in range(O):
            nxt = (w + (o,))[-K:] if K > 0 else ()
            update[i, o] = index[nxt]
    names = tuple(tuple(observations[o] for o in w) for w in words)
    return SoftmaxController(memory_names=names, actions=tuple(actions), observations=observations, memory_update=update)
