"""Detection time with and without ``allocator.keep_freed_memory``, in fresh processes.

    python benchmarks/bench_alloc.py [--frames 60] [--pairs 3]

Renders ``frames`` 640x480 frames once (``bench_detection``'s rows and conditions) and saves
them. Then ``pairs`` times, in turn, a fresh child process with glibc's default allocator and
one that calls ``keep_freed_memory()`` first, as the package's nodes and CLI do at start-up.
Each child loads the frames and, as the camera node does with each image message, gives the
detector a fresh copy of each frame: best of 3 per frame, median over the frames. Prints each
child's median and peak resident memory, and the ratio kept / default per pair (the two runs
of a pair are back to back, which runs first alternates, so a change in the machine's speed
moves both).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.bench_detection import make_field
from lettuce_harvester.allocator import keep_freed_memory
from lettuce_harvester.control.geometry import Pose
from lettuce_harvester.sim.camera_render import ConditionRanges, SceneRenderer, draw_conditions


def render_frames(n: int, seed: int = 0) -> np.ndarray:
    """``n`` frames (n, 480, 640, 3) uint8 from four rows, two of them closed canopies."""
    frames = []
    per_row = max(1, -(-n // 4))
    for f in range(4):
        rng = np.random.default_rng([seed, f])
        mature = f % 2 == 1
        fld = make_field(rng, mature)
        renderer = SceneRenderer(fld, seed=f, style="mature" if mature else "young")
        y_end = float(fld.lettuce[-1, 1]) - 1.2
        for k in range(per_row):
            y = y_end * k / max(1, per_row - 1)
            x = float(np.interp(y + 1.14, fld.lettuce[:, 1], fld.lettuce[:, 0]))
            frames.append(renderer.render(Pose(x, y, 0.0), draw_conditions(rng, ConditionRanges()),
                                          k).image)
    return np.stack(frames[:n])


def child(path: str, kept: bool) -> None:
    """Time detection on the saved frames; print a JSON line."""
    status = keep_freed_memory() if kept else "default"
    from lettuce_harvester.perception.detector import LettuceDetector

    frames = np.load(path)
    detector = LettuceDetector()
    for frame in frames[:3]:  # warm-up: imports, caches
        detector.detect(frame.copy())
    times = []
    for frame in frames:
        best = float("inf")
        for _ in range(3):
            image = frame.copy()  # a fresh buffer, as a decoded image message is
            t0 = time.perf_counter()
            detector.detect(image)
            best = min(best, time.perf_counter() - t0)
        times.append(1e3 * best)
    print(json.dumps({"status": status, "median_ms": statistics.median(times),
                      "rss_mb": peak_rss_mb()}))


def peak_rss_mb() -> float:
    """This process's own peak resident memory (VmHWM, MB). Not ``getrusage``: a child started
    by vfork + exec (Python's subprocess) inherits its parent's maximum there."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--child", nargs=2, metavar=("FRAMES_NPY", "MODE"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child(args.child[0], args.child[1] == "kept")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        path = str(Path(tmp) / "frames.npy")
        np.save(path, render_frames(args.frames))
        runs: dict[str, list[dict]] = {"default": [], "kept": []}
        for pair in range(args.pairs):  # which runs first alternates
            for mode in ("default", "kept")[::1 if pair % 2 == 0 else -1]:
                out = subprocess.run([sys.executable, __file__, "--child", path, mode],
                                     capture_output=True, text=True, check=True)
                runs[mode].append(json.loads(out.stdout.strip().splitlines()[-1]))
    print(f"allocator benchmark: {args.frames} frames, {args.pairs} pairs of fresh processes, "
          "best of 3 per frame")
    for mode, rs in runs.items():
        meds = ", ".join(f"{r['median_ms']:.2f}" for r in rs)
        rss = ", ".join(f"{r['rss_mb']:.0f}" for r in rs)
        print(f"  {mode:8s} ({rs[0]['status']}): median ms per frame {meds}; "
              f"peak RSS MB {rss}")
    ratios = [k["median_ms"] / d["median_ms"] for d, k in zip(runs["default"], runs["kept"],
                                                                strict=True)]
    print("  kept / default per pair: " + ", ".join(f"{r:.2f}x" for r in ratios)
          + f" (median {statistics.median(ratios):.2f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
