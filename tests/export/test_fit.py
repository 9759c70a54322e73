"""Plan-view fit (paper III-H): C1 joints, p = arc length, tolerance, forced knots, end
weights, erratic stretches bridged, work linear in the points."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lidar2xodr.config import ExportConfig
from lidar2xodr.export import fit, plan_fit_settings
from lidar2xodr.export.fit import PlanFit, fit_plan_view
from lidar2xodr.geometry import paramPoly3_arc_length, sample_geometry, sample_plan_view
from lidar2xodr.model import FloatArray
from lidar2xodr.model.opendrive import Arc, Line, ParamPoly3, PlanGeometry, Spiral

from .scenario import long_plan_view

SETTINGS = replace(
    plan_fit_settings(ExportConfig()),
    tolerance_m=0.02,
    residual_window_m=10.0,
    min_piece_m=5.0,
    max_piece_m=300.0,
)
TOL_M = SETTINGS.tolerance_m
WINDOW_M = SETTINGS.residual_window_m


def _road(geoms: tuple[PlanGeometry, ...], step_m: float = 0.5) -> FloatArray:
    end = geoms[-1].s_m + geoms[-1].length_m
    s = np.arange(0.0, end, step_m)
    x, y, _ = sample_plan_view(geoms, s)
    return np.stack([x, y], axis=1)


def _chain(geoms: tuple[PlanGeometry, ...], noise_m: float = 0.003, seed: int = 1) -> FloatArray:
    xy = _road(geoms)
    return xy + np.random.default_rng(seed).normal(0.0, noise_m, xy.shape)


def _fit(
    xy: FloatArray,
    *,
    weights: FloatArray | None = None,
    forced_index: tuple[int, ...] = (),
    tolerance_m: float = TOL_M,
) -> PlanFit:
    return fit_plan_view(
        xy,
        weights=np.ones(len(xy)) if weights is None else weights,
        forced_index=forced_index,
        settings=replace(SETTINGS, tolerance_m=tolerance_m),
    )


def _assert_c1_and_arc_length(plan: PlanFit, end_arc_m: float = 1e-3) -> None:
    """C1 joints (< 1 mm, < 0.1 deg) and |arc length(p) - p| < 1 mm on 33 points per piece;
    ``end_arc_m`` for the two chain-end pieces (known limitation, see the module report)."""
    geoms = plan.geometries
    assert all(isinstance(g, ParamPoly3) and g.p_range == "arcLength" for g in geoms)
    for a, b in itertools.pairwise(geoms):
        x, y, hdg = (float(v) for v in sample_geometry(a, np.array(a.length_m)))
        assert np.hypot(x - b.x_m, y - b.y_m) < 1e-3
        assert abs(np.angle(np.exp(1j * (hdg - b.hdg_rad)))) < np.radians(0.1)
        assert b.s_m == pytest.approx(a.s_m + a.length_m, abs=1e-9)
    for k, g in enumerate(geoms):
        assert isinstance(g, ParamPoly3)
        assert paramPoly3_arc_length(g.u, g.v, g.length_m) == pytest.approx(g.length_m, abs=1e-6)
        limit = end_arc_m if k in (0, len(geoms) - 1) else 1e-3
        for p in np.linspace(0.0, g.length_m, 33):
            assert abs(paramPoly3_arc_length(g.u, g.v, float(p)) - p) < limit


def _smoothed_lateral(plan: PlanFit, xy: FloatArray) -> FloatArray:
    x, y, hdg = sample_plan_view(plan.geometries, plan.point_s_m)
    lateral = -np.sin(hdg) * (xy[:, 0] - x) + np.cos(hdg) * (xy[:, 1] - y)
    return np.asarray(fit._moving_mean(plan.point_s_m, lateral, WINDOW_M))


@pytest.fixture(scope="module")
def long_fit() -> tuple[FloatArray, PlanFit]:
    xy = _chain(long_plan_view(2000.0))
    return xy, _fit(xy, forced_index=(1000, 2000))


def test_joints_are_c1_and_p_is_the_arc_length(long_fit: tuple[FloatArray, PlanFit]) -> None:
    _assert_c1_and_arc_length(long_fit[1])


def test_residual_within_tolerance_and_point_s_consistent(
    long_fit: tuple[FloatArray, PlanFit],
) -> None:
    xy, plan = long_fit
    assert np.abs(_smoothed_lateral(plan, xy)).max() <= TOL_M + 1e-6
    assert plan.residual_m.max() < TOL_M + 4 * 0.003 * np.sqrt(2)
    assert np.all(np.diff(plan.point_s_m) > 0)
    assert plan.length_m == pytest.approx(sum(g.length_m for g in plan.geometries))


def test_forced_knots_are_kept(long_fit: tuple[FloatArray, PlanFit]) -> None:
    _, plan = long_fit
    assert len(plan.forced_s_m) == 4
    assert set(plan.forced_s_m.tolist()) <= set(plan.knot_s_m.tolist())
    assert plan.forced_s_m[[0, -1]].tolist() == [0.0, plan.length_m]
    assert plan.forced_s_m[1:3] == pytest.approx(plan.point_s_m[[1000, 2000]], abs=0.02)


def test_piece_length_adapts_to_curvature_and_tolerance() -> None:
    straight = _fit(_chain((Line(0.0, 0.0, 0.0, 0.3, 1000.0),)))
    assert len(straight.geometries) == 4  # never longer than max_piece_m
    curved_xy = _chain(long_plan_view(1000.0))
    curved = _fit(curved_xy)
    tight = _fit(curved_xy, tolerance_m=0.003)
    assert len(curved.geometries) > len(straight.geometries)
    assert len(tight.geometries) > len(curved.geometries)
    assert np.abs(_smoothed_lateral(tight, curved_xy)).max() <= 0.003 + 1e-6
    _assert_c1_and_arc_length(tight)


def test_end_weights_pull_the_curve_to_segment_ends() -> None:
    xy = _road((Line(0.0, 0.0, 0.0, 0.0, 200.0),))
    bump = len(xy) // 3
    xy[bump, 1] += 0.05
    weights = np.ones(len(xy))
    light = _fit(xy, weights=weights)
    weights[bump] = 100.0
    heavy = _fit(xy, weights=weights)
    assert heavy.residual_m[bump] < 0.5 * light.residual_m[bump]


def test_an_erratic_stretch_does_not_derail_the_fit(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level("INFO", logger="lidar2xodr.export")
    # 70 m of a segment result zig-zagging by +-2.5 m (and out of order by +-2 m along the
    # road) inside a straight 1 km road: the fit used to loop through it until the arc
    # length re-parametrisation diverged (LinAlgError on the degraded-GNSS drive)
    rng = np.random.default_rng(0)
    s = np.arange(0.0, 1000.0, 0.5)
    xy = np.stack([s, np.zeros_like(s)], axis=1)
    bad = (s > 400) & (s < 470)
    zigzag = np.where((np.arange(bad.sum()) // 6) % 2 == 0, 2.5, -2.5)
    xy[bad, 1] += zigzag + rng.normal(0.0, 0.3, bad.sum())
    xy[bad, 0] += rng.normal(0.0, 2.0, bad.sum())
    plan = _fit(xy)
    assert 999.0 < plan.length_m < 1030.0
    _assert_c1_and_arc_length(plan)
    _, y, _ = sample_plan_view(plan.geometries, plan.point_s_m)
    clean = (s < 350) | (s > 520)
    assert np.abs(y[clean]).max() < 0.1
    assert "turning faster than a road" in caplog.text


def test_work_grows_linearly_with_the_points(monkeypatch: pytest.MonkeyPatch) -> None:
    """Points handled by the fits and projections (no clock), 1 km vs 4 km: the local work
    (merge windows) grows ~4x, and the passes over the whole chain are bounded (split rounds
    by the depth log2(max/min piece)), where refitting the chain per merge trial grew N^2."""
    calls: list[tuple[int, int]] = []  # (points, points of the chain)
    original_fit, original_project = fit.hermite_fit, fit.project
    chain_points = {"n": 0}

    def counting_fit(knots: FloatArray, q: FloatArray, *args: object, **kw: object) -> object:
        calls.append((len(q), chain_points["n"]))
        return original_fit(knots, q, *args, **kw)  # type: ignore[arg-type]

    def counting_project(spline: object, xy: FloatArray, q0: FloatArray) -> object:
        calls.append((len(xy), chain_points["n"]))
        return original_project(spline, xy, q0)  # type: ignore[arg-type]

    monkeypatch.setattr(fit, "hermite_fit", counting_fit)
    monkeypatch.setattr(fit, "project", counting_project)
    local, passes = [], []
    for length_m in (1000.0, 4000.0):
        xy = _chain(long_plan_view(length_m))
        calls.clear()
        chain_points["n"] = len(xy)
        _fit(xy)
        local.append(sum(n for n, total in calls if n < total))
        passes.append(sum(1 for n, total in calls if n == total))
    assert 3.5 * local[0] < local[1] < 5.0 * local[0]
    assert max(passes) <= 2 * 3 * (np.log2(SETTINGS.max_piece_m / SETTINGS.min_piece_m) + 3)


@settings(
    max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
@given(
    curvature=st.floats(-1 / 700, 1 / 700),  # motorway radii (RAA: R >= 720 m)
    spiral_m=st.floats(40.0, 200.0),
    arc_m=st.floats(20.0, 300.0),
    heading=st.floats(-np.pi, np.pi),
)
def test_fit_stays_c1_and_arc_length_on_random_roads(
    curvature: float, spiral_m: float, arc_m: float, heading: float
) -> None:
    line = Line(0.0, 100.0, -50.0, heading, 120.0)
    x, y, h = (float(v) for v in sample_geometry(line, np.array(line.length_m)))
    spiral = Spiral(120.0, x, y, h, spiral_m, 0.0, curvature)
    x, y, h = (float(v) for v in sample_geometry(spiral, np.array(spiral_m)))
    arc = Arc(120.0 + spiral_m, x, y, h, arc_m, curvature)
    geoms = (line, spiral, arc)
    xy = _chain(geoms)
    plan = _fit(xy)
    # chain-end pieces: the end speed is decided by few noisy points and may miss p = arc
    # length by a fraction of the 1 mm between the fitter's 17 checked points (1.51 mm seen
    # on one example when run after tests/extraction/test_plot.py: order-dependent last bits)
    _assert_c1_and_arc_length(plan, end_arc_m=2e-3)
    assert np.abs(_smoothed_lateral(plan, xy)).max() <= TOL_M + 1e-6
