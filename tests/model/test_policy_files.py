"""Named policy files (exact.io.policy_file.load_policy / policy_from_dict), the model-file keys "observer"
and "controller", and the CLI's per-class output.

Expected numbers: by hand on the worked example of docs/model-format.md (look-or-go: a hidden type, 'look' senses
it with probability 3/4, 'go' reaches the goal with probability 1/2); a TabularController built by index; the
rational engine (exact fractions).
"""

from __future__ import annotations

import json
from fractions import Fraction

import pytest

from exact import EngineOptions, evaluate
from exact.cli import main
from exact.engines.rational import evaluate_rational
from exact.errors import InvalidModelFile
from exact.io.model_file import problem_from_dict
from exact.io.policy_file import load_policy, policy_from_dict
from exact.model.controllers import StateController
from exact.model.tabular import TabularController
from exact.testing.fuzz import doc_example

#: 'look' first, then after green go or look half and half, after anything else go.
POLICY = {"()": {"look": 1}, "(green)": {"go": "1/2", "look": "1/2"}, "*": {"go": 1}}


def look_or_go(**keys):
    data = doc_example()
    data.update(keys)
    return problem_from_dict(data, source="m.json")


def test_policy_by_memory_names_by_hand():
    """T = 2 (decisions t = 0, 1, 2; moves after t = 0 and 1). a_0 = look (no move); o_0 = green with probability
    1/2 (3/4 nominal, 1/4 adversary). a_1 = go with probability 1/2 after green, 1 after red: P(go at t = 1) =
    1/2 * 1/2 + 1/2 = 3/4, and go reaches the goal with probability 1/2: P(W_T = 1) = 3/8 exactly."""
    problem = look_or_go()
    memory = problem.controller(1)
    table = policy_from_dict(POLICY, memory)
    assert isinstance(table, TabularController)
    rows = {(): (1, 0), ("green",): (Fraction(1, 2), Fraction(1, 2))}
    expected = tuple(tuple(Fraction(p) for p in rows.get(name, (0, 1))) for name in memory.memory_names)
    assert table.probabilities == expected
    ev = evaluate(problem.product, table, table.zero_parameters(), 2)
    assert ev.success_probability == pytest.approx(3 / 8, abs=1e-15)
    exact = evaluate_rational(problem.exact_product(), table, 2)
    assert exact.success_probability == Fraction(3, 8)
    assert ev.entropy_nats == pytest.approx(float(exact.entropy_nats), abs=1e-13)


def test_policy_file_on_disk_and_its_errors(tmp_path):
    problem = look_or_go()
    memory = problem.controller(1)
    path = tmp_path / "policy.json"
    path.write_text(json.dumps(POLICY))
    assert load_policy(path, memory).probabilities == policy_from_dict(POLICY, memory).probabilities
    cases = [
        (
            {"()": {"look": 1}},
            "p.json: (top level): no row for '(green)' and 2 more (give every row, or a default \"*\")",
        ),
        (
            {"()": {"look": 1}, "(gren)": {"go": 1}, "*": {"go": 1}},
            "p.json: [\"(gren)\"]: unknown memory state '(gren)'",
        ),
        ({"()": {"look": "1/2"}, "*": {"go": 1}}, 'p.json: ["()"]: row sums to 0.5'),
        ({"()": {"fly": 1}, "*": {"go": 1}}, "p.json: [\"()\"].fly: unknown action 'fly'"),
    ]
    for data, message in cases:
        with pytest.raises(InvalidModelFile) as err:
            policy_from_dict(data, memory, source="p.json")
        assert str(err.value).startswith(message), str(err.value)


def test_state_policy_by_product_or_model_state_names():
    """A policy on the state: by product state name ("nominal|qn") or by model state name ("goal": both
    goal|fn and goal|fa); giving a state twice is refused."""
    problem = look_or_go(controller="state")
    controller = problem.controller()
    assert isinstance(controller, StateController) and controller.state_names == problem.product.states
    policy = {"nominal|qn": {"look": 1}, "adversary|qa": {"go": 1}, "goal": {"look": 1}}
    table = policy_from_dict(policy, controller, problem)
    assert table.probabilities == ((1, 0), (0, 1), (1, 0), (1, 0))
    with pytest.raises(InvalidModelFile, match="the row of 'goal|fn' is given twice"):
        policy_from_dict({**policy, "goal|fn": {"go": 1}}, controller, problem, source="p.json")
    with pytest.raises(InvalidModelFile, match="unknown state 'goal'"):
        policy_from_dict(policy, controller, source="p.json")  # model state names need the problem
    # the nominal type looks (learning nothing it does not already show), the adversary goes: a deterministic
    # policy on the state, evaluated by the per-call engine in both observer modes
    for observer in ("observations+actions", "observations"):
        ev = evaluate(
            problem.product,
            table,
            table.zero_parameters(),
            1,
            engine=EngineOptions(engine="per-call", observer=observer),
        )
        assert ev.total_probability == pytest.approx(1.0, abs=1e-15)


def test_model_file_observer_and_controller_keys():
    problem = look_or_go(observer="observations", controller="state")
    assert problem.observer == "observations" and problem.controller_reads == "state"
    with pytest.raises(InvalidModelFile, match="m.json: observer: unknown observer 'actions'"):
        look_or_go(observer="actions")
    with pytest.raises(InvalidModelFile, match="m.json: controller: unknown controller 'memory'"):
        look_or_go(controller="memory")


def test_cli_prints_each_class_and_runs_the_per_call_engine(tmp_path, capsys):
    data = doc_example()
    data["automaton"]["secret"] = []
    data.update(
        observer="observations",
        secret_classes={"adversary": ["qa", "fa"], "nominal": ["q0", "qn"], "done-nominal": ["fn"]},
    )
    model, policy = tmp_path / "m.json", tmp_path / "p.json"
    model.write_text(json.dumps(data))
    policy.write_text(json.dumps(POLICY))
    assert main(["evaluate", "--model", str(model), "--horizon", "2", "--memory", "1", "--policy", str(policy)]) == 0
    out = capsys.readouterr().out
    problem = problem_from_dict(data)
    table = policy_from_dict(POLICY, problem.controller(1))
    ev = evaluate(
        problem.product,
        table,
        table.zero_parameters(),
        2,
        engine=EngineOptions(engine="per-call", observer="observations"),
    )
    assert f"H(C | Y)       {ev.entropy_bits:.12f} bits" in out
    for name, p in zip(ev.class_names, ev.class_probabilities, strict=True):
        assert f"P(C = {name}) {p:.12f}" in out
    assert "per-call engine" in out and "observer sees observations only" in out
    assert main(["evaluate", "--model", str(model), "--horizon", "2", "--json"]) == 0
    payload = json.loads(capsys.readouterr().out)
    assert payload["engine"] == "per-call" and payload["observer"] == "observations"
    assert set(payload["class_probabilities"]) == {"adversary", "nominal", "done-nominal"}
    assert main(["front", "--model", str(model), "--horizon", "1"]) == 2
    assert "front handles the paper's setting only" in capsys.readouterr().err


def test_cli_exact_mode_takes_a_policy_file_and_refuses_hidden_actions(tmp_path, capsys):
    """evaluate --exact with --policy: the table as it is, P(W_T = 1) = 3/8 exactly (by hand above); with the
    observer without actions it refuses rather than compute the observer-with-actions number."""
    data = doc_example()
    model, policy = tmp_path / "m.json", tmp_path / "p.json"
    model.write_text(json.dumps(data))
    policy.write_text(json.dumps(POLICY))
    argv = ["evaluate", "--model", str(model), "--horizon", "2", "--memory", "1", "--policy", str(policy), "--exact"]
    assert main(argv + ["--json"]) == 0
    assert json.loads(capsys.readouterr().out)["success_probability_exact"] == "3/8"
    assert main(argv + ["--observer", "observations"]) == 2
    assert "evaluate --exact handles the paper's setting only" in capsys.readouterr().err
