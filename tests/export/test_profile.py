"""Profile fits and cubic records (paper III-H): C1 at the knots, gaps follow their
neighbours, scaled rows fit tan(phi); records shift, clip and compact exactly; points
projected on the plan view part by part as all at once."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from lidar2xodr.config import ExportConfig
from lidar2xodr.export.profile import (
    clip_cubics,
    compact_cubics,
    fit_profile,
    project_to_plan,
    shift_cubic,
)
from lidar2xodr.geometry import blocks, eval_cubics
from lidar2xodr.model.opendrive import Cubic, ParamPoly3

PULL = ExportConfig().profile_pull_scale


def test_profile_fit_is_c1_and_follows_the_data() -> None:
    s = np.linspace(0.0, 600.0, 1201)
    z = 500.0 + 0.02 * s - 1e-5 * s**2
    records = fit_profile(s, z, knots_s_m=[0.0, 100.0, 250.0, 600.0], pull_scale=PULL)
    assert [r.s_m for r in records] == [0.0, 100.0, 250.0]
    assert np.abs(eval_cubics(records, s) - z).max() < 1e-6
    for a, b in itertools.pairwise(records):
        d = b.s_m - a.s_m
        assert a.a + a.b * d + a.c * d**2 + a.d * d**3 == pytest.approx(b.a, abs=1e-9)
        assert a.b + 2 * a.c * d + 3 * a.d * d**2 == pytest.approx(b.b, abs=1e-9)
    # an interval without data follows its neighbours; scale fits tan(phi) from t * tan(phi)
    keep = (s < 300.0) | (s > 400.0)
    t = np.where(np.arange(len(s)) % 2 == 0, 5.0, -5.0)
    roll = fit_profile(
        s[keep],
        0.015 * t[keep],
        knots_s_m=[0.0, 300.0, 400.0, 600.0],
        pull_scale=PULL,
        scale=t[keep],
    )
    assert np.abs(eval_cubics(roll, s) - 0.015).max() < 1e-6


def test_records_shift_clip_and_compact_without_changing_the_polynomial() -> None:
    rec = Cubic(10.0, 1.0, 0.1, 0.01, 0.001)
    s = np.linspace(10.0, 60.0, 11)
    shifted = shift_cubic(rec, 30.0)
    assert np.abs(eval_cubics((shifted,), s) - eval_cubics((rec,), s)).max() < 1e-9
    # a record that continues its predecessor is redundant
    assert compact_cubics([rec, shifted]) == (rec,)
    clipped = clip_cubics([rec, Cubic(40.0, 0.0, 0.0, 0.0, 0.0)], 20.0, 50.0)
    assert [r.s_m for r in clipped] == [0.0, 20.0]
    assert eval_cubics(clipped, np.array([5.0]))[0] == pytest.approx(
        eval_cubics((rec,), np.array([25.0]))[0]
    )


def test_points_are_projected_part_by_part_as_all_at_once() -> None:
    """project_to_plan gathers each block of points from the parts it spans (issue 18: no
    copy of all of a long chain's points): the same floats as one array of them all, and
    the stations and offsets the points were placed at."""
    heading = 0.3
    plan = (ParamPoly3(0.0, 10.0, -5.0, heading, 1000.0, (0.0, 1.0, 0.0, 0.0), (0.0,) * 4),)
    rng = np.random.default_rng(3)
    count = 101_234
    assert len(blocks(count)) > 1  # blocks that begin and end inside parts
    station = rng.uniform(5.0, 995.0, count)
    off = rng.uniform(-6.0, 6.0, count)
    along = np.array([np.cos(heading), np.sin(heading)])
    left = np.array([-np.sin(heading), np.cos(heading)])
    xy = np.array([10.0, -5.0]) + station[:, None] * along + off[:, None] * left
    points = np.column_stack([xy, rng.normal(300.0, 1.0, count)])  # (N, 3): z is not used
    cuts = [0, 7, 40_000, 40_001, 70_000, count]
    parts = [points[a:b] for a, b in itertools.pairwise(cuts)]
    s_all, t_all = project_to_plan(plan, 1000.0, [points], step_m=0.5)
    s_parts, t_parts = project_to_plan(plan, 1000.0, parts, step_m=0.5)
    assert np.array_equal(s_all, s_parts) and np.array_equal(t_all, t_parts)
    assert np.abs(s_all - station).max() < 1e-6 and np.abs(t_all - off).max() < 1e-6
    empty_s, empty_t = project_to_plan(plan, 1000.0, [], step_m=0.5)
    assert len(empty_s) == len(empty_t) == 0
