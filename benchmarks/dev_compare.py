"""Compare two detector settings on every development world, condition by condition.

    python benchmarks/dev_compare.py --set blanched_ratio_min=0.08 [--set KEY=VALUE ...]
        [--base KEY=VALUE ...] [--worlds devset devset2 devset3 devset4 devset5]
        [--frames 16] [--seed 0] [--cache DIR] [--jobs 2] [--loss 2] [--false 3]

Renders ``--frames`` frames per condition of each world (or reads them from ``--cache``,
where they are kept as lossless PNG with their truth and camera, so a second comparison does
not render again), runs the detector with the base settings (the defaults of
``config/camera.yaml``, changed by ``--base``) and with the candidate (the base changed by
``--set``), and scores both by the development worlds' rules (``benchmarks/dev_bench.py``).
Prints per world and condition the required heads, recall and precision of both, and the
change in matched heads and false detections; a condition where the candidate loses at least
``--loss`` heads or adds at least ``--false`` false detections is flagged. Stop 19 measured a
change that raised four worlds' totals and lost pale-centre, exposure and oblique heads on
the held-out set; those losses were in the development worlds' conditions too, under another
condition's gains: judge a change here, per condition, before the held-out set sees it.
Exit 0 with the report (flags included); 2 for a bad ``--set`` / ``--base``, world or
condition list (no frame to compare).
"""

from __future__ import annotations

import argparse
import pickle
import sys
from concurrent.futures import ProcessPoolExecutor
from functools import partial
from pathlib import Path
from typing import Any

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.dev_bench import WORLDS, Counts, frame_counts
from benchmarks.dev_bench import world as dev_world
from lettuce_harvester.params import ParamError, parse_overrides, to_flat
from lettuce_harvester.perception.detector import (
    DetectorParams,
    detector_params_from_flat,
    load_camera_config,
)


def flags(base: Counts, new: Counts, loss: int, false: int) -> list[str]:
    """What the candidate does worse than the base in one condition: ``loses N heads`` when
    at least ``loss`` fewer heads are matched, ``+N false`` when at least ``false`` more
    detections are false."""
    out = []
    if base.matched - new.matched >= loss:
        out.append(f"loses {base.matched - new.matched} heads")
    if new.false - base.false >= false:
        out.append(f"+{new.false - base.false} false")
    return out


def _frame(world: str, condition: str, seed: int, cache: Path | None
           ) -> tuple[np.ndarray, Any, Any]:
    """A world's frame (image, truth, camera), from the cache when there."""
    path = None if cache is None else cache / world / f"{condition}_{seed}.pkl"
    if path is not None and path.exists():
        png, heads, camera = pickle.loads(path.read_bytes())
        return cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), heads, camera
    image, heads, camera = dev_world(world).render(condition, seed)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        ok, png = cv2.imencode(".png", image)
        if ok:
            path.write_bytes(pickle.dumps((png.tobytes(), heads, camera)))
    return image, heads, camera


def _one(settings: tuple[DetectorParams, DetectorParams], cache: Path | None,
         job: tuple[str, str, int]) -> tuple[str, str, Counts, Counts]:
    world, condition, seed = job
    image, heads, camera = _frame(world, condition, seed, cache)
    base, new = settings
    return world, condition, frame_counts(image, heads, camera, base), frame_counts(image, heads,
                                                                         camera, new)


def _params(base: DetectorParams, items: list[str], source: str) -> DetectorParams:
    """``base`` with ``KEY=VALUE`` detector overrides, each checked against its range (a bad
    or unknown one raises ``ParamError`` naming it)."""
    flat = {f"detector.{k}": v for k, v in to_flat(base).items()}
    flat.update({f"detector.{k}": v for k, v in parse_overrides(items, source).items()})
    return detector_params_from_flat(flat, source)


def main(argv: list[str] | None = None) -> int:
    """Command line entry: prints the comparison; 0, or 2 for bad settings, worlds or an
    empty selection."""
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="the candidate: a detector parameter changed from the base")
    ap.add_argument("--base", action="append", default=[], metavar="KEY=VALUE",
                    help="the base: a detector parameter changed from config/camera.yaml")
    ap.add_argument("--worlds", nargs="+", default=list(WORLDS))
    ap.add_argument("--conditions", nargs="+", help="only these (in any world that has them)")
    ap.add_argument("--frames", type=int, default=16, help="frames per condition")
    ap.add_argument("--seed", type=int, default=0, help="first frame seed")
    ap.add_argument("--cache", type=Path, help="keep rendered frames here")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes")
    ap.add_argument("--loss", type=int, default=2, help="flag a condition losing this many "
                    "heads")
    ap.add_argument("--false", type=int, default=3, help="flag a condition gaining this "
                    "many false detections")
    a = ap.parse_args(argv)
    try:
        unknown = [w for w in a.worlds if w not in WORLDS]
        if unknown:
            raise ParamError(f"unknown world(s) {unknown}; known: {', '.join(WORLDS)}")
        _, defaults = load_camera_config()
        base = _params(defaults, a.base, "--base")
        new = _params(base, a.set, "--set")
    except ParamError as exc:
        print(f"dev_compare: {exc}", file=sys.stderr)
        return 2
    jobs = [(w, c, a.seed + k) for w in a.worlds
            for c in dev_world(w).CONDITIONS
            if not a.conditions or c in a.conditions for k in range(a.frames)]
    if not jobs:
        print(f"dev_compare: no frames: none of the conditions {a.conditions} is in "
              f"{', '.join(a.worlds)} (or --frames is 0)", file=sys.stderr)
        return 2
    one = partial(_one, (base, new), a.cache)
    if a.jobs > 1:
        with ProcessPoolExecutor(a.jobs) as pool:
            rows = list(pool.map(one, jobs, chunksize=2))
    else:
        rows = [one(j) for j in jobs]
    table: dict[tuple[str, str], tuple[Counts, Counts]] = {}
    for world, condition, b, n in rows:
        tb, tn = table.get((world, condition), (Counts(), Counts()))
        table[(world, condition)] = (tb + b, tn + n)
    print(f"base: {' '.join(a.base) or 'defaults'}; candidate: {' '.join(a.set) or 'base'}; "
          f"{a.frames} frames per condition from seed {a.seed}")
    print(f"{'world':8} {'condition':24} {'heads':>5}  {'base R':>6} {'P':>6}  {'cand R':>6} "
          f"{'P':>6}  {'d heads':>7} {'d false':>7}")
    flagged = 0
    for w in a.worlds:
        total_b, total_n = Counts(), Counts()
        for (world, condition), (b, n) in table.items():
            if world != w:
                continue
            total_b, total_n = total_b + b, total_n + n
            worse = flags(b, n, a.loss, a.false)
            flagged += bool(worse)
            print(f"{w:8} {condition:24} {b.required:5d}  {b.recall():6.3f} "
                  f"{b.precision():6.3f}  {n.recall():6.3f} {n.precision():6.3f}  "
                  f"{n.matched - b.matched:+7d} {n.false - b.false:+7d}"
                  f"{'  << ' + ', '.join(worse) if worse else ''}")
        print(f"{w:8} {'total':24} {total_b.required:5d}  {total_b.recall():6.3f} "
              f"{total_b.precision():6.3f}  {total_n.recall():6.3f} "
              f"{total_n.precision():6.3f}  {total_n.matched - total_b.matched:+7d} "
              f"{total_n.false - total_b.false:+7d}")
    print(f"{flagged} condition(s) flagged (losing >= {a.loss} heads or gaining >= "
          f"{a.false} false detections)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
