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
        out: list[tuple[float, TrackCommand]] = []
        t = t0_s
        while self._pending and self._pending[0][0] <= t1_s:
            t_eff, cmd = self._pending.popleft()
            if t_eff > t:
                out.append((t_eff - t, self._current))
                t = t_eff
            self._current = cmd
        if t1_s > t:
            out.append((t1_s - t, self._current))
        return out

    @property
    def current(self) -> TrackCommand:
        return self._current
