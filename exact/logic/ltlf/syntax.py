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
So ``!tau -> F a & b U c`` reads ``(!tau) -> ((F a) & (b U c))``, and ``a U b U c`` reads ``a U (b U c)``. Levels
1-4 and ``!`` are the DFA guards' grammar (:data:`exact.logic._grammar.PROPOSITIONAL`), which :data:`LTLF` extends,
and both are read by one parser (:func:`exact.logic._grammar.parse_postfix`). The words ``true``, ``false``,
``X``, ``WX``, ``U``, ``R``, ``F`` and ``G`` are reserved; a word is read whole, so ``Fa`` is the proposition ``Fa``,
not ``F a``.

The parser works without recursion; a formula whose syntax tree is deeper than
:data:`~exact._validation.MAX_NESTING` levels (``X X ... X a`` with 100 ``X``, or 101 operands joined by ``&``) is
refused, so that the later passes (propositions, NNF, progression, printing) stay within Python's stack.

Every syntax error raises :class:`InvalidFormula` with the position (0-based character offset), what was expected
there and what was found, followed by the formula and a caret under the position.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from ..._validation import MAX_NESTING, shown
from ...errors import InvalidAutomaton
from .._grammar import CONSTANTS, END, PROPOSITIONAL, Grammar, fold_postfix, parse_postfix, unknown_propositions


class InvalidFormula(InvalidAutomaton):
    """An LTLf formula is malformed or uses a proposition outside the declared AP (a kind of bad automaton)."""


#: LTLf's grammar: the propositional one (the guards', :data:`exact.logic._grammar.PROPOSITIONAL`, levels 1-4)
#: with the binary temporal operators at level 5 and the temporal prefix operators.
LTLF = Grammar(
    prefix=PROPOSITIONAL.prefix + ("X", "WX", "F", "G"), binary={**PROPOSITIONAL.binary, "U": (5, True), "R": (5, True)}
)
#: Prefix operators (level 6), binary Boolean operators (levels 1-4, loosest first), binary temporal operators.
UNARY = LTLF.prefix
BOOLEAN_BINARY = tuple(PROPOSITIONAL.binary)
TEMPORAL_BINARY = tuple(op for op in LTLF.binary if op not in PROPOSITIONAL.binary)
#: The operator words (reserved: not propositions in LTLf), prefix then binary.
OPERATOR_WORDS = tuple(op for op in (*LTLF.prefix, *LTLF.binary) if op in LTLF.words)
RESERVED = CONSTANTS + OPERATOR_WORDS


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
    level, right = LTLF.binary[f.op]
    # an operand at the same level needs parentheses on the side the operator does not associate to
    left_text = _text(f.args[0], level + 1 if right else level)
    right_text = _text(f.args[1], level if right else level + 1)
    text = f"{left_text} {f.op} {right_text}"
    return f"({text})" if level < context else text


#: What a syntax error of each kind (:data:`exact.logic._grammar.SYNTAX_ERRORS`) says was expected.
_EXPECTED = {
    "operand": f"a proposition, 'true', 'false', a prefix operator ({' '.join(LTLF.prefix)}) or '('",
    "closing": "')' or a binary operator",
    "operator": f"a binary operator ({' '.join(LTLF.binary)}) or the end of the formula",
}


def _pointer(text: str, at: int) -> str:
    return f"\n  {text}\n  {' ' * at}^"


def parse_formula(text: str, propositions: Sequence[str] | None = None) -> Formula:
    """Parse an LTLf formula (grammar in the module docstring; :func:`exact.logic._grammar.parse_postfix` with
    :data:`LTLF`, the guards' parser).

    With ``propositions`` (the model's AP), a proposition outside it is an error naming every such proposition.
    Raises :class:`InvalidFormula` with the position of a syntax error and what was expected there.
    """
    if not isinstance(text, str):
        raise InvalidFormula(f"an LTLf formula must be a string; got {type(text).__name__}")

    def error(kind: str, tok: str, at: int) -> InvalidFormula:
        if kind == "nesting":
            return InvalidFormula(
                f"formula {shown(text)} nests deeper than {MAX_NESTING} levels (the most a formula "
                f"may have; docs/ltlf.md)"
            )
        if kind == "character":
            return InvalidFormula(
                f"formula {shown(text)}: unexpected character {tok!r} at position {at}" + _pointer(text, at)
            )
        found = "the end of the formula" if tok == END else repr(tok)
        return InvalidFormula(
            f"formula {shown(text)}: expected {_EXPECTED[kind]} at position {at}, found {found}" + _pointer(text, at)
        )

    postfix = parse_postfix(text, LTLF, error)
    if propositions is not None:
        _check_propositions(text, postfix, propositions)
    return fold_postfix([item for item, _ in postfix], LTLF, _atom, lambda op, args: Formula(op, args))


def _atom(item: tuple[str, ...]) -> Formula:
    return proposition(item[1]) if item[0] == "ap" else TRUE if item[0] == "true" else FALSE


def _check_propositions(text: str, postfix: Sequence[tuple[tuple[str, ...], int]], propositions: Sequence[str]) -> None:
    """Raise naming every proposition of the formula outside ``propositions`` (position of the first)."""
    unknown = unknown_propositions(postfix, propositions)
    if not unknown:
        return
    declared = set(propositions)
    names = list(dict.fromkeys(name for name, _ in unknown))
    hint = ""
    for name in names:
        for op in OPERATOR_WORDS:
            if name.startswith(op) and name[len(op) :] in declared:
                hint = f"; did you mean {op + ' ' + name[len(op) :]!r}? (an operator needs a space before its operand)"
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
            raise InvalidFormula(
                f"a formula object nests deeper than {MAX_NESTING} levels (the most a formula may have)"
            )
        if propositions is not None:
            unknown = sorted(formula.propositions - set(propositions))
            if unknown:
                raise InvalidFormula(
                    f"formula {str(formula)!r}: unknown proposition{'s' if len(unknown) > 1 else ''} "
                    f"{', '.join(map(repr, unknown))} (the propositions are: {', '.join(propositions) or 'none'})"
                )
        return formula
    return parse_formula(formula, propositions)
