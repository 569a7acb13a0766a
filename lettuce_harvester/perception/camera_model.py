"""Pinhole camera model with lens distortion, mounted on the vehicle, and ground projection.

Frames: the vehicle frame (``base_link``) has x to the right, y forward and z up, origin at the
vehicle centre on the ground, metres. The camera frame is OpenCV's: x right in the image, y down
in the image, z along the optical axis. Pixels (u, v) count from the top-left pixel's centre.

Mounting: the camera sits at (``x_m``, ``y_m``, ``height_m``) in the vehicle frame. ``pitch_rad``
is the angle of the optical axis below the horizontal (pi/2 = looking straight down, 0 = looking
horizontally ahead); ``yaw_rad`` turns the axis about the vertical, positive counter-clockwise
(towards the left), 0 = the top of the image points forward (+y).

Defaults (640 x 480, fx = fy = 630 px, straight down from 1.00 m above the ground at
y = 1.14 m, the centre of the paper's camera window):

* field of view 53.9 deg horizontal x 41.7 deg vertical (64.8 deg diagonal);
* ground footprint 1.016 m wide (x in [-0.508, 0.508]) x 0.762 m long (y in [0.759, 1.521]),
  1.59 mm per pixel on the ground;
* the paper's window (l_c = 0.420 m forward from the harvest-unit tip at D_h = 0.93 m,
  b_c = 0.300 m wide: y in [0.93, 1.35], x in [-0.15, 0.15]) plus a margin of >= 0.17 m on
  every side, so a head up to 0.30 m in diameter whose centre lies anywhere inside the window
  is fully in the image.

Heads have height: a pixel is projected onto the horizontal plane ``z = plane_z`` (metres),
so the detector can intersect rays with the plane of the head tops rather than the soil.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from ..params import (
    ParamError,
    build,
    check_known,
    clip,
    finite_float,
    load_params_file,
    param,
    parse_yaml,
    read_text,
    short_repr,
)

NODE_NAME = "camera_node"
"""The section of ``config/camera.yaml`` that holds the camera and detector parameters."""


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics (pixels) and plumb-bob distortion (k1, k2, p1, p2, k3) at a size."""

    width_px: int = param(640, "image width the intrinsics belong to, px", 1, 100000)
    height_px: int = param(480, "image height the intrinsics belong to, px", 1, 100000)
    fx: float = param(630.0, "focal length along u, px", 1.0, 1.0e6)
    fy: float = param(630.0, "focal length along v, px", 1.0, 1.0e6)
    cx: float = param(319.5, "principal point u, px (0 = centre of the leftmost pixel)",
                      -1.0e5, 1.0e5)
    cy: float = param(239.5, "principal point v, px (0 = centre of the top pixel)",
                      -1.0e5, 1.0e5)
    k1: float = param(0.0, "radial distortion k1 (OpenCV plumb bob), unitless", -10.0, 10.0)
    k2: float = param(0.0, "radial distortion k2, unitless", -10.0, 10.0)
    p1: float = param(0.0, "tangential distortion p1, unitless", -1.0, 1.0)
    p2: float = param(0.0, "tangential distortion p2, unitless", -1.0, 1.0)
    k3: float = param(0.0, "radial distortion k3, unitless", -10.0, 10.0)
    calibration_file: str = param(
        "", "optional OpenCV (%YAML:1.0) or ROS camera_info YAML; when set it replaces the "
        "size, focal lengths, principal point and distortion above (path relative to the "
        "params file)")

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K (pixels)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distortion(self) -> np.ndarray:
        """OpenCV distortion vector (k1, k2, p1, p2, k3)."""
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3])

    @property
    def has_distortion(self) -> bool:
        """True when any distortion coefficient is non-zero."""
        return bool(np.any(self.distortion != 0.0))


@dataclass(frozen=True)
class CameraMounting:
    """Where the camera sits on the vehicle and where it looks (metres, radians)."""

    x_m: float = param(0.0, "camera position x (right) in the vehicle frame, m", -5.0, 5.0)
    y_m: float = param(1.14, "camera position y (forward) in the vehicle frame, m", -5.0, 10.0)
    height_m: float = param(1.0, "camera height above the ground, m", 0.05, 10.0)
    pitch_rad: float = param(math.pi / 2, "optical axis below the horizontal, rad "
                             "(pi/2 = straight down)", 0.05, math.pi / 2)
    yaw_rad: float = param(0.0, "optical axis heading from +y, counter-clockwise, rad",
                           -math.pi, math.pi)


def scale_intrinsics(intr: CameraIntrinsics, width_px: int, height_px: int) -> CameraIntrinsics:
    """The same lens and sensor read out at another resolution (``width_px`` x ``height_px``).

    Focal lengths scale with the size ratio; the principal point scales about pixel edges
    (``(c + 0.5) * s - 0.5``); distortion coefficients are unitless and stay. Valid for a
    resize of the full frame, not for a crop. Raises ParamError for a non-positive size.
    """
    if width_px < 1 or height_px < 1:
        raise ParamError(f"image size {width_px}x{height_px} px must be positive")
    sx = width_px / intr.width_px
    sy = height_px / intr.height_px
    return replace(intr, width_px=int(width_px), height_px=int(height_px),
                   fx=intr.fx * sx, fy=intr.fy * sy,
                   cx=(intr.cx + 0.5) * sx - 0.5, cy=(intr.cy + 0.5) * sy - 0.5)


def rotation_vehicle_to_camera(mount: CameraMounting) -> np.ndarray:
    """3x3 matrix R with p_camera = R @ (p_vehicle - camera_position); rows are camera axes."""
    sp, cp = math.sin(mount.pitch_rad), math.cos(mount.pitch_rad)
    sy, cy = math.sin(mount.yaw_rad), math.cos(mount.yaw_rad)
    z_axis = np.array([-sy * cp, cy * cp, -sp])  # optical axis
    x_axis = np.array([cy, sy, 0.0])  # image right, horizontal
    y_axis = np.cross(z_axis, x_axis)  # image down
    return np.vstack((x_axis, y_axis, z_axis))


def _distort(xn: np.ndarray, yn: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    k1, k2, p1, p2, k3 = d
    r2 = xn * xn + yn * yn
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = xn * radial + 2.0 * p1 * xn * yn + p2 * (r2 + 2.0 * xn * xn)
    yd = yn * radial + p1 * (r2 + 2.0 * yn * yn) + 2.0 * p2 * xn * yn
    return xd, yd


def _undistort(xd: np.ndarray, yd: np.ndarray, d: np.ndarray,
               iterations: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Invert ``_distort`` by fixed-point iteration (as cv2.undistortPoints does)."""
    k1, k2, p1, p2, k3 = d
    xn, yn = xd.copy(), yd.copy()
    for _ in range(iterations):
        r2 = xn * xn + yn * yn
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dx = 2.0 * p1 * xn * yn + p2 * (r2 + 2.0 * xn * xn)
        dy = p1 * (r2 + 2.0 * yn * yn) + 2.0 * p2 * xn * yn
        xn = (xd - dx) / radial
        yn = (yd - dy) / radial
    return xn, yn


@dataclass(frozen=True)
class CameraModel:
    """A calibrated camera on the vehicle: pixel <-> vehicle-frame ground plane."""

    intrinsics: CameraIntrinsics = CameraIntrinsics()
    mounting: CameraMounting = CameraMounting()

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return self.intrinsics.width_px, self.intrinsics.height_px

    @cached_property
    def _rotation(self) -> np.ndarray:
        return rotation_vehicle_to_camera(self.mounting)

    @property
    def position(self) -> np.ndarray:
        """Camera centre in the vehicle frame (x, y, z), metres."""
        m = self.mounting
        return np.array([m.x_m, m.y_m, m.height_m])

    def scaled(self, width_px: int, height_px: int) -> CameraModel:
        """This camera with its intrinsics scaled to another image size (see scale_intrinsics)."""
        if (width_px, height_px) == self.size:
            return self
        return replace(self, intrinsics=scale_intrinsics(self.intrinsics, width_px, height_px))

    def pixel_rays(self, uv: np.ndarray) -> np.ndarray:
        """Unit ray directions (n, 3) in the vehicle frame through pixels ``uv`` (n, 2)."""
        p = np.asarray(uv, dtype=float).reshape(-1, 2)
        k = self.intrinsics
        xd = (p[:, 0] - k.cx) / k.fx
        yd = (p[:, 1] - k.cy) / k.fy
        if k.has_distortion:
            xn, yn = _undistort(xd, yd, k.distortion)
            # where the fixed-point inversion did not converge (far out, strong barrel
            # distortion) the ray is unknown: NaN, not a finite wrong one (1e-4 normalised
            # units: ~0.06 px at fx 630)
            rx, ry = _distort(xn, yn, k.distortion)
            bad = ~(np.hypot(rx - xd, ry - yd) <= 1e-4)
            xn, yn = np.where(bad, np.nan, xn), np.where(bad, np.nan, yn)
        else:
            xn, yn = xd, yd
        rays_cam = np.column_stack((xn, yn, np.ones_like(xn)))
        rays = rays_cam @ self._rotation  # R^T applied to each row
        return rays / np.linalg.norm(rays, axis=1, keepdims=True)

    def pixel_to_ground(self, uv: np.ndarray, plane_z: float = 0.0) -> np.ndarray:
        """Pixels (n, 2) -> vehicle-frame (x, y) metres on the plane z = ``plane_z`` (metres).

        Rows whose ray does not descend to the plane (at or above the horizon) are NaN.
        """
        rays = self.pixel_rays(uv)
        c = self.position
        dz = rays[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (plane_z - c[2]) / dz
        ok = (dz < -1e-9) & (t > 0.0)
        t = np.where(ok, t, np.nan)
        return np.column_stack((c[0] + t * rays[:, 0], c[1] + t * rays[:, 1]))

    def ground_to_pixel(self, xy: np.ndarray, plane_z: float | np.ndarray = 0.0) -> np.ndarray:
        """Vehicle-frame points (n, 2) at height ``plane_z`` (metres) -> pixels (n, 2).

        Points behind the camera are NaN. Pixels outside the image are returned as computed.
        """
        p = np.asarray(xy, dtype=float).reshape(-1, 2)
        z = np.broadcast_to(np.asarray(plane_z, dtype=float), (len(p),))
        pts = np.column_stack((p, z)) - self.position
        cam = pts @ self._rotation.T
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = np.where(cam[:, 2] > 1e-9, cam[:, 0] / cam[:, 2], np.nan)
            yn = np.where(cam[:, 2] > 1e-9, cam[:, 1] / cam[:, 2], np.nan)
        k = self.intrinsics
        if k.has_distortion:
            xn, yn = _distort(xn, yn, k.distortion)
        return np.column_stack((k.fx * xn + k.cx, k.fy * yn + k.cy))

    def metres_per_pixel(self, uv: np.ndarray, plane_z: float = 0.0) -> np.ndarray:
        """Ground sampling distance (n,) in metres per pixel at pixels ``uv`` (n, 2).

        The geometric mean of the ground lengths of one-pixel steps along u and v.
        """
        return self.ground_and_metres_per_pixel(uv, plane_z)[1]

    def ground_and_metres_per_pixel(self, uv: np.ndarray, plane_z: float = 0.0
                                    ) -> tuple[np.ndarray, np.ndarray]:
        """``pixel_to_ground(uv, plane_z)`` (n, 2, metres) and ``metres_per_pixel(uv,
        plane_z)`` (n,) from one batch of rays: the pixels' own ground points are the first
        rows of the ground sampling's."""
        p = np.asarray(uv, dtype=float).reshape(-1, 2)
        n = len(p)
        g = self.pixel_to_ground(np.concatenate((p, p + (1.0, 0.0), p + (0.0, 1.0))), plane_z)
        g0, gu, gv = g[:n], g[n:2 * n], g[2 * n:]
        return g0, np.sqrt(np.linalg.norm(gu - g0, axis=1) * np.linalg.norm(gv - g0, axis=1))

    def footprint(self, plane_z: float = 0.0) -> np.ndarray:
        """The image corners (4, 2) on the ground (metres): top-left, top-right, bottom-right,
        bottom-left; NaN rows where a corner looks above the horizon."""
        w, h = self.size
        corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])
        return self.pixel_to_ground(corners, plane_z)

    def field_of_view_deg(self) -> tuple[float, float]:
        """Horizontal and vertical field of view (degrees) of the undistorted pinhole."""
        k = self.intrinsics
        return (math.degrees(2.0 * math.atan(0.5 * k.width_px / k.fx)),
                math.degrees(2.0 * math.atan(0.5 * k.height_px / k.fy)))


SAMPLING_GRID_CELLS = 80
"""``GroundSamplingGrid`` has this many cells across the image width (8 px at 640 px), at any
resolution, so its build cost and its accuracy relative to the image do not depend on it."""
SAMPLING_GRID_MARGIN = 0.1
"""The grid extends this share of the image width beyond every edge (64 px at 640 px, about
the largest ball's radius there): a head cut by the border may have its centre outside."""
SAMPLING_GRID_TOLERANCE = 5e-4
"""A cell is used only where bilinear interpolation at its centre is within this (relative)
of the exact ground sampling; elsewhere (near the horizon, past the undistortion's reach)
a lookup falls back to exact rays. Lookups are then within about this everywhere (measured:
4.9e-4 for cameras pitched 21 and 30 deg, 2e-4 pitched 60 deg with lens distortion, 1e-13
straight down without), and every cell over the image is used for a camera straight down or
pitched 60 deg with lens distortion (tested). The detector's size checks have tolerances of
tens of percent."""


@dataclass(frozen=True)
class GroundSamplingGrid:
    """A camera's ground sampling (``CameraModel.metres_per_pixel`` on the plane ``plane_z``,
    metres per pixel) sampled on a grid of pixels, for the few lookups per frame of a
    detector: bilinear interpolation in plain Python costs microseconds where a batch of exact
    rays costs about 0.1 ms. ``values[j][i]``: at pixel (u0 + i step, v0 + j step);
    ``usable[j][i]``: cell (i, j) (between nodes i, i + 1 and j, j + 1) is within
    ``SAMPLING_GRID_TOLERANCE`` at its centre and all its nodes are finite. Pixels outside
    the grid or in an unusable cell are computed with exact rays (``camera``)."""

    camera: CameraModel
    plane_z: float
    u0: float
    v0: float
    step: float
    values: list[list[float]]
    usable: list[list[bool]]

    @classmethod
    def of(cls, camera: CameraModel, plane_z: float = 0.0) -> GroundSamplingGrid:
        w, h = camera.size
        step = w / SAMPLING_GRID_CELLS
        margin = math.ceil(SAMPLING_GRID_MARGIN * SAMPLING_GRID_CELLS)
        us = np.arange(-margin, math.ceil((w - 1) / step) + margin + 1) * step
        vs = np.arange(-margin, math.ceil((h - 1) / step) + margin + 1) * step
        uu, vv = np.meshgrid(us, vs)
        g = camera.metres_per_pixel(np.column_stack((uu.ravel(), vv.ravel())),
                                    plane_z).reshape(uu.shape)
        cu, cv = np.meshgrid(us[:-1] + 0.5 * step, vs[:-1] + 0.5 * step)
        exact = camera.metres_per_pixel(np.column_stack((cu.ravel(), cv.ravel())),
                                        plane_z).reshape(cu.shape)
        bilinear = 0.25 * (g[:-1, :-1] + g[:-1, 1:] + g[1:, :-1] + g[1:, 1:])
        with np.errstate(invalid="ignore", divide="ignore"):
            usable = np.abs(bilinear / exact - 1.0) <= SAMPLING_GRID_TOLERANCE  # NaN: False
        return cls(camera, plane_z, float(us[0]), float(vs[0]), float(step), g.tolist(),
                   usable.tolist())

    def at(self, uv: list[tuple[float, float]]) -> list[float]:
        """Metres per pixel at pixels ``uv`` (image px): bilinear between the nodes, or exact
        where the grid does not serve (NaN where the ray misses the plane)."""
        g, ok = self.values, self.usable
        n_i, n_j = len(ok[0]), len(ok)
        out: list[float] = []
        exact: list[int] = []
        for k, (u, v) in enumerate(uv):
            fu, fv = (u - self.u0) / self.step, (v - self.v0) / self.step
            out.append(math.nan)
            if not (math.isfinite(fu) and math.isfinite(fv)):
                continue
            i, j = math.floor(fu), math.floor(fv)
            if not (0 <= i < n_i and 0 <= j < n_j and ok[j][i]):
                exact.append(k)
                continue
            a, b = fu - i, fv - j
            top, bottom = g[j], g[j + 1]
            out[k] = ((1.0 - b) * ((1.0 - a) * top[i] + a * top[i + 1])
                      + b * ((1.0 - a) * bottom[i] + a * bottom[i + 1]))
        if exact:
            rays = self.camera.metres_per_pixel(np.array([uv[k] for k in exact], float),
                                                self.plane_z)
            for k, value in zip(exact, rays.tolist(), strict=True):
                out[k] = value
        return out


# ---------------------------------------------------------------------------- calibration input


_K_TEXT = "a 3x3 camera matrix: 9 finite numbers, row-major (px)"
_D_TEXT = ("0, 4, 5, 8, 12 or 14 finite distortion coefficients (plumb bob k1, k2, p1, p2, k3; "
           "rational-model terms must be zero)")


def _size_px(value: Any, key: str, source: str) -> int:
    """An image size in pixels: an int, or a float holding an integer (640.0)."""
    integral = isinstance(value, int) or (
        isinstance(value, float) and math.isfinite(value) and value.is_integer())
    if isinstance(value, bool) or not integral:
        raise ParamError(f"{source}: {key} = {short_repr(value)} is not an integer; expected "
                         "the image size in pixels")
    return int(value)


def _numbers(value: Any, key: str, source: str, what: str) -> np.ndarray:
    """A flat list of finite numbers (a list, a tuple or a numpy array) -> float array."""
    if isinstance(value, np.ndarray):
        value = value.reshape(-1).tolist()
    if not isinstance(value, (list, tuple)):
        raise ParamError(f"{source}: {key} = {short_repr(value)} is not a list; expected {what}")
    out = np.zeros(len(value))
    for i, v in enumerate(value):
        try:
            out[i] = finite_float(v)
        except ValueError as exc:
            raise ParamError(f"{source}: {key}[{i}] = {short_repr(v)} {exc}; expected "
                             f"{what}") from None
    return out


def _intrinsics_from_arrays(k: Any, d: Any, width: int, height: int,
                            base: CameraIntrinsics, source: str) -> CameraIntrinsics:
    kk = _numbers(k, "camera matrix K", source, _K_TEXT)
    if kk.size != 9:
        raise ParamError(f"{source}: camera matrix K must hold 9 finite numbers, got {kk.size}")
    dd = _numbers(d if d is not None else [], "distortion D", source, _D_TEXT)
    if dd.size not in (0, 4, 5, 8, 12, 14):
        raise ParamError(f"{source}: distortion D must hold 0, 4, 5, 8, 12 or 14 finite numbers "
                         f"(plumb bob / rational), got {dd.size}")
    if dd.size > 5 and np.any(dd[5:] != 0.0):
        raise ParamError(f"{source}: only the plumb-bob coefficients k1, k2, p1, p2, k3 are "
                         "supported; the rational-model terms must be zero")
    coeffs = np.zeros(5)
    coeffs[:min(5, dd.size)] = dd[:5]
    flat = {"width_px": width, "height_px": height,
            "fx": float(kk[0]), "fy": float(kk[4]), "cx": float(kk[2]), "cy": float(kk[5]),
            "k1": coeffs[0], "k2": coeffs[1], "p1": coeffs[2], "p2": coeffs[3],
            "k3": coeffs[4], "calibration_file": base.calibration_file}
    return build(CameraIntrinsics, flat, "", source)


def intrinsics_from_camera_info(info: Mapping[str, Any],
                                source: str = "camera_info") -> CameraIntrinsics:
    """Intrinsics from a sensor_msgs/CameraInfo-style mapping.

    Accepts the message fields (``width``, ``height``, ``k`` or ``K`` as 9 numbers, ``d`` or
    ``D``) and the ROS ``camera_calibration`` YAML layout (``image_width``, ``image_height``,
    ``camera_matrix: {data: [...]}``, ``distortion_coefficients: {data: [...]}``). Only the
    plumb-bob model is supported. Raises ParamError naming the missing or invalid key (a
    size that is not an integer, a number too large for a float, a matrix without ``data``).
    """
    def pick(*names: str) -> Any:
        for n in names:
            if n in info:
                v = info[n]
                if isinstance(v, Mapping):
                    if "data" not in v:
                        raise ParamError(f"{source}: {n} is a mapping without 'data'; expected "
                                         "{rows: R, cols: C, data: [...]}")
                    return v["data"]
                return v
        raise ParamError(f"{source}: missing {' or '.join(repr(n) for n in names)}")

    model = info.get("distortion_model", "plumb_bob")
    if model not in ("plumb_bob", "", None):
        raise ParamError(f"{source}: distortion_model {short_repr(model)} is not supported; "
                         "expected 'plumb_bob'")
    width = _size_px(pick("width", "image_width"), "width", source)
    height = _size_px(pick("height", "image_height"), "height", source)
    k = pick("k", "K", "camera_matrix")
    d = pick("d", "D", "distortion_coefficients") if any(
        n in info for n in ("d", "D", "distortion_coefficients")) else []
    return _intrinsics_from_arrays(k, d, width, height, CameraIntrinsics(), source)


def _cv_reason(exc: BaseException) -> str:
    """The short reason of a cv2.error (or of the SystemError the binding wraps one in)."""
    cause = exc.__cause__ or exc.__context__ or exc
    parts = [str(getattr(cause, a, "") or "") for a in ("err", "func")]
    text = max(parts, key=len) or (str(cause).strip().splitlines() or [""])[-1]
    return clip(text.strip(), 160)


def _opencv_size(fs: Any, key: str, source: str) -> int:
    """``image_width`` / ``image_height`` of an OpenCV FileStorage: an integer node."""
    node = fs.getNode(key)
    if node.empty():
        raise ParamError(f"{source}: missing {key!r} (the image size in pixels)")
    if node.isInt():
        return int(node.real())
    if node.isReal():
        return _size_px(float(node.real()), key, source)
    raise ParamError(f"{source}: {key} is not a number; expected the image size in pixels")


_OPENCV_DT = ("u", "c", "w", "s", "i", "f", "d")
"""Single-channel element types of an ``!!opencv-matrix`` ``dt``."""


def _matrix_node_problem(node: Any) -> str:
    """What is wrong with an ``!!opencv-matrix`` map ('' if nothing), checked before OpenCV
    reads it: FileNode.mat() of a matrix with ``rows`` but no ``cols`` corrupts the heap
    (OpenCV 5.1.0: ``free(): invalid pointer`` later), so every field is checked here."""
    sizes = {}
    for name in ("rows", "cols"):
        part = node.getNode(name)
        if part.empty() or not part.isInt():
            return f"'{name}' must be an integer"
        sizes[name] = int(part.real())
        if not 1 <= sizes[name] <= 64:
            return f"{name} = {sizes[name]} must be in [1, 64]"
    dt = node.getNode("dt")
    if dt.empty() or not dt.isString() or dt.string() not in _OPENCV_DT:
        return f"'dt' must be one of {', '.join(_OPENCV_DT)} (one channel)"
    data = node.getNode("data")
    if data.empty() or not data.isSeq():
        return "'data' must be a list of numbers"
    if data.size() != sizes["rows"] * sizes["cols"]:
        return f"'data' has {data.size()} numbers for {sizes['rows']}x{sizes['cols']}"
    for i in range(data.size()):
        if not (data.at(i).isInt() or data.at(i).isReal()):
            return f"data[{i}] is not a number"
    return ""


def _opencv_matrix(fs: Any, key: str, source: str, what: str) -> np.ndarray | None:
    """An ``!!opencv-matrix`` node as a float array (None if absent); ParamError otherwise."""
    import cv2

    node = fs.getNode(key)
    if node.empty():
        return None
    if not node.isMap():
        raise ParamError(f"{source}: {key} is not an !!opencv-matrix; expected {what}")
    problem = _matrix_node_problem(node)
    if problem:
        raise ParamError(f"{source}: {key} is not a valid !!opencv-matrix ({problem}); "
                         f"expected {what}")
    try:
        mat = node.mat()
    except (cv2.error, SystemError) as exc:
        raise ParamError(f"{source}: {key} is not a valid !!opencv-matrix "
                         f"({_cv_reason(exc)}); expected {what}") from None
    if mat is None:
        raise ParamError(f"{source}: {key} is not a valid !!opencv-matrix; expected {what}")
    return np.asarray(mat, dtype=float)


def intrinsics_from_opencv_yaml(path: str | Path) -> CameraIntrinsics:
    """Intrinsics from an OpenCV calibration file (``%YAML:1.0`` FileStorage, as written by
    ``calibrateCamera`` samples): ``camera_matrix`` (3x3), ``distortion_coefficients``,
    ``image_width``, ``image_height``. Raises ParamError naming the file and the key; a file
    OpenCV cannot parse (truncated, binary, a scalar) is a ParamError too."""
    import cv2  # local: keep camera_model importable for pure-geometry use

    path = Path(path)
    if not path.is_file():
        raise ParamError(f"{path}: calibration file not found")
    read_text(path, "calibration file")  # bounded size, UTF-8 (OpenCV hands back bad bytes)
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # SystemError: a parse error inside the binding
        raise ParamError(f"{path}: not a readable OpenCV FileStorage file "
                         f"({_cv_reason(exc)}); expected a "
                         "%YAML:1.0 calibration with camera_matrix, distortion_coefficients, "
                         "image_width and image_height") from None
    try:
        if not fs.isOpened():
            raise ParamError(f"{path}: cannot open as OpenCV FileStorage")
        if not fs.root().isMap():
            raise ParamError(f"{path}: expected a mapping with camera_matrix, "
                             "distortion_coefficients, image_width and image_height")
        k = _opencv_matrix(fs, "camera_matrix", str(path), "a 3x3 matrix (px)")
        if k is None:
            raise ParamError(f"{path}: missing 'camera_matrix' (a 3x3 opencv-matrix)")
        if k.shape != (3, 3):
            raise ParamError(f"{path}: camera_matrix is {'x'.join(map(str, k.shape))}; "
                             "expected a 3x3 matrix (px)")
        d = _opencv_matrix(fs, "distortion_coefficients", str(path),
                           "a 1xN or Nx1 matrix of " + _D_TEXT)
        if d is not None and d.ndim == 2 and min(d.shape) != 1:
            raise ParamError(f"{path}: distortion_coefficients is "
                             f"{'x'.join(map(str, d.shape))}; expected 1xN or Nx1")
        w = _opencv_size(fs, "image_width", str(path))
        h = _opencv_size(fs, "image_height", str(path))
        return _intrinsics_from_arrays(k.reshape(-1), [] if d is None else d.reshape(-1),
                                       w, h, CameraIntrinsics(), str(path))
    finally:
        fs.release()


def load_calibration(path: str | Path) -> CameraIntrinsics:
    """Intrinsics from either an OpenCV ``%YAML:1.0`` file or a ROS camera_info YAML.
    Raises ParamError naming the file and what was expected."""
    path = Path(path)
    text = read_text(path, "calibration file")
    if text.lstrip().startswith("%YAML"):
        return intrinsics_from_opencv_yaml(path)
    doc = parse_yaml(text, str(path))
    if not isinstance(doc, Mapping):
        raise ParamError(f"{path}: expected a camera_info mapping (width, height, k, d or "
                         "image_width, image_height, camera_matrix, distortion_coefficients)")
    return intrinsics_from_camera_info(doc, str(path))


# ------------------------------------------------------------------------------- params file

CAMERA_GROUPS: dict[str, type] = {"intrinsics": CameraIntrinsics, "mounting": CameraMounting}


def camera_model_from_flat(flat: Mapping[str, Any], source: str = "",
                           base_dir: str | Path | None = None) -> CameraModel:
    """A CameraModel from flat dotted parameters (``intrinsics.fx``, ``mounting.height_m``...).

    Keys outside the ``intrinsics`` and ``mounting`` groups are ignored (other groups, such
    as ``detector``, live in the same file). A set ``intrinsics.calibration_file`` replaces the
    intrinsics, resolved relative to ``base_dir``. Raises ParamError naming key and range.
    """
    intr = build(CameraIntrinsics, flat, "intrinsics", source)
    mount = build(CameraMounting, flat, "mounting", source)
    if intr.calibration_file:
        cal = Path(intr.calibration_file)
        if not cal.is_absolute() and base_dir is not None:
            cal = Path(base_dir) / cal
        intr = replace(load_calibration(cal), calibration_file=intr.calibration_file)
    return CameraModel(intr, mount)


def load_camera_model(path: str | Path, node_name: str = NODE_NAME,
                      known_groups: Mapping[str, type] | None = None) -> CameraModel:
    """Read ``config/camera.yaml`` (a ROS 2 params file) and return its CameraModel.

    ``known_groups`` (prefix -> dataclass) lists every group allowed in the file, to refuse
    unknown keys; by default only the camera groups are checked and other groups pass.
    """
    flat = load_params_file(path, node_name)
    if known_groups is not None:
        check_known(flat, known_groups, str(path))
    return camera_model_from_flat(flat, str(path), Path(path).parent)


ASPECT_TOLERANCE = 0.02
"""Relative aspect-ratio difference up to which an image is taken as the calibrated sensor,
binned or resized (intrinsics scaled); beyond it, a crop: refused."""


def camera_for(base: CameraModel, width: int, height: int) -> tuple[CameraModel | None, str]:
    """The camera model for an image of ``width`` x ``height`` px, and a note (or an error
    message when the aspect ratio differs from the calibration's)."""
    bw, bh = base.size
    if (width, height) == (bw, bh):
        return base, ""
    ratio = (width / height) / (bw / bh)
    if abs(ratio - 1.0) > ASPECT_TOLERANCE:
        return None, (f"image is {width}x{height} px (aspect {width / height:.3f}) but the "
                      f"calibration is {bw}x{bh} (aspect {bw / bh:.3f}); cannot tell where a "
                      "crop sits on the sensor, so ground positions would be wrong: pass "
                      "a calibration for this image size")
    return base.scaled(width, height), f"intrinsics scaled from {bw}x{bh}"
