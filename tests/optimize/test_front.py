"""The exact H-P front (exact.optimize.front) and its command (exact-perception front).

Expected numbers: every point re-evaluated by the tree engine at its theta; dominance checked pairwise by brute
force; the anchors against the optimizers run on their own.
"""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from exact import evaluate
from exact.cli import main
from exact.examples import load_example
from exact.optimize.constrained import maximize_success, minimize_entropy
from exact.optimize.front import FrontPoint, non_dominated, trace_front


@pytest.fixture(scope="module")
def traced():
    pr = load_example("uav-ground-robot", goals="overlapping", semantics="paper")
    c = pr.controller()
    return pr, c, trace_front(pr.product, c, 3, points=6)


def test_front_is_monotone_non_dominated_and_exact(traced):
    pr, c, front = traced
    points = front.points
    assert len(points) >= 2
    for a, b in zip(points, points[1:], strict=False):  # along the front, P up and H up
        assert b.success_probability > a.success_probability and b.entropy_bits >= a.entropy_bits - 1e-12
    for a in points:  # no candidate dominates a front point
        for b in front.candidates:
            assert not (b.entropy_bits < a.entropy_bits - 1e-9 and b.success_probability > a.success_probability + 1e-9)
        ev = evaluate(pr.product, c, a.theta, 3, engine="tree")
        assert (a.entropy_bits, a.success_probability) == pytest.approx(
            (ev.entropy_bits, ev.success_probability), abs=1e-12
        )
    # the ends: the least H found and the largest P found by the optimizers on their own
    least = minimize_entropy(pr.product, c, 3)
    most = maximize_success(pr.product, c, 3)
    assert points[0].entropy_bits <= least.entropy + 1e-9
    assert points[-1].success_probability >= most.success_probability - 1e-9


def test_non_dominated_by_hand():
    def p(h, w):
        return FrontPoint(0.0, h, h, w, np.zeros(1), True)

    pts = [p(0.5, 0.3), p(0.6, 0.2), p(0.7, 0.8), p(0.7, 0.8), p(0.9, 0.9), p(0.8, 0.5)]
    kept = non_dominated(pts)
    # (0.6, 0.2) is dominated by (0.5, 0.3); (0.8, 0.5) by (0.7, 0.8); the duplicate keeps its first copy
    assert [(k.entropy_bits, k.success_probability) for k in kept] == [(0.5, 0.3), (0.7, 0.8), (0.9, 0.9)]


def test_alpha_sweep_points_lie_on_or_above_the_constrained_front(traced):
    """Each alpha-sweep point is feasible for the constrained form at its own P, so the constrained front, at the
    next front point of at least that P, has H no larger (up to the local solvers: 1e-6)."""
    pr, c, front = traced
    sweep = trace_front(pr.product, c, 3, mode="alpha", alphas=[0.0, 1.0, 3.0])
    for s in sweep.points:
        above = [p for p in front.points if p.success_probability >= s.success_probability - 1e-9]
        if above:
            assert (
                min(p.entropy_bits for p in above) <= s.entropy_bits + 1e-6
                or above[0].success_probability > s.success_probability + 1e-6
            )


def test_cli_front_writes_table_files_and_plot(capsys, tmp_path):
    argv = [
        "front",
        "--horizon",
        "3",
        "--points",
        "4",
        "--sweep-alphas",
        "0,2",
        "--no-fixed-step",
        "--json",
        "--out",
        str(tmp_path),
    ]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    points = out["front"]["points"]
    with open(tmp_path / "front.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(points) >= 2
    pr = load_example("uav-ground-robot")
    c = pr.controller()
    for row in rows:
        ev = evaluate(pr.product, c, np.load(tmp_path / row["theta"]), 3, engine="tree")
        assert float(row["entropy_bits"]) == pytest.approx(ev.entropy_bits, abs=1e-12)
        assert float(row["objective"]) == pytest.approx(ev.entropy_bits - ev.success_probability, abs=1e-12)
    assert (tmp_path / "front.png").stat().st_size > 1000
    assert out["published"] == {"entropy_bits": 0.127, "success_probability": 0.468}
    assert main(["front", "--horizon", "3", "--alphas", "1,x"]) == 2
    assert "--alphas must be comma-separated numbers" in capsys.readouterr().err
