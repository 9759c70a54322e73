"""Step 8: lane widths, the dense reference line, the driven road (paper III-G)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from lidar2xodr.config import ExtractionConfig, load_profile
from lidar2xodr.errors import SegmentError
from lidar2xodr.extraction.clustering import marking_from_points
from lidar2xodr.extraction.guide import build_guide
from lidar2xodr.extraction.lane_matching import profile_widths_m
from lidar2xodr.extraction.reference_line import (
    _on_their_line,
    _spaced,
    edge_lines_from_the_road_side,
    measure_lane_widths,
    offsets_to_reference,
    on_the_driven_road,
    robust_local_fit,
    weighted_median,
    without_jumps,
)
from lidar2xodr.model import Marking

PARAMS = ExtractionConfig()


def test_offsets_to_the_middle_of_lane_one() -> None:
    np.testing.assert_allclose(
        offsets_to_reference(np.array([3.75, 3.75, 3.5])), [-1.875, 1.875, 5.625, 9.125]
    )


def test_lanes_between_two_seen_borders_share_the_span_as_the_profile_does() -> None:
    """Sweep seed 0, worn/busy drive 21: 4 lanes, the separator between the two right lanes
    worn away, the edge line seen. Both lanes then fell back to 3.75 m and the edge of the
    3.5 m right lane came out 0.25 m too far right."""
    s = np.linspace(0.0, 60.0, 13)
    truth = np.array([0.0, -3.75, -7.5, -11.25, -14.75])  # borders 0..4 (t, m)
    seen = {b: (s, np.full_like(s, truth[b])) for b in (0, 1, 2, 4)}
    rules = profile_widths_m(4, 3.75, 3.5)
    np.testing.assert_allclose(rules, [3.75, 3.75, 3.75, 3.5])
    widths = measure_lane_widths(border_st=seen, lanes=4, max_gap_m=5.0, profile_widths=rules)
    np.testing.assert_allclose(widths, -np.diff(truth))
    few = {**seen, 0: (s[:2], np.full(2, truth[0]))}
    thin = measure_lane_widths(border_st=few, lanes=4, max_gap_m=5.0, min_samples=3)
    assert np.isnan(thin[0]) and np.isfinite(thin[1:]).all()
    alone = measure_lane_widths(border_st={0: seen[0], 2: seen[2]}, lanes=4, max_gap_m=5.0)
    np.testing.assert_allclose(alone[:2], [3.75, 3.75])
    assert np.isnan(alone[2:]).all()


def test_robust_fit_follows_a_drift_and_drops_outliers() -> None:
    """The fit runs on offsets from the guide, which carries the curvature: what is left is
    a slow drift (local-linear bias t'' h^2 / 6 = 3 mm here)."""
    rng = np.random.default_rng(0)
    s = np.sort(rng.uniform(0, 100, 2000))
    y = 0.0005 * (s - 50) ** 2 + rng.normal(0, 0.02, s.size)
    y[::50] += 2.0
    stations = np.arange(0.0, 100.0, 0.5)
    fit = robust_local_fit(
        s_m=s,
        values=y,
        stations_m=stations,
        half_window_m=6.0,
        min_points=PARAMS.reference_fit_min_points,
        passes=PARAMS.reference_fit_passes,
        outlier_sigmas=PARAMS.reference_outlier_sigmas,
        outlier_floor_m=PARAMS.reference_outlier_floor_m,
    )
    truth = 0.0005 * (stations - 50) ** 2
    assert np.sqrt(np.mean((fit - truth)[10:-10] ** 2)) < 0.01


def test_reference_points_off_the_driven_road_are_left_out() -> None:
    profile = load_profile("de_motorway")

    def _on_the_driven_road(
        sid: str, line: np.ndarray, track: np.ndarray, *, lanes: int
    ) -> tuple[np.ndarray, float]:
        return on_the_driven_road(
            sid,
            line,
            track,
            lanes=lanes,
            lane_width_m=profile.lanes.lane_width_m,
            margin_lanes=PARAMS.off_road_margin_lanes,
            max_share=PARAMS.max_off_road_share,
        )

    x = np.arange(0.0, 100.0, 0.5)
    track = np.stack([x, np.full_like(x, -3.75), np.zeros_like(x)], axis=1)  # lane 2 of 3
    line = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    kept, share = _on_the_driven_road("s", line, track, lanes=3)
    assert share == 0.0 and kept.shape == line.shape
    astray = line.copy()
    astray[160:, 1] += np.linspace(0.0, 25.0, 40)  # the last 20 m run off to 25 m
    kept, share = _on_the_driven_road("s", astray, track, lanes=3)
    limit = 3.5 * profile.lanes.lane_width_m
    assert 0.05 < share < 0.2
    assert np.all(np.abs(kept[:, 1] + 3.75) <= limit)
    astray[:130, 1] += 15.0
    with pytest.raises(
        SegmentError, match=r"s: reference line off the driven road: 78% of it farther than 13.1 m"
    ):
        _on_the_driven_road("s", astray, track, lanes=3)


def _marking(x_m: float, y_m: float, length_m: float) -> Marking:
    c, d = np.array([x_m, y_m, 0.0]), np.array([1.0, 0.0, 0.0])
    points = c[None, :] + np.outer(np.linspace(-length_m / 2, length_m / 2, 5), d)
    return Marking(points, c, d, length_m, 0.15, length_m >= 6.0)


def test_an_edge_line_chain_keeps_its_parts_not_the_blobs_beside_it() -> None:
    # issue 14 (seed 2 drive 7 of the sweep): five 6 m parts of the edge line and seven
    # short blobs 1 m beside it in one chain; by count the blobs are the majority
    parts = [_marking(3.0 + 6.0 * k, 0.0, 6.0) for k in range(5)]
    blobs = [_marking(31.0 + 2.0 * k, -1.0, 0.2) for k in range(7)]
    markings = parts + blobs
    chain = list(range(len(markings)))
    guide = build_guide(
        markings=parts,
        chains=[list(range(len(parts)))],
        bin_m=PARAMS.guide_bin_m,
        max_deviation_rad=PARAMS.guide_max_deviation_rad,
        link_min_m=PARAMS.guide_link_min_m,
        link_max_m=PARAMS.guide_link_max_m,
        weight_max_m=PARAMS.guide_weight_max_m,
        step_m=PARAMS.guide_step_m,
    )
    used = _on_their_line(
        guide,
        markings=markings,
        chains=[chain],
        stripe_borders=[2],
        max_off_m=PARAMS.border_max_misfit_m,
    )
    assert used == [(k, 2) for k in range(len(parts))]


def test_weighted_median() -> None:
    v = np.array([3.0, -1.0, 0.5, 2.0])
    assert weighted_median(v, np.ones(4)) == pytest.approx(np.median(v))
    assert weighted_median(v[:3], np.ones(3)) == pytest.approx(0.5)
    assert weighted_median(v, np.array([0.1, 0.1, 6.0, 0.1])) == pytest.approx(0.5)


# --------------------------------------------------------------------------- jumps (issue 14)
_WIDTHS = np.array([3.66, 3.66, 3.66])


def _track(lateral_m: Callable[[np.ndarray], np.ndarray] | float = 0.0) -> np.ndarray:
    """The vehicle's positions every metre along x, at ``lateral_m`` (a function of x)."""
    x = np.arange(-30.0, 200.0, 1.0)
    y = lateral_m(x) if callable(lateral_m) else np.full_like(x, lateral_m)
    return np.stack([x, y, np.zeros_like(x)], axis=1)


_Kept = tuple[tuple[tuple[int, ...], ...], tuple[int | None, ...]]


def _jumps(
    markings: list[Marking], chains: list[list[int]], borders: list[int | None], track: np.ndarray
) -> _Kept:
    return without_jumps(
        markings=markings,
        chains=chains,
        stripe_borders=borders,
        lane_widths_m=_WIDTHS,
        track_m=track,
        max_jump_m=PARAMS.reference_max_jump_m,
        reach_m=PARAMS.reference_jump_reach_m,
    )


def _edge_into_clutter() -> tuple[list[Marking], list[list[int]], list[int | None]]:
    """US drive 22 of the 100 km sweep, segment e17: the left edge line's chain (border 0,
    1.83 m left of the vehicle) runs on into blobs 0.9-2 m beside the line for its last
    40 m; the dashed line of border 1 (1.83 m right) goes on straight; a two-member edge
    chain at the end has one member on the line and one 1 m off."""
    edge = [_marking(6.0 * k, 1.83, 6.0) for k in range(16)]
    clutter = [_marking(100.0 + 7.0 * k, 2.7 + 0.25 * k, 3.0) for k in range(5)]
    dashes = [_marking(12.0 * k, -1.83, 3.0) for k in range(13)]
    pair = [_marking(141.0, 1.85, 3.0), _marking(153.0, 2.85, 3.0)]
    markings = edge + clutter + dashes + pair
    n_edge = len(edge) + len(clutter)
    chains = [
        list(range(n_edge)),
        list(range(n_edge, n_edge + len(dashes))),
        [len(markings) - 2, len(markings) - 1],
    ]
    return markings, chains, [0, 1, 0]


def test_an_edge_chain_that_jumps_into_the_clutter_loses_what_follows_the_jump() -> None:
    markings, chains, borders = _edge_into_clutter()
    kept, kept_borders = _jumps(markings, chains, borders, _track())
    assert kept[0] == tuple(range(16))  # the edge line up to the jump, not the blobs
    assert kept[1] == tuple(chains[1])  # the dashed line that went on straight
    assert kept[2] == (chains[2][0],)  # of the pair, the member on the line
    assert kept_borders == (0, 1, 0)


def test_a_lane_change_moves_every_chain_and_cuts_none() -> None:
    """The vehicle moves one lane left over 60 m: every border steps right alike, even
    where a step between two dashes, 0.73 m, is larger than the jump limit."""
    markings, _, _ = _edge_into_clutter()
    markings = markings[:16] + markings[21:34]  # edge line and dashes, no clutter
    chains = [list(range(16)), list(range(16, 29))]

    def lateral(x: np.ndarray) -> np.ndarray:
        return np.asarray(3.66 * np.clip((x - 40.0) / 60.0, 0.0, 1.0))

    assert _jumps(markings, chains, [0, 1], _track(lateral)) == (
        tuple(tuple(c) for c in chains),
        (0, 1),
    )


def test_a_standing_vehicle_cuts_nothing() -> None:
    """The vehicle stood 20 s at x = 60 (2000 equal positions) and its GNSS noise is 2 cm:
    the track still gives every marking its offset, so straight lines are not cut."""
    markings, _, _ = _edge_into_clutter()
    markings = markings[:16] + markings[21:34]
    chains = [list(range(16)), list(range(16, 29))]
    track = _track()
    track = np.vstack([track[:90], np.repeat(track[90:91], 2000, axis=0), track[90:]])
    track[:, :2] += np.random.default_rng(5).normal(0.0, 0.02, (len(track), 2))
    assert _jumps(markings, chains, [0, 1], track)[0] == tuple(tuple(c) for c in chains)


def test_a_lone_chain_is_never_cut() -> None:
    """With no other border beside it, a step cannot be told from the vehicle's motion."""
    markings, chains, _ = _edge_into_clutter()
    kept, _ = _jumps(markings, [chains[0]], [0], _track())
    assert kept == (tuple(chains[0]),)


def test_edge_lines_are_placed_from_their_road_side() -> None:
    """Verge returns beside an edge line without shoulder join its cluster (paper III-G,
    beyond the paper): a 0.30 m line at t = 0 with bright verge points up to 0.30 m beyond
    it. The median across leans 4-6 cm into the verge; the road-side quantile puts the
    line's centre within 1 cm. Left edge mirrored, separators and sparse markings kept."""
    rng = np.random.default_rng(4)
    paint = np.stack([rng.uniform(0, 6, 300), rng.uniform(-0.15, 0.15, 300), np.zeros(300)], 1)
    verge = np.stack([rng.uniform(0, 6, 90), rng.uniform(-0.45, -0.15, 90), np.zeros(90)], 1)
    direction = np.array([1.0, 0.0, 0.0])
    right = marking_from_points(np.vstack([paint, verge]), direction, solid=True)
    left = marking_from_points(np.vstack([paint, verge * [1, -1, 1]]), direction, solid=True)
    sparse = marking_from_points(np.vstack([paint[:2], verge[:1]]), direction, solid=True)
    assert right.centre_m[1] < -0.04 and left.centre_m[1] > 0.04  # the median's lean
    markings = [left, right, right, sparse]
    placed = edge_lines_from_the_road_side(
        markings,
        [(0,), (1,), (2,), (3,)],
        [0, 3, 1, 3],
        lanes=3,
        edge_width_m=0.30,
        min_points=ExtractionConfig().edge_line_min_points,
    )
    assert abs(placed[0].centre_m[1]) < 0.01 and abs(placed[1].centre_m[1]) < 0.01
    assert placed[2] is right and placed[3] is sparse  # a separator; too few points


@pytest.mark.parametrize("count", [1, 2, 63, 64, 65, 300])
@pytest.mark.parametrize("spacing_m", [0.05, 0.4, 7.0])
def test_spaced_keeps_each_first_point_a_step_from_the_last_kept(
    count: int, spacing_m: float
) -> None:
    """The track thinned to points ``step`` apart: each kept point is the first one at least
    a step from the one kept before it (a vehicle that stops and reverses included)."""
    rng = np.random.default_rng(count)
    points = np.cumsum(rng.normal(size=(count, 3)) * spacing_m, axis=0)
    step_m = 5.0
    kept = _spaced(points, step_m)
    index = [int(np.flatnonzero((points == k).all(axis=1))[0]) for k in kept]
    assert index[0] == 0
    expected = [0]
    for k in range(1, count):
        if np.hypot(*(points[k, :2] - points[expected[-1], :2])) >= step_m:
            expected.append(k)
    if len(expected) < 2:
        expected.append(count - 1)
    assert index == expected
