"""The discrete track commands: the only inputs an on-off crawler harvester has.

The integer values are the wire format of ``track_command`` (std_msgs/Int8) and of the CAN
command frame's mode; they never change.
"""

from __future__ import annotations

import enum


class TrackCommand(enum.IntEnum):
    """Which crawlers are driven. Paper Table 1 / eq. (9); STOP is the safety state."""

    STOP = 0  # (v_l, v_r) = (0, 0): both tracks off; never chosen by the MPC itself
    LEFT = 1  # (0, v_on): turn left, theta increases
    STRAIGHT = 2  # (v_on, v_on)
    RIGHT = 3  # (v_on, 0): turn right, theta decreases

    @property
    def tracks_on(self) -> tuple[bool, bool]:
        """(left track on, right track on)."""
        return _TRACKS[self]

    @property
    def steer(self) -> int:
        """Signed steering index u in {-1, 0, +1}: mu2* = u * (2 / D_t) (eq. 20). STOP -> 0."""
        return _STEER[self]

    @classmethod
    def from_steer(cls, u: int) -> TrackCommand:
        """The driving command for a steering index u in {-1, 0, +1}."""
        return _FROM_STEER[int(u)]

    @classmethod
    def from_tracks(cls, left_on: bool, right_on: bool) -> TrackCommand:
        return _FROM_TRACKS[(bool(left_on), bool(right_on))]


_TRACKS = {
    TrackCommand.STOP: (False, False),
    TrackCommand.LEFT: (False, True),
    TrackCommand.STRAIGHT: (True, True),
    TrackCommand.RIGHT: (True, False),
}
_FROM_TRACKS = {v: k for k, v in _TRACKS.items()}
_STEER = {TrackCommand.STOP: 0, TrackCommand.LEFT: 1, TrackCommand.STRAIGHT: 0,
          TrackCommand.RIGHT: -1}
_FROM_STEER = {1: TrackCommand.LEFT, 0: TrackCommand.STRAIGHT, -1: TrackCommand.RIGHT}


def track_toggles(a: TrackCommand, b: TrackCommand) -> int:
    """How many relays switch going from command a to command b (0, 1 or 2)."""
    (al, ar), (bl, br) = a.tracks_on, b.tracks_on
    return int(al != bl) + int(ar != br)
