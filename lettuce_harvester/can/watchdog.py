"""Command freshness watchdog, the latched e-stop and the latched track fault, all on an injected
clock (seconds)."""

from __future__ import annotations


class CommandWatchdog:
    """Expires when no fresh command was fed for ``timeout_s`` seconds (or none ever was).

    ``expired(now_s)`` is true from ``last_feed + timeout_s`` on (inclusive), so a stepped caller
    that ticks at ``deadline_s()`` sees the expiry at exactly the timeout.
    """

    def __init__(self, timeout_s: float) -> None:
        if not timeout_s > 0.0:
            raise ValueError(f"timeout_s = {timeout_s} must be > 0")
        self.timeout_s = timeout_s
        self.last_feed_s: float | None = None
        self.trips = 0  # fresh -> expired transitions
        self._was_expired = True

    def feed(self, now_s: float) -> None:
        """A fresh command arrived at ``now_s``."""
        self.last_feed_s = now_s

    def deadline_s(self) -> float | None:
        """When the watchdog expires if not fed again; None before the first feed."""
        return None if self.last_feed_s is None else self.last_feed_s + self.timeout_s

    def expired(self, now_s: float) -> bool:
        """True if there is no command younger than the timeout at ``now_s``."""
        deadline = self.deadline_s()
        out = deadline is None or now_s >= deadline
        if out and not self._was_expired:
            self.trips += 1
        self._was_expired = out
        return out

    def age_s(self, now_s: float) -> float | None:
        """Seconds since the last fresh command; None if none yet."""
        return None if self.last_feed_s is None else now_s - self.last_feed_s


class EStopLatch:
    """An e-stop that stays latched until ``reset`` while the e-stop input is released.

    ``set_input(True)`` latches at once; ``set_input(False)`` only releases the input. ``reset``
    clears the latch if the input is released and records when, so the owner can require a
    command newer than the reset before driving again.
    """

    def __init__(self) -> None:
        self.input_active = False
        self.latched = False
        self.activations = 0
        self.resets = 0
        self.refused_resets = 0
        self.reset_at_s: float | None = None

    def set_input(self, active: bool, now_s: float) -> None:
        """The e-stop input changed (or was re-published) at ``now_s``."""
        del now_s  # kept in the signature for symmetry with reset()
        if active and not self.latched:
            self.activations += 1
        self.input_active = bool(active)
        if active:
            self.latched = True

    def reset(self, now_s: float) -> bool:
        """Clear the latch; refused (False) while the e-stop input is still active."""
        if self.input_active:
            self.refused_resets += 1
            return False
        if self.latched:
            self.resets += 1
            self.latched = False
            self.reset_at_s = now_s
        return True


class FaultLatch:
    """A fault that stays latched until ``reset``, refused while its cause is still present.

    ``trip(reason)`` latches (the first reason is kept until reset); ``reset(cause_present)``
    clears it only when the owner says the cause is gone.
    """

    def __init__(self) -> None:
        self.latched = False
        self.reason = ""
        self.trips = 0
        self.resets = 0
        self.refused_resets = 0

    def trip(self, reason: str) -> bool:
        """Latch with ``reason``; True if this call latched it (it was clear)."""
        if self.latched:
            return False
        self.latched, self.reason = True, reason
        self.trips += 1
        return True

    def reset(self, cause_present: bool) -> bool:
        """Clear the latch; refused (False) while ``cause_present``."""
        if cause_present:
            self.refused_resets += 1
            return False
        if self.latched:
            self.resets += 1
            self.latched, self.reason = False, ""
        return True
