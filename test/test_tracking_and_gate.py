"""Head tracker and row gate: spurious blobs die, heads persist, weeds off the row are refused."""

from __future__ import annotations

import numpy as np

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
