image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [885.153919, 0, 263.151942, 0, 884.0249679999999, 271.933681, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.178795, -0.5381009999999999, 0.00186, -0.012486, 0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [885.153919, 0, 263.151942, 0, 0, 884.0249679999999, 271.933681, 0, 0, 0, 1, 0]
