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
the fraction has one, else 17 significant digits: such a file reads back to the same floats, not the same
fractions); :func:`cassandra_from_model` converts one of our models (emission on departure) to Cassandra's semantics
exactly, with states (v, o) = "in v, last emitted o": T((v', o) | (v, .), a) = E(o | v, a) Delta(v' | v, a),
O(o' | (v', o), a) = 1[o' = o], start((v, o_first)) = mu_0(v); |V| x |O| states at most (reachable part). The
grammar is :mod:`exact.io._cassandra_grammar`.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

from .._validation import check_names
from ..errors import InvalidModel, InvalidModelFile
from ..model.pomdp import LabeledPOMDP
from ..model.problem import Problem
from ..model.tables import decimal_fraction, float_tables
from ._cassandra_grammar import NAME, RESERVED, Parser
from .arrival import ArrivalPOMDP, arrival_problem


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
    return CassandraPOMDP(**Parser(text, source).parse()._asdict())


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
        if all(NAME.fullmatch(n) and n not in RESERVED for n in names):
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
    """Read a Cassandra ``.pomdp`` file into a :class:`~exact.model.problem.Problem`.

    Cassandra's O(o | s', a) is emitted on arrival in s'; the lookahead construction of :mod:`exact.io.arrival`
    turns it exactly into our emission on departure, under the transition-last convention (horizon T = T
    Cassandra steps). ``R:`` lines are parsed and ignored, with a warning.

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.pomdp`` file.
    task, secret : str
        LTLf formulas over the propositions of ``labels``: W_T and Z_T.
    labels : mapping, optional
        The propositions, ``{"proposition": [states where it holds]}``.
    horizon, memory : int
        The problem's default horizon T and controller memory K.

    Returns
    -------
    Problem
        The product of the converted model and the DFA of ``task`` and ``secret``, with exact numbers.

    Raises
    ------
    InvalidModelFile
        When the file is malformed (``<file>:<line>:<column>: <what>``), or a label names an unknown state.

    Examples
    --------
    A coin flipped once, and a glimpse of it that is right three times in four: H(Z_T | Y) = h(3/4).

    >>> import pathlib, tempfile
    >>> from exact import evaluate, load_cassandra
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "coin.pomdp"
    >>> _ = path.write_text('''states: coin heads tails
    ... actions: flip
    ... observations: h t
    ... start: coin
    ... T: flip : coin : heads 0.5
    ... T: flip : coin : tails 0.5
    ... T: flip : heads : heads 1
    ... T: flip : tails : tails 1
    ... O: flip : * uniform
    ... O: flip : heads 0.75 0.25
    ... O: flip : tails 0.25 0.75
    ... ''')
    >>> labels = {"heads": ["heads"], "tails": ["tails"]}
    >>> problem = load_cassandra(path, task="F (heads | tails)", secret="F heads", labels=labels, horizon=1)
    >>> controller = problem.controller(1)
    >>> ev = evaluate(problem.product, controller, controller.zero_parameters(), 1)
    >>> print(f"P = {ev.success_probability:.6f}, H = {ev.entropy_bits:.6f} bits")
    P = 1.000000, H = 0.811278 bits
    """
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
