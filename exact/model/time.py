"""The time conventions: how many decisions a horizon has, which horizons are valid, which steps move.

Time conventions (the one definition all engines use; horizon T >= 1 for ``TRANSITION_LAST``, T >= 0 for
``OBSERVE_LAST``). At every decision step t the controller draws a_t ~ psi(.|x_t) with the memory x_t of
o_0..o_{t-1}, the current state v_t emits o_t ~ E(.|v_t, a_t), the memory is updated with o_t, and the state moves
to v_{t+1} ~ Delta(.|v_t, a_t).

- ``OBSERVE_LAST`` (``"observe-last"``, the paper, Problem 2 and Prop. 4): T + 1 decisions t = 0..T,
  y = (o_{0:T}, a_{0:T}); the last step emits o_T from v_T but does not move; W_T and Z_T are read on v_T,
  so P(Z_T = 1 | y) = sum_{v in F_sec} E(o_T|v,a_T) alpha_T(v) / sum_v E(o_T|v,a_T) alpha_T(v).
- ``TRANSITION_LAST`` (``"transition-last"``, what the authors' code computes): T decisions t = 0..T-1,
  y = (o_{0:T-1}, a_{0:T-1}); W_T and Z_T are read on the state v_T reached by the last transition, which emits
  nothing: P(Z_T = 1 | y) = sum_{v in F_sec} alpha_T(v) / sum_v alpha_T(v). (Their trailing dummy pair
  (a_T = e, o_T = n) is deterministic and carries no information, so it is left out of y.)

Here alpha_t(v) = P(v_t = v, o_{0:t-1} | a_{0:t-1}) is the forward vector of Prop. 1.
"""

from __future__ import annotations

from enum import Enum
from typing import TYPE_CHECKING

from .._validation import horizon as validated_horizon
from .._validation import shown
from ..errors import InvalidArgument

if TYPE_CHECKING:
    from .product import ProductPOMDP


# Not StrEnum (UP042): str() and format() of a member must stay as they were written into files and messages.
class TimeConvention(str, Enum):  # noqa: UP042
    """The two time conventions: which decisions a horizon T has, and where W_T and Z_T are read.

    ::

        OBSERVE_LAST     T + 1 decisions t = 0..T, the last emits o_T from v_T and does not move (the paper)
        TRANSITION_LAST  T decisions t = 0..T-1, W_T and Z_T read on the state reached by the last move

    A :class:`~exact.model.product.ProductPOMDP` carries its own (``product.convention``); every engine, estimator
    and exporter reads it from there. The full definition: :mod:`exact.model.time`.

    Examples
    --------
    >>> from exact import TimeConvention
    >>> TimeConvention.OBSERVE_LAST.decisions(3), TimeConvention("transition-last").decisions(3)
    (4, 3)
    >>> TimeConvention.TRANSITION_LAST.least_horizon
    1
    >>> TimeConvention.TRANSITION_LAST.check_horizon(0)
    Traceback (most recent call last):
    ...
    exact.errors.InvalidArgument: horizon must be a whole number >= 1 for transition-last (at most 100,000); got 0
    """

    OBSERVE_LAST = "observe-last"
    TRANSITION_LAST = "transition-last"

    @property
    def least_horizon(self) -> int:
        """The smallest valid horizon: 0 for observe-last (one decision, no move), 1 for transition-last."""
        return 0 if self is TimeConvention.OBSERVE_LAST else 1

    def decisions(self, horizon: int) -> int:
        """Number of decision steps (actions drawn from the controller) for horizon T: T + 1 or T."""
        return horizon + 1 if self is TimeConvention.OBSERVE_LAST else horizon

    def moves(self, t: int, decisions: int) -> bool:
        """Whether decision t (0-based, of ``decisions``) moves the state: every one, except the last decision
        under observe-last (it emits o_T from v_T and stops)."""
        return t < decisions - 1 or self is TimeConvention.TRANSITION_LAST

    def check_horizon(self, horizon: object) -> int:
        """``horizon`` as an int, refused (:class:`~exact.errors.InvalidArgument`) unless it is a whole number from
        :attr:`least_horizon` to :data:`exact._validation.MAX_HORIZON` (:func:`exact._validation.horizon`)."""
        return validated_horizon(horizon, least=self.least_horizon, convention=self.value)


def product_convention(product: ProductPOMDP, convention: object = None) -> TimeConvention:
    """The convention of ``product`` (``product.convention``). ``convention``, where a caller still states one, is
    a check only: a different one is refused (:class:`~exact.errors.InvalidArgument`), never an override, because
    the same product under the other convention is another problem (docs/conventions.md)."""
    own = TimeConvention(product.convention)
    if convention is not None:
        stated = time_convention(convention)
        if stated is not own:
            raise InvalidArgument(
                f"convention={stated.value!r} contradicts the product's own convention {own.value!r}; the product "
                f"carries its convention (give a product built with the one you mean, e.g. "
                f"product.with_convention({stated.value!r}), or drop the argument)"
            )
    return own


def time_convention(value: object) -> TimeConvention:
    """``value`` (a :class:`TimeConvention` or its string) as a TimeConvention; anything else raises
    :class:`~exact.errors.InvalidArgument` naming the known ones."""
    try:
        return TimeConvention(value)
    except (ValueError, TypeError):
        known = ", ".join(repr(c.value) for c in TimeConvention)
        raise InvalidArgument(f"convention must be one of {known}; got {shown(value)}") from None
