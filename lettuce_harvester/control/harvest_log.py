"""Per-head harvest log: as the harvest unit tip passes each accepted head, estimate d_lc.

The controller knows where it believes each head is (the row gate's accepted heads, the
tracker's fused estimates, field frame) and where the vehicle is (odometry). When the tip
P_h (eqs. 10-11) crosses a head's y between two successive tip positions, the tip's x is
interpolated linearly at the head's y and ``d_lc = x_tip - x_head`` (signed: positive = the
harvest unit passed right of the head), exactly as the simulator's metric
(``sim.metrics.d_lc``) computes the true value from the true tip and the true head. So in
simulation the difference between the two is the controller's head-estimate error (plus the
odometry's, zero in the simulator).

Pure logic: no clock, no I/O except ``JsonlWriter`` (one JSON object per line, flushed per
record). Field frame (paper): x lateral positive right, y along the row, metres.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO

FORGET_BEHIND_M = 0.5
"""A head the tip is this far past without a crossing seen (e.g. accepted only when already
behind, or odometry that jumped) is forgotten, not logged."""


@dataclass(frozen=True)
class HarvestRecord:
    """One head passed by the harvest unit tip (field frame, metres, seconds)."""

    head_id: int
    x_m: float  # the controller's estimate of the head centre at the crossing
    y_m: float
    d_lc_m: float  # tip x minus head x when the tip reached the head's y
    t_s: float  # when (interpolated between the two tip samples)
    status: str  # "ok" (|d_lc| <= tolerance) or "off_centre"
    controller_status: str = ""  # the controller's status at the crossing (tracking ...)



@dataclass
class HarvestSummary:
    """Running totals for diagnostics."""

    count: int = 0
    off_centre: int = 0
    sum_abs_m: float = 0.0
    max_abs_m: float = 0.0

    @property
    def mean_abs_m(self) -> float:
        return self.sum_abs_m / self.count if self.count else 0.0

    def add(self, rec: HarvestRecord) -> None:
        a = abs(rec.d_lc_m)
        self.count += 1
        self.off_centre += rec.status != "ok"
        self.sum_abs_m += a
        self.max_abs_m = max(self.max_abs_m, a)


class HarvestLog:
    """Detects tip crossings of known heads and turns each into a ``HarvestRecord``.

    Call ``update(t_s, tip, heads)`` with successive tip positions (time order) and the
    accepted heads known now (id -> (x, y), the latest estimates: the whole set, so a head the
    gate gave up for a better candidate is forgotten; ``None``: unchanged since the last
    call). A head is logged once, at the first step whose segment from the previous tip to
    this one reaches its y (``y_prev < y_head <= y``); a crossing within ``min_separation_m``
    of a head already logged is the same plant under a new track id (a head re-detected as
    the tip passes it) and is skipped, counted in ``duplicates``.
    """

    def __init__(self, tolerance_m: float = 0.010, min_separation_m: float = 0.05) -> None:
        self.tolerance_m = float(tolerance_m)
        self.min_separation_m = float(min_separation_m)
        self.summary = HarvestSummary()
        self.duplicates = 0  # crossings skipped: a head already logged within min_separation_m
        self.records: list[HarvestRecord] = []
        self._recent: deque[tuple[float, float]] = deque(maxlen=16)
        self._known: dict[int, tuple[float, float]] = {}
        self._logged: set[int] = set()
        self._prev: tuple[float, float, float] | None = None  # t, x, y of the tip

    def reset_motion(self) -> None:
        """Forget the previous tip sample (a clock jump: the next sample starts afresh)."""
        self._prev = None

    def update(self, t_s: float, tip: tuple[float, float],
               heads: Mapping[int, tuple[float, float]] | None = None,
               controller_status: str = "") -> list[HarvestRecord]:
        """One tip sample; the heads passed since the previous one, in the order passed."""
        if heads is not None:  # the gate's set now: a head it gave up is no head
            self._known = {int(hid): (float(hx), float(hy)) for hid, (hx, hy) in heads.items()
                           if hid not in self._logged and math.isfinite(hx)
                           and math.isfinite(hy)}
        tx, ty = float(tip[0]), float(tip[1])
        if not (math.isfinite(tx) and math.isfinite(ty) and math.isfinite(t_s)):
            return []
        prev, self._prev = self._prev, (float(t_s), tx, ty)
        out: list[HarvestRecord] = []
        if prev is not None and ty > prev[2]:
            t0, x0, y0 = prev
            for hid, (hx, hy) in sorted(self._known.items(), key=lambda kv: kv[1][1]):
                if y0 < hy <= ty:
                    if any(math.hypot(hx - px, hy - py) < self.min_separation_m
                           for px, py in self._recent):
                        # a new track on a head just logged (re-detected as the tip passes)
                        self.duplicates += 1
                        self._logged.add(hid)
                        continue
                    f = (hy - y0) / (ty - y0)
                    d = x0 + f * (tx - x0) - hx
                    status = "ok" if abs(d) <= self.tolerance_m else "off_centre"
                    out.append(HarvestRecord(hid, hx, hy, d, t0 + f * (t_s - t0), status,
                                             controller_status))
                    self._recent.append((hx, hy))
        for hid in [h for h in self._known if h in self._logged]:
            del self._known[hid]
        for rec in out:
            self._logged.add(rec.head_id)
            self._known.pop(rec.head_id, None)
            self.summary.add(rec)
            self.records.append(rec)
        for hid in [h for h, (_, hy) in self._known.items() if hy < ty - FORGET_BEHIND_M]:
            del self._known[hid]
        if len(self._logged) > 10000:  # ids only grow: keep the set bounded on long runs
            self._logged = set(sorted(self._logged)[-1000:])
        if len(self.records) > 10000:
            del self.records[:-1000]
        return out


class JsonlWriter:
    """Appends one JSON line per record to ``path`` (created with its folder), flushed each
    time so a crash loses nothing; a failing write is counted in ``errors`` and never raised
    (the controller must not stop over its log)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.errors = 0
        self.written = 0
        self.last_error = ""
        self._fh: IO[str] | None = None
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fh = self.path.open("a", encoding="utf-8")
        except OSError as exc:
            self.errors += 1
            self.last_error = str(exc)

    def write(self, line: str) -> bool:
        if self._fh is None:
            self.errors += 1
            return False
        try:
            self._fh.write(line.rstrip("\n") + "\n")
            self._fh.flush()
        except (OSError, ValueError) as exc:
            self.errors += 1
            self.last_error = str(exc)
            return False
        self.written += 1
        return True

    def close(self) -> None:
        if self._fh is not None:
            try:
                self._fh.close()
            except OSError:
                pass
            self._fh = None
