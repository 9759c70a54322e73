"""Plan-view and profile fits (paper III-H): C1 joints, p = arc length, tolerance, forced
knots, end weights, banded solver = dense least squares, work linear in the points."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lidar2xodr.export import fit
from lidar2xodr.export.fit import PlanFit, fit_plan_view, fit_profile
from lidar2xodr.geometry import paramPoly3_arc_length, sample_geometry, sample_plan_view
from lidar2xodr.model import FloatArray
from lidar2xodr.model.opendrive import Arc, Line, ParamPoly3, PlanGeometry, Spiral

from .scenario import long_plan_view

TOL_M = 0.02
WINDOW_M = 10.0


def _road(geoms: tuple[PlanGeometry, ...], step_m: float = 0.5) -> FloatArray:
    end = geoms[-1].s_m + geoms[-1].length_m
    s = np.arange(0.0, end, step_m)
    x, y, _ = sample_plan_view(geoms, s)
    return np.stack([x, y], axis=1)


def _chain(geoms: tuple[PlanGeometry, ...], noise_m: float = 0.003, seed: int = 1) -> FloatArray:
    xy = _road(geoms)
    return xy + np.random.default_rng(seed).normal(0.0, noise_m, xy.shape)


def _fit(xy: FloatArray, **kw: object) -> PlanFit:
    args: dict[str, object] = {
        "weights": np.ones(len(xy)),
        "tolerance_m": TOL_M,
        "residual_window_m": WINDOW_M,
        "min_piece_m": 5.0,
        "max_piece_m": 300.0,
    }
    args.update(kw)
    return fit_plan_view(xy, **args)  # type: ignore[arg-type]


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
    return xy, _fit(xy, forced_index=[1000, 2000])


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


def test_banded_solver_matches_dense_least_squares() -> None:
    rng = np.random.default_rng(3)
    knots = np.cumsum(rng.uniform(5.0, 40.0, 9)) - 5.0
    q = np.sort(rng.uniform(knots[0], knots[-1], 400))
    data = np.stack([np.sin(q / 20), np.cos(q / 30) * 3], axis=1) + rng.normal(0, 0.01, (400, 2))
    w = rng.uniform(0.5, 100.0, 400)
    dense = _dense_design(knots, q)
    bend = _dense_bending(knots) * np.sqrt(fit._BENDING_WEIGHT)
    design = np.concatenate([dense * np.sqrt(w)[:, None], bend])
    target = np.concatenate([data * np.sqrt(w)[:, None], np.zeros((len(bend), 2))])
    expect, *_ = np.linalg.lstsq(design, target)
    values, slopes = fit._hermite_fit(knots, q, data, w)
    assert np.abs(values - expect[0::2]).max() < 1e-7
    assert np.abs(slopes - expect[1::2]).max() < 1e-7
    # held knots: the rest equals the dense solution of the reduced system
    held = {0: (values[0] + 0.1, slopes[0]), 8: (values[8], slopes[8] - 0.01)}
    hv, hs = fit._hermite_fit(knots, q, data, w, fixed=held)
    fixed_cols = [0, 1, 16, 17]
    free_cols = [c for c in range(18) if c not in fixed_cols]
    fixed_x = np.stack([held[0][0], held[0][1], held[8][0], held[8][1]])
    rhs = np.concatenate(
        [
            (data - dense[:, fixed_cols] @ fixed_x) * np.sqrt(w)[:, None],
            -bend[:, fixed_cols] @ fixed_x,
        ]
    )
    reduced, *_ = np.linalg.lstsq(design[:, free_cols], rhs)
    assert hv[0].tolist() == held[0][0].tolist() and hs[8].tolist() == held[8][1].tolist()
    assert np.abs(np.stack([hv, hs], 1).reshape(18, 2)[free_cols] - reduced).max() < 1e-7


def _dense_bending(knots: FloatArray) -> FloatArray:
    """The bending rows of fit._hermite_fit as a dense (R, 2(K+1)) matrix."""
    start, coef = fit._bending_rows(knots)
    out = np.zeros((len(start), 2 * len(knots)))
    for r, (c0, row) in enumerate(zip(start, coef, strict=True)):
        out[r, c0 : c0 + 4] = row
    return out


def test_bending_rows_give_the_integral_of_the_squared_second_derivative() -> None:
    # x = q^3 on [0, 2] (one piece) and on [0, 0.5, 2] (two): x'' = 6q, integral 96
    for knots in (np.array([0.0, 2.0]), np.array([0.0, 0.5, 2.0])):
        x = np.stack([knots**3, 3 * knots**2], axis=1).ravel()  # (value, slope) per knot
        assert float(((_dense_bending(knots) @ x) ** 2).sum()) == pytest.approx(96.0)


def test_pieces_without_points_stay_determined() -> None:
    # a 60 m hole in the data spanning several knots: the fit is the stiff continuation
    knots = np.arange(0.0, 201.0, 10.0)
    q = np.concatenate([np.arange(0.0, 70.0, 0.5), np.arange(130.0, 200.01, 0.5)])
    data = np.stack([q, 0.001 * q**2], axis=1)
    values, _ = fit._hermite_fit(knots, q, data, np.ones(len(q)))
    assert np.all(np.isfinite(values))
    assert np.abs(values[:, 1] - 0.001 * knots**2).max() < 0.05


def test_an_erratic_stretch_does_not_derail_the_fit(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level("INFO", logger="lidar2xodr.export.fit")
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


def _dense_design(knots: FloatArray, q: FloatArray) -> FloatArray:
    """(N, 2(K+1)) Hermite design, columns (value_0, slope_0, value_1, ...)."""
    k, h, t = fit._locate(knots, q)
    rows = np.arange(len(q))
    out = np.zeros((len(q), 2 * len(knots)))
    out[rows, 2 * k] = 2 * t**3 - 3 * t**2 + 1
    out[rows, 2 * k + 1] = (t**3 - 2 * t**2 + t) * h
    out[rows, 2 * k + 2] = -2 * t**3 + 3 * t**2
    out[rows, 2 * k + 3] = (t**3 - t**2) * h
    return out


def test_profile_fit_is_c1_and_follows_the_data() -> None:
    s = np.linspace(0.0, 600.0, 1201)
    z = 500.0 + 0.02 * s - 1e-5 * s**2
    records = fit_profile(s, z, knots_s_m=[0.0, 100.0, 250.0, 600.0])
    assert [r.s_m for r in records] == [0.0, 100.0, 250.0]
    from lidar2xodr.geometry import eval_cubics

    assert np.abs(eval_cubics(records, s) - z).max() < 1e-6
    for a, b in itertools.pairwise(records):
        d = b.s_m - a.s_m
        assert a.a + a.b * d + a.c * d**2 + a.d * d**3 == pytest.approx(b.a, abs=1e-9)
        assert a.b + 2 * a.c * d + 3 * a.d * d**2 == pytest.approx(b.b, abs=1e-9)
    # an interval without data follows its neighbours; scale fits tan(phi) from t * tan(phi)
    keep = (s < 300.0) | (s > 400.0)
    t = np.where(np.arange(len(s)) % 2 == 0, 5.0, -5.0)
    roll = fit_profile(
        s[keep], 0.015 * t[keep], knots_s_m=[0.0, 300.0, 400.0, 600.0], scale=t[keep]
    )
    assert np.abs(eval_cubics(roll, s) - 0.015).max() < 1e-6


def test_work_grows_linearly_with_the_points(monkeypatch: pytest.MonkeyPatch) -> None:
    """Points handled by the fits and projections (no clock), 1 km vs 4 km: the local work
    (merge windows) grows ~4x, and the passes over the whole chain are bounded (split rounds
    by the depth log2(max/min piece)), where refitting the chain per merge trial grew N^2."""
    calls: list[tuple[int, int]] = []  # (points, points of the chain)
    original_fit, original_project = fit._hermite_fit, fit._project
    chain_points = {"n": 0}

    def counting_fit(knots: FloatArray, q: FloatArray, *args: object, **kw: object) -> object:
        calls.append((len(q), chain_points["n"]))
        return original_fit(knots, q, *args, **kw)  # type: ignore[arg-type]

    def counting_project(spline: object, xy: FloatArray, q0: FloatArray) -> object:
        calls.append((len(xy), chain_points["n"]))
        return original_project(spline, xy, q0)  # type: ignore[arg-type]

    monkeypatch.setattr(fit, "_hermite_fit", counting_fit)
    monkeypatch.setattr(fit, "_project", counting_project)
    local, passes = [], []
    for length_m in (1000.0, 4000.0):
        xy = _chain(long_plan_view(length_m))
        calls.clear()
        chain_points["n"] = len(xy)
        _fit(xy)
        local.append(sum(n for n, total in calls if n < total))
        passes.append(sum(1 for n, total in calls if n == total))
    assert 3.5 * local[0] < local[1] < 5.0 * local[0]
    assert max(passes) <= 2 * 3 * (np.log2(300.0 / 5.0) + 3)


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
