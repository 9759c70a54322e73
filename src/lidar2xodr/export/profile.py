"""Profiles along a fitted plan view: elevation, superelevation, widths (paper III-H).

Elevation and superelevation (and lane widths, :mod:`.roads`) are cubic Hermite
least-squares fits (no weighting, paper III-H) with knots at the segment joints: one cubic
per segment, C1 at every joint, solved with the banded normal equations of :mod:`.hermite`.
The OpenDRIVE records (``Cubic``) are compacted, shifted and clipped to roads here, and map
points are projected onto the plan view (s, t) to become profile data.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial import cKDTree

from lidar2xodr.export.hermite import Normal, Spline, basis, monomials
from lidar2xodr.geometry import blocks, for_blocks, sample_geometry
from lidar2xodr.model import FloatArray, IntArray
from lidar2xodr.model.opendrive import Cubic, ParamPoly3, PlanGeometry

_COEFF_EQUAL = 1e-9  # float equality of record coefficients, not tuning (not in ExportConfig)


def fit_profile(
    s_m: ArrayLike,
    values: ArrayLike,
    *,
    knots_s_m: ArrayLike,
    pull_scale: float,
    scale: ArrayLike | None = None,
) -> tuple[Cubic, ...]:
    """Cubic records (s from the chain start), one per knot interval, C1 at the knots
    (paper III-H: elevation and superelevation per segment, no weighting).

    Least squares of ``scale * f(s) = values`` (``scale`` (N,) defaults to 1; superelevation
    uses the lateral offsets of border points as scale, so that f = tan of the roll angle).
    Intervals without data follow from the C1 condition and weak pulls (rows scaled by
    ``pull_scale``: slopes to 0, second differences of the values to 0). Banded normal
    equations: O(N + knots).
    """
    s = np.asarray(s_m, dtype=np.float64)
    z = np.asarray(values, dtype=np.float64)
    knots = np.unique(np.asarray(knots_s_m, dtype=np.float64))
    row = np.ones_like(s) if scale is None else np.asarray(scale, dtype=np.float64)
    n = len(knots)
    normal = Normal.empty(2 * n, 1)
    for block in blocks(len(s)):
        k, b = basis(knots, s[block])
        normal.add_rows(2 * k, b, row[block] ** 2, (row[block] * z[block])[:, None])
    reg = np.full(n, pull_scale**2)
    normal.add_rows(2 * np.arange(n) + 1, np.ones((n, 1)), reg)
    if n > 2:
        second = np.tile([1.0, 0.0, -2.0, 0.0, 1.0], (n - 2, 1))
        normal.add_rows(2 * np.arange(n - 2), second, reg[: n - 2])
    solution = normal.solve({})
    spline = Spline(knots, solution[0::2], solution[1::2], np.ones(n, dtype=bool))
    mono = monomials(spline)[:, :, 0]
    h = np.diff(knots)
    return tuple(
        Cubic(float(knots[i]), float(c[0]), c[1] / h[i], c[2] / h[i] ** 2, c[3] / h[i] ** 3)
        for i, c in enumerate(mono)
    )


def compact_cubics(records: Sequence[Cubic]) -> tuple[Cubic, ...]:
    """Drop records that continue the previous polynomial (ASAM QC: no redundant records)."""
    out: list[Cubic] = []
    for rec in records:
        if out and _same_polynomial(out[-1], rec):
            continue
        out.append(rec)
    return tuple(out)


def shift_cubic(record: Cubic, s_m: float) -> Cubic:
    """The same polynomial re-expanded about ``s_m`` (a record starting at ``s_m``)."""
    d = s_m - record.s_m
    a = record.a + record.b * d + record.c * d**2 + record.d * d**3
    b = record.b + 2 * record.c * d + 3 * record.d * d**2
    c = record.c + 3 * record.d * d
    return Cubic(float(s_m), float(a), float(b), float(c), float(record.d))


def clip_cubics(records: Sequence[Cubic], start_m: float, end_m: float) -> tuple[Cubic, ...]:
    """Records covering [start, end), re-based so that s is relative to ``start_m``."""
    if not records:
        return ()
    starts = np.array([r.s_m for r in records])
    first = max(int(np.searchsorted(starts, start_m + 1e-9, side="right")) - 1, 0)
    out: list[Cubic] = []
    for rec in records[first:]:
        if rec.s_m >= end_m - 1e-9 and out:
            break
        at_start = rec.s_m <= start_m + 1e-6
        shifted = shift_cubic(rec, start_m if at_start else rec.s_m)
        local_s = 0.0 if at_start else shifted.s_m - start_m
        out.append(Cubic(local_s, shifted.a, shifted.b, shifted.c, shifted.d))
    return compact_cubics(out)


def _same_polynomial(prev: Cubic, rec: Cubic) -> bool:
    cont = shift_cubic(prev, rec.s_m)
    a = np.array([cont.a, cont.b, cont.c, cont.d])
    b = np.array([rec.a, rec.b, rec.c, rec.d])
    return bool(np.all(np.abs(a - b) < _COEFF_EQUAL))


# --------------------------------------------------------------------------- plan-view samples
def sample_sorted(
    geometries: Sequence[PlanGeometry], s_m: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """x, y, heading at plan-view s (as :func:`lidar2xodr.geometry.sample_plan_view`), in
    O(N log N + G): samples are grouped by geometry once instead of masked per geometry."""
    s = np.asarray(s_m, dtype=np.float64)
    starts = np.array([g.s_m for g in geometries])
    index = np.clip(np.searchsorted(starts, s, side="right") - 1, 0, len(geometries) - 1)
    order = np.argsort(index, kind="stable")
    bounds = np.searchsorted(index[order], np.arange(len(geometries) + 1))
    x, y, hdg = (np.empty_like(s) for _ in range(3))
    for k in np.flatnonzero(np.diff(bounds)).tolist():  # the geometries holding samples
        rows = order[bounds[k] : bounds[k + 1]]
        x[rows], y[rows], hdg[rows] = sample_geometry(geometries[k], s[rows] - starts[k])
    return x, y, hdg


def project_to_plan(
    geometries: Sequence[ParamPoly3],
    length_m: float,
    parts: Sequence[ArrayLike],
    *,
    step_m: float,
) -> tuple[FloatArray, FloatArray]:
    """s (m, chain) and horizontal lateral offset t (m, left positive) of map points, the
    data of the superelevation and width profiles (paper III-H): of every point of
    ``parts`` (arrays (N_i, 2+)), in their order.

    Nearest sample of the plan view sampled every ``step_m``, then two along-track
    corrections. The points go through in blocks (:func:`lidar2xodr.geometry.blocks`),
    each gathered from the parts it spans: each point's result is its own, and the
    temporaries of all the border points of a 50 km chain at once (or one copy of them all)
    made the export's peak memory grow with the drive (issue 18).
    """
    arrays = [np.asarray(part, dtype=np.float64) for part in parts]
    ends = np.cumsum([len(a) for a in arrays])
    total = int(ends[-1]) if len(ends) else 0
    dense_s = np.linspace(0.0, length_m, max(int(np.ceil(length_m / step_m)), 1) + 1)
    x, y, _ = sample_sorted(geometries, dense_s)
    tree = cKDTree(np.stack([x, y], axis=1))
    s_out, t_out = np.empty(total), np.empty(total)

    def project(block: slice) -> None:
        pts = _gather_xy(arrays, ends, block.start, min(block.stop, total))
        s_out[block], t_out[block] = _project_block(geometries, length_m, pts, tree, dense_s)

    for_blocks(total, project)
    return s_out, t_out


def _gather_xy(arrays: Sequence[FloatArray], ends: IntArray, lo: int, hi: int) -> FloatArray:
    """x, y (M, 2) of the points ``lo`` .. ``hi`` - 1 of the ``arrays`` taken in turn
    (``ends``: the running count of their points)."""
    first = int(np.searchsorted(ends, lo, side="right"))
    pieces: list[FloatArray] = []
    for k in range(first, len(arrays)):
        start = int(ends[k]) - len(arrays[k])
        if start >= hi:
            break
        pieces.append(arrays[k][max(lo - start, 0) : hi - start, :2])
    return np.concatenate(pieces) if len(pieces) > 1 else pieces[0]


def _project_block(
    geometries: Sequence[ParamPoly3],
    length_m: float,
    pts: FloatArray,
    tree: cKDTree,
    dense_s: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    _, idx = tree.query(pts)
    s = dense_s[idx]
    for _ in range(2):
        x, y, hdg = sample_sorted(geometries, s)
        along = np.cos(hdg) * (pts[:, 0] - x) + np.sin(hdg) * (pts[:, 1] - y)
        s = np.clip(s + along, 0.0, length_m)
    x, y, hdg = sample_sorted(geometries, s)
    t = -np.sin(hdg) * (pts[:, 0] - x) + np.cos(hdg) * (pts[:, 1] - y)
    return s, t


def profile_knots(s_m: FloatArray, max_spacing_m: float) -> FloatArray:
    """Knots of a chain's profiles: every s of ``s_m`` (piece ends, forced cuts), and more
    between them so that none are farther apart than ``max_spacing_m``."""
    knots = np.unique(np.round(s_m, 9))
    out: list[float] = []
    for a, b in itertools.pairwise(knots):
        count = max(1, int(np.ceil((b - a) / max_spacing_m)))
        out.extend(np.linspace(a, b, count + 1)[:-1].tolist())
    out.append(float(knots[-1]))
    return np.asarray(out)
