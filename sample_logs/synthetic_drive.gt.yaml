# calib calibration result (calib_version 1). T_a_b maps points from frame b into frame a;
# the camera frame is the optical frame (x right, y down, z forward).
calib_version: 1
created: '2026-12-14T20:55:25Z'
log: synthetic_drive.mcap
camera:
  topic: /camera/image_raw
  frame_id: camera_optical
  width: 1242
  height: 375
  distortion_model: plumb_bob
  K:
  - [721.5377, 0.0, 609.5593]
  - [0.0, 721.5377, 172.854]
  - [0.0, 0.0, 1.0]
  D: [0.0, 0.0, 0.0, 0.0, 0.0]
lidar: {topic: /lidar/points, frame_id: lidar}
T_cam_lidar:
  matrix:
  - [-0.002636251799645813, -0.9999904328858313, -0.003490603566237813, 0.060431965673755215]
  - [-0.005226775495294315, 0.003504347075042229, -0.9999801999887294, -0.0787974474398716]
  - [0.9999828653503872, -0.0026179550006466697, -0.00523596383141958, -0.27025717345107936]
  - [0.0, 0.0, 0.0, 1.0]
  translation_m: [0.060431965673755215, -0.0787974474398716, -0.27025717345107936]
  quat_xyzw: [0.49977379006824973, -0.5028360972290346, 0.49847164936764055, 0.4989068378575244]
T_lidar_cam:
  matrix:
  - [-0.002636251799645813, -0.005226775495294315, 0.9999828653503872, 0.27]
  - [-0.9999904328858313, 0.003504347075042229, -0.0026179550006466697, 0.06]
  - [-0.003490603566237813, -0.9999801999887294, -0.00523596383141958, -0.08000000000000018]
  - [0.0, 0.0, 0.0, 1.0]
  translation_m: [0.27, 0.06, -0.08000000000000018]
  quat_xyzw: [-0.49977379006824973, 0.5028360972290346, -0.49847164936764055, 0.4989068378575244]
uncertainty:
  rotation_deg: [0.0, 0.0, 0.0]
  translation_m: [0.0, 0.0, 0.0]
  covariance_6x6:
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  - [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
quality:
  verdict: PASS
  reasons: [synthetic ground truth (calib.sim)]
  frames_total: 0
  frames_used: 0
  inlier_ratio: 0.0
  reprojection_rmse_px: 0.0
  heldout_rmse_px: 0.0
method: {source: calib.sim, seed: 11, frames: 16, rig: kitti_like, lidar_model: vlp32c, time_offset_ms: 0.0, speed_mps: 8.0, motion_distortion: true}
