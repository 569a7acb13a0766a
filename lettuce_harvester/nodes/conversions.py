"""ROS message <-> core conversions for the four nodes (no rclpy: testable without ROS).

Frame and unit convention on the wire (the one place it is written down)
=========================================================================

The core (``control``, ``perception``, ``sim``) uses the paper's frames: the field frame has
x lateral (positive RIGHT) and y along the row, theta is the heading measured from the y axis,
counter-clockwise positive; the vehicle frame has x to the right and y forward. ROS tools
(RViz, robot_localization, Nav2, rosbag consumers) expect REP-103: x forward, y left, z up, yaw
about z from the x axis, counter-clockwise positive.

**Every message this package publishes is REP-103; the adapters convert at the node boundary
and nothing in the core changes.** The conversion is the same +90 degree rotation about z for
both frames (both are right-handed with z up)::

    X_ros =  y_core        x_core = -Y_ros
    Y_ros = -x_core        y_core =  X_ros
    yaw   =  theta         theta  =  yaw

``yaw = theta`` holds exactly: the core heading vector (-sin theta, cos theta) becomes
(cos theta, sin theta) in REP-103, i.e. yaw = theta. So:

* ``lettuce/detections`` (geometry_msgs/PoseArray, frame ``base_link``): one pose per head,
  position = head centre on the ground in REP-103 base_link (x forward, y left, z = 0), metres,
  orientation identity; header.stamp = the image stamp.
* ``odom`` (nav_msgs/Odometry): header.frame_id ``odom``, child_frame_id ``base_link``; the
  pose of the vehicle centre P in the REP-103 odom frame (x along the row, y to the left of the
  row direction), yaw = theta; twist in base_link (linear.x forward speed m/s, angular.z yaw
  rate rad/s).
* ``mpc/reference_path`` / ``mpc/predicted_path`` (nav_msgs/Path, frame ``odom``): the vehicle
  centre P along the horizon, REP-103 odom, each pose's yaw along the path.
* ``sim/lettuce_truth`` (visualization_msgs/MarkerArray, frame ``odom``): REP-103 odom.

Message construction is duck-typed through a ``MessageFactory`` (``new(type_name, **fields)``,
``cls(type_name)``, ``byte_sequence(uint8 array)``): the nodes use the generated rclpy classes,
tests and benchmarks use rosbags' ROS 2 Jazzy classes (``RosbagsFactory``), which have the
same field names and types. Numbers are cast to built-in ``int`` / ``float`` / ``bool`` because
the generated rclpy setters assert those types. A message that cannot be converted raises
``ConversionError`` with a short ``reason`` key (counted by the nodes, logged throttled). The
conversions of received messages raise nothing else: a field value they cannot read (NaN or
inf where an integer belongs, the wrong type) is reason ``malformed``, a NaN or inf header
stamp ``stamp``.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Iterable
from typing import Any, NamedTuple, Protocol, TypeVar

import numpy as np

from ..control.commands import TrackCommand
from ..control.geometry import Pose
from .diagnostics import DiagStatus

BASE_FRAME = "base_link"
ODOM_FRAME = "odom"

IMAGE_ENCODINGS: dict[str, int] = {"bgr8": 3, "rgb8": 3, "mono8": 1, "bgra8": 4, "rgba8": 4}
"""sensor_msgs/Image encodings accepted by the camera node, with their channel counts."""

_T = TypeVar("_T")

TRACKS_UNKNOWN = -1
"""``tracks/state`` value while the ECU status is stale or absent (else a TrackCommand)."""


class ConversionError(ValueError):
    """A message that cannot be converted; ``reason`` is a short key for the counters."""

    def __init__(self, reason: str, text: str) -> None:
        super().__init__(text)
        self.reason = reason


def _received(what: str) -> Callable[[Callable[..., _T]], Callable[..., _T]]:
    """For the conversions of received messages: a field value that cannot be read (NaN or inf
    where an integer belongs, a size too large, a value of the wrong type: possible in messages
    built in Python or read from a hand-made bag, not from rclpy) is a ConversionError
    ``malformed`` naming ``what``, not a TypeError, ValueError or OverflowError."""

    def wrap(fn: Callable[..., _T]) -> Callable[..., _T]:
        @functools.wraps(fn)
        def converted(*args: Any, **kwargs: Any) -> _T:
            try:
                return fn(*args, **kwargs)
            except ConversionError:
                raise
            except (TypeError, ValueError, OverflowError, MemoryError) as exc:
                raise ConversionError("malformed", f"{what}: {type(exc).__name__}: "
                                      f"{str(exc)[:200]}") from None
        return converted

    return wrap


def _finite_stamp(stamp: Any, what: str) -> float:
    """A received header stamp in seconds; ConversionError ``stamp`` if it is NaN or inf."""
    t = stamp_to_s(stamp)
    if not math.isfinite(t):
        raise ConversionError("stamp", f"{what} stamp is {t}")
    return t


class MessageFactory(Protocol):
    """Builds messages by ROS type name (``sensor_msgs/msg/Image``)."""

    def new(self, type_name: str, /, **fields: Any) -> Any:
        """A message of type ``type_name`` with ``fields`` set (the rest default)."""

    def cls(self, name: str) -> type:
        """The message class (for its constants)."""

    def byte_sequence(self, data: np.ndarray) -> Any:
        """A ``uint8[]`` field value holding the bytes of the contiguous uint8 ``data``."""


# ----------------------------------------------------------------------------- frames


def vehicle_to_rep103(points: np.ndarray) -> np.ndarray:
    """Core (x right, y forward) points (n, 2) -> REP-103 (x forward, y left). Any frame."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    return np.column_stack((p[:, 1], -p[:, 0]))


def rep103_to_vehicle(points: np.ndarray) -> np.ndarray:
    """REP-103 (x forward, y left) points (n, 2) -> core (x right, y forward)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    return np.column_stack((-p[:, 1], p[:, 0]))


def yaw_to_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` radians about z."""
    return 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)


def quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rad, about z, from the x axis) of a unit quaternion (ZYX convention)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


# ----------------------------------------------------------------------------- transforms
#
# TF (REP-105 names; REP-103 axes). The tree this package broadcasts:
#
#   odom -> base_link              the vehicle centre P (sim_vehicle, or mpc_controller with
#                                  node.publish_odom_tf), = the odometry pose
#   base_link -> harvest_unit      static: the harvest unit tip, D_h ahead of P (mpc_controller)
#   base_link -> camera_link       static: the camera mounting (camera_node), camera body
#                                  frame: x along the optical axis, y left, z up
#   camera_link -> camera_optical_frame
#                                  static: the optical frame (x right, y down in the image,
#                                  z along the optical axis), the frame of camera/image_raw


class Transform(NamedTuple):
    """A rigid transform ``parent -> child``: the child's origin (m) and orientation (unit
    quaternion x, y, z, w) expressed in ``parent`` (REP-103 axes): p_parent = R p_child + t."""

    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]


OPTICAL_FROM_CAMERA_LINK = (-0.5, 0.5, -0.5, 0.5)
"""(x, y, z, w): camera_link (x forward, y left, z up) -> optical frame (x right, y down, z
forward); the rotation every ROS camera driver publishes (roll -pi/2, yaw -pi/2)."""


def matrix_to_quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    """A 3x3 rotation matrix -> unit quaternion (x, y, z, w) with w >= 0 (Shepperd's method)."""
    m = np.asarray(r, dtype=float).reshape(3, 3)
    tr = float(np.trace(m))
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = ((m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s,
             0.25 * s)
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * math.sqrt(max(1.0 + m[i, i] - m[j, j] - m[k, k], 1e-300))
        v = [0.0, 0.0, 0.0]
        v[i] = 0.25 * s
        v[j] = (m[j, i] + m[i, j]) / s
        v[k] = (m[k, i] + m[i, k]) / s
        q = (v[0], v[1], v[2], (m[k, j] - m[j, k]) / s)
    n = math.sqrt(sum(c * c for c in q))
    sign = -1.0 if q[3] < 0.0 else 1.0
    return tuple(float(sign * c / n) for c in q)  # type: ignore[return-value]


def quaternion_to_matrix(q: tuple[float, float, float, float]) -> np.ndarray:
    """Unit quaternion (x, y, z, w) -> 3x3 rotation matrix."""
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _core_to_rep103_3d(v: np.ndarray) -> np.ndarray:
    """Core 3-vectors (x right, y forward, z up), rows -> REP-103 (x forward, y left, z up)."""
    v = np.asarray(v, dtype=float).reshape(-1, 3)
    return np.column_stack((vehicle_to_rep103(v[:, :2]), v[:, 2]))


def pose_to_transform(pose: Pose, parent: str = ODOM_FRAME,
                      child: str = BASE_FRAME) -> Transform:
    """Core field pose -> ``odom -> base_link`` (REP-103; the same numbers as the odometry)."""
    (x, y), = vehicle_to_rep103(np.array([[pose.x, pose.y]]))
    return Transform(parent, child, (float(x), float(y), 0.0),
                     yaw_to_quaternion(float(pose.theta)))


def harvest_unit_transform(harvest_offset_m: float, parent: str = BASE_FRAME,
                           child: str = "harvest_unit") -> Transform:
    """``base_link -> harvest_unit``: the tip P_h, D_h ahead of the vehicle centre, on the
    ground (eqs. 10-11 in the vehicle frame: x forward = D_h)."""
    return Transform(parent, child, (float(harvest_offset_m), 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))


def camera_transforms(mounting: Any, parent: str = BASE_FRAME, camera: str = "camera_link",
                      optical: str = "camera_optical_frame") -> tuple[Transform, Transform]:
    """A ``perception.camera_model.CameraMounting`` -> (``base_link -> camera_link``,
    ``camera_link -> camera_optical_frame``).

    The optical frame's axes in base_link are the rows of
    ``camera_model.rotation_vehicle_to_camera`` (OpenCV: x right, y down, z along the optical
    axis) moved to REP-103; camera_link is the optical frame turned back by
    ``OPTICAL_FROM_CAMERA_LINK`` (x along the optical axis, y left, z up: for a camera looking
    straight down x points down and z forward).
    """
    from ..perception.camera_model import rotation_vehicle_to_camera

    axes = _core_to_rep103_3d(rotation_vehicle_to_camera(mounting))  # rows: optical x, y, z
    r_base_optical = axes.T
    r_link_optical = quaternion_to_matrix(OPTICAL_FROM_CAMERA_LINK)
    r_base_link = r_base_optical @ r_link_optical.T
    pos, = _core_to_rep103_3d(np.array([[mounting.x_m, mounting.y_m, mounting.height_m]]))
    return (Transform(parent, camera, tuple(float(v) for v in pos),  # type: ignore[arg-type]
                      matrix_to_quaternion(r_base_link)),
            Transform(camera, optical, (0.0, 0.0, 0.0), OPTICAL_FROM_CAMERA_LINK))


def transform_stamped(factory: MessageFactory, tf: Transform, t: Any) -> Any:
    """Transform -> geometry_msgs/TransformStamped at ``t`` (seconds or a Time message)."""
    (tx, ty, tz), (qx, qy, qz, qw) = tf.translation, tf.rotation
    return factory.new(
        "geometry_msgs/msg/TransformStamped", header=header(factory, t, tf.parent),
        child_frame_id=str(tf.child),
        transform=factory.new(
            "geometry_msgs/msg/Transform",
            translation=factory.new("geometry_msgs/msg/Vector3", x=float(tx), y=float(ty),
                                    z=float(tz)),
            rotation=factory.new("geometry_msgs/msg/Quaternion", x=float(qx), y=float(qy),
                                 z=float(qz), w=float(qw))))


def odometry_to_transform(factory: MessageFactory, msg: Any) -> Any:
    """nav_msgs/Odometry -> the TransformStamped ``header.frame_id -> child_frame_id`` with
    the same stamp and pose (mpc_controller's ``node.publish_odom_tf``)."""
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    tf = Transform(str(msg.header.frame_id), str(msg.child_frame_id),
                   (float(p.x), float(p.y), float(p.z)),
                   (float(q.x), float(q.y), float(q.z), float(q.w)))
    return transform_stamped(factory, tf, msg.header.stamp)


# ----------------------------------------------------------------------------- time


def stamp_to_s(stamp: Any) -> float:
    """builtin_interfaces/Time -> seconds."""
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def s_to_stamp(factory: MessageFactory, t_s: float) -> Any:
    """Seconds -> builtin_interfaces/Time (nanosecond resolution, floor)."""
    ns = round(t_s * 1e9)
    sec, nsec = divmod(ns, 1_000_000_000)
    return factory.new("builtin_interfaces/msg/Time", sec=int(sec), nanosec=int(nsec))


def ns_to_stamp(factory: MessageFactory, t_ns: int) -> Any:
    """Integer nanoseconds -> builtin_interfaces/Time (exact)."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return factory.new("builtin_interfaces/msg/Time", sec=int(sec), nanosec=int(nsec))


Stamp = Any
"""A time: float seconds, or a builtin_interfaces/Time object (copied as is: exact)."""


def header(factory: MessageFactory, t: Stamp, frame_id: str) -> Any:
    """std_msgs/Header at ``t`` (seconds, or a Time message copied exactly) in ``frame_id``."""
    stamp = t if hasattr(t, "nanosec") else s_to_stamp(factory, float(t))
    return factory.new("std_msgs/msg/Header", stamp=stamp, frame_id=str(frame_id))


def clock_msg(factory: MessageFactory, t_ns: int) -> Any:
    """rosgraph_msgs/Clock at ``t_ns`` nanoseconds (for ``/clock``)."""
    return factory.new("rosgraph_msgs/msg/Clock", clock=ns_to_stamp(factory, t_ns))


def _check_frame(msg_frame: str, expected: str | None, what: str) -> None:
    if expected and msg_frame.lstrip("/") != expected.lstrip("/"):
        raise ConversionError("wrong_frame",
                              f"{what} in frame {msg_frame!r}, expected {expected!r}")


# ----------------------------------------------------------------------------- images


def _buffer(data: Any) -> np.ndarray:
    """A uint8 view of a message's ``data`` (array.array, bytes, numpy or list); integers
    outside 0..255 or other numbers than integers are ConversionError ``data``."""
    if isinstance(data, list):
        data = np.asarray(data)
    if isinstance(data, np.ndarray):
        flat = data.reshape(-1)
        if flat.size == 0:
            return np.zeros(0, np.uint8)
        if flat.dtype.itemsize == 1 and flat.dtype.kind in "uib":
            return flat.view(np.uint8)
        if flat.dtype.kind not in "uib" or not 0 <= flat.min() <= flat.max() <= 255:
            raise ConversionError("data", f"image data of {flat.dtype} values, expected bytes "
                                  "(uint8)")
        return flat.astype(np.uint8)
    return np.frombuffer(memoryview(data), dtype=np.uint8)


@_received("image")
def image_to_array(msg: Any) -> tuple[np.ndarray, str]:
    """sensor_msgs/Image -> ((h, w, c) or (h, w) uint8 array, encoding); a view when possible.

    Accepts the encodings in ``IMAGE_ENCODINGS`` and a row stride (``step``) with padding.
    Raises ConversionError (reason ``encoding``, ``size`` or ``data``) otherwise.
    """
    enc = str(msg.encoding).lower()
    if enc not in IMAGE_ENCODINGS:
        raise ConversionError("encoding", f"image encoding {msg.encoding!r} is not supported "
                              f"(use one of {', '.join(IMAGE_ENCODINGS)})")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    ch = IMAGE_ENCODINGS[enc]
    if h <= 0 or w <= 0:
        raise ConversionError("size", f"image is {w}x{h} px")
    if step < w * ch:
        raise ConversionError("size", f"step {step} < width {w} x {ch} channels")
    buf = _buffer(msg.data)
    if buf.size < step * h:
        raise ConversionError("data", f"image data has {buf.size} bytes, expected "
                              f"{step * h} ({h} rows of {step})")
    rows = buf[: step * h].reshape(h, step)
    if step != w * ch:
        rows = rows[:, : w * ch]
    arr = rows.reshape(h, w, ch) if ch > 1 else rows.reshape(h, w)
    return arr, enc


def array_to_image(factory: MessageFactory, image: np.ndarray, encoding: str, t: Stamp,
                   frame_id: str = "camera") -> Any:
    """A uint8 (h, w, c) / (h, w) array -> sensor_msgs/Image (``step`` = w * c, no padding)."""
    enc = encoding.lower()
    if enc not in IMAGE_ENCODINGS:
        raise ConversionError("encoding", f"cannot publish encoding {encoding!r}")
    arr = np.asarray(image)
    ch = IMAGE_ENCODINGS[enc]
    if arr.dtype != np.uint8:
        raise ConversionError("data", f"{enc} needs uint8 pixels, got {arr.dtype}")
    shape_ok = arr.ndim == 2 if ch == 1 else (arr.ndim == 3 and arr.shape[2] == ch)
    if not shape_ok:
        raise ConversionError("size", f"{enc} needs {'(h, w)' if ch == 1 else f'(h, w, {ch})'}"
                              f", got {arr.shape}")
    h, w = arr.shape[:2]
    flat = np.ascontiguousarray(arr).reshape(-1)
    return factory.new("sensor_msgs/msg/Image", header=header(factory, t, frame_id),
                       height=int(h), width=int(w), encoding=enc, is_bigendian=0,
                       step=int(w * ch), data=factory.byte_sequence(flat))


def to_bgr(image: np.ndarray, encoding: str) -> np.ndarray:
    """Any accepted encoding -> (h, w, 3) BGR uint8 (mono8 is replicated, alpha dropped)."""
    enc = encoding.lower()
    if enc == "bgr8":
        return image
    if enc == "rgb8":
        return image[:, :, ::-1]
    if enc == "mono8":
        return np.repeat(image[:, :, None], 3, axis=2)
    if enc == "bgra8":
        return image[:, :, :3]
    if enc == "rgba8":
        return image[:, :, 2::-1]
    raise ConversionError("encoding", f"image encoding {encoding!r} is not supported")


@_received("camera_info")
def camera_info_to_dict(msg: Any) -> dict[str, Any]:
    """sensor_msgs/CameraInfo -> the mapping ``perception.camera_model`` reads."""
    return {"width": int(msg.width), "height": int(msg.height),
            "k": [float(v) for v in msg.k], "d": [float(v) for v in msg.d],
            "distortion_model": str(msg.distortion_model)}


COMPRESSED_FORMATS = ("jpeg", "jpg", "png")
"""What ``compressed_to_array`` decodes: image_transport's ``compressed`` plugin writes
``format`` as ``"<encoding>; jpeg compressed bgr8"`` (or ``png``); a bare ``jpeg`` / ``png``
is accepted too. ``compressedDepth`` (16-bit depth PNG) is refused."""


@_received("compressed image")
def compressed_to_array(msg: Any) -> tuple[np.ndarray, str]:
    """sensor_msgs/CompressedImage (jpeg / png) -> (uint8 array, encoding) with
    ``cv2.imdecode``: (h, w, 3) ``bgr8`` (what the compressed plugin encodes colour as), (h, w)
    ``mono8``, (h, w, 4) ``bgra8`` (png with alpha).

    Raises ConversionError ``encoding`` (another format, compressedDepth, 16-bit pixels),
    ``data`` (no bytes) or ``decode`` (bytes OpenCV cannot decode: corrupt or truncated).
    """
    import cv2

    fmt = str(msg.format).lower()
    words = fmt.replace(";", " ").split()
    if "compresseddepth" in words or not any(f in words for f in COMPRESSED_FORMATS):
        raise ConversionError("encoding", f"compressed format {msg.format!r} is not supported "
                              "(jpeg or png, as image_transport's compressed plugin writes)")
    buf = _buffer(msg.data)
    if not buf.size:
        raise ConversionError("data", "compressed image has no data")
    try:
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise ConversionError("decode", f"OpenCV: {str(exc)[:200]}") from None
    if img is None or img.size == 0:
        raise ConversionError("decode", f"{buf.size} bytes of {msg.format!r} could not be "
                              "decoded")
    if img.dtype != np.uint8:
        raise ConversionError("encoding", f"compressed image decodes to {img.dtype} pixels, "
                              "expected 8 bit")
    if img.ndim == 2:
        return img, "mono8"
    if img.ndim == 3 and img.shape[2] in (3, 4):
        return img, "bgr8" if img.shape[2] == 3 else "bgra8"
    raise ConversionError("encoding", f"compressed image decodes to shape {img.shape}")


def array_to_compressed(factory: MessageFactory, image_bgr: np.ndarray, t: Stamp,
                        frame_id: str = "camera_optical_frame", fmt: str = "jpeg",
                        quality: int = 90) -> Any:
    """A BGR (or mono) uint8 array -> sensor_msgs/CompressedImage as image_transport's
    compressed plugin writes it (``format`` ``"bgr8; jpeg compressed bgr8"``)."""
    import cv2

    arr = np.asarray(image_bgr)
    if arr.dtype != np.uint8 or arr.ndim not in (2, 3):
        raise ConversionError("data", f"cannot compress an array of {arr.dtype} {arr.shape}")
    ext, flags = ((".png", [int(cv2.IMWRITE_PNG_COMPRESSION), 3]) if fmt == "png"
                  else (".jpg", [int(cv2.IMWRITE_JPEG_QUALITY), int(quality)]))
    ok, data = cv2.imencode(ext, arr, flags)
    if not ok:
        raise ConversionError("data", f"OpenCV could not encode {fmt}")
    enc = "mono8" if arr.ndim == 2 else "bgr8"
    return factory.new("sensor_msgs/msg/CompressedImage", header=header(factory, t, frame_id),
                       format=f"{enc}; {'png' if fmt == 'png' else 'jpeg'} compressed {enc}",
                       data=factory.byte_sequence(data.reshape(-1)))


# ----------------------------------------------------------------------------- detections


def _point(factory: MessageFactory, x: float, y: float, z: float = 0.0) -> Any:
    return factory.new("geometry_msgs/msg/Point", x=float(x), y=float(y), z=float(z))


def _quat(factory: MessageFactory, yaw: float = 0.0) -> Any:
    qx, qy, qz, qw = yaw_to_quaternion(yaw)
    return factory.new("geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw)


def _pose(factory: MessageFactory, x: float, y: float, yaw: float = 0.0) -> Any:
    return factory.new("geometry_msgs/msg/Pose", position=_point(factory, x, y),
                       orientation=_quat(factory, yaw))


def detections_to_pose_array(factory: MessageFactory, points_vehicle: np.ndarray, t: Stamp,
                             frame_id: str = BASE_FRAME) -> Any:
    """Head centres (n, 2) in the core vehicle frame -> geometry_msgs/PoseArray (REP-103).

    ``t``: the image stamp (a Time message is copied exactly; float seconds also work).
    """
    ros = vehicle_to_rep103(points_vehicle)
    poses = [_pose(factory, x, y) for x, y in ros]
    return factory.new("geometry_msgs/msg/PoseArray", header=header(factory, t, frame_id),
                       poses=poses)


HEAD_FIELDS: tuple[tuple[str, int], ...] = (
    ("x", 7), ("y", 7), ("z", 7), ("radius", 7), ("confidence", 7), ("visible_fraction", 7),
    ("u", 7), ("v", 7), ("at_border", 2))
"""``lettuce/heads`` PointCloud2 fields (name, sensor_msgs/PointField datatype: 7 FLOAT32,
2 UINT8), in this order, little-endian, packed (point_step 33 bytes)."""

_HEAD_DTYPE = np.dtype([(n, "<f4" if t == 7 else "u1") for n, t in HEAD_FIELDS])


def heads_to_point_cloud(factory: MessageFactory, heads: Iterable[Any], t: Stamp,
                         frame_id: str = BASE_FRAME) -> Any:
    """Detected heads (``perception.detector.Head``) -> sensor_msgs/PointCloud2
    (``lettuce/heads``): one point per head, in the order of ``lettuce/detections``. x, y:
    the head centre on the ground in REP-103 base_link (m; z = 0); radius: head-ball radius
    (m); confidence 0-1; visible_fraction: share of the ball inside the image; u, v: pixel
    centre in the input image (may lie outside it, only when visible_fraction < 0.5);
    at_border: 1 when the ball is cut by the image border (its centre and size from the
    circle through its visible arc). x, y, radius are NaN without a
    calibration (pixel-only mode). An unorganised cloud (height 1), dense only when every x
    is finite.
    """
    rows = list(heads)
    arr = np.zeros(len(rows), dtype=_HEAD_DTYPE)
    if rows:
        ros = vehicle_to_rep103(np.array([[h.x, h.y] for h in rows], dtype=float))
        arr["x"], arr["y"] = ros[:, 0], ros[:, 1]
        arr["radius"] = [h.radius for h in rows]
        arr["confidence"] = [h.confidence for h in rows]
        arr["visible_fraction"] = [h.visible_fraction for h in rows]
        arr["u"] = [h.u for h in rows]
        arr["v"] = [h.v for h in rows]
        arr["at_border"] = [1 if h.at_border else 0 for h in rows]
    fields = [factory.new("sensor_msgs/msg/PointField", name=n,
                          offset=int(_HEAD_DTYPE.fields[n][1]), datatype=int(dt), count=1)
              for n, dt in HEAD_FIELDS]
    return factory.new("sensor_msgs/msg/PointCloud2", header=header(factory, t, frame_id),
                       height=1, width=len(rows), fields=fields, is_bigendian=False,
                       point_step=int(_HEAD_DTYPE.itemsize),
                       row_step=int(_HEAD_DTYPE.itemsize * len(rows)),
                       data=factory.byte_sequence(np.frombuffer(arr.tobytes(), np.uint8)),
                       is_dense=bool(np.all(np.isfinite(arr["x"]))))


@_received("heads")
def point_cloud_to_heads(msg: Any) -> np.ndarray:
    """sensor_msgs/PointCloud2 as ``heads_to_point_cloud`` writes it -> a numpy structured
    array with the ``HEAD_FIELDS`` (REP-103 base_link). Other field layouts: ConversionError
    ``layout``."""
    got = [(f.name, int(f.offset), int(f.datatype)) for f in msg.fields]
    want = [(n, int(_HEAD_DTYPE.fields[n][1]), t) for n, t in HEAD_FIELDS]
    if (got != want or int(msg.point_step) != _HEAD_DTYPE.itemsize or msg.is_bigendian
            or int(msg.height) * int(msg.width) * _HEAD_DTYPE.itemsize != len(msg.data)):
        raise ConversionError("layout", f"not a lettuce/heads cloud: fields {got}, point_step "
                              f"{msg.point_step}, {msg.height} x {msg.width}, "
                              f"{len(msg.data)} bytes")
    return np.frombuffer(_buffer(msg.data).tobytes(), dtype=_HEAD_DTYPE).copy()


@_received("detections")
def pose_array_to_points(msg: Any, expected_frame: str | None = BASE_FRAME
                         ) -> tuple[float, np.ndarray]:
    """geometry_msgs/PoseArray (REP-103 base_link) -> (stamp s, (n, 2) core vehicle points).

    Non-finite coordinates are passed through (the controller drops and counts them).
    Raises ConversionError ``wrong_frame`` for another frame, ``stamp`` for a NaN/inf stamp.
    """
    _check_frame(str(msg.header.frame_id), expected_frame, "detections")
    ros = np.array([(p.position.x, p.position.y) for p in msg.poses], dtype=float).reshape(-1, 2)
    return _finite_stamp(msg.header.stamp, "detections"), rep103_to_vehicle(ros)


# ----------------------------------------------------------------------------- odometry


def pose_to_odometry(factory: MessageFactory, pose: Pose, t: Stamp, speed_mps: float = 0.0,
                     yaw_rate_radps: float = 0.0, frame_id: str = ODOM_FRAME,
                     child_frame_id: str = BASE_FRAME) -> Any:
    """Core field pose (x right, y along the row, theta) -> nav_msgs/Odometry (REP-103).

    ``speed_mps`` forward and ``yaw_rate_radps`` counter-clockwise go in the base_link twist.
    Covariances are zero (the simulator's pose is exact).
    """
    (x, y), = vehicle_to_rep103(np.array([[pose.x, pose.y]]))
    pose_cov = factory.new("geometry_msgs/msg/PoseWithCovariance",
                           pose=_pose(factory, x, y, float(pose.theta)),
                           covariance=np.zeros(36, dtype=np.float64))
    twist = factory.new(
        "geometry_msgs/msg/Twist",
        linear=factory.new("geometry_msgs/msg/Vector3", x=float(speed_mps), y=0.0, z=0.0),
        angular=factory.new("geometry_msgs/msg/Vector3", x=0.0, y=0.0,
                            z=float(yaw_rate_radps)))
    twist_cov = factory.new("geometry_msgs/msg/TwistWithCovariance", twist=twist,
                            covariance=np.zeros(36, dtype=np.float64))
    return factory.new("nav_msgs/msg/Odometry", header=header(factory, t, frame_id),
                       child_frame_id=str(child_frame_id), pose=pose_cov, twist=twist_cov)


@_received("odometry")
def odometry_to_pose(msg: Any, expected_frame: str | None = ODOM_FRAME,
                     quaternion_tolerance: float = 0.01) -> tuple[float, Pose]:
    """nav_msgs/Odometry (REP-103 odom) -> (stamp s, core Pose(x, y, theta)).

    Raises ConversionError ``wrong_frame``, ``nonfinite`` (NaN/inf anywhere in the pose),
    ``quaternion`` (norm off 1 by more than ``quaternion_tolerance``) or ``stamp`` (NaN/inf).
    """
    _check_frame(str(msg.header.frame_id), expected_frame, "odometry")
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    vals = (p.x, p.y, q.x, q.y, q.z, q.w)
    if not all(math.isfinite(v) for v in vals):
        raise ConversionError("nonfinite", "odometry pose holds NaN or inf")
    norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
    if abs(norm - 1.0) > quaternion_tolerance:
        raise ConversionError("quaternion", f"odometry orientation has norm {norm:.4f}, not 1")
    yaw = quaternion_to_yaw(q.x / norm, q.y / norm, q.z / norm, q.w / norm)
    (x, y), = rep103_to_vehicle(np.array([[p.x, p.y]]))
    return _finite_stamp(msg.header.stamp, "odometry"), Pose(float(x), float(y), float(yaw))


# ----------------------------------------------------------------------------- paths


def path_msg(factory: MessageFactory, points_field: np.ndarray, t0_s: float, dt_s: float,
             frame_id: str = ODOM_FRAME) -> Any:
    """Core field points (n, 2) -> nav_msgs/Path in REP-103 ``frame_id``.

    Pose k is stamped ``t0_s + k * dt_s``; its yaw points to the next pose (the last one
    keeps the previous yaw).
    """
    ros = vehicle_to_rep103(points_field)
    n = len(ros)
    yaws = np.zeros(n)
    if n > 1:
        d = np.diff(ros, axis=0)
        yaws[:-1] = np.arctan2(d[:, 1], d[:, 0])
        yaws[-1] = yaws[-2]
    poses = [factory.new("geometry_msgs/msg/PoseStamped",
                         header=header(factory, t0_s + k * dt_s, frame_id),
                         pose=_pose(factory, ros[k, 0], ros[k, 1], float(yaws[k])))
             for k in range(n)]
    return factory.new("nav_msgs/msg/Path", header=header(factory, t0_s, frame_id), poses=poses)


@_received("path")
def path_to_points(msg: Any, expected_frame: str | None = ODOM_FRAME) -> np.ndarray:
    """nav_msgs/Path (REP-103) -> core field points (n, 2)."""
    _check_frame(str(msg.header.frame_id), expected_frame, "path")
    ros = np.array([(p.pose.position.x, p.pose.position.y) for p in msg.poses],
                   dtype=float).reshape(-1, 2)
    return rep103_to_vehicle(ros)


# ----------------------------------------------------------------------------- commands


def command_to_int8(factory: MessageFactory, command: TrackCommand | int) -> Any:
    """TrackCommand (or TRACKS_UNKNOWN) -> std_msgs/Int8."""
    return factory.new("std_msgs/msg/Int8", data=int(command))


@_received("track_command")
def int8_to_command(msg: Any) -> TrackCommand:
    """std_msgs/Int8 -> TrackCommand; ConversionError ``unknown_command`` for other values."""
    value = int(msg.data)
    if value not in TrackCommand._value2member_map_:
        raise ConversionError("unknown_command", f"track_command {value} is not one of "
                              + ", ".join(f"{c.value}={c.name}" for c in TrackCommand))
    return TrackCommand(value)


def bool_msg(factory: MessageFactory, value: bool) -> Any:
    """std_msgs/Bool."""
    return factory.new("std_msgs/msg/Bool", data=bool(value))


# ----------------------------------------------------------------------------- diagnostics


def _level_constants(factory: MessageFactory) -> list[Any]:
    cls = factory.cls("diagnostic_msgs/msg/DiagnosticStatus")
    return [cls.OK, cls.WARN, cls.ERROR, cls.STALE]


def level_value(level: Any) -> int:
    """A DiagnosticStatus ``level`` (bytes of length 1 in rclpy, int in rosbags) -> int."""
    if isinstance(level, (bytes, bytearray)):
        if len(level) != 1:
            raise ConversionError("malformed", f"diagnostic level {bytes(level)!r} is not one "
                                  "byte")
        return int(level[0])
    return int(level)


def diagnostic_array(factory: MessageFactory, t_s: float, statuses: Iterable[DiagStatus]) -> Any:
    """Plain DiagStatus records -> diagnostic_msgs/DiagnosticArray."""
    levels = _level_constants(factory)
    out = []
    for s in statuses:
        values = [factory.new("diagnostic_msgs/msg/KeyValue", key=str(k), value=str(v))
                  for k, v in s.values.items()]
        out.append(factory.new("diagnostic_msgs/msg/DiagnosticStatus",
                               level=levels[max(0, min(3, int(s.level)))], name=str(s.name),
                               message=str(s.message), hardware_id=str(s.hardware_id),
                               values=values))
    return factory.new("diagnostic_msgs/msg/DiagnosticArray", header=header(factory, t_s, ""),
                       status=out)


@_received("diagnostics")
def diagnostic_array_to_statuses(msg: Any) -> list[DiagStatus]:
    """diagnostic_msgs/DiagnosticArray -> DiagStatus records (for tools and tests)."""
    return [DiagStatus(name=str(s.name), level=level_value(s.level), message=str(s.message),
                       hardware_id=str(s.hardware_id),
                       values={str(kv.key): str(kv.value) for kv in s.values})
            for s in msg.status]


# ----------------------------------------------------------------------------- markers


def truth_markers(factory: MessageFactory, lettuce_field: np.ndarray, weeds_field: np.ndarray,
                  t_s: float, frame_id: str = ODOM_FRAME, head_diameter_m: float = 0.2,
                  weed_diameter_m: float = 0.05) -> Any:
    """True plant positions (core field frame) -> visualization_msgs/MarkerArray (REP-103).

    Two SPHERE_LIST markers: namespace ``lettuce`` (green, id 0) and ``weeds`` (red, id 1).
    """
    cls = factory.cls("visualization_msgs/msg/Marker")
    markers = []
    for mid, (ns, pts, diam, rgb) in enumerate((
            ("lettuce", lettuce_field, head_diameter_m, (0.2, 0.8, 0.2)),
            ("weeds", weeds_field, weed_diameter_m, (0.9, 0.2, 0.1)))):
        ros = vehicle_to_rep103(pts)
        markers.append(factory.new(
            "visualization_msgs/msg/Marker", header=header(factory, t_s, frame_id), ns=ns,
            id=int(mid), type=int(cls.SPHERE_LIST), action=int(cls.ADD),
            pose=_pose(factory, 0.0, 0.0),
            scale=factory.new("geometry_msgs/msg/Vector3", x=float(diam), y=float(diam),
                              z=float(diam)),
            color=factory.new("std_msgs/msg/ColorRGBA", r=float(rgb[0]), g=float(rgb[1]),
                              b=float(rgb[2]), a=1.0),
            points=[_point(factory, x, y) for x, y in ros]))
    return factory.new("visualization_msgs/msg/MarkerArray", markers=markers)


HEAD_MARKERS = (  # namespace, id, diameter (m), colour (r, g, b, a)
    ("accepted", 0, 0.12, (0.1, 0.6, 1.0, 0.8)),
    ("refused", 1, 0.08, (1.0, 0.5, 0.0, 0.8)),
    ("target", 2, 0.16, (1.0, 1.0, 0.0, 0.6)),
)
"""``mpc/heads``: the row gate's accepted heads ahead of the tip (blue), the confirmed tracks
it refused (orange) and the current target, the next accepted head (yellow)."""


def heads_markers(factory: MessageFactory, accepted_field: np.ndarray,
                  refused_field: np.ndarray, target_field: np.ndarray | None, t: Stamp,
                  frame_id: str = ODOM_FRAME, height_m: float = 0.0) -> Any:
    """The controller's view of the row -> visualization_msgs/MarkerArray (REP-103
    ``frame_id``): three markers, one per ``HEAD_MARKERS`` entry; the heads as a SPHERE_LIST
    (accepted, refused) and the target as a SPHERE. A group with no point is sent as a DELETE
    of its id, so RViz and Foxglove drop what they showed before (no empty lists)."""
    cls = factory.cls("visualization_msgs/msg/Marker")
    groups = (np.asarray(accepted_field, dtype=float).reshape(-1, 2),
              np.asarray(refused_field, dtype=float).reshape(-1, 2),
              (np.zeros((0, 2)) if target_field is None
               else np.asarray(target_field, dtype=float).reshape(-1, 2)[:1]))
    hdr = header(factory, t, frame_id)
    markers = []
    for (ns, mid, diam, rgba), pts in zip(HEAD_MARKERS, groups, strict=True):
        pts = pts[np.isfinite(pts).all(axis=1)]
        if not len(pts):
            markers.append(factory.new("visualization_msgs/msg/Marker", header=hdr, ns=ns,
                                       id=int(mid), action=int(cls.DELETE)))
            continue
        ros = vehicle_to_rep103(pts)
        single = ns == "target"
        markers.append(factory.new(
            "visualization_msgs/msg/Marker", header=hdr, ns=ns, id=int(mid),
            type=int(cls.SPHERE if single else cls.SPHERE_LIST), action=int(cls.ADD),
            pose=(factory.new("geometry_msgs/msg/Pose",
                              position=_point(factory, ros[0, 0], ros[0, 1], height_m),
                              orientation=_quat(factory))
                  if single else _pose(factory, 0.0, 0.0)),
            scale=factory.new("geometry_msgs/msg/Vector3", x=float(diam), y=float(diam),
                              z=float(diam)),
            color=factory.new("std_msgs/msg/ColorRGBA", r=float(rgba[0]), g=float(rgba[1]),
                              b=float(rgba[2]), a=float(rgba[3])),
            points=[] if single else [_point(factory, x, y, height_m) for x, y in ros]))
    return factory.new("visualization_msgs/msg/MarkerArray", markers=markers)


# ----------------------------------------------------------------------------- rosbags


_NUMPY_KINDS = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8,
                "uint8": np.uint8, "int16": np.int16, "uint16": np.uint16, "int32": np.int32,
                "uint32": np.uint32, "int64": np.int64, "uint64": np.uint64,
                "float32": np.float32, "float64": np.float64}
_SCALAR_DEFAULTS: dict[str, Any] = {"bool": False, "float32": 0.0, "float64": 0.0, "string": "",
                                    "wstring": ""}


class RosbagsFactory:
    """``MessageFactory`` over a rosbags typestore (default: ROS 2 Jazzy).

    rosbags' message classes are dataclasses without defaults; ``new`` fills every field not
    given with the ROS default (0, 0.0, '', False, empty sequences, nested defaults).
    """

    def __init__(self, typestore: Any = None) -> None:
        if typestore is None:
            from rosbags.typesys import Stores, get_typestore

            typestore = get_typestore(Stores.ROS2_JAZZY)
        self.typestore = typestore

    def cls(self, name: str) -> type:
        return self.typestore.types[name]

    def byte_sequence(self, data: np.ndarray) -> Any:
        return np.ascontiguousarray(data, dtype=np.uint8).reshape(-1)

    def new(self, type_name: str, /, **fields: Any) -> Any:
        name = type_name
        _, defs = self.typestore.fielddefs[name]
        kwargs = {}
        for fname, desc in defs:
            if fname in fields:
                value = fields.pop(fname)
                kwargs[fname] = self._coerce(desc, value)
            else:
                kwargs[fname] = self._default(desc)
        if fields:
            raise TypeError(f"{name} has no field(s) {', '.join(sorted(fields))}")
        return self.cls(name)(**kwargs)

    def _coerce(self, desc: tuple[Any, Any], value: Any) -> Any:
        kind, detail = desc
        if int(kind) in (3, 4):  # ARRAY / SEQUENCE of numbers -> numpy, like rosbags reads
            (sub_kind, sub_detail), _ = detail
            if int(sub_kind) == 1 and sub_detail[0] in _NUMPY_KINDS:
                return np.asarray(value, dtype=_NUMPY_KINDS[sub_detail[0]])
            return list(value)
        return value

    def _default(self, desc: tuple[Any, Any]) -> Any:
        kind, detail = desc
        kind = int(kind)
        if kind == 1:  # BASE
            return _SCALAR_DEFAULTS.get(detail[0], 0)
        if kind == 2:  # NAME: nested message
            return self.new(detail)
        (sub_kind, sub_detail), length = detail
        if int(sub_kind) == 1 and sub_detail[0] in _NUMPY_KINDS:
            return np.zeros(length if kind == 3 else 0, dtype=_NUMPY_KINDS[sub_detail[0]])
        if kind == 3:
            return [self._default((sub_kind, sub_detail)) for _ in range(length)]
        return []

