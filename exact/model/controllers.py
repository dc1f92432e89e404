"""Finite-state controllers (paper, Section V): pi = <X, O, A, T, psi_theta, x_0>.

What every controller provides is the :class:`FiniteStateController` protocol; the engines, estimators and
optimizers accept anything of that shape. Here: the softmax controller (:class:`SoftmaxController`, built as the
paper's last-K-observations controller by :func:`last_observations_controller`), the softmax policy on the product
state (:class:`StateController`, :func:`state_controller`) and fixed action probabilities
(:class:`TabularController`). The memory structures and action masks: :mod:`exact.model.memory`.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import check_names, parameter_array
from ..errors import InvalidArgument, InvalidModel
from .memory import availability_mask, checked_mask, last_observations_memory
from .pomdp import TabularPOMDP


class FiniteStateController(Protocol):
    """What every finite-state controller provides, and all the engines use (paper, Section V).

    The action at step t is drawn with the memory of o_0..o_{t-1}::

        x_0 = initial_memory,   x_{t+1} = T(x_t, o_t) = memory_update[x_t, o_t],   a_t ~ psi_theta(. | x_t)

    and every gradient in the paper (Lemma 1, Props. 3 and 5) is, once the sum over sequences is grouped by the
    (memory, action) pairs the sequences pass through, of the form returned by :meth:`score_gradient`.

    Attributes
    ----------
    actions : tuple of str
        The product actions the controller chooses among (a subset of the product's, in its own order).
    n_memory : int
        The number of memory states.
    initial_memory : int
        x_0.
    memory_update : ndarray of int, shape (n_memory, n_observations)
        T(x, o), a deterministic update on the product's observation index.
    parameter_shape : tuple of int
        The shape of theta.

    Notes
    -----
    Optional members: ``action_mask[x, a]`` (boolean, shape ``(n_memory, n_actions)``; absent means every entry
    True: a masked action has probability exactly 0 and gradient 0), and ``score_gradients(theta, [w1, w2, ...],
    psi=psi)``, :meth:`score_gradient` for several tables at once, which the compiled graph uses when present.

    Examples
    --------
    :class:`SoftmaxController` is one:

    >>> import numpy as np
    >>> from exact import last_observations_controller
    >>> controller = last_observations_controller(("o0", "o1"), ("a", "b"), 1)
    >>> controller.n_memory, controller.initial_memory, controller.parameter_shape
    (3, 0, (3, 2))
    >>> controller.action_probabilities(np.zeros(controller.parameter_shape))[0].tolist()
    [0.5, 0.5]
    """

    @property
    def actions(self) -> tuple[str, ...]: ...

    @property
    def n_memory(self) -> int: ...

    @property
    def initial_memory(self) -> int: ...

    @property
    def memory_update(self) -> NDArray[np.intp]: ...

    @property
    def parameter_shape(self) -> tuple[int, ...]: ...

    def zero_parameters(self) -> NDArray[np.float64]:
        """theta = 0, an array of ``parameter_shape`` (the default start)."""
        ...

    def check_parameters(self, theta: ArrayLike) -> NDArray[np.float64]:
        """theta as a float array, checked to be a valid parameter of this controller."""
        ...

    def action_probabilities(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """psi_theta(a | x) for all (x, a), shape ``(n_memory, n_actions)``."""
        ...

    def score_gradient(self, theta: NDArray[np.float64], weights: NDArray[np.float64]) -> NDArray[np.float64]:
        """sum_{x,a} weights[x, a] grad_theta log psi_theta(a | x), an array of ``parameter_shape``."""
        ...


@dataclass(frozen=True, eq=False)
class SoftmaxController:
    """A finite-state controller with a softmax output (paper, Section V).

    ::

        psi_theta(a | x) = m[x, a] exp(theta[x, a]) / sum_b m[x, b] exp(theta[x, b])

    with m = ``action_mask`` (all ones without one). ``theta`` has shape ``(n_memory, n_actions)``: row ``x`` is the
    memory state ``memory_names[x]``, column ``a`` the action ``actions[a]``; theta = 0 is the uniform policy over
    the available actions, and masked entries of theta are ignored and get gradient 0.

    Parameters
    ----------
    memory_names : sequence
        One distinct name per memory state (the last-K controller's are tuples of observation names).
    actions, observations : sequence of str
        The actions chosen among, and the product's observations.
    memory_update : array_like of int, shape (n_memory, n_observations)
        T(x, o), memory indices.
    initial_memory : int, optional
        x_0 (default 0).
    action_mask : array_like of bool, optional
        Shape ``(n_memory, n_actions)``, at least one True per row.

    Raises
    ------
    InvalidModel
        If a name is repeated, a shape is wrong, or an index is out of range.

    Examples
    --------
    One memory state that never changes, two actions:

    >>> import numpy as np
    >>> from exact import SoftmaxController
    >>> controller = SoftmaxController(
    ...     memory_names=("x",), actions=("a", "b"), observations=("o",), memory_update=np.array([[0]])
    ... )
    >>> psi = controller.action_probabilities(np.array([[np.log(3.0), 0.0]]))
    >>> [round(float(p), 6) for p in psi[0]]
    [0.75, 0.25]
    >>> controller.score_gradient(np.zeros((1, 2)), np.array([[1.0, 0.0]])).tolist()
    [[0.5, -0.5]]
    """

    memory_names: tuple[Hashable, ...]
    actions: tuple[str, ...]
    observations: tuple[str, ...]
    memory_update: NDArray[np.intp]
    initial_memory: int = 0
    action_mask: NDArray[np.bool_] | None = None
    #: what a row of psi is indexed by: the controller's memory (observations) or the product state (state)
    reads = "observations"
    _row_kind = "memory"

    def __post_init__(self) -> None:
        actions = check_names("controller action", self.actions)
        observations = check_names("controller observation", self.observations)
        names = tuple(self.memory_names)
        if not names:
            raise InvalidModel("a controller needs at least one memory state")
        seen: set[Hashable] = set()
        for name in names:
            if name in seen:
                raise InvalidModel(f"memory state {name!r} is declared twice")
            seen.add(name)
        X = len(names)
        update = np.asarray(self.memory_update)
        if update.shape != (X, len(observations)):
            raise InvalidModel(
                f"memory_update has shape {update.shape}; expected (memory states, observations) = "
                f"{(X, len(observations))}"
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
            object.__setattr__(self, "action_mask", checked_mask(self.action_mask, names, actions))
        object.__setattr__(self, "memory_update", update)
        object.__setattr__(self, "actions", actions)
        object.__setattr__(self, "observations", observations)
        object.__setattr__(self, "memory_names", names)
        object.__setattr__(self, "initial_memory", int(initial))

    @property
    def n_memory(self) -> int:
        """The number of memory states."""
        return len(self.memory_names)

    @property
    def parameter_shape(self) -> tuple[int, int]:
        """The shape of theta, ``(n_memory, n_actions)``."""
        return (self.n_memory, len(self.actions))

    def zero_parameters(self) -> NDArray[np.float64]:
        """theta = 0: the uniform policy, the default start."""
        return np.zeros(self.parameter_shape)

    def check_parameters(self, theta: ArrayLike) -> NDArray[np.float64]:
        """theta as a float array, checked to have :attr:`parameter_shape` and finite entries."""
        return self._check_table(theta, "theta")

    def _check_table(self, given: ArrayLike, what: str) -> NDArray[np.float64]:
        """``given`` as a float array of :attr:`parameter_shape` with finite entries."""
        if type(given) is np.ndarray and given.dtype == np.float64:  # the engines' own arrays skip the conversion
            table: NDArray[np.float64] = given
        else:
            table = parameter_array(given, what)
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

    def action_probabilities(self, theta: ArrayLike) -> NDArray[np.float64]:
        """psi_theta(a|x) for all (x, a), shape ``(n_memory, n_actions)`` (paper, Section V)."""
        table = self.check_parameters(theta)
        if self.action_mask is None:
            z = np.exp(table - table.max(axis=1, keepdims=True))
        else:
            masked = np.where(self.action_mask, table, -np.inf)
            z = np.exp(masked - masked.max(axis=1, keepdims=True))  # exactly 0 where masked
        return z / z.sum(axis=1, keepdims=True)

    def score_gradient(self, theta: ArrayLike, weights: ArrayLike) -> NDArray[np.float64]:
        """sum_{x,a} weights[x,a] grad_theta log psi(a|x); for the softmax,
        d log psi(a|x) / d theta[x, b] = 1[a = b] - psi(b|x), hence ``W[x,b] - psi(b|x) * sum_a W[x,a]``
        (0 at masked entries, which no sequence passes through)."""
        return self.score_gradients(theta, [weights])[0]

    def score_gradients(
        self,
        theta: ArrayLike,
        weights: Sequence[ArrayLike] | NDArray[np.float64],
        *,
        psi: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float64]:
        """:meth:`score_gradient` for several weight tables at once (a sequence of them, or an array with a leading
        axis), theta checked and psi computed once: the engines need two (H and P) per evaluation. ``psi``: this
        controller's ``action_probabilities(theta)``, passed by an engine that has just computed it together with
        weight tables it built itself (then neither theta nor the tables are checked again)."""
        if psi is None:
            psi = self.action_probabilities(theta)
            tables = np.stack([self._check_table(w, "weights") for w in weights])
        else:
            tables = np.stack([np.asarray(w, dtype=float) for w in weights])
        grad = tables - psi * tables.sum(axis=2, keepdims=True)
        return grad if self.action_mask is None else np.where(self.action_mask, grad, 0.0)

    def outside_action_score(self, theta: ArrayLike, weights: ArrayLike) -> NDArray[np.float64]:
        """sum_x weights[x] * "grad log psi(e|x)" for an action e outside the controller's actions, computed as the
        authors' code does (the indicator 1[e = b] is 0 for every real action b): ``-psi(b|x) * weights[x]``.
        This is their spurious term (docs/conventions.md); it is no gradient of anything."""
        psi = self.action_probabilities(theta)
        per_memory = np.asarray(weights, dtype=float)
        if per_memory.shape != (self.n_memory,):
            raise InvalidModel(f"weights has shape {per_memory.shape}; expected ({self.n_memory},) = (memory states,)")
        return -psi * per_memory[:, None]


class StateController(SoftmaxController):
    """A softmax policy on the product state: an MDP policy, the controller knows where it is, the observer does not.

    ::

        psi_theta(a | v) = exp(theta[v, a]) / sum_b exp(theta[v, b])

    ``theta`` has shape ``(states, actions)``, row v = ``state_names[v]`` = the product's state v. Its rows are the
    product's states, not a memory (``reads == "state"``), and the observer's posterior depends on theta (psi(a | v)
    does not cancel), so only the per-call engines (:mod:`exact.engines.percall`) evaluate it; the others refuse
    it. The constructor is :class:`SoftmaxController`'s; :func:`state_controller` builds one for a product.

    Examples
    --------
    >>> import exact
    >>> controller = exact.state_controller(exact.load_example("uav-ground-robot").product)
    >>> controller.reads, controller.parameter_shape
    ('state', (59, 3))
    >>> controller.state_names[0]
    'g0u5t0|q1'
    """

    reads = "state"
    _row_kind = "state"

    @property
    def state_names(self) -> tuple[Hashable, ...]:
        """The product's state names, one per row of theta."""
        return self.memory_names


def state_controller(product: TabularPOMDP, actions: Sequence[str] | None = None) -> StateController:
    """The softmax policy psi_theta(a | v) on a product's states (:class:`StateController`); theta = 0 is uniform.

    Parameters
    ----------
    product : ProductPOMDP
        The product whose states the rows of theta are.
    actions : sequence of str, optional
        The actions chosen among (default: the product's).

    Returns
    -------
    StateController

    Raises
    ------
    InvalidModel
        If an action name is repeated or not a valid name.

    Examples
    --------
    >>> import exact
    >>> product = exact.load_example("uav-ground-robot").product
    >>> controller = exact.state_controller(product, ("a", "b"))
    >>> controller.parameter_shape
    (59, 2)
    >>> [round(float(p), 6) for p in controller.action_probabilities(controller.zero_parameters())[0]]
    [0.5, 0.5]
    """
    states = tuple(product.states)
    return StateController(
        memory_names=states,
        actions=tuple(product.actions if actions is None else actions),
        observations=tuple(product.observations),
        memory_update=np.zeros((len(states), len(product.observations)), dtype=np.intp),
    )


def last_observations_controller(
    observations: Sequence[str],
    actions: Sequence[str],
    memory: int,
    *,
    available: Mapping[str, Sequence[str]] | None = None,
    initial_observation: str | None = None,
) -> SoftmaxController:
    """The paper's controller: memory = the last ``memory`` (= K >= 0) observations, softmax output (Section V).

    ::

        x_t = suffix^{=K}(o_0 ... o_{t-1}),   psi_theta(a | x) = exp(theta[x, a]) / sum_b exp(theta[x, b])

    Memory states are the observation strings of length <= K, ordered by length, then lexicographically in the
    order of ``observations`` (:func:`exact.model.memory.last_observations_memory`).

    Parameters
    ----------
    observations, actions : sequence of str
        The product's observations, and the actions the controller chooses among.
    memory : int
        K, the number of observations remembered.
    available : mapping, optional
        Per-observation action sets, turned into ``action_mask`` (:func:`exact.model.memory.availability_mask`).
    initial_observation : str, optional
        An observation known before the first action (Storm's models): x_0 = T((), o) instead of the empty string.

    Returns
    -------
    SoftmaxController

    Raises
    ------
    InvalidArgument
        If K is not a whole number >= 0 or gives more than :data:`~exact.model.memory.MAX_MEMORY_STATES` states.
    InvalidModel
        If the initial observation is unknown, or a memory state is left without an available action.

    Examples
    --------
    >>> from exact import last_observations_controller
    >>> controller = last_observations_controller(("o0", "o1"), ("a", "b"), 1)
    >>> controller.memory_names
    ((), ('o0',), ('o1',))
    >>> controller.memory_update.tolist()
    [[1, 2], [1, 2], [1, 2]]
    """
    observations = check_names("observation", observations)
    names, update, initial = last_observations_memory(observations, memory, initial_observation=initial_observation)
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


__all__ = [
    "FiniteStateController",
    "SoftmaxController",
    "StateController",
    "last_observations_controller",
    "state_controller",
]
