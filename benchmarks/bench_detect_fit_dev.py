"""detect-fit on worlds the detector was not made with: the development worlds devset4, devset5.

    python benchmarks/bench_detect_fit_dev.py [--world devset4|devset5] [--fit 5] [--held 11]
        [--seed 0] [--conditions ...] [--jobs 2]

Per condition of ``benchmarks/<world>`` (each written by a helper who read neither the
detector nor the package's renderer): ``--fit`` frames are labelled with their truth head
centres (heads at least half in the frame, as a user would label them) and fitted with
``perception.fit.fit`` from the defaults of ``config/camera.yaml``; ``--held`` other frames
of the same condition are scored with the defaults and with the fitted parameters, by the
development worlds' rules (``benchmarks/dev_bench.py``: heads at least half in the frame are
required, match radius max(40 px, ball radius px)). Prints per condition the fit time and
evaluations, F1 on the fit frames before / after, and recall / precision / F1 on the held
frames, defaults against fitted; then the totals. This is the issue's "detect-fit on 5
labelled images beats the defaults on held-out images of the same scene type" on frames from
outside the package. ``bench_detect_fit_devset4.py`` is this with ``--world devset4``.
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.dev_bench import Counts, frame_counts, world
from lettuce_harvester.perception.detector import (
    DetectorParams,
    load_camera_config,
)
from lettuce_harvester.perception.fit import Sample, fit
from lettuce_harvester.perception.image_setup import setup_for
from lettuce_harvester.perception.labels import LabelPoint

DEFAULT_CONDITIONS = {
    "devset4": ("weeds_chlorotic", "young_weedy", "red_varieties", "closed_canopy",
                "dead_leaves", "nominal"),
    "devset5": ("closed_canopy", "closed_canopy_shadow", "pale_centres", "nominal",
                "red_varieties", "young_mixed"),
}
"""Per world, the conditions fitted when ``--conditions`` is not given."""


def _render(job: tuple[str, str, int]) -> tuple[np.ndarray, Any, Any]:
    name, condition, seed = job
    return world(name).render(condition, seed)


def _counts(frames: list[tuple[np.ndarray, Any, Any]], params: DetectorParams) -> Counts:
    """Required heads, counted detections and matches over ``frames``."""
    return sum((frame_counts(image, heads, camera, params) for image, heads, camera in frames),
               Counts())


def _rpf(c: Counts) -> str:
    r, p = c.matched / max(1, c.required), c.matched / max(1, c.detected)
    return f"{r:.3f} {p:.3f} {2 * r * p / max(1e-9, r + p):.3f}"


def main(argv: list[str] | None = None) -> int:
    """Command line entry: prints the table; 0, or 2 for an unknown condition."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--world", choices=sorted(DEFAULT_CONDITIONS), default="devset5",
                    help="development world")
    ap.add_argument("--fit", type=int, default=5, help="labelled frames fitted on")
    ap.add_argument("--held", type=int, default=11, help="other frames scored")
    ap.add_argument("--seed", type=int, default=0, help="first frame seed")
    ap.add_argument("--conditions", nargs="+", help="default: the world's list above")
    ap.add_argument("--jobs", type=int, default=2, help="render processes")
    a = ap.parse_args(argv)
    known = world(a.world).CONDITIONS
    conditions = a.conditions or list(DEFAULT_CONDITIONS[a.world])
    unknown = [c for c in conditions if c not in known]
    if unknown:
        print(f"unknown condition(s) {unknown}; known: {', '.join(known)}",
              file=sys.stderr)
        return 2
    _, base = load_camera_config()
    n = a.fit + a.held
    total = {"default": Counts(), "fitted": Counts()}
    print(f"{'condition':16} {'fit s':>6} {'evals':>5}  fit F1 before/after   "
          f"held default R P F1     held fitted R P F1")
    with ProcessPoolExecutor(max(1, a.jobs)) as pool:
        for cond in conditions:
            frames = list(pool.map(_render, [(a.world, cond, a.seed + k)
                                              for k in range(n)]))
            samples = [Sample(f"{cond}_{a.seed + k}", image, setup_for(camera, 640, 480),
                              [LabelPoint(h.u, h.v) for h in heads
                               if h.visible_fraction >= 0.5])
                       for k, (image, heads, camera) in enumerate(frames[:a.fit])]
            t0 = time.perf_counter()
            res = fit(samples, base)
            seconds = time.perf_counter() - t0
            held = frames[a.fit:]
            d, f = _counts(held, base), _counts(held, res.params)
            for key, c in (("default", d), ("fitted", f)):
                total[key] = total[key] + c
            print(f"{cond:16} {seconds:6.1f} {res.evaluations:5d}  {res.before.f1:.3f} -> "
                  f"{res.after.f1:.3f}        {_rpf(d)}     {_rpf(f)}", flush=True)
    print(f"{'total':16} {'':6} {'':5}  {'':22} {_rpf(total['default'])}     "
          f"{_rpf(total['fitted'])}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
