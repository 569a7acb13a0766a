"""A condition and a seed -> one scene: camera pose, sun and casters, plants on their rows,
weeds, soil wetness, camera effects, and the grid the height field is built on."""

from __future__ import annotations

import math
import zlib
from dataclasses import dataclass, field

import numpy as np

from lettuce_harvester.perception.camera_model import CameraModel, CameraMounting

from .heightfield import Grid
from .lighting import Dapple, Hood, Light
from .noise import fbm
from .plants import Element, Plant, mature_plant, weed, young_plant
from .sensor import Sensor, random_sensor
from .varieties import PALE_HEARTS, VARIETIES

GRID_RES = 0.0015
"""Height-field cell size, m (the image samples about 1.1-1.6 mm per pixel)."""


@dataclass(frozen=True)
class Spec:
    """What a condition asks for."""

    canopy: str = "touching"        # open, touching or closed
    young: float = 0.0              # share of young plants
    varieties: tuple[str, ...] = tuple(VARIETIES)
    pale: bool = False
    border: bool = False
    sun: str = "mid"                # mid, low, high or overcast
    hood: bool = False
    dapple: bool = False
    exposure: tuple[float, float] = (0.85, 1.15)
    tilt_deg: tuple[float, float] = (0.0, 3.0)
    weeds: tuple[int, int] = (0, 6)


SPECS: dict[str, Spec] = {
    "nominal": Spec(),
    "closed_canopy": Spec(canopy="closed"),
    "closed_canopy_low_sun": Spec(canopy="closed", sun="low"),
    "closed_canopy_overcast": Spec(canopy="closed", sun="overcast"),
    "closed_canopy_shadow": Spec(canopy="closed", hood=True),
    "pale_centres": Spec(pale=True, varieties=("iceberg", "butterhead", "romaine", "batavia")),
    "young": Spec(canopy="open", young=1.0, weeds=(4, 16)),
    "young_mixed": Spec(canopy="open", young=0.5, weeds=(2, 10)),
    "border": Spec(border=True),
    "machine_shadow": Spec(hood=True),
    "dappled_shadow": Spec(dapple=True, sun="high"),
    "low_sun": Spec(canopy="open", sun="low"),
    "overexposed": Spec(exposure=(2.2, 4.0)),
    "underexposed": Spec(exposure=(0.18, 0.4)),
    "oblique": Spec(tilt_deg=(8.0, 15.0)),
    "red_varieties": Spec(varieties=("red", "red", "oakleaf")),
}
"""Every condition's spec."""


@dataclass
class Scene:
    """Everything one frame needs."""

    camera: CameraModel
    light: Light
    grid: Grid
    plants: list[Plant]
    elements: list[Element] = field(default_factory=list)
    wetness: float = 0.0
    sky_factor: float = 1.0
    sensor: Sensor | None = None


def scene_rng(condition: str, seed: int) -> np.random.Generator:
    """The frame's random generator (stable across runs and processes)."""
    return np.random.default_rng([zlib.crc32(condition.encode()), seed, 5])


def _camera(rng: np.random.Generator, spec: Spec) -> CameraModel:
    tilt = math.radians(float(rng.uniform(*spec.tilt_deg)))
    yaw_sd = 8.0 if spec.tilt_deg[0] > 5 else 2.0
    yaw = math.radians(float(np.clip(rng.normal(0, yaw_sd), -12, 12)))
    mount = CameraMounting(x_m=float(rng.uniform(-0.02, 0.02)),
                           y_m=1.14 + float(rng.uniform(-0.02, 0.02)),
                           height_m=1.0 + float(rng.uniform(-0.05, 0.05)),
                           pitch_rad=math.pi / 2 - tilt, yaw_rad=yaw)
    return CameraModel(mounting=mount)


def _sun(rng: np.random.Generator, kind: str) -> Light:
    az = float(rng.uniform(0, 2 * math.pi))
    elev = {"mid": (38, 65), "low": (12, 24), "high": (62, 80), "overcast": (30, 70)}[kind]
    el = math.radians(float(rng.uniform(*elev)))
    sun = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)],
                   np.float32)
    if kind == "overcast":
        sun_rgb = np.array([1.0, 1.0, 1.0], np.float32) * float(rng.uniform(0.0, 0.4))
        sky = np.array([0.95, 1.0, 1.06], np.float32) * 3.0
    elif kind == "low":
        sun_rgb = np.array([1.0, 0.8, 0.58], np.float32) * 5.0
        sky = np.array([0.7, 0.85, 1.2], np.float32) * 0.8
    else:
        sun_rgb = np.array([1.0, 0.96, 0.9], np.float32) * 5.5
        sky = np.array([0.72, 0.88, 1.2], np.float32) * float(rng.uniform(0.8, 1.3))
    return Light(sun, sun_rgb, sky)


def _footprint_points(camera: CameraModel, z: float, n: int = 24) -> np.ndarray:
    w, h = camera.size
    uu, vv = np.meshgrid(np.linspace(0, w - 1, n), np.linspace(0, h - 1, n))
    return camera.pixel_to_ground(np.column_stack((uu.ravel(), vv.ravel())), z)


def _hood(rng: np.random.Generator, camera: CameraModel, sun: np.ndarray) -> Hood:
    z = float(rng.uniform(1.15, 1.5))
    pts = _footprint_points(camera, 0.08)
    t = (z - 0.08) / float(sun[2])
    qx, qy = pts[:, 0] + t * sun[0], pts[:, 1] + t * sun[1]
    a = float(rng.uniform(0, 2 * math.pi))
    n = (math.cos(a), math.sin(a))
    frac = float(rng.uniform(0.2, 0.7))
    s = n[0] * qx + n[1] * qy
    c = float(np.quantile(s, 1.0 - frac))
    bar = None
    if rng.random() < 0.5:
        b = a + float(rng.choice([0.0, math.pi / 2])) + float(rng.normal(0, 0.1))
        n2 = (math.cos(b), math.sin(b))
        s2 = n2[0] * qx + n2[1] * qy
        bar = (n2[0], n2[1], float(np.quantile(s2, rng.uniform(0.15, 0.85))),
               float(rng.uniform(0.03, 0.09)))
    return Hood(z, n, c, bar)


def _dapple(rng: np.random.Generator, sun: np.ndarray) -> Dapple:
    n = 256
    tex = fbm(rng, (n, n), float(rng.uniform(10, 24)), octaves=4)
    open_frac = float(rng.uniform(0.35, 0.6))
    thr = float(np.quantile(tex, 1.0 - open_frac))
    tr = np.clip((tex - thr) * 4.0 + 0.5, 0.0, 1.0).astype(np.float32)
    z = float(rng.uniform(2.5, 4.0))
    texel = 0.01
    import cv2  # local: only the dappled condition needs it

    pen = 0.00465 * z / max(float(sun[2]), 0.2) / texel
    m = 32
    tr = cv2.GaussianBlur(np.pad(tr, m, mode="wrap"), (0, 0), max(0.5, pen))[m:-m, m:-m]
    return Dapple(z, tr * 0.97 + 0.03, texel)


def _grid(camera: CameraModel, sun: np.ndarray, low: bool) -> Grid:
    pts = np.vstack((_footprint_points(camera, 0.0, 8), _footprint_points(camera, 0.35, 8)))
    xmin, ymin = pts.min(axis=0) - 0.12
    xmax, ymax = pts.max(axis=0) + 0.12
    reach = min(0.65, 0.3 / math.tan(math.asin(float(sun[2])))) if low or sun[2] < 0.8 else 0.2
    h = np.hypot(sun[0], sun[1])
    if h > 1e-6:
        dx, dy = reach * sun[0] / h, reach * sun[1] / h
        xmin, xmax = min(xmin, xmin + dx), max(xmax, xmax + dx)
        ymin, ymax = min(ymin, ymin + dy), max(ymax, ymax + dy)
    nx = math.ceil((xmax - xmin) / GRID_RES) + 1
    ny = math.ceil((ymax - ymin) / GRID_RES) + 1
    return Grid(float(xmin), float(ymin), GRID_RES, ny, nx)


def _rows(rng: np.random.Generator, spec: Spec, spacing: float, plant_r: float,
          cam_x: float) -> tuple[list[float], bool]:
    """Row positions x (m) and whether neighbouring rows are staggered."""
    if spec.canopy == "closed":
        d = spacing * float(rng.uniform(0.85, 1.05))
        x0 = cam_x + float(rng.uniform(-0.5, 0.5)) * d
        return [x0 + k * d for k in range(-5, 6)], True
    if spec.border:
        half = 0.5 + 0.02
        return [cam_x - half + plant_r * float(rng.uniform(-0.4, 0.7)),
                cam_x + float(rng.normal(0, 0.05)),
                cam_x + half - plant_r * float(rng.uniform(-0.4, 0.7))], False
    if rng.random() < 0.45:
        rows = [cam_x + float(rng.normal(0, 0.04))]
        pitch = float(rng.uniform(0.75, 1.0))
    else:
        d = float(rng.uniform(0.32, 0.45))
        c = cam_x + float(rng.normal(0, 0.04))
        rows = [c - d / 2, c + d / 2]
        pitch = float(rng.uniform(0.8, 1.1))
    return rows + [r + pitch for r in rows] + [r - pitch for r in rows], \
        bool(rng.random() < 0.5)


def make_scene(condition: str, seed: int) -> tuple[Scene, np.random.Generator]:
    """The scene of frame (``condition``, ``seed``) and the generator to continue with."""
    spec = SPECS[condition]
    rng = scene_rng(condition, seed)
    camera = _camera(rng, spec)
    light = _sun(rng, spec.sun)
    hood = _hood(rng, camera, light.sun) if spec.hood else None
    dapple = _dapple(rng, light.sun) if spec.dapple else None
    light = Light(light.sun, light.sun_rgb, light.sky_rgb, hood, dapple)
    grid = _grid(camera, light.sun, spec.sun == "low")
    names = list(spec.varieties)
    v_main = VARIETIES[names[int(rng.integers(len(names)))]]
    v_other = VARIETIES[names[int(rng.integers(len(names)))]] if rng.random() < 0.2 else v_main
    ball_mean = float(rng.uniform(0.08, 0.13))
    ratio = float(rng.uniform(*v_main.plant_ratio))
    if spec.canopy == "closed":
        spacing = float(rng.uniform(0.25, 0.33))
        plant_r = spacing * float(rng.uniform(0.68, 0.85))
        ball_mean = float(np.clip(plant_r / ratio, 0.075, 0.15))
    elif spec.canopy == "open":
        spacing = float(rng.uniform(0.28, 0.40))
        plant_r = ball_mean * ratio * 0.9
    else:
        spacing = float(rng.uniform(0.27, 0.38))
        plant_r = ball_mean * ratio
    rows, stagger = _rows(rng, spec, spacing, plant_r, camera.mounting.x_m)
    phase = float(rng.uniform(0, spacing))
    if spec.border:
        phase = float(camera.footprint()[0, 1]) + plant_r * float(rng.uniform(-0.4, 0.6))
    scatter = float(rng.uniform(0.015, 0.035))
    heart = None
    scene = Scene(camera, light, grid, [], [], float(rng.uniform(0.0, 0.7)),
                  0.7 if hood is not None else 1.0)
    gx1, gy1 = grid.x0 + grid.nx * grid.res, grid.y0 + grid.ny * grid.res
    for ri, rx in enumerate(rows):
        variety = v_main if ri % 2 == 0 else v_other
        off = phase + (0.5 * spacing if stagger and ri % 2 else 0.0)
        y = grid.y0 - 0.4 + (off - (grid.y0 - 0.4)) % spacing
        while y < gy1 + 0.4:
            cx = rx + float(rng.normal(0, scatter))
            cy = y + float(rng.normal(0, 0.6 * scatter))
            y += spacing
            pr = plant_r * float(rng.uniform(0.88, 1.12))
            gap = 0.0 if spec.canopy == "closed" else 0.04  # a missing plant
            if rng.random() < gap or not (grid.x0 - pr < cx < gx1 + pr
                                          and grid.y0 - pr < cy < gy1 + pr):
                continue
            if rng.random() < spec.young:
                plant, els = young_plant(rng, variety, cx, cy, float(rng.uniform(0.025, 0.06)))
            else:
                if spec.pale:
                    heart = (variety.leaf_base if rng.random() < 0.2
                             else PALE_HEARTS[int(rng.integers(len(PALE_HEARTS)))])
                br = float(np.clip(ball_mean * rng.uniform(0.85, 1.15), 0.075, 0.15))
                plant, els = mature_plant(rng, variety, cx, cy, br, max(pr, 1.5 * br), heart,
                                           dense=spec.canopy == "closed")
            scene.plants.append(plant)
            scene.elements.extend(els)
    for _ in range(int(rng.integers(spec.weeds[0], spec.weeds[1] + 1))):
        scene.elements.extend(weed(rng, float(rng.uniform(grid.x0, gx1)),
                                   float(rng.uniform(grid.y0, gy1))))
    lo, hi = spec.exposure
    exposure = float(rng.uniform(lo, hi))
    scene.sensor = random_sensor(rng, exposure)
    return scene, rng
