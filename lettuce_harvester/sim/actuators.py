"""What turns a sent track command into crawler motion in the simulator.

An ``Actuators`` object receives commands (``send``) and tells, for a span of simulated time,
which command the tracks actually obeyed and for how long (``segments``), so the plant can be
integrated exactly across mid-step switches. ``DirectActuators`` is the ideal path with a pure
delay; the CAN path (bridge -> bus -> ECU emulator) implements the same protocol.
"""

from __future__ import annotations

from collections import deque
from typing import Protocol

from ..control.commands import TrackCommand


class Actuators(Protocol):
    def send(self, t_s: float, command: TrackCommand) -> None:
        """A command leaves the controller at time ``t_s`` (seconds)."""

    def segments(self, t0_s: float, t1_s: float) -> list[tuple[float, TrackCommand]]:
        """(duration_s, command obeyed) pieces covering [t0_s, t1_s] in order."""


def drain_segments(pending: deque[tuple[float, TrackCommand]], current: TrackCommand,
                   t0_s: float, t1_s: float, same_instant_s: float = 0.0
                   ) -> tuple[list[tuple[float, TrackCommand]], TrackCommand]:
    """Turn timed transitions into the (duration_s, command obeyed) pieces of [t0_s, t1_s].

    ``pending`` holds (time the tracks start obeying, command), oldest first; transitions up to
    ``t1_s`` are consumed. Times closer than ``same_instant_s`` count as one instant (stepped
    simulated clocks differ in the last bits). Returns the pieces and the command in force at
    ``t1_s``.
    """
    out: list[tuple[float, TrackCommand]] = []
    t = t0_s
    while pending and pending[0][0] <= t1_s + same_instant_s:
        t_eff, cmd = pending.popleft()
        if t_eff > t + same_instant_s:
            out.append((t_eff - t, current))
            t = t_eff
        current = cmd
    if t1_s > t:
        out.append((t1_s - t, current))
    return out, current


class DirectActuators:
    """Tracks obey each command exactly ``latency_s`` seconds after it is sent."""

    def __init__(self, latency_s: float = 0.0, initial: TrackCommand = TrackCommand.STOP) -> None:
        if latency_s < 0.0:
            raise ValueError(f"latency_s = {latency_s} must be >= 0")
        self.latency_s = latency_s
        self._current = initial
        self._pending: deque[tuple[float, TrackCommand]] = deque()  # (effective time, command)

    def send(self, t_s: float, command: TrackCommand) -> None:
        self._pending.append((t_s + self.latency_s, TrackCommand(command)))

    def segments(self, t0_s: float, t1_s: float) -> list[tuple[float, TrackCommand]]:
        out, self._current = drain_segments(self._pending, self._current, t0_s, t1_s)
        return out

    @property
    def current(self) -> TrackCommand:
        return self._current
