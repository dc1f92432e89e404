"""The tokens of the package's two formula languages, DFA guards (:mod:`exact.logic.guards`) and LTLf
(:mod:`exact.logic.ltlf.syntax`): one tokenizer and one proposition pattern (their one grammar and parser:
:mod:`exact.logic._grammar`).

Tokens: ``<->``, ``->``, ``!`` (``~`` is read as ``!``), ``&``, ``|``, parentheses, and words (letters, digits and
``_``, not starting with a digit: propositions, ``true``, ``false`` and LTLf's operator words); white space
separates them.
"""

from __future__ import annotations

import re
from collections.abc import Callable

#: A proposition name (and any word of the languages): ASCII letters, digits and ``_``, not starting with a digit.
PROPOSITION = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
TOKEN = re.compile(r"<->|->|[!~&|()]|" + PROPOSITION.pattern)
SPACE = re.compile(r"\s*")
#: The token that ends every token list.
END = "<end>"


def tokenize(text: str, unexpected: Callable[[int], Exception]) -> list[tuple[str, int]]:
    """``[(token, position), ..., (END, len(text))]`` for ``text``; a character that starts no token raises
    ``unexpected(position)``."""
    tokens: list[tuple[str, int]] = []
    pos = SPACE.match(text, 0).end()
    while pos < len(text):
        m = TOKEN.match(text, pos)
        if not m:
            raise unexpected(pos)
        tokens.append(("!" if m.group() == "~" else m.group(), pos))
        pos = SPACE.match(text, m.end()).end()
    tokens.append((END, len(text)))
    return tokens


__all__ = ["END", "PROPOSITION", "SPACE", "TOKEN", "tokenize"]
