"""The names of the model-file format that reading (:mod:`exact.io.model_file`) and writing (:mod:`exact.io.write`)
share (``docs/model-format.md``)."""

from __future__ import annotations

#: The value of the ``format`` field that is read and written.
FORMAT = "exact-perception/1"
#: The key that stands for every action without its own entry in ``transitions`` and ``emissions``.
WILDCARD = "*"
#: The keys of ``defaults``: the Problem settings a file may give.
DEFAULT_FIELDS = ("horizon", "memory", "alpha", "step", "iterations")

__all__ = ["DEFAULT_FIELDS", "FORMAT", "WILDCARD"]
