"""Head tracking: fuse per-frame detections into stable heads in the field (odom) frame.

Each frame's detections (vehicle frame, metres) are moved into the field frame with the pose at
the frame's stamp, so the vehicle's motion is compensated, and associated greedily to the
nearest track within a gate. A track is *confirmed* after ``confirm_hits`` hits in at least
``confirm_ratio`` of the frames it was in view for; an unconfirmed track that is missed
``max_misses`` times in a row while in view dies (spurious blobs), a confirmed one only after
``max_misses_confirmed`` (a head hidden for a while is kept). Tracks out of view are kept
until the harvest unit tip has passed them by ``drop_behind_m``.

A frame's work is bounded: at most ``max_detections_per_frame`` detections are used, those
nearest ahead of the vehicle (lowest forward coordinate; the controller passes only those inside
its window, ahead of the harvest unit tip, so these are the heads harvested next; farther ones
are seen again as they come nearer); the rest are counted (``dropped_over_cap``). So the
association's distance matrix is at most cap x tracks, and at most ``max_tracks`` tracks are
kept (the weakest dropped and counted, ``dropped_tracks``). With the default gate duplicates
merge, so tracks stay at least ``assoc_radius_m`` apart and far fewer than that in number; a
small gate under a flood of detections would otherwise pile up unconfirmed tracks that have left
the view but are not yet behind the tip.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..control.geometry import Pose, vehicle_to_field
from ..params import param


@dataclass(frozen=True)
class TrackingParams:
    """Association and life-cycle settings of the head tracker."""

    assoc_radius_m: float = param(0.02, "gate for associating a detection to a track (and "
                                  "for merging two tracks); below the distance of a weed "
                                  "beside a head, above the detection noise, m", 0.001, 1.0)
    confirm_hits: int = param(8, "hits before a track counts as a head", 1, 1000)
    confirm_ratio: float = param(0.6, "... and the share of its in-view frames it was hit in "
                                 "(a spurious blob recurring nearby by chance is not)", 0.0, 1.0)
    max_misses: int = param(3, "consecutive in-view misses that kill an unconfirmed track",
                            1, 1000)
    max_misses_confirmed: int = param(50, "consecutive in-view misses that kill a confirmed "
                                      "track", 1, 100000)
    smoothing_window: int = param(50, "hits averaged into a track's position (then EMA)",
                                  1, 100000)
    drop_behind_m: float = param(0.10, "drop a track this far behind the harvest unit tip, m",
                                 0.0, 10.0)
    max_detections_per_frame: int = param(
        64, "detections used per frame, the nearest ahead (of those inside the window); the rest "
        "are counted and dropped: bounds the step time of a flooded frame", 1, 100000)
    max_tracks: int = param(128, "tracks kept at most; beyond, the weakest (unconfirmed, fewest "
                            "hits) are dropped: bounds the association when a flood of "
                            "detections meets a small assoc_radius_m", 1, 100000)


@dataclass
class Track:
    """One head hypothesis in the field frame (metres)."""

    id: int
    x: float
    y: float
    hits: int
    misses: int
    first_seen_s: float
    last_seen_s: float
    confirmed: bool = False
    frames: int = 1  # in-view frames since first seen (hits + in-view misses)


class HeadTracker:
    """Multi-frame head tracker; deterministic, no I/O."""

    def __init__(self, params: TrackingParams | None = None) -> None:
        self.params = params or TrackingParams()
        self.tracks: list[Track] = []
        self._next_id = 1
        self.frames = 0
        self.rejected_nonfinite = 0
        self.dropped_over_cap = 0  # finite detections over max_detections_per_frame
        self.dropped_tracks = 0  # the weakest tracks over max_tracks

    def update(self, stamp_s: float, points_vehicle: np.ndarray, pose: Pose,
               in_view: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        """Add one frame. ``points_vehicle`` (n, 2) in the vehicle frame at ``pose``;
        ``in_view(points_field) -> mask`` tells which tracks the camera should have seen (for
        miss counting); without it every track counts as in view. Non-finite rows are dropped
        and counted, and so are the finite ones beyond ``max_detections_per_frame`` (the
        farthest ahead)."""
        p = self.params
        self.frames += 1
        pts = np.asarray(points_vehicle, dtype=float).reshape(-1, 2)
        finite = np.isfinite(pts).all(axis=1)
        if not finite.all():
            self.rejected_nonfinite += int((~finite).sum())
            pts = pts[finite]
        if len(pts) > p.max_detections_per_frame:
            pts = self._nearest(pts, p.max_detections_per_frame)
        field_pts = vehicle_to_field(pts, pose) if len(pts) else pts
        tracks = self.tracks
        matched_tracks: set[int] = set()
        matched_dets: set[int] = set()
        if tracks and len(field_pts):
            txy = np.array([(t.x, t.y) for t in tracks])
            dist = np.hypot(field_pts[:, None, 0] - txy[None, :, 0],
                            field_pts[:, None, 1] - txy[None, :, 1])
            order = np.argsort(dist, axis=None)
            for flat in order:
                di, ti = divmod(int(flat), len(tracks))
                if dist[di, ti] > p.assoc_radius_m:
                    break
                if di in matched_dets or ti in matched_tracks:
                    continue
                matched_dets.add(di)
                matched_tracks.add(ti)
                t = tracks[ti]
                t.hits += 1
                t.frames += 1
                t.misses = 0
                t.last_seen_s = stamp_s
                a = 1.0 / min(t.hits, p.smoothing_window)
                t.x += a * (field_pts[di, 0] - t.x)
                t.y += a * (field_pts[di, 1] - t.y)
                if t.hits >= p.confirm_hits and t.hits >= p.confirm_ratio * t.frames:
                    t.confirmed = True
        if tracks:
            unmatched = [i for i in range(len(tracks)) if i not in matched_tracks]
            if unmatched:
                if in_view is None:
                    seen = np.ones(len(unmatched), dtype=bool)
                else:
                    seen = in_view(np.array([(tracks[i].x, tracks[i].y) for i in unmatched]))
                for i, s in zip(unmatched, seen, strict=True):
                    if s:
                        tracks[i].misses += 1
                        tracks[i].frames += 1
        for di in range(len(field_pts)):
            if di not in matched_dets:
                tracks.append(Track(self._next_id, float(field_pts[di, 0]),
                                    float(field_pts[di, 1]), 1, 0, stamp_s, stamp_s,
                                    confirmed=p.confirm_hits <= 1))
                self._next_id += 1
        self.tracks = self._merge_duplicates([t for t in tracks if t.misses < (
            p.max_misses_confirmed if t.confirmed else p.max_misses)])
        if len(self.tracks) > p.max_tracks:
            self.tracks = self._strongest(self.tracks, p.max_tracks)

    def _nearest(self, pts: np.ndarray, cap: int) -> np.ndarray:
        """The ``cap`` points with the lowest forward coordinate y (ties in the frame's order),
        in the frame's order; counts the rest. O(n): a partition, not a sort."""
        y = pts[:, 1]
        limit = np.partition(y, cap - 1)[cap - 1]
        keep = y < limit
        keep[np.flatnonzero(y == limit)[:cap - int(keep.sum())]] = True
        self.dropped_over_cap += len(pts) - cap
        return pts[keep]

    def _strongest(self, tracks: list[Track], cap: int) -> list[Track]:
        """The ``cap`` strongest tracks (confirmed first, then most hits, then last seen most
        recently), in their order; counts the rest."""
        ranked = sorted(tracks, key=lambda t: (not t.confirmed, -t.hits, -t.last_seen_s, t.id))
        keep = {t.id for t in ranked[:cap]}
        self.dropped_tracks += len(tracks) - cap
        return [t for t in tracks if t.id in keep]

    def _merge_duplicates(self, tracks: list[Track]) -> list[Track]:
        """Two tracks closer than the association gate are one head seen twice (a spurious
        blob next to it split the detections): fold the younger into the older, hit-weighted."""
        r = self.params.assoc_radius_m
        out: list[Track] = []
        for t in sorted(tracks, key=lambda t: t.id):
            for o in out:
                if abs(o.x - t.x) <= r and abs(o.y - t.y) <= r and math.hypot(
                        o.x - t.x, o.y - t.y) <= r:
                    n = o.hits + t.hits
                    o.x = (o.x * o.hits + t.x * t.hits) / n
                    o.y = (o.y * o.hits + t.y * t.hits) / n
                    o.hits = n
                    o.frames = max(o.frames, t.frames)
                    o.misses = min(o.misses, t.misses)
                    o.last_seen_s = max(o.last_seen_s, t.last_seen_s)
                    o.confirmed = o.confirmed or t.confirmed
                    break
            else:
                out.append(t)
        return out

    def drop_behind(self, tip_y_vehicle: Callable[[np.ndarray], np.ndarray]) -> list[Track]:
        """Remove tracks the tip has passed: ``tip_y_vehicle(points_field)`` gives each point's
        forward distance ahead of the tip (m). Returns the dropped tracks."""
        if not self.tracks:
            return []
        ahead = tip_y_vehicle(np.array([(t.x, t.y) for t in self.tracks]))
        keep = ahead >= -self.params.drop_behind_m
        dropped = [t for t, k in zip(self.tracks, keep, strict=True) if not k]
        self.tracks = [t for t, k in zip(self.tracks, keep, strict=True) if k]
        return dropped

    def confirmed(self) -> list[Track]:
        """Confirmed tracks sorted by y (field frame)."""
        return sorted((t for t in self.tracks if t.confirmed), key=lambda t: t.y)
