"""``exact-perception import`` and ``--prism`` / ``--pomdp`` on the other commands: the JSON file it writes gives
the numbers of the direct import, which equal Storm's (tests/io/test_storm_import.py) and the hand-derived ones
(tests/io/test_cassandra.py); errors name the culprit."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import pytest

from exact.cli import main
from exact.io.model_file import read_model
from exact.testing.models import GUESS_POMDP
from exact.testing.storm import MAZE, storm_value, uniform_choice


def test_import_prism_writes_a_model_file_with_storm_numbers(tmp_path: Path, capsys, run_json) -> None:
    out = tmp_path / "maze.json"
    assert (
        main(
            [
                "import",
                MAZE,
                "--task",
                "F goal",
                "--label",
                "west=s=0|s=5|s=8|s=11",
                "--secret",
                "X west",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    printed = capsys.readouterr()
    assert "wrote" in printed.out and "20 states" in printed.out and "initial observation o=0" in printed.out
    assert "warning: " in printed.err and "reward model" in printed.err
    spec = read_model(out)
    assert spec.convention.value == "transition-last" and spec.initial_observation == "o=0"
    assert dict(spec.model.available)["o=7"] == ("done",)
    from_file = run_json("evaluate", "--model", out, "--horizon", 5, "--memory", 1, "--json")
    direct = run_json(
        "evaluate",
        "--prism",
        MAZE,
        "--task",
        "F goal",
        "--label",
        "west=s=0|s=5|s=8|s=11",
        "--secret",
        "X west",
        "--horizon",
        5,
        "--memory",
        1,
        "--json",
    )
    assert from_file["success_probability"] == pytest.approx(direct["success_probability"], abs=1e-15)
    assert from_file["entropy_bits"] == pytest.approx(direct["entropy_bits"], abs=1e-12)
    assert direct["success_probability"] == pytest.approx(storm_value(MAZE, 5, uniform_choice, exact=False), abs=1e-12)
    assert 0 < direct["entropy_bits"] < 1
    exact = run_json("evaluate", "--model", out, "--horizon", 5, "--memory", 1, "--exact", "--json")
    assert Fraction(exact["success_probability_exact"]) == storm_value(MAZE, 5, uniform_choice, exact=True)


def test_import_pomdp_and_evaluate_pomdp_agree(tmp_path: Path, capsys, run_json) -> None:
    source = tmp_path / "guess.pomdp"
    source.write_text(GUESS_POMDP + "R: * : * : win : * 1\n")
    out = tmp_path / "guess.json"
    argv = ["--task", "F won", "--secret", "left", "--label", "won=win", "--label", "left=Left"]
    assert main(["import", str(source), *argv, "--out", str(out)]) == 0
    assert "warning: " in (err := capsys.readouterr().err) and "1 R: line(s) parsed and not used" in err
    a = run_json("evaluate", "--model", out, "--horizon", 1, "--memory", 1, "--json")
    b = run_json("evaluate", "--pomdp", source, *argv, "--horizon", 1, "--memory", 1, "--json")
    assert a["success_probability"] == pytest.approx(1 / 3, abs=1e-15) == b["success_probability"]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["evaluate", "--prism", MAZE], "--prism needs --task"),
        (
            ["evaluate", "--prism", MAZE, "--model", "x.json", "--task", "F goal"],
            "give one of --model, --prism, --pomdp",
        ),
        (["evaluate", "--example", "uav-ground-robot", "--constants", "N=3"], "--constants and --label go with"),
        (["import", "model.txt", "--task", "true", "--out", "x.json"], "unknown kind of model file"),
        (["import", "missing.prism", "--task", "true", "--out", "x.json"], "no such file 'missing.prism'"),
        (
            ["evaluate", "--prism", str(Path(MAZE).parent / "maze_2_par.prism"), "--task", "F goal"],
            "undefined constant i: give it a value (constants={'i': ...}) (on the command line: --constants i=...)",
        ),
    ],
)
def test_import_errors_name_the_culprit(argv, message, capsys) -> None:
    assert main(argv) == 2
    assert message in capsys.readouterr().err
