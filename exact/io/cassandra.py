"""Cassandra's ``.pomdp`` format (pomdp-solve, SARSOP, POMDPs.jl's POMDPFiles, pomdp_py): read, write, convert.

Read: :func:`read_cassandra` / :func:`parse_cassandra` give a :class:`CassandraPOMDP` with exact tables; every
probability is the :class:`~fractions.Fraction` of its decimal text (``0.1`` is 1/10), so the rational engine can
run on it. Supported, as documented by Cassandra: ``discount``, ``values``, ``states`` / ``actions`` /
``observations`` (a count, names ``0..n-1``, or a list of names), ``start`` (a vector, ``uniform``, a state by name
or number, ``start include:`` / ``start exclude:`` lists), and ``T:`` / ``O:`` in every form (single entries
``T: a : s : s' p``, rows ``T: a : s`` followed by |S| numbers, ``uniform`` or ``reset`` (= the start
distribution), matrices ``T: a`` followed by |S|x|S| numbers, ``uniform`` or ``identity``; ``O:`` likewise with
observations, ``uniform`` only), with ``*`` for every action, state or observation and later entries overriding
earlier ones. Names and numbers can be used alike to refer to states, actions and observations. ``R:`` lines are
parsed (their references are checked) and **ignored**: rewards play no part here (:attr:`CassandraPOMDP.rewards`
counts them). Without ``start`` the start distribution is uniform. Comments run from ``#`` to the end of the line.

Every malformed file raises :class:`~exact.errors.InvalidModelFile` with ``<source>:<line>:<column>: <what>``.

Semantics: Cassandra's O(o | s', a) is emitted on *arrival* in s' after action a, and the next action knows it.
:meth:`CassandraPOMDP.to_arrival` hands it to the exact lookahead construction of :mod:`exact.io.arrival`
(evaluate it under the transition-last convention: horizon T = T Cassandra steps, y = (o_{1:T}, a_{0:T-1})).

Write: :func:`cassandra_text` writes a :class:`CassandraPOMDP` (``uniform`` for uniform rows, exact decimals where
the fraction has one, else 17 significant digits: such a file reads back to the same floats, not the same fractions); :func:`cassandra_from_model` converts one of our models (emission on departure) to Cassandra's
semantics exactly, with states (v, o) = "in v, last emitted o": T((v', o) | (v, .), a) = E(o | v, a) Delta(v' | v, a),
O(o' | (v', o), a) = 1[o' = o], start((v, o_first)) = mu_0(v); |V| x |O| states at most (reachable part).
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

from .._validation import check_names
from ..errors import InvalidModel, InvalidModelFile
from ..model.pomdp import ROW_SUM_TOLERANCE, LabeledPOMDP
from ..model.problem import Problem
from ..model.tables import decimal_fraction, float_tables
from .arrival import ArrivalPOMDP, arrival_problem

_KEYWORDS = ("discount", "values", "states", "actions", "observations", "start", "T", "O", "R")
_RESERVED = _KEYWORDS + ("uniform", "identity", "reset", "include", "exclude", "reward", "cost")
_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?")
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_\-]*")
_TOKEN = re.compile(r":|[^\s:]+")


@dataclass(frozen=True, eq=False)
class CassandraPOMDP:
    """A ``.pomdp`` file as read: ``transition[a][s]`` = {s': T(s'|s,a)}, ``observation[a][s']`` = {o: O(o|s',a)}
    (the observation of the state *entered* after a), ``start`` = {s: b_0(s)}; zero entries left out, all Fractions.
    ``discount`` and ``values`` as given (unused here); ``rewards``: the number of ``R:`` lines, ignored."""

    states: tuple[str, ...]
    actions: tuple[str, ...]
    observations: tuple[str, ...]
    start: Mapping[str, Fraction]
    transition: Mapping[str, Mapping[str, Mapping[str, Fraction]]]
    observation: Mapping[str, Mapping[str, Mapping[str, Fraction]]]
    discount: Fraction | None = None
    values: str | None = None
    rewards: int = 0

    def __post_init__(self) -> None:
        for kind, names in (("state", self.states), ("action", self.actions), ("observation", self.observations)):
            object.__setattr__(self, f"{kind}s", check_names(kind, names))
        for table, name in ((self.transition, "T"), (self.observation, "O")):
            for a in self.actions:
                missing = [s for s in self.states if s not in table.get(a, {})]
                if missing:
                    raise InvalidModel(f"{name}(.|{missing[0]}, {a}) is missing")

    def to_arrival(self, labels: Mapping[str, Sequence[str]] | None = None) -> ArrivalPOMDP:
        """The arrival POMDP with propositions ``labels`` (proposition -> the states where it holds)."""
        labels = dict(labels or {})
        for p, where in labels.items():
            for s in where:
                if s not in self.states:
                    raise InvalidModelFile(f"label {p!r}: unknown state {s!r} (states: {', '.join(self.states)})")
        per_state = {s: frozenset(p for p, where in labels.items() if s in where) for s in self.states}
        return ArrivalPOMDP(
            states=self.states,
            actions=self.actions,
            observations=self.observations,
            transition=self.transition,
            observation=self.observation,
            initial=self.start,
            propositions=tuple(labels),
            labels=per_state,
        )


def read_cassandra(path: str | Path) -> CassandraPOMDP:
    """Read the ``.pomdp`` file at ``path`` (module docstring)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise InvalidModelFile(f"{path}: cannot read the file ({err.strerror or err})") from err
    except UnicodeDecodeError as err:
        raise InvalidModelFile(f"{path}: not UTF-8 text ({err.reason} at byte {err.start})") from err
    return parse_cassandra(text, source=str(path))


def parse_cassandra(text: str, *, source: str = "<pomdp>") -> CassandraPOMDP:
    """Parse the text of a ``.pomdp`` file; ``source`` names it in error messages."""
    return _Parser(text, source).parse()


class _Token(str):
    line: int
    column: int


class _Parser:
    def __init__(self, text: str, source: str):
        self.source = source
        self.tokens: list[_Token] = []
        for n, raw in enumerate(text.splitlines(), start=1):
            raw = raw.split("#", 1)[0]
            for m in _TOKEN.finditer(raw):
                tok = _Token(m.group())
                tok.line, tok.column = n, m.start() + 1
                self.tokens.append(tok)
        self.end = (len(text.splitlines()) + 1, 1)  # reported for what is missing: the end of the file
        self.names: dict[str, tuple[str, ...]] = {}
        self.known: dict[str, frozenset] = {}  # the same names, for O(1) look-ups
        self.values: dict[str, Fraction] = {}
        self.rewards = 0

    def fail(self, at, message: str) -> InvalidModelFile:
        line, column = (at.line, at.column) if isinstance(at, _Token) else self.end
        return InvalidModelFile(f"{self.source}:{line}:{column}: {message}")

    def statements(self) -> list[list[_Token]]:
        """The token list cut before every keyword that starts a statement (a keyword followed by ':', or
        'start include'/'start exclude')."""
        out: list[list[_Token]] = []
        toks = self.tokens
        for i, tok in enumerate(toks):
            nxt = toks[i + 1] if i + 1 < len(toks) else None
            starts = (
                tok in _KEYWORDS
                and nxt is not None
                and (nxt == ":" or (tok == "start" and nxt in ("include", "exclude")))
            )
            if starts:
                out.append([tok])
            elif not out:
                raise self.fail(
                    tok, f"unexpected {tok!r}: a statement starts with one of {', '.join(_KEYWORDS)} followed by ':'"
                )
            else:
                out[-1].append(tok)
        return out

    # --- values

    def number(self, tok: _Token, *, probability: bool = True) -> Fraction:
        value = self.values.get(tok)  # files repeat few distinct numbers (0 above all): parse each text once
        if value is None:
            if not _NUMBER.fullmatch(tok):
                raise self.fail(tok, f"{tok!r} is not a number")
            value = self.values[str(tok)] = Fraction(tok)
        if probability and not 0 <= value <= 1:
            raise self.fail(tok, f"probability {tok} is not in [0, 1]")
        return value

    def refs(self, tok: _Token, kind: str) -> list[str]:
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

    def numbers(self, toks: list[_Token], count: int, what: str, at: _Token, **kw) -> list[Fraction]:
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
        return [self.number(t, **kw) for t in toks]

    # --- statements

    def parse(self) -> CassandraPOMDP:
        discount = values = None
        start_stmt = None
        body: list[list[_Token]] = []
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
        states = self.names["state"]
        start = self.start(start_stmt) if start_stmt else {s: Fraction(1, len(states)) for s in states}
        T = {a: {} for a in self.names["action"]}
        O = {a: {} for a in self.names["action"]}
        where: dict = {}
        for stmt in body:
            if stmt[0] == "T":
                self.table(stmt, T, "state", where, start)
            elif stmt[0] == "O":
                self.table(stmt, O, "observation", where, start)
            else:
                self.reward(stmt)
        for table, domain, name in ((T, "state", "T"), (O, "observation", "O")):
            for a in self.names["action"]:
                for s in states:
                    row = table[a].get(s)
                    if not row:
                        raise self.fail(None, f"{name}(.|{s}, {a}) is never given (every row must sum to 1)")
                    total = sum(row.values())
                    if not abs(total - 1) <= ROW_SUM_TOLERANCE:
                        raise self.fail(
                            where[name, a, s],
                            f"{name}(.|{s}, {a}) sums to {float(total):.12g} (must be 1 within {ROW_SUM_TOLERANCE})",
                        )
        T, O = (
            {a: {s: {x: p for x, p in row.items() if p} for s, row in rows.items()} for a, rows in table.items()}
            for table in (T, O)
        )
        return CassandraPOMDP(
            states=states,
            actions=self.names["action"],
            observations=self.names["observation"],
            start=start,
            transition=T,
            observation=O,
            discount=discount,
            values=values,
            rewards=self.rewards,
        )

    def declare(self, stmt: list[_Token]) -> None:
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
            if not _NAME.fullmatch(tok):
                raise self.fail(tok, f"{tok!r} is not a {kind} name (a letter, then letters, digits, '_' or '-')")
            if tok in _RESERVED:
                raise self.fail(tok, f"{tok!r} is a keyword of the format and cannot name a {kind}")
            if tok in seen:
                raise self.fail(tok, f"{kind} {tok!r} is declared twice")
            seen.append(str(tok))
        self.names[kind] = tuple(seen)
        self.known[kind] = frozenset(seen)

    def start(self, stmt: list[_Token]) -> dict[str, Fraction]:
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
        total = sum(probs)
        if not abs(total - 1) <= ROW_SUM_TOLERANCE:
            raise self.fail(stmt[0], f"start distribution sums to {float(total):.12g} (must be 1)")
        return {s: p for s, p in zip(states, probs) if p}

    def split(self, stmt: list[_Token]) -> list[list[_Token]]:
        """``T: a : s : s' p`` -> [[a], [s], [s', p]]: the parts between the colons after the first."""
        parts: list[list[_Token]] = [[]]
        for tok in stmt[2:]:
            if tok == ":":
                parts.append([])
            else:
                parts[-1].append(tok)
        return parts

    def table(self, stmt: list[_Token], table: dict, domain: str, where: dict, start: dict) -> None:
        """One T: or O: statement into ``table[a][s][x]``; rows written replace earlier values entry by entry."""
        name = str(stmt[0])
        parts = self.split(stmt)
        targets = self.names[domain]
        sources = self.names["state"]
        if len(parts) > 3 or any(not p for p in parts[:-1]) or (len(parts) < 3 and not parts[-1]):
            raise self.fail(
                stmt[0],
                f"malformed {name}: line (forms: '{name}: a : s : x p', '{name}: a : s' then a "
                f"row, '{name}: a' then a matrix)",
            )
        if len(parts) > 1 and len(parts[0]) != 1:
            raise self.fail(parts[0][-1], f"{name}: expects one action before ':'")
        actions = self.refs(parts[0][0], "action")
        rows: dict[str, dict[str, Fraction]]
        if len(parts) == 3:  # single entry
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
            return
        if len(parts) == 2:  # a row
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
                row = {
                    x: p for x, p in zip(targets, self.numbers(values, len(targets), f"a row of {name}:", s_tok)) if p
                }
            for a in actions:
                for s in self.refs(s_tok, "state"):
                    table[a][s] = dict(row)
                    where[name, a, s] = s_tok
            return
        values = parts[0][1:]
        if not values:
            raise self.fail(stmt[0], f"{name}: a needs a matrix, 'uniform'" + (" or 'identity'" if name == "T" else ""))
        if len(values) == 1 and values[0] == "uniform":
            rows = {s: {x: Fraction(1, len(targets)) for x in targets} for s in sources}
        elif len(values) == 1 and values[0] == "identity" and name == "T":
            rows = {s: {s: Fraction(1)} for s in sources}
        else:
            flat = self.numbers(
                values, len(sources) * len(targets), f"the matrix of {name}: ({len(sources)} x {len(targets)})", stmt[0]
            )
            rows = {
                s: {x: p for x, p in zip(targets, flat[i * len(targets) : (i + 1) * len(targets)]) if p}
                for i, s in enumerate(sources)
            }
        for a in actions:
            for s in sources:
                table[a][s] = dict(rows[s])
                where[name, a, s] = stmt[0]

    def reward(self, stmt: list[_Token]) -> None:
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


# ----------------------------------------------------------------------------------------------------- writing


def _decimal(p: Fraction) -> str:
    """The exact decimal of ``p`` when it has one (denominator 2^i 5^j), else 17 significant digits."""
    d, twos, fives = p.denominator, 0, 0
    while d % 2 == 0:
        d //= 2
        twos += 1
    while d % 5 == 0:
        d //= 5
        fives += 1
    if d != 1:
        return repr(float(p))
    digits = max(twos, fives)
    scaled = p.numerator * 10**digits // p.denominator
    text = str(scaled).rjust(digits + 1, "0")
    whole, frac = text[: len(text) - digits], text[len(text) - digits :]
    return whole + ("." + frac.rstrip("0") if frac.rstrip("0") else "")


def cassandra_text(pomdp: CassandraPOMDP) -> str:
    """The ``.pomdp`` text of ``pomdp``: names where every name of a kind is a Cassandra identifier, else a count
    (with the names in comments); one ``T: a : s`` and ``O: a : s'`` row line per pair, exact decimals."""
    lines = ["# written by exact-perception (exact.io.cassandra)"]
    if pomdp.discount is not None:
        lines.append(f"discount: {_decimal(pomdp.discount)}")
    if pomdp.values is not None:
        lines.append(f"values: {pomdp.values}")
    refs = {}
    for kind, names in (("states", pomdp.states), ("actions", pomdp.actions), ("observations", pomdp.observations)):
        if all(_NAME.fullmatch(n) and n not in _RESERVED for n in names):
            lines.append(f"{kind}: {' '.join(names)}")
            refs[kind] = {n: n for n in names}
        else:
            lines.append(f"{kind}: {len(names)}")
            lines += [f"#   {i} = {n}" for i, n in enumerate(names)]
            refs[kind] = {n: str(i) for i, n in enumerate(names)}

    def values(row: Mapping[str, Fraction], domain: Sequence[str]) -> str:
        if len(row) == len(domain) and all(p == Fraction(1, len(domain)) for p in row.values()):
            return "uniform"  # exact even where 1/n has no decimal
        return " ".join(_decimal(row.get(x, Fraction(0))) for x in domain)

    lines.append("start: " + values(pomdp.start, pomdp.states))
    for table, name, domain in ((pomdp.transition, "T", pomdp.states), (pomdp.observation, "O", pomdp.observations)):
        for a in pomdp.actions:
            for s in pomdp.states:
                lines.append(f"{name}: {refs['actions'][a]} : {refs['states'][s]} {values(table[a][s], domain)}")
    return "\n".join(lines) + "\n"


def cassandra_from_model(model: LabeledPOMDP) -> tuple[CassandraPOMDP, tuple]:
    """Our model (emission on departure) in Cassandra's semantics (module docstring); returns the POMDP and
    ``origin[i] = (v, o)`` for its i-th state. The numbers are the model's exact ones (``model.exact``), else its
    floats, each written as the decimal it reads as (:func:`exact.model.tables.decimal_fraction`; such a row need
    not sum to exactly 1, and the reader then takes the model as floats: these rows are numbers to write, not exact
    tables)."""
    if model.exact is not None:
        tables, number = model.exact, (lambda p: p)
    else:
        tables, number = float_tables(model), decimal_fraction
    T = [[{j: number(p) for j, p in row} for row in rows] for rows in tables.transition]
    E = [[{o: number(p) for o, p in row} for row in rows] for rows in tables.emission]
    mu0 = {v: number(p) for v, p in tables.initial}
    pairs: list[tuple[int, int]] = [(v, 0) for v in sorted(mu0)]
    index = {p: i for i, p in enumerate(pairs)}
    rows: dict[tuple[int, int], dict] = {}
    i = 0
    while i < len(pairs):
        v, _ = pairs[i]
        i += 1
        for a in range(model.n_actions):
            for o, e in E[a][v].items():
                for w, t in sorted(T[a][v].items()):
                    p = t * e
                    if p:
                        if (w, o) not in index:
                            index[w, o] = len(pairs)
                            pairs.append((w, o))
                        rows.setdefault((a, v), {})[w, o] = p
    names = tuple(f"{model.states[v]}_{model.observations[o]}" for v, o in pairs)
    if len(set(names)) < len(names):
        names = tuple(f"x{i}" for i in range(len(pairs)))
    transition = {
        model.actions[a]: {names[index[x]]: {names[index[y]]: p for y, p in rows[a, x[0]].items()} for x in pairs}
        for a in range(model.n_actions)
    }
    observation = {
        model.actions[a]: {names[index[x]]: {model.observations[x[1]]: Fraction(1)} for x in pairs}
        for a in range(model.n_actions)
    }
    start = {names[index[(v, 0)]]: p for v, p in mu0.items()}
    pomdp = CassandraPOMDP(
        states=names,
        actions=model.actions,
        observations=model.observations,
        start=start,
        transition=transition,
        observation=observation,
    )
    return pomdp, tuple((model.states[v], model.observations[o]) for v, o in pairs)


def load_cassandra(
    path: str | Path,
    *,
    task: str,
    secret: str | None = None,
    labels: Mapping[str, Sequence[str]] | None = None,
    horizon: int = 5,
    memory: int = 1,
) -> Problem:
    """The :class:`~exact.model.problem.Problem` of the ``.pomdp`` file at ``path``: propositions ``labels``
    (proposition -> states), the LTLf ``task`` and ``secret`` over them, the lookahead construction
    (:func:`exact.io.arrival.arrival_problem`, transition-last convention)."""
    path = Path(path)
    pomdp = read_cassandra(path)
    if pomdp.rewards:
        warnings.warn(
            f"{path}: {pomdp.rewards} R: line(s) parsed and not used (rewards play no part here)", stacklevel=2
        )
    return arrival_problem(
        pomdp.to_arrival(labels),
        name=path.stem,
        task=task,
        secret=secret,
        horizon=horizon,
        memory=memory,
        description=f"{path.name} (Cassandra .pomdp; rewards ignored)",
    )
