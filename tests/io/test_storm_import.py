"""PRISM / JANI / DRN import through stormpy (:mod:`exact.io.storm`).

Where each expected number comes from: Storm. For a memoryless observation-based policy (given by name, or uniform
over each state's choices, which is theta = 0), the test builds the induced DTMC itself from Storm's model of the
*original* PRISM file (one row per state: the chosen choices' rows, weighted) and asks Storm for P=? [F<=T "goal"];
our engine must give the same number on the imported problem to 1e-12, and the rational engine the same fraction as
Storm's exact engine.
"""

from __future__ import annotations

import warnings
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import stormpy
import stormpy.examples.files as storm_files

from exact import estimate, evaluate, evaluate_rational
from exact.errors import InvalidModel, InvalidModelFile
from exact.examples import load_example
from exact.io.storm import from_drn, from_jani, from_prism
from exact.model.tabular import TabularController
from exact.testing.storm import CONCISE, GOAL, GRID, MAZE, storm_value, uniform_choice
from model_export import pomdp_prism, split_pomdp, storm_bounds


def import_problem(path: str):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # rewards and deadlocks, tested below
        return from_prism(path, task="F goal", labels=GOAL[path])


@pytest.mark.parametrize("path", [MAZE, GRID, CONCISE])
def test_theta_zero_equals_storm_on_the_induced_dtmc(path: str) -> None:
    problem = import_problem(path)
    controller = problem.controller(1)
    uniform = TabularController.uniform(controller)
    for horizon in (1, 2, 3, 4):
        ev = evaluate(problem.product, controller, controller.zero_parameters(), horizon, convention=problem.convention)
        assert ev.success_probability == pytest.approx(
            storm_value(path, horizon, uniform_choice, exact=False), abs=1e-12
        )
        exact = evaluate_rational(problem.exact_product(), uniform, horizon, convention=problem.convention)
        assert exact.success_probability == storm_value(path, horizon, uniform_choice, exact=True)


def test_a_named_observation_policy_equals_storm_on_the_maze() -> None:
    """sigma reads the current observation o (the PRISM variable); Storm's states with o = k take sigma[k]."""
    sigma = {0: "#0", 1: "east", 2: "east", 3: "south", 4: "south", 5: "south", 6: "north", 7: "done"}

    def choose(model, s, names):
        k = int(str(model.observation_valuations.to_string(model.observations[s])).strip("[]").split("=")[1])
        wanted = [] if sigma[k].startswith("#") else [sigma[k]]
        (i,) = [i for i, labels in enumerate(names) if labels == wanted] or [0]  # deadlocks: their self-loop
        return {i: stormpy.Rational(1) if model.is_exact else 1.0}

    problem = import_problem(MAZE)
    memory = problem.controller(1)
    assert memory.memory_names[memory.initial_memory] == ("o=0",)  # the initial observation is known
    rows = []
    for name in memory.memory_names:
        target = sigma[int(name[0].split("=")[1])] if name else memory.actions[0]
        rows.append(tuple(Fraction(int(a == target)) for a in memory.actions))
    policy = TabularController(memory, tuple(rows))
    for horizon in (1, 3, 5, 8):
        ev = evaluate(problem.product, policy, policy.zero_parameters(), horizon, convention=problem.convention)
        assert ev.success_probability == pytest.approx(storm_value(MAZE, horizon, choose, exact=False), abs=1e-12)
        exact = evaluate_rational(problem.exact_product(), policy, horizon, convention=problem.convention)
        assert exact.success_probability == storm_value(MAZE, horizon, choose, exact=True)
    assert exact.success_probability > 0


def test_maze_import_sizes_names_and_availability() -> None:
    """15 Storm states; the initial state (o=0) moves to 13 states with 6 distinct observations, so it splits in 6
    (one per observation its only action can show); every other move is deterministic: 14 + 6 = 20 states."""
    with pytest.warns(UserWarning, match="reward model .* is not used"):
        problem = from_prism(MAZE, task="F goal")
    model = problem.model
    assert model.n_states == 20 and "s=13,o=7" in model.states and "s=-1,o=0~5" in model.states
    assert model.actions == ("#0", "east", "west", "north", "south", "done")
    assert model.available["o=0"] == ("#0",) and model.available["o=7"] == ("done",)
    assert set(model.propositions) == {"goal", "bad", "deadlock"}
    assert problem.initial_observation == "o=0"
    with pytest.raises(InvalidModel, match="no action is available in memory"):
        problem.controller(0)  # blind: no action is available after every observation


def test_label_expressions_do_not_change_the_model() -> None:
    """Regression: a label built as the atom of P=? [F (x=0)] made Storm stop exploring at x=0 (its terminal-state
    optimisation), and the grid, which starts there, had 1 state instead of 10."""
    plain = import_problem(GRID)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        labelled = from_prism(GRID, task="F goal", labels={"left": "x=0"})
    assert labelled.model.states == plain.model.states and len(plain.model.states) == 10
    assert sum("left" in lab for lab in labelled.model.labels) == 4  # the initial state and (0,0), (0,1), (0,2)
    c = labelled.controller(1)
    ev = evaluate(labelled.product, c, c.zero_parameters(), 4, convention=labelled.convention)
    assert ev.success_probability == pytest.approx(storm_value(GRID, 4, uniform_choice, exact=False), abs=1e-12)


def test_drn_imports_and_names_its_inexact_row() -> None:
    """Storm's maze.drn (the maze of maze_2.prism) writes 1/13 as 0.07692307692: P equals Storm's on the
    DRN model to 1e-9 (our rows are renormalised), and rational mode is refused naming the row."""
    problem = from_drn(storm_files.drn_pomdp_maze, task="F goal")
    assert problem.model.n_states == 20
    assert "sums to 24999999999/25000000000" in problem.exact_missing
    controller = problem.controller(1)
    for horizon in (4, 8):
        ev = evaluate(problem.product, controller, controller.zero_parameters(), horizon, convention=problem.convention)
        want = storm_value(storm_files.drn_pomdp_maze, horizon, uniform_choice, exact=False)
        assert ev.success_probability == pytest.approx(want, abs=1e-9)
    with pytest.raises(InvalidModel, match="no exact numbers for exact arithmetic"):
        problem.exact_product()


def write(tmp_path: Path, text: str, name: str = "m.prism") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


PEEK = """\
pomdp
observables o endobservables
module m
  s : [0..3] init 0;  // 0: start; 1, 2: the two sides; 3: done
  o : [0..3] init 0;
  [] s=0 -> 1/2 : (s'=1) & (o'=1) + 1/2 : (s'=2) & (o'=2);
  [a] s=1 -> (s'=3) & (o'=3);
  [b] s=1 -> (s'=0) & (o'=0);
  [a] s=2 -> (s'=0) & (o'=0);
  [b] s=2 -> (s'=3) & (o'=3);
  [a] s=3 -> true;
  [b] s=3 -> true;
endmodule
label "done" = s=3;
"""


def test_the_controller_sees_the_entered_state_before_acting(tmp_path: Path) -> None:
    """By hand: after the first move the observation tells the side; 'a' on side 1 and 'b' on side 2 reach done at
    T = 2 surely. A controller that acted on the previous observation only could do no better than 1/2."""
    problem = from_prism(write(tmp_path, PEEK), task="F done")
    memory = problem.controller(1)
    choice = {("o=1",): "a", ("o=2",): "b"}
    rows = []
    for name in memory.memory_names:
        allowed = [
            a for a, ok in zip(memory.actions, memory.action_mask[memory.memory_names.index(name)], strict=True) if ok
        ]
        target = choice.get(name, allowed[0])
        rows.append(tuple(Fraction(int(a == target)) for a in memory.actions))
    policy = TabularController(memory, tuple(rows))
    exact = evaluate_rational(problem.exact_product(), policy, 2, convention=problem.convention)
    assert exact.success_probability == 1


def test_label_expressions_become_propositions(tmp_path: Path) -> None:
    problem = from_prism(write(tmp_path, PEEK), task="F done", secret="X side1", labels={"side1": "s=1 & o=1"})
    model = problem.model
    assert [s for s, lab in zip(model.states, model.labels, strict=True) if "side1" in lab] == ["s=1,o=1"]


def test_deadlocks_become_absorbing_with_one_warning(tmp_path: Path) -> None:
    text = PEEK.replace("  [a] s=3 -> true;\n  [b] s=3 -> true;\n", "")
    with pytest.warns(UserWarning, match=r"1 deadlock state\(s\) \(first: 's=3,o=3'\) made absorbing"):
        problem = from_prism(write(tmp_path, text), task="F done")
    model = problem.model
    v = model.states.index("s=3,o=3")
    for a in range(model.n_actions):
        assert model.transition[a][v, v] == 1.0


def test_undefined_constants_are_named_and_can_be_given(tmp_path: Path) -> None:
    with (
        pytest.raises(InvalidModelFile, match=r"undefined constant i: give it a value") as refused,
        pytest.warns(UserWarning, match=r"reward model \(unnamed\) is not used"),
    ):
        from_prism(storm_files.prism_par_pomdp_maze, task="F goal")
    assert "--" not in str(refused.value)  # the library names its argument; the CLI adds its option
    text = (
        PEEK.replace("module m", "const double p;\nmodule m")
        .replace("1/2 : (s'=1)", "p : (s'=1)")
        .replace("1/2 : (s'=2)", "(1-p) : (s'=2)")
    )
    problem = from_prism(write(tmp_path, text), task="F done", constants={"p": Fraction(1, 4)})
    assert problem.model.exact is not None and problem.product.exact is not None
    with pytest.raises(InvalidModelFile, match="undefined constant p"):
        from_prism(write(tmp_path, text), task="F done")


def test_other_model_types_and_inconsistent_actions_are_refused(tmp_path: Path) -> None:
    with pytest.raises(InvalidModelFile, match="the program is a MDP, not a POMDP"):
        from_prism(write(tmp_path, "mdp\nmodule m\n s : [0..1];\n [a] true -> (s'=1-s);\nendmodule\n"), task="true")
    text = PEEK.replace("  [b] s=2 -> (s'=3) & (o'=3);\n", "").replace("(s'=2) & (o'=2)", "(s'=2) & (o'=1)")
    with pytest.raises(InvalidModelFile, match=r"same observation 'o=1' but offer different actions"):
        from_prism(write(tmp_path, text), task="F done")
    with pytest.raises(InvalidModelFile, match="cannot parse the PRISM program"):
        from_prism(write(tmp_path, "pomdp\nmodule m\n s : [0..1]\nendmodule\n"), task="true")


def test_jani_models_are_read_and_non_pomdps_refused(tmp_path: Path) -> None:
    """Storm 2.0's JANI parser knows no POMDP type, so a JANI file holds an MDP at best: refused naming its type; a
    "pomdp" file is refused with Storm's own message."""
    program = stormpy.parse_prism_program(write(tmp_path, PEEK.replace("pomdp\nobservables o endobservables", "mdp")))
    jani, _ = program.to_jani([])
    path = tmp_path / "m.jani"
    stormpy.io.export_jani_to_file(path, jani)
    with pytest.raises(InvalidModelFile, match="m.jani: the model is a MDP, not a POMDP .*no POMDP type"):
        from_jani(path)
    path.write_text(
        path.read_text().replace('"type": "mdp"', '"type": "pomdp"').replace('"type":"mdp"', '"type":"pomdp"')
    )
    with pytest.raises(
        InvalidModelFile,
        match="Storm cannot read a JANI POMDP: its JANI parser knows the model types "
        "lts, dtmc, ctmc, mdp, .* and stops with: .*Model type pomdp not "
        "recognized; write the model in PRISM or DRN",
    ):
        from_jani(path)


def test_storm_cannot_build_a_pomdp_from_jani(tmp_path: Path) -> None:
    """What from_jani's refusal rests on, shown on Storm itself (if a later Storm can, these fail: implement
    from_jani): Storm's conversion of the maze POMDP to JANI has no model type ("undefined", written so to the file,
    which its parser then refuses), and building the converted model in memory fails."""
    program = stormpy.parse_prism_program(MAZE)
    assert program.model_type == stormpy.io.PrismModelType.POMDP
    jani, _ = program.to_jani([])
    assert jani.model_type.name == "UNDEFINED"
    with pytest.raises(RuntimeError, match="WrongFormatException: Invalid model type"):
        stormpy.build_model(jani)
    path = tmp_path / "maze.jani"
    stormpy.io.export_jani_to_file(path, jani)
    assert '"type": "undefined"' in path.read_text()
    with pytest.raises(RuntimeError, match="InvalidJaniException: Model type undefined not recognized"):
        stormpy.parse_jani_model(str(path))
    with pytest.raises(InvalidModelFile, match="Model type undefined not recognized"):
        from_jani(path)


def test_the_sampled_estimators_respect_availability() -> None:
    """The paper's Monte-Carlo estimators on the imported maze (a second algorithm): within 4 standard errors of
    the exact values, and exactly 0 on the masked actions (never drawn)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        problem = from_prism(MAZE, task="F goal", secret="X west", labels={"west": "s=0 | s=5 | s=8 | s=11"})
    controller = problem.controller(1)
    theta = np.random.default_rng(0).normal(size=controller.parameter_shape)
    exact = evaluate(problem.product, controller, theta, 4, convention=problem.convention)
    sampled = estimate(problem.product, controller, theta, 4, convention=problem.convention, samples=20_000, rng=1)
    assert abs(sampled.success_probability - exact.success_probability) <= 4 * sampled.success_probability_se
    assert abs(sampled.entropy_nats - exact.entropy_nats) <= 4 * sampled.entropy_nats_se
    assert np.all(sampled.entropy_gradient_nats[~controller.action_mask] == 0.0)


def test_the_split_export_offers_only_the_available_actions() -> None:
    """Export of the imported maze (model_export.split_pomdp): after o=7 only 'done', after o=1 the four moves;
    Storm takes it as a POMDP (its observation classes agree on their actions), and the best observation-based
    P(F<=4 goal) is 3/13 (by hand: placed in s=2, 6 or 9, south reaches s=13 within the 3 moves left; from elsewhere
    it takes more)."""
    problem = import_problem(MAZE)
    pomdp = split_pomdp(problem.product, problem.controller_actions, horizon=4)
    obs = problem.product.observations
    for (v, o, t), choices in zip(pomdp.states, pomdp.rows, strict=True):
        if v is not None and o is not None and t < 4:
            offered = {a for a, row in zip(pomdp.actions, choices, strict=True) if row is not None}
            assert offered == set(problem.product.available[obs[o]])
    assert pomdp.n_choices < pomdp.n_states * len(pomdp.actions)
    bounds = storm_bounds(problem.product, problem.controller_actions, 4)
    assert bounds.belief_complete and bounds.observation_based == pytest.approx(3 / 13, abs=1e-9)


def test_prism_export_imports_back_to_the_same_numbers(tmp_path: Path) -> None:
    """Our product -> the split POMDP as PRISM (model_export, exact fractions) -> from_prism: Storm's timing makes
    the split states' observation (the last emitted one) visible before acting, as our controller's memory is, after
    one extra draw step; so with the same last-observation policy (rows mapped by name: ("o=k",) is our
    (observations[k],), the start ("o=-1",) our ()), H and P at horizon T + 1 equal the original's at T, and P is
    the same fraction."""
    problem = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
    path = write(tmp_path, pomdp_prism(split_pomdp(problem.exact_product(), exact=True)), "split.prism")
    imported = from_prism(path, task="F final", secret="F secret")
    rng = np.random.default_rng(3)
    ours, theirs = problem.controller(1), imported.controller(1)
    rows = {name: tuple(Fraction(int(w), 10) for w in rng.multinomial(10, [1 / 3] * 3)) for name in ours.memory_names}

    def ours_of(name):  # the import's memory name -> ours
        k = int(name[0].split("=")[1]) if name else -2
        return () if k == -1 else (problem.product.observations[k],) if k >= 0 else ()

    original = TabularController(ours, tuple(rows[x] for x in ours.memory_names))
    again = TabularController(theirs, tuple(rows[ours_of(x)] for x in theirs.memory_names))
    for horizon in (2, 3):
        a = evaluate(problem.product.with_convention("transition-last"), original, original.zero_parameters(), horizon)
        b = evaluate(imported.product, again, again.zero_parameters(), horizon + 1, convention=imported.convention)
        assert b.entropy_nats == pytest.approx(a.entropy_nats, abs=1e-12) and a.entropy_nats > 0.1
        assert b.success_probability == pytest.approx(a.success_probability, abs=1e-12)
    exact_a = evaluate_rational(problem.exact_product().with_convention("transition-last"), original, 3)
    exact_b = evaluate_rational(imported.exact_product(), again, 4, convention=imported.convention)
    assert exact_a.success_probability == exact_b.success_probability
