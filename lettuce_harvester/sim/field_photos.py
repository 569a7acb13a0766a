"""Labelled photo sets of one scene type, rendered, for ``detect-fit`` tests and benchmarks.

``BABY_COS`` is a variety the detector's defaults were not made for: small heads (9-13 cm
across instead of 15-30 cm) with a darker, more saturated heart, planted in three rows 0.28 m
apart with 0.22 m between plants, under everyday exposure (0.8-1.2). The defaults find about
45 % of its heads (their head-ball size check expects larger balls).

``photo_set`` renders frames along the rows and labels every head whose centre lies in the
image (pixel centre, and the head diameter in pixels when asked), as a grower would click
them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..control.geometry import Pose
from .camera_render import RenderConditions, SceneRenderer, Variety
from .field import Field

BABY_COS = Variety(head_diameter_m=(0.09, 0.13), ball_rgb=((105, 160, 60), (140, 185, 80)))
"""Small heads with a darker, more saturated heart than the built-in styles."""


@dataclass(frozen=True)
class LabelledPhoto:
    """A rendered photo (BGR uint8), its file name, and labelled heads: (n, 3) u, v (px) and
    head diameter (px)."""

    name: str
    image: np.ndarray
    heads: np.ndarray


def baby_cos_renderer(seed: int = 1, variety: Variety = BABY_COS) -> SceneRenderer:
    """The three-row baby-cos field (40 plants per row), rendered with ``variety``."""
    rng = np.random.default_rng(seed)
    pts = []
    for x in (-0.28, 0.0, 0.28):
        ys = 0.6 + 0.22 * np.arange(40) + rng.normal(0.0, 0.01, 40)
        pts += [(x + rng.normal(0.0, 0.015), float(y)) for y in ys]
    return SceneRenderer(Field(lettuce=np.array(pts)), seed=seed, style="young",
                         variety=variety)


def photo_set(renderer: SceneRenderer, frames: range | list[int], seed: int = 5,
              spacing_m: float = 0.25) -> list[LabelledPhoto]:
    """Photos at ``frames`` x ``spacing_m`` along the rows (exposure 0.8-1.2, noise 3,
    seeded), each labelled with the heads whose centre is in the image."""
    rng = np.random.default_rng(seed)
    out = []
    w, h = renderer.camera.size
    for k in frames:
        cond = RenderConditions(illumination=float(rng.uniform(0.8, 1.2)), noise_sigma=3.0)
        f = renderer.render(Pose(0.0, spacing_m * k, 0.0), cond, k)
        t = f.truth
        px = t.heads_px
        inside = (px[:, 0] >= 0) & (px[:, 0] <= w - 1) & (px[:, 1] >= 0) & (px[:, 1] <= h - 1)
        gsd = renderer.camera.metres_per_pixel(px[inside], renderer.head_height_m)
        diam = 2.0 * t.head_radius_m[inside] / gsd
        out.append(LabelledPhoto(f"photo{k:03d}.png", f.image,
                                 np.column_stack((px[inside], diam))))
    return out
