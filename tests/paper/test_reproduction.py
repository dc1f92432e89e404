"""The reproduction of the paper's experiment (exact.paper.reproduction, ``exact-perception reproduce``).

Expected numbers: the paper's published figures (Section V), which the runs are compared against; linearity in the
prior (by hand: P is a mixture over the type); (0.667 + 0.852) / 2 = 0.7595 by hand.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from exact.cli import main
from exact.paper.reproduction import (
    PAPER_FIGURES,
    linearity_gap,
    paper_single_prior_consistency,
    run_descent,
    single_prior_values,
)


@pytest.fixture(scope="module")
def biased_runs():
    return {s: run_descent(s, "authors-code", "biased", iterations=1000) for s in ("overlapping", "disjoint")}


@pytest.mark.parametrize("setting", ["overlapping", "disjoint"])
def test_biased_descent_reproduces_the_published_figures(biased_runs, setting):
    # The paper quotes one noisy sampled iteration (M = 1000: standard error of P about 0.016); the exact descent of
    # the authors' biased expected gradient under their semantics lands within 0.01 of both published figures.
    final, paper = biased_runs[setting].final, PAPER_FIGURES[setting]
    assert final["entropy_bits"] == pytest.approx(paper["entropy_bits"], abs=0.01)
    assert final["success_probability"] == pytest.approx(paper["success_probability"], abs=0.01)


def test_true_descent_does_not_reproduce_them():
    # Same semantics, true gradient, overlapping goals: the entropy is driven far below the published 0.127.
    run = run_descent("overlapping", "authors-code", "true", iterations=300)
    assert run.final["entropy_bits"] < 0.05
    # and it reaches a lower (better) objective than the biased descent after the same number of steps
    biased = run_descent("overlapping", "authors-code", "biased", iterations=300)
    assert run.final["objective"] < biased.final["objective"] - 0.02


def test_descent_is_deterministic():
    a = run_descent("disjoint", "authors-code", "biased", iterations=5)
    b = run_descent("disjoint", "authors-code", "biased", iterations=5)
    assert a.history == b.history
    np.testing.assert_array_equal(a.theta, b.theta)


@pytest.mark.parametrize("semantics", ["paper", "authors-code"])
def test_success_is_linear_in_the_prior(semantics):
    theta = np.random.default_rng(3).normal(size=(57, 3))
    values = single_prior_values("overlapping", semantics, theta)
    assert abs(linearity_gap(values)) < 1e-14
    assert values["nominal_only"]["success_probability"] != pytest.approx(
        values["adversary_only"]["success_probability"], abs=1e-3
    )


def test_paper_single_prior_figures_are_inconsistent():
    c = paper_single_prior_consistency()
    assert c["implied_success_probability"] == pytest.approx(0.7595, abs=1e-12)
    assert c["consistent"] is False


def test_cli_json(capsys, tmp_path):
    assert main(["reproduce", "--iterations", "2", "--json", "--out", str(tmp_path)]) == 0
    out = json.loads(capsys.readouterr().out)
    runs = out["runs"]
    assert [(r["setting"], r["semantics"], r["gradient"]) for r in runs] == [
        (s, sem, g)
        for s in ("overlapping", "disjoint")
        for sem, g in (("authors-code", "biased"), ("authors-code", "true"), ("paper", "true"))
    ]
    assert all(
        len(r["history"]) == 3 and {"entropy_bits", "success_probability", "objective"} <= set(r["final"]) for r in runs
    )
    assert (tmp_path / "overlapping-authors-code-biased.png").stat().st_size > 1000
    assert np.load(tmp_path / "disjoint-paper-true.npy").shape == (57, 3)


def test_sampled_reproduction_is_seeded_and_tracks_the_exact_run():
    # The authors' algorithm itself (M fresh samples an iteration, their biased estimator): the same seed gives the
    # same trajectory; after 200 steps with M = 500 its final policy is within 0.02 (exact values) of the exact
    # descent's, far closer than the 0.12-bit gap between the biased and true descents' entropies.
    a = run_descent("overlapping", "authors-code", "biased", iterations=200, samples=500, seed=3)
    b = run_descent("overlapping", "authors-code", "biased", iterations=200, samples=500, seed=3)
    assert a.method == "sampled" and a.history == b.history
    assert {"entropy_bits_se", "success_probability_se"} <= set(a.history[-1])
    exact = run_descent("overlapping", "authors-code", "biased", iterations=200)
    assert a.final["entropy_bits"] == pytest.approx(exact.final["entropy_bits"], abs=0.02)
    assert a.final["success_probability"] == pytest.approx(exact.final["success_probability"], abs=0.02)


def test_cli_sampled_json(capsys):
    assert main(["reproduce", "--iterations", "2", "--sampled", "--samples", "50", "--seed", "1", "--json"]) == 0
    runs = json.loads(capsys.readouterr().out)["runs"]
    assert [r["method"] for r in runs] == ["exact", "sampled"] * 6
    assert main(["reproduce", "--sampled", "--samples", "0"]) == 2
    assert "--samples must be >= 1" in capsys.readouterr().err
