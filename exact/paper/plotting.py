"""Convergence plots, shared by the CLI and the notebooks (matplotlib, non-interactive backend)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ..optimize.front import Front


def _pyplot() -> ModuleType:
    """matplotlib.pyplot on the non-interactive Agg backend (imported on first use: the package does not need it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as a PNG at 110 dpi to ``path``, close it, and return the path."""
    path = Path(path)
    fig.savefig(path, dpi=110)
    _pyplot().close(fig)
    return path


def iteration_rows(history: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """The rows of an optimisation history that are the method's iterates (``kind == "iteration"``; a history
    without kinds, such as the fixed step's, is all iterates), in order: line-search trials left out."""
    return [h for h in history if h.get("kind", "iteration") == "iteration"]


def best_so_far(values: Sequence[float]) -> list[float]:
    """The running minimum of ``values``."""
    out: list[float] = []
    for v in values:
        out.append(v if not out or v < out[-1] else out[-1])
    return out


def plot_history(
    history: Sequence[Mapping[str, Any]],
    path: str | Path,
    *,
    title: str = "",
    reference: Mapping[str, float] | None = None,
    overlay: tuple[Sequence[Mapping[str, Any]], str] | None = None,
    best_objective: bool = True,
) -> Path:
    """Write a PNG with H(Z_T|Y) (bits), P(W_T=1) and the best objective so far (or, with ``best_objective=False``,
    each iterate's objective, as the paper's curves show it) against the iteration.

    One point per iteration of the optimizer (:func:`iteration_rows`: the accepted iterates, the start as
    iteration 0; line-search trials are left out, so the curves show no spikes that are not steps). ``reference``
    may give a value per key (``entropy_bits``, ``success_probability``, ``objective``) drawn as a dashed line, e.g.
    the paper's reported figure; ``overlay`` = (history, label) draws a second, thinner trajectory under the first,
    e.g. a sampled run's estimates under the exact values.
    """
    plt = _pyplot()
    keys = [
        ("entropy_bits", "H(Z_T | Y) [bits]"),
        ("success_probability", "P(W_T = 1)"),
        ("objective", "objective, best so far" if best_objective else "objective"),
    ]
    rows = iteration_rows(history)
    it = [h["iteration"] if "iteration" in h else h["evaluation"] for h in rows]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4), constrained_layout=True)
    for ax, (key, label) in zip(axes, keys, strict=True):
        if overlay is not None:
            other, other_label = overlay
            other_rows = iteration_rows(other)
            ax.plot(
                [h.get("iteration", h["evaluation"]) for h in other_rows],
                [h[key] for h in other_rows],
                lw=0.6,
                alpha=0.6,
                color="tab:orange",
                label=other_label,
            )
        values = [h[key] for h in rows]
        ax.plot(
            it,
            best_so_far(values) if key == "objective" and best_objective else values,
            lw=1.5,
            color="tab:blue",
            label="exact" if overlay else None,
        )
        if reference and key in reference:
            ax.axhline(reference[key], ls="--", color="gray", lw=1, label="paper")
        if (reference and key in reference) or overlay is not None:
            ax.legend(loc="best", fontsize=8)
        ax.set_xlabel("iteration (line-search trials not shown)")
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=11)
    return _save(fig, path)


def plot_front(
    front: Front,
    path: str | Path,
    *,
    sweep: Front | None = None,
    fixed_step: Mapping[str, float] | Sequence[Mapping[str, float]] | None = None,
    published: Mapping[str, float] | None = None,
    title: str = "",
) -> Path:
    """The H-P front (:class:`exact.optimize.front.Front`): its points joined by increasing P, the points of an
    alpha sweep (another Front) as circles, the fixed-step end point(s) (dicts with ``entropy_bits`` and
    ``success_probability``) as crosses, and a published figure as a star."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.6, 4.2), constrained_layout=True)
    ax.plot(
        [p.success_probability for p in front.points],
        [p.entropy_bits for p in front.points],
        "-o",
        ms=3.5,
        color="tab:blue",
        label=f"front ({front.mode})",
    )
    if sweep is not None:
        ax.plot(
            [p.success_probability for p in sweep.points],
            [p.entropy_bits for p in sweep.points],
            "o",
            mfc="none",
            ms=8,
            color="tab:orange",
            label="alpha sweep",
        )
    for i, point in enumerate([fixed_step] if isinstance(fixed_step, Mapping) else fixed_step or []):
        ax.plot(
            point["success_probability"],
            point["entropy_bits"],
            "x",
            ms=9,
            color="tab:red",
            label="fixed step (eq. 3)" if i == 0 else None,
        )
    if published:
        ax.plot(
            published["success_probability"],
            published["entropy_bits"],
            "*",
            ms=12,
            color="gray",
            label="paper (published)",
        )
    ax.set_xlabel("P(W_T = 1)")
    ax.set_ylabel("H(Z_T | Y) [bits]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    if title:
        ax.set_title(title, fontsize=10)
    return _save(fig, path)
