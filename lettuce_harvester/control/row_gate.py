"""Row gating: accept only heads that continue the row, so a weed or a spurious blob off the row
never becomes a waypoint the harvester steers through.

Confirmed tracks are decided in order along the row (field frame, metres). Each is compared
with the row's continuation predicted by the heads accepted before it (``row_model``: a line
for straight jittered rows and a recency-weighted quadratic for bends; the nearer of the two
counts). A candidate is accepted for good when

* its lateral distance from the prediction is within ``gate_m`` (``off_grid_gate_m`` when
  the plant spacing is known and it is off the spacing grid: no plant belongs there), or
* it is within ``wide_gate_m`` and sits on the plant-spacing grid after the last head (within
  ``spacing_tolerance`` of a spacing): a lateral step of a replanted stretch, a bend sharper
  than the prediction. Weeds between heads are off the grid;

with no head accepted yet the first is judged against the harvest unit tip's line
(``initial_gate_m``). Candidates closer than ``min_spacing_m`` along the row cannot both be
heads: the one most like the row's next plant wins (``_score``: across the row, its distance
from the prediction of the model that predicted the last heads better; along it, its distance
from the plant-spacing grid; each over its expected scatter). A candidate met for the first
time is judged on equal terms (a weed confirmed a few frames before the head beside it has no
head start); after that an accepted head is only replaced by a candidate nearer by more than
``switch_margin_m`` (no flip-flopping target). Rejected tracks are looked at again next step.
``row_like_rejections`` tells the controller which refused candidates still look like the
row's next plant (on the spacing grid): heads it cannot follow.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import param
from ..perception.tracking import Track
from ..stats import median
from .row_model import (
    fit_row,
    plant_spacing,
    quadratic_prediction,
    spacing_phase,
)

__all__ = ["RowGate", "RowGateParams", "fit_row"]


@dataclass(frozen=True)
class RowGateParams:
    gate_m: float = param(0.10, "max lateral distance of a new head from the predicted row, m",
                          0.001, 1.0)
    off_grid_gate_m: float = param(0.05, "... for a candidate off the plant-spacing grid, once "
                                   "the spacing is known, m", 0.001, 1.0)
    wide_gate_m: float = param(0.16, "... for a head on the plant-spacing grid (a lateral step "
                               "or a sharp bend), m", 0.001, 1.0)
    spacing_tolerance: float = param(0.2, "a head within this fraction of a plant spacing of "
                                     "the spacing grid is on it", 0.0, 0.5)
    initial_gate_m: float = param(0.14, "max lateral distance of the first head from the "
                                  "harvest unit tip's line, m", 0.001, 1.0)
    history: int = param(6, "accepted heads the row line is fitted to", 2, 100)
    min_spacing_m: float = param(0.12, "heads closer than this along the row are one too many, "
                                 "m", 0.0, 5.0)
    switch_margin_m: float = param(0.01, "an accepted head is replaced by a candidate beside it "
                                   "only if that one is nearer the row by more than this, m",
                                   0.0, 1.0)
    slope_prior_m2: float = param(0.5, "ridge weight pulling the fitted row direction towards "
                                  "the y axis (a few jittered heads say little about it), m^2",
                                  0.0, 100.0)
    bend_history: int = param(5, "accepted heads the bend (quadratic) prediction uses", 3, 100)
    bend_memory_m: float = param(0.5, "distance over which older heads' weight in the bend "
                                 "prediction falls by e, m", 0.01, 100.0)
    curvature_sigma_per_m: float = param(2.0, "prior spread of the row's curvature (1 / radius) "
                                         "in the bend prediction, 1/m", 0.001, 100.0)
    spacing_scatter_m: float = param(0.01, "heads' scatter along the row about the plant-spacing "
                                     "grid assumed when choosing between close candidates, m",
                                     0.0001, 1.0)
    jitter_m: float = param(0.01, "heads' lateral scatter about the row assumed by the bend "
                            "prediction, m", 0.0001, 1.0)


class RowGate:
    """Stateful gate over confirmed tracks (field frame)."""

    def __init__(self, params: RowGateParams | None = None) -> None:
        self.params = params or RowGateParams()
        self._accepted: dict[int, tuple[float, float]] = {}  # id -> last known (x, y)
        self._rejected_ids: set[int] = set()
        self.replaced = 0  # accepted heads given up for a candidate nearer the row
        self.last_rejected: list[Track] = []  # refused in the last select()
        self._compared: set[tuple[int, int]] = set()  # (holder, rival) pairs judged once
        self._errors_cache: dict[bytes, tuple[tuple[float, float],
                                             tuple[float, float, float, float] | None]] = {}

    @property
    def rejected(self) -> int:
        """Distinct tracks rejected as off-row at least once."""
        return len(self._rejected_ids)

    def accepted_heads(self) -> dict[int, tuple[float, float]]:
        """Accepted heads by track id, at their last known (x, y), passed ones included (a
        copy; the harvest log reads it)."""
        return dict(self._accepted)

    def history_points(self) -> np.ndarray:
        """Accepted heads (n, 2), sorted by y, including those already passed."""
        pts = np.array(sorted(self._accepted.values(), key=lambda p: p[1])).reshape(-1, 2)
        return pts

    # -- predictions ------------------------------------------------------------------------
    def predictions(self, y: float, before: np.ndarray) -> list[float]:
        """Predicted row x at ``y`` from the accepted heads ``before`` (sorted by y): the
        line's and, with enough heads, the bend's (empty with no head)."""
        p = self.params
        if not len(before):
            return []
        line = fit_row(before[-p.history:], p.slope_prior_m2)
        out = [line[0] + line[1] * y] if line is not None else [float(before[-1, 0])]
        bend = quadratic_prediction(before[-p.bend_history:], y, p.bend_memory_m, 0.5,
                                    0.5 * p.curvature_sigma_per_m, p.jitter_m)
        if bend is not None:
            out.append(bend)
        return out

    def predict(self, y: float) -> float | None:
        """The row's x at ``y`` from every accepted head before it: the bend prediction where
        there is one (it extrapolates curvature), else the line; None with no head. Beyond
        one plant spacing (0.3 m while it is unknown) past the last head the bend is not
        extrapolated further: the row goes on along its tangent there (a quadratic
        extrapolated over a gap turns ever more sharply, and a blind vehicle would follow)."""
        pts = self.history_points()
        before = pts[pts[:, 1] < y]
        if not len(before):
            return None
        y_last = float(before[-1, 1])
        reach = plant_spacing(before[:, 1], self.params.min_spacing_m) or 0.3
        if y <= y_last + reach:
            return self.predictions(y, before)[-1]
        y_r = y_last + reach
        x_r = self.predictions(y_r, before)[-1]
        x_b = self.predictions(y_r - 0.05, before)[-1]
        return x_r + (y - y_r) * (x_r - x_b) / 0.05

    def slope_at(self, y: float) -> float:
        """The row's direction dx/dy up to ``y``: the slope of the least-squares line through
        the last ``history`` accepted heads (no prior: on a curve it is the chord's), 0 with
        fewer than two heads. Smooth on purpose: it aims the reference's end, not a head."""
        pts = self.history_points()
        line = fit_row(pts[pts[:, 1] < y + 1e-9][-max(3, self.params.history // 2):])
        return 0.0 if line is None else line[1]

    def _innovation(self, t: Track, pts: np.ndarray, tip_x: float) -> tuple[float, float]:
        """(lateral distance from the nearer prediction, its gate), metres."""
        p = self.params
        before = pts[pts[:, 1] < t.y - p.min_spacing_m] if len(pts) else pts
        preds = self.predictions(t.y, before)
        if not preds:
            return abs(t.x - tip_x), p.initial_gate_m
        d = min(abs(t.x - x) for x in preds)
        spacing = plant_spacing(before[:, 1], p.min_spacing_m)
        on_grid = spacing is not None and spacing_phase(t.y, float(before[-1, 1]),
                                                        spacing) <= p.spacing_tolerance
        if on_grid:
            return d, p.wide_gate_m
        # off the grid of a known spacing: where no plant belongs, so only a head close to
        # the row (a plant set a little out of place) is taken; weeds and blobs between
        # plants, and leaves of the last head, are not
        return d, (p.gate_m if spacing is None else min(p.gate_m, p.off_grid_gate_m))

    def _model_errors(self, before: np.ndarray) -> tuple[float, float]:
        """RMS one-step-ahead errors (m) of the line and the bend over the last ``history``
        heads of ``before``: each head predicted from the heads before it, as the gate
        predicts a candidate. inf where a model made no prediction."""
        p = self.params
        err: list[list[float]] = [[], []]
        for i in range(max(2, len(before) - p.history), len(before)):
            y = float(before[i, 1])
            preds = self.predictions(y, before[:i][before[:i, 1] < y - p.min_spacing_m])
            if len(preds) == 2:
                for k in (0, 1):
                    err[k].append(preds[k] - float(before[i, 0]))
        return tuple(float(np.sqrt(np.mean(np.square(e)))) if e else math.inf  # type: ignore
                     for e in err)

    @staticmethod
    def _score(distances: tuple[tuple[float, float], tuple[float, float]]) -> float:
        """How unlike the row's next plant a candidate is (its ``_distances``), to choose between
        close candidates
        (unitless, in standard deviations; lower is better). One criterion, so the choice
        between two candidates is consistent:

        * across the row: the distance from the prediction of the model (line or bend) that
          predicted the last heads better, over ``hypot(jitter_m, that model's RMS error)``;
          while fewer than two heads say where the row goes, from the mean of the last
          head's x and the harvest unit tip's line (the vehicle's own path as a prior);
        * along the row, once the plant spacing is known: the distance from the spacing grid
          (anchored on the median phase of the last heads) over ``hypot(spacing_scatter_m,
          the last heads' RMS distance from it)``.
        """
        (lateral, lateral_scale), (along, along_scale) = distances  # from _distances
        return math.hypot(lateral / lateral_scale, along / along_scale)

    def _distances(self, t: Track, pts: np.ndarray, tip_x: float
                   ) -> tuple[tuple[float, float], tuple[float, float]]:
        """((lateral distance, its scale), (along-row distance, its scale)), metres."""
        p = self.params
        before = pts[pts[:, 1] < t.y - p.min_spacing_m] if len(pts) else pts
        preds = self.predictions(t.y, before)
        if len(before) < 2:
            return (abs(t.x - float(np.mean([*preds, tip_x]))), p.jitter_m), (0.0, 1.0)
        # the heads' estimates move by fractions of a mm from step to step: the errors and the
        # grid are computed once per 1 mm change, not at every step
        key = np.round(before, 3).tobytes()
        cached = self._errors_cache.get(key)
        if cached is None:
            if len(self._errors_cache) >= 64:
                self._errors_cache.clear()
            cached = self._errors_cache[key] = (self._model_errors(before),
                                                 self._grid(before))
        (line_err, bend_err), grid = cached
        use_bend = len(preds) == 2 and bend_err < line_err
        err = bend_err if use_bend else line_err
        lateral = (abs(t.x - preds[-1 if use_bend else 0]),
                   math.hypot(p.jitter_m, err if math.isfinite(err) else p.jitter_m))
        if grid is None:
            return lateral, (0.0, 1.0)
        y_last, spacing, offset, scatter = grid
        k = (t.y - y_last - offset) / spacing
        return lateral, (abs(k - round(k)) * spacing, scatter)

    def _grid(self, before: np.ndarray) -> tuple[float, float, float, float] | None:
        """The plant-spacing grid after the heads ``before`` (sorted by y): (last head's y,
        spacing, the median phase offset of the last ``history`` heads, the along-row scale
        hypot(spacing_scatter_m, their RMS distance from the grid)), metres; None while the
        spacing is unknown."""
        p = self.params
        spacing = plant_spacing(before[:, 1], p.min_spacing_m)
        if spacing is None:
            return None
        y_last = float(before[-1, 1])
        k = (before[-p.history:, 1] - y_last) / spacing
        residual = (k - np.round(k)) * spacing
        offset = median(residual)
        rms = float(np.sqrt(np.mean(np.square(residual - offset))))
        return y_last, spacing, offset, math.hypot(p.spacing_scatter_m, rms)

    # -- selection --------------------------------------------------------------------------
    def select(self, confirmed: list[Track], tip_x: float) -> list[Track]:
        """The accepted heads among ``confirmed`` (sorted by y); updates the gate's state."""
        p = self.params
        ordered = sorted(confirmed, key=lambda t: t.y)
        for t in ordered:
            if t.id in self._accepted:
                self._accepted[t.id] = (t.x, t.y)
        by_id = {t.id: t for t in ordered}
        rejected: list[Track] = []
        for t in ordered:
            if t.id in self._accepted:
                continue
            pts = self.history_points()
            d, gate = self._innovation(t, pts, tip_x)
            taken = [i for i, (_, y) in self._accepted.items() if abs(y - t.y) < p.min_spacing_m]
            rivals = [by_id[i] for i in taken if i in by_id]
            if d > gate or len(rivals) < len(taken):  # off the row, or its slot is settled
                rejected.append(t)
                continue
            if rivals:
                dist = {r.id: self._distances(r, pts, tip_x) for r in (*rivals, t)}
                score = {i: self._score(dd) for i, dd in dist.items()}
                best = min(rivals, key=lambda r: score[r.id])
                # a candidate met for the first time is judged on equal terms (the first one
                # confirmed has no head start); a standing choice needs the margin to flip
                margin = (p.switch_margin_m / dist[best.id][0][1]
                          if (best.id, t.id) in self._compared else 0.0)
                self._compared.add((best.id, t.id))
                self._compared.add((t.id, best.id))
                if score[t.id] < score[best.id] - margin:
                    for r in rivals:  # the candidate is nearer the row: it is the head
                        del self._accepted[r.id]
                        self._rejected_ids.add(r.id)
                        rejected.append(r)
                    self.replaced += 1
                else:
                    rejected.append(t)
                    continue
            self._accepted[t.id] = (t.x, t.y)
            self._rejected_ids.discard(t.id)
        rejected = [t for t in rejected if t.id not in self._accepted]
        self._rejected_ids.update(t.id for t in rejected)
        self.last_rejected = rejected
        self._compared = {pair for pair in self._compared if pair[0] in by_id and pair[1] in by_id}
        self._trim()
        return [t for t in ordered if t.id in self._accepted]

    def row_like_rejections(self, tracks: list[Track]) -> list[Track]:
        """Those of ``tracks`` (refused candidates) that sit on the spacing grid after the
        last accepted head, or any when the spacing is not known yet: a row the gate could not
        follow, rather than weeds between heads."""
        p = self.params
        pts = self.history_points()
        ys = pts[:, 1]
        loose = [t for t in tracks if not len(ys) or np.abs(ys - t.y).min() >= p.min_spacing_m]
        spacing = plant_spacing(ys, p.min_spacing_m) if len(ys) else None
        if spacing is None:
            return loose  # beside an accepted head it lost to that head, else row-like
        y_last = float(ys[-1])
        return [t for t in loose if spacing_phase(t.y, y_last, spacing) <= p.spacing_tolerance]

    def _trim(self) -> None:
        keep = 4 * self.params.history
        if len(self._accepted) > keep:
            for tid, _ in sorted(self._accepted.items(), key=lambda kv: kv[1][1])[:-keep]:
                del self._accepted[tid]
