"""Same inputs, same map, byte for byte (issues 13 and 18 item 6).

Two simulated drives are built and their maps compared with the SHA-256 recorded when the
behaviour last changed on purpose: a refactoring that changes one byte of a map fails here.
The hashes hold for the dependency versions they were recorded with (``RECORDED_WITH``; with
others the test skips and says so): a dependency update re-records them (``python -m
tests.e2e.test_bytes DIR``) and says so in its commit.
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from importlib.metadata import version
from pathlib import Path

import pytest

from lidar2xodr.config import load_config
from lidar2xodr.pipeline import build
from lidar2xodr.simulation.simulate import simulate

#: scenario, length (km), seed -> SHA-256 of the map, with jobs=1; recorded on commit
#: e18ecb2 (issues 15-18 merged; neither changed these maps) with the versions below; the
#: ramps map again on 5c390f6 (issue 14: a chain's median weighs its members by length, so
#: one segment drops a 0.4 m blob 1.1 m beside a 0.9 m marking; the map moves < 0.1 mm);
#: both on 2baf59c and eb862bc (issue 14: chain members past a jump left out; ramp fit knots
#: 20 m, node sigma measured; ramps RMSE all 0.993 -> 0.988 m), and on the commit
#: "Extraction: the jump cut measures from the track every 5 m ..." (< 0.1 mm): the worn/busy
#: map is e18ecb2's again (2baf59c cut two markings of a lane change there, measured from
#: a track tangent of GNSS-noisy poses 0.26 m apart); the ramps map again on the commit
#: "Export: an acceleration lane that runs into a lane drop ..." (its entry ramp joins the
#: acceleration lane, not the last through lane: RMSE over all points 0.988 -> 0.400 m) and
#: on the commit "Extraction: lane widths measured again without the members past a jump"
#: (< 1 mm); both again on the commit "Extraction: the reference line's local fit does not
#: extrapolate ..." (RMSE over all points unchanged to the millimetre); both again on the
#: commit "Export and matching: per-point work in blocks ..." (issue 18 item 2: arc lengths
#: summed row by row instead of by a BLAS product, normal equations summed per block; every
#: number of both maps within 1.4e-8 of the last recording), and on the commit "Extraction:
#: lane widths measured on the matched stripes' guide ..." (worn/busy RMSE over all points
#: 0.078 -> 0.066 m, lane borders 0.067 -> 0.056 m; the ramps map's figures unchanged), and
#: on the commits "Extraction: edge lines placed from their road side ..." and "... for
#: the sample size" (worn/busy 0.066 -> 0.059 m, max 0.124 -> 0.089 m, borders 0.056 ->
#: 0.054 m; ramps 0.400 -> 0.397 m); the ramps map again on the commits "Export: a lane drop
#: (add) fades where its stripes show it ..." and "Export: a fade the stripes do not show
#: ..." (its figures unchanged to the millimetre, its error is the ramps' on 1-3 m OSM; the
#: guessed fade of its lane drop is marked), and on the commit "Export: an exit (entry) lane
#: opens (closes) over the taper its edge line shows ..." (lane borders 0.441 -> 0.442 m), and
#: on the commit "Export: an exit (entry) lane whose taper is not seen runs at least the
#: profile's length ..." (lane borders 0.442 -> 0.401 m, its exit lane 0.946 -> 0.632 m).
EXPECTED = {
    ("worn_busy", 0.5, 21): "8f33eff365a9757443f3efab45c84484718813cf70d57061466cc02eb8bdae2b",
    ("ramps", 0.7, 22): "3401cb3e3da31fb30111ada2dbd73c91b9427ab77f6b8734959073534c66cabc",
}
#: the libraries whose floats (or serialisation) the map depends on, as they were then: a
#: new release of one moves the last digits of a map, so with others the hashes say nothing
#: (the comparisons between executors below still hold whatever the versions)
RECORDED_WITH = {
    "numpy": "2.4.6",
    "scipy": "1.17.1",
    "shapely": "2.2.0",
    "pyproj": "3.7.2",
    "lxml": "6.2.1",
}


def map_sha256(root: Path, scenario: str, length_km: float, seed: int, *, jobs: int) -> str:
    """Simulate the drive (once) and build its map; the SHA-256 of the map file."""
    sim = root / f"{scenario}-{seed}"
    if not (sim / "map.osm").exists():
        simulate(scenario, sim, length_km=length_km, seed=seed)
    out = root / f"{scenario}-{seed}-jobs{jobs}.xodr"
    build(
        [sim / "drive"],
        sim / "map.osm",
        out,
        workspace=root / f"{scenario}-{seed}-jobs{jobs}.ws",
        config=load_config(),
        jobs=jobs,
        force=True,
    )
    return hashlib.sha256(out.read_bytes()).hexdigest()


@pytest.mark.slow
@pytest.mark.parametrize(("scenario", "length_km", "seed"), sorted(EXPECTED))
def test_the_map_is_byte_identical_to_the_recorded_one(
    scenario: str, length_km: float, seed: int, tmp_path: Path
) -> None:
    installed = {name: version(name) for name in RECORDED_WITH}
    if installed != RECORDED_WITH:
        pytest.skip(f"hashes recorded with {RECORDED_WITH}, installed {installed}: re-record")
    sha = map_sha256(tmp_path, scenario, length_km, seed, jobs=1)
    assert sha == EXPECTED[(scenario, length_km, seed)]


#: Every segment's lane assignment counts as ambiguous, so every segment gets the second
#: pass and reads its neighbours' results: the part of the run that depended on which worker
#: finished first (issue 18 item 6).
ALL_AMBIGUOUS = "[extraction]\nambiguity_margin = 1000000.0\n"


def _cli_build(sim: Path, out: Path, config: Path, options: list[str], hash_seed: str) -> str:
    env = {**os.environ, "PYTHONHASHSEED": hash_seed}
    done = subprocess.run(
        [sys.executable, "-m", "lidar2xodr", "build", str(sim / "drive"), "--osm",
         str(sim / "map.osm"), "--out", str(out), "--config", str(config), *options],
        env=env, capture_output=True, text=True, check=False, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert "segments again with their neighbours" in done.stderr
    return hashlib.sha256(out.read_bytes()).hexdigest()


@pytest.mark.slow
def test_same_map_whatever_the_executor_the_workers_and_the_hash_seed(tmp_path: Path) -> None:
    """STYLE.md 13: in-process, a process pool and Dask, other hash seeds: the same bytes,
    with every segment's second pass reading its neighbours' results."""
    scenario, length_km, seed = "ramps", 0.7, 22
    sim = tmp_path / "sim"
    simulate(scenario, sim, length_km=length_km, seed=seed)
    config = tmp_path / "all_ambiguous.toml"
    config.write_text(ALL_AMBIGUOUS, encoding="utf-8")
    runs = {
        "jobs 1, hash seed 1": (["--jobs", "1"], "1"),
        "jobs 2, hash seed 2": (["--jobs", "2"], "2"),
        "jobs 2, hash seed 3": (["--jobs", "2"], "3"),
        "dask 2 workers, hash seed 4": (["--dask-workers", "2"], "4"),
    }
    hashes = {
        name: _cli_build(sim, tmp_path / f"{k}.xodr", config, options, hash_seed)
        for k, (name, (options, hash_seed)) in enumerate(runs.items())
    }
    assert len(set(hashes.values())) == 1, hashes


@pytest.fixture
def dask_cluster(tmp_path: Path) -> Iterator[str]:
    """A ``dask scheduler`` and two ``dask worker`` processes on localhost (issue 18 item 5):
    the address of the scheduler."""
    bin_dir = Path(sys.executable).parent
    scheduler_file = tmp_path / "scheduler.json"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    procs = [
        subprocess.Popen(
            [
                str(bin_dir / "dask"),
                "scheduler",
                "--host",
                "127.0.0.1",
                "--port",
                "0",
                "--no-dashboard",
                "--scheduler-file",
                str(scheduler_file),
            ],
            **quiet,
        )
    ]
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(scheduler_file.read_text())["address"]
        procs += [
            subprocess.Popen(
                [
                    str(bin_dir / "dask"),
                    "worker",
                    address,
                    "--nthreads",
                    "1",
                    "--no-dashboard",
                    "--host",
                    "127.0.0.1",
                ],
                **quiet,
            )
            for _ in range(2)
        ]
        from distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=60)
        yield str(address)
    finally:
        for proc in procs:
            proc.terminate()
        for proc in procs:
            proc.wait(timeout=30)


@pytest.mark.slow
def test_a_dask_scheduler_with_two_workers_gives_the_in_process_map(
    tmp_path: Path, dask_cluster: str
) -> None:
    """``--scheduler`` against a real scheduler and worker processes: the same bytes."""
    sim = tmp_path / "sim"
    simulate("worn_busy", sim, length_km=0.5, seed=21)
    config = tmp_path / "all_ambiguous.toml"
    config.write_text(ALL_AMBIGUOUS, encoding="utf-8")
    inline = _cli_build(sim, tmp_path / "inline.xodr", config, ["--jobs", "1"], "5")
    remote = _cli_build(sim, tmp_path / "remote.xodr", config, ["--scheduler", dask_cluster], "6")
    assert remote == inline


if __name__ == "__main__":  # re-record: python -m tests.e2e.test_bytes DIR
    folder = Path(sys.argv[1])
    folder.mkdir(parents=True, exist_ok=True)
    print(json.dumps({f"{k}": map_sha256(folder, *k, jobs=1) for k in sorted(EXPECTED)}, indent=1))
