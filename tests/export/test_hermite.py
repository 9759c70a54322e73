"""C1 cubic Hermite splines by banded least squares (paper III-H): banded solver = dense
least squares (free and held knots), bending rows = bending energy, gaps stay determined."""

from __future__ import annotations

import numpy as np
import pytest

from lidar2xodr import geometry
from lidar2xodr.config import ExportConfig
from lidar2xodr.export import hermite
from lidar2xodr.model import FloatArray

BENDING_WEIGHT = ExportConfig().fit_bending_weight


def test_banded_solver_matches_dense_least_squares() -> None:
    rng = np.random.default_rng(3)
    knots = np.cumsum(rng.uniform(5.0, 40.0, 9)) - 5.0
    q = np.sort(rng.uniform(knots[0], knots[-1], 400))
    data = np.stack([np.sin(q / 20), np.cos(q / 30) * 3], axis=1) + rng.normal(0, 0.01, (400, 2))
    w = rng.uniform(0.5, 100.0, 400)
    dense = _dense_design(knots, q)
    bend = _dense_bending(knots) * np.sqrt(BENDING_WEIGHT)
    design = np.concatenate([dense * np.sqrt(w)[:, None], bend])
    target = np.concatenate([data * np.sqrt(w)[:, None], np.zeros((len(bend), 2))])
    expect, *_ = np.linalg.lstsq(design, target)
    values, slopes = hermite.hermite_fit(knots, q, data, w, bending_weight=BENDING_WEIGHT)
    assert np.abs(values - expect[0::2]).max() < 1e-7
    assert np.abs(slopes - expect[1::2]).max() < 1e-7
    # held knots: the rest equals the dense solution of the reduced system
    held = {0: (values[0] + 0.1, slopes[0]), 8: (values[8], slopes[8] - 0.01)}
    hv, hs = hermite.hermite_fit(knots, q, data, w, bending_weight=BENDING_WEIGHT, fixed=held)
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
    """The bending rows of hermite.hermite_fit as a dense (R, 2(K+1)) matrix."""
    start, coef = hermite.bending_rows(knots)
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
    values, _ = hermite.hermite_fit(knots, q, data, np.ones(len(q)), bending_weight=BENDING_WEIGHT)
    assert np.all(np.isfinite(values))
    assert np.abs(values[:, 1] - 0.001 * knots**2).max() < 0.05


def _dense_design(knots: FloatArray, q: FloatArray) -> FloatArray:
    """(N, 2(K+1)) Hermite design, columns (value_0, slope_0, value_1, ...)."""
    k, h, t = hermite.locate(knots, q)
    rows = np.arange(len(q))
    out = np.zeros((len(q), 2 * len(knots)))
    out[rows, 2 * k] = 2 * t**3 - 3 * t**2 + 1
    out[rows, 2 * k + 1] = (t**3 - 2 * t**2 + t) * h
    out[rows, 2 * k + 2] = -2 * t**3 + 3 * t**2
    out[rows, 2 * k + 3] = (t**3 - t**2) * h
    return out


def test_per_point_results_do_not_depend_on_the_block_size(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Foot points and arc lengths go through in blocks (issue 18 item 2: bounded memory on
    long chains); each point's result is its own, so blocks of 7 give the same bits as one
    block (a BLAS product over the block would not). The fit's normal equations are summed
    per block: the same to rounding."""
    rng = np.random.default_rng(5)
    knots = np.arange(0.0, 401.0, 40.0)
    q = np.sort(rng.uniform(0.0, 400.0, 500))
    data = np.stack([q, 20 * np.sin(q / 60)], axis=1) + rng.normal(0, 0.05, (500, 2))
    w = np.ones(len(q))
    values, slopes = hermite.hermite_fit(knots, q, data, w, bending_weight=BENDING_WEIGHT)
    spline = hermite.Spline(knots, values, slopes, np.ones(len(knots), dtype=bool))

    def per_point() -> tuple[FloatArray, ...]:
        proj = hermite.project(spline, data, q)
        arcs = hermite.arc_at(spline, proj.q, hermite.knot_arc(spline))
        return proj.q, proj.lateral_m, proj.distance_m, arcs

    whole = per_point()
    monkeypatch.setattr("lidar2xodr.geometry._POINT_BLOCK", 7)
    assert len(geometry.blocks(len(q))) == 72
    for blocked, one in zip(per_point(), whole, strict=True):
        assert np.array_equal(blocked, one)
    values_7, slopes_7 = hermite.hermite_fit(knots, q, data, w, bending_weight=BENDING_WEIGHT)
    np.testing.assert_allclose(values_7, values, rtol=0, atol=1e-9)
    np.testing.assert_allclose(slopes_7, slopes, rtol=0, atol=1e-11)
