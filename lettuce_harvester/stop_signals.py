"""SIGINT and SIGTERM as requests to stop, never as exceptions (no rclpy).

A terminal's Ctrl-C sends SIGINT to every process of its group, and ``ros2 launch`` then sends
its own SIGINT to each node (SIGTERM, then SIGKILL, if they linger). Python's default SIGINT
handler raises ``KeyboardInterrupt`` wherever the main thread happens to be: inside
``destroy_node()``, or in the middle of the CAN bridge putting its last STOP on the bus.

``StopSignals.install()`` replaces it, before ``rclpy.init``, with a handler that only notes the
signal. rclpy's own handler (installed by ``rclpy.init``) chains to the handler it found, so a
signal still shuts the ROS context down and ends the spin (``ExternalShutdownException`` or a
normal return), but no exception is raised into the cleanup that follows, however many signals
arrive. The process then exits with 0: it stopped because it was asked to.
"""

from __future__ import annotations

import signal
from types import FrameType

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopSignals:
    """Notes SIGINT / SIGTERM (``received``) instead of raising."""

    def __init__(self) -> None:
        self.received: list[int] = []

    def install(self) -> StopSignals:
        """Handle SIGINT and SIGTERM here from now on (main thread only); returns self."""
        for sig in STOP_SIGNALS:
            signal.signal(sig, self._note)
        return self

    def _note(self, signum: int, frame: FrameType | None) -> None:
        del frame
        self.received.append(signum)

    def ignore_from_now(self) -> None:
        """Ignore SIGINT and SIGTERM for the rest of the process: call it when the cleanup is
        done. Interpreter finalisation resets every signal with a Python handler to SIG_DFL,
        so a second Ctrl-C (or launch's own SIGINT) arriving while the process is winding
        down would otherwise kill it (exit code -2: "process has died" in launch). Ignored
        signals are left ignored."""
        for sig in STOP_SIGNALS:
            signal.signal(sig, signal.SIG_IGN)

    @property
    def requested(self) -> bool:
        """A stop signal has arrived."""
        return bool(self.received)
