"""The grammar of Cassandra's ``.pomdp`` files: the tokens, the statements and the tables they write
(:mod:`exact.io.cassandra` says which forms are read). Every fault is an :class:`~exact.errors.InvalidModelFile`
naming ``<source>:<line>:<column>``."""

from __future__ import annotations

import re
from fractions import Fraction
from typing import NamedTuple

from ..errors import InvalidModelFile
from ..model.pomdp import ROW_SUM_TOLERANCE

KEYWORDS = ("discount", "values", "states", "actions", "observations", "start", "T", "O", "R")
#: Words that cannot name a state, an action or an observation.
RESERVED = KEYWORDS + ("uniform", "identity", "reset", "include", "exclude", "reward", "cost")
_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")
#: A name of the format: a letter, then letters, digits, '_' or '-'.
NAME = re.compile(r"[A-Za-z][A-Za-z0-9_\-]*")
_TOKEN = re.compile(r":|[^\s:]+")

#: ``table[a][s][x]``: T(x | s, a) or O(x | s, a).
Table = dict[str, dict[str, dict[str, Fraction]]]
#: Where each row was last written, for the messages: ``(T or O, a, s) -> token``.
Written = dict[tuple[str, str, str], "Token"]


class Token(str):
    """A token with its line and column."""

    line: int
    column: int


class Parsed(NamedTuple):
    """A file as read, under the names of :class:`~exact.io.cassandra.CassandraPOMDP`."""

    states: tuple[str, ...]
    actions: tuple[str, ...]
    observations: tuple[str, ...]
    start: dict[str, Fraction]
    transition: Table
    observation: Table
    discount: Fraction | None
    values: str | None
    rewards: int


class Parser:
    """The reader of one ``.pomdp`` text (:meth:`parse`)."""

    def __init__(self, text: str, source: str) -> None:
        self.source = source
        self.tokens: list[Token] = []
        for n, raw in enumerate(text.splitlines(), start=1):
            raw = raw.split("#", 1)[0]
            for m in _TOKEN.finditer(raw):
                tok = Token(m.group())
                tok.line, tok.column = n, m.start() + 1
                self.tokens.append(tok)
        self.end = (len(text.splitlines()) + 1, 1)  # reported for what is missing: the end of the file
        self.names: dict[str, tuple[str, ...]] = {}
        self.known: dict[str, frozenset[str]] = {}  # the same names, for O(1) look-ups
        self.values: dict[str, Fraction] = {}
        self.rewards = 0

    def fail(self, at: Token | None, message: str) -> InvalidModelFile:
        line, column = (at.line, at.column) if isinstance(at, Token) else self.end
        return InvalidModelFile(f"{self.source}:{line}:{column}: {message}")

    def statements(self) -> list[list[Token]]:
        """The token list cut before every keyword that starts a statement (a keyword followed by ':', or
        'start include'/'start exclude')."""
        out: list[list[Token]] = []
        toks = self.tokens
        for i, tok in enumerate(toks):
            nxt = toks[i + 1] if i + 1 < len(toks) else None
            starts = (
                tok in KEYWORDS
                and nxt is not None
                and (nxt == ":" or (tok == "start" and nxt in ("include", "exclude")))
            )
            if starts:
                out.append([tok])
            elif not out:
                raise self.fail(
                    tok, f"unexpected {tok!r}: a statement starts with one of {', '.join(KEYWORDS)} followed by ':'"
                )
            else:
                out[-1].append(tok)
        return out

    # --- values

    # --- values

    def number(self, tok: Token, *, probability: bool = True) -> Fraction:
        value = self.values.get(tok)  # files repeat few distinct numbers (0 above all): parse each text once
        if value is None:
            if not _NUMBER.fullmatch(tok):
                raise self.fail(tok, f"{tok!r} is not a number")
            value = self.values[str(tok)] = Fraction(tok)
        if probability and not 0 <= value <= 1:
            raise self.fail(tok, f"probability {tok} is not in [0, 1]")
        return value

    def refs(self, tok: Token, kind: str) -> list[str]:
        """The names a reference stands for: ``*`` (all), a name, or a number."""
        names = self.names[kind]
        if tok == "*":
            return list(names)
        if tok in self.known[kind]:
            return [tok]
        if tok.isdigit() and int(tok) < len(names):
            return [names[int(tok)]]
        shown = ", ".join(names[:8]) + (", ..." if len(names) > 8 else "")
        raise self.fail(tok, f"unknown {kind} {tok!r} ({kind}s: {shown}; or a number 0..{len(names) - 1}, or *)")

    def numbers(
        self, toks: list[Token], count: int, what: str, at: Token, *, probability: bool = True
    ) -> list[Fraction]:
        for tok in toks:
            if tok in ("uniform", "identity", "reset"):
                raise self.fail(
                    tok,
                    f"'{tok}' cannot stand for {what} (uniform: T and O rows and matrices, start; "
                    "identity: T matrices; reset: T rows)",
                )
        if len(toks) != count:
            where = toks[count] if len(toks) > count else at
            raise self.fail(where, f"{what} needs {count} numbers; {len(toks)} given")
        return [self.number(t, probability=probability) for t in toks]

    # --- statements

    # --- statements

    def parse(self) -> Parsed:
        """The whole file: the declarations and settings, then the T:, O: and R: lines."""
        discount, values, start_stmt, body = self.header()
        states = self.names["state"]
        start = self.start(start_stmt) if start_stmt else {s: Fraction(1, len(states)) for s in states}
        transition, observation = self.tables(body, start)
        return Parsed(
            states=states,
            actions=self.names["action"],
            observations=self.names["observation"],
            start=start,
            transition=transition,
            observation=observation,
            discount=discount,
            values=values,
            rewards=self.rewards,
        )

    def header(self) -> tuple[Fraction | None, str | None, list[Token] | None, list[list[Token]]]:
        """``(discount, values, the start statement, the T:, O: and R: statements)``, with the declarations of the
        states, actions and observations read (all three needed, before any T:, O: or R: line)."""
        discount: Fraction | None = None
        values: str | None = None
        start_stmt = None
        body: list[list[Token]] = []
        for stmt in self.statements():
            head = stmt[0]
            if head in ("states", "actions", "observations"):
                if body:
                    raise self.fail(head, f"'{head}:' must come before the T:, O: and R: lines")
                self.declare(stmt)
            elif head == "discount":
                if len(stmt) != 3:
                    raise self.fail(head, "discount: needs one number")
                discount = self.number(stmt[2], probability=False)
            elif head == "values":
                if len(stmt) != 3 or stmt[2] not in ("reward", "cost"):
                    raise self.fail(stmt[-1], "values: must be 'reward' or 'cost'")
                values = str(stmt[2])
            elif head == "start":
                if start_stmt is not None:
                    raise self.fail(head, "start is given twice")
                start_stmt = stmt
            else:
                body.append(stmt)
        for kind in ("state", "action", "observation"):
            if kind not in self.names:
                raise self.fail(None, f"no '{kind}s:' declaration")
        return discount, values, start_stmt, body

    def tables(self, body: list[list[Token]], start: dict[str, Fraction]) -> tuple[Table, Table]:
        """T and O from the T: and O: statements in order (the R: lines checked), each row summing to 1; zero
        entries left out."""
        transition: Table = {a: {} for a in self.names["action"]}
        observation: Table = {a: {} for a in self.names["action"]}
        where: Written = {}
        for stmt in body:
            if stmt[0] == "T":
                self.table(stmt, transition, "state", where, start)
            elif stmt[0] == "O":
                self.table(stmt, observation, "observation", where, start)
            else:
                self.reward(stmt)
        for table, name in ((transition, "T"), (observation, "O")):
            for a in self.names["action"]:
                for s in self.names["state"]:
                    row = table[a].get(s)
                    if not row:
                        raise self.fail(None, f"{name}(.|{s}, {a}) is never given (every row must sum to 1)")
                    total = sum(row.values(), Fraction(0))
                    if not abs(total - 1) <= ROW_SUM_TOLERANCE:
                        raise self.fail(
                            where[name, a, s],
                            f"{name}(.|{s}, {a}) sums to {float(total):.12g} (must be 1 within {ROW_SUM_TOLERANCE})",
                        )
        transition, observation = (
            {a: {s: {x: p for x, p in row.items() if p} for s, row in rows.items()} for a, rows in table.items()}
            for table in (transition, observation)
        )
        return transition, observation

    def declare(self, stmt: list[Token]) -> None:
        kind = str(stmt[0])[:-1]
        if kind in self.names:
            raise self.fail(stmt[0], f"'{stmt[0]}:' is declared twice")
        items = stmt[2:]
        if not items:
            raise self.fail(stmt[1], f"'{stmt[0]}:' needs a count or a list of names")
        if len(items) == 1 and items[0].isdigit():
            count = int(items[0])
            if count < 1:
                raise self.fail(items[0], f"at least one {kind} is needed")
            self.names[kind] = tuple(str(i) for i in range(count))
            self.known[kind] = frozenset(self.names[kind])
            return
        seen: list[str] = []
        for tok in items:
            if not NAME.fullmatch(tok):
                raise self.fail(tok, f"{tok!r} is not a {kind} name (a letter, then letters, digits, '_' or '-')")
            if tok in RESERVED:
                raise self.fail(tok, f"{tok!r} is a keyword of the format and cannot name a {kind}")
            if tok in seen:
                raise self.fail(tok, f"{kind} {tok!r} is declared twice")
            seen.append(str(tok))
        self.names[kind] = tuple(seen)
        self.known[kind] = frozenset(seen)

    def start(self, stmt: list[Token]) -> dict[str, Fraction]:
        states = self.names["state"]
        if stmt[1] in ("include", "exclude"):
            if len(stmt) < 4 or stmt[2] != ":":
                raise self.fail(stmt[1], f"start {stmt[1]}: needs a list of states")
            chosen = []
            for tok in stmt[3:]:
                chosen += [s for s in self.refs(tok, "state") if s not in chosen]
            keep = chosen if stmt[1] == "include" else [s for s in states if s not in chosen]
            if not keep:
                raise self.fail(stmt[1], "start exclude: leaves no state")
            return {s: Fraction(1, len(keep)) for s in keep}
        items = stmt[2:]
        if not items:
            raise self.fail(stmt[1], "start: needs a distribution, 'uniform' or a state")
        if len(items) == 1 and items[0] == "uniform":
            return {s: Fraction(1, len(states)) for s in states}
        if len(items) == 1 and (items[0] in states or (items[0].isdigit() and len(states) > 1)):
            (s,) = self.refs(items[0], "state")
            return {s: Fraction(1)}
        probs = self.numbers(items, len(states), "start:", stmt[1])
        total = sum(probs, Fraction(0))
        if not abs(total - 1) <= ROW_SUM_TOLERANCE:
            raise self.fail(stmt[0], f"start distribution sums to {float(total):.12g} (must be 1)")
        return {s: p for s, p in zip(states, probs, strict=True) if p}

    def split(self, stmt: list[Token]) -> list[list[Token]]:
        """``T: a : s : s' p`` -> [[a], [s], [s', p]]: the parts between the colons after the first."""
        parts: list[list[Token]] = [[]]
        for tok in stmt[2:]:
            if tok == ":":
                parts.append([])
            else:
                parts[-1].append(tok)
        return parts

    def table(self, stmt: list[Token], table: Table, domain: str, where: Written, start: dict[str, Fraction]) -> None:
        """One T: or O: statement into ``table[a][s][x]``; rows written replace earlier values entry by entry."""
        name = str(stmt[0])
        parts = self.split(stmt)
        if len(parts) > 3 or any(not p for p in parts[:-1]) or (len(parts) < 3 and not parts[-1]):
            raise self.fail(
                stmt[0],
                f"malformed {name}: line (forms: '{name}: a : s : x p', '{name}: a : s' then a "
                f"row, '{name}: a' then a matrix)",
            )
        if len(parts) > 1 and len(parts[0]) != 1:
            raise self.fail(parts[0][-1], f"{name}: expects one action before ':'")
        actions = self.refs(parts[0][0], "action")
        if len(parts) == 3:
            self.entry(stmt, parts, actions, table, domain, where)
        elif len(parts) == 2:
            self.row(stmt, parts, actions, table, domain, where, start)
        else:
            self.matrix(stmt, parts, actions, table, domain, where)

    def entry(
        self, stmt: list[Token], parts: list[list[Token]], actions: list[str], table: Table, domain: str, where: Written
    ) -> None:
        """``T: a : s : x p``: one entry of every row it names."""
        name = str(stmt[0])
        if len(parts[1]) != 1 or len(parts[2]) != 2:
            raise self.fail(stmt[0], f"{name}: a : s : x needs one state, one {domain} and a probability")
        (s_tok,), (x_tok, p_tok) = parts[1], parts[2]
        p = self.number(p_tok)
        for a in actions:
            for s in self.refs(s_tok, "state"):
                for x in self.refs(x_tok, domain):
                    row = table[a].setdefault(s, {})
                    row[x] = p
                    where[name, a, s] = p_tok

    def row(
        self,
        stmt: list[Token],
        parts: list[list[Token]],
        actions: list[str],
        table: Table,
        domain: str,
        where: Written,
        start: dict[str, Fraction],
    ) -> None:
        """``T: a : s`` then a row of numbers, ``uniform`` or (T only) ``reset``: the rows it names."""
        name, targets = str(stmt[0]), self.names[domain]
        if len(parts[0]) != 1 or len(parts[1]) < 1:
            raise self.fail(stmt[0], f"{name}: a : s needs a row")
        s_tok, values = parts[1][0], parts[1][1:]
        if not values:
            raise self.fail(s_tok, f"{name}: a : s needs a row of {len(targets)} numbers after the state")
        if len(values) == 1 and values[0] == "uniform":
            row = {x: Fraction(1, len(targets)) for x in targets}
        elif len(values) == 1 and values[0] == "reset" and name == "T":
            row = dict(start)
        else:
            numbers = self.numbers(values, len(targets), f"a row of {name}:", s_tok)
            row = {x: p for x, p in zip(targets, numbers, strict=True) if p}
        for a in actions:
            for s in self.refs(s_tok, "state"):
                table[a][s] = dict(row)
                where[name, a, s] = s_tok

    def matrix(
        self, stmt: list[Token], parts: list[list[Token]], actions: list[str], table: Table, domain: str, where: Written
    ) -> None:
        """``T: a`` then a matrix of numbers, ``uniform`` or (T only) ``identity``: every row of the actions."""
        name, targets, sources = str(stmt[0]), self.names[domain], self.names["state"]
        values = parts[0][1:]
        if not values:
            raise self.fail(stmt[0], f"{name}: a needs a matrix, 'uniform'" + (" or 'identity'" if name == "T" else ""))
        if len(values) == 1 and values[0] == "uniform":
            rows = {s: {x: Fraction(1, len(targets)) for x in targets} for s in sources}
        elif len(values) == 1 and values[0] == "identity" and name == "T":
            rows = {s: {s: Fraction(1)} for s in sources}
        else:
            size = f"the matrix of {name}: ({len(sources)} x {len(targets)})"
            flat = self.numbers(values, len(sources) * len(targets), size, stmt[0])
            width = len(targets)
            rows = {
                s: {x: p for x, p in zip(targets, flat[i * width : (i + 1) * width], strict=True) if p}
                for i, s in enumerate(sources)
            }
        for a in actions:
            for s in sources:
                table[a][s] = dict(rows[s])
                where[name, a, s] = stmt[0]

    def reward(self, stmt: list[Token]) -> None:
        """An R: line: references and numbers are checked, the values are ignored."""
        parts = self.split(stmt)
        kinds = ("action", "state", "state", "observation")
        for i, part in enumerate(parts):
            if i >= len(kinds) or not part:
                raise self.fail(stmt[0], "malformed R: line")
            self.refs(part[0], kinds[i])
            for tok in part[1:]:
                self.number(tok, probability=False)
        self.rewards += 1
