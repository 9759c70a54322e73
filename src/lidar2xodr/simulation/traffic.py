"""Other vehicles on the carriageway and the object list a series sensor reports (issue 3).

Cars and trucks of realistic sizes drive on the lanes at their own desired speeds with the
Intelligent Driver Model (IDM) behind whatever is ahead of them with lateral overlap, the
ego included. The ego does not react to traffic, so a vehicle the ego closes in on speeds up
and moves over, and as a last resort is kept about ``min_gap_m`` clear (the clamp uses the
leaders found before each 0.1 s step, so a gap may fall short by up to ~1 m for one step).
A share of the vehicles makes one lane change (quintic lateral S-curve in time) when the
target lane is free. Vehicles are placed by a meeting time with the ego (see ``_spawn``).

The object list (``vision_msgs/Detection3DArray`` in the bag) holds the vehicles whose box
centre lies in the LiDAR's field of view within ``object_range_m``, in base_link.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from lidar2xodr.errors import InputError
from lidar2xodr.model import DetectedObject, FloatArray, IntArray
from lidar2xodr.simulation.drive import smoothstep
from lidar2xodr.simulation.lidar import LidarParams, extrinsic, in_field_of_view

if TYPE_CHECKING:
    from lidar2xodr.simulation.drive import EgoTruth, RoadLike

log = logging.getLogger(__name__)

_KMH = 1.0 / 3.6
EGO_LENGTH_M = 4.8
EGO_WIDTH_M = 1.9
EGO_CENTRE_AHEAD_M = 1.4  # box centre ahead of base_link (rear axle)


@dataclass(frozen=True, slots=True)
class TrafficParams:
    """Traffic density, speeds and behaviour (IDM: Treiber et al. 2000)."""

    vehicles_per_km: float = 4.0
    speed_kmh_range: tuple[float, float] = (80.0, 130.0)
    lane_change_prob: float = 0.3
    truck_fraction: float = 0.2
    truck_speed_kmh: tuple[float, float] = (80.0, 90.0)
    rate_hz: float = 10.0
    min_gap_m: float = 5.0
    idm_gap_m: float = 10.0
    idm_headway_s: float = 1.2
    idm_accel_mps2: float = 1.5
    idm_decel_mps2: float = 2.0
    lane_change_duration_s: float = 5.0
    lane_change_gap_m: float = 30.0
    object_range_m: float = 100.0


@dataclass(frozen=True, slots=True)
class VehicleTruth:
    """One vehicle. ``size_m``: (3,) length, width, height. Per time of the traffic grid:
    ``s_m``, ``t_m`` (M,) road coordinates of the box centre; ``position_m`` (M, 3) ground
    point below the box centre (map); ``yaw_rad`` (M,) map heading; ``velocity_mps`` (M, 3)
    map; ``active`` (M,) on the road (rendered and reported)."""

    track_id: str
    class_name: str
    size_m: FloatArray
    body_reflectivity: float
    s_m: FloatArray
    t_m: FloatArray
    position_m: FloatArray
    yaw_rad: FloatArray
    velocity_mps: FloatArray
    active: NDArray[np.bool_]


@dataclass(frozen=True, slots=True)
class TrafficTruth:
    """All vehicles on a common time grid ``time_ns`` (M,) int64."""

    time_ns: IntArray
    vehicles: tuple[VehicleTruth, ...]

    def near(self, time_ns: int, point_m: FloatArray, radius_m: float) -> list[int]:
        """Indices of vehicles active at ``time_ns`` within ``radius_m`` (+ their length)."""
        k = self.index_at(time_ns)
        found = []
        for i, veh in enumerate(self.vehicles):
            reach = radius_m + float(veh.size_m[0])
            if veh.active[k] and np.linalg.norm(veh.position_m[k] - point_m) <= reach:
                found.append(i)
        return found

    def box_pose_at(self, index: int, time_ns: IntArray) -> tuple[FloatArray, FloatArray]:
        """Box centres (N, 3) and yaws (N,) of vehicle ``index`` at ``time_ns`` (linear)."""
        veh = self.vehicles[index]
        t = np.asarray(time_ns, dtype=np.float64)
        grid = self.time_ns.astype(np.float64)
        centre = np.column_stack([np.interp(t, grid, veh.position_m[:, i]) for i in range(3)])
        centre[:, 2] += float(veh.size_m[2]) / 2
        yaw = np.interp(t, grid, np.unwrap(veh.yaw_rad))
        return centre, yaw

    def index_at(self, time_ns: int) -> int:
        """Index of the grid time nearest at or after ``time_ns`` (clamped)."""
        k = int(np.searchsorted(self.time_ns, time_ns))
        return min(max(k, 0), self.time_ns.size - 1)


# --------------------------------------------------------------------------- simulation
@dataclass(slots=True)
class _State:
    """Mutable per-vehicle state of the traffic loop (arrays over vehicles)."""

    s: FloatArray
    v: FloatArray
    v0: FloatArray
    length: FloatArray
    width: FloatArray
    lane_from: IntArray
    lane_to: IntArray
    change_start_s: FloatArray
    change_wish_s: FloatArray


def simulate_traffic(
    road: RoadLike, ego: EgoTruth, params: TrafficParams, rng: np.random.Generator
) -> TrafficTruth:
    """Traffic around the ego drive on a ``params.rate_hz`` grid (see module docstring)."""
    low, high = params.speed_kmh_range
    if not 0 < low <= high or params.vehicles_per_km < 0:
        msg = f"traffic parameters invalid: speed {params.speed_kmh_range} km/h"
        raise InputError(msg)
    step_ns = round(1e9 / params.rate_hz)
    time_ns = np.arange(int(ego.time_ns[0]), int(ego.time_ns[-1]) + step_ns, step_ns)
    count = round(params.vehicles_per_km * road.length_m / 1000)
    state, sizes, classes = _spawn(road, ego, params, rng, count)
    ego_s, ego_t = ego.st_at(time_ns)
    ego_v = np.interp(time_ns.astype(np.float64), ego.time_ns.astype(np.float64), ego.speed_mps)
    dt = 1.0 / params.rate_hz
    s_hist = np.zeros((time_ns.size, count))
    t_hist = np.zeros((time_ns.size, count))
    for k in range(time_ns.size):
        now = k * dt
        t_now = _lateral(road, state, now, params)
        s_hist[k], t_hist[k] = state.s, t_now
        ego_box = (ego_s[k] + EGO_CENTRE_AHEAD_M, ego_t[k], ego_v[k])
        _plan_lane_changes(road, state, t_now=t_now, now_s=now, ego_box=ego_box, params=params)
        _step(state, t_now, ego_box, params, dt)
    vehicles = _trajectories(
        road, time_ns, s_hist=s_hist, t_hist=t_hist, sizes=sizes, classes=classes, rng=rng
    )
    log.info("traffic: %d vehicles over %d steps", count, time_ns.size)
    return TrafficTruth(time_ns.astype(np.int64), vehicles)


def _spawn(
    road: RoadLike, ego: EgoTruth, params: TrafficParams, rng: np.random.Generator, count: int
) -> tuple[_State, FloatArray, list[str]]:
    """Initial positions, chosen by a meeting time with the ego: each vehicle, at its own
    speed, would be level with the ego at a random time of the drive, in another lane than
    the ego's then (motorway overtaking). Vehicles may start before the road (s < 0) and
    enter later. Same-lane vehicles start clear of each other."""
    trucks = rng.random(count) < params.truck_fraction
    sizes = np.column_stack(
        [
            np.where(trucks, rng.uniform(12.0, 16.5, count), rng.uniform(4.2, 5.0, count)),
            np.where(trucks, 2.55, rng.uniform(1.75, 1.95, count)),
            np.where(trucks, rng.uniform(3.5, 4.0, count), rng.uniform(1.4, 1.6, count)),
        ]
    )
    speed = rng.uniform(*params.speed_kmh_range, count)
    speed = np.where(trucks, rng.uniform(*params.truck_speed_kmh, count), speed) * _KMH
    s = np.zeros(count)
    lanes = np.ones(count, dtype=np.int64)
    elapsed_s = (ego.time_ns - ego.time_ns[0]).astype(np.float64) * 1e-9
    placed: list[tuple[float, int, float]] = [(float(ego.s_m[0]), _lane_at(road, ego, 0), 5.0)]
    for i in range(count):
        for _ in range(100):
            k = int(rng.integers(0, len(ego)))
            s_i = float(ego.s_m[k] - speed[i] * elapsed_s[k])
            s_meet = ego.s_m[k : k + 1]
            choices = list(range(1, int(road.lane_count(s_meet)[0]) + 1))
            if len(choices) > 1:
                choices.remove(_lane_at(road, ego, k))
            lane = int(rng.choice(choices))
            clear = all(
                lane != other or abs(s_i - s_o) > 2 * params.lane_change_gap_m + size_o
                for s_o, other, size_o in placed
            )
            if clear:
                break
        s[i], lanes[i] = s_i, lane
        placed.append((s_i, lane, float(sizes[i, 0])))
    duration_s = float(ego.time_ns[-1] - ego.time_ns[0]) * 1e-9
    wish = np.where(rng.random(count) < params.lane_change_prob, 1.0, np.inf)
    wish *= rng.uniform(0, duration_s, count)
    state = _State(
        s,
        speed.copy(),
        speed,
        sizes[:, 0],
        sizes[:, 1],
        lanes,
        lanes.copy(),
        np.full(count, np.nan),
        wish,
    )
    return state, sizes, ["truck" if x else "car" for x in trucks]


def _lane_at(road: RoadLike, ego: EgoTruth, index: int) -> int:
    """Lane of the ego at pose ``index``: the lane whose centre is nearest."""
    s = ego.s_m[index : index + 1]
    count = int(road.lane_count(s)[0])
    centres = [float(road.lane_centre_t(s, lane)[0]) for lane in range(1, count + 1)]
    return int(np.nanargmin(np.abs(np.array(centres) - ego.t_m[index]))) + 1


def _lateral(road: RoadLike, state: _State, now_s: float, params: TrafficParams) -> FloatArray:
    """Lateral offsets t (m) now: lane centres, blended during a lane change."""
    s = np.clip(state.s, 0, road.length_m)
    t_from = _centres(road, s, state.lane_from)
    t_to = _centres(road, s, state.lane_to)
    w = smoothstep((now_s - state.change_start_s) / params.lane_change_duration_s)
    w = np.where(np.isnan(state.change_start_s), 0.0, w)
    done = w >= 1
    state.lane_from[done] = state.lane_to[done]
    state.change_start_s[done] = np.nan
    return np.where(done, t_to, t_from * (1 - w) + t_to * w)


def _centres(road: RoadLike, s: FloatArray, lanes: IntArray) -> FloatArray:
    """Lane centre t for each (s, lane); where the lane has no geometry (it ended), the
    centre of the outermost driving lane."""
    out = np.full(s.size, np.nan)
    for lane in np.unique(lanes):
        mask = lanes == lane
        out[mask] = road.lane_centre_t(s[mask], int(lane))
    gone = np.flatnonzero(np.isnan(out))
    if gone.size:
        counts = road.lane_count(s[gone])
        for lane in np.unique(counts):
            mask = counts == lane
            out[gone[mask]] = road.lane_centre_t(s[gone[mask]], int(lane))
    return out


def _plan_lane_changes(
    road: RoadLike,
    state: _State,
    *,
    t_now: FloatArray,
    now_s: float,
    ego_box: tuple[float, float, float],
    params: TrafficParams,
) -> None:
    """Start wished (or forced, at a lane end ahead) lane changes whose target lane is free."""
    s = np.clip(state.s, 0, road.length_m)
    ahead = road.lane_count(np.clip(s + 150.0, 0, road.length_m))
    idle = np.isnan(state.change_start_s)
    forced = idle & (state.lane_from > ahead)
    wished = idle & (now_s >= state.change_wish_s)
    counts = road.lane_count(s)
    for i in np.flatnonzero(forced | wished):
        lane = int(state.lane_from[i])
        if forced[i]:
            target = lane - 1
        else:
            target = lane + (1 if lane == 1 else -1 if lane >= counts[i] else _side_choice(int(i)))
        if not 1 <= target <= min(int(counts[i]), int(ahead[i])):
            state.change_wish_s[i] = np.inf
            continue
        t_target = float(road.lane_centre_t(s[i : i + 1], target)[0])
        if _lane_free(state, t_now, int(i), t_target=t_target, ego_box=ego_box, params=params):
            state.lane_to[i] = target
            state.change_start_s[i] = now_s
            state.change_wish_s[i] = np.inf


def _side_choice(index: int) -> int:
    """Deterministic left/right choice for a vehicle between two lanes (+1 right, -1 left)."""
    return 1 if index % 2 else -1


def _lane_free(
    state: _State,
    t_now: FloatArray,
    i: int,
    *,
    t_target: float,
    ego_box: tuple[float, float, float],
    params: TrafficParams,
) -> bool:
    """No vehicle (nor the ego) within ``lane_change_gap_m`` in the target lane."""
    others = np.abs(t_now - t_target) < (state.width + state.width[i]) / 2 + 0.5
    others[i] = False
    gap = np.abs(state.s - state.s[i]) - (state.length + state.length[i]) / 2
    if np.any(others & (gap < params.lane_change_gap_m)):
        return False
    ego_s, ego_t, _ = ego_box
    ego_gap = abs(ego_s - state.s[i]) - (EGO_LENGTH_M + state.length[i]) / 2
    near_lane = abs(ego_t - t_target) < (EGO_WIDTH_M + state.width[i]) / 2 + 0.5
    return not (near_lane and ego_gap < 2 * params.lane_change_gap_m)


def _step(
    state: _State,
    t_now: FloatArray,
    ego_box: tuple[float, float, float],
    params: TrafficParams,
    dt: float,
) -> None:
    """One IDM step of all vehicles; vehicles ahead of a closing ego speed up / keep clear."""
    ego_s, ego_t, ego_v = ego_box
    s_all = np.append(state.s, ego_s)
    t_all = np.append(t_now, ego_t)
    v_all = np.append(state.v, ego_v)
    len_all = np.append(state.length, EGO_LENGTH_M)
    wid_all = np.append(state.width, EGO_WIDTH_M)
    n = state.s.size
    overlap = (
        np.abs(t_all[None, :] - t_now[:, None])
        < (wid_all[None, :] + state.width[:, None]) / 2 + 0.3
    )
    gap = s_all[None, :] - state.s[:, None] - (len_all[None, :] + state.length[:, None]) / 2
    ahead = overlap & (s_all[None, :] > state.s[:, None])
    ahead[np.arange(n), np.arange(n)] = False
    gap_lead = np.where(ahead, gap, np.inf)
    lead = np.argmin(gap_lead, axis=1)
    g = np.maximum(gap_lead[np.arange(n), lead], 0.1)
    dv = state.v - v_all[lead]
    a, b = params.idm_accel_mps2, params.idm_decel_mps2
    wanted = params.idm_gap_m + state.v * params.idm_headway_s + state.v * dv / (2 * np.sqrt(a * b))
    wanted = np.maximum(wanted, params.idm_gap_m)
    accel = a * (1 - (state.v / state.v0) ** 4 - np.where(np.isfinite(g), (wanted / g) ** 2, 0))
    ego_behind = overlap[:, n] & (ego_s < state.s)
    ego_gap = state.s - ego_s - (state.length + EGO_LENGTH_M) / 2
    flee = ego_behind & (ego_gap < params.idm_gap_m + ego_v * params.idm_headway_s)
    accel = np.where(flee, np.maximum(accel, (ego_v - state.v) + 0.5), accel)
    state.change_wish_s[flee & np.isnan(state.change_start_s)] = 0.0  # move over for the ego
    accel = np.clip(accel, -3 * b, 3 * a)
    state.v = np.maximum(state.v + accel * dt, 0.0)
    state.s = state.s + state.v * dt
    _keep_clear(
        state,
        lead=lead,
        has_lead=ahead[np.arange(n), lead],
        ego_behind=ego_behind,
        ego_overlap=overlap[:, n],
        ego_box=ego_box,
        params=params,
        dt=dt,
    )


def _keep_clear(
    state: _State,
    *,
    lead: IntArray,
    has_lead: NDArray[np.bool_],
    ego_behind: NDArray[np.bool_],
    ego_overlap: NDArray[np.bool_],
    ego_box: tuple[float, float, float],
    params: TrafficParams,
    dt: float,
) -> None:
    """Last resort after the IDM step: at least ``min_gap_m`` to the leader and the ego.

    The ego does not react, so it wins: vehicles it closes in on are pushed ahead, and the
    push is passed on to their leaders (front to back order); every other vehicle is held
    back behind its leader."""
    ego_s, _, ego_v = ego_box
    ego_next = ego_s + ego_v * dt
    reach = (state.length + EGO_LENGTH_M) / 2 + params.min_gap_m
    pushed = ego_overlap & ego_behind & (state.s < ego_next + reach)
    state.s = np.where(pushed, ego_next + reach, state.s)
    back = ego_overlap & ~ego_behind & (state.s > ego_next - reach)
    state.s = np.where(back, ego_next - reach, state.s)
    state.v = np.where(back, np.minimum(state.v, ego_v), state.v)
    n = state.s.size
    for i in np.argsort(state.s):
        j = int(lead[i])
        if not has_lead[i] or j >= n:
            continue
        need = (state.length[i] + state.length[j]) / 2 + params.min_gap_m
        if state.s[j] - state.s[i] >= need:
            continue
        if pushed[i]:
            state.s[j] = state.s[i] + need
            state.v[j] = max(state.v[j], state.v[i])
            pushed[j] = True
        else:
            state.s[i] = state.s[j] - need
            state.v[i] = min(state.v[i], state.v[j])


def _trajectories(
    road: RoadLike,
    time_ns: IntArray,
    *,
    s_hist: FloatArray,
    t_hist: FloatArray,
    sizes: FloatArray,
    classes: list[str],
    rng: np.random.Generator,
) -> tuple[VehicleTruth, ...]:
    """Map-frame trajectories of every vehicle from its (s, t) history."""
    dt = float(time_ns[1] - time_ns[0]) * 1e-9 if time_ns.size > 1 else 0.1
    vehicles = []
    for i in range(s_hist.shape[1]):
        s, t = s_hist[:, i], t_hist[:, i]
        half = sizes[i, 0] / 2
        active = (s - half >= 0) & (s + half <= road.length_m)
        s_c = np.clip(s, 0, road.length_m)
        position = road.from_st(s_c, t)
        velocity = np.gradient(position, dt, axis=0) if s.size > 1 else np.zeros((1, 3))
        hdg = road.reference(s_c)[3]
        ds = np.gradient(s_c) if s.size > 1 else np.ones(1)
        dt_lat = np.gradient(t) if s.size > 1 else np.zeros(1)
        yaw = hdg + np.arctan2(dt_lat, np.maximum(ds, 1e-6))
        vehicles.append(
            VehicleTruth(
                track_id=f"veh{i:03d}",
                class_name=classes[i],
                size_m=sizes[i].copy(),
                body_reflectivity=float(rng.uniform(5, 60)),
                s_m=s,
                t_m=t,
                position_m=position,
                yaw_rad=yaw,
                velocity_mps=velocity,
                active=active,
            )
        )
    return tuple(vehicles)


# --------------------------------------------------------------------------- object list
def objects_in_view(
    traffic: TrafficTruth,
    ego: EgoTruth,
    time_ns: int,
    lidar: LidarParams,
    *,
    range_m: float | None = None,
) -> list[DetectedObject]:
    """The vehicles a series sensor reports at ``time_ns``: box centre in the LiDAR's field
    of view within ``range_m`` (default ``TrafficParams.object_range_m``), in base_link.

    ``velocity_mps`` is the vehicle's velocity over ground expressed in base_link axes.
    """
    limit = TrafficParams().object_range_m if range_m is None else range_m
    pos, rot = ego.pose_at(np.array([time_ns]))
    to_base = rot[0].T
    sensor = extrinsic(lidar).inverse()
    objects = []
    for index in traffic.near(time_ns, pos[0], limit):
        veh = traffic.vehicles[index]
        centre, yaw = traffic.box_pose_at(index, np.array([time_ns]))
        in_base = to_base @ (centre[0] - pos[0])
        in_sensor = sensor.apply(in_base[None, :])
        if np.linalg.norm(in_sensor) > limit or not in_field_of_view(lidar, in_sensor)[0]:
            continue
        heading = to_base @ np.array([np.cos(yaw[0]), np.sin(yaw[0]), 0.0])
        k = traffic.index_at(time_ns)
        objects.append(
            DetectedObject(
                time_ns=int(time_ns),
                track_id=veh.track_id,
                position_m=in_base,
                yaw_rad=float(np.arctan2(heading[1], heading[0])),
                size_m=veh.size_m.copy(),
                velocity_mps=to_base @ veh.velocity_mps[k],
                class_name=veh.class_name,
            )
        )
    return objects
