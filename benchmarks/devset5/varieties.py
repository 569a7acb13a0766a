"""Lettuce varieties: leaf and ball colours (linear RGB reflectance), leaf shapes, ball shapes.

Each variety is a set of ranges that ``plants.py`` samples per plant; the leaf outline
parameters are in leaf-relative units (fractions of the leaf length or width).
"""

from __future__ import annotations

from dataclasses import dataclass

RGB = tuple[float, float, float]


@dataclass(frozen=True)
class Variety:
    """How one lettuce type looks (colours linear RGB reflectance 0-1, sizes metres)."""

    name: str
    leaf_base: RGB          # outer leaf colour near the stem
    leaf_tip: RGB           # outer leaf colour at the tip and margin
    tip_tint: RGB           # margin tint (red / bronze for red types; = leaf_tip otherwise)
    tint_strength: float    # 0-1 how far the margin goes to ``tip_tint``
    heart: RGB              # ball colour at the top (the heart)
    ball_rim: RGB           # ball colour near its rim
    vein_strength: float    # 0-1 how much lighter the veins are
    gloss: float            # specular albedo
    pucker: float           # blistering amplitude of the leaf blade, m
    frill: float            # margin frill amplitude, fraction of the half width
    frill_freq: float       # frills per leaf length
    lobes: float            # lobe depth, fraction of the half width (oak leaf)
    n_lobes: float          # lobes per side
    leaf_width: tuple[float, float]    # leaf max width / length
    ball_aspect: tuple[float, float]   # ball long / short axis
    ball_height: tuple[float, float]   # ball top height / ball radius
    plant_ratio: tuple[float, float]   # plant diameter / ball diameter
    shells: tuple[int, int]            # wrapper leaves drawn on the ball
    shell_lip: float                   # height of a wrapper leaf's edge step, m
    tight: float                       # 1 = tight wrapped ball, 0 = loose heart of leaves
    tip_height: tuple[float, float]    # outer leaf tip height, m


VARIETIES: dict[str, Variety] = {
    "iceberg": Variety(
        "iceberg", leaf_base=(0.10, 0.24, 0.07), leaf_tip=(0.05, 0.15, 0.035),
        tip_tint=(0.05, 0.15, 0.035), tint_strength=0.0, heart=(0.42, 0.50, 0.22),
        ball_rim=(0.16, 0.32, 0.09), vein_strength=0.35, gloss=0.05, pucker=0.0009,
        frill=0.04, frill_freq=9.0, lobes=0.0, n_lobes=0.0, leaf_width=(0.8, 1.0),
        ball_aspect=(1.0, 1.12), ball_height=(1.05, 1.35), plant_ratio=(1.6, 2.3),
        shells=(4, 7), shell_lip=0.0035, tight=1.0, tip_height=(0.015, 0.05)),
    "butterhead": Variety(
        "butterhead", leaf_base=(0.16, 0.32, 0.08), leaf_tip=(0.09, 0.24, 0.05),
        tip_tint=(0.09, 0.24, 0.05), tint_strength=0.0, heart=(0.38, 0.46, 0.12),
        ball_rim=(0.20, 0.36, 0.08), vein_strength=0.2, gloss=0.025, pucker=0.0018,
        frill=0.03, frill_freq=5.0, lobes=0.0, n_lobes=0.0, leaf_width=(0.85, 1.05),
        ball_aspect=(1.0, 1.15), ball_height=(0.8, 1.1), plant_ratio=(1.8, 2.5),
        shells=(5, 8), shell_lip=0.004, tight=0.6, tip_height=(0.02, 0.06)),
    "romaine": Variety(
        "romaine", leaf_base=(0.07, 0.19, 0.05), leaf_tip=(0.035, 0.12, 0.03),
        tip_tint=(0.035, 0.12, 0.03), tint_strength=0.0, heart=(0.22, 0.36, 0.09),
        ball_rim=(0.07, 0.19, 0.05), vein_strength=0.45, gloss=0.04, pucker=0.0015,
        frill=0.05, frill_freq=7.0, lobes=0.0, n_lobes=0.0, leaf_width=(0.45, 0.6),
        ball_aspect=(1.7, 2.3), ball_height=(1.6, 2.2), plant_ratio=(1.5, 2.0),
        shells=(5, 8), shell_lip=0.005, tight=0.9, tip_height=(0.05, 0.12)),
    "batavia": Variety(
        "batavia", leaf_base=(0.11, 0.27, 0.06), leaf_tip=(0.06, 0.18, 0.04),
        tip_tint=(0.06, 0.18, 0.04), tint_strength=0.0, heart=(0.26, 0.40, 0.10),
        ball_rim=(0.12, 0.28, 0.07), vein_strength=0.35, gloss=0.035, pucker=0.0018,
        frill=0.16, frill_freq=22.0, lobes=0.05, n_lobes=3.0, leaf_width=(0.75, 0.95),
        ball_aspect=(1.0, 1.15), ball_height=(0.9, 1.2), plant_ratio=(1.7, 2.4),
        shells=(4, 7), shell_lip=0.004, tight=0.75, tip_height=(0.02, 0.06)),
    "oakleaf": Variety(
        "oakleaf", leaf_base=(0.12, 0.29, 0.06), leaf_tip=(0.07, 0.21, 0.04),
        tip_tint=(0.07, 0.21, 0.04), tint_strength=0.0, heart=(0.25, 0.40, 0.09),
        ball_rim=(0.12, 0.29, 0.06), vein_strength=0.25, gloss=0.02, pucker=0.0012,
        frill=0.03, frill_freq=6.0, lobes=0.55, n_lobes=4.0, leaf_width=(0.55, 0.75),
        ball_aspect=(1.0, 1.2), ball_height=(0.9, 1.3), plant_ratio=(2.0, 2.5),
        shells=(0, 0), shell_lip=0.0, tight=0.0, tip_height=(0.03, 0.07)),
    "red": Variety(
        "red", leaf_base=(0.10, 0.20, 0.05), leaf_tip=(0.08, 0.09, 0.04),
        tip_tint=(0.16, 0.035, 0.035), tint_strength=0.75, heart=(0.24, 0.32, 0.09),
        ball_rim=(0.13, 0.12, 0.05), vein_strength=0.3, gloss=0.03, pucker=0.0018,
        frill=0.14, frill_freq=18.0, lobes=0.05, n_lobes=3.0, leaf_width=(0.75, 0.95),
        ball_aspect=(1.0, 1.15), ball_height=(0.85, 1.15), plant_ratio=(1.7, 2.4),
        shells=(4, 6), shell_lip=0.004, tight=0.7, tip_height=(0.02, 0.06)),
}
"""The six varieties by name."""

PALE_HEARTS: tuple[RGB, ...] = (
    (0.62, 0.62, 0.42),   # cream
    (0.58, 0.56, 0.16),   # yellow
    (0.40, 0.55, 0.22),   # pale green
    (0.75, 0.77, 0.66),   # blanched, almost white
    (0.50, 0.58, 0.30),   # pale yellow-green
)
"""Heart colours of the pale-centre condition (linear RGB)."""
