"""Held-out detection benchmark: the package's head detector vs a naive baseline.

Frames come from ``test/heldout/scene_generator.py``, a second scene generator written without
reading the detector or its renderer; the detector is never fitted on them. Every condition
is rendered with fixed seeds; the detector (public API only: ``load_camera_config``,
``LettuceDetector(params, camera).detect(image)``) and the baseline
(``benchmarks/naive_baseline.py``) see the same frames.

Scoring: a head is *required* when its visible fraction (share of its plant disc inside the
frame) is >= 0.5. Detections are matched to truth greedily, nearest pair first, one to one,
within ``max(40 px, the head ball's silhouette radius in px)`` of the pixel where the head
centre appears. A detection matched to a head with visible fraction < 0.5 is neither credited
nor counted false; any other unmatched detection is a false positive.
recall = matched required / required, precision = matched required / (matched required + false).
Centre errors are medians over matched required heads: px in the image, mm on the ground
(the ground truth is the point under the head centre; the detector's own x, y and the
baseline's centroid projected on the ground plane).

Oblique frames (camera tilted forward 10-25 deg) are given to the detector with a camera whose
``mounting.pitch_rad`` is pi/2 - tilt (``dataclasses.replace`` on the loaded CameraModel), so
its ground points can be scored; matching is in pixels as everywhere.

    python benchmarks/bench_detection_heldout.py [--frames 30] [--seed 0]
        [--conditions a,b] [--save DIR] [--json FILE]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "test" / "heldout"))
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT))

import scene_generator as sg  # noqa: E402
from naive_baseline import detect_naive  # noqa: E402

from lettuce_harvester.perception.detector import (  # noqa: E402
    LettuceDetector,
    load_camera_config,
)

MATCH_RADIUS_PX = 40.0
REQUIRED_VISIBLE = 0.5


@dataclass
class Det:
    """One detection in a common form: pixel (px), ground (m; NaN if none)."""

    u: float
    v: float
    x: float
    y: float


@dataclass
class Score:
    """Counts and errors accumulated over frames."""

    frames: int = 0
    required: int = 0
    tp: int = 0
    fp: int = 0
    neutral: int = 0
    err_px: list[float] = field(default_factory=list)
    err_mm: list[float] = field(default_factory=list)
    errors: int = 0  # frames the detector refused (result.error set)

    @property
    def recall(self) -> float:
        return self.tp / self.required if self.required else math.nan

    @property
    def precision(self) -> float:
        n = self.tp + self.fp
        return self.tp / n if n else (1.0 if self.required == 0 else math.nan)

    def add(self, other: Score) -> None:
        self.frames += other.frames
        self.required += other.required
        self.tp += other.tp
        self.fp += other.fp
        self.neutral += other.neutral
        self.err_px += other.err_px
        self.err_mm += other.err_mm
        self.errors += other.errors

    def summary(self) -> dict[str, float | int]:
        return {
            "frames": self.frames,
            "heads": self.required,
            "tp": self.tp,
            "fp": self.fp,
            "neutral": self.neutral,
            "recall": self.recall,
            "precision": self.precision,
            "median_err_px": float(np.median(self.err_px)) if self.err_px else math.nan,
            "median_err_mm": float(np.nanmedian(self.err_mm))
            if self.err_mm and not np.all(np.isnan(self.err_mm)) else math.nan,
            "refused_frames": self.errors,
        }


def match_frame(heads: Sequence[sg.HeadTruth], dets: Sequence[Det]) -> Score:
    """Greedy one-to-one matching of detections to truth for one frame (see module doc)."""
    s = Score(frames=1)
    s.required = sum(h.visible_fraction >= REQUIRED_VISIBLE for h in heads)
    pairs: list[tuple[float, int, int]] = []
    for i, d in enumerate(dets):
        for j, h in enumerate(heads):
            r = max(MATCH_RADIUS_PX, h.ball_radius_px)
            dist = math.hypot(d.u - h.u, d.v - h.v)
            if dist <= r:
                pairs.append((dist, i, j))
    pairs.sort()
    used_d: set[int] = set()
    used_h: set[int] = set()
    for dist, i, j in pairs:
        if i in used_d or j in used_h:
            continue
        used_d.add(i)
        used_h.add(j)
        h, d = heads[j], dets[i]
        if h.visible_fraction >= REQUIRED_VISIBLE:
            s.tp += 1
            s.err_px.append(dist)
            s.err_mm.append(1000.0 * math.hypot(d.x - h.x, d.y - h.y))
        else:
            s.neutral += 1
    s.fp = len(dets) - len(used_d)
    return s


class DetectorRunner:
    """The package's detector through its public API, one instance per camera tilt."""

    def __init__(self) -> None:
        self.camera, self.params = load_camera_config()
        self._by_tilt: dict[float, LettuceDetector] = {}
        self.times_ms: list[float] = []

    def detector(self, tilt_rad: float) -> LettuceDetector:
        key = round(tilt_rad, 9)
        det = self._by_tilt.get(key)
        if det is None:
            cam = self.camera
            if key != 0.0:
                mnt = dataclasses.replace(cam.mounting, pitch_rad=math.pi / 2 - tilt_rad)
                cam = dataclasses.replace(cam, mounting=mnt)
            det = LettuceDetector(self.params, cam)
            self._by_tilt[key] = det
        return det

    def __call__(self, frame: sg.Frame) -> tuple[list[Det], bool]:
        det = self.detector(frame.camera.tilt_rad)
        t0 = time.perf_counter()
        res = det.detect(frame.image)
        self.times_ms.append(1000.0 * (time.perf_counter() - t0))
        dets = [Det(float(h.u), float(h.v), float(h.x), float(h.y)) for h in res.heads]
        return dets, res.error is not None


def baseline(frame: sg.Frame) -> list[Det]:
    """The naive baseline on a frame; ground points through the frame's own pinhole."""
    cam = frame.camera

    def to_ground(u: float, v: float) -> tuple[float, float]:
        xy = cam.pixel_to_plane(np.array([u]), np.array([v]), 0.0)[0]
        return float(xy[0]), float(xy[1])

    return [Det(h.u, h.v, h.x, h.y) for h in detect_naive(frame.image, to_ground)]


def annotate(frame: sg.Frame, dets: Sequence[Det], base: Sequence[Det]) -> np.ndarray:
    """Truth (green required / red not, with visible fraction), detector (blue circles),
    baseline (magenta x)."""
    img = sg.draw_truth(frame)
    for d in dets:
        cv2.circle(img, (round(d.u), round(d.v)), 9, (255, 80, 0), 2)
    for d in base:
        cv2.drawMarker(img, (round(d.u), round(d.v)), (255, 0, 255), cv2.MARKER_TILTED_CROSS,
                       14, 2)
    return img


def run(conditions: Sequence[str], n_frames: int, seed: int = 0, save: Path | None = None,
        n_save: int = 3, progress: Callable[[str], None] | None = None
        ) -> dict[str, dict[str, Score]]:
    """Render, detect, score. Returns {condition: {"detector": Score, "baseline": Score}}."""
    runner = DetectorRunner()
    out: dict[str, dict[str, Score]] = {}
    for cond in conditions:
        sd, sb = Score(frames=0), Score(frames=0)
        for i in range(n_frames):
            frame = sg.render_frame(cond, i, seed)
            dets, refused = runner(frame)
            base = baseline(frame)
            fd = match_frame(frame.heads, dets)
            fd.errors = int(refused)
            sd.add(fd)
            sb.add(match_frame(frame.heads, base))
            if save is not None and i < n_save:
                save.mkdir(parents=True, exist_ok=True)
                cv2.imwrite(str(save / f"{cond}_{i:02d}.png"), frame.image)
                cv2.imwrite(str(save / f"{cond}_{i:02d}_truth.png"), annotate(frame, dets, base))
        out[cond] = {"detector": sd, "baseline": sb}
        if progress is not None:
            progress(cond)
    out["_times"] = runner.times_ms  # type: ignore[assignment]
    return out


def _fmt(x: float, pct: bool = False) -> str:
    if isinstance(x, float) and math.isnan(x):
        return "-"
    return f"{x:.3f}" if pct else f"{x:.1f}"


def table(results: dict[str, dict[str, Score]]) -> str:
    """Markdown table, detector vs baseline per condition plus all conditions."""
    rows = [
        "| condition | frames | heads | detector recall | detector precision | detector px | "
        "detector mm | baseline recall | baseline precision | baseline px | baseline mm |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    tot_d, tot_b = Score(frames=0), Score(frames=0)
    for cond, r in results.items():
        if cond.startswith("_"):
            continue
        tot_d.add(r["detector"])
        tot_b.add(r["baseline"])
        rows.append(_row(cond, r["detector"], r["baseline"]))
    rows.append(_row("**all**", tot_d, tot_b))
    return "\n".join(rows)


def _row(name: str, d: Score, b: Score) -> str:
    ds, bs = d.summary(), b.summary()
    return (f"| {name} | {ds['frames']} | {ds['heads']} | {_fmt(ds['recall'], True)} | "
            f"{_fmt(ds['precision'], True)} | {_fmt(ds['median_err_px'])} | "
            f"{_fmt(ds['median_err_mm'])} | {_fmt(bs['recall'], True)} | "
            f"{_fmt(bs['precision'], True)} | {_fmt(bs['median_err_px'])} | "
            f"{_fmt(bs['median_err_mm'])} |")


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=30, help="frames per condition")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--conditions", default=",".join(sg.CONDITIONS))
    ap.add_argument("--save", type=Path, default=None, help="write example PNGs here")
    ap.add_argument("--n-save", type=int, default=3, help="examples per condition")
    ap.add_argument("--json", type=Path, default=None, help="write the numbers here")
    a = ap.parse_args(argv)
    conds = [c for c in a.conditions.split(",") if c]
    t0 = time.perf_counter()
    res = run(conds, a.frames, a.seed, a.save, a.n_save,
              progress=lambda c: print(f"  {c} done ({time.perf_counter() - t0:.0f} s)",
                                       file=sys.stderr))
    times = res.pop("_times")  # type: ignore[arg-type]
    wall = time.perf_counter() - t0
    print(table(res))
    med = float(np.median(times)) if times else math.nan
    p95 = float(np.percentile(times, 95)) if times else math.nan
    print(f"\ndetector: median {med:.1f} ms per 640x480 frame (p95 {p95:.1f} ms); "
          f"match radius max({MATCH_RADIUS_PX:.0f} px, ball radius); required: visible >= "
          f"{REQUIRED_VISIBLE}; total wall time {wall:.0f} s")
    if a.json is not None:
        blob = {c: {k: s.summary() for k, s in r.items()} for c, r in res.items()}
        blob["_meta"] = {"frames_per_condition": a.frames, "seed": a.seed,
                         "detector_median_ms": med, "detector_p95_ms": p95,
                         "wall_s": wall, "match_radius_px": MATCH_RADIUS_PX,
                         "required_visible_fraction": REQUIRED_VISIBLE}
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(blob, indent=2, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
