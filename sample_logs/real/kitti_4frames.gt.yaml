log: kitti_4frames.mcap
licence: KITTI (Geiger et al., CVPR 2012), CC BY-NC-SA 3.0
source: ../shared/data/real (frames.json)
cameras:
  /camera/image:
    frames:
    - kitti_object_vis/000001
    - kitti_object_vis/000002
    - cvml_project_kitti/000114
    - mmdet3d_demo_kitti/000008
    T_cam_lidar:
    - - 0.00023477360359614417
      - -0.9999441291849619
      - -0.010563477561976897
      - 0.057052448034155205
    - - 0.010449408117001641
      - 0.01056535384657118
      - -0.999889606251239
      - -0.07546671812438228
    - - 0.9999453681417875
      - 0.00012436534551018598
      - 0.010451303222999059
      - -0.2693869237688938
    - - 0.0
      - 0.0
      - 0.0
      - 1.0
