"""Fixed action probabilities on a controller's memory: :class:`TabularController`.

A table has no parameters; with Fraction entries it is the exact policy the rational engine
(:mod:`exact.engines.rational`), the exact optimum and the exact exports read. The other controllers:
:mod:`exact.model.controllers`.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import InvalidArgument, InvalidModel
from .pomdp import ROW_SUM_TOLERANCE

if TYPE_CHECKING:
    from .controllers import FiniteStateController, SoftmaxController


def controller_reads(controller: object) -> str:
    """What the controller's rows of psi are indexed by: ``"observations"`` (its memory, a function of the
    observations: every finite-state controller) or ``"state"`` (the product state: :class:`StateController`)."""
    return str(getattr(controller, "reads", "observations"))


def _table_entry(p: object, what: str) -> float | Fraction:
    """One action probability as given: a rational (Fraction, int, sympy Rational) as an exact Fraction, anything
    else as a float; negative or non-finite values raise :class:`InvalidModel` naming ``what``."""
    if isinstance(p, numbers.Rational) and not isinstance(p, bool):
        value: float | Fraction = Fraction(int(p.numerator), int(p.denominator))
    elif isinstance(p, numbers.Real) and not isinstance(p, bool):
        value = float(p)
    else:
        raise InvalidModel(f"{what} is {p!r}; an action probability must be a number")
    if not (math.isfinite(value) and value >= 0):
        raise InvalidModel(f"{what} is {p!r} (must be a finite number >= 0)")
    return value


@dataclass(frozen=True, eq=False)
class TabularController:
    """Fixed action probabilities on the memory of another controller.

    ::

        psi(actions[i] | x) = probabilities[x][i]

    The memory states, update T(x, o), initial memory x_0, actions and action mask of ``structure`` are reused
    as they are. No parameters: ``parameter_shape`` is ``(0,)``, theta is the empty array
    (:meth:`zero_parameters`), and every gradient is empty. The rational engine (:mod:`exact.engines.rational`)
    reads Fraction entries and refuses floats.

    Parameters
    ----------
    structure : FiniteStateController
        The controller whose memory the table is on (a :class:`StateController`: a fixed policy on states).
    probabilities : sequence of sequences
        One row per memory state, one entry per action. Rational entries (``Fraction``, ``int``, sympy
        ``Rational``) are stored as exact Fractions and a row of them must sum to exactly 1; a row holding a float
        must sum to 1 within :data:`~exact.model.pomdp.ROW_SUM_TOLERANCE`.

    Raises
    ------
    InvalidModel
        If the table has the wrong shape, an entry is negative or not a number, a row does not sum to 1, or an
        unavailable action has positive probability.

    Examples
    --------
    >>> from fractions import Fraction
    >>> from exact import TabularController, last_observations_controller
    >>> memory = last_observations_controller(("o0", "o1"), ("a", "b"), 0)
    >>> policy = TabularController(memory, [[Fraction(1, 3), Fraction(2, 3)]])
    >>> policy.probabilities
    ((Fraction(1, 3), Fraction(2, 3)),)
    >>> [round(float(p), 6) for p in policy.action_probabilities()[0]]
    [0.333333, 0.666667]
    >>> TabularController.uniform(memory).probabilities
    ((Fraction(1, 2), Fraction(1, 2)),)
    """

    structure: FiniteStateController
    probabilities: tuple[tuple[float | Fraction, ...], ...]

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
        checked: dict[
            tuple[tuple[type, object], ...], tuple[float | Fraction, ...]
        ] = {}  # a row as given (each entry with its type, so 1 and 1.0 differ) -> the row as stored
        mask = self.action_mask
        for x, row in enumerate(rows):
            if len(row) != width:
                raise InvalidModel(
                    f"probabilities row of memory {names[x]!r} has {len(row)} entries; the controller "
                    f"has {width} actions"
                )
            key = tuple((type(p), p) for p in row)
            try:
                stored, hashable = checked.get(key), True
            except TypeError:  # an unhashable entry: checked (and refused) below
                stored, hashable = None, False
            if stored is None:
                stored = self._checked_row(row, names[x])
                if hashable:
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

    def _checked_row(self, given: tuple[object, ...], name: Hashable) -> tuple[float | Fraction, ...]:
        """One row's entries as stored (:func:`_table_entry`), checked to sum to 1 (exactly for Fractions)."""
        row = tuple(
            _table_entry(p, f"psi({a!r} | memory {name!r})") for p, a in zip(given, self.structure.actions, strict=True)
        )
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
    def from_softmax(cls, controller: SoftmaxController, theta: ArrayLike) -> TabularController:
        """The softmax policy at ``theta`` as exact fractions, which exist when every row of theta is constant
        (psi(.|x) = 1/|A| there); another row raises :class:`InvalidModel` naming it."""
        table = controller.check_parameters(theta)
        mask = controller.action_mask
        if mask is not None:
            table = np.where(mask, table, np.nan)
        varying = np.flatnonzero(np.nanmax(table, axis=1) != np.nanmin(table, axis=1))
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
        """The memory controller's actions."""
        return self.structure.actions

    @property
    def n_memory(self) -> int:
        """The memory controller's number of memory states."""
        return self.structure.n_memory

    @property
    def initial_memory(self) -> int:
        """The memory controller's x_0."""
        return self.structure.initial_memory

    @property
    def memory_update(self) -> NDArray[np.intp]:
        """The memory controller's update T(x, o)."""
        return self.structure.memory_update

    @property
    def reads(self) -> str:
        """The rows' meaning, the memory controller's (:func:`controller_reads`): a table on a
        :class:`StateController` is a fixed policy on the product's states."""
        return controller_reads(self.structure)

    @property
    def action_mask(self) -> NDArray[np.bool_] | None:
        """The memory controller's action mask (None: every action available)."""
        return getattr(self.structure, "action_mask", None)

    @property
    def memory_names(self) -> tuple[Hashable, ...]:
        """The memory controller's memory names (the indices when it has none)."""
        return tuple(getattr(self.structure, "memory_names", None) or range(self.structure.n_memory))

    @property
    def parameter_shape(self) -> tuple[int]:
        """``(0,)``: no parameters."""
        return (0,)

    def zero_parameters(self) -> NDArray[np.float64]:
        """The empty parameter array (the table has no parameters)."""
        return np.zeros(self.parameter_shape)

    def check_parameters(self, theta: ArrayLike) -> NDArray[np.float64]:
        """The empty parameter array, once ``theta`` is checked to be empty."""
        self._check_no_parameters(theta)
        return np.zeros(self.parameter_shape)

    def _check_no_parameters(self, theta: ArrayLike) -> None:
        if np.size(theta) != 0:
            raise InvalidArgument(
                f"a TabularController has no parameters; theta must be empty (zero_parameters()), "
                f"got shape {np.shape(theta)}"
            )

    def action_probabilities(self, theta: ArrayLike | None = None) -> NDArray[np.float64]:
        """psi(a|x) as a float array of shape ``(n_memory, n_actions)``."""
        if theta is not None:
            self._check_no_parameters(theta)
        return np.array([[float(p) for p in row] for row in self.probabilities])

    def score_gradient(self, theta: ArrayLike, weights: ArrayLike) -> NDArray[np.float64]:
        """The gradient with respect to no parameters: the empty array."""
        self._check_no_parameters(theta)
        return np.zeros(self.parameter_shape)

    def score_gradients(
        self, theta: ArrayLike, weights: Sequence[ArrayLike], *, psi: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]:
        """:meth:`score_gradient` for several weight tables: a stack of empty arrays (``psi`` is not needed)."""
        self._check_no_parameters(theta)
        return np.zeros((len(weights),) + self.parameter_shape)


__all__ = ["TabularController", "controller_reads"]
