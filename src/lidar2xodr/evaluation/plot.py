"""Both maps over each other, our reference lines coloured by their error (paper IV)."""

from __future__ import annotations

from pathlib import Path

from lidar2xodr.evaluation.metrics import EvaluationSamples


def plot_evaluation(
    samples: EvaluationSamples, out: Path, *, title: str = "", vmax_m: float = 1.0
) -> None:
    """Write a PNG: reference lines grey, our samples coloured by distance (m, common frame)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 8), dpi=120)
    try:
        for line in samples.reference_lines:
            ax.plot(line[:, 0], line[:, 1], color="0.6", linewidth=3, zorder=1)
        unmatched = ~samples.matched
        ax.scatter(
            samples.candidate_xy[unmatched, 0],
            samples.candidate_xy[unmatched, 1],
            s=2,
            color="black",
            label="not matched",
            zorder=2,
        )
        points = ax.scatter(
            samples.candidate_xy[samples.matched, 0],
            samples.candidate_xy[samples.matched, 1],
            c=samples.distance_m[samples.matched],
            s=3,
            cmap="viridis",
            vmin=0.0,
            vmax=vmax_m,
            zorder=3,
        )
        fig.colorbar(points, ax=ax, label="distance to reference (m)", shrink=0.8)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x east (m)")
        ax.set_ylabel("y north (m)")
        ax.set_title(title or "reference (grey) and map (coloured by error)")
        if unmatched.any():
            ax.legend(loc="best")
        fig.savefig(out, bbox_inches="tight")
    finally:
        plt.close(fig)
