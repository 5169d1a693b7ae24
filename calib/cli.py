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
@click.option("--camera-latency-ms", type=float, default=None,
              help="The camera's stamps minus its exposures, on the LiDAR's clock (default 0; measured where the "
                   "car changes speed or turns).")
@click.option("--readout-ms", type=float, default=None,
              help="A rolling shutter's readout, first row to last (the datasheet's, or line time x rows; default 0: "
                   "a global shutter, the readout then measured where the car moves). Scans are moved to each row's instant.")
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


@main.command()
@click.option("--config", "config_name", default="cpu", show_default=True, help="Network config: cpu, paper, tiny.")
@click.option("--data", default="sim", show_default=True,
              help="sim | kitti:PATH | nuscenes:PATH | frames:INDEX (a frames.json).")
@click.option("--protocol", default="mix", show_default=True, help="mix | i2p | calib-global | calib-prior.")
@click.option("--out", "out_dir", default="runs/cpu", show_default=True, help="Run folder (checkpoints, logs).")
@click.option("--max-steps", default=100_000, show_default=True)
@click.option("--max-minutes", default=60.0, show_default=True, help="Wall-clock budget.")
@click.option("--resume", is_flag=True, help="Continue from the run folder's last checkpoint.")
@click.option("--seed", default=0, show_default=True)
@click.option("--no-sl", is_flag=True, help="Ablation: no self-supervised contrastive module.")
@click.option("--single-stage", is_flag=True, help="Ablation: coarse matching only.")
@click.option("--no-dpnp", is_flag=True, help="Ablation: no differentiable PnP loss.")
@click.option("--no-dc", is_flag=True, help="Ablation: fixed loss weights instead of GradNorm.")
@click.option("--device", default=None, help="cpu or cuda (default: cuda when available).")
@click.option("--threads", type=int, default=None, help="torch CPU threads.")
@_handle_errors
def train(**kwargs) -> None:
    """Train CrossI2P (multi-process: torchrun --nproc_per_node N -m calib.train.loop ...)."""
    from calib.train.loop import train_main

    click.echo(f"run folder: {train_main(**kwargs)}")


@main.command(name="eval")
@click.option("--data", required=True, help="frames:INDEX | kitti:PATH | nuscenes:PATH | synthetic:N")
@click.option("--protocol", default="calib-global", show_default=True, help="i2p | calib-global | calib-prior")
@click.option("--weights", default=None, help="W, or name=path,name2=path2 for several network rows (Table 3).")
@click.option("--noise", default="0.0", show_default=True, help="Point noise sigmas (m), e.g. 0.0,0.1,0.2 (Table 2).")
@click.option("--occlusion", default="0", show_default=True, help="Occlusion patch sizes (px), e.g. 0,16,32.")
@click.option("--methods", default=None, help="Comma list: network, sift (default both).")
@click.option("--out", "out_dir", default=None, help="Folder for table Markdown/CSV and per-sample rows.")
@click.option("--max-samples", type=int, default=None)
@click.option("--seed", default=0, show_default=True, help="Seed of the fixed test perturbations.")
@click.option("--inits", default=None, help="A saved perturbation file to reuse (the same test set).")
@_handle_errors
def eval_cmd(data, protocol, weights, noise, occlusion, methods, out_dir, max_samples, seed, inits) -> None:
    """The paper's tables (RRE, RTE, IR, RMSE, RR, success rates) for our weights on your data."""
    from calib.evaluate.harness import eval_main

    eval_main(data, protocol, weights=weights, noise=noise, occlusion=occlusion, out_dir=out_dir,
              max_samples=max_samples, methods=methods.split(",") if methods else None, seed=seed, inits=inits)


@main.command()
@click.argument("output", type=click.Path())
@click.option("--seed", default=0, show_default=True)
@click.option("--frames", default=77, show_default=True)
@click.option("--rig", "camera", default="kitti_like", show_default=True, help="Rig preset: kitti_like, small, oblique, side, rear, rear_far, wide, fisheye.")
@click.option("--lidar-model", default=None, help="Override the rig's LiDAR (hdl64, vlp32c, vlp16, os1-64, ...).")
@click.option("--format", "fmt", default="mcap-ros2", show_default=True,
              help="mcap-ros2 | mcap-ros1 | ros1-bag | ros2-db3 | ros2-mcap")
@click.option("--time-offset-ms", default=0.0, show_default=True, help="Camera minus LiDAR time offset.")
@click.option("--stamp-latency-ms", default=0.0, show_default=True,
              help="The camera's stamps this much after its exposures (a hidden latency).")
@click.option("--speed-swing", default=0.0, show_default=True, help="Speed swing either side of 8 m/s (m/s).")
@click.option("--readout-ms", default=0.0, show_default=True,
              help="A rolling shutter's readout, first row to last (0: global shutter).")
@click.option("--weave-m", type=float, default=None,
              help="The car weaves this far either side of its lane's centre (default: a gentle weave drawn per seed).")
@click.option("--weave-period-s", default=9.0, show_default=True, help="... once every this many seconds.")
@click.option("--image-encoding", default="jpeg", show_default=True, help="rgb8, jpeg, png, ...")
@click.option("--tf/--no-tf", "write_tf", default=False, help="Write the true mounts to /tf_static.")
@click.option("--point-times/--no-point-times", default=True, show_default=True,
              help="Write each point's time in the sweep (the PointCloud2 field t), as Ouster's and newer Velodyne "
                   "drivers do; without it, as KITTI's and nuScenes' clouds.")
@click.option("--lidar-stamp", type=click.Choice(["forward", "end"]), default="forward", show_default=True,
              help="Where in its sweep each scan is stamped: facing forward (KITTI-like) or at its last firing (ROS's "
                   "Velodyne drivers, nuScenes).")
@click.option("--ego-body", type=click.Choice(["none", "hood"]), default="none", show_default=True,
              help="Draw the ego vehicle's body into the lower part of every image (a bonnet under a forward "
                   "camera, a boot lid under a rear one), as real cars' cameras see it.")
@_handle_errors
def sim(output, seed, frames, camera, lidar_model, fmt, time_offset_ms, stamp_latency_ms, speed_swing, readout_ms,
        weave_m, weave_period_s, image_encoding, write_tf, point_times, lidar_stamp, ego_body) -> None:
    """Write a synthetic drive log with exact ground truth (OUTPUT plus OUTPUT's .gt.yaml)."""
    from calib.sim.writers import make_log

    paths = make_log(output, seed=seed, frames=frames, lidar_model=lidar_model, camera=camera, fmt=fmt,
                     time_offset_ms=time_offset_ms, image_encoding=image_encoding, write_tf=write_tf,
                     stamp_latency_ms=stamp_latency_ms, speed_swing_mps=speed_swing, readout_ms=readout_ms,
                     weave_m=weave_m, weave_period_s=weave_period_s, point_times=point_times, lidar_stamp=lidar_stamp,
                     ego_body=ego_body)
    click.echo(f"wrote {paths['log']} and {paths['ground_truth']}")


def entry() -> None:
    """The console script: ``main``, then an immediate exit with its code. After a run every output is on
    disk, and tearing down the ~1.4 GB of arrays a run leaves (module cleanup, garbage collection) took
    1.2 s after the summary was printed."""
    import os

    code = 0
    try:
        main()
    except SystemExit as done:
        if isinstance(done.code, str):  # sys.exit("message"): print it as Python would
            print(done.code, file=sys.stderr)
            code = 1
        else:
            code = int(done.code or 0)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    entry()
