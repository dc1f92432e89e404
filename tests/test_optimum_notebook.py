"""notebooks/optimum.ipynb executes top to bottom, and the numbers it computes hold.

Expected numbers: 363/400 and 33/50 (max P over all controllers: the rational DP, equal to Storm's completed belief
unfolding in tests/optimize/test_optimum.py), 3873/4000 and 363/400 (Storm's exact MDP Pmax, docs/storm.md); every
last-K value at or above the optimum (the DP is a lower bound of every controller, tested against brute force); the
paper's published H out of reach under paper semantics (tests/optimize/test_optimum.py).
"""

from __future__ import annotations

import json
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

from exact.paper.reproduction import PAPER_FIGURES

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "optimum.ipynb"


@pytest.fixture(scope="module")
def executed():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOK.parent)}}
    ).execute()
    text = "".join(o.get("text", "") for o in nb.cells[-1].outputs if o.get("name") == "stdout")
    figures = sum(
        1 for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if "image/png" in o.get("data", {})
    )
    return json.loads(text), figures


def test_the_notebook_draws_the_policy(executed):
    summary, figures = executed
    assert figures == 1
    assert summary["reached_by_t"][0] == 1 and len(summary["first_actions"]) == 1


@pytest.mark.parametrize("goals", ["overlapping", "disjoint"])
def test_optima_bounds_and_gaps(executed, goals):
    summary, _ = executed
    for semantics, success, mdp in (("paper", "363/400", "3873/4000"), ("authors-code", "33/50", "363/400")):
        row = summary[f"{goals}/{semantics}"]
        assert (row["max_success"], row["fully_observable"]) == (success, mdp)
        assert all(value >= row["optimum"] - 1e-9 for value in row["last_k"])
        assert row["last_k"][3] == pytest.approx(row["optimum"], abs=1e-8)  # K = 3 reaches it (docs/optimum.md)
        published = PAPER_FIGURES[goals]["entropy_bits"]
        assert (row["published_entropy_bound"] > published) is (semantics == "paper")
