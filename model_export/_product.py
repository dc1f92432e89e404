"""What the exports read of a product besides its numbers: actions by name, and the states a mask selects."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
from numpy.typing import NDArray

from exact.errors import InvalidModel
from exact.model.product import ProductPOMDP


def action_indices(product: ProductPOMDP, actions: Iterable[str]) -> list[int]:
    """The product's index of each action name; an unknown name raises :class:`~exact.errors.InvalidModel`."""
    indices = []
    for name in actions:
        if name not in product.actions:
            raise InvalidModel(f"unknown action {name!r} (product actions: {', '.join(product.actions)})")
        indices.append(product.actions.index(name))
    return indices


def states_in(states: Sequence[tuple[int | None, object, object]], mask: NDArray[np.bool_]) -> frozenset[int]:
    """The ids of the exported ``states`` whose product state (the first entry; None for a start or draw state,
    which is in no set) is in ``mask``."""
    return frozenset(i for i, (v, _, _) in enumerate(states) if v is not None and mask[v])
