image_width: 1280
image_height: 800
camera_name: fisheye_front
camera_matrix:
  rows: 3
  cols: 3
  data: [412.5, 0, 640.25, 0, 411.75, 399.5, 0, 0, 1]
distortion_model: equidistant
distortion_coefficients:
  rows: 1
  cols: 4
  data: [-0.0123, 0.0045, -0.0011, 0.0002]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [412.5, 0, 640.25, 0, 0, 411.75, 399.5, 0, 0, 0, 1, 0]
