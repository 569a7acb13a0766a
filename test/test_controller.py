"""Receding-horizon controller: defined behaviour for every awkward input."""

from __future__ import annotations

import gc
import math
import time

import numpy as np
import pytest

from lettuce_harvester.control.commands import TrackCommand
from lettuce_harvester.control.controller import RowController
from lettuce_harvester.control.detections import Detections
from lettuce_harvester.control.geometry import Pose
from lettuce_harvester.control.kinematics import advance
from lettuce_harvester.control.mpc import MpcParams

START = Pose(0.3, -1.35, 0.0)


def test_nothing_visible_drives_on_then_stops_at_the_end_of_the_row() -> None:
    c = RowController(MpcParams(max_blind_distance_m=0.2))
    pose, statuses = START, []
    for k in range(200):
        out = c.step(0.04 * k, pose, Detections(0.04 * k, np.zeros((0, 2))))
        statuses.append(out.status)
        if out.command == TrackCommand.STOP:
            break
        pose = advance(pose, out.command, 0.04, 1.35, 0.06)
    assert statuses[0] == "blind"
    assert out.status == "end_of_row" and out.command == TrackCommand.STOP
    assert 0.19 <= pose.y - START.y <= 0.25  # stopped after ~0.2 m of blind travel


@pytest.mark.parametrize("cost", ["reference", "crossing"])
def test_a_head_to_the_right_turns_right(cost: str) -> None:
    """Without a switching penalty the plan turns right at once, then back left to straighten
    over the head. (With a penalty it may wait: turning later costs no more switches.) The
    crossing cost's first input is held one control period only (mpc.first_input): without
    a penalty it is a free 40 ms trim of the crossing, so there the first *step-long* input
    (u[1], held for the rest of the first step and the next) is the right turn."""
    c = RowController(MpcParams(switch_penalty=0.0, cost=cost))
    for k in range(10):  # confirmation takes confirm_hits frames
        out = c.step(0.04 * k, START, Detections(0.04 * k, np.array([[0.06, 1.2]])))
    assert out.status == "tracking" and out.plan is not None and out.plan.result.optimal
    u = out.plan.u if cost == "reference" else out.plan.u[1:]
    if cost == "reference":
        assert out.command == TrackCommand.RIGHT
    turns = [int(v) for v in u if v != 0]
    assert turns[0] == -1 and 1 in turns


def test_non_finite_detections_are_counted_not_used() -> None:
    c = RowController()
    c.step(0.0, START, Detections(0.0, np.array([[np.nan, 1.0], [0.0, np.inf]])))
    assert c.stats.nonfinite_detections == 2 and c.tracker.tracks == []


def test_non_finite_or_sideways_pose_stops() -> None:
    c = RowController()
    assert c.step(0.0, Pose(math.nan, 0.0, 0.0), None).command == TrackCommand.STOP
    assert c.step(0.04, Pose(0.0, 0.0, 1.6), None).status == "invalid_pose"
    assert c.stats.invalid_poses == 2


def test_detections_outside_the_window_are_counted_not_used() -> None:
    """Only the imaging range l_c x b_c counts: points behind the tip, beside the window or
    beyond its far edge (a camera with a wider view) never become heads."""
    c = RowController()
    pts = np.array([[0.0, 0.2], [0.9, 1.1], [0.05, 1.6], [-0.2, 1.0]])
    for k in range(20):
        out = c.step(0.04 * k, START, Detections(0.04 * k, pts))
    assert out.status == "blind" and out.command == TrackCommand.STRAIGHT
    assert c.tracker.tracks == [] and c.stats.outside_window == 80


def test_a_flooded_frame_uses_at_most_the_cap_and_counts_the_rest() -> None:
    """10,000 detections in one frame (a sensor fault): the tracker gets the
    tracking.max_detections_per_frame (64) nearest the tip, the rest are counted; a head near
    the tip is still tracked."""
    c = RowController()
    cap = c.tracker.params.max_detections_per_frame
    assert cap == 64
    rng = np.random.default_rng(2)
    for k in range(12):
        flood = rng.uniform([-0.1, 1.15], [0.1, 1.35], (10000, 2))  # inside the window
        pts = np.vstack((flood, [[0.05, 1.0]], [[np.nan, 1.0]]))
        out = c.step(0.04 * k, START, Detections(0.04 * k, pts))
        if k == 0:
            assert len(c.tracker.tracks) <= cap  # one new track per detection used, at most
    assert c.stats.detections == 12 * cap
    assert c.stats.detections_dropped == 12 * (10001 - cap)
    assert c.stats.nonfinite_detections == 12 and c.stats.outside_window == 0
    assert len(c.tracker.tracks) <= c.tracker.params.max_tracks
    assert out.status == "tracking" and len(out.heads) >= 1
    assert any(abs(t.x - 0.35) < 1e-6 and abs(t.y - (-1.35 + 1.0)) < 1e-6
               for t in c.tracker.confirmed())


def test_control_steps_leave_no_cyclic_garbage() -> None:
    """A step frees what it allocates by reference counting (the solve included), so the
    cyclic collector, whose collections pause the loop, has nothing to find: 300 steps with
    heads in view, a weed, a NaN and the commands in flight leave 0 objects in cycles (the
    sphere decoder's closure used to leave 41 per step)."""
    c = RowController(MpcParams(actuator_delay_s=0.08))
    heads = np.column_stack((0.3 + 0.02 * np.sin(np.arange(12)), 0.15 + 0.3 * np.arange(12)))
    pose = START

    def frame(k: int) -> Detections:
        rel = heads - [pose.x, pose.y]
        return Detections(0.04 * k, np.vstack((rel, [[0.17, 1.1], [np.nan, 1.0]])))

    for k in range(20):  # warm up: confirmation, caches of the solver's active sets
        out = c.step(0.04 * k, pose, frame(k))
        pose = advance(pose, out.command, 0.04, 1.35, 0.06)
    gc.collect()
    flags = gc.get_debug()
    gc.set_debug(gc.DEBUG_SAVEALL)
    try:
        gc.garbage.clear()
        for k in range(20, 320):
            out = c.step(0.04 * k, pose, frame(k))
            pose = advance(pose, out.command, 0.04, 1.35, 0.06)
        gc.collect()
        garbage = len(gc.garbage)
    finally:
        gc.set_debug(flags)
        gc.garbage.clear()
    assert c.stats.solves == 320 and c.stats.detections > 300
    assert garbage == 0


def test_latency_prediction_uses_the_commands_already_sent() -> None:
    """With 80 ms delay the pose is predicted over the two commands in flight."""
    c = RowController(MpcParams(actuator_delay_s=0.08))
    c._sent.extend([(0.0, TrackCommand.LEFT), (0.04, TrackCommand.LEFT)])
    pred = c._predict_over_delay(0.08, START)
    expect = advance(START, TrackCommand.LEFT, 0.08, 1.35, 0.06)
    assert np.allclose(pred, expect)
    c2 = RowController(MpcParams(actuator_delay_s=0.0))
    assert c2._predict_over_delay(0.08, START) == START


def test_solve_over_its_node_budget_is_flagged_but_not_a_deadline_miss() -> None:
    """A solve that hits its node budget returns the best sequence so far, flagged and counted
    (budget_exceeded); a node budget is deterministic and bounds the time, so it is no
    deadline miss and no timing dependence (timed_out)."""
    c = RowController(MpcParams())
    c._planner.solver.max_nodes = 1
    for k in range(12):
        out = c.step(0.04 * k, START, Detections(0.04 * k, np.array([[0.05, 1.0], [-0.04, 1.3]])))
    assert c.stats.solves == 12
    assert c.stats.budget_exceeded >= 1 and c.stats.timed_out == 0
    # only a solve longer than the period (a loaded machine) is a deadline miss, never the
    # node budget
    late = sum(ms > 1000.0 * c.mpc.control_period_s for ms in c.stats.solve_ms)
    assert c.stats.deadline_misses == late
    assert out.command in (TrackCommand.LEFT, TrackCommand.STRAIGHT, TrackCommand.RIGHT)


def test_enumeration_in_the_loop_keeps_the_time_budget() -> None:
    """mpc.time_budget_s reaches every solver: enumeration at N = 16 (about 0.6 s per full
    solve) with a 1 ms budget returns a flagged, counted best-so-far command at once."""
    c = RowController(MpcParams(solver="enumeration", horizon_steps=16, time_budget_s=0.001))
    t0 = time.perf_counter()
    for k in range(10):
        out = c.step(0.04 * k, START, Detections(0.04 * k, np.array([[0.05, 1.0]])))
    assert time.perf_counter() - t0 < 2.0  # 10 steps; a full solve each would take ~6 s
    assert c.stats.solves == 10 and c.stats.budget_exceeded == 10 == c.stats.timed_out
    assert c.stats.deadline_misses == 10 and not out.plan.result.optimal
    assert out.command in (TrackCommand.LEFT, TrackCommand.STRAIGHT, TrackCommand.RIGHT)


def test_on_off_laws_steer_to_the_nearest_head() -> None:
    for policy, expect in (("onoff", TrackCommand.RIGHT), ("onoff-deadband", TrackCommand.RIGHT)):
        c = RowController(MpcParams(policy=policy))
        for k in range(10):
            out = c.step(0.04 * k, START, Detections(0.04 * k, np.array([[0.06, 1.2]])))
        assert out.command == expect
    c = RowController(MpcParams(policy="onoff-deadband"))
    for k in range(10):
        out = c.step(0.04 * k, START, Detections(0.04 * k, np.array([[0.02, 1.2]])))
    assert out.command == TrackCommand.STRAIGHT  # within b_h / 2 = 25 mm


def _drive_row(c: RowController, heads: np.ndarray, steps: int = 3000) -> tuple[list[str], Pose]:
    """Closed loop on the nominal model with an ideal camera of the controller's window."""
    from lettuce_harvester.control.geometry import field_to_vehicle

    pose, statuses = START, []
    for k in range(steps):
        rel = field_to_vehicle(heads, pose)
        seen = rel[c.window.contains(rel, c.vehicle)]
        out = c.step(0.04 * k, pose, Detections(0.04 * k, seen))
        statuses.append(out.status)
        if out.command == TrackCommand.STOP:
            break
        pose = advance(pose, out.command, 0.04, 1.35, 0.06)
    return statuses, pose


def test_heads_in_view_that_the_gate_refuses_stop_the_vehicle_row_lost() -> None:
    """Never drive blind over plants: the row jumps 10 cm sideways on the spacing grid, and a
    gate too tight to follow (gate 5 cm, wide gate 6 cm) refuses those heads. With heads in
    view and none accepted, the controller STOPs (row_lost) within max_lost_distance_m
    instead of following its old line into the crop for max_blind_distance_m."""
    from lettuce_harvester.control.row_gate import RowGateParams

    y = 0.15 + 0.30 * np.arange(14)
    x = np.where(y > 2.0, 0.40, 0.30)
    c = RowController(MpcParams(max_lost_distance_m=0.10, max_blind_distance_m=1.5),
                      gate=RowGateParams(gate_m=0.05, wide_gate_m=0.06))
    statuses, pose = _drive_row(c, np.column_stack((x, y)))
    assert statuses[-1] == "row_lost", statuses[-5:]
    tip_y = pose.y + 0.93
    first_refused = float(y[y > 2.0][0])
    assert tip_y < first_refused  # stopped before driving over the refused head
    assert c.stats.row_lost_steps == 1


def test_the_same_step_is_followed_with_the_default_gate() -> None:
    """With the default gate the 10 cm step on the spacing grid is the row: harvested."""
    y = 0.15 + 0.30 * np.arange(14)
    x = np.where(y > 2.0, 0.40, 0.30)
    c = RowController()
    statuses, _ = _drive_row(c, np.column_stack((x, y)))
    assert "row_lost" not in statuses and statuses[-1] == "end_of_row"
