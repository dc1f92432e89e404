"""The command line, end to end: JSON keys, numbers equal to the library's, files written, clear errors."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from exact import evaluate
from exact.cli import main
from exact.examples import load_example

KEYS = {
    "entropy_bits",
    "entropy_nats",
    "success_probability",
    "objective",
    "sequences",
    "total_probability",
    "entropy_gradient",
    "success_gradient",
}


@pytest.mark.parametrize("semantics", ["paper", "authors-code"])
def test_evaluate_json_equals_the_library(run_json, semantics):
    argv = [
        "evaluate",
        "--example",
        "uav-ground-robot",
        "--goals",
        "disjoint",
        "--semantics",
        semantics,
        "--horizon",
        "3",
        "--json",
    ]
    pr = load_example("uav-ground-robot", goals="disjoint", semantics=semantics)
    ev = evaluate(pr.product, pr.controller(), np.zeros((57, 3)), 3, engine="tree")
    tree = run_json(*argv, "--engine", "tree")  # the same engine as the library call: equal to the bit
    assert KEYS <= set(tree) and tree["engine"] == "tree"
    assert tree["entropy_bits"] == ev.entropy_bits and tree["success_probability"] == ev.success_probability
    np.testing.assert_array_equal(np.array(tree["entropy_gradient"]), ev.entropy_gradient_bits)
    merged = run_json(*argv)  # the default engine
    assert merged["engine"] == "merged" and merged["nodes"] < merged["sequences"] == ev.sequences
    assert merged["entropy_bits"] == pytest.approx(ev.entropy_bits, abs=1e-12)
    assert np.array(merged["success_gradient"]).shape == (57, 3)
    np.testing.assert_allclose(np.array(merged["success_gradient"]), ev.success_gradient, rtol=0, atol=1e-12)


def test_theta_file_and_memory(run_json, tmp_path):
    theta = np.random.default_rng(0).normal(size=(8, 3))  # K = 1: 1 + 7 memory states
    np.save(tmp_path / "theta.npy", theta)
    out = run_json(
        "evaluate",
        "--memory",
        "1",
        "--horizon",
        "2",
        "--theta",
        str(tmp_path / "theta.npy"),
        "--alpha",
        "2.5",
        "--json",
    )
    pr = load_example("uav-ground-robot")
    ev = evaluate(pr.product, pr.controller(1), theta, 2, alpha=2.5, engine="tree")
    assert out["objective"] == pytest.approx(ev.objective, abs=1e-15)


def test_optimize_writes_history_theta_and_plot(run_json, tmp_path):
    out = run_json(
        "optimize",
        "--horizon",
        "2",
        "--method",
        "fixed-step",
        "--iterations",
        "3",
        "--step",
        "0.5",
        "--json",
        "--out",
        str(tmp_path),
    )
    assert [h["evaluation"] for h in out["history"]] == [0, 1, 2, 3]
    assert set(out["history"][0]) >= {"evaluation", "entropy_bits", "success_probability", "objective"}
    with open(tmp_path / "history.csv") as f:
        rows = list(csv.DictReader(f))
    assert float(rows[-1]["objective"]) == pytest.approx(out["objective"], abs=1e-12)
    assert np.load(tmp_path / "theta.npy").shape == (57, 3)
    assert (tmp_path / "convergence.png").stat().st_size > 1000
    assert json.loads((tmp_path / "result.json").read_text())["iterations"] == 3


@pytest.mark.parametrize(
    "argv, message",
    [
        (["evaluate", "--model", "x.json", "--goals", "disjoint"], "--model cannot be combined"),
        (["evaluate", "--theta", "missing.npy"], "no such file 'missing.npy'"),
        (["evaluate", "--horizon", "12", "--engine", "tree", "--max-sequences", "1000"], "would visit about"),
        (["evaluate", "--horizon", "12", "--max-nodes", "1000"], "over the budget of 1,000"),
        (["evaluate", "--memory", "-1"], "memory length K"),
    ],
)
def test_errors_are_one_clear_line(capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_wrong_theta_shape_is_named(capsys, tmp_path):
    np.save(tmp_path / "t.npy", np.zeros((3, 3)))
    assert main(["evaluate", "--theta", str(tmp_path / "t.npy")]) == 2
    assert "has shape (3, 3); this controller needs (57, 3)" in capsys.readouterr().err


def test_python_dash_m_exact():
    done = subprocess.run(
        [sys.executable, "-m", "exact", "evaluate", "--horizon", "1", "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert json.loads(done.stdout)["sequences"] == 9  # 3 actions x 3 actions, o_0 = o_1 = n surely


def test_force_lifts_the_budget(capsys, run_json):
    assert main(["evaluate", "--horizon", "6", "--max-nodes", "10"]) == 2
    assert "--force" in capsys.readouterr().err
    out = run_json("evaluate", "--horizon", "6", "--max-nodes", "10", "--force", "--json")
    assert out["sequences"] == 38022  # the tree engine's count at T = 6 (benchmarks/exact_engine.py)


def test_memory_budget_on_the_command_line(capsys, run_json):
    # the refusal names the flag that lifts it, --force lifts it too, and every command that compiles a graph
    # passes it on (front used to ignore --force)
    assert main(["evaluate", "--horizon", "6", "--max-memory", "1KB"]) == 2
    err = capsys.readouterr().err
    assert "over the memory budget of 1 KB" in err and "--max-memory SIZE" in err
    out = run_json("evaluate", "--horizon", "6", "--max-memory", "1KB", "--force", "--json")
    assert out["sequences"] == 38022
    assert main(["front", "--horizon", "6", "--max-memory", "1KB", "--no-fixed-step", "--points", "2"]) == 2
    assert "over the memory budget of 1 KB" in capsys.readouterr().err
    assert main(["optimum", "--horizon", "6", "--max-memory", "1KB"]) == 2
    assert "over the memory budget of 1 KB" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["evaluate", "--max-memory", "8 parsecs"])
    assert "expected a size such as 8GB" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------------- bad input


@pytest.fixture
def junk(tmp_path):
    """Files that are not what an option expects."""
    import os

    (tmp_path / "afile").write_text("x")
    os.mkfifo(tmp_path / "fifo")
    (tmp_path / "string.json").write_text('"x"')
    (tmp_path / "dict.json").write_text('{"a": 1}')
    (tmp_path / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    np.save(tmp_path / "complex.npy", np.zeros((57, 3)) + 1j)
    np.save(tmp_path / "empty.npy", np.zeros(0))
    (tmp_path / "broken.npy").write_bytes(b"")
    return tmp_path


@pytest.mark.parametrize(
    "argv, message",
    [
        (["evaluate", "--out", "{d}/afile"], "--out: '{d}/afile' exists and is not a directory"),
        (
            ["evaluate", "--out", "{d}/afile/sub"],
            "--out: cannot create the directory '{d}/afile/sub' (Not a directory)",
        ),
        (
            ["export", "--format", "prism", "--what", "pomdp", "--out", "{d}"],
            "--out: '{d}' is a directory; give the file",
        ),
        (
            ["export", "--format", "drn", "--what", "pomdp", "--out", "{d}/afile/x.drn"],
            "--out: '{d}/afile' exists and is not a",
        ),
        (["reproduce", "--iterations", "1", "--out", "{d}/afile"], "--out: '{d}/afile' exists and is not a directory"),
        (["evaluate", "--model", "{d}/fifo"], "{d}/fifo: not a regular file"),
        (["evaluate", "--theta", "{d}/fifo"], "--theta: '{d}/fifo' is not a regular file"),
        (["evaluate", "--theta", "{d}/string.json"], "--theta: theta must be an array of numbers; got str 'x'"),
        (["evaluate", "--theta", "{d}/dict.json"], "--theta: theta must be an array of numbers; got dict"),
        (
            ["evaluate", "--theta", "{d}/deep.json"],
            "--theta: cannot read '{d}/deep.json' as .npy or a JSON nested list (nested too deeply)",
        ),
        (["evaluate", "--theta", "{d}/complex.npy"], "--theta: theta must be an array of numbers; it holds complex"),
        (["evaluate", "--theta", "{d}/empty.npy"], "has shape (0,); this controller needs (57, 3)"),
        (["evaluate", "--theta", "{d}/broken.npy"], "--theta: cannot read '{d}/broken.npy' as .npy"),
        (
            ["evaluate", "--horizon", "1000000"],
            "--horizon: horizon must be a whole number >= 0 for observe-last (at most 100,000); got 1000000",
        ),
        (["evaluate", "--alpha", "nan"], "--alpha: alpha must be a finite number; got nan"),
        # found by tools/fuzz.py: export reads the horizon without an engine, and unrolled 10^20 steps
        (
            [
                "export",
                "--format",
                "drn",
                "--what",
                "pomdp",
                "--unroll",
                "--horizon",
                "99999999999999999999",
                "--out",
                "{d}/x.drn",
            ],
            "--horizon: horizon must be a whole number >= 0 for observe-last (at most 100,000)",
        ),
        (
            ["optimize", "--method", "fixed-step", "--step", "inf", "--iterations", "1"],
            "--step: option step must be a finite number > 0; got inf",
        ),
        (
            ["optimize", "--method", "fixed-step", "--iterations", "-2"],
            "--iterations: option maxiter must be a whole number >= 0",
        ),
        (
            ["evaluate", "--exact", "--digits", "100000"],
            "--digits: digits must be a whole number >= 1 (at most 10,000)",
        ),
        (["evaluate", "--memory", "100"], "--memory: memory length K = 100 over 7 observations gives more than"),
        (["evaluate", "--task", "X " * 500 + "a"], "nests deeper than 100 levels"),
        (["dfa", " & ".join(f"G F p{i}" for i in range(10))], "its translation would take too long"),
    ],
)
def test_bad_input_is_one_line_and_exit_status_2(capsys, junk, argv, message):
    """Issue 14: each of these ended in a traceback (FileExistsError, NotADirectoryError, IsADirectoryError, EOFError,
    TypeError, RecursionError, ...) or hung (a FIFO, --digits 100000)."""
    argv = [a.format(d=junk) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("exact-perception: error: ") and message.format(d=junk) in err
    assert "Traceback" not in err


def test_an_internal_error_shows_its_traceback_and_asks_for_a_report(capsys, monkeypatch):
    from exact.cli import REPORT
    from exact.cli import evaluate as evaluate_command

    def broken(*args, **kwargs):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(evaluate_command, "evaluate", broken)
    assert main(["evaluate", "--horizon", "1"]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "ZeroDivisionError: a bug" in err and err.rstrip().endswith(REPORT)


def test_parallel_runs_write_byte_identical_json(tmp_path):
    """Issue 14: the same inputs give byte-identical JSON across processes run at once, each in its own temporary
    directory (and nothing is written outside --out)."""
    import os

    commands = [
        ["evaluate", "--horizon", "3", "--json", "--out", "out"],  # and optimize without --out (no plot)
        [
            "optimize",
            "--horizon",
            "2",
            "--method",
            "fixed-step",
            "--iterations",
            "2",
            "--gradient",
            "sampled",
            "--samples",
            "50",
            "--seed",
            "7",
            "--json",
            "--no-progress",
        ],
    ]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    runs = []  # every process at once: three of each command
    for c, command in enumerate(commands):
        for k in range(3):
            folder = tmp_path / f"run-{c}-{k}"
            folder.mkdir()
            runs.append(
                (
                    c,
                    folder,
                    subprocess.Popen(
                        [sys.executable, "-m", "exact", *command],
                        cwd=folder,
                        env=env,
                        stdout=subprocess.PIPE,
                        stderr=subprocess.PIPE,
                    ),
                )
            )
    outputs: dict[int, list] = {c: [] for c in range(len(commands))}
    for c, folder, process in runs:
        stdout, stderr = process.communicate(timeout=300)
        assert process.returncode == 0, stderr.decode()
        written = sorted(folder.iterdir())
        assert [p.name for p in written] == (["out"] if "--out" in commands[c] else [])  # nothing outside --out
        outputs[c].append((stdout, b"".join(p.read_bytes() for p in sorted(folder.glob("out/*.json")))))
    for outs in outputs.values():
        assert outs[0][0].startswith(b"{") and all(out == outs[0] for out in outs)
