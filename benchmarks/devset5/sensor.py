"""The camera after the lens: auto exposure (with a condition's error), white balance error,
vignetting, optical and motion blur, shot and read noise, sRGB tone curve, 8 bit, JPEG."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Sensor:
    """Camera effects of one frame."""

    exposure: float                 # multiplier on the auto exposure (1 = metered)
    wb: tuple[float, float, float]  # RGB gains (white balance error)
    vignette: float                 # relative fall-off at the corners
    blur_px: float                  # optical blur sigma, px
    motion_px: float                # motion blur length along the image v axis, px
    shot: float                     # shot noise variance per unit signal
    read: float                     # read noise std
    jpeg: int                       # JPEG quality
    saturation: float               # colour processing saturation gain


def random_sensor(rng: np.random.Generator, exposure: float = 1.0) -> Sensor:
    """Typical field camera settings, with ``exposure`` times the metered exposure."""
    wb = np.exp(rng.normal(0.0, 0.05, 3))
    wb = wb / wb[1]
    gain = 1.0 / max(exposure, 0.2) if exposure < 1.0 else 1.0
    return Sensor(exposure, (float(wb[0]), float(wb[1]), float(wb[2])),
                  float(rng.uniform(0.1, 0.35)), float(rng.uniform(0.45, 1.0)),
                  float(rng.choice([0.0, 0.0, rng.uniform(1.5, 4.0)])),
                  float(rng.uniform(0.0008, 0.003)) * gain,
                  float(rng.uniform(0.002, 0.006)) * gain, int(rng.integers(60, 96)),
                  float(rng.uniform(0.85, 1.05)))


def _srgb(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def develop(rng: np.random.Generator, radiance: np.ndarray, s: Sensor) -> np.ndarray:
    """Linear RGB radiance (h, w, 3) -> BGR uint8 image as the camera would save it."""
    h, w, _ = radiance.shape
    lum = radiance @ np.array([0.2126, 0.7152, 0.0722], np.float32)
    meter = float(np.mean(lum) * 0.6 + np.median(lum) * 0.4)
    x = radiance * (0.16 / max(meter, 1e-6) * s.exposure)
    x = x * np.asarray(s.wb, np.float32)[None, None, :]
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
    x = x * (1.0 - s.vignette * r2 * (0.6 + 0.4 * r2))[..., None]
    x = cv2.GaussianBlur(x.astype(np.float32), (0, 0), s.blur_px)
    if s.motion_px > 0:
        n = round(s.motion_px) * 2 + 1
        k = np.zeros((n, n), np.float32)
        k[:, n // 2] = 1.0 / n
        x = cv2.filter2D(x, -1, k)
    sd = np.sqrt(np.clip(x, 0.0, None) * s.shot + s.read ** 2)
    x = x + sd * rng.standard_normal(x.shape).astype(np.float32)
    grey = x.mean(axis=2, keepdims=True)
    x = grey + (x - grey) * s.saturation
    out = _srgb(x)
    out = out + 0.08 * (out - 0.5) * (1 - np.abs(2 * out - 1))  # a little S-curve contrast
    img = np.clip(out * 255.0 + 0.5, 0, 255).astype(np.uint8)[..., ::-1]
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(img), [cv2.IMWRITE_JPEG_QUALITY, s.jpeg])
    assert ok
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)
