"""Camera model and camera/ring files."""

import re
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from swarmpilot.errors import ConfigError
from swarmpilot.vision.camera import default_camera, load_camera, load_ring, ring_cameras

ROOT = Path(__file__).resolve().parents[3]
FRONT = ROOT / "config" / "cameras" / "front.yaml"
RING = ROOT / "config" / "cameras" / "ring-752x480.yaml"


def test_shipped_camera_and_ring_files_load_and_match_the_built_in_models():
    assert load_camera(FRONT) == default_camera()
    ring = load_ring(RING)
    assert [c.name for c in ring] == ["front", "left", "back", "right"]
    for a, b in zip(ring, ring_cameras(), strict=True):
        assert np.allclose(a.rot_body_from_cam, b.rot_body_from_cam)
        assert np.allclose(a.t_body_from_cam_m, b.t_body_from_cam_m)


def test_ring_cameras_look_90_degrees_apart_covering_all_directions():
    axes = [c.rot_body_from_cam @ np.array([0.0, 0.0, 1.0]) for c in load_ring(RING)]
    assert np.allclose(axes, [[1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]], atol=1e-12)


def test_projection_agrees_with_opencv_project_points():
    cam = default_camera()
    rng = np.random.default_rng(3)
    pts = np.column_stack([rng.uniform(-1.5, 1.5, 200), rng.uniform(-1, 1, 200), rng.uniform(1, 5, 200)])
    ours = cam.project(pts)
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), cam.camera_matrix, np.array(cam.dist))
    assert np.abs(ours - ref.reshape(-1, 2)).max() < 1e-6


def test_undistortion_inverts_distortion_to_the_image_corners():
    cam = default_camera()
    v, u = np.mgrid[0:480:17, 0:752:23].astype(float)
    uv = np.stack([u.ravel(), v.ravel()], axis=1)
    assert np.abs(cam.normalized_to_pixels(cam.pixels_to_normalized(uv)) - uv).max() < 1e-4


def test_forward_camera_mounting_maps_optical_axis_to_body_forward():
    cam = default_camera()
    assert np.allclose(cam.cam_to_body([0, 0, 2.0]), [2.05, 0, 0])
    assert np.allclose(cam.cam_to_body([1.0, 0, 0]), [0.05, -1.0, 0])  # image right = body right (-y)


def _write(tmp_path, data, name="cam.yaml"):
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return p


def _front_dict():
    return yaml.safe_load(FRONT.read_text())


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda d: d.pop("width_px"), "width_px"),
        (lambda d: d.update(width_px="752"), "width_px"),
        (lambda d: d.update(height_px=-5), "height_px"),
        (lambda d: d.update(dist_coeffs=[0.1, 0.2]), "dist_coeffs"),
        (lambda d: d.update(dist_coeffs=[-2.0, 0, 0, 0, 0]), "dist_coeffs"),
        (lambda d: d.update(camera_matrix=[[300, 1, 376], [0, 300, 240], [0, 0, 1]]), "camera_matrix"),
        (lambda d: d.update(camera_matrix=[[-300, 0, 376], [0, 300, 240], [0, 0, 1]]), "camera_matrix"),
        (lambda d: d["body_from_camera"].update(rotation_matrix=[[1, 0, 0], [0, 1, 0], [0, 0, 2]]),
         "body_from_camera.rotation_matrix"),
        (lambda d: d["body_from_camera"].update(rotation_matrix=[[-1, 0, 0], [0, 1, 0], [0, 0, 1]]),
         "body_from_camera.rotation_matrix"),
        (lambda d: d.update(bogus=1), "bogus"),
        (lambda d: d.update(version=2), "version"),
    ],
)
def test_bad_camera_file_gives_one_line_error_naming_file_and_field(tmp_path, mutate, field):
    d = _front_dict()
    mutate(d)
    p = _write(tmp_path, d)
    with pytest.raises(ConfigError) as exc:
        load_camera(p)
    msg = str(exc.value)
    assert "\n" not in msg and str(p) in msg and re.search(re.escape(field), msg)


def test_unreadable_or_non_mapping_camera_file_is_a_config_error(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load_camera(tmp_path / "missing.yaml")
    p = tmp_path / "list.yaml"
    p.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_camera(p)
    p.write_text("version: 1\nwidth_px: [\n")
    with pytest.raises(ConfigError, match="YAML"):
        load_camera(p)


def test_bad_ring_entry_names_the_camera_index(tmp_path):
    d = yaml.safe_load(RING.read_text())
    d["cameras"][2]["dist_coeffs"] = [0, 0, 0]
    with pytest.raises(ConfigError, match=r"cameras\[2\]\.dist_coeffs"):
        load_ring(_write(tmp_path, d))
    d = yaml.safe_load(RING.read_text())
    d["cameras"][1]["name"] = "front"
    with pytest.raises(ConfigError, match="unique"):
        load_ring(_write(tmp_path, d))
