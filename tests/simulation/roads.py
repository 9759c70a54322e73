"""Road specs shared by the simulator tests."""

from lidar2xodr.simulation.road import RoadSpec


def ramps_spec(seed: int) -> RoadSpec:
    """A 1.3 km 3-lane road with an exit at 30 %, an entry at 52 % and a lane drop at 80 %."""
    return RoadSpec(
        seed=seed,
        length_m=1300.0,
        exit_at=0.3,
        entry_at=0.52,
        lane_drop_at=0.8,
        radius_m=(900.0, 1200.0),
        clothoid_factor=(0.5, 0.6),
        line_length_m=(100.0, 200.0),
    )
