"""Finite-state controllers (paper, Section V): pi = <X, O, A, T, psi_theta, x_0>.

What every controller provides (the :class:`FiniteStateController` protocol), and all the engines use:

- ``actions``: the names of the product actions it chooses among (a subset of the product's actions, in its own order);
- ``n_memory``, ``initial_memory`` (x_0) and ``memory_update[x, o]`` = T(x, o), a deterministic update on the
  observation index ``o`` of the product;
- ``parameter_shape`` and ``action_probabilities(theta)[x, a]`` = psi_theta(a | x);
- ``score_gradient(theta, weights)`` = sum_{x,a} weights[x, a] * grad_theta log psi_theta(a | x), an array of
  ``parameter_shape`` (optionally also ``score_gradients(theta, [w1, w2, ...], psi=psi)``, the same for several
  tables at once given ``psi = action_probabilities(theta)``, which the compiled graph uses when present).
  Every gradient in the paper (Lemma 1, Props. 3 and 5) is of this form once the sum over
  sequences has been grouped by the (memory, action) pairs the sequences pass through.

The action at step t is drawn with the memory of o_0..o_{t-1}: x_t = T(...T(x_0, o_0)..., o_{t-1}).

Action availability (optional): a controller may carry ``action_mask[x, a]`` (boolean, shape
``(n_memory, n_actions)``; absent means every entry True). A masked action has probability exactly 0 in that memory
state, so the engines give it no mass and its gradient is 0. :func:`availability_mask` derives the mask from a
model's ``available`` table (observation -> actions available right after that observation was emitted).
"""

from __future__ import annotations

import itertools
import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Protocol

import numpy as np

from .._validation import check_names, parameter_array, whole_number
from ..errors import InvalidArgument, InvalidModel
from .pomdp import ROW_SUM_TOLERANCE

#: Largest number of memory states :func:`last_observations_controller` builds (sum of O^k, k <= K).
MAX_MEMORY_STATES = 1_000_000


class FiniteStateController(Protocol):
    actions: tuple[str, ...]
    # optional: action_mask, a boolean (n_memory, n_actions) array; psi(a|x) = 0 where it is False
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
    action ``actions[a]``. theta = 0 is the uniform policy (over the available actions).

    With ``action_mask`` (boolean, same shape, at least one True per row) the softmax ranges over the available
    actions only: psi_theta(a|x) = m[x,a] exp(theta[x,a]) / sum_b m[x,b] exp(theta[x,b]); masked entries of theta
    are ignored and get gradient 0.
    """

    memory_names: tuple
    actions: tuple[str, ...]
    observations: tuple[str, ...]
    memory_update: np.ndarray
    initial_memory: int = 0
    action_mask: np.ndarray | None = None
    #: what a row of psi is indexed by: the controller's memory (observations) or the product state (state)
    reads = "observations"
    _row_kind = "memory"

    def __post_init__(self) -> None:
        actions = check_names("controller action", self.actions)
        observations = check_names("controller observation", self.observations)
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
        if self.action_mask is not None:
            object.__setattr__(self, "action_mask", _checked_mask(self.action_mask, names, actions))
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
        if not (type(table) is np.ndarray and table.dtype == np.float64):  # the engines' own arrays skip this
            table = parameter_array(table, what)
        if table.shape != self.parameter_shape:
            raise InvalidArgument(
                f"{what} has shape {table.shape}; this controller expects {self.parameter_shape} "
                f"= ({self._row_kind} states, actions)"
            )
        if not np.isfinite(table).all():
            x, a = np.argwhere(~np.isfinite(table))[0]
            raise InvalidArgument(
                f"{what}[{x}, {a}] ({self._row_kind} {self.memory_names[x]!r}, action {self.actions[a]!r}) is "
                f"{table[x, a]} (must be finite)"
            )
        return table

    def action_probabilities(self, theta: np.ndarray) -> np.ndarray:
        """psi_theta(a|x) for all (x, a), shape ``(n_memory, n_actions)`` (paper, Section V)."""
        theta = self.check_parameters(theta)
        if self.action_mask is None:
            z = np.exp(theta - theta.max(axis=1, keepdims=True))
        else:
            masked = np.where(self.action_mask, theta, -np.inf)
            z = np.exp(masked - masked.max(axis=1, keepdims=True))  # exactly 0 where masked
        return z / z.sum(axis=1, keepdims=True)

    def score_gradient(self, theta: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """sum_{x,a} weights[x,a] grad_theta log psi(a|x); for the softmax,
        d log psi(a|x) / d theta[x, b] = 1[a = b] - psi(b|x), hence ``W[x,b] - psi(b|x) * sum_a W[x,a]``
        (0 at masked entries, which no sequence passes through)."""
        return self.score_gradients(theta, [weights])[0]

    def score_gradients(self, theta: np.ndarray, weights, *, psi: np.ndarray | None = None) -> np.ndarray:
        """:meth:`score_gradient` for several weight tables at once (a sequence of them, or an array with a leading
        axis), theta checked and psi computed once: the engines need two (H and P) per evaluation. ``psi``: this
        controller's ``action_probabilities(theta)``, passed by an engine that has just computed it together with
        weight tables it built itself (then neither theta nor the tables are checked again)."""
        if psi is None:
            psi = self.action_probabilities(theta)
            tables = np.stack([self._check_table(w, "weights") for w in weights])
        else:
            tables = np.stack(weights)
        grad = tables - psi * tables.sum(axis=2, keepdims=True)
        return grad if self.action_mask is None else np.where(self.action_mask, grad, 0.0)

    def outside_action_score(self, theta: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """sum_x weights[x] * "grad log psi(e|x)" for an action e outside the controller's actions, computed as the
        authors' code does (the indicator 1[e = b] is 0 for every real action b): ``-psi(b|x) * weights[x]``.
        This is their spurious term (docs/conventions.md); it is no gradient of anything."""
        psi = self.action_probabilities(theta)
        weights = np.asarray(weights, dtype=float)
        if weights.shape != (self.n_memory,):
            raise InvalidModel(f"weights has shape {weights.shape}; expected ({self.n_memory},) = (memory states,)")
        return -psi * weights[:, None]


class StateController(SoftmaxController):
    """A softmax policy on the product state (an MDP policy: the controller knows where it is, the observer does
    not), psi_theta(a | v) = exp(theta[v, a]) / sum_b exp(theta[v, b]). ``theta`` has shape
    ``(states, actions)``, row v = ``state_names[v]`` = the product's state v. Its rows are the product's states, not
    a memory: ``reads == "state"``, and the observer's posterior depends on theta (psi(a | v) does not cancel), so
    only the per-call engines (:mod:`exact.engines.percall`) evaluate it; the others refuse it. Build it with
    :func:`state_controller`."""

    reads = "state"
    _row_kind = "state"

    @property
    def state_names(self) -> tuple:
        return self.memory_names


def state_controller(product, actions: Sequence[str] | None = None) -> StateController:
    """The softmax :class:`StateController` psi_theta(a | v) on ``product``'s states over ``actions`` (default: the
    product's actions); theta = 0 is uniform."""
    states = tuple(product.states)
    return StateController(
        memory_names=states,
        actions=tuple(product.actions if actions is None else actions),
        observations=tuple(product.observations),
        memory_update=np.zeros((len(states), len(product.observations)), dtype=np.intp),
    )


def controller_reads(controller) -> str:
    """What the controller's rows of psi are indexed by: ``"observations"`` (its memory, a function of the
    observations: every finite-state controller) or ``"state"`` (the product state: :class:`StateController`)."""
    return getattr(controller, "reads", "observations")


def _checked_mask(mask, memory_names: Sequence, actions: Sequence[str]) -> np.ndarray:
    """``mask`` as a read-only boolean (memory states, actions) array with at least one True per row."""
    mask = np.asarray(mask)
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
    memory_update: np.ndarray,
    initial_memory: int,
    observations: Sequence[str],
    actions: Sequence[str],
    available: dict | None,
    *,
    initial_observation: str | None = None,
    memory_names: Sequence | None = None,
) -> np.ndarray | None:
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


def last_observations_controller(
    observations: Sequence[str],
    actions: Sequence[str],
    memory: int,
    *,
    available: dict | None = None,
    initial_observation: str | None = None,
) -> SoftmaxController:
    """The paper's controller: memory = the last ``memory`` (= K >= 0) observations, softmax output.

    Memory states are the observation strings of length <= K, ordered by length, then lexicographically in the
    order of ``observations`` (for 7 observations and K = 2: the empty string, 7 singles, 49 pairs = 57 states).
    Each memory name is a tuple of observation names. T(x, o) = suffix^{=K}(x . o).

    ``initial_observation``: an observation known before the first action (Storm's models, where the agent sees
    its initial state's observation): x_0 = T((), o) instead of the empty string. ``available``: per-observation
    action sets, turned into ``action_mask`` by :func:`availability_mask`.
    """
    K = whole_number(memory, "memory length K", least=0)
    observations = check_names("observation", observations)
    O = len(observations)
    count, layer = 1, 1
    for _ in range(K):
        layer *= O
        count += layer
        if count > MAX_MEMORY_STATES:
            break
    if count > MAX_MEMORY_STATES:
        raise InvalidArgument(
            f"memory length K = {K} over {O} observations gives more than {MAX_MEMORY_STATES} memory states; "
            f"use a smaller K"
        )
    words = [w for k in range(K + 1) for w in itertools.product(range(O), repeat=k)]
    # The word w of length k has index offset[k] + (w read as a base-O number): appending o gives the number
    # n * O + o at length k + 1, or, at length K, (n mod O^(K-1)) * O + o (the oldest observation drops out).
    offset = np.cumsum([0] + [O**k for k in range(K + 1)])
    update = np.zeros((len(words), O), dtype=np.intp)
    for k in range(K + 1):
        n = np.arange(O**k)[:, None]
        if K == 0:
            target = np.zeros((1, O), dtype=np.intp)
        elif k < K:
            target = offset[k + 1] + n * O + np.arange(O)
        else:
            target = offset[K] + (n % O ** (K - 1)) * O + np.arange(O)
        update[offset[k] : offset[k + 1]] = target
    names = tuple(tuple(observations[o] for o in w) for w in words)
    initial = 0
    if initial_observation is not None:
        if initial_observation not in observations:
            raise InvalidModel(
                f"initial observation {initial_observation!r} is not an observation "
                f"(observations: {', '.join(observations)})"
            )
        initial = int(update[0, observations.index(initial_observation)])
    mask = availability_mask(
        update, initial, observations, actions, available, initial_observation=initial_observation, memory_names=names
    )
    return SoftmaxController(
        memory_names=names,
        actions=tuple(actions),
        observations=observations,
        memory_update=update,
        initial_memory=initial,
        action_mask=mask,
    )


def _table_entry(p, what: str):
    """One action probability as given: a rational (Fraction, int, sympy Rational) as an exact Fraction, anything
    else as a float; negative or non-finite values raise :class:`InvalidModel` naming ``what``."""
    if isinstance(p, numbers.Rational) and not isinstance(p, bool):
        value = Fraction(p.numerator, p.denominator)
    elif isinstance(p, numbers.Real) and not isinstance(p, bool):
        value = float(p)
    else:
        raise InvalidModel(f"{what} is {p!r}; an action probability must be a number")
    if not (math.isfinite(value) and value >= 0):
        raise InvalidModel(f"{what} is {p!r} (must be a finite number >= 0)")
    return value


@dataclass(frozen=True, eq=False)
class TabularController:
    """Fixed action probabilities, psi(a_i | x) = ``probabilities[x][i]``, on the memory structure of
    ``structure`` (any controller: its memory states, update T(x, o), initial memory x_0 and actions are reused as they are).

    No parameters: ``parameter_shape`` is ``(0,)``, theta is the empty array (:meth:`zero_parameters`), and every
    gradient is empty. Rational entries (``Fraction``, ``int``, sympy ``Rational``) are stored as exact Fractions
    and a row of them must sum to exactly 1; a row holding a float must sum to 1 within ``ROW_SUM_TOLERANCE``. The
    rational engine (:mod:`exact.engines.rational`) reads the Fractions and refuses the floats.
    """

    structure: FiniteStateController
    probabilities: tuple

    def __post_init__(self) -> None:
        names = self.memory_names
        width = len(self.structure.actions)
        try:
            rows = [tuple(row) for row in self.probabilities]
        except TypeError:
            raise InvalidModel(
                "probabilities must be a table of rows (memory states x actions); got "
                f"{type(self.probabilities).__name__}"
            ) from None
        if len(rows) != self.structure.n_memory:
            raise InvalidModel(f"probabilities have {len(rows)} rows; the memory has {self.structure.n_memory} states")
        table = []
        checked: dict = {}  # a row as given (each entry with its type, so 1 and 1.0 differ) -> the row as stored
        mask = self.action_mask
        for x, row in enumerate(rows):
            if len(row) != width:
                raise InvalidModel(
                    f"probabilities row of memory {names[x]!r} has {len(row)} entries; the controller "
                    f"has {width} actions"
                )
            try:
                key = tuple((type(p), p) for p in row)
                stored = checked.get(key)
            except TypeError:  # an unhashable entry: checked (and refused) below
                key, stored = None, None
            if stored is None:
                stored = self._checked_row(row, names[x])
                if key is not None:
                    checked[key] = stored
            if mask is not None:
                for a in np.flatnonzero(~mask[x]):
                    if stored[a] != 0:
                        raise InvalidModel(
                            f"psi({self.structure.actions[a]!r} | memory {names[x]!r}) is {stored[a]}, "
                            f"but that action is not available there (it must be 0)"
                        )
            table.append(stored)
        object.__setattr__(self, "probabilities", tuple(table))

    def _checked_row(self, row: tuple, name) -> tuple:
        """One row's entries as stored (:func:`_table_entry`), checked to sum to 1 (exactly for Fractions)."""
        row = tuple(_table_entry(p, f"psi({a!r} | memory {name!r})") for p, a in zip(row, self.structure.actions))
        exact = all(isinstance(p, Fraction) for p in row)
        total = sum(row)
        if (total != 1) if exact else not abs(total - 1.0) <= ROW_SUM_TOLERANCE:
            rule = "exactly 1" if exact else f"1 within {ROW_SUM_TOLERANCE}"
            raise InvalidModel(f"the action probabilities of memory {name!r} sum to {total} (must be {rule})")
        return row

    @classmethod
    def uniform(cls, memory: FiniteStateController) -> TabularController:
        """psi(a | x) = 1/|A(x)| exactly over the actions A(x) available in each memory state (all of them without an
        ``action_mask``): the softmax policy at theta = 0."""
        mask = getattr(memory, "action_mask", None)
        if mask is None:
            share = Fraction(1, len(memory.actions))
            return cls(memory, ((share,) * len(memory.actions),) * memory.n_memory)
        return cls(memory, tuple(tuple(Fraction(int(m), int(row.sum())) for m in row) for row in mask))

    @classmethod
    def from_softmax(cls, controller: SoftmaxController, theta) -> TabularController:
        """The softmax policy at ``theta`` as exact fractions, which exist when every row of theta is constant
        (psi(.|x) = 1/|A| there); another row raises :class:`InvalidModel` naming it."""
        theta = controller.check_parameters(theta)
        mask = controller.action_mask
        if mask is not None:
            theta = np.where(mask, theta, np.nan)
        varying = np.flatnonzero(np.nanmax(theta, axis=1) != np.nanmin(theta, axis=1))
        if varying.size:
            x = int(varying[0])
            raise InvalidModel(
                f"theta row {x} (memory {controller.memory_names[x]!r}) is not constant, so its softmax probabilities "
                f"exp(theta[x, a]) / sum_b exp(theta[x, b]) are not rational; exact arithmetic needs rational action "
                f"probabilities (give a TabularController, or a theta whose rows are constant)"
            )
        return cls.uniform(controller)

    @property
    def actions(self) -> tuple[str, ...]:
        return self.structure.actions

    @property
    def n_memory(self) -> int:
        return self.structure.n_memory

    @property
    def initial_memory(self) -> int:
        return self.structure.initial_memory

    @property
    def memory_update(self) -> np.ndarray:
        return self.structure.memory_update

    @property
    def reads(self) -> str:
        """The rows' meaning, the memory controller's (:func:`controller_reads`): a table on a
        :class:`StateController` is a fixed policy on the product's states."""
        return controller_reads(self.structure)

    @property
    def action_mask(self) -> np.ndarray | None:
        """The memory controller's action mask (None: every action available)."""
        return getattr(self.structure, "action_mask", None)

    @property
    def memory_names(self) -> tuple:
        return getattr(self.structure, "memory_names", None) or tuple(range(self.structure.n_memory))

    @property
    def parameter_shape(self) -> tuple[int]:
        return (0,)

    def zero_parameters(self) -> np.ndarray:
        """The empty parameter array (the table has no parameters)."""
        return np.zeros(self.parameter_shape)

    def _check_no_parameters(self, theta) -> None:
        if np.size(theta) != 0:
            raise InvalidArgument(
                f"a TabularController has no parameters; theta must be empty (zero_parameters()), "
                f"got shape {np.shape(theta)}"
            )

    def action_probabilities(self, theta=None) -> np.ndarray:
        """psi(a|x) as a float array of shape ``(n_memory, n_actions)``."""
        if theta is not None:
            self._check_no_parameters(theta)
        return np.array([[float(p) for p in row] for row in self.probabilities])

    def score_gradient(self, theta, weights) -> np.ndarray:
        """The gradient with respect to no parameters: the empty array."""
        self._check_no_parameters(theta)
        return np.zeros(self.parameter_shape)

    def score_gradients(self, theta, weights, *, psi: np.ndarray | None = None) -> np.ndarray:
        """:meth:`score_gradient` for several weight tables: a stack of empty arrays (``psi`` is not needed)."""
        self._check_no_parameters(theta)
        return np.zeros((len(weights),) + self.parameter_shape)
