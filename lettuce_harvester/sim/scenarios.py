"""Built-in rows: the paper's, and harder ones used as closed-loop test fixtures.

The paper's Fig. 5(a) row is not given numerically; ``paper`` places its 10 heads every 0.30 m
over L_r = 3.0 m (y = 0.15 ... 2.85 m) along x = 0.300 m (the vehicle's start x, so the row
starts in front of the harvest unit) with fixed lateral offsets of up to 30 mm. The other rows
are 20 heads every 0.30 m with seeded randomness, one difficulty each, and ``hard`` with all of
them at once; then the rows the straight-line row gate failed on: ``s_bend`` (15 cm amplitude,
4 m wavelength, heads every 0.33 m), ``curve_r10`` (R = 10 m), ``step`` (a replanted stretch
10 cm to the side), ``near_weeds`` (a persistent weed 2-8 cm beside each head, within 3 cm
along the row) and ``offset_start`` (the vehicle starts 10 cm off the row).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..control.geometry import Pose
from .field import Conditions, Field

ROW_X = 0.300  # m, the row's nominal lateral position (= the paper's start x)
SPACING = 0.30  # m between heads
PAPER_OFFSETS_M = (0.000, 0.020, -0.015, 0.030, 0.010, -0.025, 0.015, -0.010, 0.025, 0.000)
IDEAL = Conditions()  # no noise, slip or latency (frozen, so one shared default is safe)


def paper() -> Field:
    """The paper's setting: x0 = [0.300, -1.350, 0], 10 heads over 3.0 m."""
    y = 0.15 + SPACING * np.arange(10)
    heads = np.column_stack((ROW_X + np.array(PAPER_OFFSETS_M), y))
    return Field(lettuce=heads, start=Pose(0.300, -1.350, 0.0), name="paper")


def _row(name: str, seed: int, jitter_m: float = 0.0, n: int = 20,
         shape: Callable[[np.ndarray], np.ndarray] | None = None,
         gaps: tuple[int, ...] = (), weeds: bool = False, near_weeds: bool = False,
         spacing_m: float = SPACING, start_offset_m: float = 0.0,
         conditions: Conditions = IDEAL) -> Field:
    rng = np.random.default_rng(seed)
    y = 0.15 + spacing_m * np.arange(n)
    x = ROW_X + (shape(y) if shape is not None else 0.0) + rng.normal(0.0, jitter_m, n)
    heads = np.column_stack((x, y))
    keep = np.ones(n, dtype=bool)
    keep[list(gaps)] = False
    weed_pts = np.zeros((0, 2))
    if weeds:  # one weed between each pair of heads, 15-20 cm off the row, either side
        wy = y[:-1] + 0.5 * spacing_m + rng.uniform(-0.05, 0.05, n - 1)
        side = rng.choice((-1.0, 1.0), n - 1)
        wx = ROW_X + (shape(wy) if shape is not None else 0.0) + side * rng.uniform(
            0.15, 0.20, n - 1)
        weed_pts = np.column_stack((wx, wy))
    if near_weeds:  # a persistent weed beside every head: 2-8 cm to the side, +-3 cm along
        side = rng.choice((-1.0, 1.0), n)
        near = np.column_stack((x + side * rng.uniform(0.02, 0.08, n),
                                y + rng.uniform(-0.03, 0.03, n)))
        weed_pts = np.vstack((weed_pts, near[keep]))
    start_x = float(x[0]) if jitter_m == 0.0 else ROW_X + (
        float(shape(np.array([0.0]))[0]) if shape is not None else 0.0)
    return Field(lettuce=heads[keep], weeds=weed_pts,
                 start=Pose(start_x + start_offset_m, -1.35, 0.0),
                 conditions=conditions, name=name)


def _arc(radius_m: float) -> Callable[[np.ndarray], np.ndarray]:
    return lambda y: radius_m - np.sqrt(radius_m * radius_m - y * y)


def _s_curve(amplitude_m: float, wavelength_m: float) -> Callable[[np.ndarray], np.ndarray]:
    return lambda y: amplitude_m * np.sin(2.0 * math.pi * y / wavelength_m)


def _step(at_y_m: float, step_m: float) -> Callable[[np.ndarray], np.ndarray]:
    """A replanted stretch: the row continues ``step_m`` to the side from ``at_y_m`` on."""
    return lambda y: np.where(np.asarray(y) >= at_y_m, step_m, 0.0)


NOISY = Conditions(detection_noise=0.005, false_positive_rate=0.3)
SLIP = Conditions(slip=(0.85, 1.0), slip_period=1.0)
LATENCY = Conditions(actuator_latency=0.08)
EVERYTHING = Conditions(detection_noise=0.005, false_positive_rate=0.3, slip=(0.85, 1.0),
                        slip_period=1.0, actuator_latency=0.08)

SCENARIOS: dict[str, Callable[[], Field]] = {
    "paper": paper,
    "jitter": lambda: _row("jitter", 1, jitter_m=0.02),
    "curve": lambda: _row("curve", 2, jitter_m=0.005, shape=_arc(20.0)),
    "s_curve": lambda: _row("s_curve", 3, jitter_m=0.005, shape=_s_curve(0.10, 6.0)),
    "gaps": lambda: _row("gaps", 4, jitter_m=0.01, gaps=(5, 6, 12)),
    "noisy": lambda: _row("noisy", 5, jitter_m=0.02, conditions=NOISY),
    "slip": lambda: _row("slip", 6, jitter_m=0.02, conditions=SLIP),
    "latency": lambda: _row("latency", 7, jitter_m=0.02, conditions=LATENCY),
    "weeds": lambda: _row("weeds", 8, jitter_m=0.02, weeds=True, conditions=NOISY),
    "hard": lambda: _row("hard", 9, jitter_m=0.02, shape=_s_curve(0.08, 8.0), gaps=(9, 10),
                         weeds=True, conditions=EVERYTHING),
    "s_bend": lambda: _row("s_bend", 10, jitter_m=0.005, n=24, spacing_m=0.33,
                           shape=_s_curve(0.15, 4.0)),
    "curve_r10": lambda: _row("curve_r10", 11, jitter_m=0.005, shape=_arc(10.0)),
    "step": lambda: _row("step", 12, jitter_m=0.005, shape=_step(3.0, 0.10)),
    "near_weeds": lambda: _row("near_weeds", 13, jitter_m=0.005, near_weeds=True),
    "near_weeds_noisy": lambda: _row("near_weeds_noisy", 15, jitter_m=0.005, near_weeds=True,
                                     conditions=Conditions(detection_noise=0.005)),
    "offset_start": lambda: _row("offset_start", 14, jitter_m=0.005, start_offset_m=0.10),
}


def scenario(name: str) -> Field:
    """A built-in field by name."""
    try:
        return SCENARIOS[name]()
    except KeyError:
        raise KeyError(f"unknown scenario {name!r}; built-in: {', '.join(SCENARIOS)}") from None
