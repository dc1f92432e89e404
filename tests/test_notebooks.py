"""notebooks/paper_reproduction.ipynb executes top to bottom, and the numbers it computes hold.

Expected numbers: the paper's published figures (Section V); 8/27 (derived by hand in tests/examples/test_examples.py);
linearity in the prior; at theta = 0 the authors' spurious term -c_m pi(.|m) is constant within each row (pi is
uniform), by hand.
"""

from __future__ import annotations

import json
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "paper_reproduction.ipynb"


@pytest.fixture(scope="module")
def summary():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    NotebookClient(
        nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOK.parent)}}
    ).execute()
    last = nb.cells[-1]
    text = "".join(o.get("text", "") for o in last.outputs if o.get("name") == "stdout")
    figures = sum(
        1 for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if "image/png" in o.get("data", {})
    )
    data = json.loads(text)
    data["figures"] = figures
    return data


def test_the_notebook_draws_its_figures(summary):
    assert summary["figures"] == 3  # the six-panel convergence figure, the bias heat maps, the four fronts
    assert summary["iterations"] == 1000


def test_uniform_values(summary):
    assert summary["uniform_authors-code"]["success_probability"] == pytest.approx(8 / 27, abs=1e-15)
    assert summary["uniform_paper"]["secret_probability"] == pytest.approx(0.5, abs=1e-14)


def test_biased_runs_land_on_the_published_figures(summary):
    paper = {"overlapping": (0.127, 0.468), "disjoint": (0.056, 0.501)}
    for run in summary["runs"]:
        if run["gradient"] == "biased":
            h, p = paper[run["setting"]]
            assert run["entropy_bits"] == pytest.approx(h, abs=0.01)
            assert run["success_probability"] == pytest.approx(p, abs=0.01)
    by = {(r["setting"], r["semantics"], r["gradient"]): r for r in summary["runs"]}
    for setting in ("overlapping", "disjoint"):
        assert by[(setting, "authors-code", "true")]["objective"] < by[(setting, "authors-code", "biased")]["objective"]


def test_priors_and_bias(summary):
    assert summary["max_linearity_gap"] < 1e-14
    assert summary["paper_single_prior_consistency"]["consistent"] is False
    assert summary["bias_rows"] and all(len(m) == 2 for m in summary["bias_rows"])  # final memories (o_3, o_4)
    assert summary["bias_spread_at_zero"] < 1e-15
    assert summary["bias_spread_at_final"] > 1e-4
    assert summary["bias_rows_outside_final_memories"] < 1e-15


def test_fronts_of_the_four_settings(summary):
    """Each front is monotone (P up, H up) and its verdict on the published point follows from its points."""
    assert set(summary["fronts"]) == {
        f"{g}/{s}" for g in ("overlapping", "disjoint") for s in ("paper", "authors-code")
    }
    for key, front in summary["fronts"].items():
        points = front["points"]
        assert len(points) >= 2
        for (h0, p0), (h1, p1) in zip(points, points[1:], strict=False):
            assert p1 > p0 and h1 >= h0 - 1e-12
        published = {"overlapping": (0.127, 0.468), "disjoint": (0.056, 0.501)}[key.split("/")[0]]
        above = [h for h, p in points if p >= published[1] - 1e-12]
        assert front["published_inside"] == (bool(above) and min(above) <= published[0] + 1e-12)
