"""Map evaluation (paper IV): accuracy against a reference, our link and continuity checks,
the ASAM OpenDRIVE checker, plots."""

from lidar2xodr.evaluation.checks import check_continuity, check_links
from lidar2xodr.evaluation.metrics import (
    Evaluation,
    evaluate_many,
    evaluate_maps,
    evaluation_samples,
    pool_evaluations,
)

__all__ = [
    "Evaluation",
    "check_continuity",
    "check_links",
    "evaluate_many",
    "evaluate_maps",
    "evaluation_samples",
    "pool_evaluations",
]
