"""The command line, end to end: JSON keys, numbers equal to the library's, files written, clear errors."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from exact.cli import main
from exact.enumeration import evaluate
from exact.examples import load_example

KEYS = {"entropy_bits", "entropy_nats", "success_probability", "objective", "sequences", "total_probability",
        "entropy_gradient", "success_gradient"}


def run_json(capsys, *argv):
    assert main(list(argv)) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("semantics", ["paper", "authors-code"])
def test_evaluate_json_equals_the_library(capsys, semantics):
    argv = ["evaluate", "--example", "uav-ground-robot", "--goals", "disjoint", "--semantics", semantics,
            "--horizon", "3", "--json"]
    pr = load_example("uav-ground-robot", goals="disjoint", semantics=semantics)
    ev = evaluate(pr.product, pr.controller(), np.zeros((57, 3)), 3)
    tree = run_json(capsys, *argv, "--engine", "tree")  # the same engine as the library call: equal to the bit
    assert KEYS <= set(tree) and tree["engine"] == "tree"
    assert tree["entropy_bits"] == ev.entropy_bits and tree["success_probability"] == ev.success_probability
    np.testing.assert_array_equal(np.array(tree["entropy_gradient"]), ev.entropy_gradient_bits)
    merged = run_json(capsys, *argv)  # the default engine
    assert merged["engine"] == "merged" and merged["nodes"] < merged["sequences"] == ev.sequences
    assert merged["entropy_bits"] == pytest.approx(ev.entropy_bits, abs=1e-12)
    assert np.array(merged["success_gradient"]).shape == (57, 3)
    np.testing.assert_allclose(np.array(merged["success_gradient"]), ev.success_gradient, rtol=0, atol=1e-12)


def test_theta_file_and_memory(capsys, tmp_path):
    theta = np.random.default_rng(0).normal(size=(8, 3))  # K = 1: 1 + 7 memory states
    np.save(tmp_path / "theta.npy", theta)
    out = run_json(capsys, "evaluate", "--memory", "1", "--horizon", "2", "--theta", str(tmp_path / "theta.npy"),
                   "--alpha", "2.5", "--json")
    pr = load_example("uav-ground-robot")
    ev = evaluate(pr.product, pr.controller(1), theta, 2, alpha=2.5)
    assert out["objective"] == pytest.approx(ev.objective, abs=1e-15)


def test_optimize_writes_history_theta_and_plot(capsys, tmp_path):
    out = run_json(capsys, "optimize", "--horizon", "2", "--method", "fixed-step", "--iterations", "3", "--step", "0.5",
                   "--json",
                   "--out", str(tmp_path))
    assert [h["evaluation"] for h in out["history"]] == [0, 1, 2, 3]
    assert set(out["history"][0]) >= {"evaluation", "entropy_bits", "success_probability", "objective"}
    with open(tmp_path / "history.csv") as f:
        rows = list(csv.DictReader(f))
    assert float(rows[-1]["objective"]) == pytest.approx(out["objective"], abs=1e-12)
    assert np.load(tmp_path / "theta.npy").shape == (57, 3)
    assert (tmp_path / "convergence.png").stat().st_size > 1000
    assert json.loads((tmp_path / "result.json").read_text())["iterations"] == 3


@pytest.mark.parametrize("argv, message", [
    (["evaluate", "--model", "x.json", "--goals", "disjoint"], "--model cannot be combined"),
    (["evaluate", "--theta", "missing.npy"], "no such file 'missing.npy'"),
    (["evaluate", "--horizon", "12", "--engine", "tree", "--max-sequences", "1000"], "would visit about"),
    (["evaluate", "--horizon", "12", "--max-nodes", "1000"], "over the budget of 1,000"),
    (["evaluate", "--memory", "-1"], "memory length K"),
])
def test_errors_are_one_clear_line(capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_wrong_theta_shape_is_named(capsys, tmp_path):
    np.save(tmp_path / "t.npy", np.zeros((3, 3)))
    assert main(["evaluate", "--theta", str(tmp_path / "t.npy")]) == 2
    assert "has shape (3, 3); this controller needs (57, 3)" in capsys.readouterr().err


def test_python_dash_m_exact():
    done = subprocess.run([sys.executable, "-m", "exact", "evaluate", "--horizon", "1", "--json"],
                          capture_output=True, text=True, check=True)
    assert json.loads(done.stdout)["sequences"] == 9  # 3 actions x 3 actions, o_0 = o_1 = n surely


def test_force_lifts_the_budget(capsys):
    assert main(["evaluate", "--horizon", "6", "--max-nodes", "10"]) == 2
    assert "--force" in capsys.readouterr().err
    out = run_json(capsys, "evaluate", "--horizon", "6", "--max-nodes", "10", "--force", "--json")
    assert out["sequences"] == 38022  # the tree engine's count at T = 6 (benchmarks/exact_engine.py)
