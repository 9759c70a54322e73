"""Synthetic test drives with exact ground truth (issue 3, ``lidar2xodr simulate``).

Road side: :mod:`.road` (carriageway spec, truth types, samplers, ``build_road``) with
:mod:`.road_geometry` (plan view, profiles, terrain), :mod:`.road_lanes` (lane sections,
stripes), :mod:`.road_ramps` and :mod:`.truth_map` (the OpenDRIVE document); :mod:`.osm_map`
(the OSM map), :mod:`.scenarios` (named, seeded parameter sets), :mod:`.simulate` (the
orchestrator writing bag, OSM, OpenDRIVE, npz and scenario.toml), :mod:`.plot` (top view).
Sensor side: :mod:`.drive` (ego, bag writing), :mod:`.gnss`, :mod:`.lidar`, :mod:`.traffic`.
"""
