"""Row gating: accept only heads that continue the row, so a weed or a spurious blob off the row
never becomes a waypoint the harvester steers through.

Confirmed tracks are decided in order along the row. Each is compared with the row predicted
by the heads accepted before it (a ridge-regularised line through the last ``history`` of them;
with one head, a line through it along the row axis; with none, the line through the harvest
unit tip): within ``gate_m`` (``initial_gate_m`` before the first head) it is accepted for good,
otherwise it is rejected for now and looked at again next step. Two heads closer than
``min_spacing_m`` along the row cannot both be heads: the later candidate is rejected.
A weed inside the row and within the gate cannot be told from a head by position alone: that
is the detector's job (size and shape).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..params import param
from ..perception.tracking import Track


@dataclass(frozen=True)
class RowGateParams:
    gate_m: float = param(0.10, "max lateral distance of a new head from the fitted row, m",
                          0.001, 1.0)
    initial_gate_m: float = param(0.12, "max lateral distance of the first head from the "
                                  "harvest unit tip's line, m", 0.001, 1.0)
    history: int = param(6, "accepted heads the row line is fitted to", 2, 100)
    min_spacing_m: float = param(0.12, "heads closer than this along the row are one too many, "
                                 "m", 0.0, 5.0)
    slope_prior_m2: float = param(0.5, "ridge weight pulling the fitted row direction towards "
                                  "the y axis (a few jittered heads say little about it), m^2",
                                  0.0, 100.0)


def fit_row(points: np.ndarray, slope_prior_m2: float = 0.0) -> tuple[float, float] | None:
    """Row line x = a + s * y through (n, 2) points by ridge-regularised least squares:
    min sum (x - a - s y)^2 + slope_prior_m2 * s^2. None for fewer than 2 points or no spread
    along y (and no prior)."""
    if len(points) < 2:
        return None
    y, x = points[:, 1], points[:, 0]
    ym = y.mean()
    var = float(((y - ym) ** 2).sum()) + slope_prior_m2
    if var < 1e-6:
        return None
    s = float(((y - ym) * (x - x.mean())).sum() / var)
    return float(x.mean() - s * ym), s


class RowGate:
    """Stateful gate over confirmed tracks (field frame)."""

    def __init__(self, params: RowGateParams | None = None) -> None:
        self.params = params or RowGateParams()
        self._accepted: dict[int, tuple[float, float]] = {}  # id -> last known (x, y)
        self._rejected_ids: set[int] = set()

    @property
    def rejected(self) -> int:
        """Distinct tracks rejected as off-row at least once."""
        return len(self._rejected_ids)

    def history_points(self) -> np.ndarray:
        """Accepted heads (n, 2), sorted by y, including those already passed."""
        pts = np.array(sorted(self._accepted.values(), key=lambda p: p[1])).reshape(-1, 2)
        return pts

    def row_line(self) -> tuple[float, float] | None:
        """The current row fit x = a + s * y over the last ``history`` accepted heads."""
        pts = self.history_points()
        return fit_row(pts[-self.params.history:], self.params.slope_prior_m2)

    def _predict(self, y: float, tip_x: float) -> tuple[float, float]:
        p = self.params
        pts = self.history_points()
        pts = pts[pts[:, 1] < y][-p.history:]
        line = fit_row(pts, p.slope_prior_m2)
        if line is not None:
            return line[0] + line[1] * y, p.gate_m
        if len(pts):
            return float(pts[-1, 0]), p.gate_m
        return tip_x, p.initial_gate_m

    def select(self, confirmed: list[Track], tip_x: float) -> list[Track]:
        """The accepted heads among ``confirmed`` (sorted by y); updates the gate's state."""
        p = self.params
        ordered = sorted(confirmed, key=lambda t: t.y)
        out = [t for t in ordered if t.id in self._accepted]
        for t in out:
            self._accepted[t.id] = (t.x, t.y)
        for t in ordered:
            if t.id in self._accepted:
                continue
            x_pred, gate = self._predict(t.y, tip_x)
            clash = any(abs(o.y - t.y) < p.min_spacing_m for o in out)
            if abs(t.x - x_pred) <= gate and not clash:
                self._accepted[t.id] = (t.x, t.y)
                self._rejected_ids.discard(t.id)
                out.append(t)
            else:
                self._rejected_ids.add(t.id)
        out.sort(key=lambda t: t.y)
        self._trim()
        return out

    def _trim(self) -> None:
        keep = 4 * self.params.history
        if len(self._accepted) > keep:
            for tid, _ in sorted(self._accepted.items(), key=lambda kv: kv[1][1])[:-keep]:
                del self._accepted[tid]
