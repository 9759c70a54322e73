"""Typed settings: national rules from ``profiles/*.toml`` plus algorithm parameters.

Every number the paper gives (METHOD.md) is a default here, never a literal in a stage.
The resolved config is written into every workspace (``config.toml``) and printed by
``lidar2xodr config --dump``. Stage functions take plain keyword arguments; this module is
the one place that maps the config onto them (STYLE.md 3, 4).
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError

from lidar2xodr.errors import ConfigError
from lidar2xodr.files import toml_text


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class MarkingRules(_Frozen):
    dash_length_m: float
    gap_length_m: float
    separator_width_m: float
    edge_width_m: float
    edges_solid: bool = True

    @property
    def centre_distance_m(self) -> float:
        """Regulatory distance between the centres of consecutive dashes."""
        return self.dash_length_m + self.gap_length_m


class LaneRules(_Frozen):
    lane_width_m: float
    right_lane_width_m: float
    shoulder_width_m: float
    link_lane_width_m: float
    max_lanes: int


class Profile(_Frozen):
    """National marking and lane rules for one road class (paper III-F, III-G)."""

    name: str
    country: str
    road_classes: list[str]
    markings: MarkingRules
    lanes: LaneRules


class SegmentationConfig(_Frozen):
    """Paper III-B and the point reduction of III-C."""

    match_radius_m: float = 25.0
    heading_tolerance_deg: float = 45.0
    distance_weight: float = 1.0
    heading_weight_m_per_rad: float = 10.0
    continuity_penalty_m: float = 5.0
    merge_window_h: float = 8.0
    drop_above_sensor_m: float = 0.0
    lateral_margin_m: float = 1.0
    layer_penalty_m: float = 10.0
    continuity_gap_s: float = 1.0
    frame_lead_s: float = 1.0
    pose_margin_s: float = 1.0
    default_lanes: int = 2
    default_link_lanes: int = 1
    along_weight: float = 50.0
    branch_penalty_m: float = 1000.0
    branch_hops: int = 3


class ExtractionConfig(_Frozen):
    """Paper III-C to III-G; thresholds as fractions of diffuse reflectance (Livox 0-150)."""

    ground_ransac_iterations: int = 100
    ground_inlier_m: float = 0.08
    reflectivity_threshold: float = 0.25
    reflectivity_retry_threshold: float = 0.20
    outlier_radius_m: float = 0.3
    outlier_min_neighbours: int = 3
    dbscan_eps_m: float = 0.35
    dbscan_min_samples: int = 4
    dbscan_voxel_m: float = 0.08  # DBSCAN sees one point per voxel (clustering.dbscan_labels)
    solid_min_length_m: float = 12.0
    solid_part_length_m: float = 6.0
    gamma: float = 0.5
    search_step_m: float = 3.0
    search_max_factor: float = 1.5
    refine_max_factor: float = 3.5
    dash_length_tolerance: float = 0.10
    dashed_share: float = 0.5
    distance_rule_min_markings: int = 4
    reference_spacing_m: float = 0.5
    # Additions of the extraction stage (issue 5); not numbers of the paper unless noted.
    diffuse_scale: float = 150.0  # Livox reflectivity 0-150 = 0-100 % diffuse reflectance
    ground_window_m: float = 10.0  # distance window of one RANSAC plane (see ground.py)
    ground_subsample: int = 1000  # points drawn per window for the RANSAC hypotheses
    ground_sample_points: int = 40_000  # even stride of the cloud the planes are fitted to
    ground_max_tilt_deg: float = 15.0
    line_ransac_iterations: int = 40
    line_inlier_m: float = 0.1
    max_marking_width_m: float = 0.8  # wider clusters are not paint (grass, vehicles)
    search_radius_factor: float = 0.5  # ball radius = 0.5 x lane width (paper III-D)
    solid_coverage: float = 0.7  # painted share of a stripe's span above which it is solid
    border_max_misfit_m: float = 0.8
    group_tolerance_m: float = 0.5  # stripes closer laterally than this are one border
    ambiguity_margin: float = 1.0
    neighbour_match_m: float = 0.75
    neighbour_extend_m: float = 25.0  # neighbour borders continued straight beyond their ends
    reference_window_m: float = 6.0  # half window of the robust local line fit
    guide_bin_m: float = 10.0
    direction_min_length_m: float = 2.0  # shorter markings take their neighbours' direction
    direction_radius_m: float = 20.0
    merge_gap_m: float = 2.0  # collinear cluster fragments closer than this are one marking
    merge_lateral_m: float = 0.4
    absorb_lateral_m: float = 0.4  # chains on another chain's line are one stripe
    link_lateral_m: float = 0.5  # candidates this close to the search line: nearest ahead wins
    link_max_lateral_m: float = 1.0  # candidates further off the search line are never linked
    seed: int = 0


class ExportConfig(_Frozen):
    """Paper III-H."""

    odr_version: str = "1.7"
    fit_tolerance_m: float = 0.02
    end_weight: float = 100.0
    flag_lateral_offset_m: float = 0.2
    date: str = "2024-01-01T00:00:00"
    ramp_length_m: float = 150.0
    ramp_radius_m: float = 300.0
    ramp_tail_length_m: float = 50.0
    junction_length_m: float = 20.0
    taper_length_m: float = 100.0
    fit_residual_window_m: float = 10.0
    min_piece_length_m: float = 5.0
    max_piece_length_m: float = 300.0
    # Numbers of the export stage that the paper does not give (export/*.py, PlanFitSettings).
    fit_arc_tolerance_m: float = 1e-3  # beyond the paper: III-H max |arc length(p) - p| per piece
    fit_arc_margin: float = 0.9  # beyond the paper: III-H share of it allowed at checked points
    fit_bending_weight: float = 1e-4  # beyond the paper: III-H bending energy weight (data 1/point)
    fit_max_split_rounds: int = 40  # beyond the paper: III-H max rounds of halving bad pieces
    fit_max_turn_rad: float = 0.3  # beyond the paper: III-H faster turn in fit_turn_base_m: erratic
    fit_turn_base_m: float = 2.0  # beyond the paper: III-H distance over which a turn is measured
    fit_turn_margin_m: float = 3.0  # beyond the paper: III-H points this near erratic turns: out
    fit_spike_base_m: float = 5.0  # beyond the paper: III-H half chord of the spike test
    fit_spike_m: float = 1.0  # beyond the paper: III-H points this far off that chord: spikes
    fit_fill_m: float = 20.0  # beyond the paper: III-H shorter runs between outs go too
    fit_max_arc_growth: float = 0.1  # beyond the paper: III-H max curve growth of a split round
    fit_settle_rounds: int = 3  # beyond the paper: III-H fit / arc-length rounds of first fit
    profile_pull_scale: float = 1e-6  # beyond the paper: III-H row scale of weak pulls in profiles
    projection_step_m: float = 0.25  # beyond the paper: III-H plan-view step to project points
    width_sample_step_m: float = 2.0  # beyond the paper: III-H step of default lane width samples
    bridge_step_m: float = 0.5  # beyond the paper: III-H point spacing of bridged segments
    end_heading_points: int = 5  # beyond the paper: III-H points of a reference line end heading
    bounds_step_m: float = 1.0  # beyond the paper: III-H road sample step of the header bounds
    ramp_open_width_m: float = 0.01  # beyond the paper: III-H narrower lanes at a ramp: faded out


class EvaluationConfig(_Frozen):
    """Paper IV."""

    sample_step_m: float = 0.5
    coverage_radius_m: float = 1.0


class Config(_Frozen):
    profile: Profile
    segmentation: SegmentationConfig = SegmentationConfig()
    extraction: ExtractionConfig = ExtractionConfig()
    export: ExportConfig = ExportConfig()
    evaluation: EvaluationConfig = EvaluationConfig()


def profile_names() -> list[str]:
    """Names of the profiles shipped with the package."""
    folder = resources.files("lidar2xodr") / "profiles"
    return sorted(
        p.name.removesuffix(".toml") for p in folder.iterdir() if p.name.endswith(".toml")
    )


def load_profile(name_or_path: str) -> Profile:
    """A shipped profile by name (``de_motorway``) or a TOML file by path."""
    path = Path(name_or_path)
    if path.suffix == ".toml":
        text = _read_text(path)
    elif name_or_path in profile_names():
        text = (resources.files("lidar2xodr") / "profiles" / f"{name_or_path}.toml").read_text()
    else:
        raise ConfigError(f"unknown profile {name_or_path!r}; known: {', '.join(profile_names())}")
    return Profile.model_validate(_parse(text, name_or_path))


def load_config(path: Path | None = None, *, profile: str | None = None) -> Config:
    """Defaults, then a config TOML (sections as in :class:`Config`), then ``profile``."""
    text = _read_text(path) if path is not None else ""
    return loads_config(text, where=str(path) if path is not None else "config", profile=profile)


def loads_config(text: str, *, where: str, profile: str | None = None) -> Config:
    """:func:`load_config` from TOML text; ``where`` names its source in error messages."""
    data: dict[str, Any] = _parse(text, where) if text else {}
    if profile is not None:
        data["profile"] = load_profile(profile).model_dump()
    elif isinstance(data.get("profile"), str):
        data["profile"] = load_profile(data["profile"]).model_dump()
    elif "profile" not in data:
        data["profile"] = load_profile("de_motorway").model_dump()
    _drop_retired(data)
    try:
        return Config.model_validate(data)
    except ValidationError as err:
        first = err.errors()[0]
        loc = ".".join(str(p) for p in first["loc"])
        raise ConfigError(f"{where}: {loc}: {first['msg']}") from err


#: Settings that were never read and are gone; workspaces and configs written before
#: still carry them with their only value, which is what the method does anyway.
_RETIRED = {("profile", "reference_line"): "left_lane_middle"}


def _drop_retired(data: dict[str, Any]) -> None:
    for (section, key), value in _RETIRED.items():
        table = data.get(section)
        if isinstance(table, dict) and table.get(key) == value:
            del table[key]


def dump_config(config: Config) -> str:
    """The resolved config as TOML text (sections, then keys, in model order)."""
    return toml_text(config.model_dump())


def _read_text(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8")
    except OSError as err:
        raise ConfigError(f"{path}: cannot read config: {err.strerror}") from err


def _parse(text: str, where: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{where}: not valid TOML: {err}") from err
