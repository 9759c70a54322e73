"""Top view of a 100 m window of a simulated drive (``simulate --plot``).

Accumulated LiDAR points of the frames that see the window, coloured by intensity; the true
painted dashes as outlines; traffic vehicles as boxes at the moment the ego passes the
window's middle. Drawn in a frame rotated so the road runs left to right (metres).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from lidar2xodr.model import FloatArray
from lidar2xodr.simulation.drive import EgoTruth
from lidar2xodr.simulation.lidar import LidarParams, frame_stamps, mount_transforms, simulate_frame
from lidar2xodr.simulation.road import SimRoad
from lidar2xodr.simulation.traffic import TrafficTruth

log = logging.getLogger(__name__)

WINDOW_M = 100.0
_LOOK_AHEAD_M = 80.0
_BRIGHT = 30.0  # intensity drawn larger
_MARGIN_M = 6.0  # shown beyond the paved edges


def window_points(
    road: SimRoad,
    ego: EgoTruth,
    traffic: TrafficTruth,
    lidar: LidarParams,
    *,
    s_from_m: float,
    s_to_m: float,
    seed: int = 0,
) -> tuple[FloatArray, FloatArray]:
    """Map points (N, 3) and intensities (N,) of the frames whose ego lies within
    [s_from - look-ahead, s_to], re-simulated with their own generator (the drive's outputs
    are not touched), kept where they fall into [s_from, s_to]."""
    rng = np.random.default_rng([seed, 0x9107])
    roof, sensor = mount_transforms(lidar)
    base_sensor = roof @ sensor
    pts, inten = [], []
    for stamp in frame_stamps(ego, lidar):
        s_ego, _ = ego.st_at(np.array([stamp]))
        if not s_from_m - _LOOK_AHEAD_M <= float(s_ego[0]) <= s_to_m:
            continue
        frame, _ = simulate_frame(road, ego, traffic, lidar, rng, stamp_ns=int(stamp))
        pos, rot = ego.pose_at(frame.time_ns)
        p_base = base_sensor.apply(frame.xyz_sensor_m.astype(np.float64))
        pts.append(pos + np.einsum("nij,nj->ni", rot, p_base))
        inten.append(frame.intensity.astype(np.float64))
    if not pts:
        return np.zeros((0, 3)), np.zeros(0)
    p, i = np.concatenate(pts), np.concatenate(inten)
    s, _ = road.to_st(p[:, 0], p[:, 1])
    keep = (s >= s_from_m) & (s <= s_to_m)
    return p[keep], i[keep]


def plot_window(
    road: SimRoad,
    ego: EgoTruth,
    traffic: TrafficTruth,
    lidar: LidarParams,
    path: Path,
    *,
    s_centre_m: float | None = None,
) -> None:
    """Write the PNG top view of the window centred at ``s_centre_m`` (default: the middle of
    the drive)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    centre = float(np.median(ego.s_m)) if s_centre_m is None else s_centre_m
    s0, s1 = centre - WINDOW_M / 2, centre + WINDOW_M / 2
    x0, y0, _, hdg0 = (float(v[0]) for v in road.reference(np.array([centre])))
    cos, sin = np.cos(hdg0), np.sin(hdg0)

    def local(x: FloatArray, y: FloatArray) -> tuple[FloatArray, FloatArray]:
        dx, dy = x - x0, y - y0
        return dx * cos + dy * sin, -dx * sin + dy * cos

    points, intensity = window_points(road, ego, traffic, lidar, s_from_m=s0, s_to_m=s1)
    fig, ax = plt.subplots(figsize=(15, 4.2), dpi=110)
    order = np.argsort(intensity, kind="stable")  # bright (marking) points drawn on top
    u, v = local(points[order, 0], points[order, 1])
    size = np.where(intensity[order] >= _BRIGHT, 2.0, 0.3)
    sc = ax.scatter(
        u,
        v,
        c=np.clip(intensity[order], 0, 100),
        s=size,
        cmap="viridis",
        vmin=0,
        vmax=100,
        linewidths=0,
    )
    fig.colorbar(sc, ax=ax, label="intensity (Livox reflectivity)", pad=0.01)
    for stripe in road.stripes:
        for (d0, d1), worn in zip(stripe.dashes_s_m, stripe.worn_mask, strict=True):
            if d1 < s0 or d0 > s1:
                continue
            ss = np.linspace(max(d0, s0), min(d1, s1), 8)
            tb = road.border_t(ss)[:, stripe.border_index]
            half = stripe.width_m / 2
            s_ring = np.concatenate([ss, ss[::-1]])
            t_ring = np.concatenate([tb + half, (tb - half)[::-1]])
            ring = road.from_st(s_ring, t_ring)
            pu, pv = local(ring[:, 0], ring[:, 1])
            ax.add_patch(
                Polygon(
                    np.column_stack([pu, pv]),
                    closed=True,
                    fill=False,
                    lw=0.6,
                    ec="orange" if worn else "red",
                )
            )
    t_mid = int(ego.time_ns[np.searchsorted(ego.s_m, centre).clip(0, len(ego) - 1)])
    k = traffic.index_at(t_mid)
    for veh in traffic.vehicles:
        if not veh.active[k] or not s0 <= veh.s_m[k] <= s1:
            continue
        length, width = float(veh.size_m[0]), float(veh.size_m[1])
        corners = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * [length / 2, width / 2]
        c, s_ = np.cos(veh.yaw_rad[k]), np.sin(veh.yaw_rad[k])
        bx = veh.position_m[k, 0] + corners[:, 0] * c - corners[:, 1] * s_
        by = veh.position_m[k, 1] + corners[:, 0] * s_ + corners[:, 1] * c
        pu, pv = local(bx, by)
        ax.add_patch(
            Polygon(np.column_stack([pu, pv]), closed=True, fill=False, lw=1.2, ec="black")
        )
    ego_pos = ego.position_m[np.abs(ego.s_m - centre).argmin()]
    eu, ev = local(np.array([ego_pos[0]]), np.array([ego_pos[1]]))
    ax.plot(eu, ev, marker="^", color="magenta", ms=8, label="ego")
    left, right = road.paved_edges_t(np.array([centre]))
    ax.set_xlim(-WINDOW_M / 2, WINDOW_M / 2)
    ax.set_ylim(float(right[0]) - _MARGIN_M, float(left[0]) + _MARGIN_M)
    ax.set_aspect("equal")
    ax.set_xlabel("along the road (m)")
    ax.set_ylabel("left of the reference line (m)")
    ax.set_title(
        f"{road.spec.ref}, s = {s0:.0f}-{s1:.0f} m: LiDAR points by intensity, "
        "true dashes (red; worn orange), vehicles (black)",
        fontsize=10,
    )
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)
