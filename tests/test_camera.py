"""Camera files and the camera model."""

import json

import numpy as np
import pytest

from dashvo.camera.io import read_camera, write_camera
from dashvo.camera.model import CameraModel
from dashvo.errors import CameraError


def test_reads_opencv_yaml_from_real_calibration(data_dir):
    cam = read_camera(data_dir / "calibration/opencv_chessboard/left_intrinsics.yml")
    assert (cam.width, cam.height) == (640, 480)
    assert cam.fx == pytest.approx(535.9157, abs=1e-3)
    assert cam.cx == pytest.approx(342.2832, abs=1e-3)
    assert cam.dist[0] == pytest.approx(-0.26637, abs=1e-4)


def test_reads_kitti_calib_and_needs_image_size(data_dir):
    calib = data_dir / "kitti/snippet_a/calib.txt"
    cam = read_camera(calib, (1226, 370))
    assert cam.fx == pytest.approx(707.0912) and cam.cy == pytest.approx(183.1104)
    with pytest.raises(CameraError, match="no image size"):
        read_camera(calib)


def test_write_then_read_round_trip(tmp_path):
    K = np.array([[500.0, 0, 320], [0, 505.0, 240], [0, 0, 1]])
    cam = CameraModel(K, 640, 480, np.array([0.1, -0.05, 0.001, 0.002, 0.01]))
    write_camera(tmp_path / "cam.yaml", cam, {"rms": 0.3})
    back = read_camera(tmp_path / "cam.yaml")
    assert np.allclose(back.K, K) and np.allclose(back.dist, cam.dist)
    assert (back.width, back.height) == (640, 480)


def test_reads_json_filestorage(tmp_path):
    doc = {"image_width": 640, "image_height": 480,
           "camera_matrix": {"type_id": "opencv-matrix", "rows": 3, "cols": 3, "dt": "d",
                             "data": [500.0, 0, 320, 0, 500.0, 240, 0, 0, 1]},
           "distortion_coefficients": {"type_id": "opencv-matrix", "rows": 5, "cols": 1,
                                       "dt": "d", "data": [0.1, 0, 0, 0, 0]}}
    (tmp_path / "cam.json").write_text(json.dumps(doc))
    cam = read_camera(tmp_path / "cam.json")
    assert cam.fx == 500.0 and cam.dist[0] == pytest.approx(0.1)


def test_reads_ros_camera_info(tmp_path):
    (tmp_path / "ros.yaml").write_text(
        "image_width: 752\nimage_height: 480\ncamera_name: cam0\n"
        "camera_matrix:\n  rows: 3\n  cols: 3\n  data: [458.654, 0, 367.215, 0, 457.296, 248.375,"
        " 0, 0, 1]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n"
        "  data: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05, 0.0]\n")
    cam = read_camera(tmp_path / "ros.yaml")
    assert cam.fx == pytest.approx(458.654) and cam.width == 752
    assert cam.dist[0] == pytest.approx(-0.28340811)


@pytest.mark.parametrize("text, message", [
    ("%YAML:1.0\n---\nimage_width: 640\n", "no camera_matrix"),
    ("not: [valid", "not valid"),
    ("%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n  rows: 2\n  cols: 2\n  dt: d\n"
     "  data: [1, 0, 0, 1]\nimage_width: 10\nimage_height: 10\n", "9 values"),
])
def test_malformed_camera_files_raise_camera_error(tmp_path, text, message):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(CameraError, match=message):
        read_camera(p)


def test_missing_and_binary_camera_files(tmp_path):
    with pytest.raises(CameraError, match="not found"):
        read_camera(tmp_path / "none.yaml")
    (tmp_path / "bin.yaml").write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(CameraError):
        read_camera(tmp_path / "bin.yaml")


def test_scaling_keeps_the_field_of_view_and_refuses_other_aspect():
    cam = CameraModel.from_fov(1600, 900, 90.0)
    half = cam.scaled(800, 450)
    assert half.hfov_deg == pytest.approx(90.0, abs=0.01)
    assert half.fx == pytest.approx(cam.fx / 2)
    assert half.cx == pytest.approx((800 - 1) / 2)
    with pytest.raises(CameraError, match="aspect ratio"):
        cam.scaled(800, 800)
    assert cam.is_guess and "guess" in cam.source


def test_undistort_points_inverts_distortion():
    import cv2

    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    dist = np.array([-0.2, 0.05, 0, 0, 0])
    cam = CameraModel(K, 640, 480, dist)
    ideal = np.array([[100.0, 80.0], [500.0, 400.0], [320.0, 240.0]])
    rays = np.c_[(ideal - K[:2, 2]) / 500.0, np.ones(3)]
    distorted, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), K, dist)
    assert np.allclose(cam.undistort_points(distorted.reshape(-1, 2)), ideal, atol=0.05)


def test_fisheye_model_round_trip_and_undistortion(tmp_path):
    import cv2

    K = np.array([[300.0, 0, 320], [0, 300.0, 240], [0, 0, 1]])
    D = np.array([0.05, -0.01, 0.002, -0.0005])
    cam = CameraModel(K, 640, 480, D, model="fisheye")
    write_camera(tmp_path / "fish.yaml", cam)
    back = read_camera(tmp_path / "fish.yaml")
    assert back.model == "fisheye" and np.allclose(back.dist, D)
    ideal = np.array([[50.0, 40.0], [600.0, 420.0], [320.0, 240.0]])
    rays = np.c_[(ideal - K[:2, 2]) / 300.0, np.ones(3)].reshape(-1, 1, 3)
    distorted, _ = cv2.fisheye.projectPoints(rays, np.zeros(3), np.zeros(3), K, D)
    assert np.allclose(back.undistort_points(distorted.reshape(-1, 2)), ideal, atol=0.05)
    assert back.scaled(320, 240).model == "fisheye"


def test_ros_equidistant_is_fisheye(tmp_path):
    (tmp_path / "ros.yaml").write_text(
        "image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n"
        "  data: [300, 0, 320, 0, 300, 240, 0, 0, 1]\ndistortion_model: equidistant\n"
        "distortion_coefficients:\n  rows: 1\n  cols: 4\n  data: [0.05, -0.01, 0.002, 0.0]\n")
    assert read_camera(tmp_path / "ros.yaml").model == "fisheye"


def test_focal_scale_keeps_the_lens_model_and_everything_but_fx_fy():
    K = np.array([[300.0, 0.5, 320], [0, 310.0, 240], [0, 0, 1]])
    D = np.array([0.05, -0.01, 0.002, -0.0005])
    fish = CameraModel(K, 640, 480, D, source="wide.yaml", model="fisheye")
    longer = fish.with_focal_scale(1.1)
    assert longer.model == "fisheye" and np.array_equal(longer.dist, D)
    assert (longer.fx, longer.fy, longer.K[0, 1]) == pytest.approx((330.0, 341.0, 0.55))
    assert (longer.cx, longer.cy, longer.width, longer.height) == (320, 240, 640, 480)
    assert longer.source == "wide.yaml" and not longer.is_guess
    assert fish.fx == 300.0  # the original is left as it was
    guess = CameraModel.from_fov(640, 480).with_focal_scale(0.9)
    assert guess.is_guess and guess.model == "pinhole"
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(CameraError, match="focal scale"):
            fish.with_focal_scale(bad)


def test_an_equidistant_fisheye_without_coefficients_is_not_a_pinhole():
    """k1..k4 = 0 is the equidistant projection r = f theta: a ray 60 deg off the axis lands
    f pi / 3 from the centre, not f tan(60 deg) (a pinhole's)."""
    K = np.array([[300.0, 0, 320], [0, 300.0, 240], [0, 0, 1]])
    cam = CameraModel(K, 640, 480, np.zeros(4), model="fisheye")
    assert cam.has_distortion
    r = 300.0 * np.pi / 3
    ideal = cam.undistort_points(np.array([[320.0 + r, 240.0]]))
    assert np.allclose(ideal, [[320.0 + 300.0 * np.tan(np.pi / 3), 240.0]], atol=1e-3)
    assert abs(cam.hfov_deg - 2 * np.degrees(320.0 / 300.0)) < 1e-6


@pytest.mark.parametrize("model, dist", [("pinhole", [-0.2, 0.05, 0.001, -0.002, 0.0]),
                                         ("fisheye", [0.05, -0.01, 0.002, -0.0005]),
                                         ("fisheye", [0.0, 0.0, 0.0, 0.0])])
def test_distort_points_is_the_lens_projection(model, dist):
    """Ideal pixels -> the pixels OpenCV's projection of their rays gives; undistorting
    brings them back (to OpenCV's iterative undistortion's accuracy)."""
    import cv2

    K = np.array([[400.0, 0, 330], [0, 410.0, 235], [0, 0, 1]])
    D = np.array(dist)
    cam = CameraModel(K, 640, 480, D, model=model)
    ideal = np.stack(np.meshgrid(np.linspace(-20, 660, 7), np.linspace(-20, 500, 5)),
                     axis=-1).reshape(-1, 2)
    rays = np.c_[(ideal - K[:2, 2]) / [400.0, 410.0], np.ones(len(ideal))].reshape(-1, 1, 3)
    project = cv2.fisheye.projectPoints if model == "fisheye" else cv2.projectPoints
    expected, _ = project(rays, np.zeros(3), np.zeros(3), K, D)
    distorted = cam.distort_points(ideal)
    assert np.allclose(distorted, expected.reshape(-1, 2), atol=1e-6)
    assert np.allclose(cam.undistort_points(distorted), ideal, atol=0.1)
    fine = cam.ideal_grid(40)
    assert fine.shape == (12, 16, 2)
    assert np.allclose(fine[2, 3], cam.undistort_points(np.array([[120.0, 80.0]]))[0])


@pytest.mark.parametrize("fisheye", [True, False])
def test_camera_from_a_diagonal_field_of_view_sees_it_at_the_corners(fisheye):
    cam = CameraModel.from_diagonal_fov(848, 480, 137.4 if fisheye else 100.0, fisheye, "test")
    assert cam.is_guess and cam.model == ("fisheye" if fisheye else "pinhole")
    corner = cam.undistort_points(np.array([[-0.5, -0.5]]))[0]  # the image's outer corner
    ray = np.array([(corner[0] - cam.cx) / cam.fx, (corner[1] - cam.cy) / cam.fy, 1.0])
    angle = np.degrees(np.arccos(ray[2] / np.linalg.norm(ray)))
    assert abs(2 * angle - (137.4 if fisheye else 100.0)) < 0.05


def test_a_camera_file_with_an_apostrophe_in_a_field_reads_back(tmp_path):
    """OpenCV writes an apostrophe in a double-quoted string as \\', which YAML has not; a
    video path written beside the intrinsics (refine-focal) must not make the file
    unreadable."""
    cam = CameraModel.from_fov(640, 480)
    write_camera(tmp_path / "c.yaml", cam, {"refine_video": "/videos/Bob's drive.mp4",
                                            "note": 'say "hi" \\ back'})
    assert "\\'" in (tmp_path / "c.yaml").read_text()
    assert np.allclose(read_camera(tmp_path / "c.yaml").K, cam.K)
