"""Synthetic test drives with exact ground truth (issue 3, ``lidar2xodr simulate``).

Road side: :mod:`.road` (carriageway truth, OpenDRIVE document, samplers), :mod:`.osm_map`
(the OSM map), :mod:`.scenarios` (named, seeded parameter sets), :mod:`.simulate` (the
orchestrator writing bag, OSM, OpenDRIVE, npz and scenario.toml), :mod:`.plot` (top view).
Sensor side: :mod:`.drive` (ego, bag writing), :mod:`.gnss`, :mod:`.lidar`, :mod:`.traffic`.
"""
