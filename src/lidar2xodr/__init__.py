"""lidar2xodr: ASAM OpenDRIVE HD maps from sparse LiDAR test drives and OpenStreetMap.

Implements Eisemann & Maucher, "Divide and Conquer: A Systematic Approach for Industrial
Scale High-Definition OpenDRIVE Generation from Sparse Point Clouds", IEEE IV 2024.
"""

__version__ = "0.1.0"
