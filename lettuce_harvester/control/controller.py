"""The receding-horizon row controller: detections + pose in, one discrete command out.

Per control period (``step``):

1. the frame's detections (vehicle frame) are checked (non-finite rows are dropped and
   counted), moved to the field frame and fused by the head tracker;
2. the pose is predicted over the actuator latency with the commands already sent, because the
   command chosen now only takes effect then;
3. the row gate keeps the confirmed heads that continue the row; heads the (predicted) tip has
   passed are dropped;
4. the policy decides: the MPC (reference through the heads in view, exact discrete solve), or
   one of the paper's on-off laws.

Defined behaviour: nothing accepted in view -> follow the predicted row (or straight ahead)
and, after ``max_blind_distance_m`` of travel, STOP (``end_of_row``); but if heads that look
like the row's next plants are in view and the gate refuses them, STOP after
``max_lost_distance_m`` (``row_lost``): never drive blind over plants. A non-finite pose ->
STOP; a solve over its budget -> the best sequence found so far, counted as a deadline miss.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from ..perception.tracking import HeadTracker, Track, TrackingParams
from .commands import TrackCommand
from .detections import Detections
from .geometry import CameraWindow, Pose, VehicleGeometry, field_to_vehicle, tip_position
from .kinematics import advance
from .mpc import MpcParams, MpcPlanner, Plan
from .onoff_laws import law1, law2
from .row_gate import RowGate, RowGateParams


@dataclass(frozen=True)
class ControlOutput:
    """What one control step decided and why."""

    command: TrackCommand
    status: str  # tracking | blind | end_of_row | row_lost | invalid_pose
    heads: np.ndarray  # (n, 2) accepted heads ahead of the tip used this step (field frame)
    plan: Plan | None = None  # the MPC solve (None for the on-off laws and STOP)
    predicted_pose: Pose | None = None  # pose at which the command takes effect


@dataclass
class ControllerStats:
    """Counters for diagnostics (monotonic over the controller's life)."""

    steps: int = 0
    solves: int = 0
    deadline_misses: int = 0  # solve took longer than the control period or its time budget
    budget_exceeded: int = 0  # solves stopped at their node or time budget (not proven optimal)
    timed_out: int = 0  # ... at the time budget: results depend on the machine's load
    nonfinite_detections: int = 0
    outside_window: int = 0  # detections beyond the camera window (l_c x b_c), not used
    detections_dropped: int = 0  # in the window, over tracking.max_detections_per_frame
    invalid_poses: int = 0
    row_lost_steps: int = 0  # STOP because heads in view could not be accepted
    detections: int = 0
    solve_ms: list[float] = field(default_factory=list)


class RowController:
    """One harvester's controller; pure logic (no I/O, no clock: time comes in with ``step``)."""

    def __init__(self, mpc: MpcParams | None = None, vehicle: VehicleGeometry | None = None,
                 window: CameraWindow | None = None, tracking: TrackingParams | None = None,
                 gate: RowGateParams | None = None, keep_solve_times: bool = True) -> None:
        self.mpc = mpc or MpcParams()
        self.vehicle = vehicle or VehicleGeometry()
        self.window = window or CameraWindow()
        self.tracker = HeadTracker(tracking)
        self.gate = RowGate(gate)
        self.stats = ControllerStats()
        self.keep_solve_times = keep_solve_times
        self._planner = MpcPlanner(self.mpc, self.vehicle) if self.mpc.policy == "mpc" else None
        self._sent: deque[tuple[float, TrackCommand]] = deque()  # pruned in _emit
        self._blind_from_y: float | None = None
        self._lost_from_y: float | None = None

    # -- parameters -------------------------------------------------------------------------
    def set_params(self, mpc: MpcParams | None = None, vehicle: VehicleGeometry | None = None,
                   window: CameraWindow | None = None) -> None:
        """Apply new (already validated) parameters between two steps; keeps the head map."""
        self.mpc = mpc or self.mpc
        self.vehicle = vehicle or self.vehicle
        self.window = window or self.window
        self._planner = MpcPlanner(self.mpc, self.vehicle) if self.mpc.policy == "mpc" else None

    # -- the control step -------------------------------------------------------------------
    def step(self, t_s: float, pose: Pose, detections: Detections | None) -> ControlOutput:
        """Decide the command to send at time ``t_s`` for the vehicle at ``pose``."""
        self.stats.steps += 1
        if not all(math.isfinite(v) for v in pose) or abs(pose.theta) >= 0.5 * math.pi:
            self.stats.invalid_poses += 1
            return self._emit(t_s, ControlOutput(TrackCommand.STOP, "invalid_pose",
                                                 np.zeros((0, 2))))
        if detections is not None:
            self._ingest(detections, pose)
        pred = self._predict_over_delay(t_s, pose)
        d_h = self.vehicle.harvest_offset_m
        self.tracker.drop_behind(lambda pts: field_to_vehicle(pts, pred)[:, 1] - d_h)
        tip = tip_position(pred, d_h)
        accepted = self.gate.select(self.tracker.confirmed(), tip[0])
        ahead = np.array([(t.x, t.y) for t in accepted]).reshape(-1, 2)
        if len(ahead):
            rel = field_to_vehicle(ahead, pred)[:, 1] - d_h
            ahead = ahead[rel > 1e-6]
        status = "tracking" if len(ahead) else "blind"
        if len(ahead):
            self._blind_from_y = self._lost_from_y = None
        else:
            # heads in view that the gate refused but that look like the row's next plants:
            # the row went where the gate cannot follow. Never drive blind over them.
            seen = [t for t in self.gate.last_rejected  # seen now, not only remembered
                    if t.misses <= self.tracker.params.max_misses]
            refused_ahead = [t for t in self.gate.row_like_rejections(seen)
                             if self._ahead_of_tip(t, pred, d_h)]
            if refused_ahead:
                if self._lost_from_y is None:
                    self._lost_from_y = tip[1]
                if tip[1] - self._lost_from_y > self.mpc.max_lost_distance_m:
                    self.stats.row_lost_steps += 1
                    return self._emit(t_s, ControlOutput(TrackCommand.STOP, "row_lost", ahead,
                                                         predicted_pose=pred))
            else:
                self._lost_from_y = None
            if self._blind_from_y is None:
                self._blind_from_y = tip[1]
            if tip[1] - self._blind_from_y > self.mpc.max_blind_distance_m:
                status = "row_lost" if refused_ahead else "end_of_row"
                return self._emit(t_s, ControlOutput(TrackCommand.STOP, status, ahead,
                                                     predicted_pose=pred))
        if self._planner is not None:
            out = self._mpc_step(pred, ahead, status)
        else:
            out = self._law_step(pred, tip, ahead, status)
        return self._emit(t_s, out)

    @staticmethod
    def _ahead_of_tip(t: Track, pred: Pose, d_h: float) -> bool:
        return bool(field_to_vehicle(np.array([[t.x, t.y]]), pred)[0, 1] - d_h > 1e-6)

    def _ingest(self, det: Detections, pose: Pose) -> None:
        pts = np.asarray(det.points, dtype=float).reshape(-1, 2)
        at = det.pose if det.pose is not None else pose
        win, geo = self.window, self.vehicle
        # Only heads inside the imaging range l_c x b_c count (Sec. 3.3); a camera whose field
        # of view is wider reports more. Non-finite rows fail the test too: count them apart.
        finite = np.isfinite(pts).all(axis=1)
        inside = win.contains(np.where(finite[:, None], pts, 0.0), geo) & finite
        self.stats.outside_window += int((finite & ~inside).sum())
        pts = np.vstack((pts[inside], pts[~finite]))
        tr = self.tracker
        before, dropped_before = tr.rejected_nonfinite, tr.dropped_over_cap

        def in_view(points_field: np.ndarray) -> np.ndarray:
            return win.contains(field_to_vehicle(points_field, at), geo)

        # The tracker uses at most tracking.max_detections_per_frame of them, the nearest
        # ahead of the tip (a flooded frame costs a bounded time), and counts the rest.
        tr.update(det.stamp_s, pts, at, in_view)
        bad = tr.rejected_nonfinite - before
        dropped = tr.dropped_over_cap - dropped_before
        self.stats.nonfinite_detections += bad
        self.stats.detections_dropped += dropped
        self.stats.detections += len(pts) - bad - dropped

    def _predict_over_delay(self, t_s: float, pose: Pose) -> Pose:
        """The pose at t + actuator delay, driving the commands already sent (nominal model)."""
        delay = self.mpc.actuator_delay_s
        if delay <= 0.0 or not self._sent:
            return pose
        active = TrackCommand.STOP
        changes: list[tuple[float, TrackCommand]] = []
        for ts, cmd in self._sent:
            te = ts + delay
            if te <= t_s:
                active = cmd
            elif te < t_s + delay:
                changes.append((te, cmd))
        geo, cur, now = self.vehicle, pose, t_s
        for te, cmd in changes:
            cur = advance(cur, active, te - now, geo.track_gauge_m, geo.v_on_mps)
            active, now = cmd, te
        return advance(cur, active, t_s + delay - now, geo.track_gauge_m, geo.v_on_mps)

    def _u_prev(self) -> int:
        return self._sent[-1][1].steer if self._sent else 0

    def _fallback(self, tip: tuple[float, float]) -> tuple[np.ndarray, float]:
        """With no head in view: a waypoint on the predicted row (bend or line, see
        ``RowGate.predict``) at the window's far edge, and the row's slope there."""
        y = tip[1] + self.window.offset_m + self.window.length_m
        x = self.gate.predict(y)
        x_back = self.gate.predict(y - 0.1)
        if x is None or x_back is None:
            return np.zeros((0, 2)), 0.0
        return np.array([[x, y]]), (x - x_back) / 0.1

    def _mpc_step(self, pred: Pose, ahead: np.ndarray, status: str) -> ControlOutput:
        assert self._planner is not None
        slope = 0.0
        heads = ahead
        if not len(ahead):
            heads, slope = self._fallback(tip_position(pred, self.vehicle.harvest_offset_m))
        # beyond the last head in view the reference follows the row's predicted direction
        onward = self.gate.slope_at(float(heads[-1, 1])) if len(heads) else slope
        plan = self._planner.plan(pred, heads, self._u_prev(), slope, onward,
                                  heads_are_plants=bool(len(ahead)))
        st = self.stats
        st.solves += 1
        if self.keep_solve_times:
            st.solve_ms.append(plan.solve_time_ms)
        if plan.result.budget_exceeded:  # node or time budget: the best sequence found
            st.budget_exceeded += 1
        if plan.result.timed_out:
            st.timed_out += 1
        if plan.result.timed_out or plan.solve_time_ms > 1000.0 * self.mpc.control_period_s:
            st.deadline_misses += 1
        return ControlOutput(TrackCommand.from_steer(int(plan.u[0])), status, ahead, plan, pred)

    def _law_step(self, pred: Pose, tip: tuple[float, float], ahead: np.ndarray,
                  status: str) -> ControlOutput:
        if len(ahead):
            x_j = float(ahead[np.argmin(ahead[:, 1]), 0])  # the nearest head ahead
        else:
            heads, _ = self._fallback(tip)
            x_j = float(heads[0, 0]) if len(heads) else tip[0]
        if self.mpc.policy == "onoff":
            cmd = law1(tip[0], x_j)
        else:
            cmd = law2(tip[0], x_j, self.vehicle.harvest_width_m)
        return ControlOutput(cmd, status, ahead, None, pred)

    def _emit(self, t_s: float, out: ControlOutput) -> ControlOutput:
        sent = self._sent
        sent.append((t_s, out.command))
        # Keep every command still in flight plus the last one already in effect.
        horizon = t_s - self.mpc.actuator_delay_s
        while len(sent) > 2 and sent[1][0] <= horizon:
            sent.popleft()
        return out
