"""Step 8: border matching, robust resampling (paper III-G)."""

from __future__ import annotations

import numpy as np

from lidar2xodr.extraction.reference_line import (
    BorderGroup,
    assign_borders,
    neighbour_votes,
    offsets_to_reference,
    robust_local_fit,
)
from lidar2xodr.model import MarkingClass


def _group(offset: float, kind: MarkingClass, wide: bool | None) -> BorderGroup:
    return BorderGroup((0,), offset, kind, wide, 10)


def _assign(groups: list[BorderGroup], lanes: int | None = 3, votes=None):  # type: ignore[no-untyped-def]
    return assign_borders(
        groups=groups,
        lanes=lanes,
        max_lanes=5,
        lane_width_m=3.75,
        shoulder_m=2.5,
        ground_extent_m=None,
        votes=votes or [None] * len(groups),
        max_misfit_m=0.8,
        margin=1.0,
    )


def test_full_cross_section() -> None:
    groups = [
        _group(5.6, "solid", True),
        _group(1.9, "dashed", False),
        _group(-1.85, "dashed", False),
        _group(-5.6, "solid", True),
    ]
    result = _assign(groups)
    assert result.borders == (0, 1, 2, 3)
    assert not result.ambiguous
    inferred = _assign(groups, lanes=None)
    assert inferred.lanes == 3
    assert inferred.borders == (0, 1, 2, 3)


def test_right_edge_and_a_dashed_line_left_of_it() -> None:
    result = _assign([_group(1.9, "dashed", False), _group(-1.85, "solid", True)])
    assert result.borders == (2, 3)
    assert not result.ambiguous


def test_one_separator_is_ambiguous_until_a_neighbour_votes() -> None:
    groups = [_group(0.0, "dashed", False)]
    guess = _assign(groups)
    assert guess.ambiguous
    assert "border assignment" in guess.reason
    decided = _assign(groups, votes=[2])
    assert decided.borders == (2,)
    assert not decided.ambiguous


def test_neighbour_votes_follow_the_continued_border() -> None:
    x = np.arange(0.0, 50.0, 0.5)
    borders = {b: np.stack([x, 1.875 - 3.75 * b + 0 * x, 0 * x], 1) for b in range(4)}
    ours = np.array([[60.0, -1.9, 0.0], [78.0, -1.85, 0.0]])
    far = np.array([[200.0, -1.9, 0.0]])
    votes = neighbour_votes(
        group_points_m=[ours, far], neighbour_borders_m=[borders], match_m=0.75, extend_m=25.0
    )
    assert votes == [1, None]


def test_offsets_to_the_middle_of_lane_one() -> None:
    np.testing.assert_allclose(
        offsets_to_reference(np.array([3.75, 3.75, 3.5])), [-1.875, 1.875, 5.625, 9.125]
    )


def test_robust_fit_follows_a_drift_and_drops_outliers() -> None:
    """The fit runs on offsets from the guide, which carries the curvature: what is left is
    a slow drift (local-linear bias t'' h^2 / 6 = 3 mm here)."""
    rng = np.random.default_rng(0)
    s = np.sort(rng.uniform(0, 100, 2000))
    y = 0.0005 * (s - 50) ** 2 + rng.normal(0, 0.02, s.size)
    y[::50] += 2.0
    stations = np.arange(0.0, 100.0, 0.5)
    fit = robust_local_fit(s_m=s, values=y, stations_m=stations, half_window_m=6.0)
    truth = 0.0005 * (stations - 50) ** 2
    assert np.sqrt(np.mean((fit - truth)[10:-10] ** 2)) < 0.01


def test_matched_guide_ignores_stray_markings() -> None:
    import numpy as np

    from lidar2xodr.extraction.reference_line import build_guide, matched_guide
    from lidar2xodr.model import Marking

    def marking(x: float, y: float, yaw: float) -> Marking:
        d = np.array([np.cos(yaw), np.sin(yaw), 0.0])
        c = np.array([x, y, 0.0])
        return Marking(c[None, :] + np.outer(np.linspace(-3, 3, 7), d), c, d, 6.0, 0.15, False)

    line = [marking(x, 1.8, 0.0) for x in np.arange(3.0, 120.0, 18.0)]
    stray = [marking(4.0, 6.0, 0.5), marking(9.0, 7.0, 0.5)]  # verge returns, 30 deg off
    markings = [*line, *stray]
    chains = [tuple(range(len(line))), (len(line),), (len(line) + 1,)]
    first = build_guide(markings=markings, chains=chains, bin_m=10.0)
    clean = matched_guide(
        markings=markings,
        chains=chains,
        stripe_borders=[0, None, None],
        bin_m=10.0,
        fallback=first,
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
        )
        is first
    )


def test_the_vehicle_track_keeps_a_link_across_lanes_out_of_the_guide() -> None:
    import numpy as np

    from lidar2xodr.extraction.reference_line import build_guide
    from lidar2xodr.model import Marking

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
    bent = build_guide(markings=markings, chains=chains, bin_m=10.0)
    kept = build_guide(markings=markings, chains=chains, bin_m=10.0, track=track)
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
    plain = build_guide(markings=curve, chains=[tuple(range(10))], bin_m=10.0)
    prior = build_guide(markings=curve, chains=[tuple(range(10))], bin_m=10.0, track=turning)
    probe = np.array([[x, 0.002 * x**2, 0.0] for x in (10.0, 60.0, 110.0)])
    # (bins without markings, beyond both ends, take the track's heading: the same shape)
    assert np.ptp(prior.to_st(probe)[1] - plain.to_st(probe)[1]) < 0.05
