# Forward camera of the 752x480 four-camera ring (OpenCV conventions: x right, y down, z forward).
# About 100 degrees horizontal field of view; barrel distortion typical of a wide M12 lens.
version: 1
name: front
width_px: 752
height_px: 480
camera_matrix: [[315.0, 0, 375.5], [0, 315.0, 239.5], [0, 0, 1]]
dist_coeffs: [-0.18, 0.03, 0.0003, -0.0002, 0.0]
# rotation_matrix maps camera-frame vectors into the body frame (FLU): camera z -> body x.
body_from_camera: {translation_m: [0.05, 0, 0], rotation_matrix: [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]}
