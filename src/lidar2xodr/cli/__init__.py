"""Command line: parses arguments, calls one library function per command, formats errors.

Heavy imports live inside the commands (fast ``--help``). Only this module maps
:class:`~lidar2xodr.errors.Lidar2XodrError` and :class:`OSError` (permission denied, disk
full, ...: the line names the file) to exit code 2 and one line on stderr; ``--debug``
shows the traceback instead. The folder an output goes into is created (``--out new/x``).
"""

from __future__ import annotations

import gc
import logging
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import click

from lidar2xodr import __version__
from lidar2xodr.cli.options import (
    allow_partial_option,
    bag_options,
    base_frame_option,
    config_options,
    executor_options,
    existing_path,
    lanelet2_option,
    out_path,
    pose_topic_options,
    workspace_location,
)
from lidar2xodr.cli.output import (
    ProgressReporter,
    echo_inspect,
    echo_json,
    echo_run_summary,
    echo_table,
    worst_stretch,
)
from lidar2xodr.errors import Lidar2XodrError

EXIT_INPUT = 2
log = logging.getLogger("lidar2xodr")


class _Group(click.Group):
    """Turns our errors and the operating system's into one line on stderr and exit code 2."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except (Lidar2XodrError, OSError) as err:
            if ctx.obj and ctx.obj.get("debug"):
                raise
            text = str(err) if isinstance(err, Lidar2XodrError) else _os_error_text(err)
            click.echo(f"lidar2xodr: error: {text}", err=True)
            ctx.exit(EXIT_INPUT)
        except KeyboardInterrupt:
            click.echo("lidar2xodr: interrupted", err=True)
            ctx.exit(130)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="lidar2xodr")
@click.option("--debug", is_flag=True, help="Show tracebacks and debug logging.")
@click.option("-q", "--quiet", is_flag=True, help="Only warnings and errors.")
@click.pass_context
def main(ctx: click.Context, debug: bool, quiet: bool) -> None:
    """OpenDRIVE HD maps from LiDAR test drives and OpenStreetMap."""
    ctx.ensure_object(dict)
    ctx.obj["debug"] = debug
    ctx.obj["quiet"] = quiet
    level = logging.DEBUG if debug else logging.WARNING if quiet else logging.INFO
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    for noisy in ("distributed", "matplotlib", "PIL", "fsspec", "asyncio", "tornado"):
        logging.getLogger(noisy).setLevel(max(level, logging.WARNING))


def run() -> None:
    """The ``lidar2xodr`` command: :func:`main`, whose process then ends without the cyclic
    garbage collector walking every imported module's objects once more (``gc.freeze``):
    that teardown of numpy, scipy, pyproj and the rest took 0.3-0.4 s after the map was
    written (issue 18). Exit handlers, threads and open files end as at any exit."""
    try:
        main()
    finally:
        gc.freeze()


@contextmanager
def _frozen_imports() -> Iterator[None]:
    """The objects of the modules imported so far left out of the cyclic garbage collector
    while a build or a segmentation runs (``gc.freeze``, undone at its end): each full
    collection walked all 90 000 of them again, 0.1 s of the conducting process in a 4 km
    build (issue 18)."""
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def _os_error_text(err: OSError) -> str:
    """``PATH: Permission denied``: the file(s) the error names and the system's reason."""
    names = [os.fsdecode(n) for n in (err.filename, err.filename2) if n is not None]
    return ": ".join([*names, err.strerror]) if names and err.strerror else str(err)


def _progress() -> ProgressReporter:
    """The progress of the running command: bar or log lines, nothing under ``-q``."""
    obj = click.get_current_context().find_root().obj or {}
    return ProgressReporter(quiet=bool(obj.get("quiet")))


@main.command("config")
@click.option("--dump", is_flag=True, help="Print the resolved config as TOML.")
@click.option("--config", "config_path", type=existing_path, help="Config TOML to resolve.")
@click.option("--profile", help="Profile name or TOML path (see --list-profiles).")
@click.option("--list-profiles", is_flag=True, help="List the shipped national profiles.")
def config_cmd(
    dump: bool, config_path: Path | None, profile: str | None, list_profiles: bool
) -> None:
    """Show the configuration and the national marking profiles."""
    from lidar2xodr.config import dump_config, load_config, profile_names

    if list_profiles:
        for name in profile_names():
            click.echo(name)
        return
    del dump  # printing the resolved config is what this command does; --dump says so
    click.echo(dump_config(load_config(config_path, profile=profile)), nl=False)


# @commands: each command below is added by the module that owns it, in pipeline order.
# @inspect
@main.command("inspect")
@click.argument("bags", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--osm", "osm_path", type=click.Path(path_type=Path), help="OSM map (.osm/.pbf).")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
@bag_options
def inspect_cmd(
    *,
    bags: tuple[Path, ...],
    osm_path: Path | None,
    as_json: bool,
    lidar_topic: str | None,
    gnss_topic: str | None,
    imu_topic: str | None,
    odom_topic: str | None,
    odom_origin: tuple[float, float, float] | None,
    calib: Path | None,
    base_frame: str | None,
    lidar_time_offset_s: float,
) -> None:
    """Summarise a drive: topics, LiDAR, GNSS, extrinsic, sensor clocks (and OSM ways near
    it)."""
    from lidar2xodr.config import SegmentationConfig
    from lidar2xodr.io.bag import inspect_drive

    report = inspect_drive(
        bags,
        lidar_topic=lidar_topic,
        fix_topic=gnss_topic,
        imu_topic=imu_topic,
        odom_topic=odom_topic,
        odom_origin=odom_origin,
        calib=calib,
        base_frame=base_frame,
        osm=osm_path,
        lidar_noise=SegmentationConfig().livox_noise,
        lidar_time_offset_s=lidar_time_offset_s,
        clock_tolerance_s=SegmentationConfig().clock_tolerance_s,
    )
    if osm_path is not None:
        from lidar2xodr.io.osm import read_osm
        from lidar2xodr.pipeline.stages import country_profile

        country, chosen = country_profile(read_osm(osm_path))
        report["profile"] = {"osm_country": country, "profile": chosen.name if chosen else None}
    if as_json:
        echo_json(report)
        return
    echo_inspect(report)


# @simulate
@main.command("simulate")
@click.option("--scenario", "scenario_name", help="Scenario name (see --list).")
@click.option("--out", "out_dir", type=out_path, help="Output folder (former output replaced).")
@click.option("--seed", type=int, help="Road seed (the drive seed follows it).")
@click.option("--length-km", type=float, help="Road length in km (default: the scenario's).")
@click.option("--sensor", type=click.Choice(["mid70", "horizon"]), help="LiDAR model.")
@click.option("--plot", is_flag=True, help="Also write plot.png (top view of a 100 m window).")
@click.option("--list", "list_only", is_flag=True, help="List the scenarios and exit.")
def simulate_cmd(
    *,
    scenario_name: str | None,
    out_dir: Path | None,
    seed: int | None,
    length_km: float | None,
    sensor: str | None,
    plot: bool,
    list_only: bool,
) -> None:
    """Simulate a test drive with exact ground truth (bag, OSM, OpenDRIVE, npz)."""
    from lidar2xodr.simulation.scenarios import list_scenarios

    if list_only:
        echo_table(list_scenarios(), ("scenario", "description"))
        return
    if scenario_name is None or out_dir is None:
        raise click.UsageError("--scenario and --out are required (or --list)")
    from lidar2xodr.simulation.scenarios import get_scenario
    from lidar2xodr.simulation.simulate import simulate

    get_scenario(scenario_name, seed=seed, length_km=length_km, sensor=sensor)  # fail early
    with _progress() as reporter:

        def progress(fraction: float) -> None:
            reporter(f"simulate {scenario_name} (%)", 100 * fraction, 100)

        result = simulate(
            scenario_name,
            out_dir,
            seed=seed,
            length_km=length_km,
            sensor=sensor,
            plot=plot,
            progress=progress,
        )
    stats = result.stats
    echo_table(
        [
            ("scenario", result.scenario.name),
            ("seed", result.scenario.seed),
            ("length_m", result.scenario.length_m),
            ("lidar_frames", stats.frames),
            ("lidar_points", stats.points),
            ("duration_s", stats.duration_s),
            ("out", str(result.out_dir)),
            ("files", ", ".join(result.files)),
        ],
        ("item", "value"),
    )


# @segment
@main.command("segment")
@click.argument("bags", nargs=-1, required=True, type=existing_path)
@click.option("--osm", "osm_path", required=True, type=existing_path, help="OSM map (.osm/.pbf).")
@click.option(
    "--workspace", required=True, type=workspace_location, help="Workspace folder or URL to build."
)
@config_options
@bag_options
@click.option("--force", is_flag=True, help="Rebuild even if the workspace is up to date.")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
def segment_cmd(
    *,
    bags: tuple[Path, ...],
    osm_path: Path,
    workspace: Path | str,
    profile: str | None,
    config_path: Path | None,
    poses: str | None,
    lidar_topic: str | None,
    gnss_topic: str | None,
    imu_topic: str | None,
    odom_topic: str | None,
    odom_origin: tuple[float, float, float] | None,
    calib: Path | None,
    base_frame: str | None,
    lidar_time_offset_s: float,
    force: bool,
    as_json: bool,
) -> None:
    """Cut a drive into OSM-edge segments and store them in a workspace (paper III-B)."""
    from lidar2xodr.config import load_config, names_a_profile, with_poses
    from lidar2xodr.pipeline import segment_drive

    with _frozen_imports(), _progress() as progress:
        store = segment_drive(
            bags,
            osm_path,
            workspace,
            config=with_poses(load_config(config_path, profile=profile), poses),
            lidar_topic=lidar_topic,
            fix_topic=gnss_topic,
            imu_topic=imu_topic,
            odom_topic=odom_topic,
            calib=calib,
            base_frame=base_frame,
            lidar_time_offset_s=lidar_time_offset_s,
            odom_origin=odom_origin,
            profile_from_osm=profile is None and not names_a_profile(config_path),
            force=force,
            progress=progress,
        )
    records = list(store.manifest().values())
    if as_json:
        echo_json([r.to_json() for r in records])
        return
    echo_table(
        [
            (r.id, r.way_id, r.edge_id, r.length_m, r.passes, r.frames, r.points, r.status)
            for r in records
        ],
        ("id", "way", "edge", "length_m", "passes", "frames", "points", "status"),
    )


# @segment-plot
@main.command("segment-plot")
@click.argument("workspace", type=existing_path)
@click.argument("segment_id")
@click.option("--out", "out", type=out_path, default=Path("segment.png"), show_default=True)
def segment_plot_cmd(workspace: Path, segment_id: str, out: Path) -> None:
    """Draw the paper's Fig. 4 for one segment (markings, directions, stripes, reference)."""
    from lidar2xodr.review.segment_plot import plot_workspace_segment

    click.echo(str(plot_workspace_segment(workspace, segment_id, out_path=out)))


# @build
@main.command("build")
@click.argument("bags", nargs=-1, required=True, type=existing_path)
@click.option("--osm", "osm_path", required=True, type=existing_path, help="OSM map (.osm/.pbf).")
@click.option("--out", required=True, type=out_path, help="OpenDRIVE file to write.")
@click.option(
    "--workspace",
    type=workspace_location,
    help="Workspace folder or fsspec URL (default: OUT.workspace).",
)
@config_options
@executor_options
@bag_options
@click.option("--scenario", "scenario_out", type=out_path, help="Also write OpenSCENARIO here.")
@lanelet2_option
@click.option("--objects-topic", help="Object list topic for --scenario (default: auto).")
@click.option("--min-track-s", default=2.0, show_default=True, help="Shortest track kept.")
@click.option("--force", is_flag=True, help="Redo finished segments.")
@allow_partial_option
@click.option("--json", "as_json", is_flag=True, help="Print the run statistics as JSON.")
def build_cmd(
    *,
    bags: tuple[Path, ...],
    osm_path: Path,
    out: Path,
    workspace: Path | str | None,
    profile: str | None,
    config_path: Path | None,
    poses: str | None,
    jobs: int | None,
    scheduler: str | None,
    dask_workers: int | None,
    lidar_topic: str | None,
    gnss_topic: str | None,
    imu_topic: str | None,
    odom_topic: str | None,
    odom_origin: tuple[float, float, float] | None,
    calib: Path | None,
    base_frame: str | None,
    lidar_time_offset_s: float,
    scenario_out: Path | None,
    lanelet2: Path | None,
    objects_topic: str | None,
    min_track_s: float,
    force: bool,
    allow_partial: bool,
    as_json: bool,
) -> None:
    """Build the OpenDRIVE map of a drive: segment, extract, export (paper Fig. 2)."""
    if scheduler is None and dask_workers is None:
        _start_fork_server(jobs)
    from lidar2xodr.config import load_config, names_a_profile, with_poses
    from lidar2xodr.pipeline import build

    with _frozen_imports(), _progress() as progress:
        stats = build(
            bags,
            osm_path,
            out,
            workspace=workspace or out.with_name(out.name + ".workspace"),
            config=with_poses(load_config(config_path, profile=profile), poses),
            jobs=jobs,
            scheduler=scheduler,
            dask_workers=dask_workers,
            lidar_topic=lidar_topic,
            fix_topic=gnss_topic,
            imu_topic=imu_topic,
            odom_topic=odom_topic,
            calib=calib,
            base_frame=base_frame,
            lidar_time_offset_s=lidar_time_offset_s,
            odom_origin=odom_origin,
            profile_from_osm=profile is None and not names_a_profile(config_path),
            scenario=scenario_out,
            objects_topic=objects_topic,
            min_track_s=min_track_s,
            force=force,
            allow_partial=allow_partial,
            lanelet2=lanelet2,
            progress=progress,
        )
    if as_json:
        echo_json(stats.as_dict())
        return
    echo_run_summary(stats)
    extra = [str(p) for p in (scenario_out, lanelet2) if p is not None]
    click.echo(f"wrote {out}" + "".join(f" and {p}" for p in extra))


#: what the fork server of a local pool imports (``lidar2xodr.pipeline.executor``'s
#: preload: the executor and :data:`lidar2xodr.pipeline.WORKER_MODULES`)
FORK_SERVER_PRELOAD = (
    "lidar2xodr.pipeline.executor",
    "lidar2xodr.pipeline.tasks",
    "lidar2xodr.extraction",
    "lidar2xodr.pipeline.freeze",
)


def _start_fork_server(jobs: int | None) -> None:
    """Start the server a local pool forks its workers from (``pipeline.executor``) before
    this process imports the pipeline (issue 18): each import takes about 1 s, and the two
    then share the two cores, instead of the workers' import starting after this one and
    the first segment waiting for it. The pool uses the running server."""
    if (jobs if jobs is not None else (os.cpu_count() or 1)) < 2:
        return
    import multiprocessing
    from multiprocessing import forkserver

    if "forkserver" not in multiprocessing.get_all_start_methods():
        return
    multiprocessing.get_context("forkserver").set_forkserver_preload(list(FORK_SERVER_PRELOAD))
    forkserver.ensure_running()


# @export
@main.command("export")
@click.argument("workspace", type=existing_path)
@click.option("--out", required=True, type=out_path, help="OpenDRIVE file to write.")
@click.option("--accuracy-m", type=float, help="Measured accuracy for the header's dataQuality.")
@allow_partial_option
@lanelet2_option
def export_cmd(
    workspace: Path,
    out: Path,
    accuracy_m: float | None,
    allow_partial: bool,
    lanelet2: Path | None,
) -> None:
    """Re-export the map from a workspace without reprocessing (after manual correction)."""
    from lidar2xodr.pipeline import export_workspace
    from lidar2xodr.segmentation.workspace import Workspace

    store = Workspace.open(workspace)
    report = export_workspace(
        store, out, accuracy_m=accuracy_m, allow_partial=allow_partial, lanelet2=lanelet2
    )
    if lanelet2 is not None:
        click.echo(
            f"wrote {lanelet2}: Lanelet2, map origin lat {store.frame.lat0_deg:.7f} "
            f"lon {store.frame.lon0_deg:.7f} (local_x / local_y tags in the map frame)"
        )
    click.echo(
        f"wrote {out}: {report.roads} roads, {report.junctions} junctions, "
        f"{report.converted_length_m:.0f} of {report.driven_length_m:.0f} m converted, "
        f"{report.bridged_length_m:.0f} m bridged, {report.guessed_length_m:.0f} m of lanes guessed"
    )
    for segment_id in report.failed:
        click.echo(f"for manual work: {segment_id}")


# @evaluate
@main.command("evaluate")
@click.argument("maps", nargs=-1, required=True, type=existing_path)
@click.option("--reference", type=existing_path, help="Reference map (.xodr, or Lanelet2 .osm).")
@click.option("--reference-index", type=int, help="Use MAPS[K] as the reference.")
@click.option("--json", "as_json", is_flag=True, help="Print the figures as JSON.")
@click.option("--plot", type=out_path, help="Draw both maps, errors coloured (PNG).")
@click.option(
    "--osm", type=existing_path,
    help="The maps' OSM input: ramp figures where its link ways are within 0.5 m of the truth.",
)  # fmt: skip
@click.option("--step-m", type=float, default=0.5, show_default=True, help="Sample spacing.")
@click.option(
    "--coverage-radius-m", type=float, default=1.0, show_default=True,
    help="Samples farther than this from the reference do not count.",
)  # fmt: skip
@click.option(
    "--drivability-step-m", type=float,
    help="Lane sample spacing of the drivability check (default: the config's, 2 m).",
)  # fmt: skip
def evaluate_cmd(
    *,
    maps: tuple[Path, ...],
    reference: Path | None,
    reference_index: int | None,
    as_json: bool,
    plot: Path | None,
    osm: Path | None,
    step_m: float,
    coverage_radius_m: float,
    drivability_step_m: float | None,
) -> None:
    """Accuracy of MAPS against a reference map (paper IV, Table I), the same over all
    points (no radius), and where a simulated car following each lane would jump."""
    from lidar2xodr.config import EvaluationConfig
    from lidar2xodr.evaluation.metrics import evaluate_files

    rows = evaluate_files(
        list(maps),
        reference=reference,
        reference_index=reference_index,
        step_m=step_m,
        coverage_radius_m=coverage_radius_m,
        drivability_step_m=drivability_step_m or EvaluationConfig().drivability_step_m,
        plot=plot,
        osm=osm,
    )
    if as_json:
        echo_json({name: e.as_dict() for name, e in rows})
        return
    header = ["map", "RMSE m", "mean m", "σ m", "evaluated km", "coverage %", "border RMSE m",
              "lanes %", "marks %", "gaps", "kinks"]  # fmt: skip
    table = [
        [name, e.rmse_m, e.mean_m, e.std_m, e.evaluated_length_m / 1000, 100 * e.coverage,
         e.lane_border_rmse_m, 100 * e.lane_count_agreement, 100 * e.road_mark_agreement,
         e.gaps, e.kinks]
        for name, e in rows
    ]  # fmt: skip
    echo_table(table, header)
    click.echo(f"samples every {step_m} m; only samples within {coverage_radius_m} m of the "
               "reference count toward RMSE, mean and σ")  # fmt: skip
    click.echo("")
    header = ["map", "RMSE all m", "p99 m", "max m", "> 0.5 m (m)", "> 1 m (m)",
              "border RMSE all m", "worst stretch > 0.5 m", "drivability problems"]  # fmt: skip
    table = [
        [name, e.rmse_all_m, e.p99_m, e.max_m, e.length_over_0_5_m, e.length_over_1_m,
         e.lane_border_rmse_all_m, worst_stretch(e), e.drivability_problems]
        for name, e in rows
    ]  # fmt: skip
    echo_table(table, header)
    click.echo("all points: every sample of every road of the map, distance to the nearest "
               "reference line, no radius")  # fmt: skip
    for name, e in rows:
        per = " ".join(f"{v:.3f}" for v in e.lane_border_rmse_by_border_m) or "-"
        click.echo(f"{name}: border RMSE all per border from the left (m): {per}")
    if osm is not None:
        click.echo("")
        header = ["map", "ramp km", "OSM right km", "RMSE m", "max m", "> 0.5 m (m)"]
        table = [
            [name, e.ramp_length_m / 1000, e.ramp_osm_good_length_m / 1000,
             e.ramp_osm_good_rmse_m, e.ramp_osm_good_max_m, e.ramp_osm_good_over_0_5_m]
            for name, e in rows
        ]  # fmt: skip
        echo_table(table, header)
        click.echo("ramps: samples of the ramp roads where the OSM link way is within 0.5 m "
                   "of the reference")  # fmt: skip
    for name, e in rows:
        if name == "all" and len(rows) > 1:
            continue
        for issue in e.drivability_issues:
            click.echo(f"{name}: drivability (step {e.drivability_step_m:g} m): {issue}")


# @demo
@main.command("demo")
@click.option("--out", type=out_path, default=Path("lidar2xodr-demo"), show_default=True)
@click.option("--scenario", default="gentle", show_default=True, help="Simulator scenario.")
@click.option("--length-km", default=2.0, show_default=True, help="Length of the drive.")
@click.option("--jobs", type=int, help="Worker processes (default: all cores).")
def demo_cmd(out: Path, scenario: str, length_km: float, jobs: int | None) -> None:
    """Simulate a short drive, build its map, evaluate it against the truth (a few minutes)."""
    from lidar2xodr.demo import run_demo

    with _progress() as progress:
        result = run_demo(out, scenario=scenario, length_km=length_km, jobs=jobs, progress=progress)
    echo_run_summary(result.stats)
    ev = result.evaluation
    click.echo("")
    echo_table(
        [
            ("RMSE (m)", 0.337, ev.rmse_m),
            ("mean distance (m)", 0.243, ev.mean_m),
            ("standard deviation (m)", 0.201, ev.std_m),
            ("evaluated length (km)", 44.8, ev.evaluated_length_m / 1000),
            ("coverage of the truth (%)", "-", 100 * ev.coverage),
            ("lane-border RMSE (m)", "-", ev.lane_border_rmse_m),
            ("success rate by distance (%)", 91.6, 100 * result.stats.success_rate),
        ],
        ("accuracy against the ground truth", "paper (Table I)", "this run"),
    )
    click.echo("")
    for name, path in result.files.items():
        click.echo(f"{name:18s} {path}")


# @scenario
@main.command("scenario")
@click.argument("bags", nargs=-1, required=True, type=existing_path)
@click.option("--xodr", required=True, type=existing_path, help="The drive's OpenDRIVE map.")
@click.option("--out", required=True, type=out_path, help="OpenSCENARIO file to write.")
@click.option("--objects-topic", help="Object list topic (default: auto-detect by type).")
@click.option("--min-track-s", default=2.0, show_default=True, help="Shortest track kept (s).")
@pose_topic_options
@base_frame_option
def scenario_cmd(
    *,
    bags: tuple[Path, ...],
    xodr: Path,
    out: Path,
    objects_topic: str | None,
    min_track_s: float,
    gnss_topic: str | None,
    imu_topic: str | None,
    odom_topic: str | None,
    odom_origin: tuple[float, float, float] | None,
    base_frame: str | None,
) -> None:
    """Write the recorded ego and traffic as OpenSCENARIO 1.2 on the map (paper IV)."""
    from lidar2xodr.pipeline import write_drive_scenario

    count = write_drive_scenario(
        bags,
        xodr,
        out,
        objects_topic=objects_topic,
        min_track_s=min_track_s,
        fix_topic=gnss_topic,
        imu_topic=imu_topic,
        odom_topic=odom_topic,
        odom_origin=odom_origin,
        base_frame=base_frame,
    )
    click.echo(f"wrote {out}: {count} entities on {xodr}")


# @report
@main.command("report")
@click.argument("workspace", type=existing_path)
@click.option("--out", required=True, type=out_path, help="HTML file to write.")
@click.option("--reference", type=existing_path, help="Reference OpenDRIVE map (accuracy).")
@click.option("--xodr", type=existing_path, help="The exported map (default: export it).")
def report_cmd(workspace: Path, out: Path, reference: Path | None, xodr: Path | None) -> None:
    """One self-contained HTML page: overview, run table, accuracy, failed/flagged plots."""
    import tempfile

    from lidar2xodr.pipeline import export_workspace
    from lidar2xodr.review.report import report
    from lidar2xodr.segmentation.workspace import Workspace

    store = Workspace.open(workspace)
    with tempfile.TemporaryDirectory(prefix="lidar2xodr-report-") as tmp:
        if reference is not None and xodr is None:
            xodr = Path(tmp) / "map.xodr"
            export_workspace(store, xodr, allow_partial=True)
        report(store, out, reference=reference, xodr=xodr)
    click.echo(f"wrote {out}")


# @geojson
@main.command("export-geojson")
@click.argument("workspace", type=existing_path)
@click.option("--out", required=True, type=out_path, help="GeoJSON file to write (WGS84).")
def export_geojson_cmd(workspace: Path, out: Path) -> None:
    """Reference lines and stripes of every segment as GeoJSON for QGIS."""
    from lidar2xodr.review.segments_geojson import export_geojson
    from lidar2xodr.segmentation.workspace import Workspace

    count = export_geojson(Workspace.open(workspace), out)
    click.echo(f"wrote {out}: {count} features")


@main.command("import-geojson")
@click.argument("workspace", type=existing_path)
@click.argument("geojson", type=existing_path)
def import_geojson_cmd(workspace: Path, geojson: Path) -> None:
    """Take back hand-edited reference lines; their segments become "manual"."""
    from lidar2xodr.review.segments_geojson import import_geojson
    from lidar2xodr.segmentation.workspace import Workspace

    changed = import_geojson(Workspace.open(workspace), geojson)
    echo_table([(sid, "manual") for sid in changed], ("segment", "status"))
    click.echo(f"{len(changed)} segment(s) changed")
