"""Finite-state controllers (paper, Section V): last-K-observations memory, softmax output, score gradient."""

import numpy as np
import pytest

from exact.errors import InvalidArgument, InvalidModel
from exact.model.controllers import SoftmaxController, last_observations_controller
from exact.model.memory import MAX_MEMORY_STATES
from exact.testing.oracles import memory_after

OBS7 = ("0", "1", "2", "3", "4", "5", "n")


def memory_name_after(controller, word):
    """The name of x_t = T(...T(x_0, o_0)..., o_{t-1}) (exact.testing.oracles.memory_after, by observation names)."""
    return controller.memory_names[memory_after(controller, tuple(controller.observations.index(o) for o in word))]


@pytest.mark.parametrize("K, expected", [(0, 1), (1, 1 + 7), (2, 1 + 7 + 49), (3, 1 + 7 + 49 + 343)])
def test_memory_sizes(K, expected):
    c = last_observations_controller(OBS7, ("a", "b", "c"), K)
    assert c.n_memory == expected
    assert c.parameter_shape == (expected, 3)
    assert c.memory_update.shape == (expected, 7)


def test_paper_controller_has_57_memory_states_and_171_parameters():
    c = last_observations_controller(OBS7, ("a", "b", "c"), 2)
    assert c.n_memory == 57 and np.prod(c.parameter_shape) == 171
    assert c.memory_names[c.initial_memory] == ()


def test_memory_names_are_ordered_by_length_then_observation_order():
    c = last_observations_controller(("b", "a"), ("x",), 2)  # observation order b < a, not alphabetical
    assert c.memory_names == ((), ("b",), ("a",), ("b", "b"), ("b", "a"), ("a", "b"), ("a", "a"))


@pytest.mark.parametrize(
    "K, word, expected",
    [
        (2, [], ()),
        (2, ["5"], ("5",)),
        (2, ["n", "3"], ("n", "3")),
        (2, ["n", "3", "4"], ("3", "4")),  # suffix of length 2
        (2, ["1", "2", "3", "n", "n"], ("n", "n")),
        (1, ["1", "2"], ("2",)),
        (1, ["n"], ("n",)),
        (0, ["1", "2", "3"], ()),  # K = 0: memoryless
        (3, ["0", "1", "2", "3"], ("1", "2", "3")),
    ],
)
def test_memory_update_keeps_the_last_K_observations(K, word, expected):
    c = last_observations_controller(OBS7, ("a", "b", "c"), K)
    assert memory_name_after(c, word) == expected


def test_memory_update_is_the_suffix_everywhere():
    c = last_observations_controller(OBS7, ("a", "b", "c"), 2)
    for x, name in enumerate(c.memory_names):
        for o, obs in enumerate(OBS7):
            assert c.memory_names[c.memory_update[x, o]] == (name + (obs,))[-2:]


def test_softmax_probabilities():
    c = last_observations_controller(("o",), ("a", "b", "c"), 1)  # memory (), (o,)
    theta = np.array([[0.0, np.log(2), np.log(3)], [0.0, 0.0, 1000.0]])
    psi = c.action_probabilities(theta)
    # row 0: exp(theta) = (1, 2, 3) / 6; row 1: e^-1000 underflows to 0, no overflow to nan
    np.testing.assert_allclose(psi[0], [1 / 6, 2 / 6, 3 / 6], rtol=1e-15)
    np.testing.assert_array_equal(psi[1], [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(c.action_probabilities(c.zero_parameters()), np.full((2, 3), 1 / 3))
    # adding a constant to a row changes nothing
    np.testing.assert_allclose(c.action_probabilities(theta + 5.0), psi, rtol=1e-14)


def log_objective(c, theta, weights):
    """sum_{x,a} weights[x,a] log psi_theta(a|x), computed directly from the softmax formula."""
    log_psi = theta - np.log(np.exp(theta).sum(axis=1, keepdims=True))
    return float((weights * log_psi).sum())


def test_score_gradient_matches_central_finite_differences():
    c = last_observations_controller(("o1", "o2"), ("a", "b", "c"), 1)
    rng = np.random.default_rng(0)
    theta = rng.normal(size=c.parameter_shape)
    weights = rng.normal(size=c.parameter_shape)
    grad = c.score_gradient(theta, weights)
    h = 1e-6
    numeric = np.zeros_like(theta)
    for idx in np.ndindex(theta.shape):
        e = np.zeros_like(theta)
        e[idx] = h
        numeric[idx] = (log_objective(c, theta + e, weights) - log_objective(c, theta - e, weights)) / (2 * h)
    np.testing.assert_allclose(grad, numeric, rtol=1e-6, atol=1e-8)


def test_score_gradient_by_hand():
    c = last_observations_controller(("o",), ("a", "b"), 0)
    # theta = 0: psi = (1/2, 1/2); weight 1 on (x=0, a): d log psi(a) / d theta = (1 - 1/2, -1/2)
    np.testing.assert_allclose(c.score_gradient(np.zeros((1, 2)), np.array([[1.0, 0.0]])), [[0.5, -0.5]])
    # equal weights on both actions: the gradient of log psi(a) + log psi(b) at theta = 0 is 0
    np.testing.assert_allclose(c.score_gradient(np.zeros((1, 2)), np.array([[2.0, 2.0]])), [[0.0, 0.0]])


def test_theta_and_weights_errors():
    c = last_observations_controller(("o1", "o2"), ("a", "b"), 1)  # 3 memory states, 2 actions
    with pytest.raises(
        InvalidArgument,
        match=r"theta has shape \(2, 3\); this controller expects \(3, 2\) = \(memory states, actions\)",
    ):
        c.action_probabilities(np.zeros((2, 3)))
    theta = np.zeros((3, 2))
    theta[2, 1] = np.nan
    with pytest.raises(
        InvalidArgument, match=r"theta\[2, 1\] \(memory \('o2',\), action 'b'\) is nan \(must be finite\)"
    ):
        c.action_probabilities(theta)
    theta[2, 1] = -np.inf
    with pytest.raises(InvalidArgument, match=r"theta\[2, 1\] .* is -inf"):
        c.check_parameters(theta)
    with pytest.raises(InvalidArgument, match=r"theta must be an array of numbers"):
        c.action_probabilities([["x", 0], [0, 0], [0, 0]])
    # a (3, 1) weight table would broadcast silently; it is refused
    with pytest.raises(InvalidArgument, match=r"weights has shape \(3, 1\); this controller expects \(3, 2\)"):
        c.score_gradient(np.zeros((3, 2)), np.ones((3, 1)))
    w = np.ones((3, 2))
    w[0, 0] = np.nan
    with pytest.raises(InvalidArgument, match=r"weights\[0, 0\] \(memory \(\), action 'a'\) is nan"):
        c.score_gradient(np.zeros((3, 2)), w)


@pytest.mark.parametrize("K", [-1, 1.5, None, "2", True, float("nan")])
def test_bad_memory_length(K):
    with pytest.raises(InvalidArgument, match=r"memory length K must be a whole number >= 0; got"):
        last_observations_controller(OBS7, ("a",), K)


def test_memory_length_as_a_whole_float_is_accepted():
    assert last_observations_controller(OBS7, ("a",), 2.0).n_memory == 57


def test_too_many_memory_states_is_refused_up_front():
    # 7 observations, K = 8: 1 + 7 + ... + 7^8 = 6,725,601 > 1,000,000
    assert MAX_MEMORY_STATES == 1_000_000
    with pytest.raises(InvalidArgument, match=r"K = 8 over 7 observations gives more than 1000000 memory states"):
        last_observations_controller(OBS7, ("a",), 8)


def controller_spec(**overrides):
    kwargs = dict(
        memory_names=("m0", "m1"),
        actions=("a", "b"),
        observations=("o",),
        memory_update=np.array([[1], [0]]),
        initial_memory=0,
    )
    kwargs.update(overrides)
    return kwargs


@pytest.mark.parametrize(
    "overrides, message",
    [
        (
            {"memory_update": np.array([[1, 0], [0, 1]])},
            r"memory_update has shape \(2, 2\); expected \(memory states, observations\) = \(2, 1\)",
        ),
        (
            {"memory_update": np.array([[1.0], [0.0]])},
            r"memory_update must hold integer memory indices; got dtype float64",
        ),
        (
            {"memory_update": np.array([[1], [2]])},
            r"memory_update\[1, 0\] \(memory 'm1', observation 'o'\) is 2, not one of the 2 memory indices 0..1",
        ),
        ({"memory_update": np.array([[-1], [0]])}, r"memory_update\[0, 0\] .* is -1"),
        ({"initial_memory": 2}, r"initial_memory 2 is not one of the 2 memory indices 0..1"),
        ({"initial_memory": 0.5}, r"initial_memory 0.5 is not one of the 2 memory indices"),
        ({"actions": ()}, r"at least one controller action is needed"),
        ({"actions": ("a", "a")}, r"controller action name 'a' is declared twice"),
        ({"memory_names": ("m0", "m0")}, r"memory state 'm0' is declared twice"),
        (
            {"memory_names": (), "memory_update": np.zeros((0, 1), dtype=int)},
            r"a controller needs at least one memory state",
        ),
    ],
)
def test_malformed_controller_is_named(overrides, message):
    with pytest.raises(InvalidModel, match=message):
        SoftmaxController(**controller_spec(**overrides))


def test_duplicate_or_missing_observations_for_the_last_k_controller():
    with pytest.raises(InvalidModel, match=r"observation name 'n' is declared twice"):
        last_observations_controller(("n", "n"), ("a",), 1)
    with pytest.raises(InvalidModel, match=r"at least one observation is needed"):
        last_observations_controller((), ("a",), 1)
