"""Shared test settings. Data is made by the tests themselves (simulator, small bags)."""

from hypothesis import settings

# Timing is for benchmarks, never for tests (DEVELOPERS.md): no per-example deadline.
settings.register_profile("lidar2xodr", deadline=None, max_examples=50)
settings.load_profile("lidar2xodr")
