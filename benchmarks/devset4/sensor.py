"""The camera pipeline: exposure, vignetting, lens blur, Bayer sampling with shot and read
noise, demosaicing, white balance, colour matrix, tone curve, sharpening, JPEG."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class SensorSettings:
    """Per-frame camera settings.

    ``ev`` exposure offset from auto-exposure (stops); ``wb_error`` multiplies the white
    balance gains (R, G, B); ``noise`` scales shot / read noise; ``jpeg`` quality (0 = none);
    ``blur_px`` lens blur sigma; ``vignette`` corner fall-off (0-1); ``saturation`` colour
    matrix strength; ``sharpen`` unsharp-mask amount.
    """

    ev: float = 0.0
    wb_error: tuple[float, float, float] = (1.0, 1.0, 1.0)
    noise: float = 1.0
    jpeg: int = 88
    blur_px: float = 0.6
    vignette: float = 0.25
    saturation: float = 1.25
    sharpen: float = 0.5


def _tone(x: np.ndarray) -> np.ndarray:
    """Filmic-ish tone curve (linear 0..~2 -> display 0..1) then sRGB-like gamma."""
    x = np.clip(x, 0.0, None)
    y = x * (1.0 + x / 4.0) / (1.0 + x)  # soft shoulder, white at about 2
    y = np.clip(y, 0.0, 1.0)
    return np.where(y <= 0.0031308, 12.92 * y, 1.055 * np.power(y, 1 / 2.4) - 0.055)


def develop(rad: np.ndarray, settings: SensorSettings, rng: np.random.Generator,
            illuminant: np.ndarray | None = None) -> np.ndarray:
    """Linear scene radiance (H, W, 3) RGB -> BGR uint8 camera image; the white balance
    neutralises ``illuminant`` (RGB, the light on a flat white card), then errs by
    ``settings.wb_error``."""
    h, w, _ = rad.shape
    luma = rad @ np.array([0.25, 0.6, 0.15], np.float32)
    gain = min(0.20 / max(float(np.mean(luma)), 1e-4),
               0.75 / max(float(np.percentile(luma[::4, ::4], 98)), 1e-4)) * 2.0 ** settings.ev
    img = rad * np.float32(gain)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - w / 2) ** 2 + (yy - h / 2) ** 2) / ((w / 2) ** 2 + (h / 2) ** 2)
    img *= (1.0 - settings.vignette * r2 ** 1.5)[..., None]
    img = cv2.GaussianBlur(img, (0, 0), settings.blur_px)
    # Bayer RGGB sampling at the sensor, full well = 1.0
    bayer = np.empty((h, w), np.float32)
    bayer[0::2, 0::2] = img[0::2, 0::2, 0] * 0.55
    bayer[0::2, 1::2] = img[0::2, 1::2, 1]
    bayer[1::2, 0::2] = img[1::2, 0::2, 1]
    bayer[1::2, 1::2] = img[1::2, 1::2, 2] * 0.7
    sig = np.clip(bayer, 0, None)
    bayer = bayer + settings.noise * (np.sqrt(sig * 0.0004) *
                                      rng.standard_normal((h, w)).astype(np.float32)
                                      + 0.003 * rng.standard_normal((h, w)).astype(np.float32))
    raw = np.clip(bayer * 4095 + 64, 0, 4095).astype(np.uint16)
    rgb = cv2.cvtColor(raw, cv2.COLOR_BayerBG2RGB).astype(np.float32)  # OpenCV: R at (0, 0)
    rgb = (rgb - 64) / 4095.0
    ill = np.ones(3, np.float32) if illuminant is None else np.asarray(illuminant, np.float32)
    wb = np.array([1 / 0.55, 1.0, 1 / 0.7], np.float32) * np.array(settings.wb_error,
                                                                   np.float32) * ill[1] / ill
    rgb = np.minimum(rgb * wb, 1.0)  # clipped photosites go white, not magenta
    m = settings.saturation
    lum = rgb.mean(axis=2, keepdims=True)
    rgb = lum + (rgb - lum) * m
    out = _tone(rgb * 1.6).astype(np.float32)
    if settings.sharpen > 0:
        bl = cv2.GaussianBlur(out, (0, 0), 1.2)
        out = out + settings.sharpen * (out - bl)
    bgr = np.clip(out[..., ::-1] * 255.0 + 0.5, 0, 255).astype(np.uint8)
    if settings.jpeg:
        ok, enc = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(settings.jpeg)])
        if ok:
            bgr = cv2.imdecode(enc, cv2.IMREAD_COLOR)
    return np.ascontiguousarray(bgr)
