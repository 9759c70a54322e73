"""Step 8: the guide, the road's lateral coordinate (paper III-G)."""

from __future__ import annotations

import numpy as np

from lidar2xodr.config import ExtractionConfig
from lidar2xodr.extraction.guide import build_guide, matched_guide
from lidar2xodr.model import Marking

PARAMS = ExtractionConfig()
TUNING = {
    "max_deviation_rad": PARAMS.guide_max_deviation_rad,
    "link_min_m": PARAMS.guide_link_min_m,
    "link_max_m": PARAMS.guide_link_max_m,
    "weight_max_m": PARAMS.guide_weight_max_m,
    "step_m": PARAMS.guide_step_m,
}


def test_matched_guide_ignores_stray_markings() -> None:
    def marking(x: float, y: float, yaw: float) -> Marking:
        d = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        c = np.array([x, y, 0.0])
        return Marking(c[None, :] + np.outer(np.linspace(-3, 3, 7), d), c, d, 6.0, 0.15, False)

    line = [marking(x, 1.8, 0.0) for x in np.arange(3.0, 120.0, 18.0)]
    stray = [marking(4.0, 6.0, 0.5), marking(9.0, 7.0, 0.5)]  # verge returns, 30 deg off
    markings = [*line, *stray]
    chains = [tuple(range(len(line))), (len(line),), (len(line) + 1,)]
    first = build_guide(markings=markings, chains=chains, bin_m=10.0, **TUNING)
    clean = matched_guide(
        markings=markings,
        chains=chains,
        stripe_borders=[0, None, None],
        bin_m=10.0,
        fallback=first,
        **TUNING,
    )
    start = np.array([[0.0, 1.8, 0.0], [20.0, 1.8, 0.0]])
    assert np.ptp(first.to_st(start)[1]) > 0.3  # the stray markings bend the first guide
    assert np.ptp(clean.to_st(start)[1]) < 0.01
    assert (
        matched_guide(
            markings=markings,
            chains=chains,
            stripe_borders=[None, None, None],
            bin_m=10.0,
            fallback=first,
            **TUNING,
        )
        is first
    )


def test_the_vehicle_track_keeps_a_link_across_lanes_out_of_the_guide() -> None:
    def marking(x: float, y: float, yaw: float = 0.0) -> Marking:
        d = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        c = np.array([x, y, 0.0])
        return Marking(c[None, :] + np.outer(np.linspace(-3, 3, 7), d), c, d, 6.0, 0.15, False)

    # a dashed line at y = -1.8, and at the segment start a chain linked across a lane
    # (y = -5.5 to -1.8 within 24 m, 0.15 rad), the only markings there
    line = [marking(x, -1.8) for x in np.arange(25.0, 140.0, 12.0)]
    across = [marking(1.0, -5.5, 0.15), marking(13.0, -3.7, 0.15), line[0]]
    markings = [*line, *across[:2]]
    n = len(line)
    chains = [tuple(range(n)), (n, n + 1, 0)]
    # the vehicle drove straight along x
    ahead = np.tile([1.0, 0.0, 0.0], (320, 1))
    track = (np.stack([np.arange(-10.0, 150.0, 0.5), np.zeros(320), np.zeros(320)], 1), ahead)
    start = np.array([[0.0, -1.8, 0.0], [25.0, -1.8, 0.0]])
    bent = build_guide(markings=markings, chains=chains, bin_m=10.0, **TUNING)
    kept = build_guide(markings=markings, chains=chains, bin_m=10.0, track=track, **TUNING)
    assert np.ptp(bent.to_st(start)[1]) > 0.5
    assert np.ptp(kept.to_st(start)[1]) < 0.05
    # a road that curves: the markings agree with the track and are all used
    curve = [marking(x, 0.002 * x**2, np.arctan(0.004 * x)) for x in np.arange(0.0, 120.0, 12.0)]
    x = np.arange(0.0, 120.0, 0.5)
    slope = np.arctan(0.004 * x)
    turning = (
        np.stack([x, 0.002 * x**2 - 5.0, np.zeros_like(x)], 1),
        np.stack([np.cos(slope), np.sin(slope), np.zeros_like(x)], 1),
    )
    plain = build_guide(markings=curve, chains=[tuple(range(10))], bin_m=10.0, **TUNING)
    prior = build_guide(
        markings=curve, chains=[tuple(range(10))], bin_m=10.0, track=turning, **TUNING
    )
    probe = np.array([[x, 0.002 * x**2, 0.0] for x in (10.0, 60.0, 110.0)])
    # (bins without markings, beyond both ends, take the track's heading: the same shape)
    assert np.ptp(prior.to_st(probe)[1] - plain.to_st(probe)[1]) < 0.05
