"""The belief DP (exact.optimize.belief_dp) against brute force over every deterministic observation-based policy.

Expected numbers: the brute-force optimum below, which enumerates policy trees (a deterministic map from
observation-action histories to actions, expanded only along histories of positive probability) and evaluates each
by a direct sum over its sequences, its forward weights stepped by the one closed-loop step
(exact.engines.closed_loop.observation_children; it shares no code with the graph); the tree engine
(exact.engines.tree) for last-K softmax controllers; on the paper's example, the values Storm's belief unfolding gave
(docs/storm.md: 0.9075 and 0.66 at T = 5) and the fully observable bounds 3873/4000 and 363/400 (Storm's exact MDP
Pmax, docs/storm.md); by hand on a one-step model.
"""

from __future__ import annotations

import itertools
import json
import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import exact
from exact import EngineOptions, evaluate, load_example
from exact.engines.closed_loop import observation_children
from exact.errors import EnumerationTooLarge, InvalidArgument
from exact.model.controllers import last_observations_controller
from exact.model.product import ProductPOMDP
from exact.model.tables import float_tables
from exact.model.tabular import TabularController
from exact.model.time import TimeConvention
from exact.optimize.belief_dp import TIE_TOLERANCE, belief_graph, optimal_policy
from exact.optimize.entropy_bound import entropy_lower_bound
from exact.optimize.success_optimum import fully_observable_success, optimal_success_rational
from exact.testing.strategies import controllers, parameters, product_pomdps, products

LN2 = math.log(2)
#: Largest number of policy trees the oracle enumerates for one case.
MAX_POLICIES = 3000


def binary_entropy(z: float) -> float:
    return -sum(p * math.log(p) for p in (z, 1 - z) if p > 0)


def policy_values(product: ProductPOMDP, horizon: int, actions=None) -> list[tuple[float, float]]:
    """(H nats, P) of every deterministic observation-based policy tree (module docstring): the tree's forward
    weights follow the one closed-loop step (:func:`exact.engines.closed_loop.observation_children`), one child per
    observation; a tree is one action per node, so the trees below a node are every combination of its children's."""
    convention = TimeConvention(product.convention)
    decisions = convention.decisions(horizon)
    act = [product.actions.index(a) for a in (actions or product.actions)]
    tables = float_tables(product)

    def subtree(weights, t: int) -> list[tuple[float, float]]:
        """(sum_y P(y) H(y), sum_y P(y) w_y) below the unnormalised forward weights ((v, r(v)), ...), one entry per
        policy tree."""
        out = []
        for a in act:
            branches = []
            for _, mass, read in observation_children(tables, weights, a, convention.moves(t, decisions)):
                if t == decisions - 1:
                    secret = sum(r for v, r in read.items() if product.secret[v])
                    branches.append(
                        [(mass * binary_entropy(secret / mass), sum(r for v, r in read.items() if product.final[v]))]
                    )
                else:
                    branches.append(subtree(read.items(), t + 1))
            for combo in itertools.product(*branches):
                out.append((sum(h for h, _ in combo), sum(w for _, w in combo)))
        return out

    return subtree(tables.initial, 0)


def policy_count(product: ProductPOMDP, horizon: int) -> int:
    """How many trees :func:`policy_values` enumerates (the same recursion, counting)."""
    convention = TimeConvention(product.convention)
    decisions = convention.decisions(horizon)
    tables = float_tables(product)

    def count(weights, t):
        total = 0
        for a in range(product.n_actions):
            n = 1
            if t < decisions - 1:
                for _, _, read in observation_children(tables, weights, a, convention.moves(t, decisions)):
                    n *= count(read.items(), t + 1)
                    if n > MAX_POLICIES:
                        return n
            total += n
        return total

    return count(tables.initial, 0)


@st.composite
def cases(draw):
    """A tiny product (from a model and a DFA, or drawn directly) in either convention, T <= 3, whose policy trees
    the oracle can enumerate."""
    sizes = dict(
        max_states=3,
        min_states=2,
        max_actions=2,
        min_actions=2,
        max_observations=2,
        min_observations=2,
        sparse=draw(st.booleans()),
    )
    product = draw(
        products(max_dfa_states=2, min_dfa_states=2, min_propositions=1, **sizes)
        if draw(st.booleans())
        else product_pomdps(**sizes)
    )
    convention = draw(st.sampled_from(list(TimeConvention)))
    product = product.with_convention(convention)
    horizon = 3 - draw(st.integers(0, 2))  # largest first; T = 0 (one decision) is tested by hand below
    while horizon > 1 and policy_count(product, horizon) > MAX_POLICIES:
        horizon -= 1
    assume(policy_count(product, horizon) <= MAX_POLICIES)
    return product, horizon


def best_policy_tree(values, objective, alpha=1.0, unit="bits"):
    """The optimum of ``objective`` over the (H, P) ``values`` of every deterministic policy tree
    (:func:`policy_values`): an optimum, not an evaluation, so not the brute force of exact.testing.oracles (which
    evaluates one controller)."""
    scale = 1 / LN2 if unit == "bits" else 1.0
    if objective == "combined":
        return min(scale * h - alpha * p for h, p in values)
    if objective == "success":
        return max(p for _, p in values)
    return min(scale * h for h, _ in values)


@settings(max_examples=45)
@given(cases(), st.sampled_from([0.0, 0.4, 1.0, 3.0]), st.sampled_from(["bits", "nats"]))
def test_dp_equals_brute_force_over_every_deterministic_policy(case, alpha, unit):
    product, horizon = case
    graph = belief_graph(product, horizon)
    values = policy_values(product, horizon)
    for objective in ("combined", "success", "entropy"):
        got = optimal_policy(product, horizon, objective=objective, alpha=alpha, entropy_unit=unit, graph=graph)
        assert got.value == pytest.approx(best_policy_tree(values, objective, alpha, unit), abs=1e-12)
        # the figures are those of one policy the oracle lists
        assert any(abs(h - got.entropy_nats) <= 1e-12 and abs(p - got.success_probability) <= 1e-12 for h, p in values)


@settings(max_examples=30)
@given(cases(), st.data())
def test_dp_policy_evaluated_by_the_engines_gives_the_dp_value(case, data):
    product, horizon = case
    objective = data.draw(st.sampled_from(["combined", "success", "entropy"]))
    result = optimal_policy(product, horizon, objective=objective, alpha=0.7)
    policy = result.policy
    for engine in ("merged", "tree"):
        ev = evaluate(product, policy, policy.zero_parameters(), horizon, engine=engine, alpha=0.7)
        assert ev.entropy_nats == pytest.approx(result.entropy_nats, abs=1e-12)
        assert ev.success_probability == pytest.approx(result.success_probability, abs=1e-12)
        if objective == "combined":
            assert ev.objective == pytest.approx(result.value, abs=1e-12)


@settings(max_examples=30)
@given(cases(), st.data())
def test_no_last_k_softmax_controller_beats_the_dp(case, data):
    product, horizon = case
    controller = data.draw(controllers(product, max_memory=2))
    combined = optimal_policy(product, horizon, alpha=1.0)
    success = optimal_policy(product, horizon, objective="success")
    entropy = optimal_policy(product, horizon, objective="entropy")
    for _ in range(3):
        theta = data.draw(parameters(controller, bound=4.0))
        ev = evaluate(product, controller, theta, horizon, engine=EngineOptions(engine="tree", max_sequences=None))
        assert combined.value <= ev.objective + 1e-12
        assert success.value >= ev.success_probability - 1e-12
        assert entropy.value <= ev.entropy_bits + 1e-12
        assert success.value <= fully_observable_success(product, horizon) + 1e-12


@settings(max_examples=30)
@given(cases())
def test_entropy_lower_bound_is_below_every_constrained_deterministic_optimum(case):
    """For every p: min H over the policies with P >= p (brute force) >= the envelope, with equality at the
    envelope's vertices (each is a policy's point)."""
    product, horizon = case
    bound = entropy_lower_bound(product, horizon)
    values = [(p, h / LN2) for h, p in policy_values(product, horizon)]
    for p in sorted({p for p, _ in values}):
        best = min(h for q, h in values if q >= p - 1e-13)
        assert bound.at(p) <= best + 1e-10 <= bound.achieved(p) + 2e-10
    for p, h in bound.vertices:
        assert min(hh for q, hh in values if q >= p - 1e-12) == pytest.approx(h, abs=1e-10)
    assert bound.at(max(p for p, _ in values) + 1e-6) == math.inf
    assert all(a <= b + 1e-9 for a, b in zip(bound.alphas, bound.alphas[1:], strict=False))  # convex


def one_step_model() -> ProductPOMDP:
    """A hidden coin v in {heads (secret, final), tails}, one decision (observe-last, T = 0): ``peek`` shows the
    coin exactly, ``blind`` shows nothing. By hand: peek gives H = 0, P = 1/2; blind gives H = 1 bit, P = 1/2."""
    eye = np.eye(2)
    return ProductPOMDP(
        states=("heads", "tails"),
        actions=("blind", "peek"),
        observations=("h", "t"),
        transition=(eye, eye),
        emission=np.array([[[1, 0], [1, 0]], [[1, 0], [0, 1]]], float),
        initial=np.array([0.5, 0.5]),
        final=np.array([True, False]),
        secret=np.array([True, False]),
    )


def test_ties_by_hand_on_a_one_step_model():
    product = one_step_model()
    # entropy: peek (H = 0) beats blind (1 bit)
    entropy = optimal_policy(product, 0, objective="entropy")
    assert (entropy.value, entropy.decisions[0].tolist(), entropy.success_probability) == (0.0, [1], 0.5)
    # success: both give P = 1/2; the tie goes to the smaller H, peek, over the lower action index
    success = optimal_policy(product, 0, objective="success")
    assert success.decisions[0].tolist() == [1] and success.entropy_bits == 0.0
    # with blind only, the value is 1 bit, by hand
    blind = optimal_policy(product, 0, objective="entropy", controller_actions=("blind",))
    assert blind.entropy_bits == pytest.approx(1.0, abs=1e-15) and blind.actions == ("blind",)
    assert TIE_TOLERANCE == 1e-12
    assert fully_observable_success(product, 0) == 0.5


EXAMPLE_SETTINGS = [(s, g) for s in ("paper", "authors-code") for g in ("overlapping", "disjoint")]


@pytest.mark.parametrize("semantics,goals", EXAMPLE_SETTINGS)
def test_example_success_optimum_and_bounds(semantics, goals):
    """P-only optimum at T = 5: 0.9075 (paper) and 0.66 (authors-code), the values of Storm's completed belief
    unfolding in docs/storm.md, here also as exact fractions 363/400 and 33/50 (rational DP); fully observable:
    Storm's exact MDP values 3873/4000 and 363/400 (docs/storm.md), in floats and Fractions."""
    problem = load_example("uav-ground-robot", goals=goals, semantics=semantics)
    actions = problem.controller_actions
    result = optimal_policy(problem.product, 5, objective="success", controller_actions=actions)
    exact_value = Fraction(363, 400) if semantics == "paper" else Fraction(33, 50)
    assert result.value == pytest.approx(float(exact_value), abs=1e-12)
    rational = optimal_success_rational(problem.exact_product(), 5, controller_actions=actions)
    assert rational.value == exact_value
    assert rational.nodes == result.nodes  # float merging finds the exact beliefs
    mdp = Fraction(3873, 4000) if semantics == "paper" else Fraction(363, 400)
    assert fully_observable_success(problem.exact_product(), 5, controller_actions=actions, exact=True) == mdp
    assert fully_observable_success(problem.product, 5, controller_actions=actions) == pytest.approx(
        float(mdp), abs=1e-12
    )
    policy = result.policy
    ev = evaluate(problem.product, policy, policy.zero_parameters(), 5)
    assert ev.success_probability == pytest.approx(result.success_probability, abs=1e-12)
    assert ev.entropy_nats == pytest.approx(result.entropy_nats, abs=1e-12)


def test_example_dp_beats_the_optimized_last_2_controller():
    """The paper's K = 2 controller at T = 5 cannot go below the DP for alpha = 1 (paper semantics)."""
    problem = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
    dp = optimal_policy(problem.product, 5, controller_actions=problem.controller_actions)
    found = exact.minimize_objective(problem.product, problem.controller(2), 5, options={"maxiter": 100})
    assert dp.value <= found.fun + 1e-12


def test_reached_nodes_and_prefixes():
    problem = load_example("uav-ground-robot", goals="overlapping", semantics="authors-code")
    result = optimal_policy(problem.product, 3, objective="success", controller_actions=problem.controller_actions)
    reached = result.reached()
    assert reached[0] == {
        "t": 0,
        "node": 0,
        "action": result.actions[int(result.decisions[0][0])],
        "probability": 1.0,
        "prefix": [],
    }
    for t in range(result.graph.convention.decisions(3)):
        layer = [r for r in reached if r["t"] == t]
        assert sum(r["probability"] for r in layer) == pytest.approx(1.0, abs=1e-12)
        assert all(len(r["prefix"]) == t for r in layer)
        for r in layer:  # each prefix follows the policy's own decisions
            assert r["action"] == result.actions[int(result.decisions[t][r["node"]])]


def test_bad_arguments_are_named():
    product = one_step_model()
    with pytest.raises(InvalidArgument, match="unknown objective 'fast'"):
        optimal_policy(product, 0, objective="fast")
    with pytest.raises(InvalidArgument, match="alpha must be a finite number"):
        optimal_policy(product, 0, alpha=math.nan)
    with pytest.raises(InvalidArgument, match="controller action 'jump' is not an action"):
        optimal_policy(product, 0, controller_actions=("jump",))
    with pytest.raises(InvalidArgument, match="horizon must be a whole number"):
        optimal_policy(product, -1)
    with pytest.raises(InvalidArgument, match="not the belief graph"):
        optimal_policy(product, 0, graph=belief_graph(product, 0, controller_actions=("peek",)))
    with pytest.raises(InvalidArgument, match=r"this product has no exact numbers \(product.exact is None\)"):
        optimal_success_rational(product, 0)
    problem = load_example("uav-ground-robot")
    with pytest.raises(EnumerationTooLarge, match="more than 10 exact belief nodes"):
        optimal_success_rational(
            problem.exact_product(), 5, controller_actions=problem.controller_actions, max_nodes=10
        )


@pytest.mark.parametrize("semantics", ["paper", "authors-code"])
def test_storm_belief_bounds_bracket_the_success_optimum(semantics):
    """Storm's belief unfolding (lower; complete, so the optimum) and discretization (upper) on the split POMDP
    unrolled to T: the DP lies between them (to 1e-9: Storm iterates in floats), equals the completed unfolding, and
    the fully observable value iteration equals Storm's exact MDP Pmax on the same unrolled model."""
    from model_export import belief_bounds, storm_bounds

    problem = load_example("uav-ground-robot", goals="overlapping", semantics=semantics)
    actions = problem.controller_actions
    for horizon in (3, 5):
        dp = optimal_policy(problem.product, horizon, objective="success", controller_actions=actions).value
        for resolution in (2, 4):
            storm = belief_bounds(problem.product, actions, horizon, resolution=resolution)
            assert storm.lower_complete
            assert storm.lower - 1e-9 <= dp <= storm.upper + 1e-9
            assert dp == pytest.approx(storm.lower, abs=1e-9)
        mdp = storm_bounds(problem.exact_product(), actions, horizon, exact=True, belief=False)
        assert (
            mdp.exact
            and fully_observable_success(problem.exact_product(), horizon, controller_actions=actions, exact=True)
            == mdp.fully_observable
        )


def run_cli(capsys, *argv):
    from exact.cli import main

    assert main(list(argv)) == 0
    return json.loads(capsys.readouterr().out)


def test_cli_optimum_json_gap_and_policy_file(capsys, tmp_path):
    """The command's numbers are the library's; the gap is the optimum minus what the optimizer reaches, >= 0;
    policy.json lists the reached nodes, whose prefixes replay the policy's decisions."""
    out = run_cli(
        capsys,
        "optimum",
        "--semantics",
        "authors-code",
        "--horizon",
        "3",
        "--objective",
        "success",
        "--memory",
        "1",
        "--starts",
        "2",
        "--exact",
        "--json",
        "--out",
        str(tmp_path),
    )
    problem = load_example("uav-ground-robot", semantics="authors-code")
    want = optimal_policy(problem.product, 3, objective="success", controller_actions=problem.controller_actions)
    assert out["value"] == want.value and out["nodes"] == want.nodes
    assert (
        Fraction(out["success_optimum_exact"])
        == optimal_success_rational(problem.exact_product(), 3, controller_actions=problem.controller_actions).value
    )
    found = exact.maximize_success(problem.product, problem.controller(1), 3, starts=2, seed=0)
    assert out["controller"]["value"] == pytest.approx(found.success_probability, abs=1e-12)
    assert out["controller"]["gap"] == pytest.approx(want.value - found.success_probability, abs=1e-12)
    assert out["controller"]["gap"] >= -1e-12
    policy = json.loads((tmp_path / "policy.json").read_text())
    assert policy["nodes"] == json.loads(json.dumps(want.reached()))
    assert json.loads((tmp_path / "optimum.json").read_text()) == out


def test_cli_optimum_table_and_errors(capsys):
    from exact.cli import main

    assert main(["optimum", "--horizon", "2"]) == 0
    text = capsys.readouterr().out
    assert "over all observation-based controllers" in text and "fully observ." in text
    assert main(["optimum", "--horizon", "2", "--starts", "0"]) == 2
    assert "--starts must be a whole number >= 1; got 0" in capsys.readouterr().err
    assert main(["optimum", "--horizon", "2", "--theta", "x.npy"]) == 2
    assert "--theta does not apply to optimum" in capsys.readouterr().err


def reveal_or_goal_model() -> ProductPOMDP:
    """A hidden coin (secret = heads, 1/2 each), one decision (transition-last, T = 1) among ``reveal`` (shows the
    coin, never reaches F), ``goal`` (shows nothing, reaches F surely) and ``half`` (shows nothing, reaches F with
    probability 1/2). By hand, the deterministic (P, H bits) points are (0, 0), (1, 1) and (1/2, 1)."""
    states = ("h0", "t0", "h1", "t1")  # coin, and whether the state is in F
    reveal = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [1, 0, 0, 0], [0, 1, 0, 0]], float)
    goal = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [0, 0, 1, 0], [0, 0, 0, 1]], float)
    half = (reveal + goal) / 2
    shows = np.array([[1, 0, 0], [0, 1, 0], [1, 0, 0], [0, 1, 0]], float)  # observations h, t, n
    blind = np.array([[0, 0, 1]] * 4, float)
    return ProductPOMDP(
        states=states,
        actions=("reveal", "goal", "half"),
        observations=("h", "t", "n"),
        transition=(reveal, goal, half),
        emission=np.array([shows, blind, blind]),
        initial=np.array([0.5, 0.5, 0, 0]),
        final=np.array([False, False, True, True]),
        secret=np.array([True, False, True, False]),
        convention="transition-last",
    )


def test_lagrangian_bound_is_loose_for_deterministic_and_met_by_randomised_controllers():
    """By hand: the envelope of (0, 0) and (1, 1) gives min H s.t. P >= 1/2 >= 1/2 bit; every deterministic policy
    with P >= 1/2 has H = 1 bit (goal or half: the coin stays hidden), so the bound is loose by 1/2 bit for them;
    reveal or goal with probability 1/2 each reaches (1/2, 1/2) exactly (the action shows which was drawn)."""
    product = reveal_or_goal_model()
    bound = entropy_lower_bound(product, 1)
    assert bound.vertices == ((0.0, 0.0), (1.0, pytest.approx(1.0, abs=1e-15)))
    assert bound.at(0.5) == pytest.approx(0.5, abs=1e-15) and bound.achieved(0.5) == pytest.approx(1.0, abs=1e-15)
    deterministic = [(p, h / LN2) for h, p in policy_values(product, 1)]
    assert sorted(deterministic) == [(0.0, 0.0), (0.5, pytest.approx(1.0)), (1.0, pytest.approx(1.0))]
    assert min(h for p, h in deterministic if p >= 0.5) == pytest.approx(1.0, abs=1e-15)
    mixed = TabularController(
        last_observations_controller(product.observations, product.actions, 0),
        [(Fraction(1, 2), Fraction(1, 2), Fraction(0))],
    )
    ev = evaluate(product, mixed, mixed.zero_parameters(), 1)
    assert (ev.success_probability, ev.entropy_bits) == (pytest.approx(0.5, abs=1e-15), pytest.approx(0.5, abs=1e-15))


def test_cli_constrained_entropy_bound_brackets(capsys):
    """--objective entropy --min-success p: the Lagrangian bound and the vertex a deterministic policy reaches are
    the library's; above the largest P there is no controller (null in JSON)."""
    out = run_cli(capsys, "optimum", "--horizon", "4", "--objective", "entropy", "--min-success", "0.4", "--json")
    problem = load_example("uav-ground-robot")
    bound = entropy_lower_bound(problem.product, 4, controller_actions=problem.controller_actions)
    assert (out["value"], out["achieved"]) == (bound.at(0.4), bound.achieved(0.4))
    assert out["value"] <= out["achieved"] and out["envelope"] == [list(v) for v in bound.vertices]
    assert (
        out["unconstrained_value"]
        == optimal_policy(problem.product, 4, objective="entropy", controller_actions=problem.controller_actions).value
    )
    none = run_cli(capsys, "optimum", "--horizon", "4", "--objective", "entropy", "--min-success", "0.99", "--json")
    assert none["value"] is None and none["achieved"] is None
    from exact.cli import main

    assert main(["optimum", "--min-success", "0.5"]) == 2
    assert "--min-success needs --objective entropy" in capsys.readouterr().err


@pytest.mark.parametrize("goals", ["overlapping", "disjoint"])
def test_published_figures_are_out_of_reach_under_paper_semantics(goals):
    """The paper's published (H, P) at T = 5 (exact.paper.reproduction.PAPER_FIGURES): under paper semantics no
    controller of any memory has P >= the published P with H <= the published H (the Lagrangian bound is above it),
    and for overlapping goals the published H - P is below the optimum; under authors-code semantics both are within
    reach."""
    from exact.paper.reproduction import PAPER_FIGURES

    published = PAPER_FIGURES[goals]
    h, p = published["entropy_bits"], published["success_probability"]
    for semantics, reachable in (("paper", False), ("authors-code", True)):
        problem = load_example("uav-ground-robot", goals=goals, semantics=semantics)
        actions = problem.controller_actions
        bound = entropy_lower_bound(problem.product, 5, controller_actions=actions)
        optimum = optimal_policy(problem.product, 5, controller_actions=actions).value
        assert (bound.at(p) <= h) is reachable
        if reachable or goals == "overlapping":
            assert (optimum <= h - p) is reachable


def test_a_saved_belief_graph_keeps_the_edge_observations(tmp_path):
    """The DP on a belief graph saved and read back (exact.engines.graph.compiled.load_graph) gives the same
    decisions and a policy whose memory update is the same (the edges' observations are stored)."""
    problem = load_example("uav-ground-robot", semantics="authors-code")
    actions = problem.controller_actions
    graph = belief_graph(problem.product, 4, controller_actions=actions)
    path = graph.save(tmp_path / "beliefs.npz")
    loaded = exact.load_graph(path, problem.product, graph.controller)
    pairs = zip(graph.layers[:-1], loaded.layers[:-1], strict=True)
    assert all(np.array_equal(a.edge_observation, b.edge_observation) for a, b in pairs)
    here = optimal_policy(problem.product, 4, objective="success", controller_actions=actions, graph=graph)
    there = optimal_policy(problem.product, 4, objective="success", controller_actions=actions, graph=loaded)
    assert all(np.array_equal(a, b) for a, b in zip(here.decisions, there.decisions, strict=True))
    np.testing.assert_array_equal(here.policy.memory_update, there.policy.memory_update)


def test_a_graph_without_edge_observations_is_refused_by_name():
    """A belief graph saved before the edges' observations were stored (edge_observation None) still gives the
    optimum, but building the policy or the prefixes is refused with the reason."""
    import copy
    from dataclasses import replace

    product = one_step_model()
    graph = belief_graph(product, 1)
    old = copy.copy(graph)  # the same graph, its first layer as an older file would load it
    old.layers = [replace(layer, edge_observation=None) if k == 0 else layer for k, layer in enumerate(graph.layers)]
    result = optimal_policy(product, 1, objective="entropy", graph=old)
    assert result.value == 0.0
    for build in (lambda: result.policy, result.reached):
        with pytest.raises(InvalidArgument, match="no edge observations"):
            build()
