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
      actuator_latency: 0.08        # s between a command and the tracks obeying it, at most
                                    # params.MAX_ACTUATOR_LATENCY_S (2.0), as --can virtual
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..control.geometry import Pose
from ..params import MAX_ACTUATOR_LATENCY_S, finite_float, read_yaml, short_repr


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


MAX_NAME_CHARS = 200
"""Longest field name accepted (it is printed in tables and stored in bags)."""

_KEYS = ("start", "lettuce", "weeds", "conditions", "name")
_CONDITIONS = ("detection_noise", "false_positive_rate", "slip", "slip_period",
               "actuator_latency")


def _keys_text(keys: Iterable[Any], at_most: int = 8) -> str:
    """Some keys of a mapping, sorted as text and bounded, for an error message (keys of mixed
    types, such as 1 and 'a', cannot be sorted as they are)."""
    names = sorted(short_repr(k, 40) for k in keys)
    return "[" + ", ".join(names[:at_most]) + (", ..." if len(names) > at_most else "") + "]"


def _coordinate(value: Any, where: str, src: str, what: str) -> float:
    """One number of a field file as a finite float; FieldError naming ``where`` otherwise."""
    try:
        return finite_float(value)
    except ValueError as exc:
        raise FieldError(f"{src}: {where} = {short_repr(value)} {exc}; expected {what}") \
            from None


def _points(value: Any, key: str, src: str) -> np.ndarray:
    """A list of [x, y] pairs of numbers (metres) -> (n, 2) array; FieldError otherwise."""
    if value is None:
        return np.zeros((0, 2))
    what = f"'{key}' must be a list of [x, y] pairs of numbers (metres)"
    if not isinstance(value, (list, tuple)):
        raise FieldError(f"{src}: {what}, got {short_repr(value)}")
    out = np.zeros((len(value), 2))
    for i, p in enumerate(value):
        if not isinstance(p, (list, tuple)) or len(p) != 2:
            raise FieldError(f"{src}: {what}; {key}[{i}] = {short_repr(p)}")
        for j, c in enumerate(p):
            out[i, j] = _coordinate(c, f"'{key}[{i}][{j}]'", src,
                                    f"'{key}' to be a list of [x, y] pairs of numbers (metres)")
    return out


def _number(cond: Mapping[str, Any], key: str, default: float, lo: float, hi: float,
            src: str) -> float:
    value = cond.get(key, default)
    number = _coordinate(value, f"'conditions.{key}'", src, f"a number in [{lo}, {hi}]")
    if not lo <= number <= hi:
        raise FieldError(f"{src}: 'conditions.{key}' = {short_repr(value)} is out of range "
                         f"[{lo}, {hi}]")
    return number


def _start(value: Any, src: str) -> Pose:
    """'start': [x, y, theta] (m, m, rad), theta in (-pi/2, pi/2)."""
    if not isinstance(value, list) or len(value) != 3:
        raise FieldError(f"{src}: 'start' must be [x, y, theta] (m, m, rad), got "
                         f"{short_repr(value)}")
    x, y, theta = (_coordinate(c, f"'start[{i}]'", src, "[x, y, theta] as finite numbers "
                               "(m, m, rad)") for i, c in enumerate(value))
    if abs(theta) >= math.pi / 2:
        raise FieldError(f"{src}: 'start' theta = {theta} must be in (-pi/2, pi/2) "
                         "(the time-state form needs the vehicle to face along the row)")
    return Pose(x, y, theta)


def _slip(value: Any, src: str) -> tuple[float, float]:
    """'conditions.slip': [lo, hi] with 0.1 <= lo <= hi <= 1.5."""
    what = "'conditions.slip' must be [lo, hi] with 0.1 <= lo <= hi <= 1.5"
    if not isinstance(value, list) or len(value) != 2:
        raise FieldError(f"{src}: {what}, got {short_repr(value)}")
    lo, hi = (_coordinate(c, f"'conditions.slip[{i}]'", src, "0.1 <= lo <= hi <= 1.5")
              for i, c in enumerate(value))
    if not 0.1 <= lo <= hi <= 1.5:
        raise FieldError(f"{src}: {what}, got {short_repr(value)}")
    return lo, hi


def _name(value: Any, default: str, src: str) -> str:
    """'name': a string (or number) of at most MAX_NAME_CHARS characters."""
    if value is None:
        return default
    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        raise FieldError(f"{src}: 'name' must be a string, got {short_repr(value)}")
    text = value if isinstance(value, str) else short_repr(value)
    if len(text) > MAX_NAME_CHARS:
        raise FieldError(f"{src}: 'name' has {len(text)} characters; expected at most "
                         f"{MAX_NAME_CHARS}")
    return text


def field_from_dict(doc: Any, src: str = "<field>", name: str = "field") -> Field:
    """Validate a parsed field document. Raises FieldError naming ``src`` and the key.

    Where a number is expected, ints, floats and strings in scientific notation (``1e-3``,
    which YAML 1.1 reads as a string) are accepted; a number too large for a float is refused.
    """
    if not isinstance(doc, Mapping):
        raise FieldError(f"{src}: expected a mapping with at least a 'lettuce' key")
    unknown = [k for k in doc if k not in _KEYS]
    if unknown:
        raise FieldError(f"{src}: unknown key(s) {_keys_text(unknown)}; expected start, "
                         "lettuce, weeds, conditions, name")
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
        start = _start(start_raw, src)
    cond = doc.get("conditions") or {}
    if not isinstance(cond, Mapping):
        raise FieldError(f"{src}: 'conditions' must be a mapping, got {short_repr(cond)}")
    unknown = [k for k in cond if k not in _CONDITIONS]
    if unknown:
        raise FieldError(f"{src}: unknown condition(s) {_keys_text(unknown)}; expected "
                         f"{', '.join(_CONDITIONS)}")
    conditions = Conditions(
        detection_noise=_number(cond, "detection_noise", 0.0, 0.0, 0.5, src),
        false_positive_rate=_number(cond, "false_positive_rate", 0.0, 0.0, 1.0, src),
        slip=_slip(cond.get("slip", [1.0, 1.0]), src),
        slip_period=_number(cond, "slip_period", 1.0, 0.01, 1e6, src),
        actuator_latency=_number(cond, "actuator_latency", 0.0, 0.0, MAX_ACTUATOR_LATENCY_S,
                                 src),
    )
    return Field(lettuce=lettuce, weeds=weeds, start=start, conditions=conditions,
                 name=_name(doc.get("name"), name, src))


def load_field(path: str | Path) -> Field:
    """Read and validate a field file (YAML); FieldError names the file and the key (also for
    bad YAML, non-UTF-8 text, an alias bomb or nesting deeper than params.MAX_YAML_DEPTH)."""
    path = Path(path)
    return field_from_dict(read_yaml(path, "field file", FieldError), str(path), name=path.stem)


def save_field(fld: Field, path: str | Path) -> None:
    """Write a field file in the schema above (readable by ``load_field``)."""
    Path(path).write_text(yaml.safe_dump(fld.to_dict(), sort_keys=False))
