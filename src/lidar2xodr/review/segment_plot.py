"""The paper's Fig. 4 for one segment: lane generation and the reference line (paper III-G).

Top view in the segment frame: marking points (blue), estimated marking centres (orange),
direction vectors (shades of green), stripes coloured by class with their border index,
the reference line (purple) and, faint, a sample of the ground returns.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from lidar2xodr.extraction import ExtractionTrace, run_extraction
from lidar2xodr.model import SegmentResult

log = logging.getLogger(__name__)

CLASS_COLOURS = {"solid": "#d62728", "dashed": "#1f77b4", "unknown": "#7f7f7f"}
_ARROW_M = 3.0
#: The PNG "Title" entry of every segment plot (the report tells its figures apart by it).
PLOT_TITLE = "lidar2xodr segment-plot {segment_id}"


def plot_segment(
    *, trace: ExtractionTrace, result: SegmentResult, out_path: Path, title: str = ""
) -> Path:
    """Write the figure to ``out_path`` (format from its suffix) and return the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(14, 6), dpi=120)
    ground = trace.ground_points_m
    ax.scatter(ground[:, 0], ground[:, 1], s=0.2, c="#dddddd", zorder=1, label="ground")
    pts = trace.marking_points_m
    ax.scatter(pts[:, 0], pts[:, 1], s=1.0, c="#4c72b0", zorder=2, label="marking points")
    if trace.markings:
        centres = np.array([m.centre_m for m in trace.markings])
        dirs = np.array([m.direction for m in trace.markings])
        shade = np.linspace(0.3, 0.9, centres.shape[0])
        ax.quiver(
            centres[:, 0],
            centres[:, 1],
            dirs[:, 0] * _ARROW_M,
            dirs[:, 1] * _ARROW_M,
            color=plt.cm.Greens(shade),
            angles="xy",
            scale_units="xy",
            scale=1.0,
            width=0.002,
            zorder=4,
        )
        ax.scatter(centres[:, 0], centres[:, 1], s=12, c="#ff7f0e", zorder=5, label="centres")
    for kind, colour in CLASS_COLOURS.items():
        ax.plot([], [], color=colour, lw=2, label=f"stripe: {kind}")
    for stripe in result.stripes:
        c = stripe.centres_m
        ax.plot(c[:, 0], c[:, 1], color=CLASS_COLOURS[stripe.kind], lw=1.5, zorder=3)
        label = "-" if stripe.border_index is None else str(stripe.border_index)
        ax.annotate(
            label, (float(c[0, 0]), float(c[0, 1])), fontsize=8, color=CLASS_COLOURS[stripe.kind]
        )
    reference = trace.reference_m
    ax.plot(reference[:, 0], reference[:, 1], color="#9467bd", lw=2, zorder=6, label="reference")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m, segment frame)")
    ax.set_ylabel("y (m)")
    q = result.quality
    ax.set_title(
        title
        or f"segment {result.segment_id}: {q.get('stripes')} stripes, "
        f"threshold {q.get('threshold_used')}, residual {float(q.get('residual_m', 0.0)):.3f} m"
        + (" (ambiguous)" if int(q.get("ambiguous", 0)) else "")
    )
    ax.legend(loc="upper left", fontsize=7, markerscale=4)
    fig.tight_layout()
    out_path.parent.mkdir(parents=True, exist_ok=True)
    metadata = {"Title": PLOT_TITLE.format(segment_id=result.segment_id)}
    fig.savefig(out_path, metadata=metadata if out_path.suffix.lower() == ".png" else None)
    plt.close(fig)
    return out_path


def plot_workspace_segment(workspace: Path, segment_id: str, *, out_path: Path) -> Path:
    """Rerun the extraction of one workspace segment (for the trace) and plot it.

    The stripes and border indices drawn are those of the stored result when there is one
    (it may come from a rerun with neighbours), otherwise those of this run.
    """
    from lidar2xodr.segmentation.workspace import Workspace

    ws = Workspace.open(workspace)
    config = ws.config
    data = ws.read_segment_data(segment_id)
    result, trace = run_extraction(data, profile=config.profile, params=config.extraction)
    stored = ws.read_result(segment_id)
    return plot_segment(trace=trace, result=stored or result, out_path=out_path)
