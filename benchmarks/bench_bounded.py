"""Bounded segments against one segment per long OSM edge: accuracy (issue 18 item 3).

For each ``--drives`` entry (SEED:SCENARIO): simulates the drive (``--length-km``), thins its
OSM way as a mapper draws a long, gently curved motorway (the nodes that keep it within 3 m,
as ``tests/e2e/test_bounded_segments.py`` does: edges of hundreds of metres to kilometres),
then builds it with ``segmentation.max_segment_length_m`` = each ``--bounds`` value (``inf``:
no bound) and the profile of the OSM country (as ``lidar2xodr build`` does), and compares
with the simulator's truth over all points. Writes ``benchmarks/results/bounded.md``. Drives
are kept in ``benchmarks/work/bounded``.
Run: ``python benchmarks/bench_bounded.py [--drives 5:gentle ...] [--bounds 500 inf]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from commit import head_commit

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # the thinning is the test's (one definition)

DRIVES = ("5:gentle", "7:gentle", "11:gentle", "13:gentle", "24:gentle", "21:curvy",
          "22:worn_busy", "23:us_interstate")  # fmt: skip


def main() -> None:
    from tests.e2e.test_bounded_segments import _long_way_osm

    from lidar2xodr.config import loads_config
    from lidar2xodr.evaluation.metrics import evaluate_maps
    from lidar2xodr.io.opendrive import read_opendrive
    from lidar2xodr.pipeline import build
    from lidar2xodr.simulation.simulate import simulate

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--drives", nargs="+", default=list(DRIVES))
    parser.add_argument("--bounds", nargs="+", default=["500", "inf"])
    parser.add_argument("--length-km", type=float, default=1.5)
    args = parser.parse_args()
    rows = []
    for item in args.drives:
        seed, scenario = item.split(":")
        base = HERE / "work" / "bounded" / f"{scenario}-{seed}-{args.length_km:g}km"
        sim = base / "sim"
        if not (sim / "map.osm").exists():
            simulate(scenario, sim, length_km=args.length_km, seed=int(seed))
        longest_m = _long_way_osm(sim / "map.osm", base / "long.osm")
        truth = read_opendrive(sim / "ground_truth.xodr")
        cells = []
        for bound in args.bounds:
            text = f"[segmentation]\nmax_segment_length_m = {float(bound)}\n"
            xodr = base / f"bound-{bound}.xodr"
            build([sim / "drive"], base / "long.osm", xodr, workspace=base / f"bound-{bound}.ws",
                  config=loads_config(text, where=bound), force=True,
                  profile_from_osm=True)  # fmt: skip
            ev = evaluate_maps(read_opendrive(xodr), truth)
            cells.append(f"{ev.rmse_all_m:.3f} / {ev.max_m:.2f} / {ev.length_over_0_5_m:.0f}")
        rows.append(f"| {scenario} | {seed} | {longest_m:.0f} | " + " | ".join(cells) + " |")
        print(rows[-1], flush=True)
    commit = head_commit()
    lines = [
        "# Bounded segments: accuracy on long OSM edges (`benchmarks/bench_bounded.py`)",
        "",
        f"Commit `{commit}`; `python benchmarks/bench_bounded.py --length-km "
        f"{args.length_km:g} --bounds {' '.join(args.bounds)}`; each drive's OSM way thinned "
        "to the nodes that keep it within 3 m. Cells: RMSE over all points (m) / max (m) / "
        "metres more than 0.5 m off, against the simulator's truth.",
        "",
        "| scenario | seed | longest edge (m) | "
        + " | ".join(f"bound {b} m" for b in args.bounds)
        + " |",
        "| --- | ---: | ---: | " + " | ".join("---" for _ in args.bounds) + " |",
        *rows,
    ]
    (HERE / "results" / "bounded.md").write_text("\n".join(lines) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
