"""The bridge core: discrete track commands in, TRACK_CMD frames out, TRACK_STATUS watched.

``CanBridge`` does no waiting and reads no clock: every method takes ``now_s`` (seconds on any
monotonic clock, simulated or real). ``tick(now_s)`` reopens a faulted bus when its back-off has
elapsed, processes received frames and sends what is due; ``set_command`` / ``set_e_stop`` /
``reset_e_stop`` act at once (a change goes on the bus in the same call). A simulator steps it
faster than real time (``next_deadline_s()`` says when it next has something to do);
``runner.RealTimeRunner`` drives it on hardware.

What goes on the bus (``Cmd_Mode`` says why):

* DRIVE + the controller's command, while it is fresh (received within
  ``watchdog_periods * period_s``);
* STOP + NO_COMMAND before the first command; STOP + WATCHDOG when it is stale;
* STOP + E_STOP while the e-stop is latched, and after a reset until a command newer than the
  reset arrives;
* STOP + BUS_RECOVERY tried once before a faulted bus is closed, and after reopening until a
  command newer than the reopening arrives;
* STOP + STATUS_LOST (with ``require_status``, the default) before the first valid TRACK_STATUS
  and whenever none arrived within ``status_timeout_s`` (the ECU cannot be heard, so it may not
  hear us either), then until a command newer than the status's return arrives;
* STOP + TRACK_FAULT, latched, once the reported tracks differed from the frames for longer
  than ``mismatch_tolerance_s`` (a stuck relay, a one-way link) or the ECU reports
  RELAY_FAULT; only ``reset_faults`` clears it, refused while the cause is still present, then
  driving resumes with a command newer than the reset;
* STOP + WATCHDOG after ``require_fresh_command`` (a jump of the ROS clock seen by the node)
  until a command newer than that call arrives.

Frames go out every ``period_s`` (on a fixed grid, no drift) and at once when the frame's
content changes; each frame gets the next alive counter and its CRC.

Minimum dwell (``min_dwell_s`` > 0): a change of the driven command is held until
``min_dwell_s`` after the previous change (mechanical relay protection). STOP is never held.
Effect on tracking: the controller's switch is applied up to ``min_dwell_s`` late (extra,
unmodelled input delay) and the relays switch at most 1 / min_dwell_s times per second.
Measured with the default MPC through ``CanActuators`` (mean / max |d_lc| in mm):

=========  ===========  ===========  ===========  ===========
dwell s    0 (off)      0.08         0.2          0.4
paper      0.9 / 2.2    0.9 / 2.2    1.3 / 2.7    1.6 / 7.6
s_curve    0.7 / 2.0    0.8 / 2.0    1.6 / 8.2    2.1 / 5.7
hard       3.2 / 7.5    3.2 / 6.7    4.1 / 7.5    6.1 / 13.0
=========  ===========  ===========  ===========  ===========

Up to two control periods costs nothing; beyond that the error grows roughly with the dwell,
so a dwell needed by the relays should also go into the controller's switching penalty.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import numbers
from typing import Any

import can

from ..control.commands import TrackCommand
from .bus import BusFactory, BusManager
from .config import BridgeConfig
from .protocol import (
    CommandFrame,
    CounterCheck,
    EcuFault,
    EcuState,
    HarvesterProtocol,
    Mode,
    Rejected,
    StatusFrame,
    fault_names,
)
from .throttle import ThrottledLog
from .watchdog import CommandWatchdog, EStopLatch, FaultLatch

log = logging.getLogger(__name__)

#: Reasons a command is refused (keys of ``diagnostics()['refused.<reason>']``).
REFUSE_REASONS = ("bad_type", "nan", "not_integer", "unknown_value", "bad_stamp", "out_of_order")


def parse_command(value: object) -> TrackCommand | str:
    """A TrackCommand, or the refusal reason (one of REFUSE_REASONS) for anything else.

    Integers (and integral floats) 0..3 map to TrackCommand; bools, NaN, fractions and other
    values are refused.
    """
    if isinstance(value, TrackCommand):
        return value
    if isinstance(value, bool):
        return "bad_type"
    if isinstance(value, numbers.Integral):
        number = int(value)
    elif isinstance(value, numbers.Real):
        real = float(value)
        if math.isnan(real):
            return "nan"
        if not math.isfinite(real) or not real.is_integer():
            return "not_integer"
        number = int(real)
    else:
        return "bad_type"
    if number not in TrackCommand._value2member_map_:
        return "unknown_value"
    return TrackCommand(number)


@dataclasses.dataclass
class _Sent:
    command: TrackCommand
    mode: Mode


class CanBridge:
    """Deterministic bridge core; see the module docstring. Never raises on bus trouble."""

    def __init__(self, config: BridgeConfig | None = None, bus: BusManager | None = None,
                 protocol: HarvesterProtocol | None = None,
                 bus_factory: BusFactory | None = None,
                 estop: EStopLatch | None = None,
                 track_fault: FaultLatch | None = None) -> None:
        """``estop`` / ``track_fault``: latches owned by the caller, so that a pressed e-stop
        and a latched track fault outlive this bridge (the node keeps them across lifecycle
        transitions); new ones if None."""
        # every value re-checked here too: a config built in code is refused like a bad file
        self.config = (config or BridgeConfig()).validated("CanBridge")
        p = self.config.bridge
        self.params = p
        self.protocol = protocol or HarvesterProtocol()
        self.bus = bus or BusManager(self.config.bus, bus_factory, p.log_throttle_s)
        self.log = ThrottledLog(log, p.log_throttle_s)
        self.watchdog = CommandWatchdog(p.command_timeout_s)
        self.estop = estop if estop is not None else EStopLatch()
        self.track_fault = track_fault if track_fault is not None else FaultLatch()
        self._status_check = CounterCheck(p.max_counter_delta)

        self.requested: TrackCommand | None = None  # last accepted command
        self.requested_at_s: float | None = None
        self.last_stamp_s: float | None = None
        self.output = TrackCommand.STOP  # tracks the frames ask for
        self.mode = Mode.NO_COMMAND
        self.output_changed_at_s: float | None = None  # last change of the driven tracks
        self.dwell_held = 0  # changes delayed by the minimum dwell
        self._dwell_until_s: float | None = None
        self._drive_after_s: float | None = None  # drive again only on commands from then on
        self._hold_mode = Mode.NO_COMMAND
        self._last_sent: _Sent | None = None
        self._next_cyclic_s: float | None = None
        self._counter = 0
        self._was_up = False
        self.started_at_s: float | None = None
        self.now_s: float | None = None

        self.refused: dict[str, int] = dict.fromkeys(REFUSE_REASONS, 0)
        self.accepted_commands = 0
        self.frames_sent = 0
        self.mode_frames: dict[str, int] = {m.name: 0 for m in Mode}
        self.stop_transitions: dict[str, int] = {m.name: 0 for m in Mode if m != Mode.DRIVE}

        self.status: StatusFrame | None = None
        self.status_at_s: float | None = None
        self.status_frames = 0
        self.rx_rejected: dict[str, int] = {}
        self.foreign_command_frames = 0
        self.own_echo_frames = 0
        self.ecu_fault_frames: dict[str, int] = {
            f.name.lower(): 0 for f in EcuFault if f.name and f != EcuFault.NONE}
        self.mismatch_since_s: float | None = None
        self.mismatch_active = False
        self.mismatch_events = 0
        self.status_stale_events = 0
        self._status_stale = False

    # ------------------------------------------------------------------ inputs
    def set_command(self, command: object, now_s: float, stamp_s: float | None = None) -> bool:
        """A track command from the controller at ``now_s``; True if accepted.

        ``stamp_s`` (optional, seconds) is the command's own time stamp: one older than the
        last accepted stamp is refused as out of order. A refused command is counted and
        changes nothing (the previous command stays until the watchdog expires). An accepted
        one refreshes the watchdog and, if it changes the frame, is sent before returning.
        """
        parsed = parse_command(command)
        if not isinstance(parsed, str) and stamp_s is not None:
            if not isinstance(stamp_s, numbers.Real) or not math.isfinite(float(stamp_s)):
                parsed = "bad_stamp"
            elif self.last_stamp_s is not None and stamp_s < self.last_stamp_s:
                parsed = "out_of_order"
        if isinstance(parsed, str):
            self.refused[parsed] += 1
            self.log.report(f"command_refused_{parsed}", now_s,
                            f"refused track command {command!r} (stamp {stamp_s!r}); keeping "
                            f"{self.output.name}")
            self.tick(now_s)
            return False
        self.requested = parsed
        self.requested_at_s = now_s
        if stamp_s is not None:
            self.last_stamp_s = float(stamp_s)
        self.accepted_commands += 1
        self.watchdog.feed(now_s)
        self.tick(now_s)
        return True

    def set_e_stop(self, active: bool, now_s: float) -> None:
        """The e-stop input (True latches at once and sends STOP in this call)."""
        self.estop.set_input(bool(active), now_s)
        self.tick(now_s)

    def reset_e_stop(self, now_s: float) -> bool:
        """Clear a latched e-stop (refused while the input is active). Driving resumes with the
        first command received after the reset."""
        was = self.estop.latched
        ok = self.estop.reset(now_s)
        if ok and was:
            self.require_fresh_command(now_s, Mode.E_STOP)
        self.tick(now_s)
        return ok

    def reset_faults(self, now_s: float) -> bool:
        """Clear a latched track fault; refused (False) while the tracks still differ from the
        frames or the ECU still reports RELAY_FAULT. Driving resumes with the first command
        received after the reset."""
        was = self.track_fault.latched
        ok = self.track_fault.reset(self.mismatch_active or self._ecu_relay_fault())
        if ok and was:
            self.require_fresh_command(now_s, Mode.TRACK_FAULT)
        self.tick(now_s)
        return ok

    def require_fresh_command(self, now_s: float, mode: Mode = Mode.WATCHDOG) -> None:
        """STOP (with ``mode``) until a command received after ``now_s`` arrives, e.g. after a
        jump of the ROS clock, when commands already queued may be from the old timeline."""
        self._drive_after_s = now_s
        self._hold_mode = mode
        self.tick(now_s)

    # ------------------------------------------------------------------ stepping
    def tick(self, now_s: float) -> None:
        """Do everything due at ``now_s``: reconnect, receive, supervise, send."""
        self.now_s = now_s
        if self.started_at_s is None:
            self.started_at_s = now_s
        if not self.bus.up and self.bus.ensure_open(now_s):
            self._on_open(now_s)
        self.poll(now_s)
        self._update_output(now_s)
        self._send_due(now_s)
        self._supervise(now_s)

    def poll(self, now_s: float) -> None:
        """Process every received frame (TRACK_STATUS); count and drop the rest."""
        if not self.bus.up:
            if self._was_up:
                self._on_down(now_s)
            return
        for msg in self.bus.receive(now_s, last_words=self._last_words):
            self._on_frame(msg, now_s)
        if not self.bus.up:
            self._on_down(now_s)
        else:
            self._supervise(now_s)

    def next_deadline_s(self) -> float | None:
        """The next time ``tick`` has something to do (cyclic frame, timeouts, reconnect)."""
        if not self.bus.up:
            return self.bus.deadline_s()
        times = [self._next_cyclic_s, self._dwell_until_s]
        if self.requested is not None and self.mode == Mode.DRIVE:
            times.append(self.watchdog.deadline_s())
        if self.status_at_s is not None and not self._status_stale:
            times.append(self.status_at_s + self.params.status_timeout_s)
        if self.mismatch_since_s is not None and not self.mismatch_active:
            times.append(self.mismatch_since_s + self.params.mismatch_tolerance_s)
        valid = [t for t in times if t is not None]
        return min(valid) if valid else None

    def shutdown(self, now_s: float) -> None:
        """Send a final STOP (best effort) and close the bus."""
        if self.bus.up:
            self.bus.send(self.protocol.encode_command(TrackCommand.STOP, self._counter,
                                                       Mode.NO_COMMAND), now_s)
            self._counter = (self._counter + 1) % 16
        self.bus.close()
        self._was_up = False

    # ------------------------------------------------------------------ internals
    def _last_words(self) -> can.Message:
        msg = self.protocol.encode_command(TrackCommand.STOP, self._counter, Mode.BUS_RECOVERY)
        self._counter = (self._counter + 1) % 16
        return msg

    def _on_open(self, now_s: float) -> None:
        self._was_up = True
        self._status_check.reset()
        self._next_cyclic_s = now_s  # send at once
        if self.bus.counters["opens"] > 1:
            self._drive_after_s, self._hold_mode = now_s, Mode.BUS_RECOVERY

    def _on_down(self, now_s: float) -> None:
        self._was_up = False
        self.log.report("bridge_bus_down", now_s, "bus down: STOP until it is back and a "
                        "fresh command arrives")

    def _desired(self, now_s: float) -> tuple[TrackCommand, Mode]:
        if not self.bus.up:
            return TrackCommand.STOP, Mode.BUS_RECOVERY
        if self.estop.latched:
            return TrackCommand.STOP, Mode.E_STOP
        if self.track_fault.latched:
            return TrackCommand.STOP, Mode.TRACK_FAULT
        if self.requested is None:
            return TrackCommand.STOP, Mode.NO_COMMAND
        if self.params.require_status and not self._status_ok():
            return TrackCommand.STOP, Mode.STATUS_LOST
        if self.watchdog.expired(now_s):
            return TrackCommand.STOP, Mode.WATCHDOG
        if (self._drive_after_s is not None and self.requested_at_s is not None
                and self.requested_at_s <= self._drive_after_s):
            return TrackCommand.STOP, self._hold_mode
        return self.requested, Mode.DRIVE

    def _update_output(self, now_s: float) -> None:
        command, mode = self._desired(now_s)
        self._dwell_until_s = None
        if command != self.output and command != TrackCommand.STOP and self.params.min_dwell_s > 0:
            since = self.output_changed_at_s
            if since is not None and now_s < since + self.params.min_dwell_s:
                self._dwell_until_s = since + self.params.min_dwell_s
                self.dwell_held += 1
                return  # keep the current output (and mode) until the dwell has elapsed
        if mode != self.mode and mode != Mode.DRIVE:
            self.stop_transitions[mode.name] += 1
            self.log.report(f"bridge_stop_{mode.name.lower()}", now_s,
                            f"sending STOP ({mode.name})", logging.INFO)
        if command != self.output:
            self.output_changed_at_s = now_s
        self.output, self.mode = command, mode

    def _send_due(self, now_s: float) -> None:
        if not self.bus.up:
            return
        changed = self._last_sent != _Sent(self.output, self.mode)
        due = self._next_cyclic_s is None or now_s >= self._next_cyclic_s
        if not (changed or due):
            return
        msg = self.protocol.encode_command(self.output, self._counter, self.mode)
        if not self.bus.send(msg, now_s, last_words=self._last_words):
            if not self.bus.up:
                self._on_down(now_s)
            # retry on the next period, not in a tight loop
            self._next_cyclic_s = now_s + self.params.period_s
            return
        self._counter = (self._counter + 1) % 16
        self.frames_sent += 1
        self.mode_frames[self.mode.name] += 1
        self._last_sent = _Sent(self.output, self.mode)
        period = self.params.period_s
        if due and not changed and self._next_cyclic_s is not None:
            nxt = self._next_cyclic_s + period  # fixed grid: no drift from late ticks
            self._next_cyclic_s = nxt if nxt > now_s else now_s + period
        else:
            self._next_cyclic_s = now_s + period

    def _on_frame(self, msg: can.Message, now_s: float) -> None:
        if not msg.is_rx:  # our own frame echoed (receive_own_messages)
            self.own_echo_frames += 1
            return
        decoded = self.protocol.decode(msg)
        if isinstance(decoded, Rejected):
            self._reject(decoded.reason.value, now_s, decoded.detail)
            return
        if isinstance(decoded, CommandFrame):
            self.foreign_command_frames += 1
            self._reject("unexpected", now_s, "a TRACK_CMD from another sender on the bus")
            return
        bad = self._status_check.check(decoded.counter)
        if bad is not None:
            self._reject(bad.value, now_s, f"TRACK_STATUS counter {decoded.counter}")
            return
        self.status = decoded
        self.status_at_s = now_s
        self.status_frames += 1
        for flag in EcuFault:
            if flag != EcuFault.NONE and flag.name and decoded.faults & flag:
                self.ecu_fault_frames[flag.name.lower()] += 1
        if decoded.faults:
            self.log.report("ecu_fault", now_s, f"ECU reports {fault_names(decoded.faults)} "
                            f"in state {decoded.state.name}")

    def _reject(self, reason: str, now_s: float, detail: str) -> None:
        self.rx_rejected[reason] = self.rx_rejected.get(reason, 0) + 1
        level = logging.DEBUG if reason == "unknown_id" else logging.WARNING  # shared bus
        self.log.report(f"rx_rejected_{reason}", now_s, detail, level)

    def _supervise(self, now_s: float) -> None:
        timeout = self.params.status_timeout_s
        ref = self.status_at_s if self.status_at_s is not None else self.started_at_s
        stale = ref is None or now_s - ref >= timeout
        if stale and not self._status_stale:
            self.status_stale_events += 1
            self.log.report("status_stale", now_s, f"no valid TRACK_STATUS for {timeout} s"
                            + ("; sending STOP" if self.params.require_status else ""))
        if (self._status_stale and not stale and self.params.require_status
                and self.status_stale_events > 0):
            # the ECU is heard again: drive only on a command received from now on
            self._drive_after_s, self._hold_mode = now_s, Mode.STATUS_LOST
        self._status_stale = stale
        if not stale and self._ecu_relay_fault():
            self._trip_fault(now_s, "ECU reports RELAY_FAULT")
        # compare with what the last frame on the bus asked for: while the bus is down the ECU
        # has been told nothing new (its own watchdog opens the relays)
        sent = self._last_sent.command if self._last_sent is not None else None
        if stale or self.status is None or sent is None or not self.bus.up:
            self.mismatch_since_s = None
            self.mismatch_active = False
            return
        if self.status.tracks != sent:
            if self.mismatch_since_s is None:
                self.mismatch_since_s = now_s
            if now_s - self.mismatch_since_s > self.params.mismatch_tolerance_s:
                if not self.mismatch_active:
                    self.mismatch_events += 1
                    self.log.report("track_mismatch", now_s,
                                    f"commanded {sent.name}, ECU reports "
                                    f"{self.status.tracks.name}", logging.ERROR)
                self.mismatch_active = True
                self._trip_fault(now_s, f"tracks {self.status.tracks.name} while commanded "
                                        f"{sent.name} for more than "
                                        f"{self.params.mismatch_tolerance_s} s")
        else:
            self.mismatch_since_s = None
            self.mismatch_active = False

    def _status_ok(self) -> bool:
        """A valid TRACK_STATUS arrived within ``status_timeout_s``."""
        return self.status is not None and not self._status_stale

    def _ecu_relay_fault(self) -> bool:
        return self._status_ok() and self.status is not None and \
            self.status.state == EcuState.RELAY_FAULT

    def _trip_fault(self, now_s: float, reason: str) -> None:
        if self.track_fault.trip(reason):
            self.log.report("track_fault", now_s, f"track fault latched ({reason}): STOP until "
                            "faults are reset", logging.ERROR)
            self._update_output(now_s)
            self._send_due(now_s)

    # ------------------------------------------------------------------ outputs
    @property
    def status_stale(self) -> bool:
        """True when no valid TRACK_STATUS arrived within ``status_timeout_s``."""
        return self._status_stale

    @property
    def tracks_state(self) -> TrackCommand | None:
        """What the ECU reports the tracks really do; None while the status is stale."""
        if self.status is None or self._status_stale:
            return None
        return self.status.tracks

    def diagnostics(self) -> dict[str, Any]:
        """Counters and state as a flat dict of scalars (for a DiagnosticArray).

        ``level`` is 0 OK / 1 WARN / 2 ERROR, ``message`` says why.
        """
        now = self.now_s
        problems_error: list[str] = []
        problems_warn: list[str] = []
        if not self.bus.up:
            problems_error.append("bus down")
        if self.track_fault.latched:
            problems_error.append(f"track fault latched: {self.track_fault.reason}")
        if self.mismatch_active:
            problems_error.append("tracks differ from command")
        st = self.status
        if st is not None and not self._status_stale and st.state == EcuState.RELAY_FAULT:
            problems_error.append("ECU relay fault")
        if self.estop.latched:
            problems_warn.append("e-stop latched")
        if self.mode == Mode.WATCHDOG:
            problems_warn.append("command stale (watchdog)")
        if self._status_stale:
            problems_warn.append("status stale" + (" (STOP)" if self.params.require_status
                                                   else ""))
        if self.bus.error_passive:
            problems_warn.append("bus error-passive")
        if st is not None and not self._status_stale and st.state == EcuState.WATCHDOG_STOP:
            problems_warn.append("ECU watchdog stop")
        level = 2 if problems_error else 1 if problems_warn else 0
        out: dict[str, Any] = {
            "level": level,
            "message": "; ".join(problems_error + problems_warn) or "ok",
            "output": self.output.name,
            "mode": self.mode.name,
            "requested": self.requested.name if self.requested is not None else "",
            "command_age_s": self.watchdog.age_s(now) if now is not None else None,
            "accepted_commands": self.accepted_commands,
            "refused_commands": sum(self.refused.values()),
            "e_stop_latched": self.estop.latched,
            "e_stop_input": self.estop.input_active,
            "e_stop_activations": self.estop.activations,
            "watchdog_trips": self.stop_transitions[Mode.WATCHDOG.name],
            "dwell_held_ticks": self.dwell_held,
            "frames_sent": self.frames_sent,
            "tracks_state": self.tracks_state.name if self.tracks_state is not None else "",
            "status_stale": self._status_stale,
            "status_stale_events": self.status_stale_events,
            "status_frames": self.status_frames,
            "status_age_s": (now - self.status_at_s) if now is not None
            and self.status_at_s is not None else None,
            "ecu_state": st.state.name if st is not None else "",
            "ecu_faults": fault_names(st.faults) if st is not None else "",
            "ecu_rejected_frames": st.rejected_frames if st is not None else 0,
            "mismatch_active": self.mismatch_active,
            "track_fault_latched": self.track_fault.latched,
            "track_fault_reason": self.track_fault.reason,
            "track_fault_trips": self.track_fault.trips,
            "track_fault_resets_refused": self.track_fault.refused_resets,
            "mismatch_events": self.mismatch_events,
            "rx_rejected": sum(self.rx_rejected.values()),
            "foreign_command_frames": self.foreign_command_frames,
        }
        out.update({f"refused.{k}": v for k, v in self.refused.items()})
        out.update({f"mode_frames.{k}": v for k, v in self.mode_frames.items()})
        out.update({f"stop_transitions.{k}": v for k, v in self.stop_transitions.items()})
        out.update({f"rx_rejected.{k}": v for k, v in self.rx_rejected.items()})
        out.update({f"ecu_fault_frames.{k}": v for k, v in self.ecu_fault_frames.items()})
        out.update(self.bus.diagnostics())
        return out
