"""Small hand models whose numbers can be derived on paper, shared by the test suite (and free to use in a user's).

- :func:`hidden_coin_file`: the hidden coin as a model file (format exact-perception/1), the one definition;
- :func:`hidden_coin`: its product POMDP, :func:`hidden_coin_rational`: the same with exact fractions (``exact``);
- :func:`drift_product`, :func:`drift_policy`: the two-state "drift" chain, small enough to unroll by hand;
- :func:`peek_coin`: a hidden coin read by a noisy peek, then guessed (best success by hand for each horizon);
- :func:`thirds_file`: a model file whose row 1/3, 1/3, 1/3 has no exact float;
- :data:`GUESS_POMDP`: a Cassandra ``.pomdp`` text (listen, then guess a hidden side).

The hidden coin: a coin that never changes, heads with probability ``prior_heads``; the one action ``look`` reads
it correctly with probability ``accuracy`` (observations ``h``, ``t``). The label ``c`` marks heads and the DFA
(``qh``, ``qt``) reads it, so the product has the two states ``heads|qh``, ``tails|qt`` and F = F_sec = {heads}.
By hand, after one look: P(h) = prior * accuracy + (1 - prior) * (1 - accuracy) and
P(heads | h) = prior * accuracy / P(h) (Bayes).
"""

from __future__ import annotations

import copy
from collections.abc import Hashable
from fractions import Fraction
from typing import Any

import numpy as np

from ..io.model_file import problem_from_dict
from ..model.controllers import SoftmaxController
from ..model.product import ProductPOMDP
from ..model.tables import decimal_fraction
from ..model.tabular import TabularController


def hidden_coin_file(
    prior_heads: float | str | Fraction = "1/3",
    accuracy: float | str | Fraction = "3/4",
    wrong: str | float | None = None,
    *,
    horizon: int = 0,
    memory: int = 0,
) -> dict[str, Any]:
    """The hidden coin's model file (module docstring) as a dict. Each probability is taken as the decimal or
    fraction it is written in (``0.9``, ``"1/3"``, a Fraction) and written as a fraction string; ``wrong`` (default
    1 - accuracy, exactly) is the probability of the wrong reading, written as given, so a test can write rows that
    do not sum to 1."""
    prior, right = (decimal_fraction(x) if isinstance(x, float) else Fraction(x) for x in (prior_heads, accuracy))
    wrong = str(1 - right) if wrong is None else wrong
    return {
        "format": "exact-perception/1",
        "name": "coin",
        "states": ["heads", "tails"],
        "actions": ["look"],
        "observations": ["h", "t"],
        "propositions": ["c"],
        "initial": {"heads": str(prior), "tails": str(1 - prior)},
        "labels": {"heads": ["c"]},
        "transitions": {"look": {"heads": {"heads": 1}, "tails": {"tails": 1}}},
        "emissions": {"look": {"heads": {"h": str(right), "t": wrong}, "tails": {"h": wrong, "t": str(right)}}},
        "automaton": {
            "states": ["qh", "qt"],
            "initial": "qt",
            "final": ["qh"],
            "secret": ["qh"],
            "transitions": {
                "qh": [{"guard": "c", "to": "qh"}, {"guard": "!c", "to": "qt"}],
                "qt": [{"guard": "c", "to": "qh"}, {"guard": "!c", "to": "qt"}],
            },
        },
        "defaults": {"horizon": horizon, "memory": memory},
    }


def hidden_coin(accuracy: float | str | Fraction = 0.75, prior_heads: float | str | Fraction = 0.5) -> ProductPOMDP:
    """The hidden coin's product POMDP (observe-last), read from :func:`hidden_coin_file`."""
    return problem_from_dict(hidden_coin_file(prior_heads, accuracy)).product


def hidden_coin_rational(
    prior_heads: Fraction | str = Fraction(1, 3), accuracy: Fraction | str = Fraction(3, 4)
) -> ProductPOMDP:
    """The hidden coin's product with its exact numbers (``product.exact``,
    :meth:`exact.model.problem.Problem.exact_product`), read from :func:`hidden_coin_file` with exact fractions."""
    return problem_from_dict(hidden_coin_file(prior_heads, accuracy)).exact_product()


def drift_product(initial: tuple[float, float] = (1.0, 0.0)) -> ProductPOMDP:
    """Two states A (secret) and B (final), actions ``stay`` (identity) and ``swap`` (to either state, 1/2 each),
    observations x, y: under stay A shows x w.p. 3/4 and B shows y w.p. 3/4; under swap both show x or y, 1/2 each.
    F = {B} is not absorbing (swap leaves it)."""
    return ProductPOMDP(
        states=("A", "B"),
        actions=("stay", "swap"),
        observations=("x", "y"),
        transition=(np.eye(2), np.full((2, 2), 0.5)),
        emission=np.array([[[0.75, 0.25], [0.25, 0.75]], [[0.5, 0.5], [0.5, 0.5]]]),
        initial=np.array(initial),
        final=np.array([False, True]),
        secret=np.array([True, False]),
    )


def drift_policy(controller: SoftmaxController) -> TabularController:
    """K = 1 memory (), (x,), (y,): psi(.|()) = (stay 1, swap 0), psi(.|x) = (1/3, 2/3), psi(.|y) = (1, 0)."""
    rows: dict[Hashable, tuple[float | Fraction, ...]] = {
        (): (1, 0),
        ("x",): (Fraction(1, 3), Fraction(2, 3)),
        ("y",): (1, 0),
    }
    return TabularController(controller, tuple(rows[name] for name in controller.memory_names))


def peek_coin() -> ProductPOMDP:
    """A hidden fair coin H / T. ``peek`` stays and shows the true side w.p. 3/4 (h or t); ``guessH`` / ``guessT``
    move to W (final) if right and L if wrong, showing n; W and L are absorbing and show n. The observation of a
    peek at step t reaches the policy at step t + 1, so with T moves the best observation-based policy peeks T - 1
    times and guesses the majority: T = 1: 1/2 (blind); T = 2: 3/4; T = 3: 9/16 + 6/16 * 1/2 = 3/4 (a tie is a coin
    flip); T = 4: 27/64 + 27/64 = 27/32. Seeing the state, one guesses right surely: 1."""
    identity = np.eye(4)
    guess_h = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
    guess_t = np.array([[0, 0, 0, 1], [0, 0, 1, 0], [0, 0, 1, 0], [0, 0, 0, 1]], dtype=float)
    silent = np.tile([0.0, 0.0, 1.0], (4, 1))
    peek = np.array([[0.75, 0.25, 0], [0.25, 0.75, 0], [0, 0, 1], [0, 0, 1]])
    return ProductPOMDP(
        states=("H", "T", "W", "L"),
        actions=("peek", "guessH", "guessT"),
        observations=("h", "t", "n"),
        transition=(identity, guess_h, guess_t),
        emission=np.stack([peek, silent, silent]),
        initial=np.array([0.5, 0.5, 0, 0]),
        final=np.array([False, False, True, False]),
        secret=np.array([True, False, False, False]),
    )


_THIRDS_FILE = {
    "format": "exact-perception/1",
    "states": ["s0", "s1", "s2"],
    "actions": ["go"],
    "observations": ["o"],
    "propositions": ["g"],
    "initial": {"s0": 1},
    "labels": {"s2": ["g"]},
    "transitions": {"go": {"s0": {"s0": "1/3", "s1": "1/3", "s2": "1/3"}, "s1": {"s2": 1}, "s2": {"s2": 1}}},
    "emissions": {"go": {"s0": {"o": 1}, "s1": {"o": 1}, "s2": {"o": 1}}},
    "automaton": {
        "states": ["q0", "q1"],
        "initial": "q0",
        "final": ["q1"],
        "secret": ["q1"],
        "transitions": {
            "q0": [{"guard": "g", "to": "q1"}, {"guard": "!g", "to": "q0"}],
            "q1": [{"guard": "true", "to": "q1"}],
        },
    },
}


def thirds_file() -> dict[str, Any]:
    """A model file (a fresh copy each call): from s0, ``go`` reaches s0, s1, s2 w.p. 1/3 each (written "1/3"),
    s1 and s2 go to s2; g labels s2 and the DFA's q1 (final and secret) is reached on g."""
    return copy.deepcopy(_THIRDS_FILE)


#: A hidden side Left or Right; listen hears it right w.p. 0.85; a guess ends in win or lose (Cassandra format).
GUESS_POMDP = """\
# Hidden side Left or Right; 'listen' hears it right with probability 0.85; a guess ends in win or lose.
states: Left Right win lose
actions: listen guessL guessR
observations: hl hr none
start include: Left Right
T: * : win : win 1
T: * : lose : lose 1
T: listen : Left : Left 1
T: listen : Right : Right 1
T: guessL : Left : win 1
T: guessL : Right : lose 1
T: guessR : Left : lose 1
T: guessR : Right : win 1
O: * uniform
O: listen : Left 0.85 0.15 0
O: listen : Right 0.15 0.85 0
O: * : win 0 0 1
O: * : lose 0 0 1
"""
