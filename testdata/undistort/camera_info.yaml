image_width: 968
image_height: 608
camera_name: golden
camera_matrix:
  rows: 3
  cols: 3
  data: [691.2, 0, 480.25, 0, 688.4, 306.75, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.27, 0.08, 0.0012, -0.0008, -0.009]
