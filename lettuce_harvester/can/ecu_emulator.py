"""The crawler actuator ECU, emulated: the simulator's "hardware" behind the CAN bus.

``EcuEmulator`` receives TRACK_CMD frames and refuses a bad CRC, a repeated or skipped alive
counter, a wrong length, an inconsistent mode (each counted and flagged in the next status
frame); valid frames drive two relays that switch ``switching_delay_s`` later. Its own
watchdog opens both relays ``watchdog_timeout_s`` after the last valid frame (the time is exact,
not the tick that noticed it), and the next valid frame after that re-synchronises the counter.
It sends TRACK_STATUS every ``status_period_s`` and, if ``status_on_change``, at once when a
relay switches. Stepped with ``tick(now_s)`` (seconds) like the bridge; ``transitions`` records
exactly when the tracks changed, for ``sim.can_actuators``.
"""

from __future__ import annotations

import logging
from collections import deque
from typing import Any

from ..control.commands import TrackCommand
from .bus import BusFactory, BusManager
from .config import EcuConfig
from .protocol import (
    CommandFrame,
    CounterCheck,
    EcuFault,
    EcuState,
    HarvesterProtocol,
    Reject,
    Rejected,
)
from .throttle import ThrottledLog

log = logging.getLogger(__name__)

_FLAG_OF_REJECT = {
    Reject.BAD_CRC: EcuFault.CRC,
    Reject.REPEATED_COUNTER: EcuFault.COUNTER,
    Reject.SKIPPED_COUNTER: EcuFault.COUNTER,
    Reject.WRONG_DLC: EcuFault.DLC,
    Reject.INCONSISTENT: EcuFault.INCONSISTENT,
}


class EcuEmulator:
    """Two relays behind the TRACK_CMD / TRACK_STATUS protocol; see the module docstring."""

    def __init__(self, config: EcuConfig | None = None, bus: BusManager | None = None,
                 protocol: HarvesterProtocol | None = None,
                 bus_factory: BusFactory | None = None) -> None:
        self.config = (config or EcuConfig()).validated("EcuEmulator")
        self.params = self.config.ecu
        self.protocol = protocol or HarvesterProtocol()
        self.bus = bus or BusManager(self.config.bus, bus_factory)
        self.log = ThrottledLog(log)
        self._check = CounterCheck(self.params.max_counter_delta)

        self.state = EcuState.WAITING
        self.drive = (False, False)  # what the relays are told (after the delay)
        self.relays = (False, False)  # what the relays really do
        self.stuck: list[bool | None] = [None, None]  # fault injection: relay stuck at a value
        self._pending: deque[tuple[float, tuple[bool, bool]]] = deque()  # (effective s, drive)
        self.last_valid_s: float | None = None
        self.last_cmd_counter = 0
        self._events = EcuFault.NONE  # rejections since the last status frame
        self._status_counter = 0
        self._next_status_s: float | None = None
        self._send_status_now = False
        self.now_s: float | None = None

        self.accepted = 0
        self.rejected: dict[str, int] = {}
        self.rejected_total = 0
        self.unexpected_frames = 0
        self.watchdog_trips = 0
        self.switch_count = 0
        self.status_sent = 0
        #: (time s, tracks) every time the real relay state changed, in order.
        self.transitions: list[tuple[float, TrackCommand]] = []

    # ------------------------------------------------------------------ stepping
    @property
    def tracks(self) -> TrackCommand:
        """What the crawlers really do now."""
        return TrackCommand.from_tracks(*self.relays)

    def tick(self, now_s: float) -> None:
        """Receive, supervise, switch relays and send status at ``now_s``."""
        self.now_s = now_s
        if not self.bus.up:
            if not self.bus.ensure_open(now_s):
                self._watchdog(now_s)
                self._apply_relays(now_s)
                return
            self._next_status_s = now_s
        for msg in self.bus.receive(now_s):
            self._on_frame(msg, now_s)
        self._watchdog(now_s)
        self._apply_relays(now_s)
        self._send_status(now_s)

    def next_deadline_s(self) -> float | None:
        """The next time ``tick`` has something to do (status, relay switch, watchdog)."""
        times = [self._next_status_s, self.bus.deadline_s()]
        if self._pending:
            times.append(self._pending[0][0])
        if self.last_valid_s is not None and self.state == EcuState.ACTIVE:
            times.append(self.last_valid_s + self.params.watchdog_timeout_s)
        valid = [t for t in times if t is not None]
        return min(valid) if valid else None

    # ------------------------------------------------------------------ internals
    def _on_frame(self, msg: Any, now_s: float) -> None:
        if not msg.is_rx:  # our own frame echoed (receive_own_messages)
            return
        decoded = self.protocol.decode(msg)
        if isinstance(decoded, Rejected):
            self._reject(decoded.reason, now_s, decoded.detail)
            return
        if not isinstance(decoded, CommandFrame):
            self.unexpected_frames += 1
            self._reject(Reject.UNEXPECTED, now_s, "TRACK_STATUS from another sender")
            return
        bad = self._check.check(decoded.counter)
        if bad is not None:
            self._reject(bad, now_s, f"TRACK_CMD counter {decoded.counter}")
            return
        self.accepted += 1
        self.last_valid_s = now_s
        self.last_cmd_counter = decoded.counter
        if self.state in (EcuState.WAITING, EcuState.WATCHDOG_STOP):
            self.state = EcuState.ACTIVE
        self._schedule(now_s + self.params.switching_delay_s, (decoded.left_on, decoded.right_on))

    def _reject(self, reason: Reject, now_s: float, detail: str) -> None:
        self.rejected[reason.value] = self.rejected.get(reason.value, 0) + 1
        if reason in _FLAG_OF_REJECT:
            self.rejected_total += 1
            self._events |= _FLAG_OF_REJECT[reason]
        level = logging.DEBUG if reason == Reject.UNKNOWN_ID else logging.WARNING
        self.log.report(f"ecu_rejected_{reason.value}", now_s, detail, level)

    def _schedule(self, t_eff_s: float, drive: tuple[bool, bool]) -> None:
        self._pending.append((t_eff_s, drive))

    def _watchdog(self, now_s: float) -> None:
        if self.state != EcuState.ACTIVE or self.last_valid_s is None:
            return
        expiry = self.last_valid_s + self.params.watchdog_timeout_s
        if now_s >= expiry:
            self.state = EcuState.WATCHDOG_STOP
            self.watchdog_trips += 1
            self._check.reset()
            self._apply_relays(expiry)  # switches due before the expiry happened first
            self._pending.clear()  # a drive accepted earlier must not switch on after it
            self._schedule(expiry + self.params.switching_delay_s, (False, False))
            self.log.report("ecu_watchdog", now_s, "no valid TRACK_CMD: both relays open")

    def _apply_relays(self, now_s: float) -> None:
        while self._pending and self._pending[0][0] <= now_s:
            t_eff, drive = self._pending.popleft()
            self.drive = drive
            self._set_relays(t_eff)
        if any(s is not None for s in self.stuck):
            self._set_relays(now_s)

    def _set_relays(self, t_s: float) -> None:
        real = tuple(d if s is None else s for d, s in zip(self.drive, self.stuck, strict=True))
        relays = (bool(real[0]), bool(real[1]))
        if relays != self.relays:
            self.relays = relays
            self.switch_count += 1
            self.transitions.append((t_s, TrackCommand.from_tracks(*relays)))
            if self.params.status_on_change:
                self._send_status_now = True

    def _faults(self) -> EcuFault:
        faults = self._events
        if self.state == EcuState.WATCHDOG_STOP:
            faults |= EcuFault.WATCHDOG
        if self.relays != self.drive:
            faults |= EcuFault.RELAY
        return faults

    def _send_status(self, now_s: float) -> None:
        due = self._next_status_s is not None and now_s >= self._next_status_s
        if not (due or self._send_status_now) or not self.bus.up:
            return
        faults = self._faults()
        state = self.state
        if faults & EcuFault.RELAY:
            state = EcuState.RELAY_FAULT
        msg = self.protocol.encode_status(
            self.relays[0], self.relays[1], state, faults, self._status_counter,
            self.last_cmd_counter, self.rejected_total, self.switch_count)
        if self.bus.send(msg, now_s):
            self._status_counter = (self._status_counter + 1) % 16
            self.status_sent += 1
            self._events = EcuFault.NONE
        self._send_status_now = False
        period = self.params.status_period_s
        if due and self._next_status_s is not None:
            nxt = self._next_status_s + period
            self._next_status_s = nxt if nxt > now_s else now_s + period
        else:
            self._next_status_s = now_s + period

    def diagnostics(self) -> dict[str, Any]:
        """Counters and state as a flat dict."""
        out: dict[str, Any] = {
            "state": self.state.name, "tracks": self.tracks.name, "accepted": self.accepted,
            "rejected_total": self.rejected_total, "watchdog_trips": self.watchdog_trips,
            "switch_count": self.switch_count, "status_sent": self.status_sent,
            "unexpected_frames": self.unexpected_frames,
        }
        out.update({f"rejected.{k}": v for k, v in self.rejected.items()})
        out.update(self.bus.diagnostics())
        return out
