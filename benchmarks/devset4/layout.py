"""Per-condition scene layout: camera pose, light, ground, where the lettuce and the clutter
go. All choices come from the frame's random generator, so a (condition, seed) pair is one
fixed scene."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lettuce_harvester.perception.camera_model import CameraModel, CameraMounting

from .ground import SOILS, GroundSpec
from .lighting import Light, Plate, Pole, sun_vector
from .plants import GREEN_VARIETIES, RED_VARIETIES
from .sensor import SensorSettings

CONDITIONS: tuple[str, ...] = (
    "nominal", "weeds_chlorotic", "weeds_dense", "straw_mulch", "dead_leaves",
    "soil_clutter", "plastic_black", "plastic_white", "young_weedy", "red_varieties",
    "pale_centre", "closed_canopy", "cast_shadow", "exposure", "border",
)


@dataclass
class PlantSpec:
    """A lettuce to build: centre (m), outer-leaf reach radius (m), head radius (m)."""

    x: float
    y: float
    radius: float
    ball_radius: float
    variety: str
    young: bool
    pale: float = 0.0


@dataclass
class ClutterSpec:
    """A clutter object to build: kind (see clutter.BUILDERS), centre (m), radius (m)."""

    kind: str
    x: float
    y: float
    radius: float


@dataclass
class Scene:
    """Everything a frame is made of before surfels exist."""

    camera: CameraModel
    light: Light
    ground: GroundSpec
    plants: list[PlantSpec]
    clutter: list[ClutterSpec]
    drip_tapes: list[float]
    sensor: SensorSettings
    window: tuple[float, float, float, float]


def _camera(rng: np.random.Generator, tilt_deg: float = 2.5, shift: float = 0.02
            ) -> CameraModel:
    m = CameraMounting(x_m=float(rng.normal(0, shift)), y_m=1.14,
                       height_m=float(np.clip(rng.normal(1.0, 0.02), 0.95, 1.05)),
                       pitch_rad=math.pi / 2 - math.radians(abs(rng.normal(0, tilt_deg))),
                       yaw_rad=math.radians(rng.normal(0, tilt_deg * 0.8)))
    return CameraModel(mounting=m)


def _light(rng: np.random.Generator, mode: str | None = None) -> Light:
    mode = mode or str(rng.choice(["sun", "sun", "sun", "overcast", "overcast", "low"]))
    az = rng.uniform(0, 360)
    if mode == "sun":
        sun = sun_vector(rng.uniform(35, 75), az)
        return Light(sun, np.array([1.0, 0.96, 0.9]) * rng.uniform(2.6, 3.4),
                     np.array([0.62, 0.72, 0.9]) * rng.uniform(0.7, 1.0))
    if mode == "low":
        sun = sun_vector(rng.uniform(12, 24), az)
        return Light(sun, np.array([1.0, 0.8, 0.58]) * rng.uniform(2.4, 3.2),
                     np.array([0.55, 0.64, 0.88]) * rng.uniform(0.5, 0.8))
    sun = sun_vector(rng.uniform(40, 70), az)
    return Light(sun, np.array([1.0, 1.0, 1.0]) * rng.uniform(0.05, 0.25),
                 np.array([0.9, 0.94, 1.0]) * rng.uniform(1.4, 1.9))


def _machine_plate(rng: np.random.Generator, light: Light, window: tuple[float, ...]
                   ) -> list[Plate | Pole]:
    """A machine panel whose shadow edge crosses the window (m)."""
    x0, x1, y0, y1 = window
    s = light.sun_dir
    z = rng.uniform(1.15, 1.5)
    off = -s[:2] / s[2] * z  # a point at height z throws its shadow here, relative
    if rng.random() < 0.5:  # edge running along x at shadow line y = ye
        ye = rng.uniform(y0 + 0.1, y1 - 0.1)
        if rng.random() < 0.5:
            return [Plate(-3, 3, ye - off[1], ye - off[1] + 3, z)]
        return [Plate(-3, 3, ye - off[1] - 3, ye - off[1], z)]
    xe = rng.uniform(x0 + 0.15, x1 - 0.15)
    side = rng.random() < 0.5
    plates: list[Plate | Pole] = [Plate(xe - off[0] if side else xe - off[0] - 3,
                                        xe - off[0] + 3 if side else xe - off[0], -3, 5, z)]
    if rng.random() < 0.5:  # a beam across
        yb = rng.uniform(y0, y1) - off[1]
        plates.append(Plate(-3, 3, yb, yb + rng.uniform(0.04, 0.1), z - 0.1))
    return plates


def _person_or_post(rng: np.random.Generator, light: Light, window: tuple[float, ...]
                    ) -> list[Plate | Pole]:
    """A person (legs, body, head) or a post standing off-frame whose shadow crosses it."""
    x0, x1, y0, y1 = window
    s = light.sun_dir
    target = np.array([rng.uniform(x0 + 0.1, x1 - 0.1), rng.uniform(y0 + 0.1, y1 - 0.1)])
    hgt = rng.uniform(0.8, 1.4)
    base = target + s[:2] / s[2] * hgt  # ground point whose object at height hgt shades target
    if rng.random() < 0.35:
        return [Pole(base[0], base[1], 0.0, 1.6, rng.uniform(0.03, 0.06))]
    side = np.array([-s[1], s[0]]) / (np.hypot(s[0], s[1]) + 1e-9)
    parts: list[Plate | Pole] = []
    for k in (-1, 1):
        p = base + side * 0.1 * k
        parts.append(Pole(p[0], p[1], 0.0, 0.85, 0.07))
    parts.append(Pole(base[0], base[1], 0.8, 1.5, 0.19))
    parts.append(Pole(base[0], base[1], 1.5, 1.76, 0.1))
    for k in (-1, 1):
        p = base + side * 0.26 * k
        parts.append(Pole(p[0], p[1], 0.85, 1.45, 0.05))
    return parts


def _rows(rng: np.random.Generator, window: tuple[float, ...], n_rows: int, row_gap: float,
          spacing: float, x_off: float, missing: float) -> list[tuple[float, float]]:
    _x0, _x1, y0, y1 = window
    out = []
    xs = x_off + (np.arange(n_rows) - (n_rows - 1) / 2) * row_gap
    for rx in xs:
        y = y0 - 0.4 + rng.uniform(0, spacing)
        while y < y1 + 0.4:
            if rng.random() >= missing:
                out.append((float(rx + rng.normal(0, 0.018)), float(y + rng.normal(0, 0.02))))
            y += spacing * rng.uniform(0.93, 1.07)
    return out


def _uniform(rng: np.random.Generator, window: tuple[float, ...], n: int, kinds: list[str],
             rmin: float, rmax: float, margin: float = 0.1) -> list[ClutterSpec]:
    x0, x1, y0, y1 = window
    return [ClutterSpec(str(rng.choice(kinds)), float(rng.uniform(x0 - margin, x1 + margin)),
                        float(rng.uniform(y0 - margin, y1 + margin)),
                        float(rng.uniform(rmin, rmax))) for _ in range(n)]


def _near(rng: np.random.Generator, plants: list[PlantSpec], n: int, kinds: list[str],
          rmin: float, rmax: float, dmin: float, dmax: float) -> list[ClutterSpec]:
    out = []
    for _ in range(n if plants else 0):
        p = plants[int(rng.integers(len(plants)))]
        a, d = rng.uniform(0, 2 * np.pi), rng.uniform(dmin, dmax)
        out.append(ClutterSpec(str(rng.choice(kinds)), p.x + d * np.cos(a), p.y + d * np.sin(a),
                               float(rng.uniform(rmin, rmax))))
    return out


def make_scene(condition: str, rng: np.random.Generator) -> Scene:
    """The scene of one frame of ``condition``; raises ValueError for an unknown one."""
    if condition not in CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}; expected one of {CONDITIONS}")
    c = condition
    cam = _camera(rng, 5.0 if c == "border" else 2.5, 0.08 if c == "border" else 0.02)
    fp = cam.footprint(0.0)
    window = (float(fp[:, 0].min()), float(fp[:, 0].max()), float(fp[:, 1].min()),
              float(fp[:, 1].max()))
    mode = {"cast_shadow": "sun",
            "exposure": str(rng.choice(["sun", "overcast", "low"]))}.get(c)
    light = _light(rng, mode)
    sensor = SensorSettings(
        ev=float(rng.normal(0, 0.2)),
        wb_error=tuple(float(v) for v in np.exp(rng.normal(0, 0.04, 3))),
        noise=float(rng.uniform(0.7, 1.4)), jpeg=int(rng.integers(75, 95)),
        blur_px=float(rng.uniform(0.5, 0.85)), vignette=float(rng.uniform(0.15, 0.4)),
        saturation=float(rng.uniform(0.95, 1.15)), sharpen=float(rng.uniform(0.2, 0.7)))
    if c == "exposure":
        ev = rng.uniform(1.0, 1.8) * (1 if rng.random() < 0.5 else -1)
        sensor = SensorSettings(ev=float(ev), wb_error=tuple(float(v) for v in np.exp(
            rng.normal(0, 0.1, 3))), noise=float(rng.uniform(1.2, 2.5)),
            jpeg=int(rng.integers(65, 85)), blur_px=float(rng.uniform(0.6, 1.1)),
            vignette=float(rng.uniform(0.3, 0.5)), saturation=float(rng.uniform(1.0, 1.4)),
            sharpen=0.4)
    gspec = GroundSpec(soil_rgb=SOILS[int(rng.integers(len(SOILS)))],
                       moisture=float(rng.uniform(0.0, 0.7)),
                       bed_x=float(rng.normal(0, 0.05)), bed_half=float(rng.uniform(0.55, 0.9)))
    # --- lettuce
    young = c == "young_weedy"
    n_rows = int(rng.choice([1, 2, 2, 3, 3])) if c != "closed_canopy" else 3
    row_gap = rng.uniform(0.28, 0.42) if c != "closed_canopy" else rng.uniform(0.27, 0.31)
    spacing = rng.uniform(0.25, 0.40) if c != "closed_canopy" else rng.uniform(0.25, 0.29)
    x_off = rng.normal(0, 0.04)
    if c == "border":  # put one row right on the left or right image edge
        n_rows = max(n_rows, 2)
        left = rng.random() < 0.5
        edge = window[0] if left else window[1]
        k = 0 if left else n_rows - 1  # the other rows lie inside the frame
        x_off = edge + rng.normal(0, 0.04) - (k - (n_rows - 1) / 2) * row_gap
    missing = 0.0 if c == "closed_canopy" else 0.08
    pos = _rows(rng, window, n_rows, row_gap, spacing, x_off, missing)
    reach = 0.45  # plants further outside the window than this are not built
    pos = [(x, y) for x, y in pos if window[0] - reach < x < window[1] + reach
           and window[2] - reach < y < window[3] + reach]
    plants = []
    for x, y in pos:
        if young:
            r = rng.uniform(0.025, 0.075)
            plants.append(PlantSpec(x, y, r, 0.3 * r, str(rng.choice(
                GREEN_VARIETIES + RED_VARIETIES[:1])), True))
            continue
        if c == "closed_canopy":
            r = rng.uniform(0.16, 0.2)
        else:
            r = min(rng.uniform(0.08, 0.175), 0.62 * spacing)
        rb = min(rng.uniform(0.045, 0.10), 0.62 * r)
        if c == "red_varieties":
            var = str(rng.choice(RED_VARIETIES + GREEN_VARIETIES[:2]))
        else:
            var = str(rng.choice(GREEN_VARIETIES, p=[0.35, 0.35, 0.12, 0.18]))
            if rng.random() < 0.06:
                var = str(rng.choice(RED_VARIETIES))
        pale = rng.uniform(0.6, 1.0) if c == "pale_centre" else (
            rng.uniform(0.0, 0.5) if rng.random() < 0.2 else 0.0)
        plants.append(PlantSpec(x, y, r, rb, var, False, float(pale)))
    # --- clutter
    cl: list[ClutterSpec] = []
    small = ["seedling", "grass", "weed_broadleaf", "clod", "stone"]
    cl += _uniform(rng, window, int(rng.integers(2, 8)), small, 0.01, 0.04)
    cl += _uniform(rng, window, int(rng.integers(5, 25)), ["clod"], 0.008, 0.025)
    tapes: list[float] = []
    if c == "weeds_chlorotic":
        cl += _near(rng, plants, int(rng.integers(4, 9)), ["weed_chlorotic"], 0.04, 0.12,
                    0.12, 0.3)
        cl += _uniform(rng, window, int(rng.integers(3, 8)),
                       ["weed_chlorotic", "weed_chlorotic", "fat_hen"], 0.03, 0.12)
        cl += _uniform(rng, window, int(rng.integers(2, 5)), ["fat_hen"], 0.04, 0.1)
    elif c == "weeds_dense":
        kinds = ["grass", "clover", "purslane", "thistle", "weed_broadleaf", "seedling",
                 "weed_chlorotic", "fat_hen", "grass", "clover"]
        for _ in range(int(rng.integers(1, 3))):
            px, py = rng.uniform(window[0], window[1]), rng.uniform(window[2], window[3])
            pr = rng.uniform(0.2, 0.35)
            # the weeds have smothered the crop in the middle of the patch
            plants = [p for p in plants if np.hypot(p.x - px, p.y - py) > 0.5 * pr
                      or rng.random() < 0.3]
            for _ in range(int(rng.integers(25, 50))):
                a, d = rng.uniform(0, 2 * np.pi), pr * np.sqrt(rng.random())
                cl.append(ClutterSpec(str(rng.choice(kinds)), px + d * np.cos(a),
                                      py + d * np.sin(a), float(rng.uniform(0.02, 0.09))))
        cl += _uniform(rng, window, int(rng.integers(10, 20)), kinds, 0.02, 0.1)
    elif c == "straw_mulch":
        area = (window[1] - window[0] + 0.3) * (window[3] - window[2] + 0.3)
        cl += _uniform(rng, window, int(area * rng.uniform(1800, 3000)), ["straw"], 0.02, 0.09,
                       0.15)
        cl += _uniform(rng, window, int(rng.integers(2, 6)), ["grass", "weed_broadleaf",
                                                            "seedling"], 0.02, 0.06)
    elif c == "dead_leaves":
        cl += _near(rng, plants, int(rng.integers(8, 20)), ["dead_leaf"], 0.05, 0.12,
                    0.1, 0.25)
        cl += _uniform(rng, window, int(rng.integers(6, 18)), ["dead_leaf"], 0.04, 0.12)
        cl += _uniform(rng, window, int(rng.integers(8, 25)), ["residue", "residue", "stone"],
                       0.02, 0.07)
    elif c == "soil_clutter":
        gspec.moisture = float(rng.uniform(0.3, 0.8))
        if rng.random() < 0.7:
            gspec.ruts.append((float(rng.choice([-1, 1]) * rng.uniform(0.25, 0.45)),
                               float(rng.uniform(0.12, 0.17))))
        for _ in range(int(rng.integers(2, 6))):
            gspec.footprints.append((float(rng.uniform(window[0], window[1])),
                                     float(rng.uniform(window[2], window[3])),
                                     float(rng.normal(np.pi / 2, 0.4))))
        for _ in range(int(rng.integers(1, 4))):
            gspec.wet.append((float(rng.uniform(window[0], window[1])),
                              float(rng.uniform(window[2], window[3])),
                              float(rng.uniform(0.08, 0.25))))
        rows_x = x_off + (np.arange(n_rows) - (n_rows - 1) / 2) * row_gap
        tapes = [float(rx + rng.choice([-1, 1]) * rng.uniform(0.0, 0.5) * row_gap)
                 for rx in rows_x[rng.permutation(n_rows)[:int(rng.integers(1, 3))]]]
        cl += _uniform(rng, window, int(rng.integers(10, 30)), ["stone"], 0.01, 0.05)
        cl += _uniform(rng, window, int(rng.integers(20, 50)), ["clod"], 0.01, 0.04)
    elif c in ("plastic_black", "plastic_white"):
        gspec.cover = c if c == "plastic_black" else str(rng.choice(["plastic_white",
                                                                      "plastic_silver"]))
        gspec.bed_half = float(rng.uniform(0.4, 0.62))
        gspec.dust = float(rng.uniform(0.02, 0.3))
        cl = [s for s in cl if abs(s.x - gspec.bed_x) > gspec.bed_half]
        for p in plants:
            gspec.holes.append((p.x, p.y, float(rng.uniform(0.035, 0.055))))
        for _ in range(int(rng.integers(1, 4))):  # empty or weedy spare holes
            hx = x_off + (int(rng.integers(n_rows)) - (n_rows - 1) / 2) * row_gap
            hy = rng.uniform(window[2], window[3])
            gspec.holes.append((float(hx), float(hy), 0.045))
            cl.append(ClutterSpec("planting_hole", float(hx), float(hy), 0.045))
        for hx, hy, _ in gspec.holes:
            if rng.random() < 0.4:
                a = rng.uniform(0, 2 * np.pi)
                cl.append(ClutterSpec(str(rng.choice(["grass", "weed_chlorotic", "purslane",
                                                      "seedling"])),
                                      hx + 0.025 * np.cos(a), hy + 0.025 * np.sin(a),
                                      float(rng.uniform(0.02, 0.07))))
    elif c == "young_weedy":
        kinds = ["weed_broadleaf", "weed_chlorotic", "seedling", "seedling", "grass", "thistle",
                 "purslane", "fat_hen", "clover"]
        cl += _near(rng, plants, int(rng.integers(8, 16)), kinds, 0.02, 0.07, 0.06, 0.18)
        cl += _uniform(rng, window, int(rng.integers(8, 20)), kinds, 0.015, 0.07)
    elif c in ("pale_centre", "red_varieties"):
        cl += _uniform(rng, window, int(rng.integers(1, 5)), ["weed_chlorotic", "grass",
                                                            "dead_leaf"], 0.03, 0.08)
    occ: list[Plate | Pole] = []
    if c == "cast_shadow":
        occ += _machine_plate(rng, light, window) if rng.random() < 0.8 else []
        if rng.random() < 0.7 or not occ:
            occ += _person_or_post(rng, light, window)
    elif light.sun_rgb[0] > 1.0 and rng.random() < 0.2:
        occ += _machine_plate(rng, light, window)
    light.occluders = occ
    return Scene(cam, light, gspec, plants, cl, tapes, sensor, window)
