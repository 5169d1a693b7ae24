log: pjlab_2frames.mcap
licence: PJLab SensorsCalibration, Apache-2.0
source: ../shared/data/real (frames.json)
cameras:
  /camera/image:
    frames:
    - sensorscalibration/v2_ours1
    - sensorscalibration/v2_ours2
    T_cam_lidar:
    - - 0.0188623
      - -0.999822
      - -9.36529e-05
      - -0.0323222
    - - 0.0288601
      - 0.000638227
      - -0.999583
      - -0.396685
    - - 0.999405
      - 0.0188516
      - 0.028867
      - -0.0869361
    - - 0.0
      - 0.0
      - 0.0
      - 1.0
