"""Reading a large OSM extract for one drive (issue 18 item 4).

Writes synthetic PBF files into ``benchmarks/work/`` (gitignored) with osmium itself: a grid
of residential streets (as a state extract is mostly streets and buildings, which the method
does not read) holding ``--nodes-m`` million nodes, plus one motorway with ramps across it.
Each file is then read in a fresh process, for a drive along 3 km of the motorway:

- ``ours``: :func:`lidar2xodr.io.osm.read_osm` with the drive's corridor: a tag pass and a
  node pass with osmium's id filter, no location index of the file;
- ``location index``: what it replaced, one pass with osmium's ``flex_mem`` node location
  cache (every node of the file in RAM), the ways collected in Python as before.

Time and peak resident memory (``ru_maxrss`` of the process) per file size; the cost of a
4 GB country file is extrapolated from the slope. Writes ``benchmarks/results/osm.md``.
Run: ``python benchmarks/bench_osm.py [--nodes-m 2 8 32]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

from commit import head_commit

HERE = Path(__file__).resolve().parent
LAT0, LON0 = 48.0, 9.0
STEP_DEG = 0.0005  # ~50 m between the street nodes


def _write_pbf(path: Path, nodes_m: float) -> None:
    """A square grid of two-node streets of ``nodes_m`` million nodes and a motorway."""
    import osmium
    from osmium.osm.mutable import Node, Way

    side = int((nodes_m * 1e6) ** 0.5)
    writer = osmium.SimpleWriter(str(path), overwrite=True)
    try:
        for i in range(side):
            lat = LAT0 + i * STEP_DEG
            for j in range(side):
                writer.add_node(Node(id=1 + i * side + j, location=(LON0 + j * STEP_DEG, lat)))
        motorway_first = side * side + 1
        for k in range(200):  # 20 km east along the grid's middle row, 100 m apart
            lon = LON0 + k * 2 * STEP_DEG
            writer.add_node(Node(id=motorway_first + k, location=(lon, LAT0 + side / 2 * STEP_DEG)))
        way_id = 1
        for i in range(side):
            for j in range(side - 1):
                refs = [1 + i * side + j, 2 + i * side + j]
                writer.add_way(Way(id=way_id, nodes=refs, tags={"highway": "residential"}))
                way_id += 1
        refs = list(range(motorway_first, motorway_first + 200))
        writer.add_way(Way(id=way_id, nodes=refs, tags={"highway": "motorway", "lanes": "3"}))
    finally:
        writer.close()


def _child(path: str, how: str) -> None:
    """Read ``path`` the way ``how`` says; print time and peak memory as JSON."""
    import resource

    start = time.perf_counter()
    if how == "ours":
        from lidar2xodr.io.osm import Corridor, read_osm

        lat = LAT0 + _grid_side(path) / 2 * STEP_DEG  # the drive: 3 km of the motorway
        corridor = Corridor.around([lat, lat], [LON0, LON0 + 0.04], margin_m=2000.0)
        network = read_osm(Path(path), corridor=corridor)
        ways = len(network.ways)
    else:
        import osmium

        ways = 0
        processor = (
            osmium.FileProcessor(path, osmium.osm.NODE | osmium.osm.WAY)
            .with_locations()
            .with_filter(osmium.filter.KeyFilter("highway"))
        )
        for obj in processor:
            if obj.is_way() and obj.tags.get("highway") == "motorway":
                _ = [(n.location.lat, n.location.lon) for n in obj.nodes]
                ways += 1
    elapsed = time.perf_counter() - start
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"time_s": elapsed, "peak_mb": peak_mb, "ways": ways}))


def _grid_side(path: str) -> int:
    return int(Path(path).name.split("-")[1].split(".")[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nodes-m", type=float, nargs="+", default=[2.0, 8.0, 32.0])
    parser.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        _child(*args.child)
        return
    work = HERE / "work"
    work.mkdir(exist_ok=True)
    rows = []
    for nodes_m in args.nodes_m:
        side = int((nodes_m * 1e6) ** 0.5)
        path = work / f"grid-{side}.osm.pbf"
        if not path.exists():
            _write_pbf(path, nodes_m)
        size_mb = path.stat().st_size / 1e6
        for how in ("ours", "location index"):
            out = subprocess.run(
                [sys.executable, __file__, "--child", str(path), how],
                check=True,
                capture_output=True,
                text=True,
            )
            result = json.loads(out.stdout.strip().splitlines()[-1])
            rows.append((side * side / 1e6, size_mb, how, result))
            print(rows[-1], flush=True)
    _report(rows)


def _report(rows: list[tuple[float, float, str, dict[str, float]]]) -> None:
    commit = head_commit()
    lines = [
        "# Reading a large OSM extract for one drive (`benchmarks/bench_osm.py`)",
        "",
        f"Commit `{commit}`, {platform.node()}, {platform.processor() or platform.machine()}; "
        "synthetic PBF written by osmium (a street grid and one motorway), read in a fresh "
        "process for a 3 km drive on the motorway. Peak = `ru_maxrss` of that process.",
        "",
        "| nodes (M) | PBF (MB) | reader | time (s) | MB/s | peak memory (MB) | ways kept |",
        "| ---: | ---: | --- | ---: | ---: | ---: | ---: |",
    ]
    for nodes_m, size_mb, how, r in rows:
        lines.append(
            f"| {nodes_m:.1f} | {size_mb:.0f} | {how} | {r['time_s']:.1f} | "
            f"{size_mb / r['time_s']:.0f} | {r['peak_mb']:.0f} | {r['ways']:.0f} |"
        )
    ours = [(s, r) for _, s, how, r in rows if how == "ours"]
    if len(ours) >= 2:
        (s0, r0), (s1, r1) = ours[0], ours[-1]
        slope = (r1["time_s"] - r0["time_s"]) / (s1 - s0)
        mem = (r1["peak_mb"] - r0["peak_mb"]) / (s1 - s0)
        lines += [
            "",
            f"Ours, from the smallest to the largest file: {slope * 1000:.1f} s per GB and "
            f"{mem * 1000:.0f} MB of peak memory per GB of PBF; extrapolated, a 500 MB state "
            f"file takes {r0['time_s'] + slope * (500 - s0):.0f} s and "
            f"{r0['peak_mb'] + mem * (500 - s0):.0f} MB, a 4 GB country file "
            f"{r0['time_s'] + slope * (4000 - s0):.0f} s and "
            f"{r0['peak_mb'] + mem * (4000 - s0):.0f} MB (read once per workspace: the "
            "network is stored in it).",
        ]
    (HERE / "results" / "osm.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
