"""Actuators over the real protocol: bridge -> python-can virtual bus -> actuator-ECU emulator.

``CanActuators`` implements the ``Actuators`` protocol of ``sim.actuators``: ``send`` hands the
command to a ``CanBridge``; ``segments`` steps the bridge and an ``EcuEmulator`` on simulated
time up to the end of the span (event-driven: every cyclic frame, status frame, relay switch
and timeout is stepped at its exact time; ``max_step_s`` adds a fixed sub-step) and reads back
when the emulated relays really switched. Frames cross a ``can.Bus(interface="virtual")`` with
a private channel, so several instances in one process never hear each other.

With no faults and ``switching_delay_s = 0`` the segments are identical to
``DirectActuators(0.0)`` for commands sent once per ``segments`` span (the simulator's
pattern), so the closed loop gives the same result as the direct path. Bus latency is zero in
simulated time; the relay delay is ``EcuParams.switching_delay_s``. ``faults`` (a live
``CanFaults``) injects frame loss, CRC corruption, send errors, bus-off, or a dead bridge.
"""

from __future__ import annotations

import logging
import uuid
from collections import deque

from ..can.bridge import CanBridge
from ..can.bus import open_bus
from ..can.config import BridgeConfig, BridgeParams, BusParams, EcuConfig, EcuParams
from ..can.ecu_emulator import EcuEmulator
from ..can.faults import CanFaults, FaultInjectingBus
from ..can.protocol import HarvesterProtocol
from ..control.commands import TrackCommand
from .actuators import drain_segments

log = logging.getLogger(__name__)

#: Times closer than this are one instant (``t + dt`` and ``(k + 1) * dt`` differ by ulps), s.
SAME_INSTANT_S = 1e-9


class CanActuators:
    """The simulated vehicle's tracks behind the CAN bridge and the ECU emulator."""

    def __init__(self, bridge_params: BridgeParams | None = None,
                 ecu_params: EcuParams | None = None, channel: str | None = None,
                 max_step_s: float | None = None,
                 faults: CanFaults | None = None) -> None:
        """``channel``: virtual bus name (default: a unique one); ``max_step_s``: optional
        fixed sub-step in seconds on top of the event-driven stepping (None = events only)."""
        if max_step_s is not None and not max_step_s > 0.0:
            raise ValueError(f"max_step_s = {max_step_s} must be > 0 or None")
        self.channel = channel or f"lettuce-sim-{uuid.uuid4().hex}"
        bus = BusParams(interface="virtual", channel=self.channel)
        self.faults = faults or CanFaults()
        protocol = HarvesterProtocol()
        self.bridge = CanBridge(
            BridgeConfig(bus=bus, bridge=bridge_params or BridgeParams()), protocol=protocol,
            bus_factory=lambda p: FaultInjectingBus(open_bus(p), self.faults))
        self.ecu = EcuEmulator(EcuConfig(bus=bus, ecu=ecu_params or EcuParams()),
                               protocol=protocol)
        self.max_step_s = max_step_s
        self.t_s: float | None = None  # simulated time both are stepped to
        self._current = TrackCommand.STOP
        self._read = 0  # transitions already turned into segments
        self._ecu_log: deque[tuple[float, TrackCommand]] = deque()

    # ------------------------------------------------------------------ Actuators protocol
    def send(self, t_s: float, command: TrackCommand) -> None:
        """The controller's command at ``t_s`` (seconds) goes to the bridge at once."""
        self._advance(t_s)
        now = self.t_s if self.t_s is not None else t_s
        if not self.faults.bridge_dead:
            self.bridge.set_command(command, now, stamp_s=t_s)
        self.ecu.tick(now)
        if not self.faults.bridge_dead:
            self.bridge.poll(now)

    def segments(self, t0_s: float, t1_s: float) -> list[tuple[float, TrackCommand]]:
        """(duration_s, command the relays obeyed) pieces covering [t0_s, t1_s] in order."""
        self._advance(t1_s)
        new = self.ecu.transitions[self._read:]
        self._read = len(self.ecu.transitions)
        self._ecu_log.extend(new)
        out, self._current = drain_segments(self._ecu_log, self._current, t0_s, t1_s,
                                            SAME_INSTANT_S)
        return out

    @property
    def current(self) -> TrackCommand:
        """What the tracks obeyed at the end of the last ``segments`` span."""
        return self._current

    # ------------------------------------------------------------------ stepping
    def _step_at(self, t_s: float) -> None:
        self.ecu.tick(t_s)
        if not self.faults.bridge_dead:
            self.bridge.tick(t_s)
        self.ecu.tick(t_s)
        if not self.faults.bridge_dead:
            self.bridge.poll(t_s)

    def _advance(self, t_s: float) -> None:
        """Step bridge and ECU through every event up to and including ``t_s``."""
        if self.t_s is None:
            self.t_s = t_s
            if not self.faults.bridge_dead:
                self.bridge.tick(t_s)  # bus open before the ECU's first status frame
            self._step_at(t_s)
            return
        while True:
            times = [self.ecu.next_deadline_s()]
            if not self.faults.bridge_dead:
                times.append(self.bridge.next_deadline_s())
            if self.max_step_s is not None:
                times.append(self.t_s + self.max_step_s)
            ahead = [x for x in times if x is not None and x > self.t_s]
            nxt = min(ahead) if ahead else None
            if nxt is None or nxt > t_s:
                break
            self.t_s = nxt
            self._step_at(nxt)
        if t_s > self.t_s:
            self.t_s = t_s
            self._step_at(t_s)

    def close(self) -> None:
        """Close both virtual buses."""
        self.bridge.bus.close()
        self.ecu.bus.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception as exc:
            log.debug("closing CanActuators failed: %s", exc)
