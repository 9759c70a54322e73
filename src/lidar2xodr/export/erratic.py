"""Erratic stretches of a reference line, left out of the plan-view fit (paper III-H).

Beyond the paper: a segment result that zig-zags (degraded poses, a stripe at the wrong
border for a few metres) cannot be a road. When the fit through all points diverges,
:func:`lidar2xodr.export.fit.fit_plan_view` refits without the points :func:`road_like`
rejects and places them on the curve afterwards. The thresholds are ``ExportConfig``
fields (``fit_max_turn_rad`` ... ``fit_fill_m``).
"""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import NDArray

from lidar2xodr.export.hermite import chord_parameter
from lidar2xodr.model import FloatArray

log = logging.getLogger(__name__)


def road_like(
    xy: FloatArray,
    *,
    max_turn_rad: float,
    turn_base_m: float,
    turn_margin_m: float,
    spike_base_m: float,
    spike_m: float,
    fill_m: float,
) -> NDArray[np.bool_]:
    """True for points of ``xy`` (N, 2) on a road-like line, False where it turns too fast
    (a guard of the paper III-H plan-view fit, beyond the paper).

    A road's reference line turns by less than ``max_turn_rad`` within ``turn_base_m``
    (0.3 rad in 2 m is a radius of 7 m; the tightest ramps have 30 m or more) and has no
    spikes (:func:`_spikes`, ``spike_m`` off the chord of ``spike_base_m`` either side).
    Faster turns and spikes are zig-zags of an erratic segment result (degraded poses, a
    stripe at the wrong border for a few metres): the points within ``turn_margin_m`` of
    them are left out, and so are kept runs shorter than ``fill_m`` between left-out points;
    the fit bridges them by its stiffest continuation instead of following them. Used only
    when the fit through all points diverges (:func:`lidar2xodr.export.fit.fit_plan_view`).
    """
    out = np.ones(len(xy), dtype=bool)
    step = np.diff(xy, axis=0)
    length = np.hypot(step[:, 0], step[:, 1])
    moving = length > 1e-6
    if moving.sum() < 3:
        return out
    heading = np.unwrap(np.arctan2(step[moving, 1], step[moving, 0]))
    at = np.concatenate([[0.0], np.cumsum(length)])[:-1][moving] + length[moving] / 2
    ahead = np.searchsorted(at, at + turn_base_m, side="right") - 1
    turn = np.abs(heading[ahead] - heading)
    q = chord_parameter(xy)
    fast = np.union1d(
        at[turn > max_turn_rad], q[_spikes(xy, q, base_m=spike_base_m, off_m=spike_m)]
    )
    if fast.size == 0:
        return out
    near = np.searchsorted(fast, q)
    gap = np.minimum(
        np.abs(q - fast[np.clip(near - 1, 0, fast.size - 1)]),
        np.abs(fast[np.clip(near, 0, fast.size - 1)] - q),
    )
    out[gap <= turn_margin_m + turn_base_m] = False
    # one erratic stretch, not a sieve: points between dropped ones close together go too
    dropped = np.flatnonzero(~out)
    close = np.flatnonzero(np.diff(q[dropped]) < fill_m)
    for a, b in zip(dropped[close], dropped[close + 1], strict=True):
        out[a:b] = False
    if out.sum() < 4:
        return np.ones(len(xy), dtype=bool)
    log.info(
        "plan view: %d of %d points on stretches turning faster than a road (> %.1f rad in "
        "%.0f m) are bridged",
        int((~out).sum()),
        len(xy),
        max_turn_rad,
        turn_base_m,
    )
    return out


def _spikes(xy: FloatArray, q: FloatArray, *, base_m: float, off_m: float) -> NDArray[np.bool_]:
    """Points farther than ``off_m`` from the chord between the points ``base_m`` before
    and after them (a road curve of radius R is L^2 / 8R off a chord of length L: 0.4 m for
    10 m at R = 30 m)."""
    back = np.clip(np.searchsorted(q, q - base_m, side="right") - 1, 0, len(q) - 1)
    ahead = np.clip(np.searchsorted(q, q + base_m, side="left"), 0, len(q) - 1)
    chord = xy[ahead] - xy[back]
    rel = xy - xy[back]
    length = np.hypot(chord[:, 0], chord[:, 1])
    off = np.abs(chord[:, 0] * rel[:, 1] - chord[:, 1] * rel[:, 0]) / np.maximum(length, 1e-9)
    out: NDArray[np.bool_] = (off > off_m) & (length > base_m)
    return out
