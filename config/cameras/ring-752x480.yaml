# Four 752x480 cameras 90 degrees apart (front, left, back, right): 360 degree coverage.
# Same intrinsics for all four; each rotation_matrix maps camera vectors into body FLU.
version: 1
cameras:
  - name: front
    width_px: 752
    height_px: 480
    camera_matrix: [[315.0, 0, 375.5], [0, 315.0, 239.5], [0, 0, 1]]
    dist_coeffs: [-0.18, 0.03, 0.0003, -0.0002, 0.0]
    body_from_camera: {translation_m: [0.05, 0, 0], rotation_matrix: [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]}
  - name: left
    width_px: 752
    height_px: 480
    camera_matrix: [[315.0, 0, 375.5], [0, 315.0, 239.5], [0, 0, 1]]
    dist_coeffs: [-0.18, 0.03, 0.0003, -0.0002, 0.0]
    body_from_camera: {translation_m: [0, 0.05, 0], rotation_matrix: [[1, 0, 0], [0, 0, 1], [0, -1, 0]]}
  - name: back
    width_px: 752
    height_px: 480
    camera_matrix: [[315.0, 0, 375.5], [0, 315.0, 239.5], [0, 0, 1]]
    dist_coeffs: [-0.18, 0.03, 0.0003, -0.0002, 0.0]
    body_from_camera: {translation_m: [-0.05, 0, 0], rotation_matrix: [[0, 0, -1], [1, 0, 0], [0, -1, 0]]}
  - name: right
    width_px: 752
    height_px: 480
    camera_matrix: [[315.0, 0, 375.5], [0, 315.0, 239.5], [0, 0, 1]]
    dist_coeffs: [-0.18, 0.03, 0.0003, -0.0002, 0.0]
    body_from_camera: {translation_m: [0, -0.05, 0], rotation_matrix: [[-1, 0, 0], [0, 0, -1], [0, -1, 0]]}
