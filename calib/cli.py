"""The calib command line. Only parses flags and turns typed errors into one line and an exit code.

Heavy imports (torch, open3d, rerun) happen inside the commands so `calib --help` and `calib export` answer
fast.
"""

from __future__ import annotations

import functools
import sys
import traceback

import click

from calib import __version__
from calib.errors import CalibError

EXAMPLES = """
\b
Examples:
  calib topics drive.mcap                       # what is in the log, what would be paired
  calib run drive.mcap                          # -> calib_out/drive/calibration.yaml, report.md, run.rrd
  calib run drive.bag --camera all --init tf    # every camera, the log's tf_static as prior
  calib view calib_out/drive                    # open the reprojection overlays in Rerun
  calib export calib_out/drive/calibration.yaml --format autoware -o sensor_kit_calibration.yaml
"""


def _handle_errors(fn):
    """Run a command; CalibError -> one line on stderr and its exit code (traceback with --debug)."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        debug = bool(click.get_current_context().find_root().params.get("debug"))
        try:
            return fn(*args, **kwargs)
        except CalibError as err:
            if debug:
                traceback.print_exc()
            click.echo(f"calib: error: {err}", err=True)
            sys.exit(err.exit_code)
        except KeyboardInterrupt:
            click.echo("calib: interrupted", err=True)
            sys.exit(130)
        except Exception as err:  # an unexpected bug: still one line unless --debug
            if debug:
                raise
            click.echo(f"calib: internal error: {type(err).__name__}: {err} (rerun with --debug)", err=True)
            sys.exit(3)

    return wrapper


@click.group(epilog=EXAMPLES, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="calib")
@click.option("--debug", is_flag=True, help="Show tracebacks.")
def main(debug: bool) -> None:
    """Targetless LiDAR-camera calibration from an ordinary drive log (CrossI2P)."""


@main.command()
@click.argument("log", type=click.Path())
@click.option("--intrinsics", type=click.Path(), help="camera_info or OpenCV YAML for logs without CameraInfo.")
@click.option("--json", "as_json", is_flag=True, help="Machine-readable output.")
@_handle_errors
def topics(log: str, intrinsics: str | None, as_json: bool) -> None:
    """List topics, rates, the camera/LiDAR pairs calib would use and sync statistics."""
    import json

    from calib.io.summary import format_summary, summarize_log

    summary = summarize_log(log, intrinsics=intrinsics)
    click.echo(json.dumps(summary, indent=2) if as_json else format_summary(summary))


@main.command()
@click.argument("log", type=click.Path())
@click.option("--camera", default=None, help="Image topic, or 'all' for every camera (default: the only one).")
@click.option("--lidar", default=None, help="PointCloud2 topic (default: the only one).")
@click.option("--intrinsics", type=click.Path(), help="camera_info / OpenCV YAML when the log has no CameraInfo.")
@click.option("--init", "init", default=None, help="Prior: calibration.yaml, 'tf', or 'x y z roll pitch yaw' (m, deg).")
@click.option("--max-frames", default=50, show_default=True, help="Frames used, spread over the drive.")
@click.option("--weights", default=None, help="Network weights (.pt); default: the shipped crossi2p-cpu.")
@click.option("--device", default="cpu", type=click.Choice(["cpu", "cuda"]), show_default=True)
@click.option("--out", "out_dir", default=None, help="Output folder (default ./calib_out/<log name>/).")
@click.option("--rerun/--no-rerun", "write_rerun", default=True, show_default=True, help="Write run.rrd.")
@click.option("--spawn", is_flag=True, help="Open the Rerun viewer at the end (needs a display).")
@click.option("--config", "config_path", type=click.Path(), help="YAML overriding pipeline defaults.")
@click.option("--receive-time", is_flag=True, help="Sync on log receive time instead of header stamps.")
@click.option("--sync-tolerance-ms", type=float, default=None, help="Max scan-image gap (default: half the LiDAR period).")
@_handle_errors
def run(**kwargs) -> None:
    """Calibrate the LiDAR against the camera(s) of LOG. Exit 0 PASS/WARN, 2 FAIL."""
    from calib.runner import run_from_cli

    sys.exit(run_from_cli(**kwargs))


@main.command()
@click.argument("calibration", type=click.Path())
@click.option("--format", "fmt", required=True, help="yaml, json, ros-tf, urdf, autoware, apollo, kitti, opencv.")
@click.option("-o", "--output", default=None, help="Output file (default: stdout).")
@click.option("--parent-frame", default=None, help="Override the parent (LiDAR) frame name.")
@click.option("--child-frame", default=None, help="Override the child (camera) frame name.")
@_handle_errors
def export(calibration: str, fmt: str, output: str | None, parent_frame, child_frame) -> None:
    """Write CALIBRATION (a calibration.yaml) in a vehicle stack's format."""
    from calib.export import export_calibration

    options = {k: v for k, v in {"parent_frame": parent_frame, "child_frame": child_frame}.items() if v}
    text = export_calibration(calibration, fmt, output, **options)
    if output is None:
        click.echo(text, nl=False)


@main.command()
@click.argument("out_dir", type=click.Path())
@_handle_errors
def view(out_dir: str) -> None:
    """Open a run's run.rrd in the Rerun viewer."""
    from calib.viz.rerun import view_run

    view_run(out_dir)


if __name__ == "__main__":
    main()
