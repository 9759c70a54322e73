"""Named, seeded test drives (issue 3, "Scenarios"): every parameter of a simulation.

A scenario fixes the road (:class:`RoadSpec`), the drive, the GNSS/INS, the LiDAR and the
traffic. Seeds: the road is built from ``seed`` and the drive (ego, traffic, sensors) from
``(seed, drive_seed_offset)``, so two scenarios with the same road seed and road parameters
(``gentle`` and ``gentle_second_drive``) drive the very same road. Event positions (lane
changes, ramps, lane drops) are fractions of the length, so ``--length-km`` keeps them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from datetime import UTC, datetime

from lidar2xodr.errors import InputError
from lidar2xodr.simulation.drive import DriveParams
from lidar2xodr.simulation.gnss import GnssParams
from lidar2xodr.simulation.lidar import LidarParams
from lidar2xodr.simulation.road import RoadSpec
from lidar2xodr.simulation.traffic import TrafficParams

SENSORS = ("mid70", "horizon")
_MIN_LENGTH_KM = 0.3
_MAX_LENGTH_KM = 120.0


def _time_ns(text: str) -> int:
    """UTC ISO time -> integer ns since the epoch."""
    return int(datetime.fromisoformat(text).replace(tzinfo=UTC).timestamp()) * 1_000_000_000


@dataclass(frozen=True, slots=True)
class Scenario:
    """One simulated test drive. ``lane_changes_at``: (fraction of length, target lane);
    ``start_time``: UTC ISO time of the first GNSS sample."""

    name: str
    description: str
    seed: int
    road: RoadSpec
    drive: DriveParams
    gnss: GnssParams
    lidar: LidarParams
    traffic: TrafficParams
    lane_changes_at: tuple[tuple[float, int], ...] = ()
    drive_seed_offset: int = 1
    start_time: str = "2024-05-14T09:00:00"

    @property
    def length_m(self) -> float:
        return self.road.length_m


_GENTLE_ROAD = RoadSpec(
    seed=11,
    length_m=3000.0,
    lanes=3,
    radius_m=(1200.0, 3000.0),
    max_grade=0.02,
)

_SCENARIOS: tuple[Scenario, ...] = (
    Scenario(
        "gentle",
        "3-lane German motorway with hard shoulder, wide curves, light traffic",
        11,
        _GENTLE_ROAD,
        DriveParams(start_lane=1, speed_kmh_range=(100.0, 130.0)),
        GnssParams(),
        LidarParams(),
        TrafficParams(vehicles_per_km=3.0),
    ),
    Scenario(
        "curvy",
        "2-lane hilly motorway, curves R 700-1000 m, grades up to 4 %, no shoulder",
        12,
        RoadSpec(
            seed=12,
            length_m=3000.0,
            lanes=2,
            shoulder_width_m=0.0,
            radius_m=(700.0, 1000.0),
            clothoid_factor=(0.45, 0.65),
            line_length_m=(80.0, 250.0),
            arc_length_m=(120.0, 350.0),
            max_grade=0.04,
            vertical_k_m=8000.0,
            pvi_spacing_m=(300.0, 600.0),
            embankment_m=(-3.0, 4.0),
        ),
        DriveParams(start_lane=2, speed_kmh_range=(80.0, 120.0)),
        GnssParams(),
        LidarParams(),
        TrafficParams(vehicles_per_km=4.0),
    ),
    Scenario(
        "ramps",
        "3-lane motorway with an exit, an entry and a lane drop (direct junctions)",
        13,
        RoadSpec(
            seed=13,
            length_m=3500.0,
            lanes=3,
            exit_at=0.25,
            entry_at=0.5,
            lane_drop_at=0.8,
            radius_m=(1200.0, 2500.0),
        ),
        DriveParams(start_lane=2, speed_kmh_range=(90.0, 120.0)),
        GnssParams(),
        LidarParams(),
        TrafficParams(vehicles_per_km=4.0),
    ),
    Scenario(
        "worn_busy",
        "3-lane motorway, 30 % worn and 10 % missing dashes, dense traffic, ego lane changes",
        14,
        RoadSpec(seed=14, length_m=3000.0, lanes=3, worn_fraction=0.3, missing_fraction=0.1),
        DriveParams(start_lane=1, speed_kmh_range=(80.0, 110.0)),
        GnssParams(),
        LidarParams(),
        TrafficParams(vehicles_per_km=15.0, lane_change_prob=0.5),
        lane_changes_at=((0.25, 2), (0.5, 3), (0.75, 2)),
    ),
    Scenario(
        "us_interstate",
        "3-lane US interstate (MUTCD 10 ft / 30 ft dashes, 12 ft lanes), Nevada",
        15,
        RoadSpec(
            seed=15,
            length_m=3000.0,
            profile="us_interstate",
            lanes=3,
            radius_m=(1000.0, 3000.0),
            lat0_deg=40.83,
            lon0_deg=-115.76,
            height_m=1550.0,
            ref="I 80",
            maxspeed="70 mph",
            exit_ref="301",
            exit_name="Elko",
            ramp_dash_m=0.9,
            ramp_gap_m=2.7,
            ramp_line_width_m=0.20,
        ),
        DriveParams(start_lane=1, speed_kmh_range=(95.0, 115.0)),
        GnssParams(),
        LidarParams(),
        TrafficParams(vehicles_per_km=3.0),
    ),
    Scenario(
        "degraded_gnss",
        "3-lane motorway with three GNSS bias episodes (0.5, 0.35, 1 m; RTK lost)",
        16,
        RoadSpec(seed=16, length_m=3000.0, lanes=3, radius_m=(1000.0, 2500.0)),
        DriveParams(start_lane=2, speed_kmh_range=(100.0, 130.0)),
        GnssParams(
            bias_episodes=(
                (12.0, 20.0, 0.5, 100.0),
                (38.0, 44.0, 0.35, -60.0),
                (58.0, 67.0, 1.0, 80.0),
            )
        ),
        LidarParams(),
        TrafficParams(vehicles_per_km=4.0),
    ),
    Scenario(
        "gentle_second_drive",
        "the road of 'gentle' driven again 3 days later in lane 2 (other drive seed)",
        11,
        _GENTLE_ROAD,
        DriveParams(start_lane=2, speed_kmh_range=(90.0, 140.0)),
        GnssParams(),
        LidarParams(),
        TrafficParams(vehicles_per_km=5.0),
        drive_seed_offset=2,
        start_time="2024-05-17T14:30:00",
    ),
)


def scenario_names() -> list[str]:
    return [s.name for s in _SCENARIOS]


def list_scenarios() -> list[tuple[str, str]]:
    """(name, one-line description) of every shipped scenario."""
    return [(s.name, s.description) for s in _SCENARIOS]


def get_scenario(
    name: str,
    *,
    seed: int | None = None,
    length_km: float | None = None,
    sensor: str | None = None,
) -> Scenario:
    """The named scenario resolved for a seed, length and sensor: every parameter final.

    ``seed`` replaces the road seed (the drive seed follows it), ``length_km`` the road
    length, ``sensor`` the LiDAR model ("mid70" or "horizon").
    """
    base = next((s for s in _SCENARIOS if s.name == name), None)
    if base is None:
        raise InputError(f"unknown scenario {name!r}; known: {', '.join(scenario_names())}")
    if length_km is not None and not _MIN_LENGTH_KM <= length_km <= _MAX_LENGTH_KM:
        raise InputError(
            f"scenario {name}: length {length_km} km outside {_MIN_LENGTH_KM}-{_MAX_LENGTH_KM} km"
        )
    if sensor is not None and sensor not in SENSORS:
        raise InputError(f"scenario {name}: unknown sensor {sensor!r}; known: {', '.join(SENSORS)}")
    road_seed = base.seed if seed is None else int(seed)
    road = replace(
        base.road,
        seed=road_seed,
        length_m=base.road.length_m if length_km is None else float(length_km) * 1000.0,
    )
    drive = replace(
        base.drive,
        lane_changes=tuple((f * road.length_m, lane) for f, lane in base.lane_changes_at),
        start_time_ns=_time_ns(base.start_time),
    )
    lidar = base.lidar if sensor is None else replace(base.lidar, sensor=sensor)  # type: ignore[arg-type]
    return replace(base, seed=road_seed, road=road, drive=drive, lidar=lidar)
