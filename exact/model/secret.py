"""Secrets with k values: a partition of the product's states into k >= 2 named classes.

The secret is C = class(v_T), read on the state the time convention reads Z_T on (:mod:`exact.engines.result`), and the
objective's entropy is the categorical one,

    H(C | Y) = sum_y P(y) H(C | Y = y),   H(C | Y = y) = -sum_c p_c(y) log p_c(y),
    p_c(y) = sum_{v in class c} r_y(v) / sum_v r_y(v),

with r_y the read vector of the leaf (Prop. 4). The paper's one-bit secret Z_T = 1[v_T in F_sec] is the partition
(F_sec, not F_sec), :func:`binary_partition`, with the class names :data:`BINARY_CLASSES`; for it every engine
computes exactly the arithmetic of the binary entropy h(z) = -z log z - (1-z) log(1-z). Lemma 1 holds with h
replaced by the categorical entropy: the posterior over the classes is a function of the read vector, which does
not depend on theta when the observer sees the actions (Prop. 4), so grad H = sum_y P(y) H(C|y) grad log P(y).

``class_of[v]`` is the index of v's class in ``names``. Classes may be empty (a class the reachable product never
enters has probability 0).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import InvalidModel

#: The class names of the binary secret: class 0 is F_sec (Z_T = 1), class 1 its complement.
BINARY_CLASSES = ("Z=1", "Z=0")


@dataclass(frozen=True, eq=False)
class SecretPartition:
    """A secret with k >= 2 values: a partition of the product's states into named classes.

    ::

        C = class(v_T),   H(C | Y) = sum_y P(y) H(C | Y = y),   p_c(y) = sum_{v in c} r_y(v) / sum_v r_y(v)

    The paper's one-bit secret is the partition (F_sec, not F_sec) (:func:`binary_partition`).

    Parameters
    ----------
    names : sequence of str
        ``names[c]`` is class c: distinct, non-empty, at least two.
    class_of : array_like of int
        ``class_of[v]`` is the class of state v.

    Raises
    ------
    InvalidModel
        If there are fewer than two classes, a name is repeated or empty, or an index is out of range.

    Examples
    --------
    >>> import numpy as np
    >>> from exact import SecretPartition
    >>> secret = SecretPartition(("left", "right", "none"), np.array([0, 1, 2, 2]))
    >>> secret.k, secret.is_binary
    (3, False)
    >>> secret.masks().astype(int).tolist()
    [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1]]
    """

    names: tuple[str, ...]
    class_of: NDArray[np.intp]

    def __post_init__(self) -> None:
        names = tuple(self.names)
        if len(names) < 2:
            raise InvalidModel(f"a secret needs at least two classes; got {len(names)} ({', '.join(map(repr, names))})")
        for name in names:
            if not isinstance(name, str) or not name:
                raise InvalidModel(f"secret class names must be non-empty strings; got {name!r}")
        if len(set(names)) < len(names):
            twice = next(n for n in names if names.count(n) > 1)
            raise InvalidModel(f"secret class {twice!r} is named twice")
        class_of = np.asarray(self.class_of)
        if class_of.ndim != 1 or not np.issubdtype(class_of.dtype, np.integer):
            raise InvalidModel(
                f"class_of must be a one-dimensional integer array; got {class_of.dtype} {class_of.shape}"
            )
        outside = np.flatnonzero((class_of < 0) | (class_of >= len(names)))
        if outside.size:
            v = int(outside[0])
            raise InvalidModel(
                f"class_of[{v}] is {class_of[v]}, not one of the {len(names)} class indices 0..{len(names) - 1}"
            )
        class_of = class_of.astype(np.intp)
        class_of.setflags(write=False)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "class_of", class_of)

    @property
    def k(self) -> int:
        """The number of classes."""
        return len(self.names)

    @property
    def is_binary(self) -> bool:
        """Whether this is the paper's one-bit secret (two classes named :data:`BINARY_CLASSES`)."""
        return self.names == BINARY_CLASSES

    def masks(self) -> np.ndarray:
        """masks[c, v] = 1[class(v) = c], boolean, shape (k, states)."""
        return self.class_of[None, :] == np.arange(self.k)[:, None]


def binary_partition(secret: np.ndarray) -> SecretPartition:
    """The one-bit secret as a partition: class 0 = F_sec (``secret[v]`` True), class 1 = the other states."""
    return SecretPartition(BINARY_CLASSES, np.where(np.asarray(secret, dtype=bool), 0, 1))


def partition_of(items: tuple, classes: Mapping[str, Iterable], *, what: str) -> SecretPartition:
    """The partition of ``items`` (names, in order) given as ``{class name: items of the class}``; every item must
    be in exactly one class (mutually exclusive and covering), else :class:`InvalidModel` names the item and its
    classes. ``what`` names the items in messages ("product state", "DFA state", ...)."""
    if not isinstance(classes, Mapping) or not classes:
        raise InvalidModel(
            f"secret classes must be a non-empty mapping from class names to {what}s; got {type(classes).__name__}"
        )
    index = {item: i for i, item in enumerate(items)}
    class_of = np.full(len(items), -1, dtype=np.intp)
    names = tuple(classes)
    for c, name in enumerate(names):
        members = classes[name]
        if isinstance(members, (str, bytes)) or not isinstance(members, Iterable):
            raise InvalidModel(f"secret class {name!r} must list {what}s; got {members!r}")
        for item in members:
            if item not in index:
                raise InvalidModel(
                    f"secret class {name!r} names {item!r}, which is not a {what} "
                    f"(known: {', '.join(map(str, items[:20]))}{', ...' if len(items) > 20 else ''})"
                )
            i = index[item]
            if class_of[i] >= 0 and class_of[i] != c:
                raise InvalidModel(
                    f"the secret classes are not mutually exclusive: {what} {item!r} is in class "
                    f"{names[class_of[i]]!r} and in class {name!r}"
                )
            class_of[i] = c
    missing = np.flatnonzero(class_of < 0)
    if missing.size:
        item = items[int(missing[0])]
        raise InvalidModel(
            f"the secret classes do not cover every {what}: {item!r} is in none of {', '.join(map(repr, names))}"
        )
    return SecretPartition(names, class_of)


__all__ = ["BINARY_CLASSES", "SecretPartition", "binary_partition", "partition_of"]
