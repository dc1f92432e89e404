"""POMDPs that emit on *arrival* (Cassandra's O(o | s', a), Storm's obs(s')), converted exactly to our emission on
*departure* (:mod:`exact.model.pomdp`).

An arrival POMDP moves s_{t+1} ~ T(. | s_t, a_t), then emits o_{t+1} ~ O(. | s_{t+1}, a_t); the agent chooses a_{t+1}
knowing o_1..o_{t+1} (in Storm also o_0, the observation of the initial state). In our models the state left at step
t emits o_t ~ E(. | v_t, a_t) and the controller sees it from a_{t+1} on, with emission and move independent given
(v_t, a_t). The observation of the state entered is therefore drawn *with* the move:

    J(s', o | s, a) = T(s' | s, a) O(o | s', a) = m_{s,a}(o) * J(s', o | s, a) / m_{s,a}(o),
    m_{s,a}(o) = sum_{s'} J(s', o | s, a)      (the law of the next observation).

Construction (lookahead): each state s is refined into (s, j), j = 0..n_s - 1, where j is drawn on entering s and fixes
the next observation z_a(j) of *every* action a: a comonotone coupling of the laws m_{s,a} over a (one uniform U in
[0, 1) cut at the cumulative sums of every m_{s,a} in observation order; j is the piece U falls in, of length
q_s(j), and z_a(j) is the observation whose piece of m_{s,a} contains it). Then

    E(o | (s, j), a)                 = 1[o = z_a(j)],
    Delta((s', j') | (s, j), a)      = J(s', z_a(j) | s, a) / m_{s,a}(z_a(j)) * q_{s'}(j'),
    mu_0((s, j))                     = mu_0(s) q_s(j),     L((s, j)) = L(s).

Given (s, a) the revealed z_a(j) has law m_{s,a} and the next state then has law J(s', z | s, a) / m(z): (o, s') has
law J. The other coordinates of j are never revealed and j' is drawn from s' alone, so every (state, observation,
action) sequence has the arrival POMDP's probability. Our o_t is its o_{t+1}: under the transition-last convention
with horizon T, a_t sees o_1..o_t, y = (o_{1:T}, a_{0:T-1}), and W_T, Z_T are read on s_T, as in the arrival POMDP
at time T; Storm's o_0 becomes the controller's initial observation
(:attr:`exact.model.problem.Problem.initial_observation`).

Size: sum_s n_s states, n_s <= 1 + sum_a (|supp m_{s,a}| - 1); n_s = 1 (and the state keeps its name) where every
action's next observation is certain, e.g. in Storm models with deterministic moves. Only states reachable from mu_0
are kept.

Per-observation action sets: ``available[o]`` are the actions of the states entered with observation o (all of them
must have rows for exactly those actions); :func:`exact.model.memory.availability_mask` turns them into a
controller mask. An action without a row in a state gets a self-loop emitting the first observation, which no
controller that honours the mask can take.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction

from .._validation import check_names
from ..errors import InvalidModel
from ..logic.ltlf import task_secret_dfa
from ..model.pomdp import ROW_SUM_TOLERANCE, LabeledPOMDP, as_availability, model_from_rows
from ..model.problem import Problem
from ..model.product import build_product
from ..model.tables import Tables, exact_tables
from ..model.time import TimeConvention

Row = Mapping[str, Fraction]
#: A row as the construction builds it.
Law = dict[str, Fraction]
#: A piece of the coupling: its length q_s(j) and the observations ``{a: z_a(j)}`` it fixes.
_Piece = tuple[Fraction, dict[str, str]]


@dataclass(frozen=True)
class Departure:
    """The result of :meth:`ArrivalPOMDP.to_departure`: the ``model``, with its exact tables ``model.exact`` (None
    when an input row does not sum to exactly 1, ``exact_missing`` says which); ``origin[v] = (s, j)`` for each
    state."""

    model: LabeledPOMDP
    exact_missing: str
    origin: tuple


@dataclass(frozen=True, eq=False)
class ArrivalPOMDP:
    """A POMDP emitting on arrival (module docstring). ``transition[a][s][s2]`` = T(s2 | s, a), a state missing
    from ``transition[a]`` does not offer a; ``observation[a][s2][o]`` = O(o | s2, a) (needed for the pairs that
    can be entered); ``initial[s]`` = mu_0(s); ``labels[s]`` = L(s); ``initial_observation`` is seen before the first
    action (Storm) or None (Cassandra). Probabilities are exact Fractions."""

    states: tuple[str, ...]
    actions: tuple[str, ...]
    observations: tuple[str, ...]
    transition: Mapping[str, Mapping[str, Row]]
    observation: Mapping[str, Mapping[str, Row]]
    initial: Row
    propositions: tuple[str, ...] = ()
    labels: Mapping[str, frozenset] | None = None
    available: Mapping[str, tuple[str, ...]] | None = None
    initial_observation: str | None = None

    def __post_init__(self) -> None:
        states = check_names("state", self.states)
        actions = check_names("action", self.actions)
        observations = check_names("observation", self.observations)
        propositions = check_names("proposition", self.propositions, allow_empty=True)
        known_states, known_observations = set(states), set(observations)
        for table, kind, domain in (
            (self.transition, "transition", known_states),
            (self.observation, "observation", known_observations),
        ):
            unknown = sorted(set(table) - set(actions))
            if unknown or set(actions) - set(table):
                raise InvalidModel(
                    f"{kind} must have one table per action; "
                    + (
                        f"unknown action {unknown[0]!r}"
                        if unknown
                        else f"none for {sorted(set(actions) - set(table))[0]!r}"
                    )
                )
            for a, rows in table.items():
                for s, row in rows.items():
                    if s not in known_states:
                        raise InvalidModel(f"{kind}[{a!r}]: unknown state {s!r}")
                    bad = [k for k in row if k not in domain]
                    if bad:
                        what = "state" if domain is known_states else "observation"
                        raise InvalidModel(f"{kind}[{a!r}][{s!r}]: unknown {what} {bad[0]!r}")
                    if any(not isinstance(p, Fraction) or p < 0 for p in row.values()):
                        raise InvalidModel(f"{kind}[{a!r}][{s!r}]: probabilities must be Fractions >= 0")
        if any(s not in known_states for s in self.initial):
            raise InvalidModel(f"initial: unknown state {next(s for s in self.initial if s not in known_states)!r}")
        if self.initial_observation is not None and self.initial_observation not in observations:
            raise InvalidModel(f"initial observation {self.initial_observation!r} is not an observation")
        labels = dict(self.labels or {})
        for s, lab in labels.items():
            if s not in known_states or not set(lab) <= set(propositions):
                raise InvalidModel(f"labels: state {s!r} or one of its propositions {sorted(lab)} is unknown")
        for name, value in (
            ("states", states),
            ("actions", actions),
            ("observations", observations),
            ("propositions", propositions),
            ("labels", labels),
            ("available", as_availability(self.available, actions, observations)),
        ):
            object.__setattr__(self, name, value)

    def to_departure(self) -> Departure:
        """The lookahead construction of the module docstring."""
        problems: list[str] = []
        initial = _normalised(self.initial, "initial distribution mu_0", problems)
        reachable, marginals, moves, sees = self._explore(initial, problems)
        pieces = {s: _coupling(marginals[s], self.observations) for s in reachable}
        names, origin = [], []
        for s in reachable:
            n = len(pieces[s])
            for j in range(n):
                names.append(s if n == 1 else f"{s}~{j}")
                origin.append((s, j))
        name_of = dict(zip(origin, names, strict=True))
        transitions, emissions = self._rows(origin, name_of, pieces, marginals, moves, sees)
        mu0 = {
            name_of[(s, j)]: initial[s] * q
            for s in reachable
            if initial.get(s, 0) > 0
            for j, (q, _) in enumerate(pieces[s])
        }
        labels = self.labels or {}
        exact = None
        if not problems:
            exact = _indexed_exact_tables(names, self.actions, self.observations, transitions, emissions, mu0)
        model = model_from_rows(
            names,
            self.actions,
            self.observations,
            self.propositions,
            mu0,
            {name_of[o]: labels.get(o[0], frozenset()) for o in origin},
            transitions,
            emissions,
            available=self.available,
            exact=exact,
        )
        return Departure(model=model, exact_missing=problems[0] if problems else "", origin=tuple(origin))

    def _explore(
        self, initial: Row, problems: list[str]
    ) -> tuple[list[str], dict[str, dict[str, Law]], dict[tuple[str, str], Law], dict[tuple[str, str], Law]]:
        """``(reachable, marginals, moves, sees)``: the states reachable from ``initial`` (in the order of
        ``states``), m_{s,a} = ``marginals[s][a]``, T(. | s, a) = ``moves[s, a]`` and O(. | s', a) = ``sees[a, s']``
        (each row normalised, a sum other than exactly 1 recorded in ``problems``)."""
        marginals: dict[str, dict[str, Law]] = {}
        moves: dict[tuple[str, str], Law] = {}
        sees: dict[tuple[str, str], Law] = {}
        reachable, queue = [], [s for s in self.states if initial.get(s, 0) > 0]
        seen = set(queue)
        while queue:
            s = queue.pop()
            reachable.append(s)
            marginals[s] = {}
            for a in self.actions:
                written = self.transition[a].get(s)
                if written is None:
                    continue
                row = moves[s, a] = _normalised(written, f"transition row T(.|s={s!r}, a={a!r})", problems)
                m: Law = {}
                for s2, p in row.items():
                    if (a, s2) not in sees:
                        try:
                            obs = self.observation[a][s2]
                        except KeyError:
                            raise InvalidModel(
                                f"no observation row O(.|s'={s2!r}, a={a!r}) for the state entered from {s!r}"
                            ) from None
                        sees[a, s2] = _normalised(obs, f"observation row O(.|s'={s2!r}, a={a!r})", problems)
                    for o, q in sees[a, s2].items():
                        if q:
                            m[o] = m.get(o, Fraction(0)) + p * q
                    if s2 not in seen:
                        seen.add(s2)
                        queue.append(s2)
                marginals[s][a] = m
        position = {s: i for i, s in enumerate(self.states)}
        reachable.sort(key=position.__getitem__)
        return reachable, marginals, moves, sees

    def _rows(
        self,
        origin: list[tuple[str, int]],
        name_of: dict[tuple[str, int], str],
        pieces: dict[str, list[_Piece]],
        marginals: dict[str, dict[str, Law]],
        moves: dict[tuple[str, str], Law],
        sees: dict[tuple[str, str], Law],
    ) -> tuple[dict[str, dict[str, Law]], dict[str, dict[str, Law]]]:
        """``(transitions, emissions)`` of the departure model by name: E(o | (s, j), a) = 1[o = z_a(j)] and
        Delta((s', j') | (s, j), a) = J(s', z | s, a) / m_{s,a}(z) q_{s'}(j'); an action the state does not offer
        stays, emitting the first observation."""
        transitions: dict[str, dict[str, Law]] = {a: {} for a in self.actions}
        emissions: dict[str, dict[str, Law]] = {a: {} for a in self.actions}
        for s, j in origin:
            v = name_of[(s, j)]
            _, draws = pieces[s][j]
            for a in self.actions:
                if a not in marginals[s]:
                    transitions[a][v] = {v: Fraction(1)}
                    emissions[a][v] = {self.observations[0]: Fraction(1)}
                    continue
                z = draws[a]
                emissions[a][v] = {z: Fraction(1)}
                mass = marginals[s][a][z]
                row: Law = {}
                for s2, p in moves[s, a].items():
                    joint = p * sees[a, s2].get(z, Fraction(0))
                    if joint:
                        for j2, (q, _) in enumerate(pieces[s2]):
                            row[name_of[(s2, j2)]] = joint / mass * q
                transitions[a][v] = row
        return transitions, emissions


def _indexed_exact_tables(
    names: Sequence[str],
    actions: tuple[str, ...],
    observations: tuple[str, ...],
    transitions: Mapping[str, Mapping[str, Law]],
    emissions: Mapping[str, Mapping[str, Law]],
    mu0: Law,
) -> Tables:
    """The exact tables of the departure model, its rows keyed by index (:func:`exact.model.tables.exact_tables`
    then needs no name look-ups, O(N) each)."""
    v_of = {v: i for i, v in enumerate(names)}
    o_of = {o: i for i, o in enumerate(observations)}

    def indexed(
        table: Mapping[str, Mapping[str, Law]], index: Mapping[str, int]
    ) -> dict[str, dict[str, dict[int, Fraction]]]:
        return {a: {v: {index[k]: p for k, p in row.items()} for v, row in rows.items()} for a, rows in table.items()}

    return exact_tables(
        tuple(names),
        actions,
        observations,
        indexed(transitions, v_of),
        indexed(emissions, o_of),
        {v_of[v]: p for v, p in mu0.items()},
    )


def arrival_problem(
    arrival: ArrivalPOMDP,
    *,
    name: str,
    task: str,
    secret: str | None = None,
    description: str = "",
    horizon: int = 5,
    memory: int = 1,
) -> Problem:
    """The :class:`~exact.model.problem.Problem` of an arrival POMDP: its departure model
    (:meth:`ArrivalPOMDP.to_departure`) times the DFA of the LTLf ``task`` and ``secret``
    (:func:`exact.logic.ltlf.task_secret_dfa`), under the transition-last convention (horizon T = T steps of the
    arrival POMDP), with its initial observation and exact numbers."""
    departure = arrival.to_departure()
    dfa = task_secret_dfa(task, secret, departure.model.propositions)
    return Problem(
        name=name,
        product=build_product(departure.model, dfa, convention=TimeConvention.TRANSITION_LAST),
        controller_actions=departure.model.actions,
        horizon=horizon,
        memory=memory,
        model=departure.model,
        dfa=dfa,
        description=description,
        exact_missing=departure.exact_missing,
        initial_observation=arrival.initial_observation,
    )


def _normalised(row: Row, what: str, problems: list[str]) -> dict[str, Fraction]:
    """``row`` divided by its sum; a sum other than exactly 1 is recorded in ``problems`` (the model is then not
    exact), and one further than :data:`~exact.model.pomdp.ROW_SUM_TOLERANCE` from 1 raises naming ``what``."""
    total = sum(row.values(), Fraction(0))
    if total == 1:
        return dict(row)
    if not abs(total - 1) <= ROW_SUM_TOLERANCE:
        raise InvalidModel(f"{what} sums to {float(total):.12g} (must be 1 within {ROW_SUM_TOLERANCE})")
    problems.append(f"{what} sums to {total}, not exactly 1")
    return {k: p / total for k, p in row.items()}


def _coupling(laws: Mapping[str, Mapping[str, Fraction]], observations: Sequence[str]) -> list[_Piece]:
    """The comonotone coupling of the laws m_a (module docstring): a list of pieces ``(q, {a: z_a})``."""
    cuts: set[Fraction] = set()
    steps = {}
    for a, law in laws.items():
        acc, edges = Fraction(0), []
        for o in observations:
            if law.get(o, 0) > 0:
                acc += law[o]
                edges.append((acc, o))
        steps[a] = edges
        cuts.update(c for c, _ in edges[:-1])
    bounds = [Fraction(0)] + sorted(cuts) + [Fraction(1)]
    out = []
    for lo, hi in itertools.pairwise(bounds):
        draws = {a: next(o for c, o in edges if lo < c) for a, edges in steps.items()}
        out.append((hi - lo, draws))
    return out
