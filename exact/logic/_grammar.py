"""One operator-precedence parser for the package's two formula languages, DFA guards (:mod:`exact.logic.guards`) and
LTLf (:mod:`exact.logic.ltlf.syntax`), and their one tokenizer.

Tokens: ``<->``, ``->``, ``!`` (``~`` is read as ``!``), ``&``, ``|``, parentheses, and words (letters, digits and
``_``, not starting with a digit: propositions, ``true``, ``false`` and LTLf's operator words); white space
separates them (:func:`tokenize`).

A :class:`Grammar` names its prefix operators (all binding tighter than every binary one) and its binary operators
with their binding level (loosest 1) and associativity. :data:`PROPOSITIONAL` is the guards' grammar, the Boolean
part of LTLf:

    ``<->`` (level 1)   ``->`` (2, right-associative)   ``|`` (3)   ``&`` (4)   prefix ``!`` (``~`` is read as ``!``)
    atoms: proposition names, ``true``, ``false``, parentheses.

LTLf's grammar (:data:`exact.logic.ltlf.syntax.LTLF`) adds its temporal operators; an operator spelled as a word (``X``,
``U``, ...) is reserved in the grammar that has it, so ``X`` is a proposition in a guard and an operator in LTLf.

:func:`parse_postfix` reads a formula into its postfix program (Dijkstra's shunting yard, without recursion), with
the position of each item: ``("ap", name)``, ``("true",)``, ``("false",)`` or ``(operator,)``; propositions come
in the order of the text. :func:`fold_postfix` evaluates a program bottom-up without recursion, so a language
builds its own value (a sympy expression, a truth table, a syntax tree) from one parse.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TypeVar

from .._validation import MAX_NESTING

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
    pos = _skip_space(text, 0)
    while pos < len(text):
        m = TOKEN.match(text, pos)
        if not m:
            raise unexpected(pos)
        tokens.append(("!" if m.group() == "~" else m.group(), pos))
        pos = _skip_space(text, m.end())
    tokens.append((END, len(text)))
    return tokens


def _skip_space(text: str, pos: int) -> int:
    """The first position at or after ``pos`` that is not white space."""
    m = SPACE.match(text, pos)
    return pos if m is None else m.end()


#: The value a language builds from a parsed formula (:func:`fold_postfix`).
T = TypeVar("T")
#: The two constant atoms of both languages.
CONSTANTS = ("true", "false")
#: The kinds of syntax error :func:`parse_postfix` reports, each with the token and its position: ``"character"``
#: (a character that starts no token), ``"operand"`` (an operand was expected), ``"closing"`` (after an operand inside
#: parentheses: ``)`` or a binary operator was expected), ``"operator"`` (after an operand outside parentheses: a
#: binary operator or the end was expected), ``"nesting"`` (the operator nests deeper than
#: :data:`~exact._validation.MAX_NESTING` levels).
SYNTAX_ERRORS = ("character", "operand", "closing", "operator", "nesting")


@dataclass(frozen=True)
class Grammar:
    """Prefix operators (binding tighter than every binary one), binary operators ``{token: (level, right)}``
    (binding level, loosest 1, and whether the operator associates to the right), and the binary operators whose
    chains count as one nesting level (``flat``: n-ary, as sympy flattens ``&`` and ``|``)."""

    prefix: tuple[str, ...]
    binary: Mapping[str, tuple[int, bool]]
    flat: frozenset[str] = field(default_factory=frozenset)

    def __post_init__(self) -> None:
        for op in (*self.prefix, *self.binary):
            if not TOKEN.fullmatch(op) or op in ("(", ")", "~") + CONSTANTS:
                raise ValueError(
                    f"operator {op!r} is not one token of the tokenizer (or is a parenthesis, '~' or a constant)"
                )
        both, loose = sorted(set(self.prefix) & set(self.binary)), sorted(self.flat - set(self.binary))
        if both:
            raise ValueError(f"operator {both[0]!r} is both prefix and binary")
        if loose:
            raise ValueError(f"flat operator {loose[0]!r} is not a binary operator")

    @property
    def words(self) -> frozenset[str]:
        """The operators spelled as words: reserved, so not propositions, in this grammar."""
        return frozenset(op for op in (*self.prefix, *self.binary) if PROPOSITION.fullmatch(op))

    def arity(self, op: str) -> int:
        """1 for a prefix operator, 2 for a binary one."""
        return 1 if op in self.prefix else 2


#: The guards' grammar, the Boolean part of LTLf (module docstring).
PROPOSITIONAL = Grammar(
    prefix=("!",),
    binary={"<->": (1, False), "->": (2, True), "|": (3, False), "&": (4, False)},
    flat=frozenset({"&", "|"}),
)


def parse_postfix(
    text: str, grammar: Grammar, error: Callable[[str, str, int], Exception]
) -> tuple[tuple[tuple[str, ...], int], ...]:
    """``((item, position), ...)``: ``text`` in postfix order under ``grammar`` (module docstring), read without
    recursion. A syntax error raises ``error(kind, token, position)`` (``kind`` one of :data:`SYNTAX_ERRORS`;
    the end of the text is the token :data:`END`), so each language words its own messages.

    The depth of an atom is 1 and of an operator one more than its deepest operand, except that an operand with the
    same ``grammar.flat`` operator at its root adds none; past :data:`~exact._validation.MAX_NESTING` is an error.
    """
    tokens = tokenize(text, lambda pos: error("character", text[pos], pos))
    postfix: list[tuple[tuple[str, ...], int]] = []
    depths: list[tuple[int, str]] = []  # (depth, root operator) of each operand the program leaves on its stack
    pending: list[tuple[str, int]] = []  # operators and '(' read but not yet emitted, with their positions
    prefix, binary, flat, words = grammar.prefix, grammar.binary, grammar.flat, grammar.words

    def operand(item: tuple[str, ...], at: int) -> None:
        postfix.append((item, at))
        depths.append((1, ""))

    def emit(op: str, at: int) -> None:
        arity = grammar.arity(op)
        depth = max(d + (root != op or op not in flat) for d, root in depths[-arity:])
        del depths[-arity:]
        if depth > MAX_NESTING:
            raise error("nesting", op, at)
        depths.append((depth, op))
        postfix.append(((op,), at))

    expect_operand = True
    for tok, at in tokens:
        if expect_operand:
            if tok in prefix or tok == "(":
                pending.append((tok, at))
                continue
            if tok in CONSTANTS:
                operand((tok,), at)
            elif tok not in words and PROPOSITION.fullmatch(tok):
                operand(("ap", tok), at)
            else:
                raise error("operand", tok, at)
            expect_operand = False
        elif tok in binary:
            level, right = binary[tok]
            while pending and pending[-1][0] != "(":
                top = pending[-1][0]
                top_level = level + 1 if top in prefix else binary[top][0]
                if top_level < level or (top_level == level and right):
                    break
                emit(*pending.pop())
            pending.append((tok, at))
            expect_operand = True
        elif tok in (")", END):
            while pending and pending[-1][0] != "(":
                emit(*pending.pop())
            if tok == ")" and pending:
                pending.pop()
            elif tok == ")":
                raise error("operator", tok, at)
            elif pending:
                raise error("closing", tok, at)
        else:
            raise error("closing" if any(p == "(" for p, _ in pending) else "operator", tok, at)
    return tuple(postfix)


def fold_postfix(
    program: Sequence[tuple[str, ...]],
    grammar: Grammar,
    leaf: Callable[[tuple[str, ...]], T],
    node: Callable[[str, tuple[T, ...]], T],
) -> T:
    """The value of a postfix ``program`` (items as :func:`parse_postfix` gives them, without positions):
    ``leaf(item)`` for an atom, ``node(op, operand values)`` for an operator, without recursion."""
    stack: list[T] = []
    for item in program:
        op = item[0]
        if op == "ap" or op in CONSTANTS:
            stack.append(leaf(item))
        else:
            arity = grammar.arity(op)
            args = tuple(stack[-arity:])
            del stack[-arity:]
            stack.append(node(op, args))
    return stack.pop()


def unknown_propositions(
    postfix: Sequence[tuple[tuple[str, ...], int]], propositions: Sequence[str]
) -> list[tuple[str, int]]:
    """``[(name, position), ...]``: the propositions of a parsed formula outside ``propositions``, in text order."""
    declared = set(propositions)
    return [(item[1], at) for item, at in postfix if item[0] == "ap" and item[1] not in declared]


__all__ = [
    "CONSTANTS",
    "END",
    "PROPOSITION",
    "PROPOSITIONAL",
    "SPACE",
    "SYNTAX_ERRORS",
    "TOKEN",
    "Grammar",
    "fold_postfix",
    "parse_postfix",
    "tokenize",
    "unknown_propositions",
]
