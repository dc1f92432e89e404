"""``exact-perception export`` and ``exact-perception crosscheck`` end to end: files Storm builds, JSON equal to the
library's, exit status 1 on a disagreement, clear errors (status 2).

Where each expected number comes from: Storm builds the written files (DTMC state counts against the reachability
oracle exact.testing.oracles.reachable_layer_sizes); the library call (model_export.crosscheck) for the JSON; the
hand-derived value 7/9 of the thirds model file (exact.testing.models.thirds_file, derived in test_export_chain).
"""

from __future__ import annotations

import dataclasses
import importlib
import json

import numpy as np
import pytest

from exact import evaluate
from exact.cli import main
from exact.examples import load_example
from exact.testing.models import thirds_file
from exact.testing.oracles import reachable_layer_sizes
from model_export import build_model, crosscheck


@pytest.mark.parametrize("what", ["dtmc", "pomdp"])
@pytest.mark.parametrize("model_format", ["prism", "drn"])
def test_export_writes_files_storm_builds(run_json, tmp_path, what, model_format):
    """T = 3, paper semantics, theta = 0: exact rationals; the DTMC has the oracle's number of states."""
    out = tmp_path / f"model.{model_format}"
    info = run_json("export", "--format", model_format, "--what", what, "--horizon", "3", "--json", "--out", str(out))
    assert info["exact"] and info["exact_skipped"] is None and info["file"] == str(out)
    text = out.read_text()
    assert "/" in text.split("@model")[-1]  # fractions such as 1/6 in the probabilities
    model = build_model(text, model_format, exact=True, pomdp=what == "pomdp")
    assert model.n_states == info["states"]
    if what == "dtmc":
        problem = load_example("uav-ground-robot")
        assert info["states"] == sum(
            reachable_layer_sizes(problem.product, problem.controller(), 3, problem.convention)
        )


def test_export_unrolled_pomdp_and_a_random_theta(run_json, tmp_path):
    info = run_json(
        "export",
        "--format",
        "prism",
        "--what",
        "pomdp",
        "--unroll",
        "--horizon",
        "2",
        "--json",
        "--out",
        str(tmp_path / "p.prism"),
    )
    assert 'label "read" = t=2;' in (tmp_path / "p.prism").read_text()
    assert build_model((tmp_path / "p.prism").read_text(), "prism", exact=True, pomdp=True).n_states == info["states"]
    np.save(tmp_path / "theta.npy", np.random.default_rng(0).normal(size=(57, 3)))
    info = run_json(
        "export",
        "--format",
        "drn",
        "--what",
        "dtmc",
        "--horizon",
        "2",
        "--theta",
        str(tmp_path / "theta.npy"),
        "--json",
        "--out",
        str(tmp_path / "d.drn"),
    )
    assert not info["exact"] and "theta row 0" in info["exact_skipped"]
    assert "@value_type: double" in (tmp_path / "d.drn").read_text()


def test_export_model_file_with_fractions(run_json, tmp_path):
    """The thirds file keeps its 1/3 exactly; Storm's exact value of the exported chain is 7/9 (by hand)."""
    (tmp_path / "thirds.json").write_text(json.dumps({**thirds_file(), "defaults": {"horizon": 2, "memory": 0}}))
    run_json(
        "export",
        "--model",
        str(tmp_path / "thirds.json"),
        "--format",
        "drn",
        "--what",
        "dtmc",
        "--json",
        "--out",
        str(tmp_path / "t.drn"),
    )
    text = (tmp_path / "t.drn").read_text()
    assert " : 1/3" in text
    model = build_model(text, "drn", exact=True)
    assert str(model.check('P=? [F<=3 ("read" & "final")]')) == "7/9"


def test_crosscheck_json_equals_the_library(run_json):
    out = run_json("crosscheck", "--semantics", "authors-code", "--horizon", "4", "--engine", "tree", "--json")
    problem = load_example("uav-ground-robot", semantics="authors-code")
    library = crosscheck(problem.product, problem.controller(), None, 4)
    assert out["agrees"] and out["exact"] and out == {**out, **json.loads(json.dumps(library.to_dict()))}
    assert {c["judge_source"] for c in out["comparisons"]} >= {
        'Storm exact PRISM P=? [F<=4 ("read" & "final")]',
        "Storm belief unfolding Pmax",
    }
    assert out["bounds"]["belief_complete"] and out["bounds"]["fully_observable"] >= out["success_probability"]


def test_crosscheck_exits_1_on_a_disagreement(capsys, monkeypatch):
    def shifted(*args, **kwargs):
        ev = evaluate(*args, **{k: v for k, v in kwargs.items() if k in ("convention", "max_sequences")}, engine="tree")
        return dataclasses.replace(ev, secret_probability=ev.secret_probability + 1e-6)

    monkeypatch.setattr(importlib.import_module("model_export.checks"), "evaluate", shifted)
    assert main(["crosscheck", "--horizon", "2", "--no-bounds", "--format", "drn"]) == 1
    table = capsys.readouterr().out
    assert "DISAGREES" in table and "comparisons DISAGREE" in table and "P(Z_T=1)" in table


def test_clear_errors(capsys, tmp_path):
    np.save(tmp_path / "theta.npy", np.random.default_rng(0).normal(size=(57, 3)))
    assert main(["crosscheck", "--horizon", "2", "--arithmetic", "exact", "--theta", str(tmp_path / "theta.npy")]) == 2
    assert "theta row 0 (memory ()) is not constant" in capsys.readouterr().err
    almost = {
        **thirds_file(),
        "transitions": {
            "go": {
                **thirds_file()["transitions"]["go"],
                "s0": {"s0": "0.3333333333", "s1": "0.3333333333", "s2": "0.3333333333"},
            }
        },
    }
    (tmp_path / "almost.json").write_text(json.dumps(almost))
    assert (
        main(
            [
                "export",
                "--model",
                str(tmp_path / "almost.json"),
                "--format",
                "prism",
                "--what",
                "pomdp",
                "--arithmetic",
                "exact",
                "--out",
                str(tmp_path / "x.prism"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "transition row P(.|s='s0', a='go') sums to 9999999999/10000000000, not exactly 1" in err
    assert not (tmp_path / "x.prism").exists()
