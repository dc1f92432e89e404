"""Errors raised by the package.

Every error derives from :class:`ExactError` and from :class:`ValueError`, so callers may catch either
(:class:`InvalidArgument` also from :class:`TypeError`). Each message names the culprit (the state, action, row,
field, argument or proposition at fault; a position in a formula). The catalogue, with an example message of each,
is in ``docs/reliability.md``.
"""

from __future__ import annotations


class ExactError(ValueError):
    """Base class of every error this package raises on purpose.

    Examples
    --------
    >>> import exact
    >>> try:
    ...     exact.parse_guard("p &")
    ... except exact.ExactError as err:
    ...     print(type(err).__name__, isinstance(err, ValueError))
    InvalidAutomaton True
    """


class InvalidArgument(ExactError, TypeError):
    """An argument of a library call is wrong (a horizon that is not a whole number, a theta holding strings, ...),
    as opposed to a malformed model; the message names the argument.

    Examples
    --------
    >>> import exact
    >>> try:
    ...     exact.TimeConvention.OBSERVE_LAST.check_horizon(2.5)
    ... except exact.InvalidArgument as err:
    ...     print(err)
    horizon must be a whole number >= 0 for observe-last (at most 100,000); got 2.5
    """


class InvalidModel(ExactError):
    """A labeled POMDP, product or controller is malformed (a row does not sum to 1, shapes disagree, ...).

    Examples
    --------
    >>> import exact
    >>> try:
    ...     exact.LabeledPOMDP(("s",), ("a",), ("o",), [[[1.0]]], [[[0.5]]], [1.0], (), [()])
    ... except exact.InvalidModel as err:
    ...     print(err)
    emission row E(.|s='s', a='a') sums to 0.5 (must be 1 within 1e-09)
    """


class InvalidAutomaton(ExactError):
    """A DFA is malformed: incomplete, non-deterministic, unknown state or proposition, bad guard syntax.

    Examples
    --------
    >>> import exact
    >>> try:
    ...     exact.DFA(("q0",), "q0", {"q0": [("p", "q0"), ("true", "q0")]}, final=(), secret=())
    ... except exact.InvalidAutomaton as err:
    ...     print(err)
    DFA state 'q0' is not deterministic: guards 'p' and 'true' overlap, e.g. on label {p}
    """


class InvalidModelFile(ExactError):
    """A JSON model file is malformed; the message names the field (as a JSON path).

    Examples
    --------
    >>> import exact
    >>> try:
    ...     exact.load_problem("no-such-file.json")
    ... except exact.InvalidModelFile as err:
    ...     print(err)
    no-such-file.json: cannot read the model file (No such file or directory)
    """


class EnumerationTooLarge(ExactError):
    """Exact enumeration would visit more sequences than the budget allows.

    Parameters
    ----------
    message : str
        What would be too large, and what to do instead.
    estimate : float
        Estimated number of observation-action sequences of positive probability.
    budget : int
        The budget that was exceeded.

    Examples
    --------
    >>> from exact import EnumerationTooLarge
    >>> try:
    ...     raise EnumerationTooLarge("about 1e6 sequences, over the budget of 10", estimate=1e6, budget=10)
    ... except EnumerationTooLarge as err:
    ...     print(err.estimate, err.budget)
    1000000.0 10
    """

    def __init__(self, message: str, *, estimate: float, budget: int) -> None:
        super().__init__(message)
        #: estimated number of observation-action sequences of positive probability
        self.estimate = estimate
        #: the budget that was exceeded
        self.budget = budget
