"""The ramp path from an OSM link way (paper III-H, export/ramps.py): it leaves the branch
pose tangentially, is continuous in position, heading and curvature, and follows the ramp
the link way was traced from; an entry is the same fit driven backwards."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest

from lidar2xodr.config import ExportConfig
from lidar2xodr.export.ramps import (
    BranchPose,
    RampFitSettings,
    fit_ramp_path,
    reverse_plan,
    split_plan,
)
from lidar2xodr.geometry import sample_geometry, sample_plan_view
from lidar2xodr.model.opendrive import Arc, Line, PlanGeometry, Spiral

_DEFAULTS = ExportConfig()
#: the shipped fit, for OSM nodes traced 2 m off (the configured sigma where not measured)
SETTINGS = RampFitSettings(
    knot_spacing_m=_DEFAULTS.ramp_knot_spacing_m,
    node_sigma_m=_DEFAULTS.ramp_osm_sigma_m,
    curvature_change_sigma_per_m=_DEFAULTS.ramp_curvature_change_sigma_per_m,
)
BRANCH = BranchPose(120.0, -40.0, 0.3, 0.0)


def _true_exit(branch: BranchPose, radius_m: float = 350.0) -> tuple[PlanGeometry, ...]:
    """As the simulator lays out an exit: a 90 m spiral to 1/R, then a 90 m arc (right)."""
    spiral = Spiral(0.0, branch.x_m, branch.y_m, branch.hdg_rad, 90.0, 0.0, -1.0 / radius_m)
    x, y, h = (float(v) for v in sample_geometry(spiral, np.array(90.0)))
    return spiral, Arc(90.0, x, y, h, 90.0, -1.0 / radius_m)


def _xy(plan: tuple[PlanGeometry, ...], step_m: float = 0.5) -> np.ndarray:
    length = sum(g.length_m for g in plan)
    x, y, _ = sample_plan_view(plan, np.arange(0.0, length + 1e-9, step_m))
    return np.stack([x, y], axis=1)


def _distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of every point of ``a`` to the dense polyline ``b`` (nearest vertex)."""
    return np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=2)).min(axis=1)


def _nodes(plan: tuple[PlanGeometry, ...], rng: np.random.Generator, noise_m: float) -> np.ndarray:
    """Link way nodes 35-60 m apart along ``plan`` (the last at its end), with noise."""
    length = sum(g.length_m for g in plan)
    s = [float(rng.uniform(35.0, 60.0))]
    while s[-1] + 60.0 < length:
        s.append(s[-1] + float(rng.uniform(35.0, 60.0)))
    x, y, _ = sample_plan_view(plan, np.array([*s, length]))
    return np.stack([x, y], axis=1) + rng.normal(0.0, noise_m / math.sqrt(2), (len(s) + 1, 2))


def _check_continuous(plan: tuple[PlanGeometry, ...]) -> None:
    for a, b in itertools.pairwise(plan):
        x, y, h = (float(v) for v in sample_geometry(a, np.array(a.length_m)))
        assert math.hypot(b.x_m - x, b.y_m - y) < 1e-9
        assert abs(math.remainder(b.hdg_rad - h, 2 * math.pi)) < 1e-12
        assert b.s_m == pytest.approx(a.s_m + a.length_m, abs=1e-9)


def test_exit_leaves_the_branch_tangentially_and_follows_exact_nodes() -> None:
    truth = _true_exit(BRANCH)
    nodes = _nodes(truth, np.random.default_rng(1), noise_m=0.0)
    plan = fit_ramp_path(BRANCH, nodes, at_start=True, settings=SETTINGS)
    first = plan[0]
    assert (first.x_m, first.y_m, first.hdg_rad) == (BRANCH.x_m, BRANCH.y_m, BRANCH.hdg_rad)
    assert isinstance(first, Spiral | Line)
    if isinstance(first, Spiral):
        assert first.curv_start_per_m == BRANCH.curvature_per_m  # G2 at the branch
    _check_continuous(plan)
    assert _distance(_xy(plan), _xy(truth, 0.1)).max() < 0.25
    assert sum(g.length_m for g in plan) == pytest.approx(180.0, abs=1.0)


def test_exit_through_noisy_nodes_stays_near_the_ramp_over_many_seeds() -> None:
    """OSM nodes traced 2 m off (RMS) the ramp: the path is pinned at the branch, so its
    start is right; beyond it the error is that of a few noisy nodes, averaged."""
    truth = _true_exit(BRANCH)
    dense_truth = _xy(truth, 0.1)
    worst, first_30m = [], []
    for seed in range(30):
        nodes = _nodes(truth, np.random.default_rng(seed), noise_m=2.0)
        plan = fit_ramp_path(BRANCH, nodes, at_start=True, settings=SETTINGS)
        d = _distance(_xy(plan), dense_truth)
        worst.append(d.max())
        first_30m.append(d[:60].max())
        noise = _distance(nodes, dense_truth)
        assert d.max() < max(2.5, 1.5 * noise.max())
    assert np.median(first_30m) < 0.3
    assert np.median(worst) < 1.5


def test_exit_through_well_drawn_nodes_stays_within_half_a_metre_on_every_seed() -> None:
    """OSM nodes traced 0.25 m off (RMS), the node sigma the export measures on such a map
    (``junctions.osm_node_sigma_m``): the path follows them, within 0.5 m of the ramp on
    every seed whose nodes are (issue 14: ramps within 0.5 m where OSM is), never farther
    than the worst node on the others (the path ends at the last node). A tight exit (150 m
    radius): a fit that trusts its smoothness prior more than such nodes cuts the curve."""
    truth = _true_exit(BRANCH, radius_m=150.0)
    dense_truth = _xy(truth, 0.1)
    good = replace(SETTINGS, node_sigma_m=0.25)
    worst = []
    for seed in range(30):
        nodes = _nodes(truth, np.random.default_rng(seed), noise_m=0.25)
        plan = fit_ramp_path(BRANCH, nodes, at_start=True, settings=good)
        worst.append(_distance(_xy(plan), dense_truth).max())
        assert worst[-1] < max(0.5, _distance(nodes, dense_truth).max())
    assert np.median(worst) < 0.25


def test_entry_ends_at_its_branch_pose() -> None:
    """An entry, fitted from its branch backwards: its last point is the branch with the
    main road's heading, and it is the exit fit turned around."""
    back = BranchPose(BRANCH.x_m, BRANCH.y_m, BRANCH.hdg_rad + math.pi, 0.0)
    truth_back = _true_exit(back, radius_m=-350.0)  # curving left backwards = right forwards
    nodes = _nodes(truth_back, np.random.default_rng(3), noise_m=0.0)[::-1]
    plan = fit_ramp_path(BRANCH, nodes, at_start=False, settings=SETTINGS)
    _check_continuous(plan)
    last = plan[-1]
    x, y, h = (float(v) for v in sample_geometry(last, np.array(last.length_m)))
    assert math.hypot(x - BRANCH.x_m, y - BRANCH.y_m) < 1e-6
    assert abs(math.remainder(h - BRANCH.hdg_rad, 2 * math.pi)) < 1e-9
    assert math.hypot(plan[0].x_m - nodes[0, 0], plan[0].y_m - nodes[0, 1]) < 0.5
    assert _distance(_xy(plan), _xy(truth_back, 0.1)).max() < 0.25


def test_reverse_and_split_keep_the_path() -> None:
    truth = _true_exit(BRANCH)
    back = reverse_plan(truth)
    _check_continuous(back)
    assert _distance(_xy(back), _xy(truth, 0.1)).max() < 1e-6
    assert isinstance(back[0], Arc) and back[0].curvature_per_m == pytest.approx(1 / 350)
    before, after = split_plan(truth, 60.0)
    assert sum(g.length_m for g in before) == pytest.approx(60.0)
    assert after[0].s_m == 0.0
    joined = (*before, *(replace(g, s_m=g.s_m + 60.0) for g in after))
    _check_continuous(joined)
    assert _distance(_xy(joined), _xy(truth, 0.1)).max() < 1e-6
    # a cut a rounding error past a piece's start: the piece starts at 0, not at -5e-17
    # (a negative s is not OpenDRIVE: the schema's minInclusive)
    _, after = split_plan(truth, 90.0 + 1e-14)
    assert after[0].s_m == 0.0
    # and a rounding error before it: the piece starts at 0, not at 1e-14 (CARLA's parser
    # crashed on such a road: no geometry at s = 0)
    _, after = split_plan(truth, 90.0 - 1e-14)
    assert after[0].s_m == 0.0
    _, after = split_plan((*truth, replace(truth[0], s_m=180.0)), 90.0 - 1e-14)
    assert after[0].s_m == 0.0 and after[1].s_m == pytest.approx(90.0)


def test_a_path_needs_a_node() -> None:
    with pytest.raises(ValueError, match="at least one link way node"):
        fit_ramp_path(BRANCH, np.zeros((0, 2)), at_start=True, settings=SETTINGS)
