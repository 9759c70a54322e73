"""A small synthetic segment generator for the extraction tests (straight or curved road).

A 3-lane motorway with German markings (border 0 and 3 solid 0.30 m, borders 1-2 dashed
0.15 m, 6 m dash / 12 m gap), a 2.5 m shoulder right of border 3, verge, a guardrail left.
The reference line (middle of lane 1) is the road's own centre curve: ``t = 0`` by
definition. Points are drawn per 100 ms frame with a Livox-like ground density that falls
with range (range pdf ~ 1/r, 70 degree field of view), noise, per-point times; poses at
100 Hz; an extrinsic with a pitched sensor.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from lidar2xodr.model import (
    FloatArray,
    OsmEdge,
    Pass,
    PoseSeries,
    Segment,
    SegmentData,
    Transform,
)

LANE_W = 3.75
N_LANES = 3
BORDER_T = LANE_W / 2 - LANE_W * np.arange(N_LANES + 1)  # t of borders 0..3
BORDER_WIDTH = np.array([0.30, 0.15, 0.15, 0.30])
BORDER_SOLID = np.array([True, False, False, True])
SHOULDER_W = 2.5
SPEED_MPS = 30.0
NS = 1_000_000_000


@dataclass(frozen=True)
class Road:
    """Reference curve (middle of lane 1): start, heading, curvature; height profile."""

    x0_m: float = 2000.0
    y0_m: float = -1500.0
    heading0_rad: float = 0.7
    curvature_per_m: float = 0.0
    z0_m: float = 250.0
    grade: float = 0.01
    vertical_curvature_per_m: float = 0.0
    crossfall: float = 0.025

    def xy(self, s: FloatArray, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Map x, y and the road heading at (s, t)."""
        k, h0 = self.curvature_per_m, self.heading0_rad
        h = h0 + k * s
        if k == 0.0:
            x = self.x0_m + s * np.cos(h0) - t * np.sin(h0)
            y = self.y0_m + s * np.sin(h0) + t * np.cos(h0)
            return x, y, h
        r = 1.0 / k
        cx, cy = self.x0_m - r * np.sin(h0), self.y0_m + r * np.cos(h0)
        return cx + (r - t) * np.sin(h), cy - (r - t) * np.cos(h), h

    def st(self, x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Inverse of :meth:`xy`."""
        k, h0 = self.curvature_per_m, self.heading0_rad
        if k == 0.0:
            dx, dy = x - self.x0_m, y - self.y0_m
            return dx * np.cos(h0) + dy * np.sin(h0), -dx * np.sin(h0) + dy * np.cos(h0)
        r = 1.0 / k
        cx, cy = self.x0_m - r * np.sin(h0), self.y0_m + r * np.cos(h0)
        dx, dy = x - cx, y - cy
        sign = np.sign(r)
        h = np.arctan2(sign * dx, -sign * dy)
        h = h0 + np.mod(h - h0 + np.pi, 2 * np.pi) - np.pi
        return (h - h0) / k, r - sign * np.hypot(dx, dy)

    def z(self, s: FloatArray, t: FloatArray) -> FloatArray:
        sc = s - 100.0
        out: FloatArray = (
            self.z0_m
            + self.grade * s
            - self.vertical_curvature_per_m * sc * sc / 2
            + self.crossfall * t
        )
        return out

    def dz_ds(self, s: FloatArray) -> FloatArray:
        out: FloatArray = self.grade - self.vertical_curvature_per_m * (s - 100.0)
        return out


@dataclass(frozen=True)
class Scenario:
    road: Road = field(default_factory=Road)
    s_start_m: float = 0.0
    length_m: float = 150.0
    lane_t: Callable[[FloatArray], FloatArray] = field(default=lambda s: np.full_like(s, -LANE_W))
    points_per_s: float = 30_000.0
    range_max_m: float = 60.0
    worn_share: float = 0.0
    missing_share: float = 0.0
    hidden_borders: tuple[int, ...] = ()
    no_markings: bool = False
    truck_ahead: bool = False
    dash_phase_m: float = 5.0
    seed: int = 1


def lane_change(
    s_from: float, s_to: float, t_from: float, t_to: float
) -> Callable[..., FloatArray]:
    """Ego lateral position: a smooth cosine transition between two lane middles."""

    def lane_t(s: FloatArray) -> FloatArray:
        u = np.clip((s - s_from) / (s_to - s_from), 0.0, 1.0)
        out: FloatArray = t_from + (t_to - t_from) * (1 - np.cos(np.pi * u)) / 2
        return out

    return lane_t


def _ego(sc: Scenario, time_s: FloatArray) -> tuple[FloatArray, FloatArray]:
    """base_link positions (N, 3) and quaternions (N, 4) at times (s) since the pass start."""
    s = sc.s_start_m + SPEED_MPS * time_s
    t = sc.lane_t(s)
    x, y, h = sc.road.xy(s, t)
    ds = 0.1
    dt_ds = (sc.lane_t(s + ds) - sc.lane_t(s - ds)) / (2 * ds)
    yaw = h + np.arctan(dt_ds)
    pitch = -np.arctan(sc.road.dz_ds(s))
    roll = np.full_like(s, np.arctan(sc.road.crossfall))
    z = sc.road.z(s, t) + 0.35
    quat = Rotation.from_euler("ZYX", np.stack([yaw, pitch, roll], axis=1)).as_quat()
    return np.stack([x, y, z], axis=1), quat


EXTRINSIC = Transform(
    "base_link",
    "livox",
    np.array([1.8, 0.0, 1.4]),
    Rotation.from_euler("y", np.radians(4.0)).as_quat(),
)


def _paint(sc: Scenario, s: FloatArray, t: FloatArray, rng: np.random.Generator) -> FloatArray:
    """Diffuse reflectance fraction of each ground point."""
    refl = np.clip(rng.normal(0.08, 0.03, s.shape), 0.0, None)
    verge = (t > BORDER_T[0] + 1.0) | (t < BORDER_T[-1] - SHOULDER_W - 0.5)
    refl[verge] = np.clip(rng.normal(0.12, 0.04, int(verge.sum())), 0.0, None)
    if sc.no_markings:
        return refl
    dash_index = np.floor((s - sc.dash_phase_m) / 18.0).astype(np.int64)
    in_dash = np.mod(s - sc.dash_phase_m, 18.0) < 6.0
    state = np.random.default_rng(sc.seed + 99).random(4096)
    missing = state[np.mod(dash_index, 4096)] < sc.missing_share
    worn = (state[np.mod(dash_index, 4096)] >= sc.missing_share) & (
        state[np.mod(dash_index, 4096)] < sc.missing_share + sc.worn_share
    )
    for b in range(N_LANES + 1):
        if b in sc.hidden_borders:
            continue
        on = np.abs(t - BORDER_T[b]) <= BORDER_WIDTH[b] / 2
        if not BORDER_SOLID[b]:
            on &= in_dash & ~missing
        value = rng.normal(0.45, 0.06, s.shape)
        if not BORDER_SOLID[b]:
            faded = worn & (rng.random(s.shape) < 0.6)
            value = np.where(faded, rng.normal(0.15, 0.03, s.shape), value)
        refl = np.where(on, value, refl)
    return refl


def make_segment(sc: Scenario, segment_id: str = "1:0:f") -> SegmentData:
    """A SegmentData of one pass over ``sc.length_m`` of the scenario's road."""
    rng = np.random.default_rng(sc.seed)
    duration = sc.length_m / SPEED_MPS
    start_ns = 1_700_000_000 * NS
    pose_t = np.arange(-0.5, duration + 0.5 + 1e-9, 0.01)
    pose_pos, pose_q = _ego(sc, pose_t)
    n = int(sc.points_per_s * duration)
    time_s = np.sort(rng.uniform(0.0, duration, n))
    base_pos, base_q = _ego(sc, time_s)
    base_rot = Rotation.from_quat(base_q)
    sensor_pos = base_pos + base_rot.apply(EXTRINSIC.translation_m)
    yaw = base_rot.as_euler("ZYX")[:, 0]
    az = rng.uniform(-np.radians(35), np.radians(35), n)
    rng_m = 3.0 * (sc.range_max_m / 3.0) ** rng.random(n)
    gx = sensor_pos[:, 0] + rng_m * np.cos(yaw + az)
    gy = sensor_pos[:, 1] + rng_m * np.sin(yaw + az)
    s, t = sc.road.st(gx, gy)
    z = sc.road.z(s, t)
    beyond = np.maximum(0.0, np.abs(t - (BORDER_T[0] + BORDER_T[-1]) / 2) - 10.0)
    z = z - 0.3 * beyond  # sloped roadside below the road plane
    refl = _paint(sc, s, t, rng)
    pts = np.stack([gx, gy, z], axis=1) + rng.normal(0.0, 0.015, (n, 3))
    pts, refl, time_s = _clutter(sc, pts, refl=refl, time_s=time_s, s=s, t=t, rng=rng)
    pos_t, quat_t = _ego(sc, time_s)
    rot_t = Rotation.from_quat(quat_t) * Rotation.from_quat(EXTRINSIC.rotation_xyzw)
    sens_t = pos_t + Rotation.from_quat(quat_t).apply(EXTRINSIC.translation_m)
    xyz_sensor = rot_t.inv().apply(pts - sens_t)
    keep = xyz_sensor[:, 2] < 0.0
    intensity = np.clip(refl[keep] * 150.0, 0, 255).astype(np.float32)
    origin = Transform("map", "segment", pose_pos[50].copy(), pose_q[50].copy())
    edge = OsmEdge(
        way_id=1,
        index=0,
        forward=True,
        from_node=1,
        to_node=2,
        from_lat_deg=48.0,
        from_lon_deg=9.0,
        to_lat_deg=48.001,
        to_lon_deg=9.001,
        highway="motorway",
        lanes=N_LANES,
        shoulder_right=True,
        shoulder_left=False,
        country="DE",
    )
    end_ns = start_ns + int(duration * NS)
    segment = Segment(
        segment_id,
        edge,
        (Pass("synthetic.bag", start_ns, end_ns),),
        sc.length_m,
        origin,
        30.0,
    )
    poses = PoseSeries((start_ns + np.round(pose_t * NS)).astype(np.int64), pose_pos, pose_q)
    return SegmentData(
        segment,
        poses,
        EXTRINSIC,
        xyz_sensor[keep].astype(np.float32),
        intensity,
        (start_ns + np.round(time_s[keep] * NS)).astype(np.int64),
    )


def _clutter(
    sc: Scenario,
    pts: FloatArray,
    *,
    refl: FloatArray,
    time_s: FloatArray,
    s: FloatArray,
    t: FloatArray,
    rng: np.random.Generator,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Guardrail left of the road (bright, above ground); optional truck shadow and body."""
    rail = rng.random(pts.shape[0]) < 0.03
    rail_pts = pts[rail].copy()
    rs, _ = sc.road.st(rail_pts[:, 0], rail_pts[:, 1])
    gx, gy, _ = sc.road.xy(rs, np.full_like(rs, BORDER_T[0] + 1.5))
    rail_pts[:, 0], rail_pts[:, 1] = gx, gy
    rail_pts[:, 2] = sc.road.z(rs, np.full_like(rs, BORDER_T[0] + 1.5)) + rng.uniform(
        0.5, 0.8, rs.shape
    )
    keep = np.ones(pts.shape[0], dtype=bool)
    extra_p, extra_r, extra_t = [rail_pts], [np.full(rail_pts.shape[0], 0.6)], [time_s[rail]]
    if sc.truck_ahead:
        ego_s = sc.s_start_m + SPEED_MPS * time_s
        shadow = (s > ego_s + 15.0) & (s < ego_s + 45.0) & (np.abs(t - 0.0) < 1.8)
        keep &= ~shadow
        body = rng.random(pts.shape[0]) < 0.02
        bs = ego_s[body] + 15.0
        bt = rng.uniform(-1.2, 1.2, bs.shape)
        bx, by, _ = sc.road.xy(bs, bt)
        bz = sc.road.z(bs, bt) + rng.uniform(0.4, 1.0, bs.shape)
        extra_p.append(np.stack([bx, by, bz], axis=1))
        extra_r.append(np.full(bs.shape[0], 0.9))
        extra_t.append(time_s[body])
    all_p = np.concatenate([pts[keep], *extra_p])
    all_r = np.concatenate([refl[keep], *extra_r])
    all_t = np.concatenate([time_s[keep], *extra_t])
    order = np.argsort(all_t, kind="stable")
    return all_p[order], all_r[order], all_t[order]


def reference_error(road: Road, reference_m: FloatArray) -> FloatArray:
    """Lateral distance (N,) of map-frame reference points to the true reference line."""
    _, t = road.st(reference_m[:, 0], reference_m[:, 1])
    return t
