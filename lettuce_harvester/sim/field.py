"""Field files: where the heads and weeds are, where the vehicle starts, and the conditions.

Schema (kept stable: other tools write such files)::

    start: [0.300, -1.350, 0.0]     # vehicle centre x, y (m), theta (rad); optional
    lettuce: [[x, y], ...]          # heads, field frame, metres
    weeds: [[x, y], ...]            # optional
    conditions:                     # optional
      detection_noise: 0.005        # m, per-frame sigma on detected positions
      false_positive_rate: 0.3      # per frame: one spurious detection in the camera window
      slip: [0.85, 1.0]             # per-track speed factor range ...
      slip_period: 1.0              # ... redrawn every this many seconds
      actuator_latency: 0.08        # s between a command and the tracks obeying it
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..control.geometry import Pose
from ..params import read_yaml


class FieldError(ValueError):
    """A field file is invalid; the message names the file, the key and what was expected."""


@dataclass(frozen=True)
class Conditions:
    """What the simulator adds to the ideal world (all optional, default: ideal)."""

    detection_noise: float = 0.0  # m, sigma of per-frame detection noise
    false_positive_rate: float = 0.0  # spurious detections per frame (probability, 0..1)
    slip: tuple[float, float] = (1.0, 1.0)  # per-track speed factor range [lo, hi]
    slip_period: float = 1.0  # s between slip redraws
    actuator_latency: float = 0.0  # s between command and tracks obeying

    def to_dict(self) -> dict[str, Any]:
        return {"detection_noise": self.detection_noise,
                "false_positive_rate": self.false_positive_rate,
                "slip": list(self.slip), "slip_period": self.slip_period,
                "actuator_latency": self.actuator_latency}


@dataclass(frozen=True)
class Field:
    """A crop row: heads and weeds in the field frame (metres), the start pose, conditions."""

    lettuce: np.ndarray  # (n, 2) head centres, sorted by y
    weeds: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (m, 2)
    start: Pose = Pose(0.0, 0.0, 0.0)
    conditions: Conditions = Conditions()
    name: str = "field"

    def to_dict(self) -> dict[str, Any]:
        return {"start": [float(v) for v in self.start],
                "lettuce": [[float(x), float(y)] for x, y in self.lettuce],
                "weeds": [[float(x), float(y)] for x, y in self.weeds],
                "conditions": self.conditions.to_dict()}


def _points(value: Any, key: str, src: str) -> np.ndarray:
    if value is None:
        return np.zeros((0, 2))
    if not isinstance(value, list) or not all(
        isinstance(p, (list, tuple)) and len(p) == 2
        and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in p)
        for p in value
    ):
        raise FieldError(f"{src}: '{key}' must be a list of [x, y] pairs of numbers (metres)")
    arr = np.asarray(value, dtype=float).reshape(-1, 2)
    if not np.all(np.isfinite(arr)):
        raise FieldError(f"{src}: '{key}' holds a non-finite coordinate")
    return arr


def _number(cond: Mapping[str, Any], key: str, default: float, lo: float, hi: float,
            src: str) -> float:
    value = cond.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise FieldError(f"{src}: 'conditions.{key}' must be a number in [{lo}, {hi}]")
    if not lo <= value <= hi:
        raise FieldError(f"{src}: 'conditions.{key}' = {value} is out of range [{lo}, {hi}]")
    return float(value)


def field_from_dict(doc: Any, src: str = "<field>", name: str = "field") -> Field:
    """Validate a parsed field document. Raises FieldError naming ``src`` and the key."""
    if not isinstance(doc, Mapping):
        raise FieldError(f"{src}: expected a mapping with at least a 'lettuce' key")
    unknown = set(doc) - {"start", "lettuce", "weeds", "conditions", "name"}
    if unknown:
        raise FieldError(f"{src}: unknown key(s) {sorted(unknown)}; expected start, lettuce, "
                         "weeds, conditions, name")
    if "lettuce" not in doc:
        raise FieldError(f"{src}: missing 'lettuce': a list of [x, y] head positions (metres)")
    lettuce = _points(doc["lettuce"], "lettuce", src)
    if len(lettuce) == 0:
        raise FieldError(f"{src}: 'lettuce' is empty; a row needs at least one head")
    lettuce = lettuce[np.argsort(lettuce[:, 1], kind="stable")]
    weeds = _points(doc.get("weeds"), "weeds", src)
    start_raw = doc.get("start")
    if start_raw is None:
        start = Pose(float(lettuce[0, 0]), float(lettuce[0, 1]) - 1.5, 0.0)
    else:
        if not isinstance(start_raw, list) or len(start_raw) != 3 or not all(
                isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c)
                for c in start_raw):
            raise FieldError(f"{src}: 'start' must be [x, y, theta] (m, m, rad)")
        if abs(start_raw[2]) >= math.pi / 2:
            raise FieldError(f"{src}: 'start' theta = {start_raw[2]} must be in (-pi/2, pi/2) "
                             "(the time-state form needs the vehicle to face along the row)")
        start = Pose(*(float(c) for c in start_raw))
    cond = doc.get("conditions") or {}
    if not isinstance(cond, Mapping):
        raise FieldError(f"{src}: 'conditions' must be a mapping")
    unknown = set(cond) - {"detection_noise", "false_positive_rate", "slip", "slip_period",
                           "actuator_latency"}
    if unknown:
        raise FieldError(f"{src}: unknown condition(s) {sorted(unknown)}")
    slip_raw = cond.get("slip", [1.0, 1.0])
    if (not isinstance(slip_raw, list) or len(slip_raw) != 2
            or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in slip_raw)
            or not 0.1 <= slip_raw[0] <= slip_raw[1] <= 1.5):
        raise FieldError(f"{src}: 'conditions.slip' must be [lo, hi] with 0.1 <= lo <= hi <= 1.5")
    conditions = Conditions(
        detection_noise=_number(cond, "detection_noise", 0.0, 0.0, 0.5, src),
        false_positive_rate=_number(cond, "false_positive_rate", 0.0, 0.0, 1.0, src),
        slip=(float(slip_raw[0]), float(slip_raw[1])),
        slip_period=_number(cond, "slip_period", 1.0, 0.01, 1e6, src),
        actuator_latency=_number(cond, "actuator_latency", 0.0, 0.0, 2.0, src),
    )
    return Field(lettuce=lettuce, weeds=weeds, start=start, conditions=conditions,
                 name=str(doc.get("name", name)))


def load_field(path: str | Path) -> Field:
    """Read and validate a field file (YAML)."""
    path = Path(path)
    return field_from_dict(read_yaml(path, "field file", FieldError), str(path), name=path.stem)


def save_field(fld: Field, path: str | Path) -> None:
    """Write a field file in the schema above (readable by ``load_field``)."""
    Path(path).write_text(yaml.safe_dump(fld.to_dict(), sort_keys=False))
