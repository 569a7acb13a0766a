"""TF transforms, the mpc/heads markers and compressed-image decoding (no rclpy).

The camera's static transforms are checked against the camera model itself: a ground point
projected through ``CameraModel.ground_to_pixel`` lands on the same pixel as the point moved
into ``camera_optical_frame`` with the broadcast transforms and projected with the pinhole.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from lettuce_harvester.control.geometry import Pose, tip_position
from lettuce_harvester.nodes import conversions as cv
from lettuce_harvester.perception.camera_model import CameraModel, CameraMounting


def apply(tf: cv.Transform, p: np.ndarray) -> np.ndarray:
    """Child-frame points (n, 3) -> parent frame."""
    return np.asarray(p, float) @ cv.quaternion_to_matrix(tf.rotation).T + tf.translation


def invert(tf: cv.Transform, p: np.ndarray) -> np.ndarray:
    """Parent-frame points (n, 3) -> child frame."""
    return (np.asarray(p, float) - tf.translation) @ cv.quaternion_to_matrix(tf.rotation)


@pytest.mark.parametrize("theta", [0.0, 0.3, -1.2, 2.5])
def test_matrix_quaternion_round_trip(theta: float) -> None:
    for axis in np.eye(3):
        q = (*(math.sin(theta / 2) * axis), math.cos(theta / 2))
        q = tuple(-c for c in q) if q[3] < 0 else q
        assert np.allclose(cv.matrix_to_quaternion(cv.quaternion_to_matrix(q)), q, atol=1e-12)
    assert np.allclose(cv.quaternion_to_matrix(cv.yaw_to_quaternion(theta)),
                       [[math.cos(theta), -math.sin(theta), 0],
                        [math.sin(theta), math.cos(theta), 0], [0, 0, 1]])


def test_odom_to_base_link_is_the_odometry_pose_and_places_the_tip() -> None:
    pose = Pose(0.31, 1.2, 0.2)
    tf = cv.pose_to_transform(pose)
    assert (tf.parent, tf.child) == ("odom", "base_link")
    # same numbers as the Odometry message
    (x, y), = cv.vehicle_to_rep103(np.array([[pose.x, pose.y]]))
    assert tf.translation == pytest.approx((x, y, 0.0))
    assert cv.quaternion_to_yaw(*tf.rotation) == pytest.approx(pose.theta)
    # odom <- base_link <- harvest_unit puts the tip where eqs. 10-11 put it
    hu = cv.harvest_unit_transform(0.93)
    assert (hu.parent, hu.child) == ("base_link", "harvest_unit")
    tip_odom = apply(tf, apply(hu, np.zeros((1, 3))))
    tx, ty = tip_position(pose, 0.93)
    assert cv.rep103_to_vehicle(tip_odom[:, :2])[0] == pytest.approx((tx, ty))


@pytest.mark.parametrize("mount", [
    CameraMounting(),
    CameraMounting(x_m=0.05, y_m=1.0, height_m=1.2, pitch_rad=1.2, yaw_rad=0.0),
    CameraMounting(x_m=-0.1, y_m=1.3, height_m=0.9, pitch_rad=1.0, yaw_rad=0.3),
])
def test_camera_tf_matches_the_camera_model_projection(mount: CameraMounting) -> None:
    model = CameraModel(mounting=mount)
    link, optical = cv.camera_transforms(mount)
    assert (link.parent, link.child) == ("base_link", "camera_link")
    assert (optical.parent, optical.child) == ("camera_link", "camera_optical_frame")
    k = model.intrinsics
    ground = np.array([[0.0, 1.14], [0.1, 1.0], [-0.2, 1.3], [0.15, 1.4]])  # core vehicle
    uv = model.ground_to_pixel(ground)
    base = np.column_stack((cv.vehicle_to_rep103(ground), np.zeros(len(ground))))
    p_opt = invert(optical, invert(link, base))
    assert (p_opt[:, 2] > 0).all()  # in front of the camera
    uv_tf = np.column_stack((k.fx * p_opt[:, 0] / p_opt[:, 2] + k.cx,
                             k.fy * p_opt[:, 1] / p_opt[:, 2] + k.cy))
    assert np.allclose(uv_tf, uv, atol=1e-6)
    # the camera centre: mounting position in REP-103 base_link
    assert link.translation == pytest.approx((mount.y_m, -mount.x_m, mount.height_m))


def test_default_camera_link_looks_down_and_optical_axes_are_rep103() -> None:
    link, optical = cv.camera_transforms(CameraMounting())
    r_link = cv.quaternion_to_matrix(link.rotation)
    assert r_link[:, 0] == pytest.approx((0, 0, -1), abs=1e-12)  # camera_link x: down
    assert r_link[:, 2] == pytest.approx((1, 0, 0), abs=1e-12)  # camera_link z: forward
    r_opt = r_link @ cv.quaternion_to_matrix(optical.rotation)
    assert r_opt[:, 2] == pytest.approx((0, 0, -1), abs=1e-12)  # optical z: the axis
    assert r_opt[:, 0] == pytest.approx((0, -1, 0), abs=1e-12)  # optical x: image right
    assert r_opt[:, 1] == pytest.approx((-1, 0, 0), abs=1e-12)  # image down: backwards
    # camera_link -> optical is the rotation ROS camera drivers use (z forward, x right)
    r = cv.quaternion_to_matrix(cv.OPTICAL_FROM_CAMERA_LINK)
    assert np.allclose(r, [[0, 0, 1], [-1, 0, 0], [0, -1, 0]])


# ----------------------------------------------------------------- messages (rosbags Jazzy)

typesys = pytest.importorskip("rosbags.typesys", reason="rosbags (pip install rosbags==0.11.9) "
                              "provides the ROS 2 Jazzy message classes")
TS = typesys.get_typestore(typesys.Stores.ROS2_JAZZY)
F = cv.RosbagsFactory(TS)


def cdr(msg: object, name: str) -> object:
    return TS.deserialize_cdr(TS.serialize_cdr(msg, name), name)


def test_transform_stamped_and_odometry_transform() -> None:
    pose = Pose(0.2, 3.0, -0.1)
    odom = cv.pose_to_odometry(F, pose, cv.s_to_stamp(F, 12.5), 0.06, 0.0)
    msg = cdr(cv.odometry_to_transform(F, odom), "geometry_msgs/msg/TransformStamped")
    assert msg.header.frame_id == "odom" and msg.child_frame_id == "base_link"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 500_000_000)
    want = cv.pose_to_transform(pose)
    t, q = msg.transform.translation, msg.transform.rotation
    assert (t.x, t.y, t.z) == pytest.approx(want.translation)
    assert (q.x, q.y, q.z, q.w) == pytest.approx(want.rotation)
    cam = cdr(cv.transform_stamped(F, cv.camera_transforms(CameraMounting())[0], 0.0),
              "geometry_msgs/msg/TransformStamped")
    assert cam.header.frame_id == "base_link" and cam.child_frame_id == "camera_link"


def test_heads_markers_content() -> None:
    acc = np.array([[0.30, 1.2], [0.31, 1.5]])
    ref = np.array([[0.45, 1.3]])
    msg = cdr(cv.heads_markers(F, acc, ref, acc[:1], 4.0, "odom"),
              "visualization_msgs/msg/MarkerArray")
    m = {mk.ns: mk for mk in msg.markers}
    marker = TS.types["visualization_msgs/msg/Marker"]
    assert set(m) == {"accepted", "refused", "target"}
    assert len({mk.id for mk in msg.markers}) == 3
    assert all(mk.header.frame_id == "odom" and mk.header.stamp.sec == 4
               for mk in msg.markers)
    assert m["accepted"].type == marker.SPHERE_LIST and m["accepted"].action == marker.ADD
    pts = np.array([(p.x, p.y) for p in m["accepted"].points])
    assert np.allclose(pts, cv.vehicle_to_rep103(acc))  # REP-103 odom
    assert np.allclose([(p.x, p.y) for p in m["refused"].points], cv.vehicle_to_rep103(ref))
    tgt = m["target"]
    assert tgt.type == marker.SPHERE and tgt.action == marker.ADD
    assert (tgt.pose.position.x, tgt.pose.position.y) == pytest.approx((1.2, -0.30))
    assert all(mk.color.a > 0 and mk.scale.x > 0 for mk in msg.markers)


def test_heads_markers_delete_empty_groups() -> None:
    msg = cdr(cv.heads_markers(F, np.zeros((0, 2)), np.array([[np.nan, 1.0]]), None, 0.0),
              "visualization_msgs/msg/MarkerArray")
    marker = TS.types["visualization_msgs/msg/Marker"]
    assert [mk.action for mk in msg.markers] == [marker.DELETE] * 3
    assert [mk.id for mk in msg.markers] == [0, 1, 2]


cv2 = pytest.importorskip("cv2", reason="opencv not installed: pip install -r requirements.txt")


def _scene() -> np.ndarray:
    img = np.zeros((48, 64, 3), np.uint8)
    img[:, :, 1] = np.linspace(0, 255, 64, dtype=np.uint8)[None, :]
    img[10:30, 20:40] = (40, 200, 60)
    return img


@pytest.mark.parametrize("fmt", ["jpeg", "png"])
def test_compressed_round_trip(fmt: str) -> None:
    img = _scene()
    msg = cdr(cv.array_to_compressed(F, img, 3.25, fmt=fmt), "sensor_msgs/msg/CompressedImage")
    assert msg.format == f"bgr8; {fmt} compressed bgr8"
    assert msg.header.frame_id == "camera_optical_frame"
    out, enc = cv.compressed_to_array(msg)
    assert enc == "bgr8" and out.shape == img.shape and out.dtype == np.uint8
    err = np.abs(out.astype(int) - img.astype(int))
    assert (err.max() == 0) if fmt == "png" else (err.mean() < 3.0)


def test_compressed_mono_alpha_and_bare_format() -> None:
    mono = _scene()[:, :, 1].copy()
    msg = cv.array_to_compressed(F, mono, 0.0, fmt="png")
    assert msg.format.startswith("mono8")
    out, enc = cv.compressed_to_array(msg)
    assert enc == "mono8" and np.array_equal(out, mono)
    _, data = cv2.imencode(".png", np.dstack((_scene(), np.full((48, 64), 255, np.uint8))))
    raw = F.new("sensor_msgs/msg/CompressedImage", format="png", data=data.reshape(-1))
    out, enc = cv.compressed_to_array(raw)
    assert enc == "bgra8" and out.shape == (48, 64, 4)


@pytest.mark.parametrize("fmt,data,reason", [
    ("jpeg", b"\xff\xd8\xff\xe0 definitely not a jpeg", "decode"),
    ("png", bytes(range(256)) * 4, "decode"),
    ("jpeg", b"", "data"),
    ("bgr8; tiff compressed bgr8", b"II*\x00", "encoding"),
    ("16UC1; compressedDepth png", b"\x89PNG", "encoding"),
    ("jpeg", [1, 2, 300], "data"),
])
def test_corrupt_compressed_images_are_conversion_errors(fmt: str, data: object,
                                                         reason: str) -> None:
    if isinstance(data, bytes):
        data = np.frombuffer(data, np.uint8)
    msg = F.new("sensor_msgs/msg/CompressedImage", format=fmt)
    msg.data = data
    with pytest.raises(cv.ConversionError) as exc:
        cv.compressed_to_array(msg)
    assert exc.value.reason == reason


def test_truncated_jpeg_is_refused_or_decoded_never_raised_otherwise() -> None:
    full = cv.array_to_compressed(F, _scene(), 0.0)
    for cut in (10, 100, len(full.data) // 2):
        msg = F.new("sensor_msgs/msg/CompressedImage", format=full.format,
                    data=np.asarray(full.data[:cut]))
        try:
            out, enc = cv.compressed_to_array(msg)  # libjpeg may pad a truncated image
            assert enc == "bgr8" and out.shape == (48, 64, 3)
        except cv.ConversionError as exc:
            assert exc.reason == "decode"
