"""The paper's two on-off comparison laws (Sec. 4.2): steer the tip to the nearest head."""

from __future__ import annotations

from .commands import TrackCommand


def law1(x_tip_m: float, x_head_m: float) -> TrackCommand:
    """Comparison approach 1: right if the tip is left of the head, left if right, else
    straight (chatters, since equality almost never holds)."""
    if x_tip_m < x_head_m:
        return TrackCommand.RIGHT
    if x_tip_m > x_head_m:
        return TrackCommand.LEFT
    return TrackCommand.STRAIGHT


def law2(x_tip_m: float, x_head_m: float, harvest_width_m: float) -> TrackCommand:
    """Comparison approach 2: law 1 with a dead band of half the harvest unit width b_h / 2."""
    half = 0.5 * harvest_width_m
    if x_tip_m + half < x_head_m:
        return TrackCommand.RIGHT
    if x_tip_m - half > x_head_m:
        return TrackCommand.LEFT
    return TrackCommand.STRAIGHT
