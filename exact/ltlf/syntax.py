"""LTLf formulas: the syntax tree, the parser and the printer.

Grammar (paper, Section II, Definition of LTLf syntax, with the usual sugar), loosest binding first:

    ==========  =====================================================  ==============
    level       operators                                              associativity
    ==========  =====================================================  ==============
    1           ``<->`` (equivalence)                                  left
    2           ``->`` (implication)                                   right
    3           ``|``                                                  left
    4           ``&``                                                  left
    5           ``U`` (until), ``R`` (release)                         right
    6           ``!`` or ``~``, ``X`` (strong next), ``WX`` (weak      prefix
                next), ``F`` (eventually), ``G`` (globally)
    ==========  =====================================================  ==============

Atoms: ``true``, ``false``, proposition names (letters, digits, ``_``, not starting with a digit) and parentheses.
So ``!tau -> F a & b U c`` reads ``(!tau) -> ((F a) & (b U c))``, and ``a U b U c`` reads ``a U (b U c)``. The
Boolean levels are those of the DFA guards (:func:`exact.automaton.parse_guard`). The words ``true``, ``false``,
``X``, ``WX``, ``U``, ``R``, ``F`` and ``G`` are reserved; a word is read whole, so ``Fa`` is the proposition ``Fa``,
not ``F a``.

The parser works without recursion; a formula whose syntax tree is deeper than
:data:`~exact.validation.MAX_NESTING` levels (``X X ... X a`` with 100 ``X``, or 100 operands joined by ``&``) is
refused, so that the later passes (propositions, NNF, progression, printing) stay within Python's stack.

Every syntax error raises :class:`InvalidFormula` with the position (0-based character offset), what was expected
there and what was found, followed by the formula and a caret under the position.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from ..errors import InvalidAutomaton
from ..formula_tokens import BOOLEAN_OPERATORS, PROPOSITION, tokenize
from ..validation import MAX_NESTING, shown


class InvalidFormula(InvalidAutomaton):
    """An LTLf formula is malformed or uses a proposition outside the declared AP (a kind of bad automaton)."""


#: Prefix operators (level 6) and binary temporal operators (level 5).
UNARY = ("!", "X", "WX", "F", "G")
TEMPORAL_BINARY = ("U", "R")
#: Binary Boolean operators, loosest first (levels 1-4; the guards' own, :mod:`exact.formula_tokens`).
BOOLEAN_BINARY = tuple(BOOLEAN_OPERATORS)
OPERATOR_WORDS = ("WX", "X", "U", "R", "F", "G")
RESERVED = ("true", "false") + OPERATOR_WORDS
_LEVEL = {**{op: level for op, (level, _) in BOOLEAN_OPERATORS.items()}, "U": 5, "R": 5}
_RIGHT_ASSOCIATIVE = {op for op, (_, right) in BOOLEAN_OPERATORS.items() if right} | {"U", "R"}


@dataclass(frozen=True)
class Formula:
    """An LTLf formula: ``op`` is ``"true"``, ``"false"``, ``"ap"`` (the proposition ``name``), a prefix operator
    (:data:`UNARY`) with one argument, or a binary operator (:data:`BOOLEAN_BINARY`, :data:`TEMPORAL_BINARY`) with
    two. ``str(formula)`` prints it in the grammar above with the fewest parentheses; it parses back to an equal
    formula."""

    op: str
    args: tuple[Formula, ...] = ()
    name: str = ""

    @property
    def propositions(self) -> frozenset[str]:
        """The propositions the formula mentions."""
        if self.op == "ap":
            return frozenset({self.name})
        return frozenset().union(*(a.propositions for a in self.args))

    def __str__(self) -> str:
        return _text(self, 0)


TRUE = Formula("true")
FALSE = Formula("false")


def proposition(name: str) -> Formula:
    """The atomic formula ``name``."""
    return Formula("ap", (), name)


def _text(f: Formula, context: int) -> str:
    """``f`` printed inside an operand position of binding level ``context`` (0: top level)."""
    if f.op in ("true", "false"):
        return f.op
    if f.op == "ap":
        return f.name
    if f.op in UNARY:
        inner = _text(f.args[0], 6)
        return f"!{inner}" if f.op == "!" else f"{f.op} {inner}"
    level = _LEVEL[f.op]
    right = f.op in _RIGHT_ASSOCIATIVE
    # an operand at the same level needs parentheses on the side the operator does not associate to
    left_text = _text(f.args[0], level + 1 if right else level)
    right_text = _text(f.args[1], level if right else level + 1)
    text = f"{left_text} {f.op} {right_text}"
    return f"({text})" if level < context else text


def _pointer(text: str, at: int) -> str:
    return f"\n  {text}\n  {' ' * at}^"


def parse_formula(text: str, propositions: Sequence[str] | None = None) -> Formula:
    """Parse an LTLf formula (grammar in the module docstring).

    With ``propositions`` (the model's AP), a proposition outside it is an error naming every such proposition.
    Raises :class:`InvalidFormula` with the position of a syntax error and what was expected there.
    """
    if not isinstance(text, str):
        raise InvalidFormula(f"an LTLf formula must be a string; got {type(text).__name__}")
    tokens = tokenize(text, lambda pos: InvalidFormula(
        f"formula {shown(text)}: unexpected character {text[pos]!r} at position {pos}" + _pointer(text, pos)))

    def fail(expected: str, tok: str, at: int):
        found = "the end of the formula" if tok == "<end>" else repr(tok)
        raise InvalidFormula(f"formula {shown(text)}: expected {expected} at position {at}, found {found}"
                             + _pointer(text, at))

    operands: list[tuple[Formula, int]] = []  # (subformula, depth)
    pending: list[str] = []  # operators and '(' not yet applied

    def apply(op: str) -> None:
        arity = 1 if op in UNARY else 2
        args = operands[-arity:]
        del operands[-arity:]
        depth = 1 + max(d for _, d in args)
        if depth > MAX_NESTING:
            raise InvalidFormula(f"formula {shown(text)} nests deeper than {MAX_NESTING} levels (the most a formula "
                                 f"may have; docs/ltlf.md)")
        operands.append((Formula(op, tuple(f for f, _ in args)), depth))

    expect_operand = True
    for tok, at in tokens:  # operator precedence, without recursion
        if expect_operand:
            if tok in UNARY or tok == "(":
                pending.append(tok)
            elif tok in ("true", "false"):
                operands.append((TRUE if tok == "true" else FALSE, 1))
                expect_operand = False
            elif tok not in RESERVED and PROPOSITION.fullmatch(tok):
                operands.append((proposition(tok), 1))
                expect_operand = False
            else:
                fail("a proposition, 'true', 'false', a prefix operator (! X WX F G) or '('", tok, at)
        elif tok in _LEVEL:
            level = _LEVEL[tok]
            while pending and pending[-1] != "(":
                top = pending[-1]
                top_level = 6 if top in UNARY else _LEVEL[top]
                if top_level > level or (top_level == level and tok not in _RIGHT_ASSOCIATIVE):
                    apply(pending.pop())
                else:
                    break
            pending.append(tok)
            expect_operand = True
        elif tok in (")", "<end>"):
            while pending and pending[-1] != "(":
                apply(pending.pop())
            if tok == ")" and pending:
                pending.pop()
            elif tok == ")" or pending:
                fail("a binary operator (<-> -> | & U R) or the end of the formula" if tok == ")"
                     else "')' or a binary operator", tok, at)
        else:
            fail("')' or a binary operator" if "(" in pending
                 else "a binary operator (<-> -> | & U R) or the end of the formula", tok, at)
    formula = operands[0][0]
    if propositions is not None:
        _check_propositions(text, tokens, propositions)
    return formula


def _check_propositions(text: str, tokens: list[tuple[str, int]], propositions: Sequence[str]) -> None:
    """Raise naming every proposition of the formula outside ``propositions`` (position of the first)."""
    declared = set(propositions)
    unknown = [(tok, at) for tok, at in tokens
               if tok not in RESERVED and PROPOSITION.fullmatch(tok) and tok not in declared]
    if not unknown:
        return
    names = list(dict.fromkeys(tok for tok, _ in unknown))
    hint = ""
    for name in names:
        for op in OPERATOR_WORDS:  # WX before X
            if name.startswith(op) and name[len(op):] in declared:
                hint = f"; did you mean {op + ' ' + name[len(op):]!r}? (an operator needs a space before its operand)"
                break
        if hint:
            break
    plural = "s" if len(names) > 1 else ""
    raise InvalidFormula(
        f"formula {shown(text)}: unknown proposition{plural} {', '.join(map(repr, names))} at position {unknown[0][1]} "
        f"(the propositions are: {', '.join(propositions) or 'none'}){hint}" + _pointer(text, unknown[0][1])
    )


def _depth(formula: Formula) -> int:
    """The depth of the syntax tree (at most MAX_NESTING + 1), level by level without recursion; shared
    subformulas are visited once a level."""
    level, depth = {id(formula): formula}, 0
    while level and depth <= MAX_NESTING:
        depth += 1
        level = {id(arg): arg for f in level.values() for arg in f.args}
    return depth


def as_formula(formula: Formula | str, propositions: Sequence[str] | None = None) -> Formula:
    """``formula`` parsed when it is a string (see :func:`parse_formula`), else checked against ``propositions``."""
    if isinstance(formula, Formula):
        depth = _depth(formula)
        if depth > MAX_NESTING:
            raise InvalidFormula(f"a formula object nests deeper than {MAX_NESTING} levels (the most a formula may have)")
        if propositions is not None:
            unknown = sorted(formula.propositions - set(propositions))
            if unknown:
                raise InvalidFormula(
                    f"formula {str(formula)!r}: unknown proposition{'s' if len(unknown) > 1 else ''} "
                    f"{', '.join(map(repr, unknown))} (the propositions are: {', '.join(propositions) or 'none'})"
                )
        return formula
    return parse_formula(formula, propositions)
