"""Make real drive logs from the frames of ../shared/data/real (or a copy), with their ground truth.

    .venv/bin/python tools/make_real_logs.py --real ../shared/data/real --out sample_logs/real

Writes, each as a bare ROS2 MCAP with CameraInfo plus a `<log>.gt.yaml` ground truth:
- kitti_4frames.mcap: KITTI frames 000001, 000002, 000114, 000008 (one calibration; 10 Hz stamps)
- pjlab_2frames.mcap: PJLab SensorsCalibration v2_ours1 and v2_ours2 (setup C, distorted camera)
- nuscenes_6cam.mcap: the nuScenes sweep with its six cameras on six topics (one scan; T per camera)

Licences: KITTI CC BY-NC-SA 3.0, nuScenes CC BY-NC-SA 4.0 (non-commercial, share-alike), PJLab Apache-2.0.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from calib.io import write_log  # noqa: E402
from calib.io.datasets import frames_index  # noqa: E402
from calib.types import Frame, Image, PointCloud  # noqa: E402

LOGS = {
    "kitti_4frames": (["kitti_object_vis/000001", "kitti_object_vis/000002", "cvml_project_kitti/000114",
                       "mmdet3d_demo_kitti/000008"], "KITTI (Geiger et al., CVPR 2012), CC BY-NC-SA 3.0"),
    "pjlab_2frames": (["sensorscalibration/v2_ours1", "sensorscalibration/v2_ours2"],
                      "PJLab SensorsCalibration, Apache-2.0"),
    "nuscenes_6cam": ([f"mmdet3d_demo_nuscenes/{c}" for c in ("CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT",
                                                               "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT")],
                      "nuScenes (Caesar et al., CVPR 2020), CC BY-NC-SA 4.0"),
}
PERIOD_NS = 100_000_000  # 10 Hz, as the datasets record


def make(real: Path, out: Path, name: str, encoding: str = "jpeg") -> Path:
    keys, licence = LOGS[name]
    refs = {r.key: r for r in frames_index(real / "frames.json")}
    frames, truth = [], {}
    multi_camera = name.startswith("nuscenes")
    for n, key in enumerate(keys):
        s = refs[key].load()
        k = 0 if multi_camera else n  # the nuScenes cameras share one sweep
        stamp = 1_700_000_000_000_000_000 + k * PERIOD_NS
        topic = f"/{key.split('/')[-1].lower()}/image" if multi_camera else "/camera/image"
        cloud = PointCloud(s.xyz.astype(np.float32), s.intensity, None, stamp, "lidar")
        image = Image(s.image, stamp + (0 if not multi_camera else 1_000_000 * n), f"{topic.strip('/').split('/')[0]}_optical")
        frames.append(Frame(n, cloud, image, s.camera, 0, topic, "/lidar/points", s.T_cam_lidar_gt))
        truth[topic] = {"frames": truth.get(topic, {}).get("frames", []) + [key],
                        "T_cam_lidar": np.asarray(s.T_cam_lidar_gt).tolist()}
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.mcap"
    write_log(path, frames, "mcap-ros2", lidar_topic="/lidar/points", image_encoding=encoding)
    gt = {"log": path.name, "licence": licence, "source": "../shared/data/real (frames.json)", "cameras": truth}
    (out / f"{name}.gt.yaml").write_text(yaml.safe_dump(gt, sort_keys=False))
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--real", default=str(Path(__file__).resolve().parents[2] / "shared" / "data" / "real"))
    ap.add_argument("--out", default="sample_logs/real")
    ap.add_argument("--only", nargs="*", default=list(LOGS))
    args = ap.parse_args()
    for name in args.only:
        p = make(Path(args.real), Path(args.out), name)
        print(f"{p}  {p.stat().st_size / 1e6:.1f} MB")
    print(json.dumps({"logs": args.only}))


if __name__ == "__main__":
    main()
