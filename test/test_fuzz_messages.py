"""Fuzz (issue 12): ROS message conversions and image decoding.

Fixed seeds (``derandomize=True``), bounded examples, no deadline; a few seconds in all.

* Every conversion a node applies to a received message (``nodes/conversions.py``: Image,
  CameraInfo, Odometry, PoseArray, Path, Int8; DiagnosticArray for the tools), on messages
  built with rosbags' ROS 2 Jazzy classes (``RosbagsFactory``, as in test_node_conversions)
  whose fields hold anything: NaN, inf, huge and negative sizes and stamps, unknown encodings,
  data shorter or longer than the header says, and values of the wrong Python type. The
  result is a ``ConversionError`` or a valid conversion, never another exception.
* Image decoding: the head detector and the camera core on arbitrary arrays (shapes, dtypes,
  empty, huge values), the camera node's path (Image -> array -> core) on fuzzed images, and
  ``detect``'s file loader on JPEG / PNG byte mutations (it decodes with cv2.imread).
"""

from __future__ import annotations

import pytest

pytest.importorskip("hypothesis", reason="hypothesis not installed: pip install hypothesis")
pytest.importorskip("cv2", reason="OpenCV not installed: pip install -r requirements.txt")

import math
import tempfile
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lettuce_harvester.control.commands import TrackCommand
from lettuce_harvester.control.geometry import Pose
from lettuce_harvester.nodes import conversions as cv
from lettuce_harvester.nodes.camera_core import CameraCore, CameraFrame, camera_config_from_flat
from lettuce_harvester.nodes.diagnostics import DiagStatus
from lettuce_harvester.perception.camera_model import CameraModel
from lettuce_harvester.perception.detector import DetectionResult, DetectorParams, LettuceDetector

typesys = pytest.importorskip("rosbags.typesys", reason="rosbags (pip install rosbags==0.11.9) "
                              "provides the ROS 2 Jazzy message classes")
TS = typesys.get_typestore(typesys.Stores.ROS2_JAZZY)
F = cv.RosbagsFactory(TS)
FUZZ = settings(derandomize=True, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# --------------------------------------------------------------------------- field values

floats = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                   st.sampled_from([0.0, -0.0, 1e308, -1e308, 5e-324, math.nan, math.inf]))
ints = st.one_of(st.integers(-5, 5), st.integers(-2**70, 2**70),
                 st.sampled_from([2**31 - 1, 2**31, 2**32 - 1, 2**32, 2**63 - 1, 2**64]))
wrong = st.sampled_from([None, "12", b"\x01", [], (), {}, 1j, object()])
anything_int = st.one_of(ints, ints, ints, floats, wrong)
anything_float = st.one_of(floats, floats, floats, ints, wrong)
names = st.one_of(st.text(max_size=12), st.sampled_from(["odom", "/odom", "base_link", "map", ""]),
                  wrong)
stamps = st.builds(lambda s, n: F.new("builtin_interfaces/msg/Time", sec=s, nanosec=n),
                   st.one_of(st.integers(-2**31, 2**31), anything_int),
                   st.one_of(st.integers(0, 10**9), anything_int))


def header(frame: Any) -> Any:
    return st.builds(lambda stamp, f: F.new("std_msgs/msg/Header", stamp=stamp, frame_id=f),
                     stamps, st.one_of(st.just(frame), names))


def _is_conversion_error_or(result_check: Any, fn: Any, *args: Any) -> None:
    """``fn(*args)`` raises ConversionError or returns a result ``result_check`` accepts."""
    try:
        out = fn(*args)
    except cv.ConversionError as exc:
        assert exc.reason and str(exc)
        return
    result_check(out)


# --------------------------------------------------------------------------- images


@st.composite
def images(draw: st.DrawFn) -> Any:
    """A sensor_msgs/Image whose header fields and data may disagree (or be nonsense)."""
    enc = draw(st.one_of(st.sampled_from(sorted(cv.IMAGE_ENCODINGS)),
                         st.sampled_from(["BGR8", "16UC1", "yuv422", "bayer_rggb8", ""]),
                         st.text(max_size=8), wrong))
    ch = cv.IMAGE_ENCODINGS.get(str(enc).lower(), 3)
    h = draw(st.integers(1, 40))
    w = draw(st.integers(1, 40))
    pad = draw(st.sampled_from([0, 0, 1, 3]))
    step = w * ch + pad
    n = draw(st.sampled_from([h * step, h * step, h * step - 1, h * step + 5, 0,
                              max(0, (h - 1) * step)]))
    data: Any = np.frombuffer(draw(st.binary(min_size=n, max_size=n)), dtype=np.uint8)
    kind = draw(st.sampled_from(["numpy", "numpy", "bytes", "list", "float", "str", "2d"]))
    if kind == "bytes":
        data = data.tobytes()
    elif kind == "list":
        data = data.tolist()
    elif kind == "float":
        data = data.astype(np.float64) * draw(st.sampled_from([1.0, 1e300, -1.0, math.nan]))
    elif kind == "str":
        data = "x" * n
    elif kind == "2d" and n:
        data = data.reshape(1, n)
    sizes = [h, w, step]
    for i in range(3):  # sometimes a header field lies, overflows, or has the wrong type
        if draw(st.integers(0, 3)) == 0:
            sizes[i] = draw(anything_int)
    msg = F.new("sensor_msgs/msg/Image", header=draw(header("camera")), encoding="bgr8")
    msg.height, msg.width, msg.step = sizes
    msg.encoding, msg.data = enc, data
    return msg


def _valid_image(msg: Any) -> Any:
    def check(out: tuple[np.ndarray, str]) -> None:
        arr, enc = out
        assert enc in cv.IMAGE_ENCODINGS and arr.dtype == np.uint8
        ch = cv.IMAGE_ENCODINGS[enc]
        assert arr.shape == ((msg.height, msg.width, ch) if ch > 1 else (msg.height, msg.width))
    return check


@settings(FUZZ, max_examples=400)
@given(images())
def test_image_to_array(msg: Any) -> None:
    _is_conversion_error_or(_valid_image(msg), cv.image_to_array, msg)


def _set(msg: Any, keys: tuple[str, ...], values: tuple[Any, ...]) -> Any:
    for k, v in zip(keys, values, strict=True):
        setattr(msg, k, v)
    return msg


def fields_of(type_name: str, **strategies: st.SearchStrategy[Any]) -> st.SearchStrategy[Any]:
    """Messages of ``type_name`` (ROS defaults) with the named fields drawn from strategies."""
    keys = tuple(strategies)
    return st.builds(lambda *v: _set(F.new(type_name), keys, v), *strategies.values())


@settings(FUZZ, max_examples=150)
@given(fields_of("sensor_msgs/msg/CameraInfo", width=anything_int, height=anything_int,
                 k=st.one_of(st.lists(anything_float, max_size=12), wrong),
                 d=st.one_of(st.lists(anything_float, max_size=8), wrong),
                 distortion_model=names))
def test_camera_info_to_dict(msg: Any) -> None:
    def check(out: dict[str, Any]) -> None:
        assert isinstance(out["width"], int) and isinstance(out["height"], int)
        assert all(isinstance(v, float) for v in out["k"] + out["d"])
        assert isinstance(out["distortion_model"], str)
    _is_conversion_error_or(check, cv.camera_info_to_dict, msg)


def test_found_by_fuzzing() -> None:
    """The conversions' crashes the fuzzing found, each now a ConversionError with a reason:
    OverflowError (camera_info width inf), ValueError (Int8 data NaN, an image height NaN),
    TypeError (image data a str), IndexError (diagnostic level b''), a silent NaN cast (float
    image data) and a NaN odometry stamp passed on to the controller."""
    info = F.new("sensor_msgs/msg/CameraInfo")
    info.width = math.inf
    cases: list[tuple[Any, Any, str]] = [(cv.camera_info_to_dict, info, "malformed")]
    cmd = F.new("std_msgs/msg/Int8")
    cmd.data = math.nan
    cases.append((cv.int8_to_command, cmd, "malformed"))
    img = cv.array_to_image(F, np.zeros((2, 2, 3), np.uint8), "bgr8", 1.0)
    img.height = math.nan
    cases.append((cv.image_to_array, img, "malformed"))
    img = cv.array_to_image(F, np.zeros((2, 2, 3), np.uint8), "bgr8", 1.0)
    img.data = "x" * 12
    cases.append((cv.image_to_array, img, "malformed"))
    img = cv.array_to_image(F, np.zeros((2, 2, 3), np.uint8), "bgr8", 1.0)
    img.data = np.full(12, math.nan)
    cases.append((cv.image_to_array, img, "data"))
    odom = cv.pose_to_odometry(F, Pose(0.0, 1.0, 0.0), 1.0)
    odom.header.stamp.sec = math.nan
    cases.append((cv.odometry_to_pose, odom, "stamp"))
    status = F.new("diagnostic_msgs/msg/DiagnosticStatus")
    status.level = b""
    cases.append((cv.diagnostic_array_to_statuses,
                  F.new("diagnostic_msgs/msg/DiagnosticArray", status=[status]), "malformed"))
    for fn, msg, reason in cases:
        with pytest.raises(cv.ConversionError) as err:
            fn(msg)
        assert err.value.reason == reason, (fn.__name__, err.value)


# --------------------------------------------------------------------------- poses


points = fields_of("geometry_msgs/msg/Point", **dict.fromkeys("xyz", anything_float))
quats = st.one_of(st.just(F.new("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=0.0, w=1.0)),
                  fields_of("geometry_msgs/msg/Quaternion",
                            **dict.fromkeys("xyzw", anything_float)))
poses = st.builds(lambda p, q: F.new("geometry_msgs/msg/Pose", position=p, orientation=q),
                  points, quats)


def _finite_stamp(t: float) -> None:
    assert isinstance(t, float) and math.isfinite(t)


@settings(FUZZ, max_examples=300)
@given(header("odom"), poses, names)
def test_odometry_to_pose(hdr: Any, pose: Any, child: Any) -> None:
    msg = F.new("nav_msgs/msg/Odometry", header=hdr, child_frame_id="base_link")
    msg.pose.pose, msg.child_frame_id = pose, child

    def check(out: Any) -> None:
        t, p = out
        _finite_stamp(t)
        assert all(isinstance(v, float) and math.isfinite(v) for v in (p.x, p.y, p.theta))
    _is_conversion_error_or(check, cv.odometry_to_pose, msg)


@settings(FUZZ, max_examples=200)
@given(header("base_link"), st.lists(poses, max_size=6))
def test_pose_array_to_points(hdr: Any, pose_list: list[Any]) -> None:
    msg = F.new("geometry_msgs/msg/PoseArray", header=hdr, poses=pose_list)

    def check(out: Any) -> None:
        t, pts = out
        _finite_stamp(t)
        assert pts.shape == (len(pose_list), 2) and pts.dtype == float
    _is_conversion_error_or(check, cv.pose_array_to_points, msg)


@settings(FUZZ, max_examples=150)
@given(header("odom"), st.lists(st.builds(
    lambda h, p: F.new("geometry_msgs/msg/PoseStamped", header=h, pose=p), header("odom"),
    poses), max_size=5))
def test_path_to_points(hdr: Any, stamped: list[Any]) -> None:
    msg = F.new("nav_msgs/msg/Path", header=hdr, poses=stamped)

    def check(pts: np.ndarray) -> None:
        assert pts.shape == (len(stamped), 2)
    _is_conversion_error_or(check, cv.path_to_points, msg)


@settings(FUZZ, max_examples=150)
@given(st.one_of(anything_int, st.integers(-128, 127)))
def test_int8_to_command(value: Any) -> None:
    msg = F.new("std_msgs/msg/Int8", data=0)
    msg.data = value

    def check(out: Any) -> None:
        assert isinstance(out, TrackCommand)
    _is_conversion_error_or(check, cv.int8_to_command, msg)


@settings(FUZZ, max_examples=100)
@given(st.lists(st.tuples(st.one_of(anything_int, st.binary(max_size=2)), names, names,
                          st.lists(st.tuples(names, names), max_size=3)), max_size=4))
def test_diagnostic_array_to_statuses(items: list[tuple[Any, ...]]) -> None:
    statuses = []
    for level, name, text, kvs in items:
        s = F.new("diagnostic_msgs/msg/DiagnosticStatus",
                  values=[F.new("diagnostic_msgs/msg/KeyValue") for _ in kvs])
        s.level, s.name, s.message = level, name, text
        for kv, (k, v) in zip(s.values, kvs, strict=True):
            kv.key, kv.value = k, v
        statuses.append(s)
    msg = F.new("diagnostic_msgs/msg/DiagnosticArray", status=statuses)

    def check(out: list[DiagStatus]) -> None:
        assert len(out) == len(items) and all(isinstance(s.level, int) for s in out)
    _is_conversion_error_or(check, cv.diagnostic_array_to_statuses, msg)


# --------------------------------------------------------------------------- image decoding

SMALL_CAMERA = CameraModel().scaled(64, 48)


@st.composite
def arrays(draw: st.DrawFn) -> Any:
    """Any array (or not an array): shapes of 0..4 dims incl. empty, many dtypes, huge or NaN
    values; often 48x64x3/4 so the detector gets past its size check."""
    if draw(st.integers(0, 9)) == 0:
        return draw(wrong)
    if draw(st.booleans()):
        shape: tuple[int, ...] = (48, 64, draw(st.sampled_from([3, 3, 4, 1])))
    else:
        shape = tuple(draw(st.lists(st.integers(0, 9), max_size=4)))
    dtype = draw(st.sampled_from([np.uint8, np.uint8, np.uint16, np.int8, np.int64, np.float32,
                                  np.float64, np.bool_]))
    size = int(np.prod(shape))
    fill = draw(st.sampled_from(["random", "zero", "max", "nan", "huge"]))
    if fill == "random":
        raw = np.frombuffer(draw(st.binary(min_size=size, max_size=size)), dtype=np.uint8)
        arr = raw.astype(dtype).reshape(shape)
    elif fill == "zero":
        arr = np.zeros(shape, dtype)
    elif fill == "max":
        arr = np.full(shape, 255 if dtype == np.uint8 else 1, dtype)
    elif fill == "nan" and np.issubdtype(dtype, np.floating):
        arr = np.full(shape, np.nan, dtype)
    else:
        arr = np.full(shape, 1e30 if np.issubdtype(dtype, np.floating) else -1).astype(dtype)
    return arr


encodings = st.one_of(st.sampled_from([*cv.IMAGE_ENCODINGS, "rgb8", "bgr8"]), st.text(max_size=6))


@settings(FUZZ, max_examples=150)
@given(arrays(), encodings)
def test_detector_on_any_array(image: Any, encoding: str) -> None:
    """``LettuceDetector.detect`` never raises: a refusal is a result with an error."""
    det = LettuceDetector(DetectorParams(), SMALL_CAMERA)
    result = det.detect(image, encoding)
    assert isinstance(result, DetectionResult)
    if result.error is not None:
        assert result.heads == [] and result.error != "internal", result.error


def _core() -> CameraCore:
    """A camera core calibrated for 64x48 frames (other sizes get scaled intrinsics)."""
    return CameraCore(camera_config_from_flat({
        "intrinsics.width_px": 64, "intrinsics.height_px": 48, "intrinsics.cx": 31.5,
        "intrinsics.cy": 23.5, "intrinsics.fx": 63.0, "intrinsics.fy": 63.0}))


@settings(FUZZ, max_examples=150)
@given(images())
def test_camera_node_path_on_any_image(msg: Any) -> None:
    """What the camera node does with a received Image: convert (refusal counted), then the
    core detects in it whatever its size and encoding (never raises)."""
    core = _core()
    try:
        image, encoding = cv.image_to_array(msg)
    except cv.ConversionError as exc:
        core.reject(exc.reason)
        assert core.counters["rejected"] == 1
        return
    frame = core.process(image, encoding, 0.0)
    assert isinstance(frame, CameraFrame)
    assert frame.error is None or frame.points.shape == (0, 2)
    assert frame.error != "internal"


@st.composite
def received_arrays(draw: st.DrawFn) -> tuple[np.ndarray, str]:
    """What ``image_to_array`` can hand the core: any size from 1x1 (odd aspect ratios too),
    uint8, the encoding's channels, often a strided view (rows with padding)."""
    enc = draw(st.sampled_from(sorted(cv.IMAGE_ENCODINGS)))
    ch = cv.IMAGE_ENCODINGS[enc]
    h, w = draw(st.integers(1, 120)), draw(st.integers(1, 120))
    pad = draw(st.sampled_from([0, 0, 2]))
    fill = draw(st.sampled_from(["random", "zero", "max", "green"]))
    rows = np.zeros((h, w * ch + pad), np.uint8)
    if fill == "random":
        rows[:] = np.frombuffer(draw(st.binary(min_size=rows.size, max_size=rows.size)),
                                np.uint8).reshape(rows.shape)
    elif fill == "max":
        rows[:] = 255
    elif fill == "green":
        rows[:, 1::ch] = 200
    view = rows[:, : w * ch]
    return (view.reshape(h, w, ch) if ch > 1 else view.reshape(h, w)), enc


@settings(FUZZ, max_examples=150)
@given(received_arrays())
def test_camera_core_on_received_arrays(item: tuple[np.ndarray, str]) -> None:
    """``CameraCore.process`` on any frame the conversion can produce: a result (refused frames
    have an error and no points), never an exception. (Outside that contract, e.g. an empty or
    0-d array, ``as_bgr8`` lets cv2.error through: the node never passes one.)"""
    image, encoding = item
    frame = _core().process(image, encoding, 0.0)
    assert isinstance(frame, CameraFrame)
    assert frame.error is None or frame.points.shape == (0, 2)
    assert frame.error != "internal"  # the detector's catch-all: a crash it hid


# --------------------------------------------------------------------------- JPEG / PNG files


def _encoded(ext: str) -> bytes:
    rng = np.random.default_rng(5)
    img = np.zeros((48, 64, 3), np.uint8)
    img[:, :] = (40, 70, 110)  # soil
    cv2.circle(img, (32, 24), 12, (60, 180, 80), -1)  # a plant
    img = np.clip(img + rng.integers(-8, 8, img.shape), 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(ext, img)
    assert ok
    return buf.tobytes()


ENCODED = {ext: _encoded(ext) for ext in (".jpg", ".png")}


@st.composite
def mutated_image_bytes(draw: st.DrawFn) -> tuple[str, bytes]:
    ext = draw(st.sampled_from(sorted(ENCODED)))
    buf = bytearray(ENCODED[ext])
    for _ in range(draw(st.integers(1, 6))):
        at = draw(st.one_of(st.integers(0, len(buf) - 1), st.integers(0, min(len(buf) - 1, 64))))
        kind = draw(st.sampled_from(["flip", "set", "cut", "splice"]))
        if kind == "flip":
            buf[at] ^= 1 << draw(st.integers(0, 7))
        elif kind == "set":
            buf[at] = draw(st.sampled_from([0, 0xFF, draw(st.integers(0, 255))]))
        elif kind == "cut":
            buf = buf[: max(1, at)]
        else:
            buf[at:at] = draw(st.binary(max_size=16))
        if not buf:
            buf = bytearray(b"\x00")
    return ext, bytes(buf)


@settings(FUZZ, max_examples=120)
@given(mutated_image_bytes())
def test_detect_loader_on_mutated_jpeg_png(item: tuple[str, bytes]) -> None:
    """``lettuce-harvester detect``'s loader (cv2.imread) on damaged files: a record with an
    error or with heads, never an exception."""
    from lettuce_harvester.tools.detect_cmd import detect_file

    ext, content = item
    base = CameraModel().scaled(64, 48)
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"x{ext}"
        path.write_bytes(content)
        record, image, _, _ = detect_file(str(path), base, DetectorParams(), {})
    assert record["error"] is None or "internal" not in record["error"]
    if image is None:
        assert record["error"] is not None
    assert isinstance(record["heads"], list)


@settings(FUZZ, max_examples=120)
@given(mutated_image_bytes())
def test_imdecode_of_mutated_bytes_then_detect(item: tuple[str, bytes]) -> None:
    """The same bytes through cv2.imdecode (how an image from a socket or a bag would be
    decoded) into the detector: whatever decodes is detected in without an exception."""
    _, content = item
    img = cv2.imdecode(np.frombuffer(content, np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None:
        return
    det = LettuceDetector(DetectorParams(), SMALL_CAMERA)
    enc = "bgra8" if img.ndim == 3 and img.shape[2] == 4 else "bgr8"
    result = det.detect(img, enc)
    assert isinstance(result, DetectionResult) and result.error != "internal"
