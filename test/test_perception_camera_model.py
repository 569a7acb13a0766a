"""Camera model: projection round trips, default coverage of the paper's window, scaling and
calibration input (CameraInfo dicts, OpenCV FileStorage YAML, ROS camera_info YAML)."""

from __future__ import annotations

import pytest

pytest.importorskip("hypothesis", reason="not installed: pip install -r requirements.txt")

import math
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from lettuce_harvester.params import ParamError
from lettuce_harvester.perception.camera_model import (
    CameraIntrinsics,
    CameraModel,
    CameraMounting,
    GroundSamplingGrid,
    intrinsics_from_camera_info,
    intrinsics_from_opencv_yaml,
    load_calibration,
    load_camera_model,
    scale_intrinsics,
)

DISTORTED = CameraIntrinsics(k1=-0.21, k2=0.06, p1=0.0012, p2=-0.0008, k3=-0.004)


def test_default_footprint_covers_window_with_head_margin() -> None:
    """A head of 0.30 m diameter centred anywhere in the paper's window (y 0.93-1.35 m,
    x +-0.15 m) lies fully inside the default 640x480 image."""
    cam = CameraModel()
    edge = 0.15  # largest head radius, m
    xs = np.linspace(-0.15 - edge, 0.15 + edge, 13)
    ys = np.linspace(0.93 - edge, 1.35 + edge, 13)
    pts = np.array([(x, y) for x in xs for y in ys])
    uv = cam.ground_to_pixel(pts)
    assert np.all(uv[:, 0] >= 0) and np.all(uv[:, 0] <= 639)
    assert np.all(uv[:, 1] >= 0) and np.all(uv[:, 1] <= 479)
    hfov, vfov = cam.field_of_view_deg()
    assert hfov == pytest.approx(53.9, abs=0.1) and vfov == pytest.approx(41.7, abs=0.1)


def test_image_top_is_forward_and_right_is_right() -> None:
    """Axis conventions: u grows with vehicle x (right), v grows towards the vehicle (-y)."""
    cam = CameraModel()
    uv = cam.ground_to_pixel(np.array([[0.0, 1.14], [0.1, 1.14], [0.0, 1.24]]))
    assert uv[0] == pytest.approx([319.5, 239.5])
    assert uv[1, 0] > uv[0, 0] and uv[1, 1] == pytest.approx(uv[0, 1])
    assert uv[2, 1] < uv[0, 1] and uv[2, 0] == pytest.approx(uv[0, 0])


@settings(max_examples=25, deadline=None)
@given(x=st.floats(-0.4, 0.4), y=st.floats(0.8, 1.5), pitch=st.floats(0.9, math.pi / 2),
       yaw=st.floats(-0.4, 0.4), z=st.floats(0.0, 0.3))
def test_round_trip_with_distortion_and_tilt(x: float, y: float, pitch: float, yaw: float,
                                             z: float) -> None:
    """pixel_to_ground(ground_to_pixel(p)) == p (to 0.1 mm) for a tilted, yawed, distorted
    camera and any projection-plane height."""
    cam = CameraModel(DISTORTED, CameraMounting(x_m=0.05, y_m=0.6, height_m=1.2,
                                                pitch_rad=pitch, yaw_rad=yaw))
    uv = cam.ground_to_pixel(np.array([[x, y]]), z)
    back = cam.pixel_to_ground(uv, z)
    assert np.allclose(back, [[x, y]], atol=1e-4)


def test_distortion_matches_opencv_projectpoints() -> None:
    """Our plumb-bob projection agrees with cv2.projectPoints to 1e-6 px."""
    cam = CameraModel(DISTORTED)
    pts = np.array([[-0.4, 0.8], [0.3, 1.5], [0.0, 1.14], [0.45, 0.9]])
    ours = cam.ground_to_pixel(pts)
    from lettuce_harvester.perception.camera_model import rotation_vehicle_to_camera
    r = rotation_vehicle_to_camera(cam.mounting)
    rvec, _ = cv2.Rodrigues(r)
    tvec = -r @ cam.position
    obj = np.column_stack((pts, np.zeros(len(pts))))
    theirs, _ = cv2.projectPoints(obj, rvec, tvec, cam.intrinsics.matrix,
                                  cam.intrinsics.distortion)
    assert np.allclose(ours, theirs.reshape(-1, 2), atol=1e-6)


def test_horizon_pixels_are_nan() -> None:
    """A forward-looking camera's upper rows never reach the ground: NaN, not garbage."""
    cam = CameraModel(mounting=CameraMounting(pitch_rad=0.1, height_m=1.0))
    g = cam.pixel_to_ground(np.array([[320.0, 0.0], [320.0, 479.0]]))
    assert np.isnan(g[0]).all() and np.isfinite(g[1]).all()


def test_pixels_past_the_distortion_models_reach_are_nan() -> None:
    """Strong barrel distortion (k1 = -0.34) stops being invertible not far past the image
    corner: a pixel whose undistortion does not converge has no ray (NaN ground point), not
    a finite wrong one; the image's own corner still round-trips within 0.01 px. (Cut balls
    may be reported with their centre outside the image.)"""
    cam = CameraModel(intrinsics=CameraIntrinsics(k1=-0.34))
    corner = np.array([[0.0, 0.0]])
    g = cam.pixel_to_ground(corner)
    assert np.isfinite(g).all()
    assert np.abs(cam.ground_to_pixel(g) - corner).max() < 0.01
    far = np.array([[-60.0, -60.0]])
    assert np.isnan(cam.pixel_to_ground(far)).all()


def test_scaled_intrinsics_project_the_same_point() -> None:
    """A 2x resized image sees a ground point at 2x the pixel coordinates (pixel edges)."""
    cam = CameraModel()
    big = cam.scaled(1280, 960)
    p = np.array([[0.07, 1.31]])
    uv, uv2 = cam.ground_to_pixel(p)[0], big.ground_to_pixel(p)[0]
    assert uv2 == pytest.approx((uv + 0.5) * 2 - 0.5)
    assert big.scaled(640, 480).intrinsics.fx == pytest.approx(630.0)
    with pytest.raises(ParamError):
        scale_intrinsics(cam.intrinsics, 0, 10)


def test_camera_info_dict_ros2_and_ros1_spellings() -> None:
    """CameraInfo K/D (ROS 1 capitals, ROS 2 lower case) map to fx, fy, cx, cy, k1..k3."""
    k = [600.0, 0, 330.0, 0, 610.0, 250.0, 0, 0, 1]
    d = [-0.1, 0.02, 0.001, 0.002, 0.0]
    a = intrinsics_from_camera_info({"width": 640, "height": 480, "k": k, "d": d,
                                     "distortion_model": "plumb_bob"})
    b = intrinsics_from_camera_info({"width": 640, "height": 480, "K": k, "D": d})
    assert a == b
    assert (a.fx, a.fy, a.cx, a.cy, a.k1, a.p2) == (600.0, 610.0, 330.0, 250.0, -0.1, 0.002)


def test_camera_info_errors_name_the_key() -> None:
    """Missing K, a 4-element K, or a fisheye model are ParamErrors that say what is wrong."""
    with pytest.raises(ParamError, match="'k' or 'K'"):
        intrinsics_from_camera_info({"width": 640, "height": 480})
    with pytest.raises(ParamError, match="9 finite numbers"):
        intrinsics_from_camera_info({"width": 640, "height": 480, "k": [1, 2, 3, 4]})
    with pytest.raises(ParamError, match="equidistant"):
        intrinsics_from_camera_info({"width": 640, "height": 480, "k": [1] * 9,
                                     "distortion_model": "equidistant"})
    with pytest.raises(ParamError, match="fx"):
        intrinsics_from_camera_info({"width": 640, "height": 480,
                                     "k": [-5, 0, 1, 0, 5, 1, 0, 0, 1]})


OPENCV_4_CALIBRATION = """%YAML:1.0
---
calibration_time: "Mon 01 Jan 2024"
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 612.5, 0., 318.2, 0., 611.0, 242.7, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.12, 0.03, 5.0e-04, -4.0e-04, 1.0e-03 ]
"""


def test_opencv_yaml_1_0_file(tmp_path: Path) -> None:
    """An OpenCV 4 ``%YAML:1.0`` calibration (as calibrateCamera samples write) loads."""
    path = tmp_path / "calib.yaml"
    path.write_text(OPENCV_4_CALIBRATION)
    intr = load_calibration(path)
    assert intr == intrinsics_from_opencv_yaml(path)
    assert (intr.width_px, intr.fx, intr.cy, intr.k1, intr.k3) == (640, 612.5, 242.7, -0.12,
                                                                    0.001)


def test_opencv_filestorage_round_trip(tmp_path: Path) -> None:
    """Whatever header this OpenCV writes, a cv2.FileStorage calibration loads back exactly;
    a file without camera_matrix is refused naming the key."""
    path = tmp_path / "calib.yml"
    k = np.array([[612.5, 0, 318.2], [0, 611.0, 242.7], [0, 0, 1]])
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 800)
    fs.write("image_height", 600)
    fs.write("camera_matrix", k)
    fs.write("distortion_coefficients", np.array([[-0.12, 0.03, 0.0005, -0.0004, 0.001]]))
    fs.release()
    intr = load_calibration(path)
    assert (intr.width_px, intr.height_px, intr.fx, intr.p1) == (800, 600, 612.5, 0.0005)
    bad = tmp_path / "bad.yaml"
    bad.write_text("%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n")
    with pytest.raises(ParamError, match="camera_matrix"):
        load_calibration(bad)


def test_ros_camera_info_yaml(tmp_path: Path) -> None:
    """The camera_calibration / camera_info_manager YAML layout (data lists) loads."""
    path = tmp_path / "cam.yaml"
    path.write_text(
        "image_width: 1280\nimage_height: 960\ncamera_name: front\n"
        "camera_matrix: {rows: 3, cols: 3, data: [1260, 0, 639.5, 0, 1260, 479.5, 0, 0, 1]}\n"
        "distortion_model: plumb_bob\n"
        "distortion_coefficients: {rows: 1, cols: 5, data: [0.01, 0, 0, 0, 0]}\n")
    intr = load_calibration(path)
    assert (intr.width_px, intr.fx, intr.k1) == (1280, 1260.0, 0.01)


def test_params_file_with_calibration_file(tmp_path: Path) -> None:
    """config/camera.yaml may point at a calibration file (relative path); it replaces the
    intrinsics, and an out-of-range mounting value is refused naming key and range."""
    (tmp_path / "cal.yaml").write_text(
        "width: 640\nheight: 480\nk: [700, 0, 320, 0, 700, 240, 0, 0, 1]\nd: [0, 0, 0, 0, 0]\n")
    cfg = tmp_path / "camera.yaml"
    cfg.write_text("camera_node:\n  ros__parameters:\n    intrinsics:\n"
                   "      calibration_file: cal.yaml\n    mounting:\n      height_m: 1.3\n")
    cam = load_camera_model(cfg)
    assert cam.intrinsics.fx == 700.0 and cam.mounting.height_m == 1.3
    cfg.write_text("camera_node:\n  ros__parameters:\n    mounting:\n      height_m: 50.0\n")
    with pytest.raises(ParamError, match=r"mounting.height_m.*\[0.05, 10.0\]"):
        load_camera_model(cfg)


def test_metres_per_pixel_default() -> None:
    """1.59 mm per pixel at the image centre of the default camera (1 m / 630 px)."""
    gsd = CameraModel().metres_per_pixel(np.array([[319.5, 239.5]]))[0]
    assert gsd == pytest.approx(1.0 / 630.0, rel=1e-6)
    tilted = CameraModel(mounting=replace(CameraMounting(), pitch_rad=1.0))
    g = tilted.metres_per_pixel(np.array([[320.0, 50.0], [320.0, 450.0]]))
    assert g[0] > g[1]  # farther rows cover more ground per pixel


@pytest.mark.parametrize("camera", [
    CameraModel(),
    CameraModel(intrinsics=DISTORTED, mounting=CameraMounting(pitch_rad=math.radians(60))),
    CameraModel(intrinsics=CameraIntrinsics(k1=-0.21),
                mounting=CameraMounting(pitch_rad=math.radians(60))),
    CameraModel(intrinsics=DISTORTED, mounting=CameraMounting(pitch_rad=math.radians(80),
                                                              yaw_rad=0.3)),
    CameraModel(mounting=CameraMounting(pitch_rad=math.radians(30))),
    CameraModel(mounting=CameraMounting(pitch_rad=math.radians(21))),  # horizon in view
    CameraModel(intrinsics=DISTORTED).scaled(333, 250),
    CameraModel(intrinsics=DISTORTED).scaled(1920, 1440),
], ids=["straight-down", "pitched-60deg-distorted", "pitched-60deg-k1", "pitched-80deg-yawed",
        "pitched-30deg", "pitched-21deg", "distorted-333x250", "distorted-1920x1440"])
def test_ground_sampling_grid_matches_the_exact_rays(camera: CameraModel) -> None:
    """Everywhere in the image and up to 100 px beyond its edges, at the soil and at a head
    height, the grid's metres per pixel is within 1e-3 of ``metres_per_pixel`` (NaN where
    that is NaN; the check at the cells' centres holds it to about
    ``SAMPLING_GRID_TOLERANCE``): bilinear where its cell passed the check, exact rays
    elsewhere."""
    rng = np.random.default_rng(11)
    w, h = camera.size
    uv = np.column_stack((rng.uniform(-100, w + 100, 3000), rng.uniform(-100, h + 100, 3000)))
    for z in (0.0, 0.25):
        grid = GroundSamplingGrid.of(camera, z)
        exact = camera.metres_per_pixel(uv, z)
        got = np.array(grid.at([(float(u), float(v)) for u, v in uv]))
        np.testing.assert_array_equal(np.isnan(got), np.isnan(exact))
        np.testing.assert_allclose(got, exact, rtol=1e-3)
        assert math.isnan(grid.at([(math.nan, 1.0)])[0])
        assert math.isnan(grid.at([(1.0, math.inf)])[0])


def test_ground_sampling_grid_serves_the_image_of_a_usual_camera_from_its_cells() -> None:
    """For a straight-down camera or a 60-degree one with lens distortion, every cell over the
    image passes the accuracy check (no exact rays in the frame's lookups); with the horizon
    in view the cells near it fail it; the grid has 80 cells across at any resolution."""
    for camera in (CameraModel(), CameraModel(intrinsics=DISTORTED), *(
            CameraModel(intrinsics=d, mounting=CameraMounting(pitch_rad=math.radians(60)))
            for d in (DISTORTED, CameraIntrinsics(k1=-0.21)))):
        grid = GroundSamplingGrid.of(camera)
        inside = [row[8:-8] for row in grid.usable[8:-8]]
        assert all(all(row) for row in inside)
    low = GroundSamplingGrid.of(CameraModel(mounting=CameraMounting(pitch_rad=math.radians(21))))
    assert not all(low.usable[8]) and all(low.usable[-9])
    for size in ((640, 480), (1920, 1440), (333, 250)):
        grid = GroundSamplingGrid.of(CameraModel().scaled(*size))
        assert len(grid.usable[0]) == 80 + 2 * 8
