"""Geometry sampling against closed forms, high-precision quadrature and itself."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import quad

from lidar2xodr.geometry import (
    blocks,
    eval_cubics,
    for_blocks,
    lane_borders_t,
    lane_section_at,
    paramPoly3_arc_length,
    road_xyz,
    sample_geometry,
    sample_plan_view,
)
from lidar2xodr.model.opendrive import (
    Arc,
    Cubic,
    Lane,
    LaneSection,
    Line,
    ParamPoly3,
    Poly3,
    Road,
    Spiral,
)


def test_line_closed_form() -> None:
    ds = np.linspace(-5, 50, 12)
    x, y, h = sample_geometry(Line(0.0, 3.0, 4.0, 1.0, 50.0), ds)
    np.testing.assert_allclose(x, 3 + ds * math.cos(1.0), atol=1e-12)
    np.testing.assert_allclose(y, 4 + ds * math.sin(1.0), atol=1e-12)
    np.testing.assert_allclose(h, 1.0)


@pytest.mark.parametrize("curv", [1 / 50.0, -1 / 700.0, 1e-12])
def test_arc_closed_form(curv: float) -> None:
    ds = np.linspace(0, 120, 25)
    hdg0 = 0.4
    x, y, h = sample_geometry(Arc(0.0, 10.0, -5.0, hdg0, 120.0, curv), ds)
    np.testing.assert_allclose(h, hdg0 + curv * ds, atol=1e-15)
    if curv > 1e-9 or curv < -1e-9:
        cx, cy = 10.0 - math.sin(hdg0) / curv, -5.0 + math.cos(hdg0) / curv
        np.testing.assert_allclose(np.hypot(x - cx, y - cy), abs(1 / curv), atol=1e-9)
        x_exact = cx + np.sin(hdg0 + curv * ds) / curv
        np.testing.assert_allclose(x, x_exact, atol=1e-8)
    else:  # a vanishing curvature is a line, without division by ~0
        np.testing.assert_allclose(x, 10 + ds * math.cos(hdg0), atol=1e-9)


@pytest.mark.parametrize(
    ("k0", "k1", "length"),
    [(0.0, 0.01, 100.0), (0.02, -0.03, 150.0), (-0.001, -0.001, 80.0), (0.1, 0.0, 40.0)],
)
def test_spiral_against_quadrature(k0: float, k1: float, length: float) -> None:
    rate = (k1 - k0) / length
    hdg0 = -0.7
    ds = np.array([0.0, 13.7, length / 2, length])
    x, y, h = sample_geometry(Spiral(0.0, 1.0, 2.0, hdg0, length, k0, k1), ds)

    def theta(u: float) -> float:
        return hdg0 + k0 * u + rate * u * u / 2

    for i, d in enumerate(ds):
        xe = 1.0 + quad(lambda u: math.cos(theta(u)), 0, d, epsabs=1e-13, epsrel=1e-13)[0]
        ye = 2.0 + quad(lambda u: math.sin(theta(u)), 0, d, epsabs=1e-13, epsrel=1e-13)[0]
        assert abs(x[i] - xe) < 1e-9
        assert abs(y[i] - ye) < 1e-9
        assert abs(h[i] - theta(d)) < 1e-12


def test_param_poly3_normalized_equals_arclength() -> None:
    u = (0.0, 1.0, 0.0, 0.0)
    v = (0.0, 0.0, 2e-3, -1e-5)
    length = 60.0  # arcLength: p runs over [0, length]
    arc = ParamPoly3(5.0, 1.0, 2.0, 0.3, length, u, v, "arcLength")
    scale = [length**k for k in range(4)]
    un = tuple(c * f for c, f in zip(u, scale, strict=True))
    vn = tuple(c * f for c, f in zip(v, scale, strict=True))
    norm = ParamPoly3(5.0, 1.0, 2.0, 0.3, length, un, vn, "normalized")  # type: ignore[arg-type]
    ds = np.linspace(0, length, 31)
    for a, b in zip(sample_geometry(arc, ds), sample_geometry(norm, ds), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-9)


def test_poly3_equals_param_poly3() -> None:
    a, b, c, d = 0.5, 0.1, 3e-3, -2e-5
    u_end = 40.0
    length = paramPoly3_arc_length((0.0, 1.0, 0.0, 0.0), (a, b, c, d), u_end)
    poly = Poly3(0.0, 0.0, 0.0, 1.1, length, a, b, c, d)
    pp = ParamPoly3(
        0.0, 0.0, 0.0, 1.1, length, (0.0, u_end, 0, 0), (a, b * u_end, c * u_end**2, d * u_end**3)
    )
    pp = ParamPoly3(pp.s_m, pp.x_m, pp.y_m, pp.hdg_rad, pp.length_m, pp.u, pp.v, "normalized")
    ds = np.linspace(0, length, 17)
    for one, two in zip(sample_geometry(poly, ds), sample_geometry(pp, ds), strict=True):
        np.testing.assert_allclose(one, two, atol=1e-9)


def test_param_poly3_arc_length_closed_form() -> None:
    assert paramPoly3_arc_length((1.0, 3.0, 0, 0), (2.0, 4.0, 0, 0), 2.0) == pytest.approx(10.0)
    # parabola y = x^2 / 2 from 0 to 1: (sqrt(2) + asinh(1)) / 2
    exact = (math.sqrt(2) + math.asinh(1)) / 2
    assert paramPoly3_arc_length((0, 1, 0, 0), (0, 0, 0.5, 0), 1.0) == pytest.approx(exact, 1e-13)


cubic_coeff = st.floats(-1e-3, 1e-3)


@given(
    c=cubic_coeff,
    d=st.floats(-1e-5, 1e-5),
    bu=st.floats(0.5, 1.5),
    length=st.floats(5.0, 80.0),
    normalized=st.booleans(),
)
def test_param_poly3_samples_are_tangent_and_spread_by_arc_length(
    c: float, d: float, bu: float, length: float, normalized: bool
) -> None:
    """ds in [0, length] maps linearly onto the true arc length of the p range."""
    p_end = 1.0 if normalized else length
    u = (0.0, bu, 0.0, 0.0)
    v = (0.0, 0.0, c, d)
    if normalized:
        u = (0.0, bu * length, 0.0, 0.0)
        v = (0.0, 0.0, c * length**2, d * length**3)
    true_length = paramPoly3_arc_length(u, v, p_end)
    geom = ParamPoly3(0.0, 0.0, 0.0, 0.0, length, u, v, "normalized" if normalized else "arcLength")
    ds = np.linspace(0, length, 2001)
    x, y, h = sample_geometry(geom, ds)
    steps = np.hypot(np.diff(x), np.diff(y))
    np.testing.assert_allclose(steps, (ds[1] - ds[0]) * true_length / length, rtol=1e-5)
    chord_hdg = np.arctan2(np.diff(y), np.diff(x))
    np.testing.assert_allclose(chord_hdg, (h[1:] + h[:-1]) / 2, atol=1e-5)
    assert x[-1] == pytest.approx(sum(k * p_end**i for i, k in enumerate(u)), abs=1e-9)
    assert y[-1] == pytest.approx(sum(k * p_end**i for i, k in enumerate(v)), abs=1e-9)


@given(
    k0=st.floats(-0.05, 0.05),
    k1=st.floats(-0.05, 0.05),
    length=st.floats(1.0, 200.0),
    hdg=st.floats(-math.pi, math.pi),
)
def test_spiral_is_unit_speed_with_linear_curvature(
    k0: float, k1: float, length: float, hdg: float
) -> None:
    ds = np.linspace(0, length, 1001)
    x, y, h = sample_geometry(Spiral(0.0, 0.0, 0.0, hdg, length, k0, k1), ds)
    step = ds[1] - ds[0]
    steps = np.hypot(np.diff(x), np.diff(y))
    max_k = max(abs(k0), abs(k1))
    np.testing.assert_allclose(steps, step, rtol=(max_k * step) ** 2 / 20 + 1e-12)
    np.testing.assert_allclose(
        np.diff(h) / step, k0 + (k1 - k0) * (ds[1:] + ds[:-1]) / 2 / length, atol=1e-9
    )


def test_plan_view_picks_geometry_by_s() -> None:
    line = Line(0.0, 0.0, 0.0, 0.0, 10.0)
    arc = Arc(10.0, 10.0, 0.0, 0.0, 10.0, 0.1)
    x, y, h = sample_plan_view((line, arc), np.array([-1.0, 5.0, 10.0, 15.0]))
    np.testing.assert_allclose(x[:3], [-1.0, 5.0, 10.0])
    np.testing.assert_allclose(h, [0, 0, 0, 0.5])
    assert y[3] == pytest.approx(10 * (1 - math.cos(0.5)))
    with pytest.raises(ValueError, match="empty plan view"):
        sample_plan_view((), np.zeros(1))


def test_eval_cubics_piecewise_clamped_and_derivative() -> None:
    records = (Cubic(0.0, 1.0, 1.0), Cubic(10.0, 5.0, 0.0, 1.0, 0.5))
    s = np.array([-1.0, 0.0, 5.0, 10.0, 12.0])
    np.testing.assert_allclose(eval_cubics(records, s), [0.0, 1.0, 6.0, 5.0, 5 + 4 + 4])
    np.testing.assert_allclose(eval_cubics(records, s, derivative=1), [1, 1, 1, 0, 2 * 2 + 1.5 * 4])
    np.testing.assert_allclose(eval_cubics(records, s, derivative=3), [0, 0, 0, 3, 3])
    np.testing.assert_allclose(eval_cubics((), s), 0.0)


def _lane(i: int, *widths: Cubic) -> Lane:
    return Lane(i, "driving", widths)


ROAD = Road(
    id="r",
    length_m=100.0,
    plan_view=(Line(0.0, 0.0, 0.0, math.pi / 2, 100.0),),
    lane_sections=(
        LaneSection(
            0.0, Lane(0, "none"), (_lane(-1, Cubic(0.0, 3.0)),), (_lane(1, Cubic(0.0, 2)),)
        ),
        LaneSection(
            50.0,
            Lane(0, "none"),
            (_lane(-1, Cubic(0.0, 3.0)), _lane(-2, Cubic(0.0, 0.0), Cubic(10.0, 3.5))),
        ),
    ),
    lane_offset=(Cubic(0.0, 0.0, 0.01),),
    elevation=(Cubic(0.0, 100.0),),
    superelevation=(Cubic(0.0, 0.05),),
)


def test_lane_sections_and_borders() -> None:
    s = np.array([0.0, 49.0, 50.0, 55.0, 70.0])
    np.testing.assert_array_equal(lane_section_at(ROAD, s), [0, 0, 1, 1, 1])
    borders = lane_borders_t(ROAD, s)
    assert sorted(borders) == [-2, -1, 0, 1]
    np.testing.assert_allclose(borders[0], 0.01 * s)
    np.testing.assert_allclose(borders[1], [2.0, 2.49, np.nan, np.nan, np.nan])
    np.testing.assert_allclose(borders[-1], 0.01 * s - 3.0)
    np.testing.assert_allclose(borders[-2], [np.nan, np.nan, -2.5, -2.45, -5.8])


def test_road_xyz_superelevation_lowers_the_right_side() -> None:
    s = np.array([20.0, 20.0])
    xyz = road_xyz(ROAD, s, np.array([5.0, -5.0]))
    # heading north: left (t > 0) is west (-x)
    np.testing.assert_allclose(xyz[:, 0], [-5 * math.cos(0.05), 5 * math.cos(0.05)], atol=1e-12)
    np.testing.assert_allclose(xyz[:, 1], 20.0, atol=1e-12)
    np.testing.assert_allclose(xyz[:, 2], [100 + 5 * math.sin(0.05), 100 - 5 * math.sin(0.05)])


def test_pyxodr_agrees_on_reference_lines(tmp_path: Path) -> None:
    """An independent reader (pyxodr) draws the same reference lines to 1 mm."""
    from pyxodr.road_objects.network import RoadNetwork

    from lidar2xodr.io.opendrive import write_opendrive
    from tests.io.test_opendrive import two_road_doc

    doc = two_road_doc()
    kinds = {type(g).__name__ for road in doc.roads for g in road.plan_view}
    assert kinds == {"Line", "Arc", "Spiral", "ParamPoly3"}
    path = tmp_path / "map.xodr"
    write_opendrive(doc, path)
    theirs = {str(r.id): np.asarray(r.reference_line) for r in RoadNetwork(str(path)).get_roads()}
    for road in doc.roads:
        s = np.linspace(0, road.length_m, int(road.length_m / 0.02) + 1)
        x, y, _ = sample_plan_view(road.plan_view, s)
        ours = np.stack([x, y], axis=-1)
        assert len(theirs[road.id]) > 100
        assert _polyline_distance(theirs[road.id], ours).max() < 0.001


def _polyline_distance(points: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Distance of each point to the polyline (segments next to the nearest vertex)."""
    from scipy.spatial import cKDTree

    _, idx = cKDTree(line).query(points)
    best = np.full(len(points), np.inf)
    for lo in (idx - 1, idx):
        a = line[np.clip(lo, 0, len(line) - 2)]
        b = line[np.clip(lo, 0, len(line) - 2) + 1]
        ab, ap = b - a, points - a
        f = np.clip((ap * ab).sum(1) / (ab * ab).sum(1), 0, 1)
        best = np.minimum(best, np.linalg.norm(ap - f[:, None] * ab, axis=1))
    return best


def test_end_tangent_of_a_noisy_arc_is_its_tangent_not_a_chord() -> None:
    from lidar2xodr.geometry import end_direction, end_tangent

    radius = 500.0
    s = np.arange(0.0, 100.0, 0.5)
    arc = np.stack([radius * np.sin(s / radius), radius * (1 - np.cos(s / radius))], axis=1)
    noisy = arc + np.random.default_rng(0).normal(0.0, 0.02, arc.shape)
    for at_end, want in ((True, s[-1] / radius), (False, 0.0)):
        tangent = end_tangent(noisy, at_end=at_end, length_m=20.0)
        assert abs(np.arctan2(tangent[1], tangent[0]) - want) < 0.004
        chord = end_direction(noisy, at_end=at_end, points=5)
        assert abs(np.arctan2(chord[1], chord[0]) - want) > abs(
            np.arctan2(tangent[1], tangent[0]) - want
        )
    assert end_tangent(arc[:3], at_end=True, length_m=20.0) == pytest.approx(
        end_direction(arc[:3], at_end=True, points=2)
    )


def test_for_blocks_does_every_block_once_and_raises_a_blocks_error() -> None:
    """Issue 18: blocks of per-point work on threads; every row written once, by its block,
    and an error inside one block is the caller's."""
    count = 5 * 32768 + 17  # five full blocks of geometry._POINT_BLOCK and a short one
    seen = np.zeros(count, dtype=np.int64)

    def mark(block: slice) -> None:
        seen[block] += 1

    for_blocks(count, mark)
    assert len(blocks(count)) == 6
    np.testing.assert_array_equal(seen, 1)

    def fail(block: slice) -> None:
        if block.start:
            raise ValueError(f"block at {block.start}")

    with pytest.raises(ValueError, match="block at"):
        for_blocks(count, fail)


def test_cubics_on_many_blocks_equal_one_block() -> None:
    """The piecewise cubics of a long array, evaluated block by block on threads, are the
    floats of small calls (each point's value is its own)."""
    records = [Cubic(10.0 * k, 0.1 * k, 0.01, -1e-4 * k, 1e-6) for k in range(50)]
    s = np.random.default_rng(3).uniform(-5.0, 505.0, 100_000)
    whole = eval_cubics(records, s)
    pieces = np.concatenate([eval_cubics(records, part) for part in np.array_split(s, 400)])
    np.testing.assert_array_equal(whole, pieces)
