"""Count problems and log each kind at most once per interval (never spam logs)."""

from __future__ import annotations

import logging


class ThrottledLog:
    """``report(kind, now_s, text)`` counts every call and logs at most once per ``interval_s``.

    The logged line carries how many were suppressed since the previous line of that kind.
    """

    def __init__(self, logger: logging.Logger, interval_s: float = 5.0) -> None:
        self.logger = logger
        self.interval_s = interval_s
        self.counts: dict[str, int] = {}
        self._last_logged_s: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def report(self, kind: str, now_s: float, text: str, level: int = logging.WARNING) -> bool:
        """Count one ``kind`` event; log it unless one was logged < interval_s ago.

        True = logged."""
        self.counts[kind] = self.counts.get(kind, 0) + 1
        last = self._last_logged_s.get(kind)
        if last is not None and now_s - last < self.interval_s:
            self._suppressed[kind] = self._suppressed.get(kind, 0) + 1
            return False
        skipped = self._suppressed.pop(kind, 0)
        self._last_logged_s[kind] = now_s
        suffix = f" (+{skipped} more since last report)" if skipped else ""
        self.logger.log(level, "%s: %s%s", kind, text, suffix)
        return True
