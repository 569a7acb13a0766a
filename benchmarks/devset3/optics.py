"""The camera from scene radiance to a JPEG-decoded BGR frame.

Order: auto exposure (metered on the frame, then the condition's exposure error), motion
blur along the driving direction, lens blur, lateral chromatic aberration, vignetting, an
RGGB Bayer sensor with shot and read noise and clipping at full well, demosaicing,
white balance (estimated with an error, drifting across the rows as the auto white balance
settles), a colour matrix, a filmic tone curve with sRGB gamma, sharpening and JPEG.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

REFERENCE_RADIANCE = 0.1
"""Metered radiance of a typical frame (sunlit loam and leaves, the renderer's units)."""


@dataclass
class Pipeline:
    """Camera settings for one frame."""

    exposure: float = 1.0  # multiplier on the auto exposure (1 = metered)
    ae_target: float = 0.16  # metered mean linear level (1.0 = clipping)
    motion_px: float = 0.0  # blur length along image v, px
    motion_lateral_px: float = 0.0  # blur length along image u, px
    psf_sigma: float = 0.6  # lens blur, px
    ca: float = 0.0008  # lateral chromatic aberration: R scale 1 + ca, B 1 - ca
    vignette: float = 0.2  # relative fall-off at the corners
    full_well: float = 9000.0  # electrons at clipping
    read_noise: float = 4.0  # electrons rms
    wb_error: tuple[float, float] = (1.0, 1.0)  # residual R, B gain errors
    wb_drift: float = 0.0  # R/B gain change from the top to the bottom row (relative)
    wb_strength: float = 0.8  # how much of the illuminant's colour the white balance removes
    saturation: float = 1.15
    sharpen: float = 0.5
    jpeg_quality: int = 88
    flicker: float = 0.0  # amplitude of a row-wise exposure ripple (rolling shutter)


def _motion_kernel(length_v: float, length_u: float) -> np.ndarray:
    """A normalised line kernel of the given extent along v and u (px)."""
    n = int(np.ceil(max(abs(length_v), abs(length_u)))) | 1
    n = max(n, 3)
    k = np.zeros((n + 2, n + 2), np.float32)
    c = (n + 1) / 2
    for i in range(8 * n):
        f = i / (8 * n - 1) - 0.5
        k_u = c + f * length_u
        k_v = c + f * length_v
        x0, y0 = int(np.floor(k_u)), int(np.floor(k_v))
        ax, ay = k_u - x0, k_v - y0
        k[y0, x0] += (1 - ax) * (1 - ay)
        k[y0, x0 + 1] += ax * (1 - ay)
        k[y0 + 1, x0] += (1 - ax) * ay
        k[y0 + 1, x0 + 1] += ax * ay
    return k / k.sum()


def develop(radiance_rgb: np.ndarray, p: Pipeline, illum_rgb: np.ndarray,
            rng: np.random.Generator) -> np.ndarray:
    """BGR uint8 frame from linear scene radiance (H, W, 3, RGB, arbitrary units).
    ``illum_rgb``: the colour of the scene illuminant the white balance aims for."""
    img = radiance_rgb.astype(np.float32)
    hgt, wid = img.shape[:2]
    lum = img @ np.float32([0.25, 0.6, 0.15])
    yy, xx = np.mgrid[0:hgt, 0:wid].astype(np.float32)
    rx = (xx - (wid - 1) / 2) / ((wid - 1) / 2)
    ry = (yy - (hgt - 1) / 2) / ((hgt - 1) / 2)
    weight = np.exp(-(rx * rx + ry * ry) / 0.8)
    meter = float(np.sum(lum * weight) / np.sum(weight))
    # the auto exposure corrects three quarters of the deviation from a typical scene (dark
    # soil stays darker than sand)
    gain = p.ae_target / (max(meter, 1e-6) ** 0.75 * REFERENCE_RADIANCE ** 0.25)
    img *= np.float32(gain * p.exposure)
    if p.flicker:
        img *= (1.0 + p.flicker * np.sin(yy / hgt * 2 * np.pi * 1.3 + rng.uniform(0, 6)))[
            ..., None]
    if p.motion_px > 0.5 or p.motion_lateral_px > 0.5:
        img = cv2.filter2D(img, -1, _motion_kernel(p.motion_px, p.motion_lateral_px),
                           borderType=cv2.BORDER_REFLECT)
    img = cv2.GaussianBlur(img, (0, 0), p.psf_sigma)
    if p.ca:
        cx, cy = (wid - 1) / 2, (hgt - 1) / 2
        for ch, sc in ((0, 1 + p.ca), (2, 1 - p.ca)):
            m = np.float32([[sc, 0, cx * (1 - sc)], [0, sc, cy * (1 - sc)]])
            img[..., ch] = cv2.warpAffine(img[..., ch], m, (wid, hgt), flags=cv2.INTER_LINEAR,
                                          borderMode=cv2.BORDER_REFLECT)
    r2 = (rx * rx * (wid / hgt) ** 2 + ry * ry) / (1 + (wid / hgt) ** 2)
    img *= (1.0 - p.vignette * r2 * (0.6 + 0.4 * r2))[..., None]
    # Bayer RGGB sensor: R at (even, even), B at (odd, odd)
    raw = np.empty((hgt, wid), np.float32)
    raw[0::2, 0::2] = img[0::2, 0::2, 0]
    raw[0::2, 1::2] = img[0::2, 1::2, 1]
    raw[1::2, 0::2] = img[1::2, 0::2, 1]
    raw[1::2, 1::2] = img[1::2, 1::2, 2]
    e = np.clip(raw, 0, None) * p.full_well
    e = e + rng.standard_normal(e.shape).astype(np.float32) * np.sqrt(e + p.read_noise ** 2)
    e += rng.normal(0, p.read_noise * 0.3, (hgt, 1)).astype(np.float32)  # row noise
    raw16 = np.clip(e / p.full_well * 4095.0 + 64.0, 0, 4095).astype(np.uint16)
    bgr = cv2.demosaicing(raw16, cv2.COLOR_BayerBG2BGR).astype(np.float32)  # RGGB is "BG"
    bgr = np.clip((bgr - 64.0) / (4095.0 - 64.0), 0, None)
    # white balance on the illuminant, with an error and a drift across the rows
    ill = np.asarray(illum_rgb, np.float32)
    gains = (ill[1] / np.maximum(ill, 1e-6)) ** p.wb_strength
    drift = 1.0 + p.wb_drift * (yy[:, :1] / hgt - 0.5)
    gb = gains[2] * p.wb_error[1] / drift
    gr = gains[0] * p.wb_error[0] * drift
    bgr[..., 0] *= gb
    bgr[..., 2] *= gr
    grey = bgr.mean(axis=2, keepdims=True)
    bgr = grey + (bgr - grey) * p.saturation
    x = np.clip(bgr, 0, None)
    knee = 0.8  # linear up to the knee, then a short shoulder into clipping
    over = np.clip(x - knee, 0, None)
    x = np.where(x > knee, knee + (1 - knee) * (1 - np.exp(-over / (1 - knee))), x)
    x = np.clip(x, 0, 1)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    out = srgb * 255.0
    if p.sharpen:
        blur = cv2.GaussianBlur(out, (0, 0), 1.0)
        out = out + p.sharpen * (out - blur)
    out8 = np.clip(out + 0.5, 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", out8, [cv2.IMWRITE_JPEG_QUALITY, int(p.jpeg_quality)])
    if not ok:
        return out8
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)
