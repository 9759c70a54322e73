"""A Livox-like LiDAR: non-repetitive scan, every point cast at its own time (paper III-A).

Scan patterns (sensor frame x forward, y left, z up):

- ``"mid70"``: one laser behind two counter-rotating prisms, a rosette: the deflection is
  the sum of two equal phasors of incommensurate frequencies, filling a 70.4° circular field
  of view more densely the longer one integrates; 100 000 points/s.
- ``"horizon"``: six lasers, each on a Lissajous figure of incommensurate frequencies over
  81.7° × 25.1°; 240 000 points/s.

Each ray leaves the sensor at its own time: the vehicle pose is interpolated per point (at
32 m/s a 100 ms frame spans 3.2 m), the sensor pose is base_link ∘ extrinsic. The ray is
cast against the road surface (iterated ray–surface intersection: tangent plane, project,
correct), the guardrails (vertical strips at constant t) and the traffic (oriented boxes);
the nearest hit wins. Then dropout (range, incidence, reflectivity), range noise, and the
Livox reflectivity convention (0-150 diffuse 0-100 %, 151-255 retro-reflective). Rays that
hit nothing within range return no point, as on a real Livox.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import NDArray

from lidar2xodr.errors import InputError
from lidar2xodr.model import FloatArray, IntArray, LidarFrame, Transform

if TYPE_CHECKING:
    from lidar2xodr.simulation.drive import EgoTruth, GuardrailLike, RoadLike
    from lidar2xodr.simulation.traffic import TrafficTruth

log = logging.getLogger(__name__)

SensorName = Literal["mid70", "horizon"]
LIDAR_FRAME_ID = "livox_frame"
ROOF_FRAME_ID = "roof_link"
_ROOF_TO_SENSOR_Z_M = 0.12
_FAR = np.inf
_UNDERBODY_M = 0.25  # height of a car's bumper bottom / tyre shoulder
_UNDERBODY_REFLECTIVITY = 6.0  # tyre rubber, underbody (Livox 0-150 = 0-100 % diffuse)
_TERRAIN_MARGIN_M = 5.0
_DIFF_STEP_M = 0.05
_RAIL_TOLERANCE_M = 1e-4
_MAX_GRADE = 0.08


@dataclass(frozen=True, slots=True)
class SensorSpec:
    """Scan geometry of one Livox model: field of view (deg), points/s, lasers."""

    points_per_s: float
    fov_h_deg: float
    fov_v_deg: float
    circular: bool
    lasers: int
    freq_a_hz: float
    freq_b_hz: float


SENSORS: dict[str, SensorSpec] = {
    # Mid-70: 70.4° circular FoV, 100 k points/s (Livox Mid-70 data sheet).
    "mid70": SensorSpec(100_000.0, 70.4, 70.4, True, 1, 129.7, -83.3),
    # Horizon: 81.7° × 25.1°, 240 k points/s, 6 lasers (Livox Horizon data sheet).
    "horizon": SensorSpec(240_000.0, 81.7, 25.1, False, 6, 11.93, 71.7),
}


@dataclass(frozen=True, slots=True)
class LidarParams:
    """The simulated LiDAR and its mounting (base_link <- sensor: ``mount_xyz_m``, pitched
    down by ``pitch_down_deg``).

    Dropout: a diffuse target of 10 % reflectivity seen head-on returns at 50 % probability
    at ``range_10pct_m``; the received power scales with reflectivity · cos(incidence)^
    ``incidence_exponent`` / range²; ``detect_sharpness`` shapes the transition; on top a
    ``base_dropout`` fraction is lost at random. Guardrails: the beam is the top
    ``guardrail_beam_m`` of the strip (posts below are not modelled).
    """

    sensor: SensorName = "mid70"
    rate_hz: float = 10.0
    mount_xyz_m: tuple[float, float, float] = (1.6, 0.0, 1.7)
    pitch_down_deg: float = 12.0
    range_sigma_m: float = 0.02
    max_range_m: float = 120.0
    min_range_m: float = 0.5
    ground_iterations: int = 5
    ground_tolerance_m: float = 1e-4
    range_10pct_m: float = 90.0
    incidence_exponent: float = 0.5
    detect_sharpness: float = 4.0
    base_dropout: float = 0.01
    guardrail_beam_m: float = 0.35
    guardrail_reflectivity: tuple[float, float] = (40.0, 80.0)


@dataclass(frozen=True, slots=True)
class RayHits:
    """Nearest hit per ray so far: range along the unit ray, reflectivity, cos(incidence)."""

    range_m: FloatArray
    reflectivity: FloatArray
    cos_incidence: FloatArray


# --------------------------------------------------------------------------- mounting
def spec_of(params: LidarParams) -> SensorSpec:
    """The :class:`SensorSpec` of ``params.sensor``."""
    try:
        return SENSORS[params.sensor]
    except KeyError:
        msg = f"unknown LiDAR sensor {params.sensor!r} (choose from {sorted(SENSORS)})"
        raise InputError(msg) from None


def mount_transforms(params: LidarParams) -> tuple[Transform, Transform]:
    """The ``/tf_static`` chain base_link -> roof_link -> livox_frame."""
    x, y, z = params.mount_xyz_m
    half = np.deg2rad(params.pitch_down_deg) / 2
    roof = Transform(
        "base_link",
        ROOF_FRAME_ID,
        np.array([x, y, z - _ROOF_TO_SENSOR_Z_M]),
        np.array([0.0, 0.0, 0.0, 1.0]),
    )
    sensor = Transform(
        ROOF_FRAME_ID,
        LIDAR_FRAME_ID,
        np.array([0.0, 0.0, _ROOF_TO_SENSOR_Z_M]),
        np.array([0.0, np.sin(half), 0.0, np.cos(half)]),
    )
    return roof, sensor


def extrinsic(params: LidarParams) -> Transform:
    """base_link <- livox_frame (the composed chain)."""
    roof, sensor = mount_transforms(params)
    return roof @ sensor


def frame_stamps(ego: EgoTruth, params: LidarParams) -> IntArray:
    """Start stamps (ns) of every full LiDAR frame within the ego drive."""
    period_ns = round(1e9 / params.rate_hz)
    start, end = int(ego.time_ns[0]), int(ego.time_ns[-1])
    return np.arange(start, end - period_ns + 1, period_ns, dtype=np.int64)


# --------------------------------------------------------------------------- scan pattern
def scan_directions(params: LidarParams, scan_time_s: FloatArray) -> tuple[FloatArray, IntArray]:
    """Unit ray directions (N, 3) in the sensor frame and laser index (N,) of each firing.

    ``scan_time_s``: (N,) time since the sensor started (the pattern never repeats).
    For several lasers, consecutive entries are the lasers of one firing.
    """
    spec = spec_of(params)
    t = np.asarray(scan_time_s, dtype=np.float64)
    if spec.circular:
        return _rosette(spec, t), np.zeros(t.size, dtype=np.int64)
    laser = np.arange(t.size, dtype=np.int64) % spec.lasers
    return _lissajous(spec, t, laser), laser


def _rosette(spec: SensorSpec, t: FloatArray) -> FloatArray:
    """Two counter-rotating prisms: deflection (a·e^{iωa t} + a·e^{iωb t}) within the cone."""
    radius = np.deg2rad(spec.fov_h_deg) / 2
    phase_a = 2 * np.pi * spec.freq_a_hz * t
    phase_b = 2 * np.pi * spec.freq_b_hz * t
    dy = (np.cos(phase_a) + np.cos(phase_b)) * radius / 2
    dz = (np.sin(phase_a) + np.sin(phase_b)) * radius / 2
    polar = np.hypot(dy, dz)
    azim = np.arctan2(dz, dy)
    return np.stack(
        [np.cos(polar), np.sin(polar) * np.cos(azim), np.sin(polar) * np.sin(azim)], axis=1
    )


def _lissajous(spec: SensorSpec, t: FloatArray, laser: IntArray) -> FloatArray:
    """Horizon-like: each laser on a Lissajous figure, lasers phase-shifted vertically."""
    half_h = np.deg2rad(spec.fov_h_deg) / 2
    half_v = np.deg2rad(spec.fov_v_deg) / 2
    azimuth = half_h * np.sin(2 * np.pi * spec.freq_a_hz * t)
    shift = 2 * np.pi * laser / spec.lasers
    elevation = half_v * np.sin(2 * np.pi * spec.freq_b_hz * t + shift)
    return np.stack(
        [
            np.cos(elevation) * np.cos(azimuth),
            np.cos(elevation) * np.sin(azimuth),
            np.sin(elevation),
        ],
        axis=1,
    )


def in_field_of_view(params: LidarParams, xyz_sensor_m: FloatArray) -> NDArray[np.bool_]:
    """Mask (N,) of sensor-frame points inside the sensor's field of view (any range)."""
    spec = spec_of(params)
    p = np.atleast_2d(np.asarray(xyz_sensor_m, dtype=np.float64))
    if spec.circular:
        polar = np.arctan2(np.hypot(p[:, 1], p[:, 2]), p[:, 0])
        return np.asarray(polar <= np.deg2rad(spec.fov_h_deg) / 2)
    azimuth = np.arctan2(p[:, 1], p[:, 0])
    elevation = np.arctan2(p[:, 2], np.hypot(p[:, 0], p[:, 1]))
    return np.asarray(
        (np.abs(azimuth) <= np.deg2rad(spec.fov_h_deg) / 2)
        & (np.abs(elevation) <= np.deg2rad(spec.fov_v_deg) / 2)
        & (p[:, 0] > 0)
    )


# --------------------------------------------------------------------------- one frame
def simulate_frame(
    road: RoadLike,
    ego: EgoTruth,
    traffic: TrafficTruth | None,
    params: LidarParams,
    rng: np.random.Generator,
    *,
    stamp_ns: int,
) -> tuple[LidarFrame, int]:
    """One LiDAR frame starting at ``stamp_ns`` and the number of rays cast.

    Recipe: point times and scan directions; per-point sensor pose; nearest hit over ground,
    guardrails and vehicles; dropout; range noise; points in the sensor frame.
    """
    spec = spec_of(params)
    time_ns = _point_times(spec, params, stamp_ns)
    scan_s = (time_ns - ego.time_ns[0]).astype(np.float64) * 1e-9
    dirs_sensor, _ = scan_directions(params, scan_s)
    base_pos, base_rot = ego.pose_at(time_ns)
    origin, dirs = rays_in_map(base_pos, base_rot, params, dirs_sensor)
    hits = cast_ground(
        road,
        params,
        rng,
        origin=origin,
        dirs=dirs,
        plane_point=base_pos,
        plane_normal=base_rot[:, :, 2],
    )
    for rail in road.guardrails():
        rail_hits = cast_guardrail(
            road,
            rail,
            params,
            rng,
            origin=origin,
            dirs=dirs,
            nearer_m=hits.range_m,
            ground_z_m=base_pos[:, 2],
        )
        hits = _nearest(hits, rail_hits)
    if traffic is not None:
        car_hits = cast_vehicles(traffic, params, rng, time_ns=time_ns, origin=origin, dirs=dirs)
        hits = _nearest(hits, car_hits)
    keep = np.isfinite(hits.range_m) & (hits.range_m >= params.min_range_m)
    keep &= hits.range_m <= params.max_range_m
    prob = return_probability(hits.reflectivity, hits.cos_incidence, hits.range_m, params)
    keep &= rng.random(time_ns.size) < np.where(keep, prob, 0.0)
    rng_m = hits.range_m[keep] + rng.normal(0.0, params.range_sigma_m, int(keep.sum()))
    xyz = dirs_sensor[keep] * rng_m[:, None]
    frame = LidarFrame(
        stamp_ns=int(stamp_ns),
        xyz_sensor_m=xyz.astype(np.float32),
        intensity=np.clip(hits.reflectivity[keep], 0, 255).astype(np.float32),
        time_ns=time_ns[keep],
        frame_id=LIDAR_FRAME_ID,
        has_point_time=True,
    )
    return frame, int(time_ns.size)


def _point_times(spec: SensorSpec, params: LidarParams, stamp_ns: int) -> IntArray:
    """Absolute time (ns) of every ray of the frame; the lasers of a firing share a time."""
    firings = round(spec.points_per_s / spec.lasers / params.rate_hz)
    offsets = np.round(np.arange(firings) * 1e9 * spec.lasers / spec.points_per_s)
    return np.repeat(int(stamp_ns) + offsets.astype(np.int64), spec.lasers)


def rays_in_map(
    base_pos: FloatArray, base_rot: FloatArray, params: LidarParams, dirs_sensor: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Ray origins and unit directions (N, 3) in the map frame from the base_link pose of
    each ray (positions (N, 3), rotations (N, 3, 3) map <- base_link)."""
    mount = extrinsic(params)
    mount_rot = mount.matrix()[:3, :3]
    origin = base_pos + np.einsum("nij,j->ni", base_rot, mount.translation_m)
    dirs = np.einsum("nij,nj->ni", base_rot, dirs_sensor @ mount_rot.T)
    return origin, dirs


def _nearest(a: RayHits, b: RayHits) -> RayHits:
    """Per ray the nearer of two hit sets."""
    take = b.range_m < a.range_m
    return RayHits(
        np.where(take, b.range_m, a.range_m),
        np.where(take, b.reflectivity, a.reflectivity),
        np.where(take, b.cos_incidence, a.cos_incidence),
    )


def return_probability(
    reflectivity: FloatArray, cos_incidence: FloatArray, range_m: FloatArray, params: LidarParams
) -> FloatArray:
    """Probability (N,) that a hit returns a point (range, incidence, reflectivity).

    Received power ∝ ρ · cos(θ)^k / r², ρ the diffuse reflectance (Livox 0-150 ↔ 0-100 %,
    above 150 retro-reflective and far brighter); 50 % at the power of a 10 % target at
    ``range_10pct_m`` head-on.
    """
    refl = np.asarray(reflectivity, dtype=np.float64)
    rho = np.where(refl <= 150, refl / 150, 1 + (refl - 150) / 10)
    cos_inc = np.clip(np.abs(np.asarray(cos_incidence, dtype=np.float64)), 1e-6, 1)
    r = np.maximum(np.asarray(range_m, dtype=np.float64), 1e-3)
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        power = np.maximum(rho, 1e-9) * cos_inc**params.incidence_exponent / r**2
        ratio = (0.1 / params.range_10pct_m**2) / power
        detect = 1 / (1 + ratio**params.detect_sharpness)
    return np.asarray(np.nan_to_num(detect) * (1 - params.base_dropout), dtype=np.float64)


# --------------------------------------------------------------------------- ground
def cast_ground(
    road: RoadLike,
    params: LidarParams,
    rng: np.random.Generator,
    *,
    origin: FloatArray,
    dirs: FloatArray,
    plane_point: FloatArray,
    plane_normal: FloatArray,
) -> RayHits:
    """Ray–surface hits: start on the tangent plane (``plane_point``, ``plane_normal``, (N, 3):
    the vehicle's ground point and up axis), then repeat (project the point onto the surface,
    intersect the tangent plane there) until the point is within ``ground_tolerance_m`` of
    the surface height.

    Rays that do not meet the start plane are tried at ``max_range_m`` unless they are there
    higher than any terrain could rise (10 % + 5 m above the vehicle's ground).
    """
    n = origin.shape[0]
    lam = _plane_hit(origin, dirs, plane_point, plane_normal)
    far = ~np.isfinite(lam)
    lam = np.where(far, params.max_range_m, np.minimum(lam, 2 * params.max_range_m))
    end_z = origin[:, 2] + lam * dirs[:, 2]
    plausible = end_z < plane_point[:, 2] + 0.1 * lam + _TERRAIN_MARGIN_M
    s = np.zeros(n)
    t = np.zeros(n)
    base = np.zeros((n, 3))
    done = np.zeros(n, dtype=bool)
    active = np.flatnonzero(~far | plausible)
    for _ in range(params.ground_iterations + 1):
        if active.size == 0:
            break
        p = origin[active] + lam[active, None] * dirs[active]
        s_a, t_a = road.to_st(p[:, 0], p[:, 1])
        surface = road.from_st(s_a, t_a)
        s[active], t[active], base[active] = s_a, t_a, surface
        ok = np.abs(p[:, 2] - surface[:, 2]) < params.ground_tolerance_m
        done[active[ok]] = True
        active = active[~ok]
        normal = _normal(road, s[active], t[active], base[active])
        step = _plane_hit(origin[active], dirs[active], base[active], normal)
        lam[active] = step
        active = active[np.isfinite(step) & (step <= 2 * params.max_range_m)]
    done &= (lam > 0) & (lam <= params.max_range_m)
    range_m = np.where(done, lam, _FAR)
    refl = np.zeros(n)
    cos_inc = np.zeros(n)
    if done.any():
        normal = _normal(road, s[done], t[done], base[done])
        cos_inc[done] = -np.sum(normal * dirs[done], axis=1)
        refl[done] = road.ground_reflectivity(s[done], t[done], rng)
    return RayHits(range_m, refl, cos_inc)


def _normal(road: RoadLike, s: FloatArray, t: FloatArray, base: FloatArray) -> FloatArray:
    """Upward unit surface normals (N, 3) by forward differences from the surface points
    ``base`` = road.from_st(s, t) (two road evaluations instead of four)."""
    if s.size == 0:
        return np.zeros((0, 3))
    along = road.from_st(s + _DIFF_STEP_M, t) - base
    across = road.from_st(s, t + _DIFF_STEP_M) - base
    normal = np.cross(along, across)
    return np.asarray(normal / np.linalg.norm(normal, axis=1, keepdims=True))


def _plane_hit(
    origin: FloatArray, dirs: FloatArray, point: FloatArray, normal: FloatArray
) -> FloatArray:
    """Ray parameter (N,) where each ray meets the plane through ``point`` with ``normal``;
    inf for rays not descending onto the plane (from its upper side)."""
    denom = np.sum(dirs * normal, axis=1)
    num = np.sum((point - origin) * normal, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = num / denom
    return np.where((denom < -1e-9) & (lam > 0), lam, _FAR)


# --------------------------------------------------------------------------- guardrails
def cast_guardrail(
    road: RoadLike,
    rail: GuardrailLike,
    params: LidarParams,
    rng: np.random.Generator,
    *,
    origin: FloatArray,
    dirs: FloatArray,
    nearer_m: FloatArray,
    ground_z_m: FloatArray,
) -> RayHits:
    """Hits on one guardrail beam: Newton on the lateral offset t(ray) = rail.t_m.

    Only rays that could cross the rail line before their current nearest hit and at about
    the rail's height (``ground_z_m``: (N,) the vehicle's ground height) are tested; the
    horizontal rail normal is taken at the frame start (the iteration corrects for it).
    """
    n = origin.shape[0]
    none = RayHits(np.full(n, _FAR), np.zeros(n), np.zeros(n))
    s0, t0 = road.to_st(origin[:1, 0], origin[:1, 1])
    if s0[0] < rail.s_start_m - params.max_range_m or s0[0] > rail.s_end_m:
        return none
    hdg = road.reference(s0)[3]
    lateral = dirs @ np.array([-np.sin(hdg[0]), np.cos(hdg[0]), 0.0])
    with np.errstate(divide="ignore", invalid="ignore"):
        guess = (rail.t_m - t0[0]) / lateral
    towards = (lateral * np.sign(rail.t_m - t0[0]) > 1e-3) & (guess > 0)
    reach = np.minimum(nearer_m, params.max_range_m)
    z_guess = origin[:, 2] + guess * dirs[:, 2]
    margin = _MAX_GRADE * guess + 1.0
    level = (z_guess < ground_z_m + rail.height_m + margin) & (z_guess > ground_z_m - margin)
    cand = np.flatnonzero(towards & (guess < reach + 5.0) & level)
    lam_c, s_c, t_c = _newton_on_rail(
        road, rail, origin=origin[cand], dirs=dirs[cand], guess=guess[cand], lateral=lateral[cand]
    )
    p = origin[cand] + lam_c[:, None] * dirs[cand]
    ok = (np.abs(t_c - rail.t_m) < 0.01) & (s_c >= rail.s_start_m) & (s_c <= rail.s_end_m)
    ok &= (lam_c > 0) & (lam_c < reach[cand])
    top = np.full(cand.size, -np.inf)
    top[ok] = road.surface_z(s_c[ok], np.full(int(ok.sum()), rail.t_m)) + rail.height_m
    ok &= (p[:, 2] <= top) & (p[:, 2] >= top - params.guardrail_beam_m)
    hit = cand[ok]
    none.range_m[hit] = lam_c[ok]
    low, high = params.guardrail_reflectivity
    none.reflectivity[hit] = rng.uniform(low, high, hit.size)
    none.cos_incidence[hit] = np.abs(lateral[hit])
    return none


def _newton_on_rail(
    road: RoadLike,
    rail: GuardrailLike,
    *,
    origin: FloatArray,
    dirs: FloatArray,
    guess: FloatArray,
    lateral: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Ray parameter and (s, t) where each ray reaches t = rail.t_m (Newton on t(λ), slope
    ``lateral`` = d·left). After the first step, rays far above or below the rail (1 m
    beyond its beam at the rail's true ground height) are given up: they cannot hit it."""
    lam = guess.copy()
    s = np.zeros(lam.size)
    t = np.full(lam.size, np.inf)
    todo = np.arange(lam.size)
    for step in range(4):
        if todo.size == 0:
            break
        p = origin[todo] + lam[todo, None] * dirs[todo]
        s[todo], t[todo] = road.to_st(p[:, 0], p[:, 1])
        if step == 0:
            top = road.surface_z(s[todo], np.full(todo.size, rail.t_m)) + rail.height_m
            near = (p[:, 2] < top + 1.0) & (p[:, 2] > top - rail.height_m - 1.0)
            t[todo[~near]] = np.inf
            todo = todo[near]
        residual = rail.t_m - t[todo]
        moving = np.abs(residual) >= _RAIL_TOLERANCE_M
        lam[todo[moving]] += residual[moving] / lateral[todo[moving]]
        todo = todo[moving]
    return lam, s, t


# --------------------------------------------------------------------------- vehicles
def cast_vehicles(
    traffic: TrafficTruth,
    params: LidarParams,
    rng: np.random.Generator,
    *,
    time_ns: IntArray,
    origin: FloatArray,
    dirs: FloatArray,
) -> RayHits:
    """Nearest hit on the traffic's oriented boxes (positions interpolated per point)."""
    n = time_ns.size
    best = RayHits(np.full(n, _FAR), np.zeros(n), np.zeros(n))
    mid = int(time_ns[n // 2])
    for index in traffic.near(mid, origin[n // 2], params.max_range_m):
        centre, yaw = traffic.box_pose_at(index, time_ns)
        size = traffic.vehicles[index].size_m
        lam, refl, cos_inc = _box_hits(centre, yaw, size, origin, dirs)
        refl = np.where(refl < 0, traffic.vehicles[index].body_reflectivity, refl)
        refl = refl + rng.normal(0.0, 2.0, n)
        best = _nearest(best, RayHits(lam, np.clip(refl, 1, 255), cos_inc))
    return best


def _box_hits(
    centre: FloatArray, yaw: FloatArray, size: FloatArray, origin: FloatArray, dirs: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Slab test against boxes (centre (N, 3), yaw (N,) about map z, size l, w, h).

    Returns ray parameter (inf = miss), reflectivity (-1 = body colour; number plates and
    lights on the front / rear faces retro-reflective) and cos(incidence).
    """
    c, sn = np.cos(yaw), np.sin(yaw)
    rel = origin - centre
    o_b = np.column_stack(
        [c * rel[:, 0] + sn * rel[:, 1], -sn * rel[:, 0] + c * rel[:, 1], rel[:, 2]]
    )
    d_b = np.column_stack(
        [c * dirs[:, 0] + sn * dirs[:, 1], -sn * dirs[:, 0] + c * dirs[:, 1], dirs[:, 2]]
    )
    d_b = np.where(np.abs(d_b) < 1e-12, 1e-12, d_b)
    half = np.asarray(size, dtype=np.float64) / 2
    t1 = (-half - o_b) / d_b
    t2 = (half - o_b) / d_b
    near = np.minimum(t1, t2)
    t_near = near.max(axis=1)
    t_far = np.maximum(t1, t2).min(axis=1)
    hit = (t_near <= t_far) & (t_near > 0)
    axis = near.argmax(axis=1)
    lam = np.where(hit, t_near, _FAR)
    local = o_b + np.where(hit, t_near, 0.0)[:, None] * d_b
    cos_inc = np.abs(d_b[np.arange(origin.shape[0]), axis])
    refl = np.where(hit & (axis == 0), _face_reflectivity(local, half), -1.0)
    # below the bumpers a vehicle shows tyres and a dark underbody, never its paint: a bright
    # body down to the road would leave a marking-like smear along the lead vehicle's lane
    low = local[:, 2] + half[2] < _UNDERBODY_M
    refl = np.where(hit & low, _UNDERBODY_REFLECTIVITY, refl)
    return lam, refl, cos_inc


def _face_reflectivity(local: FloatArray, half: FloatArray) -> FloatArray:
    """Front / rear face: plate (centre, 0.30–0.45 m high) ~220, lights (outer 0.3 m,
    0.65–0.95 m high) ~180, elsewhere -1 (body colour)."""
    height = local[:, 2] + half[2]
    plate = (np.abs(local[:, 1]) < 0.26) & (height > 0.30) & (height < 0.45)
    lights = (np.abs(local[:, 1]) > half[1] - 0.30) & (height > 0.65) & (height < 0.95)
    return np.where(plate, 220.0, np.where(lights, 180.0, -1.0))
