image_width: 1920
image_height: 1080
camera_name: sim_webcam_1080p
camera_matrix:
  rows: 3
  cols: 3
  data:
  - 1000.4
  - 0.0
  - 971.1
  - 0.0
  - 996.5
  - 538.6
  - 0.0
  - 0.0
  - 1.0
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data:
  - 0.0919
  - -0.061
  - 0.0007
  - -0.0004
  - 0.012
rectification_matrix:
  rows: 3
  cols: 3
  data:
  - 1.0
  - 0.0
  - 0.0
  - 0.0
  - 1.0
  - 0.0
  - 0.0
  - 0.0
  - 1.0
projection_matrix:
  rows: 3
  cols: 4
  data:
  - 1000.4
  - 0.0
  - 971.1
  - 0.0
  - 0.0
  - 996.5
  - 538.6
  - 0.0
  - 0.0
  - 0.0
  - 1.0
  - 0.0
