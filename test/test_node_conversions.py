"""Message <-> core conversions against rosbags' ROS 2 Jazzy message classes (no rclpy).

Every message built here is also CDR-serialized and deserialized with the Jazzy typestore, so
a wrong field name or type (a list where ROS has float64[36], an int where it has a string)
fails here, not first on the harvester.
"""

from __future__ import annotations

import pytest

pytest.importorskip("rosbags", reason="rosbags not installed: pip install -r requirements.txt")

import array
import math
from types import SimpleNamespace

import numpy as np

from lettuce_harvester.control.commands import TrackCommand
from lettuce_harvester.control.geometry import Pose, vehicle_to_field
from lettuce_harvester.control.kinematics import advance
from lettuce_harvester.nodes import conversions as cv
from lettuce_harvester.nodes.diagnostics import DiagStatus

typesys = pytest.importorskip("rosbags.typesys", reason="rosbags (pip install rosbags==0.11.9) "
                              "provides the ROS 2 Jazzy message classes")
TS = typesys.get_typestore(typesys.Stores.ROS2_JAZZY)
F = cv.RosbagsFactory(TS)


def cdr(msg: object, name: str) -> object:
    """Serialize with the Jazzy typestore and read back (proves field names and types)."""
    return TS.deserialize_cdr(TS.serialize_cdr(msg, name), name)


# the fields of the .msg files in ros2/common_interfaces (jazzy)
MSG_FIELDS = {
    "sensor_msgs/msg/Image": ["header", "height", "width", "encoding", "is_bigendian", "step",
                              "data"],
    "sensor_msgs/msg/CameraInfo": ["header", "height", "width", "distortion_model", "d", "k",
                                   "r", "p", "binning_x", "binning_y", "roi"],
    "geometry_msgs/msg/PoseArray": ["header", "poses"],
    "sensor_msgs/msg/PointCloud2": ["header", "height", "width", "fields", "is_bigendian",
                                    "point_step", "row_step", "data", "is_dense"],
    "sensor_msgs/msg/PointField": ["name", "offset", "datatype", "count"],
    "nav_msgs/msg/Odometry": ["header", "child_frame_id", "pose", "twist"],
    "nav_msgs/msg/Path": ["header", "poses"],
    "std_msgs/msg/Int8": ["data"],
    "std_msgs/msg/Bool": ["data"],
    "diagnostic_msgs/msg/DiagnosticArray": ["header", "status"],
    "diagnostic_msgs/msg/DiagnosticStatus": ["level", "name", "message", "hardware_id",
                                             "values"],
    "diagnostic_msgs/msg/KeyValue": ["key", "value"],
    "visualization_msgs/msg/MarkerArray": ["markers"],
    "rosgraph_msgs/msg/Clock": ["clock"],
}


@pytest.mark.parametrize("name", sorted(MSG_FIELDS))
def test_jazzy_field_names_are_the_msg_files(name: str) -> None:
    assert [f for f, _ in TS.fielddefs[name][1]] == MSG_FIELDS[name]


# --------------------------------------------------------------------------- images


def _test_image(h: int = 48, w: int = 64) -> np.ndarray:
    rng = np.random.default_rng(1)
    return rng.integers(0, 256, (h, w, 3), dtype=np.uint8)


@pytest.mark.parametrize("encoding", ["bgr8", "rgb8", "bgra8", "rgba8"])
def test_colour_image_round_trip(encoding: str) -> None:
    ch = cv.IMAGE_ENCODINGS[encoding]
    img = np.random.default_rng(2).integers(0, 256, (48, 64, ch), dtype=np.uint8)
    msg = cdr(cv.array_to_image(F, img, encoding, 12.5, "camera"), "sensor_msgs/msg/Image")
    assert (msg.height, msg.width, msg.step, msg.encoding) == (48, 64, 64 * ch, encoding)
    assert msg.header.frame_id == "camera"
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (12, 500_000_000)
    back, enc = cv.image_to_array(msg)
    assert enc == encoding and np.array_equal(back, img)


def test_rgb_is_reordered_to_bgr() -> None:
    img = _test_image()
    back, enc = cv.image_to_array(cv.array_to_image(F, img[:, :, ::-1].copy(), "rgb8", 0.0))
    assert np.array_equal(cv.to_bgr(back, enc), img)
    rgba = np.dstack((img[:, :, ::-1], np.full(img.shape[:2], 255, np.uint8)))
    assert np.array_equal(cv.to_bgr(rgba, "rgba8"), img)


def test_mono8_round_trip_and_grey_bgr() -> None:
    mono = _test_image()[:, :, 0].copy()
    msg = cdr(cv.array_to_image(F, mono, "mono8", 1.0), "sensor_msgs/msg/Image")
    back, enc = cv.image_to_array(msg)
    assert enc == "mono8" and back.shape == (48, 64) and np.array_equal(back, mono)
    bgr = cv.to_bgr(back, enc)
    assert bgr.shape == (48, 64, 3) and np.array_equal(bgr[:, :, 1], mono)


def test_padded_rows_are_cropped() -> None:
    img = _test_image(10, 7)
    padded = np.zeros((10, 24), np.uint8)
    padded[:, :21] = img.reshape(10, 21)
    msg = F.new("sensor_msgs/msg/Image", header=cv.header(F, 0.0, "camera"), height=10, width=7,
                encoding="bgr8", is_bigendian=0, step=24, data=padded.reshape(-1))
    back, _ = cv.image_to_array(cdr(msg, "sensor_msgs/msg/Image"))
    assert np.array_equal(back, img)


def test_rclpy_style_data_buffers_are_read_without_copying_per_element() -> None:
    img = _test_image()
    for data in (array.array("B", img.tobytes()), img.tobytes(), list(img.reshape(-1))):
        msg = SimpleNamespace(encoding="bgr8", height=48, width=64, step=192, data=data)
        back, _ = cv.image_to_array(msg)
        assert np.array_equal(back, img)


@pytest.mark.parametrize("encoding", ["16UC1", "yuv422", "bayer_rggb8", "32FC1", "jpeg", ""])
def test_other_encodings_are_refused(encoding: str) -> None:
    msg = F.new("sensor_msgs/msg/Image", height=2, width=2, encoding=encoding, step=8,
                data=np.zeros(16, np.uint8))
    with pytest.raises(cv.ConversionError) as err:
        cv.image_to_array(msg)
    assert err.value.reason == "encoding"


def test_truncated_or_inconsistent_images_are_refused() -> None:
    short = F.new("sensor_msgs/msg/Image", height=4, width=4, encoding="bgr8", step=12,
                  data=np.zeros(40, np.uint8))
    with pytest.raises(cv.ConversionError, match="expected 48") as err:
        cv.image_to_array(short)
    assert err.value.reason == "data"
    narrow = F.new("sensor_msgs/msg/Image", height=4, width=4, encoding="bgr8", step=8,
                   data=np.zeros(48, np.uint8))
    with pytest.raises(cv.ConversionError) as err:
        cv.image_to_array(narrow)
    assert err.value.reason == "size"
    with pytest.raises(cv.ConversionError):
        cv.array_to_image(F, np.zeros((4, 4, 3), np.float32), "bgr8", 0.0)
    with pytest.raises(cv.ConversionError):
        cv.array_to_image(F, np.zeros((4, 4), np.uint8), "bgr8", 0.0)


def test_camera_info_mapping() -> None:
    k = np.array([630.0, 0, 319.5, 0, 630.0, 239.5, 0, 0, 1])
    msg = cdr(F.new("sensor_msgs/msg/CameraInfo", width=640, height=480,
                    distortion_model="plumb_bob", d=np.array([0.1, 0, 0, 0, 0]), k=k),
              "sensor_msgs/msg/CameraInfo")
    info = cv.camera_info_to_dict(msg)
    assert info["width"] == 640 and info["k"][2] == 319.5 and info["d"][0] == 0.1


# --------------------------------------------------------------------------- frames


def test_rep103_mapping_of_points() -> None:
    # a head 1.0 m ahead and 0.1 m to the right of the vehicle centre
    ros = cv.vehicle_to_rep103(np.array([[0.1, 1.0]]))
    assert np.allclose(ros, [[1.0, -0.1]])  # REP-103: x forward, y left
    assert np.allclose(cv.rep103_to_vehicle(ros), [[0.1, 1.0]])


def test_detections_pose_array_round_trip() -> None:
    pts = np.array([[0.1, 1.0], [-0.05, 1.2], [0.0, 0.95]])
    msg = cdr(cv.detections_to_pose_array(F, pts, 3.25), "geometry_msgs/msg/PoseArray")
    assert msg.header.frame_id == "base_link" and len(msg.poses) == 3
    assert math.isclose(msg.poses[0].position.x, 1.0) and math.isclose(msg.poses[0].position.y,
                                                                       -0.1)
    assert msg.poses[0].orientation.w == 1.0
    stamp, back = cv.pose_array_to_points(msg)
    assert stamp == 3.25 and np.allclose(back, pts)
    empty = cdr(cv.detections_to_pose_array(F, np.zeros((0, 2)), 1.0),
                "geometry_msgs/msg/PoseArray")
    assert cv.pose_array_to_points(empty)[1].shape == (0, 2)


def test_heads_point_cloud_round_trip_carries_the_border_flag() -> None:
    """lettuce/heads: one point per head in the PoseArray's order with x, y in REP-103
    base_link, radius, confidence, visible fraction, pixel centre and the at_border flag;
    survives Jazzy CDR; pixel-only heads (NaN x, y) make a non-dense cloud; an empty frame an
    empty cloud; another field layout is refused as ``layout``."""
    from lettuce_harvester.perception.detector import Head

    heads = [Head(320.0, 240.0, 0.1, 1.0, 0.05, 0.9, 31.5),
             Head(4.0, 100.0, -0.2, 1.3, 0.06, 0.6, 30.0, True, 0.62)]
    name = "sensor_msgs/msg/PointCloud2"
    msg = cdr(cv.heads_to_point_cloud(F, heads, 2.5), name)
    assert msg.header.frame_id == "base_link" and msg.width == 2 and msg.height == 1
    assert msg.is_dense and msg.row_step == 2 * msg.point_step
    rows = cv.point_cloud_to_heads(msg)
    assert rows["at_border"].tolist() == [0, 1]
    assert np.allclose(rows["visible_fraction"], [1.0, 0.62])
    assert np.allclose(np.column_stack((rows["x"], rows["y"])),
                       cv.vehicle_to_rep103(np.array([[0.1, 1.0], [-0.2, 1.3]])))
    assert np.allclose(rows["radius"], [0.05, 0.06]) and np.allclose(rows["u"], [320.0, 4.0])
    pixel_only = Head(10.0, 20.0, math.nan, math.nan, math.nan, 0.7, 12.0)
    assert not cdr(cv.heads_to_point_cloud(F, [pixel_only], 1.0), name).is_dense
    assert cv.point_cloud_to_heads(cdr(cv.heads_to_point_cloud(F, [], 1.0), name)).shape == (0,)
    msg.point_step = 32
    with pytest.raises(cv.ConversionError) as err:
        cv.point_cloud_to_heads(msg)
    assert err.value.reason == "layout"


def test_image_stamp_is_copied_exactly() -> None:
    stamp = F.new("builtin_interfaces/msg/Time", sec=1_718_000_000, nanosec=123_456_789)
    msg = cv.detections_to_pose_array(F, np.zeros((0, 2)), stamp)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1_718_000_000, 123_456_789)


def test_detections_in_another_frame_are_refused() -> None:
    msg = cv.detections_to_pose_array(F, np.zeros((1, 2)), 0.0, frame_id="camera")
    with pytest.raises(cv.ConversionError) as err:
        cv.pose_array_to_points(msg)
    assert err.value.reason == "wrong_frame"
    assert cv.pose_array_to_points(msg, expected_frame=None)[1].shape == (1, 2)


# --------------------------------------------------------------------------- odometry


@pytest.mark.parametrize("theta", [0.0, 0.3, -0.4, 1.2])
def test_odometry_mapping_is_a_rotation_with_yaw_equal_theta(theta: float) -> None:
    pose = Pose(0.3, -1.35, theta)
    msg = cdr(cv.pose_to_odometry(F, pose, 2.0, 0.06, 0.02), "nav_msgs/msg/Odometry")
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    assert (msg.header.frame_id, msg.child_frame_id) == ("odom", "base_link")
    assert math.isclose(p.x, -1.35) and math.isclose(p.y, -0.3)  # X = y, Y = -x
    assert math.isclose(cv.quaternion_to_yaw(q.x, q.y, q.z, q.w), theta, abs_tol=1e-12)
    # the vehicle's forward axis in the core field frame, expressed in REP-103, has angle yaw
    fwd_core = vehicle_to_field(np.array([[0.0, 1.0]]), Pose(0.0, 0.0, theta))
    fwd_ros = cv.vehicle_to_rep103(fwd_core)[0]
    assert math.isclose(math.atan2(fwd_ros[1], fwd_ros[0]), theta, abs_tol=1e-12)
    assert msg.twist.twist.linear.x == 0.06 and msg.twist.twist.angular.z == 0.02
    stamp, back = cv.odometry_to_pose(msg)
    assert stamp == 2.0 and np.allclose(back, pose)


def test_odometry_motion_agrees_with_the_core_kinematics() -> None:
    """A left turn (theta increases) is a counter-clockwise yaw in REP-103, and the
    displacement maps point for point."""
    start = Pose(0.0, 0.0, 0.1)
    end = advance(start, TrackCommand.LEFT, 2.0, 1.35, 0.06)
    assert end.theta > start.theta
    _, a = cv.odometry_to_pose(cv.pose_to_odometry(F, start, 0.0))
    _, b = cv.odometry_to_pose(cv.pose_to_odometry(F, end, 2.0))
    assert np.allclose(a, start) and np.allclose(b, end)
    ros_a = cv.pose_to_odometry(F, start, 0.0).pose.pose
    ros_b = cv.pose_to_odometry(F, end, 2.0).pose.pose
    yaw = [cv.quaternion_to_yaw(p.orientation.x, p.orientation.y, p.orientation.z,
                                p.orientation.w) for p in (ros_a, ros_b)]
    assert yaw[1] > yaw[0]  # counter-clockwise about z (up)


def test_bad_odometry_is_refused() -> None:
    msg = cv.pose_to_odometry(F, Pose(0.0, 0.0, 0.0), 0.0)
    msg.pose.pose.position.x = float("nan")
    with pytest.raises(cv.ConversionError) as err:
        cv.odometry_to_pose(msg)
    assert err.value.reason == "nonfinite"
    msg = cv.pose_to_odometry(F, Pose(0.0, 0.0, 0.0), 0.0)
    msg.pose.pose.orientation.w = 0.5
    with pytest.raises(cv.ConversionError) as err:
        cv.odometry_to_pose(msg)
    assert err.value.reason == "quaternion"
    msg = cv.pose_to_odometry(F, Pose(0.0, 0.0, 0.0), 0.0, frame_id="map")
    with pytest.raises(cv.ConversionError) as err:
        cv.odometry_to_pose(msg)
    assert err.value.reason == "wrong_frame"


# --------------------------------------------------------------------------- paths, commands


def test_path_poses_stamps_and_headings() -> None:
    pts = np.array([[0.30, 0.0], [0.30, 0.5], [0.25, 1.0]])
    msg = cdr(cv.path_msg(F, pts, 10.0, 1.0), "nav_msgs/msg/Path")
    assert msg.header.frame_id == "odom" and len(msg.poses) == 3
    assert [cv.stamp_to_s(p.header.stamp) for p in msg.poses] == [10.0, 11.0, 12.0]
    q = msg.poses[0].pose.orientation
    assert math.isclose(cv.quaternion_to_yaw(q.x, q.y, q.z, q.w), 0.0, abs_tol=1e-12)
    q = msg.poses[1].pose.orientation  # moving left (x decreases): positive yaw
    assert cv.quaternion_to_yaw(q.x, q.y, q.z, q.w) > 0.0
    assert np.allclose(cv.path_to_points(msg), pts)


@pytest.mark.parametrize("cmd", list(TrackCommand))
def test_track_command_int8(cmd: TrackCommand) -> None:
    msg = cdr(cv.command_to_int8(F, cmd), "std_msgs/msg/Int8")
    assert msg.data == int(cmd) and cv.int8_to_command(msg) is cmd


@pytest.mark.parametrize("value", [4, -1, 127, -128])
def test_unknown_track_command_is_refused(value: int) -> None:
    with pytest.raises(cv.ConversionError) as err:
        cv.int8_to_command(F.new("std_msgs/msg/Int8", data=value))
    assert err.value.reason == "unknown_command"


def test_tracks_unknown_and_bool() -> None:
    assert cdr(cv.command_to_int8(F, cv.TRACKS_UNKNOWN), "std_msgs/msg/Int8").data == -1
    assert cdr(cv.bool_msg(F, True), "std_msgs/msg/Bool").data is True


def test_clock() -> None:
    msg = cdr(cv.clock_msg(F, 61_720_000_001), "rosgraph_msgs/msg/Clock")
    assert (msg.clock.sec, msg.clock.nanosec) == (61, 720_000_001)


# --------------------------------------------------------------------------- diagnostics


def test_diagnostic_array_round_trip_and_levels() -> None:
    records = [DiagStatus("mpc_controller: controller", 0, "tracking", "harvester",
                          {"solve_mean_ms": "1.2", "deadline_misses": "0"}),
               DiagStatus("can_bridge: CAN bridge", 2, "bus down", "can", {}),
               DiagStatus("x", 1, "warn")]
    msg = cdr(cv.diagnostic_array(F, 5.0, records), "diagnostic_msgs/msg/DiagnosticArray")
    cls = TS.types["diagnostic_msgs/msg/DiagnosticStatus"]
    assert [s.level for s in msg.status] == [cls.OK, cls.ERROR, cls.WARN]
    assert cv.diagnostic_array_to_statuses(msg) == records


def test_level_value_accepts_rclpy_bytes() -> None:
    assert cv.level_value(b"\x02") == 2 and cv.level_value(1) == 1


# --------------------------------------------------------------------------- markers


def test_truth_markers() -> None:
    heads = np.array([[0.30, 0.15], [0.32, 0.45]])
    weeds = np.array([[0.5, 0.3]])
    msg = cdr(cv.truth_markers(F, heads, weeds, 1.0), "visualization_msgs/msg/MarkerArray")
    marker = TS.types["visualization_msgs/msg/Marker"]
    assert [m.ns for m in msg.markers] == ["lettuce", "weeds"]
    assert all(m.type == marker.SPHERE_LIST and m.action == marker.ADD for m in msg.markers)
    assert math.isclose(msg.markers[0].points[1].x, 0.45)
    assert math.isclose(msg.markers[0].points[1].y, -0.32)
    assert len(msg.markers[1].points) == 1 and msg.markers[0].color.a == 1.0


def test_factory_refuses_unknown_fields() -> None:
    with pytest.raises(TypeError, match="no field"):
        F.new("std_msgs/msg/Int8", value=1)
