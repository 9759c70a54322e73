"""Several drives, one map (issue 16): fused accuracy and time for 1, 2, 4 and 8 drives.

For each road seed, ``--drives`` drives of the same simulated road (``gentle``'s parameters;
each drive its own seed, so its own GNSS/INS bias; lanes 1-3; nine days apart) are
simulated; maps are built from every drive alone, the first two, the first four and the
first eight, and compared with the simulator's exact truth over ALL samples of the reference
lines (no 1 m cut). Each fused map is held against the best and the mean of its own drives
alone, and against sigma / sqrt(N): the GNSS bias is a Gauss-Markov process of stationary
1-sigma ``GnssParams.bias_sigma_m`` per horizontal axis, nearly constant over one drive of a
segment (its correlation time is longer), so a drive's lateral error is about that bias and
the mean of N independent ones has sigma / sqrt(N) (issue 16 item 2).

    python benchmarks/bench_multi.py --seeds 11 21 31 41 --km 0.5 --drives 8 \
        --out /tmp/bench_multi --results benchmarks/results/multi.md
"""

from __future__ import annotations

import argparse
import platform
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from commit import head_commit
from lidar2xodr.config import load_config
from lidar2xodr.evaluation.metrics import evaluate_maps
from lidar2xodr.io.opendrive import read_opendrive
from lidar2xodr.pipeline import build
from lidar2xodr.simulation.scenarios import Scenario, get_scenario
from lidar2xodr.simulation.simulate import simulate

_DAY_NS = 24 * 3_600_000_000_000
LANES = (1, 2, 3, 2, 1, 3, 2, 1)


def drive(seed: int, k: int, km: float, bias_sigma_m: float | None = None) -> Scenario:
    """Drive ``k`` of road ``seed``; ``bias_sigma_m``: the GNSS's slow bias instead of the
    simulator's (e.g. 0.015: RTK-class)."""
    base = get_scenario("gentle", seed=seed, length_km=km)
    start = base.drive.start_time_ns + k * 9 * _DAY_NS
    params = replace(base.drive, start_lane=LANES[k], start_time_ns=start)
    gnss = base.gnss
    if bias_sigma_m is not None:
        gnss = replace(gnss, bias_sigma_m=bias_sigma_m)
    return replace(base, drive=params, drive_seed_offset=k + 1, gnss=gnss)


def combos(drives: int) -> list[tuple[int, ...]]:
    """Every drive alone, then the first 2, 4, 8, ... of them."""
    out = [(k,) for k in range(drives)]
    n = 2
    while n <= drives:
        out.append(tuple(range(n)))
        n *= 2
    return out


def run(
    seed: int,
    km: float,
    drives: int,
    out: Path,
    *,
    reuse: bool,
    bias_sigma_m: float | None = None,
) -> list[dict[str, float]]:
    """``reuse``: keep single-drive maps already built (a drive alone never goes through the
    fusion, so its map is the same whatever the fusion does; its time is the recorded one)."""
    sims = []
    for k in range(drives):
        sim = out / f"s{seed}" / f"drive{k}"
        if not (sim / "ground_truth.xodr").exists():
            simulate(drive(seed, k, km, bias_sigma_m), sim)
        sims.append(sim)
    truth = read_opendrive(sims[0] / "ground_truth.xodr")
    rows = []
    for combo in combos(drives):
        name = "+".join(str(k) for k in combo) if len(combo) <= 2 else f"0..{combo[-1]}"
        xodr = out / f"s{seed}" / f"map{name}.xodr"
        timing = xodr.with_suffix(".time")
        if reuse and len(combo) == 1 and xodr.exists() and timing.exists():
            elapsed = float(timing.read_text())
        else:
            start = time.perf_counter()
            build(
                [sims[k] / "drive" for k in combo],
                sims[0] / "map.osm",
                xodr,
                workspace=out / f"s{seed}" / f"ws{name}",
                config=load_config(),
                force=True,
            )
            elapsed = time.perf_counter() - start
            timing.write_text(f"{elapsed:.3f}\n")
        ev = evaluate_maps(read_opendrive(xodr), truth)
        rows.append(
            {
                "seed": seed,
                "drives": name,
                "n": len(combo),
                "members": combo,
                "rmse_all_m": ev.rmse_all_m,
                "max_m": ev.max_m,
                "roads": len(read_opendrive(xodr).roads),
                "time_s": elapsed,
            }
        )
        print({k: v for k, v in rows[-1].items() if k != "members"}, flush=True)
    return rows


def summary(rows: list[dict[str, float]], seeds: list[int], sigma_m: float) -> list[str]:
    """Per N: fused RMSE against the best and the mean of its own drives alone, and the
    expectation sigma / sqrt(N) (RMS over seeds is the figure to hold against it)."""
    lines = [
        "| N | fused median (m) | fused max (m) | fused RMS (m) | sigma/sqrt(N) (m) | "
        "best single median (m) | mean single median (m) | fused <= best | fused <= mean |",
        "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for n in sorted({int(r["n"]) for r in rows}):
        fused, best, mean = [], [], []
        for seed in seeds:
            single = {
                r["members"][0]: r["rmse_all_m"] for r in rows if r["seed"] == seed and r["n"] == 1
            }
            for r in rows:
                if r["seed"] != seed or r["n"] != n:
                    continue
                alone = [single[k] for k in r["members"]]
                fused.append(r["rmse_all_m"])
                best.append(min(alone))
                mean.append(float(np.mean(alone)))
        f, b, m = np.array(fused), np.array(best), np.array(mean)
        lines.append(
            f"| {n} | {np.median(f):.3f} | {np.max(f):.3f} | {np.sqrt(np.mean(f**2)):.3f} | "
            f"{sigma_m / np.sqrt(n):.3f} | {np.median(b):.3f} | {np.median(m):.3f} | "
            f"{int(np.sum(f <= b + 1e-9))}/{len(f)} | {int(np.sum(f <= m + 1e-9))}/{len(f)} |"
        )
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, nargs="+", default=[11, 21, 31, 41])
    parser.add_argument("--km", type=float, default=0.5)
    parser.add_argument("--drives", type=int, default=8, choices=range(1, len(LANES) + 1))
    parser.add_argument("--out", type=Path, default=Path("/tmp/bench_multi"))
    parser.add_argument("--results", type=Path, default=None)
    parser.add_argument("--reuse-singles", action="store_true", help=run.__doc__)
    parser.add_argument(
        "--gnss-bias-sigma-m",
        type=float,
        default=None,
        metavar="S",
        help="Slow GNSS bias (m, 1 sigma) instead of the simulator's (e.g. 0.015: RTK-class).",
    )
    args = parser.parse_args()
    rows = [
        r
        for seed in args.seeds
        for r in run(
            seed,
            args.km,
            args.drives,
            args.out,
            reuse=args.reuse_singles,
            bias_sigma_m=args.gnss_bias_sigma_m,
        )
    ]
    sigma_m = args.gnss_bias_sigma_m
    if sigma_m is None:
        sigma_m = get_scenario("gentle").gnss.bias_sigma_m
    commit = head_commit()
    lines = [
        "# Several drives, one map (`benchmarks/bench_multi.py`)",
        "",
        f"Commit `{commit}`, {platform.node()}, {args.km} km per drive, road seeds "
        f"{', '.join(map(str, args.seeds))}; all points of the reference lines against the "
        f"simulator's truth (no 1 m cut). Drives 0-{args.drives - 1}: own drive seeds (own GNSS "
        f"bias), lanes {', '.join(map(str, LANES[: args.drives]))}, nine days apart; time: "
        "the whole build (one process pool, 2 cores). sigma: the simulated GNSS bias, "
        f"{sigma_m:.3f} m 1-sigma per horizontal axis (`GnssParams.bias_sigma_m`, a Gauss-Markov "
        "process slower than a drive of a segment): a single drive's lateral error has about "
        "that sigma, the mean of N independent ones sigma/sqrt(N).",
        "",
        "| seed | drives | RMSE all (m) | max (m) | roads | build time (s) |",
        "| ---: | --- | ---: | ---: | ---: | ---: |",
    ]
    lines.extend(
        f"| {r['seed']} | {r['drives']} | {r['rmse_all_m']:.3f} | {r['max_m']:.3f} | "
        f"{r['roads']} | {r['time_s']:.1f} |"
        for r in rows
    )
    lines += ["", *summary(rows, args.seeds, sigma_m)]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.results is not None:
        args.results.write_text(text, encoding="utf-8")


if __name__ == "__main__":
    main()
