"""Map evaluation (paper IV): accuracy against a reference (the paper's 1 m protocol and
over all points), a CARLA-style drivability check, our link and continuity checks, the ASAM
OpenDRIVE checker, plots."""

from lidar2xodr.evaluation.checks import check_continuity, check_links
from lidar2xodr.evaluation.drivability import Drivability, DrivabilityProblem, check_drivability
from lidar2xodr.evaluation.metrics import (
    Evaluation,
    evaluate_many,
    evaluate_maps,
    evaluation_samples,
    pool_evaluations,
)

__all__ = [
    "Drivability",
    "DrivabilityProblem",
    "Evaluation",
    "check_continuity",
    "check_drivability",
    "check_links",
    "evaluate_many",
    "evaluate_maps",
    "evaluation_samples",
    "pool_evaluations",
]
