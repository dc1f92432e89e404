"""The README's first command -- ``exact-perception optimize --example uav-ground-robot --out out`` -- tells the
whole truth: it reaches the best objective known for the example's default setting, prints the optimum over all
observation-based controllers and the gap, writes the same into ``result.json``, and its ``history.csv`` and
convergence plot count iterations.

Where the expected numbers come from: -0.325354 is the belief DP's optimum (T = 5, alpha = 1, paper semantics,
overlapping goals), which a second algorithm reaches too: L-BFGS-B on a last-3 controller from theta = 0 (docs/
optimum.md, section 5; recomputed below). -0.095292 is the best objective of a last-2 controller that multi-start
L-BFGS-B finds (11 starts or more, seed 0); one start from theta = 0 stops at the local optimum +0.019149.
"""

from __future__ import annotations

import csv
import json
import re
import shlex
from pathlib import Path

import pytest

from exact import load_example, minimize_objective
from exact.cli import main

README = Path(__file__).resolve().parent.parent / "README.md"


def readme_job_arguments() -> list[str]:
    """The arguments of the exact-perception call in the README's first command, with ``--out`` left for the test."""
    first = next(line for line in README.read_text().splitlines() if line.startswith("python3 -m venv"))
    call = first.split("exact-perception", 1)[1]
    return shlex.split(call)


@pytest.fixture(scope="module")
def job(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("main-job") / "out"
    argv = readme_job_arguments()
    assert argv[0] == "optimize" and "--out" in argv
    argv[argv.index("--out") + 1] = str(out)
    import contextlib
    import io

    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert main(argv) == 0
    return {"out": out, "printed": printed.getvalue(), "result": json.loads((out / "result.json").read_text())}


def test_the_main_job_reaches_the_best_known_objective_and_prints_the_optimum_and_gap(job):
    result = job["result"]
    assert result["starts"] == 21 and result["method"] == "L-BFGS-B"
    assert result["objective"] <= -0.09
    assert result["objective"] == pytest.approx(-0.095291623329, abs=1e-9)
    optimum = result["optimum"]
    assert optimum["value"] == pytest.approx(-0.325354265109, abs=1e-9)
    assert optimum["success_probability"] == pytest.approx(0.9075, abs=1e-12)
    assert optimum["gap"] == pytest.approx(result["objective"] - optimum["value"], abs=1e-15)
    printed = job["printed"]
    assert re.search(r"objective\s+-0\.095291623", printed)
    assert re.search(r"optimum\s+-0\.325354265109\s+over all observation-based controllers", printed)
    assert re.search(r"gap\s+0\.230063", printed)
    assert "sum_y P(y) = 1" in printed and "- -" not in printed


def test_a_last_3_controller_reaches_the_printed_optimum():
    """The DP's optimum is reached by another algorithm: L-BFGS-B over last-3 controllers from theta = 0."""
    problem = load_example("uav-ground-robot")
    found = minimize_objective(problem.product, problem.controller(3), 5)
    assert found.fun == pytest.approx(-0.325354265109, abs=1e-8)


def test_history_counts_iterations_and_the_best_so_far_never_increases(job):
    with open(job["out"] / "history.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert {row["kind"] for row in rows} == {"iteration", "trial"}  # L-BFGS-B's line search made trials here
    iterations = [row for row in rows if row["kind"] == "iteration"]
    assert [int(row["iteration"]) for row in iterations] == list(range(len(iterations)))
    assert len(iterations) == job["result"]["iterations"] + 1  # the start is iteration 0
    assert len(rows) == job["result"]["evaluations"]
    objective = [float(row["objective"]) for row in iterations]
    # the iterates' own objective never increases (so neither does the best so far the plot draws): a trial row
    # marked as an iteration, or an iteration lost, would show here as a rise
    assert all(b <= a + 1e-12 for a, b in zip(objective, objective[1:], strict=False))
    from exact.paper.plotting import best_so_far, iteration_rows

    plotted = iteration_rows(rows)  # what convergence.png draws
    assert plotted == iterations and best_so_far(objective) == objective
    assert objective[-1] == pytest.approx(job["result"]["objective"], abs=1e-12)
    assert (job["out"] / "convergence.png").stat().st_size > 10_000


def test_one_start_is_todays_single_start_and_says_how_far_it_is(run_json):
    result = run_json("optimize", "--example", "uav-ground-robot", "--starts", "1", "--json")
    assert result["starts"] == 1 and "runs" not in result
    assert result["objective"] == pytest.approx(0.019149236204, abs=1e-9)
    assert result["optimum"]["gap"] == pytest.approx(0.019149236204 + 0.325354265109, abs=1e-8)


def test_the_optimum_can_be_skipped_and_says_why_when_it_does_not_apply(run_json):
    assert run_json(
        "optimize", "--example", "uav-ground-robot", "--horizon", "2", "--starts", "1", "--no-optimum", "--json"
    )["optimum"] == {"skipped": "--no-optimum"}
    skipped = run_json("optimize", "--example", "opacity", "--starts", "1", "--iterations", "2", "--json")["optimum"]
    assert "skipped" in skipped and "observations and actions" in skipped["skipped"]
