"""camera_node's core: image in, head centres (vehicle frame, metres) out; no rclpy.

``CameraCore`` runs ``LettuceDetector`` on each frame. Tracking is *not* done here: the
``HeadTracker`` runs inside the controller, which has the odometry needed to move each
frame's heads into the field frame. Times are seconds on the node's clock.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..params import build
from . import diagnostics as diag
from .node_params import (
    CameraNodeParams,
)


@dataclass(frozen=True)
class CameraNodeConfig:
    """Everything camera_node is configured with."""

    camera: Any  # perception.camera_model.CameraModel
    detector: Any  # perception.detector.DetectorParams
    node: CameraNodeParams


def camera_groups() -> dict[str, type]:
    """camera_node's parameter groups: config/camera.yaml's plus ``node``."""
    from ..perception.detector import CONFIG_GROUPS

    return {**CONFIG_GROUPS, "node": CameraNodeParams}


def camera_config_from_flat(flat: dict[str, Any]) -> CameraNodeConfig:
    """Validate camera_node's flat parameters (ParamError names key and range)."""
    from ..params import config_dir
    from ..perception.camera_model import camera_model_from_flat
    from ..perception.detector import detector_params_from_flat

    camera = camera_model_from_flat(flat, "camera_node", config_dir())
    detector = detector_params_from_flat(flat, "camera_node")
    return CameraNodeConfig(camera, detector, build(CameraNodeParams, flat, "node"))


@dataclass
class CameraFrame:
    """One processed frame: heads (vehicle frame, metres), or ``error`` when refused."""

    stamp_s: float
    points: np.ndarray  # (n, 2) core vehicle frame
    heads: list[Any]  # perception.detector.Head
    error: str | None
    total_ms: float


class CameraCore:
    """Image in, head centres out; keeps one detector per image size (scaled intrinsics)."""

    def __init__(self, config: CameraNodeConfig) -> None:
        self.config = config
        self._detectors: dict[tuple[int, int], Any] = {}
        self.counters: dict[str, int] = {"frames": 0, "heads": 0, "last_heads": 0,
                                         "rejected": 0, "mono_frames": 0, "resized_models": 0}
        self.rejected: dict[str, int] = {}
        self.times = diag.TimeWindow()
        self._last_problems = 0

    def set_config(self, config: CameraNodeConfig) -> None:
        """New parameters: detectors are rebuilt lazily on the next frame."""
        self.config = config
        self._detectors.clear()

    def set_camera_info(self, info: dict[str, Any]) -> None:
        """Replace the intrinsics by a camera_info's (mounting kept). Raises ParamError."""
        from ..perception.camera_model import intrinsics_from_camera_info

        intr = intrinsics_from_camera_info(info, "camera/camera_info")
        if intr == self.config.camera.intrinsics:
            return
        cam = dataclasses.replace(self.config.camera, intrinsics=intr)
        self.set_config(dataclasses.replace(self.config, camera=cam))

    def reject(self, reason: str) -> None:
        """Count a frame refused before detection (conversion error)."""
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        self.counters["rejected"] += 1

    def _detector(self, width: int, height: int) -> Any:
        """The detector for ``width`` x ``height`` frames, or the reason they are refused:
        the calibration's own size, or the same aspect ratio (binned or resized: intrinsics
        scaled, counted), as the ``detect`` command; a crop (another aspect ratio) is refused,
        since where it sits on the sensor is unknown and every ground position would be
        wrong (a 640x360 crop of 640x480 moved a head 64 mm)."""
        from ..perception.camera_model import camera_for
        from ..perception.detector import LettuceDetector

        key = (width, height)
        det = self._detectors.get(key)
        if det is None:
            cam, note = camera_for(self.config.camera, width, height)
            if cam is None:
                return note
            if key != self.config.camera.size:
                self.counters["resized_models"] += 1
            det = LettuceDetector(self.config.detector, cam)
            self._detectors[key] = det
        return det

    @property
    def bad_input_counts(self) -> dict[str, int]:
        """Frames the detectors refused, per reason (encoding, black, saturated ...)."""
        out: dict[str, int] = {}
        for det in self._detectors.values():
            for k, v in det.bad_input_counts.items():
                out[k] = out.get(k, 0) + v
        return out

    def process(self, image: np.ndarray, encoding: str, stamp_s: float) -> CameraFrame:
        """Detect heads in one frame (``encoding`` one of conversions.IMAGE_ENCODINGS)."""
        self.counters["frames"] += 1
        if not isinstance(image, np.ndarray) or image.ndim not in (2, 3) or not image.size:
            self.reject("bad_image")  # never from image_to_array; refused, never raised
            return CameraFrame(stamp_s, np.zeros((0, 2)), [], "bad_image", 0.0)
        if encoding == "mono8":  # no colour: the ExG segmentation will find no vegetation
            self.counters["mono_frames"] += 1
        image, encoding = as_bgr8(image, encoding), "bgr8"
        h, w = image.shape[:2]
        det = self._detector(w, h)
        if isinstance(det, str):  # a frame that does not match the calibration
            self.reject("size_mismatch")
            return CameraFrame(stamp_s, np.zeros((0, 2)), [], det, 0.0)
        result = det.detect(image, encoding)
        pts = np.array([[hd.x, hd.y] for hd in result.heads], dtype=float).reshape(-1, 2)
        self.counters["heads"] += len(pts)
        self.counters["last_heads"] = len(pts)
        total = float(result.times_ms.get("total", 0.0))
        self.times.add(total)
        return CameraFrame(stamp_s, pts, list(result.heads), result.error, total)

    def diagnostics(self, node_name: str) -> diag.DiagStatus:
        bad = self.bad_input_counts
        problems = sum(bad.values()) + self.counters["rejected"]
        counters = dict(self.counters)
        counters["recent_refused"] = problems - self._last_problems
        self._last_problems = problems
        merged = dict(bad)
        for k, v in self.rejected.items():
            merged[k] = merged.get(k, 0) + v
        return diag.camera_status(node_name, counters, merged, self.times.summary("detect"))


_TO_BGR = {"rgb8": "COLOR_RGB2BGR", "bgra8": "COLOR_BGRA2BGR", "rgba8": "COLOR_RGBA2BGR",
           "mono8": "COLOR_GRAY2BGR"}


def as_bgr8(image: np.ndarray, encoding: str) -> np.ndarray:
    """Any accepted encoding -> contiguous BGR uint8 with OpenCV (about 15x faster than a
    numpy channel flip plus copy for 640x480 rgb8)."""
    import cv2

    if encoding == "bgr8":
        return image
    code = _TO_BGR.get(encoding)
    if code is None:
        from .conversions import ConversionError

        raise ConversionError("encoding", f"image encoding {encoding!r} is not supported")
    return cv2.cvtColor(image, getattr(cv2, code))


def debug_overlay(image_bgr: np.ndarray, heads: list[Any]) -> np.ndarray:
    """A copy of the frame with each detected head's centre and ball circle drawn (BGR)."""
    import cv2

    out = np.ascontiguousarray(image_bgr).copy()
    hh, ww = out.shape[:2]
    for hd in heads:
        c = (round(hd.u), round(hd.v))
        if np.isfinite(hd.radius_px) and hd.radius_px > 0:
            cv2.circle(out, c, max(3, round(hd.radius_px)), (255, 0, 255), 1, cv2.LINE_AA)
        # a cut ball's centre may lie outside the image: marker and text kept inside it
        inside = (min(ww - 1, max(0, c[0])), min(hh - 1, max(0, c[1])))
        cv2.drawMarker(out, inside, (0, 0, 255), cv2.MARKER_CROSS, 20, 2)
        cv2.putText(out, f"{hd.confidence:.2f}",
                    (min(max(0, inside[0] + 8), max(0, ww - 40)), max(14, inside[1] - 8)),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 255), 1)
    return out


