"""LabeledPOMDP (paper, Definition 1): construction, index order, and an error naming the culprit for bad input.

Every model here is written out by hand; each expected number is derived in the comment beside it.
"""

import numpy as np
import pytest
import scipy.sparse as sp

from exact.errors import ExactError, InvalidModel
from exact.model.pomdp import ROW_SUM_TOLERANCE, LabeledPOMDP, check_distribution


def spec(**overrides):
    """A valid two-state model: 'go' swaps s0 <-> s1 with prob. 0.75 (stays with 0.25), 'stay' stays."""
    kwargs = dict(
        states=("s0", "s1"),
        actions=("go", "stay"),
        observations=("o0", "o1"),
        transition=np.array(
            [
                [[0.25, 0.75], [0.75, 0.25]],  # go
                [[1.0, 0.0], [0.0, 1.0]],  # stay
            ]
        ),
        emission=np.array(
            [
                [[0.9, 0.1], [0.2, 0.8]],  # go
                [[0.5, 0.5], [0.5, 0.5]],  # stay
            ]
        ),
        initial=np.array([0.3, 0.7]),
        propositions=("p", "q"),
        labels=({"p"}, set()),
    )
    kwargs.update(overrides)
    return kwargs


def with_entry(array, index, value):
    out = np.array(array, dtype=float)
    out[index] = value
    return out


def test_valid_model_keeps_the_index_order():
    m = LabeledPOMDP(**spec())
    assert (m.n_states, m.n_actions, m.n_observations) == (2, 2, 2)
    assert all(isinstance(t, sp.csr_array) for t in m.transition)
    # transition[a][s, s2] = P(s2 | s, a): under 'go' from s0 to s1 is 0.75
    assert m.transition[0][0, 1] == 0.75
    np.testing.assert_array_equal(m.dense_transition(), spec()["transition"])
    # 'stay' is the identity: its explicit zeros are not stored, nnz = 2
    assert m.transition[1].nnz == 2
    assert m.emission[0, 1, 1] == 0.8  # E(o1 | s1, go)
    assert m.labels == (frozenset({"p"}), frozenset())
    assert m.index("action", "stay") == 1 and m.index("observation", "o1") == 1 and m.index("state", "s1") == 1


def test_arrays_are_read_only_and_the_callers_arrays_are_not_frozen():
    emission, initial = spec()["emission"], spec()["initial"]
    m = LabeledPOMDP(**spec(emission=emission, initial=initial))
    assert not m.emission.flags.writeable and not m.initial.flags.writeable
    emission[0, 0, 0] = 0.9  # the caller's own arrays stay writable
    initial[0] = 0.3


@pytest.mark.parametrize(
    "index, value, message",
    [
        # row P(.|s1, go) = [0.75, 0.15] sums to 0.9
        ((0, 1, 1), 0.15, r"transition row P\(\.\|s='s1', a='go'\) sums to 0\.9 "),
        # row P(.|s0, stay) = [1.0, 0.5] sums to 1.5
        ((1, 0, 1), 0.5, r"transition row P\(\.\|s='s0', a='stay'\) sums to 1\.5 "),
        # P(s1|s0, go) = -0.5: the entry is named, before the sum is looked at
        ((0, 0, 1), -0.5, r"P\(\.\|s='s0', a='go'\): entry for 's1' is -0\.5 \(probabilities must be non-negative\)"),
        ((0, 1, 0), np.nan, r"P\(\.\|s='s1', a='go'\): entry for 's0' is nan \(must be a finite number\)"),
        ((1, 1, 1), np.inf, r"P\(\.\|s='s1', a='stay'\): entry for 's1' is inf \(must be a finite number\)"),
    ],
)
def test_bad_transition_row_is_named(index, value, message):
    with pytest.raises(InvalidModel, match=message):
        LabeledPOMDP(**spec(transition=with_entry(spec()["transition"], index, value)))


def test_bad_emission_rows_are_named():
    # E(.|s1, stay) = [0.5, 0.4] sums to 0.9
    with pytest.raises(InvalidModel, match=r"emission row E\(\.\|s='s1', a='stay'\) sums to 0\.9 "):
        LabeledPOMDP(**spec(emission=with_entry(spec()["emission"], (1, 1, 1), 0.4)))
    with pytest.raises(InvalidModel, match=r"E\(\.\|s='s0', a='go'\): entry for 'o1' is -0\.1"):
        LabeledPOMDP(**spec(emission=with_entry(spec()["emission"], (0, 0, 1), -0.1)))
    with pytest.raises(InvalidModel, match=r"E\(\.\|s='s1', a='go'\): entry for 'o0' is nan"):
        LabeledPOMDP(**spec(emission=with_entry(spec()["emission"], (0, 1, 0), np.nan)))


def test_bad_initial_distribution_is_named():
    with pytest.raises(InvalidModel, match=r"initial distribution mu_0 sums to 0\.8 "):
        LabeledPOMDP(**spec(initial=[0.3, 0.5]))
    with pytest.raises(InvalidModel, match=r"initial distribution mu_0: entry for 's0' is -0\.3"):
        LabeledPOMDP(**spec(initial=[-0.3, 1.3]))
    with pytest.raises(InvalidModel, match=r"initial distribution mu_0: entry for 's1' is nan"):
        LabeledPOMDP(**spec(initial=[1.0, np.nan]))


def test_row_sum_tolerance_is_absolute_1e_9():
    assert ROW_SUM_TOLERANCE == 1e-9
    LabeledPOMDP(**spec(initial=[0.3, 0.7 + 1e-12]))  # within tolerance
    with pytest.raises(InvalidModel, match=r"sums to 1\.00000001 "):
        LabeledPOMDP(**spec(initial=[0.3, 0.7 + 1e-8]))
    check_distribution(np.array([0.5, 0.5]), "row", ("x", "y"))
    with pytest.raises(InvalidModel, match=r"^my row sums to 0\.5 "):
        check_distribution(np.array([0.5, 0.0]), "my row", ("x", "y"))


@pytest.mark.parametrize(
    "overrides, message",
    [
        (
            {"transition": np.ones((2, 2))},
            r"transition must have shape \(actions, states, states\); got shape \(2, 2\)",
        ),
        ({"transition": np.full((3, 2, 2), 0.5)}, r"transition has 3 action matrices; the model declares 2 actions"),
        (
            {"transition": [np.eye(2), np.eye(3)]},
            r"transition matrix of action 'stay' has shape \(3, 3\); expected \(2, 2\)",
        ),
        ({"transition": [np.eye(2), np.ones(2)]}, r"transition matrix of action 'stay' must be 2-D"),
        ({"emission": np.full((2, 2, 3), 1 / 3)}, r"emission has shape \(2, 2, 3\); expected .* = \(2, 2, 2\)"),
        ({"initial": [0.2, 0.3, 0.5]}, r"initial distribution has shape \(3,\); expected \(2,\)"),
        ({"labels": ({"p"},)}, r"labels are given for 1 states; the model has 2"),
    ],
)
def test_shapes_that_disagree(overrides, message):
    with pytest.raises(InvalidModel, match=message):
        LabeledPOMDP(**spec(**overrides))


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"states": ("s0", "s0")}, r"state name 's0' is declared twice"),
        ({"actions": ("go", "go")}, r"action name 'go' is declared twice"),
        ({"observations": ("o1", "o1")}, r"observation name 'o1' is declared twice"),
        ({"propositions": ("p", "q", "p")}, r"proposition name 'p' is declared twice"),
        ({"states": ()}, r"at least one state is needed"),
        ({"states": "ab"}, r"state names must be a sequence of names, not the single string 'ab'"),
        ({"propositions": "pq"}, r"proposition names must be a sequence of names, not the single string 'pq'"),
        ({"actions": 2}, r"action names must be a sequence of names; got int"),
    ],
)
def test_bad_names(overrides, message):
    with pytest.raises(InvalidModel, match=message):
        LabeledPOMDP(**spec(**overrides))


def test_labels():
    with pytest.raises(InvalidModel, match=r"label of state 's1' uses unknown proposition 'r' \(declared: p, q\)"):
        LabeledPOMDP(**spec(labels=({"p"}, {"q", "r"})))
    with pytest.raises(InvalidModel, match=r"label of state 's0' uses unknown proposition 'p' \(declared: none\)"):
        LabeledPOMDP(**spec(propositions=(), labels=({"p"}, set())))
    with pytest.raises(InvalidModel, match=r"label of state 's1' must be a set of proposition names; got 5"):
        LabeledPOMDP(**spec(labels=({"p"}, 5)))
    # a label given as a plain string is one proposition, not its letters
    m = LabeledPOMDP(**spec(propositions=("tau",), labels=("tau", ())))
    assert m.labels == (frozenset({"tau"}), frozenset())


def test_non_numeric_or_ragged_input_is_named():
    with pytest.raises(InvalidModel, match=r"initial distribution must be an array of numbers"):
        LabeledPOMDP(**spec(initial=["a", "b"]))
    with pytest.raises(InvalidModel, match=r"emission must be an array of numbers"):
        LabeledPOMDP(**spec(emission=[[[1.0, 0.0], [1.0]], [[1.0, 0.0], [1.0, 0.0]]]))
    with pytest.raises(InvalidModel, match=r"transition matrix of action 'go' must be an array of numbers"):
        LabeledPOMDP(**spec(transition=[[["x", 1], [1, 0]], np.eye(2)]))
    with pytest.raises(InvalidModel, match=r"unknown observation 'o9' \(known: o0, o1\)"):
        LabeledPOMDP(**spec()).index("observation", "o9")
    with pytest.raises(InvalidModel, match=r"unknown kind 'node'"):
        LabeledPOMDP(**spec()).index("node", "s0")


def test_errors_are_value_errors():
    assert issubclass(InvalidModel, ExactError) and issubclass(ExactError, ValueError)


def test_sparse_transition_input():
    dense = spec()["transition"]
    # 'go' as COO with the entry (0, 1) split in two duplicates 0.5 + 0.25 = 0.75, 'stay' as CSC
    go = sp.coo_array(([0.25, 0.5, 0.25, 0.75, 0.25], ([0, 0, 0, 1, 1], [0, 1, 1, 0, 1])), shape=(2, 2))
    m = LabeledPOMDP(**spec(transition=[go, sp.csc_array(dense[1])]))
    np.testing.assert_array_equal(m.dense_transition(), dense)
    assert m.transition[0].nnz == 4  # duplicates summed
    bad = sp.csr_array(np.array([[0.25, 0.75], [0.6, 0.2]]))  # row s1 sums to 0.8
    with pytest.raises(InvalidModel, match=r"transition row P\(\.\|s='s1', a='go'\) sums to 0\.8 "):
        LabeledPOMDP(**spec(transition=[bad, dense[1]]))
    with pytest.raises(InvalidModel, match=r"entry for 's0' is -0\.25"):
        LabeledPOMDP(**spec(transition=[sp.csr_array(np.array([[-0.25, 1.25], [1, 0]])), dense[1]]))
    # an all-zero sparse row stores no entry at all and sums to 0
    with pytest.raises(InvalidModel, match=r"P\(\.\|s='s0', a='stay'\) sums to 0 "):
        LabeledPOMDP(**spec(transition=[dense[0], sp.csr_array(np.array([[0.0, 0.0], [0.0, 1.0]]))]))
    with pytest.raises(InvalidModel, match=r"transition is a single sparse matrix of shape \(2, 2\)"):
        LabeledPOMDP(**spec(transition=sp.csr_array(dense[0])))


def ring_model(n, bad_row=None):
    """n states on a ring; 'step' goes s -> s+1 or s+2 with 1/2 each, 'back' goes s -> s-1; 'n' states emit one obs."""
    rows = np.repeat(np.arange(n), 2)
    cols = (rows + np.tile([1, 2], n)) % n
    data = np.full(2 * n, 0.5)
    if bad_row is not None:
        data[2 * bad_row] = 0.25  # row bad_row sums to 0.25 + 0.5 = 0.75
    step = sp.csr_array((data, (rows, cols)), shape=(n, n))
    back = sp.csr_array((np.ones(n), (np.arange(n), (np.arange(n) - 1) % n)), shape=(n, n))
    return LabeledPOMDP(
        states=tuple(f"s{i}" for i in range(n)),
        actions=("step", "back"),
        observations=("o",),
        transition=[step, back],
        emission=np.ones((2, n, 1)),
        initial=np.r_[1.0, np.zeros(n - 1)],
        propositions=("even",),
        labels=tuple({"even"} if i % 2 == 0 else set() for i in range(n)),
    )


def test_large_sparse_model_is_validated_without_densifying():
    n = 20_000
    m = ring_model(n)
    assert m.transition[0].nnz == 2 * n and m.transition[1].nnz == n
    assert m.transition[0][n - 1, 1] == 0.5  # (n-1) + 2 wraps to 1
    with pytest.raises(InvalidModel, match=r"transition row P\(\.\|s='s12345', a='step'\) sums to 0\.75 "):
        ring_model(n, bad_row=12345)


def test_labels_as_a_mapping_are_refused():
    # a dict would be iterated by its keys (the state names) and read as labels
    with pytest.raises(
        InvalidModel, match=r"labels must be a sequence of one label per state, in state order; got dict"
    ):
        LabeledPOMDP(**spec(labels={"s0": {"p"}, "s1": set()}))


def test_the_callers_sparse_matrix_is_not_modified():
    # row s0 stores an explicit zero; the model drops it from its own copy only
    go = sp.csr_array((np.array([0.0, 1.0, 0.5, 0.5]), np.array([0, 1, 0, 1]), np.array([0, 2, 4])), shape=(2, 2))
    m = LabeledPOMDP(**spec(transition=[go, np.eye(2)]))
    assert m.transition[0].nnz == 3
    np.testing.assert_array_equal(go.indptr, [0, 2, 4])
    np.testing.assert_array_equal(go.data, [0.0, 1.0, 0.5, 0.5])


@pytest.mark.parametrize(
    "name, problem",
    [
        ("", "is empty"),
        (" ", "has leading or trailing whitespace"),
        ("s1 ", "has leading or trailing whitespace"),
        ("s\x00", "holds the non-printable character U\\+0000"),
        ("s\ud800", "holds the non-printable character U\\+D800"),
        ("a\tb", "holds the non-printable character U\\+0009"),
    ],
)
def test_names_must_be_printable_and_unpadded(name, problem):
    """Blank names, NUL, lone surrogates and names differing only by trailing spaces are refused."""
    from exact.model.pomdp import LabeledPOMDP

    with pytest.raises(InvalidModel, match=rf"state name .* {problem}"):
        LabeledPOMDP(
            states=("s0", name),
            actions=("a",),
            observations=("o",),
            transition=[np.eye(2)],
            emission=[[[1.0], [1.0]]],
            initial=[1.0, 0.0],
            propositions=(),
            labels=((), ()),
        )
