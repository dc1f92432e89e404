"""The paper's UAV / ground-robot example under both semantics, and the consequences listed in section 6 of
``shared/notes/paper_example_spec.md``, each derived by the engine and checked against an independent computation.
"""

from __future__ import annotations

import dataclasses
from fractions import Fraction

import numpy as np
import pytest

from exact import evaluate
from exact.errors import InvalidModel
from exact.examples import EXAMPLES, load_example
from exact.examples.uav_ground_robot import GOALS, labeled_pomdp, robot_policy

GOAL_SETTINGS = sorted(GOALS)


def problem(goals="overlapping", semantics="paper"):
    return load_example("uav-ground-robot", goals=goals, semantics=semantics)


def run(pr, theta, horizon, product=None):
    c = pr.controller()
    return evaluate((product or pr.product).with_convention(pr.convention), c, theta, horizon, engine="tree")


def random_theta(pr, seed):
    return np.random.default_rng(seed).normal(0.0, 1.5, pr.controller().parameter_shape)


def test_robot_policies_match_the_spec():
    # Expected actions are the spec's (section 2), derived from the authors' code by an independent rebuild.
    def names(acts):
        return "".join("abc"[a] for a in acts)

    assert names(robot_policy({3, 4})) == "aaacca"
    assert names(robot_policy({3})) == "aaacaa"
    assert names(robot_policy({4})) == "aaaacb"


def test_model_shape():
    m = labeled_pomdp("overlapping")
    assert (m.n_states, m.n_actions, m.n_observations) == (72, 3, 7)
    assert m.initial[m.index("state", "g0u5t0")] == 0.5 and m.initial[m.index("state", "g0u5t1")] == 0.5


def _label_event_dp(pr, theta, horizon, last_label_step, moves):
    """Independent oracle for P(W_T=1) and P(task-for-adversary): a forward DP over the *base* labeled POMDP
    joint with the controller memory and two flags, no product construction. The nominal task holds when some
    s_t (t <= last_label_step) has a & !tau, the adversary's when some s_t has p & tau (Fig. 2)."""
    model, c = pr.model, pr.controller()
    pi = c.action_probabilities(theta)
    P, E = model.dense_transition(), model.emission
    hit = [("a" in lab and "tau" not in lab) or ("p" in lab and "tau" in lab) for lab in model.labels]
    adversary = ["tau" in lab for lab in model.labels]
    dist = {}
    for s in np.flatnonzero(model.initial):
        dist[(s, c.initial_memory, hit[s] and 0 <= last_label_step)] = model.initial[s]
    for t in range(moves):
        new = {}
        for (s, x, h), m in dist.items():
            for a in range(3):
                for o in np.flatnonzero(E[a, s]):
                    for s2 in np.flatnonzero(P[a, s]):
                        key = (s2, c.memory_update[x, o], h or (hit[s2] and t + 1 <= last_label_step))
                        new[key] = new.get(key, 0.0) + m * pi[x, a] * E[a, s, o] * P[a, s, s2]
        dist = new
    p_w = sum(m for (s, x, h), m in dist.items() if h)
    p_adv = sum(m for (s, x, h), m in dist.items() if h and adversary[s])
    return p_w, p_adv


@pytest.mark.parametrize("goals", GOAL_SETTINGS)
def test_paper_semantics_success_matches_label_dp(goals):
    # Paper semantics: the DFA reads L(s_0)..L(s_T); W_T is read on v_T (T moves).
    pr = problem(goals, "paper")
    theta = random_theta(pr, 1)
    ev = run(pr, theta, 4)
    p_w, _ = _label_event_dp(pr, theta, 4, last_label_step=4, moves=4)
    assert ev.success_probability == pytest.approx(p_w, abs=1e-12)


@pytest.mark.parametrize("goals", GOAL_SETTINGS)
def test_authors_code_success_and_secret_match_label_dp(goals):
    # authors-code (DIFF 3, 4, 5): the DFA lags one step and sinks are entered one step after acceptance, so only
    # the labels of s_0..s_{T-2} count for W_T; Z_T = 1 (sink3) is "adversary and intercepted by t = T - 2".
    pr = problem(goals, "authors-code")
    theta = random_theta(pr, 2)
    for horizon in (3, 5):
        ev = run(pr, theta, horizon)
        p_w, p_adv = _label_event_dp(pr, theta, horizon, last_label_step=horizon - 2, moves=horizon)
        assert ev.success_probability == pytest.approx(p_w, abs=1e-12)
        assert ev.secret_probability == pytest.approx(p_adv, abs=1e-12)


@pytest.mark.parametrize("goals", GOAL_SETTINGS)
def test_paper_semantics_secret_is_the_type(goals):
    # Paper semantics: q0 = delta(iota, L(s_0)) reads tau, so v_T is in S x {q2, q4} iff the robot is an
    # adversary: P(Z_T = 1) = prior of tau = 1/2 for every theta and horizon.
    pr = problem(goals, "paper")
    for seed, horizon in [(3, 2), (4, 4)]:
        assert run(pr, random_theta(pr, seed), horizon).secret_probability == pytest.approx(0.5, abs=1e-14)


def test_authors_code_sink2_is_never_reached():
    # DIFF 4: only the dummy action e enters sink2, and e comes after W and Z are read.
    pr = problem("overlapping", "authors-code")
    p = pr.product
    only_sink2 = np.array([name == "sink2" for name in p.states])
    assert only_sink2.any()
    probe = dataclasses.replace(p, secret=only_sink2)
    for horizon in range(1, 6):
        assert run(pr, random_theta(pr, horizon), horizon, product=probe).secret_probability == 0.0


def test_authors_code_uniform_success_is_8_27():
    """By hand, theta = 0 (each UAV action 1/3), authors-code, T = 5: only u_0..u_3 and g_0..g_3 count.

    UAV: u_0 = 5, u_1 in {3, 4, 5} w.p. 1/3 each, u_2: 5 w.p. 1/3, 1 and 2 w.p. 1/9, 3 and 4 w.p. 2/9.
    Nominal (needs u_t = 2, t <= 3): P(u_2 = 2) = 1/9, P(u_3 = 2, u_2 != 2) = 2/9 (1/30 + 9/30) = 2/27 -> 5/27.
    Adversary (robot aaaacb: g_2 in {3, 4} w.p. 1/2, g_3 = 5 if g_2 = 3 else 4): P(u_2 = g_2) = 2/9;
    P(u_3 = 5, u_2 != 3) = 2/9 * 1/3 + 1/3 * 1/3 = 5/27; P(u_3 = 4, u_2 != 4) = (1/9 + 1/9 + 1/3) / 3 = 5/27
    -> 2/9 + 5/27 = 11/27. P(W_5 = 1) = (5/27 + 11/27) / 2 = 8/27; P(Z_5 = 1) = 11/54.
    """
    for goals in GOAL_SETTINGS:  # the nominal robot's goals only matter after t = 3
        pr = problem(goals, "authors-code")
        ev = run(pr, np.zeros((57, 3)), 5)
        assert ev.success_probability == pytest.approx(float(Fraction(8, 27)), abs=1e-15)
        if goals == "overlapping":
            assert ev.secret_probability == pytest.approx(float(Fraction(11, 54)), abs=1e-15)


def test_authors_code_first_observations_are_null():
    # o_0 = o_1 = n surely: u_0 = 5 != g_0 = 0, u_1 in {3, 4, 5} != g_1 in {1, 2}. At T = 2 the only branching
    # is over the 3 x 3 actions.
    pr = problem("overlapping", "authors-code")
    assert run(pr, random_theta(pr, 5), 2).sequences == 9


@pytest.mark.parametrize("goals", GOAL_SETTINGS)
def test_authors_code_task_is_open_loop(goals):
    # DIFF 12: P(W_5 = 1) depends only on a_0..a_2, drawn with the memories (), (n,), (n, n).
    pr = problem(goals, "authors-code")
    c = pr.controller()
    rows = [c.memory_names.index(m) for m in [(), ("n",), ("n", "n")]]
    other = np.setdiff1d(np.arange(c.n_memory), rows)
    theta = random_theta(pr, 6)
    ev = run(pr, theta, 5)
    assert np.max(np.abs(ev.success_gradient[other])) < 1e-14
    assert np.max(np.abs(ev.success_gradient[rows])) > 1e-3
    perturbed = theta.copy()
    perturbed[other] += np.random.default_rng(7).normal(0, 3, (len(other), 3))
    assert run(pr, perturbed, 5).success_probability == pytest.approx(ev.success_probability, abs=1e-14)


def test_product_sizes():
    # Reachable products (the full paper product S x Q would have 72 * 5 = 360 states).
    paper, authors = problem("overlapping", "paper").product, problem("overlapping", "authors-code").product
    assert paper.n_states < 360
    assert authors.actions == ("a", "b", "c", "e")
    assert {"sink1", "sink2", "sink3"} <= set(authors.states)
    # every authors-code state but the sinks maps back to a (s, q) pair
    assert sum(o is None for o in authors.origin) == 3


@pytest.mark.parametrize("goals", GOAL_SETTINGS)
def test_uniform_policy_paper_horizon_t_equals_authors_code_horizon_t_plus_2(goals):
    # By hand: under theta = 0 every action is uniform whatever the memory, so the state chain is the same Markov
    # chain in both semantics; paper W_T is "the task holds on L(s_0)..L(s_T)", authors-code W_{T+2} the same event
    # (DIFF 3 and 5: the DFA lags a step and the sinks another). The merged engine checks it at long horizons too.

    paper, authors = problem(goals, "paper"), problem(goals, "authors-code")
    theta = np.zeros((57, 3))
    for horizon in (1, 3, 8):
        p = evaluate(paper.product, paper.controller(), theta, horizon, engine="merged")
        a = evaluate(authors.product, authors.controller(), theta, horizon + 2, engine="merged")
        assert p.success_probability == pytest.approx(a.success_probability, abs=1e-13)


#: built-in examples whose numbers have no exact rational form, and why
FLOAT_ONLY = {"active-perception": "the target's policy is a softmax of value-iteration floats"}


@pytest.mark.parametrize("name", sorted(set(EXAMPLES) - set(FLOAT_ONLY)))
def test_every_built_in_example_carries_its_exact_numbers(name):
    """Each example's numbers are written as fractions in its module (exact.model.tables): the model and its product
    carry them, they are exact distributions, and every float of the model is its Fraction rounded once (entry by
    entry here, on the same support)."""
    problem = load_example(name)
    model, exact = problem.model, problem.model.exact
    assert exact is not None and problem.product.exact is not None
    assert problem.exact_product() is problem.product
    assert sum(p for _, p in exact.initial) == 1 and all(isinstance(p, Fraction) for _, p in exact.initial)
    for a in range(model.n_actions):
        dense = model.transition[a].toarray()
        for s in range(model.n_states):
            for rows, floats in ((exact.transition[a][s], dense[s]), (exact.emission[a][s], model.emission[a, s])):
                assert sum(p for _, p in rows) == 1
                assert {j: float(p) for j, p in rows} == {int(j): float(floats[j]) for j in np.flatnonzero(floats)}
    assert {s: float(p) for s, p in exact.initial} == {
        int(s): float(model.initial[s]) for s in np.flatnonzero(model.initial)
    }


@pytest.mark.parametrize("name", sorted(FLOAT_ONLY))
def test_float_only_examples_say_why_and_refuse_exact_arithmetic(name):
    problem = load_example(name)
    assert problem.model.exact is None and problem.product.exact is None and problem.exact_missing
    with pytest.raises(InvalidModel, match="no exact numbers"):
        problem.exact_product()


@pytest.mark.parametrize(
    "name, options, named",
    [
        ("opacity", {"goals": "overlapping"}, "'goals' (it takes no options)"),
        ("uav-ground-robot", {"goal": "disjoint"}, "'goal' (it takes 'goals', 'semantics', 'adversary_prior')"),
    ],
)
def test_an_unknown_example_option_is_named(name, options, named):
    from exact.errors import InvalidArgument

    with pytest.raises(
        InvalidArgument, match=f"example '{name}' has no option {named}".replace("(", r"\(").replace(")", r"\)")
    ):
        load_example(name, **options)
