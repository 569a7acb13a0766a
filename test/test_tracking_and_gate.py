"""Head tracker and row gate: spurious blobs die, heads persist, weeds off the row are refused."""

from __future__ import annotations

import numpy as np
import pytest

from lettuce_harvester.control.geometry import Pose
from lettuce_harvester.control.row_gate import RowGate, RowGateParams, fit_row
from lettuce_harvester.perception.tracking import HeadTracker, Track, TrackingParams

POSE = Pose(0.0, 0.0, 0.0)


def test_a_head_seen_every_frame_is_confirmed_and_smoothed() -> None:
    rng = np.random.default_rng(0)
    tr = HeadTracker(TrackingParams(confirm_hits=5))  # hit every frame
    for k in range(40):
        tr.update(0.04 * k, np.array([[0.3, 1.1]]) + rng.normal(0, 0.005, 2), POSE)
    (t,) = tr.confirmed()
    assert abs(t.x - 0.3) < 0.003 and abs(t.y - 1.1) < 0.003 and t.hits == 40


def test_spurious_blobs_never_confirm() -> None:
    """One blob uniform in the window in 30 % of 2000 frames (the `noisy` rows' rate): none
    becomes a head, because it does not recur at one place frame after frame."""
    rng = np.random.default_rng(1)
    tr = HeadTracker()
    ever = 0
    for k in range(2000):
        pts = rng.uniform([-0.15, 0.93], [0.15, 1.35], (1, 2)) if rng.random() < 0.3 else \
            np.zeros((0, 2))
        tr.update(0.04 * k, pts, POSE)
        ever += len(tr.confirmed())
    assert ever == 0


def test_vehicle_motion_is_compensated() -> None:
    """The same ground point seen from a moving vehicle stays one track."""
    tr = HeadTracker()
    head = np.array([0.3, 1.5])
    for k in range(20):
        pose = Pose(0.3, 0.01 * k, 0.0)
        tr.update(0.04 * k, head[None, :] - [pose.x, pose.y], pose)
    assert len(tr.tracks) == 1 and tr.tracks[0].hits == 20


def test_non_finite_detections_are_dropped_and_counted() -> None:
    tr = HeadTracker()
    tr.update(0.0, np.array([[np.nan, 1.0], [0.1, np.inf], [0.0, 1.0]]), POSE)
    assert tr.rejected_nonfinite == 2 and len(tr.tracks) == 1


def test_a_frame_uses_at_most_the_cap_nearest_first() -> None:
    """Beyond max_detections_per_frame the nearest ahead (lowest y) are used, in the frame's
    order, ties in the frame's order; the rest are counted."""
    tr = HeadTracker(TrackingParams(max_detections_per_frame=5, assoc_radius_m=0.01))
    y = np.array([1.9, 1.0, 1.5, 1.1, 1.1, 1.3, 1.1, 1.2, 1.1])
    tr.update(0.0, np.column_stack((0.1 * np.arange(9), y)), POSE)
    assert [(round(t.x, 3), t.y) for t in tr.tracks] == [
        (0.1, 1.0), (0.3, 1.1), (0.4, 1.1), (0.6, 1.1), (0.8, 1.1)]
    assert tr.dropped_over_cap == 4
    tr.update(0.04, np.array([[0.0, 1.0], [np.nan, 1.0]]), POSE)  # under the cap: all used
    assert tr.dropped_over_cap == 4 and tr.rejected_nonfinite == 1


def test_tracks_are_bounded_under_a_flood_with_a_tiny_gate() -> None:
    """With a 1 mm gate nothing merges: a flood would pile up tracks; the weakest beyond
    max_tracks go (counted), a confirmed head stays."""
    rng = np.random.default_rng(4)
    tr = HeadTracker(TrackingParams(assoc_radius_m=0.001, confirm_hits=3, max_tracks=20))
    for k in range(30):
        pts = np.vstack(([0.0, 1.0], rng.uniform([-0.15, 0.9], [0.15, 1.3], (50, 2))))
        tr.update(0.04 * k, pts, POSE, lambda p: np.zeros(len(p), dtype=bool))  # none in view
        assert len(tr.tracks) <= 20
    assert tr.dropped_tracks > 0
    assert [(t.x, t.y) for t in tr.confirmed()] == [(0.0, 1.0)]


def test_duplicate_tracks_of_one_head_are_merged() -> None:
    """A blob next to a head splits its detections; the two tracks fold into one."""
    tr = HeadTracker(TrackingParams(assoc_radius_m=0.06))
    tr.update(0.0, np.array([[0.30, 1.10]]), POSE)
    tr.update(0.04, np.array([[0.30, 1.10], [0.33, 1.12]]), POSE)
    assert len(tr.tracks) == 1


def test_tracks_behind_the_tip_are_dropped() -> None:
    tr = HeadTracker(TrackingParams(drop_behind_m=0.1))
    tr.update(0.0, np.array([[0.0, 1.0], [0.0, 2.0]]), POSE)
    dropped = tr.drop_behind(lambda p: p[:, 1] - 1.2)  # tip at y = 1.2
    assert [t.y for t in dropped] == [1.0] and [t.y for t in tr.tracks] == [2.0]


def _track(i: int, x: float, y: float) -> Track:
    return Track(i, x, y, 10, 0, 0.0, 0.0, True)


def test_row_gate_refuses_off_row_plants_and_accepts_the_row() -> None:
    gate = RowGate(RowGateParams(gate_m=0.10, initial_gate_m=0.12))
    row = [_track(i, 0.30 + 0.02 * (-1) ** i, 0.15 + 0.3 * i) for i in range(6)]
    weeds = [_track(100 + i, 0.30 + 0.17 * (-1) ** i, 0.30 + 0.3 * i) for i in range(5)]
    out = gate.select(row + weeds, tip_x=0.30)
    assert [t.id for t in out] == [t.id for t in row]
    assert gate.rejected == 5


def test_row_gate_first_head_is_judged_against_the_tip_line() -> None:
    gate = RowGate(RowGateParams(initial_gate_m=0.12))
    assert gate.select([_track(1, 0.45, 0.5)], tip_x=0.30) == []
    assert [t.id for t in gate.select([_track(2, 0.35, 0.5)], tip_x=0.30)] == [2]


def test_row_gate_refuses_two_heads_closer_than_the_spacing() -> None:
    gate = RowGate(RowGateParams(min_spacing_m=0.12))
    out = gate.select([_track(1, 0.30, 0.50), _track(2, 0.33, 0.55)], tip_x=0.30)
    assert [t.id for t in out] == [1]


def test_ridge_row_fit() -> None:
    pts = np.array([[0.0, 0.0], [0.1, 1.0], [0.2, 2.0]])
    a, s = fit_row(pts)
    assert abs(a) < 1e-12 and abs(s - 0.1) < 1e-12
    _, s_ridge = fit_row(pts, slope_prior_m2=2.0)
    assert 0.0 < s_ridge < 0.1
    assert fit_row(pts[:1]) is None


# --------------------------------------------------------------------------- curved rows


def _sequential(gate: RowGate, heads: np.ndarray, tip_x: float) -> list[int]:
    """Confirm the heads one after the other, as they enter the camera window; the ids the
    gate accepted at the end."""
    tracks: list[Track] = []
    for i, (x, y) in enumerate(heads):
        tracks.append(_track(i, float(x), float(y)))
        out = gate.select(tracks[-3:], tip_x)  # the window holds the last few
    del out
    return sorted(gate._accepted)


def test_row_gate_follows_an_s_bend_a_line_cannot() -> None:
    """15 cm amplitude, 4 m wavelength, heads every 0.33 m, 5 mm jitter: every head accepted
    (the straight-line gate lost the row at the first bend)."""
    rng = np.random.default_rng(3)
    y = 0.15 + 0.33 * np.arange(24)
    x = 0.30 + 0.15 * np.sin(2 * np.pi * y / 4.0) + rng.normal(0.0, 0.005, len(y))
    assert _sequential(RowGate(), np.column_stack((x, y)), 0.30) == list(range(24))


def test_row_gate_follows_a_10_m_curve_and_still_refuses_off_row_weeds() -> None:
    y = 0.15 + 0.30 * np.arange(20)
    x = 0.30 + 10.0 - np.sqrt(100.0 - y * y)
    heads = np.column_stack((x, y))
    gate = RowGate()
    assert _sequential(gate, heads, 0.30) == list(range(20))
    weed = _track(99, float(x[-1] + 0.5 * (x[-1] - x[-2]) + 0.17), float(y[-1] + 0.15))
    assert gate.select([weed], 0.30) == [] and gate.rejected == 1


def test_row_gate_takes_a_lateral_step_on_the_spacing_grid_but_not_a_weed_off_it() -> None:
    """A replanted stretch 13 cm to the side (beyond gate_m, within wide_gate_m) is accepted
    where a plant belongs (one spacing on); a blob as far to the side half-way between two
    plants is not."""
    heads = np.column_stack((np.full(6, 0.30), 0.15 + 0.30 * np.arange(6)))
    gate = RowGate()
    _sequential(gate, heads, 0.30)
    weed = _track(50, 0.43, 1.65 + 0.15)
    assert gate.select([weed], 0.30) == []
    step = _track(51, 0.43, 1.65 + 0.30)
    assert [t.id for t in gate.select([step], 0.30)] == [51]
    assert gate.row_like_rejections([weed]) == []  # between plants: not the row's next plant


def test_row_gate_picks_the_head_beside_a_weed_and_keeps_it() -> None:
    """A weed 4 cm beside a head at nearly the same y: whichever is confirmed first, the one
    on the row ends up accepted, and it stays accepted while both keep being seen (no
    flip-flopping target)."""
    heads = np.column_stack((np.full(5, 0.30), 0.15 + 0.30 * np.arange(5)))
    for weed_first in (True, False):
        gate = RowGate()
        _sequential(gate, heads, 0.30)
        head, weed = _track(10, 0.302, 1.65), _track(11, 0.342, 1.64)
        gate.select([weed if weed_first else head], 0.30)  # confirmed first, alone
        choices = []
        for k in range(20):  # then both seen, positions jittering by a few mm
            h = _track(10, 0.302 + 0.002 * (-1) ** k, 1.65)
            w = _track(11, 0.342 - 0.002 * (-1) ** k, 1.64)
            choices.append([t.id for t in gate.select([h, w], 0.30)])
        assert all(c == [10] for c in choices), (weed_first, choices)
        assert gate.replaced == (1 if weed_first else 0)


def test_row_gate_judges_a_later_candidate_on_equal_terms() -> None:
    """A weed confirmed first holds its slot only until the head beside it is confirmed: the
    first comparison has no hysteresis, so a head nearer the row by less than
    switch_margin_m (6 vs 9 mm here) still wins; later comparisons of the same pair keep it."""
    heads = np.column_stack((np.full(6, 0.30), 0.15 + 0.30 * np.arange(6)))
    gate = RowGate()
    _sequential(gate, heads, 0.30)
    weed, head = _track(20, 0.291, 1.95), _track(21, 0.306, 1.95)
    assert [t.id for t in gate.select([weed], 0.30)] == [20]
    assert [t.id for t in gate.select([weed, head], 0.30)] == [21]
    assert all([t.id for t in gate.select([weed, head], 0.30)] == [21] for _ in range(5))


def test_row_gate_prefers_the_candidate_on_the_spacing_grid() -> None:
    """Two candidates equally far across the row: the one where the plant spacing puts the
    next plant wins over one 3 cm along the row from it, whichever comes first."""
    heads = np.column_stack((np.full(6, 0.30), 0.15 + 0.30 * np.arange(6)))
    for weed_first in (True, False):
        gate = RowGate()
        _sequential(gate, heads, 0.30)
        on_grid, off_grid = _track(30, 0.31, 1.95), _track(31, 0.29, 1.98)
        gate.select([off_grid if weed_first else on_grid], 0.30)
        assert [t.id for t in gate.select([on_grid, off_grid], 0.30)] == [30], weed_first


def test_row_gate_scores_with_the_model_that_predicted_the_row_better() -> None:
    """On a straight jittered row the line predicts the heads better than the bend, so the
    choice between close candidates is made against the line (the bend follows the jitter)."""
    rng = np.random.default_rng(3)
    y = 0.15 + 0.30 * np.arange(8)
    heads = np.column_stack((0.30 + rng.uniform(-0.008, 0.008, 8), y))
    gate = RowGate()
    _sequential(gate, heads, 0.30)
    before = gate.history_points()
    line_err, bend_err = gate._model_errors(before)
    assert line_err < bend_err


def test_row_gate_refuses_a_blob_off_the_spacing_grid_beside_the_row() -> None:
    """Once the spacing is known, a blob 7 cm beside the row where no plant belongs (a leaf of
    the last head, a weed in the row between plants: 0.23 m after a head at 0.30 m spacing)
    is refused; the same offset on the grid is a head (a plant set out of line)."""
    heads = np.column_stack((np.full(6, 0.30), 0.15 + 0.30 * np.arange(6)))
    gate = RowGate()
    _sequential(gate, heads, 0.30)
    assert gate.select([_track(40, 0.23, 1.65 + 0.23)], 0.30) == []
    assert [t.id for t in gate.select([_track(41, 0.23, 1.95)], 0.30)] == [41]


def test_blind_prediction_goes_on_along_the_tangent_not_the_parabola() -> None:
    """Heads that bend sharply at the end (the last one 8 cm aside): 1.5 m further on the
    prediction stays on the tangent continued from one spacing past the last head, instead of
    the quadratic's ever sharper turn."""
    y = 0.15 + 0.30 * np.arange(6)
    x = np.array([0.30, 0.30, 0.30, 0.30, 0.28, 0.22])
    gate = RowGate()
    _sequential(gate, np.column_stack((x, y)), 0.30)
    y_r = y[-1] + 0.30
    x_r, x_b = gate.predict(y_r), gate.predict(y_r - 0.05)
    far = gate.predict(y_r + 1.5)
    assert far == pytest.approx(x_r + 1.5 * (x_r - x_b) / 0.05)
    bend = gate.predictions(y_r + 1.5, gate.history_points())[-1]
    assert abs(far - x[-1]) < abs(bend - x[-1])


def test_row_gate_does_not_reopen_a_settled_head() -> None:
    """Once the head at a position has been accepted and passed (its track gone), a late
    candidate beside it is refused: the slot is settled."""
    heads = np.column_stack((np.full(4, 0.30), 0.15 + 0.30 * np.arange(4)))
    gate = RowGate()
    _sequential(gate, heads, 0.30)
    late = _track(77, 0.31, 0.95)  # beside the (passed) head at y = 0.95
    assert gate.select([late], 0.30) == []


def test_row_gate_follows_a_row_that_starts_at_an_angle() -> None:
    """Two heads say the row runs 0.24 m sideways per metre (an S-bend's steepest part); the
    third, on the spacing grid where that direction puts it, is accepted although a line
    pulled towards the y axis would put it 11 cm away."""
    y = np.array([0.15, 0.48, 0.81])
    heads = np.column_stack((0.30 + 0.24 * (y - 0.15), y))
    assert _sequential(RowGate(), heads, 0.30) == [0, 1, 2]
