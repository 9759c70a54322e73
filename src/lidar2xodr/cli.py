"""Command line: parses arguments, calls one library function per command, formats errors.

Heavy imports live inside the commands (fast ``--help``). Only this module maps
:class:`~lidar2xodr.errors.Lidar2XodrError` to exit code 2 and one line on stderr;
``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import click

from lidar2xodr import __version__
from lidar2xodr.errors import Lidar2XodrError

EXIT_INPUT = 2
log = logging.getLogger("lidar2xodr")


class _Group(click.Group):
    """Turns our errors into one line on stderr and exit code 2."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except Lidar2XodrError as err:
            if ctx.obj and ctx.obj.get("debug"):
                raise
            click.echo(f"lidar2xodr: error: {err}", err=True)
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
    level = logging.DEBUG if debug else logging.WARNING if quiet else logging.INFO
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    for noisy in ("distributed", "matplotlib", "PIL", "fsspec", "asyncio", "tornado"):
        logging.getLogger(noisy).setLevel(max(level, logging.WARNING))


def echo_json(data: Any) -> None:
    """Machine output: sorted keys, stable floats."""
    click.echo(json.dumps(data, indent=2, sort_keys=True, default=str))


def echo_table(rows: Sequence[Sequence[Any]], header: Sequence[str]) -> None:
    """A plain aligned text table."""
    cells = [[str(h) for h in header], *[[_cell(v) for v in row] for row in rows]]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    for n, row in enumerate(cells):
        click.echo("  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)).rstrip())
        if n == 0:
            click.echo("  ".join("-" * w for w in widths))


def _cell(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.3f}"
    return str(value)


existing_path = click.Path(exists=True, path_type=Path)
out_path = click.Path(dir_okay=True, path_type=Path)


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
# @simulate
# @segment
# @segment-plot
# @build
# @export
# @evaluate
# @demo
# @scenario
# @report
# @geojson
