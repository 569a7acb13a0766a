"""Detection benchmark on rendered frames with ground truth.

    python benchmarks/bench_detection.py [--fields 8] [--frames 70] [--seed 0] [--save DIR]

Renders ``fields x frames`` frames (default 8 x 70 = 560: half young rows on open soil, half
mature rows with a closed canopy) along randomised rows with weeds, stones and straw, under
conditions drawn per frame: exposure 0.5x-1.5x, shadows (40 % of frames, 0.4-0.7), white
balance +-6 %, sensor noise sigma 1-6, motion blur 1-5 px; random lateral offset and heading.

Scoring: a head is *required* when its centre lies in the paper's camera window; a detection
is *claimed* when its ground position lies in the window. Detections and heads are matched
greedily by distance within 50 mm. Recall = matched required / required; precision =
matched claimed / claimed (a claimed detection matching a head just outside the window is
correct). Errors are ground distances of matched pairs (mm). Time is ``detect`` wall time per
640x480 frame (median) with the per-stage split.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.naive_baseline import detect_naive
from lettuce_harvester.allocator import keep_freed_memory
from lettuce_harvester.control.geometry import (
    CameraWindow,
    Pose,
    VehicleGeometry,
)
from lettuce_harvester.params import parse_overrides
from lettuce_harvester.perception.detector import LettuceDetector, detector_params_from_flat
from lettuce_harvester.sim.camera_render import (
    ConditionRanges,
    SceneRenderer,
    draw_conditions,
)
from lettuce_harvester.sim.field import Field

GATE_M = 0.05
TIMING_FRAMES = 150  # frames re-timed best-of-3 (robust to other processes' load)
TARGETS = {"recall": 0.99, "precision": 0.99, "median_mm": 5.0, "p95_mm": 10.0,
           "canopy_recall": 0.95, "canopy_precision": 0.95, "time_ms": 5.0}


@dataclass
class Tally:
    """Matches, misses and false positives over a set of frames."""

    required: int = 0
    found: int = 0
    claimed: int = 0
    correct: int = 0
    errors_m: list[float] = field(default_factory=list)

    def recall(self) -> float:
        return self.found / self.required if self.required else float("nan")

    def precision(self) -> float:
        return self.correct / self.claimed if self.claimed else float("nan")


def score(truth_xy: np.ndarray, required: np.ndarray, det_xy: np.ndarray, claimed: np.ndarray,
          tally: Tally) -> tuple[int, list[int]]:
    """Greedy nearest matching within GATE_M; updates ``tally``; returns (misses, indices of
    the false positives)."""
    pairs = []
    for i, g in enumerate(truth_xy):
        for j, d in enumerate(det_xy):
            dist = float(np.hypot(*(g - d)))
            if dist < GATE_M:
                pairs.append((dist, i, j))
    pairs.sort()
    gt_used: dict[int, int] = {}
    det_used: set[int] = set()
    for dist, i, j in pairs:
        if i in gt_used or j in det_used:
            continue
        gt_used[i] = j
        det_used.add(j)
        if required[i] or claimed[j]:
            tally.errors_m.append(dist)
    req = int(required.sum())
    found = sum(1 for i in gt_used if required[i])
    clm = int(claimed.sum())
    correct = sum(1 for j in det_used if claimed[j])
    tally.required += req
    tally.found += found
    tally.claimed += clm
    tally.correct += correct
    return req - found, [j for j in range(len(det_xy)) if claimed[j] and j not in det_used]


def make_field(rng: np.random.Generator, mature: bool, n: int = 16) -> Field:
    """A wavy row of ``n`` heads with scattered weeds, field frame (m)."""
    spacing = rng.uniform(0.26, 0.34, n) if mature else rng.uniform(0.28, 0.45, n)
    ys = 0.9 + np.cumsum(spacing)
    xs = 0.03 * np.sin(ys * rng.uniform(0.5, 2.0)) + rng.normal(0.0, 0.02, n)
    weeds = np.column_stack((rng.uniform(-0.3, 0.3, 3 * n), rng.uniform(0.5, ys[-1], 3 * n)))
    return Field(lettuce=np.column_stack((xs, ys)), weeds=weeds)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fields", type=int, default=8, help="rendered rows (half mature)")
    ap.add_argument("--frames", type=int, default=70, help="frames per row")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--save", metavar="DIR", help="write frames with misses or false positives")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a detector parameter, e.g. work_width_px=256")
    args = ap.parse_args(argv)
    allocator = keep_freed_memory()  # as the camera node and the CLI do at start-up
    window, geometry = CameraWindow(), VehicleGeometry()
    ranges = ConditionRanges()
    overrides = {f"detector.{k}": v for k, v in parse_overrides(args.set).items()}
    detector = LettuceDetector(detector_params_from_flat(overrides, "--set"))
    tallies = {"all": Tally(), "open soil": Tally(), "closed canopy": Tally()}
    det_ms: list[float] = []
    render_ms: list[float] = []
    tp_conf: list[float] = []
    timing_frames: list[np.ndarray] = []
    fp_conf: list[float] = []
    stages: dict[str, list[float]] = {}
    save = Path(args.save) if args.save else None
    if save:
        save.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    for f in range(args.fields):
        rng = np.random.default_rng([args.seed, f])
        mature = f % 2 == 1
        fld = make_field(rng, mature)
        renderer = SceneRenderer(fld, seed=args.seed * 1000 + f,
                                 style="mature" if mature else "young")
        y_end = float(fld.lettuce[-1, 1]) - 1.2
        for k in range(args.frames):
            y = 0.0 + (y_end - 0.0) * k / max(1, args.frames - 1) + rng.uniform(-0.02, 0.02)
            x = float(np.interp(y + 1.14, fld.lettuce[:, 1], fld.lettuce[:, 0]))
            pose = Pose(x + rng.normal(0.0, 0.03), y, float(rng.normal(0.0, 0.04)))
            cond = draw_conditions(rng, ranges)
            t0 = time.perf_counter()
            frame = renderer.render(pose, cond, k)
            render_ms.append(1e3 * (time.perf_counter() - t0))
            res = detector.detect(frame.image, "bgr8")
            if len(timing_frames) < TIMING_FRAMES and k % 3 == 0:
                timing_frames.append(frame.image)
            det_ms.append(res.times_ms["total"])
            for name, v in res.times_ms.items():
                stages.setdefault(name, []).append(v)
            det = np.array([[h.x, h.y] for h in res.heads]).reshape(-1, 2)
            truth = frame.truth
            required = truth.in_window
            claimed = window.contains(det, geometry)
            sub = tallies["closed canopy" if truth.closed_canopy else "open soil"]
            miss, fp_idx = score(truth.heads_vehicle, required, det, claimed, tallies["all"])
            score(truth.heads_vehicle, required, det, claimed, sub)
            fp = len(fp_idx)
            conf = np.array([h.confidence for h in res.heads])
            fp_conf.extend(conf[fp_idx].tolist())
            tp_conf.extend(np.delete(conf, fp_idx).tolist())
            if save and (miss or fp):
                out = frame.image.copy()
                for h in res.heads:
                    cv2.circle(out, (round(h.u), round(h.v)), 4, (255, 0, 255), -1)
                for u, v in truth.heads_px:
                    cv2.drawMarker(out, (round(u), round(v)), (0, 0, 255), cv2.MARKER_CROSS, 14)
                name = f"f{f}_k{k}_miss{miss}_fp{fp}.png"
                cv2.imwrite(str(save / name), out)
                cv2.imwrite(str(save / name.replace(".png", "_raw.png")), frame.image)
    wall = time.perf_counter() - t_start
    n_frames = len(det_ms)
    print(f"detection benchmark: {n_frames} rendered 640x480 frames "
          f"({args.fields} rows, half closed canopy), {wall:.0f} s wall")
    print(f"{'metric':34} {'measured':>10} {'target':>10}  ok")

    def row(name: str, value: float, target: float, higher: bool, fmt: str = "{:.4f}") -> None:
        ok = value >= target if higher else value <= target
        sign = ">=" if higher else "<="
        print(f"{name:34} {fmt.format(value):>10} {sign + ' ' + fmt.format(target):>10}  "
              f"{'yes' if ok else 'NO'}")

    a, c, o = tallies["all"], tallies["closed canopy"], tallies["open soil"]
    err = np.array(a.errors_m) * 1e3
    row(f"recall (all, {a.required} heads)", a.recall(), TARGETS["recall"], True)
    row(f"precision (all, {a.claimed} detections)", a.precision(), TARGETS["precision"], True)
    row("ground error median, mm", float(np.median(err)), TARGETS["median_mm"], False, "{:.2f}")
    row("ground error p95, mm", float(np.percentile(err, 95)), TARGETS["p95_mm"], False,
        "{:.2f}")
    row(f"closed-canopy recall ({c.required})", c.recall(), TARGETS["canopy_recall"], True)
    row(f"closed-canopy precision ({c.claimed})", c.precision(), TARGETS["canopy_precision"],
        True)
    ce = np.array(c.errors_m) * 1e3
    oe = np.array(o.errors_m) * 1e3
    print(f"{'closed-canopy error median/p95, mm':34} {np.median(ce):10.2f} "
          f"{np.percentile(ce, 95):10.2f}")
    print(f"{'open-soil recall / precision':34} {o.recall():10.4f} {o.precision():10.4f}")
    print(f"{'open-soil error median/p95, mm':34} {np.median(oe):10.2f} "
          f"{np.percentile(oe, 95):10.2f}")
    row("median detect time per frame, ms", float(np.median(det_ms)), TARGETS["time_ms"], False,
        "{:.2f}")
    best, naive = [], []
    for img in timing_frames:  # detector and naive baseline alternate: the same load on both
        runs, base = [], []
        for _ in range(3):
            t0 = time.perf_counter()
            detector.detect(img, "bgr8")
            t1 = time.perf_counter()
            detect_naive(img)
            runs.append(1e3 * (t1 - t0))
            base.append(1e3 * (time.perf_counter() - t1))
        best.append(min(runs))
        naive.append(min(base))
    print(f"  {len(best)} frames re-timed, best of 3 each: median {np.median(best):.2f} ms "
          f"(the single pass above runs under whatever else loads the machine); glibc "
          f"allocator keeping freed memory: {allocator} (benchmarks/bench_alloc.py)")
    print(f"  machine reference: the naive baseline (benchmarks/naive_baseline.py) on the same "
          f"frames, best of 3: median {np.median(naive):.2f} ms; detector / baseline "
          f"{np.median(best) / np.median(naive):.2f}x (compare stops run on different "
          f"machines by this ratio)")
    split = ", ".join(f"{k} {np.median(v):.2f}" for k, v in stages.items() if k != "total")
    print(f"  stage medians, ms: {split}")
    print(f"  p95 detect time {np.percentile(det_ms, 95):.2f} ms; "
          f"median render time {np.median(render_ms):.2f} ms/frame")
    if fp_conf:
        print(f"  confidence: false positives median {np.median(fp_conf):.2f} "
              f"(max {np.max(fp_conf):.2f}); other detections median {np.median(tp_conf):.2f}, "
              f"5th percentile {np.percentile(tp_conf, 5):.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
