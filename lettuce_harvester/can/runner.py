"""Drive a ``CanBridge`` in real time: one thread ticks it at its deadlines on a monotonic clock.

Inputs (``set_command``, ``set_e_stop``, ``reset_e_stop``) run in the caller's thread under the
lock, so a changed command is on the bus before the call returns (no wake-up latency); the
thread only does the cyclic frames, timeouts, reconnects and receiving (at least every
``poll_interval_s``). The ROS node and ``lettuce-harvester can send`` use this.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from types import TracebackType
from typing import Any

from ..control.commands import TrackCommand
from .bridge import CanBridge


class RealTimeRunner:
    """A thread stepping ``bridge.tick(clock())``; thread-safe inputs and diagnostics."""

    def __init__(self, bridge: CanBridge, clock: Callable[[], float] = time.monotonic,
                 poll_interval_s: float = 0.005, rt_priority: int | None = None) -> None:
        """``rt_priority``: SCHED_FIFO priority 1..99 for the thread (Linux; needs root or
        CAP_SYS_NICE; a refusal is recorded in ``rt_priority_error``, not raised), None = the
        normal scheduler. ``poll_interval_s``: longest sleep between receive checks, s."""
        if not poll_interval_s > 0.0:
            raise ValueError(f"poll_interval_s = {poll_interval_s} must be > 0")
        if rt_priority is not None and not 1 <= rt_priority <= 99:
            raise ValueError(f"rt_priority = {rt_priority} must be in [1, 99] or None")
        self.rt_priority = rt_priority
        self.rt_priority_error = ""
        self.bridge = bridge
        self.clock = clock
        self.poll_interval_s = poll_interval_s
        self._cond = threading.Condition()
        self._stop = False
        self._thread: threading.Thread | None = None
        self.loop_errors = 0
        self.last_loop_error = ""

    # ------------------------------------------------------------------ life cycle
    def start(self) -> RealTimeRunner:
        """Start the thread (opens the bus and sends the first STOP at once)."""
        if self._thread is not None:
            return self
        self._stop = False
        with self._cond:
            self.bridge.tick(self.clock())
        self._thread = threading.Thread(target=self._loop, name="can-bridge", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 1.0) -> None:
        """Stop the thread, send a final STOP and close the bus."""
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout_s)
            self._thread = None
        with self._cond:
            self.bridge.shutdown(self.clock())

    def __enter__(self) -> RealTimeRunner:
        return self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()

    def _set_priority(self) -> None:
        if self.rt_priority is None:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.rt_priority))
        except (AttributeError, OSError) as exc:  # not Linux, or not permitted
            self.rt_priority_error = repr(exc)

    def _loop(self) -> None:
        self._set_priority()  # pid 0 = this thread on Linux
        with self._cond:
            while not self._stop:
                now = self.clock()
                try:
                    self.bridge.tick(now)
                except Exception as exc:
                    self.loop_errors += 1
                    self.last_loop_error = repr(exc)
                deadline = self.bridge.next_deadline_s()
                wait = self.poll_interval_s
                if deadline is not None:
                    wait = min(wait, max(0.0, deadline - self.clock()))
                if wait > 0.0:
                    self._cond.wait(wait)

    # ------------------------------------------------------------------ inputs / outputs
    def set_command(self, command: object, stamp_s: float | None = None) -> bool:
        """Hand a command to the bridge now; a change is sent before this returns."""
        with self._cond:
            ok = self.bridge.set_command(command, self.clock(), stamp_s)
            self._cond.notify_all()
            return ok

    def set_e_stop(self, active: bool) -> None:
        """The e-stop input; True latches and sends STOP before returning."""
        with self._cond:
            self.bridge.set_e_stop(active, self.clock())
            self._cond.notify_all()

    def reset_e_stop(self) -> bool:
        """Clear a latched e-stop (refused while the input is active)."""
        with self._cond:
            ok = self.bridge.reset_e_stop(self.clock())
            self._cond.notify_all()
            return ok

    def diagnostics(self) -> dict[str, Any]:
        """The bridge's diagnostics plus the runner's own error count."""
        with self._cond:
            out = self.bridge.diagnostics()
        out["runner.loop_errors"] = self.loop_errors
        out["runner.last_loop_error"] = self.last_loop_error
        out["runner.rt_priority_error"] = self.rt_priority_error
        return out

    @property
    def tracks_state(self) -> TrackCommand | None:
        """What the ECU reports (None while stale)."""
        with self._cond:
            return self.bridge.tracks_state
