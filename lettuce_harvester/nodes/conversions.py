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
from typing import Any, Protocol, TypeVar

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

