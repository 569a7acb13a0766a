"""What the development-world benches share: scoring a frame against its truth, the detector
and the naive baseline on the same frames, the per-condition table, ``--save`` and ``--json``.

Scoring: a head is required when at least ``MIN_VISIBLE`` of its plant disc is in the frame;
detections are matched to heads greedily (``evaluation.match``, nearest first) within
max(``MIN_RADIUS_PX``, ball radius px); a detection matched to a head less than half visible
counts neither way. Used by ``bench_detection_devset*.py``, each with its world's
``render(condition, seed) -> (bgr image, truth heads, CameraModel)``; the worlds by name
(``WORLDS``, ``world``) and one frame's summable counts (``Counts``, ``frame_counts``) also by
``bench_detect_fit_dev.py`` and ``dev_compare.py``.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from benchmarks.naive_baseline import detect_naive
from lettuce_harvester.perception.detector import (
    DetectorParams,
    LettuceDetector,
    load_camera_config,
)
from lettuce_harvester.perception.evaluation import match

Render = Callable[[str, int], tuple[np.ndarray, Any, Any]]
"""A world's ``render(condition, seed) -> (bgr uint8 image, truth heads, CameraModel)``."""

MIN_VISIBLE = 0.5
"""Heads with at least this fraction of the plant in the frame must be found."""

MIN_RADIUS_PX = 40.0
"""Smallest match radius, px."""


def score_frame(det_uv: np.ndarray, heads: Sequence[Any]) -> dict[str, Any]:
    """Counts for one frame: required heads, detections that count, matches, errors (px),
    and the indices of missed heads and false-positive detections. ``det_uv``: (n, 2)
    detected centres, px; ``heads``: truth with ``u``, ``v``, ``ball_radius_px`` (px) and
    ``visible_fraction``."""
    g = np.array([[h.u, h.v] for h in heads], float).reshape(-1, 2)
    radii = np.array([max(MIN_RADIUS_PX, h.ball_radius_px) for h in heads], float)
    pairs = match(det_uv, g, radii)
    required = [i for i, h in enumerate(heads) if h.visible_fraction >= MIN_VISIBLE]
    matched_g = {j: (i, d) for i, j, d in pairs}
    matched_d = {i for i, _, _ in pairs}
    tp = [matched_g[j][1] for j in required if j in matched_g]
    ignored = sum(1 for i, j, _ in pairs if heads[j].visible_fraction < MIN_VISIBLE)
    fp = [i for i in range(len(det_uv)) if i not in matched_d]
    return {"required": len(required), "detected": len(det_uv) - ignored, "matched": len(tp),
            "errors_px": tp, "missed": [j for j in required if j not in matched_g],
            "false_pos": fp}


WORLDS = {"devset": "benchmarks.devset.generator", "devset2": "benchmarks.devset2.world",
          "devset3": "benchmarks.devset3.world", "devset4": "benchmarks.devset4.world",
          "devset5": "benchmarks.devset5.world"}
"""The development worlds: name -> module with ``CONDITIONS`` and ``render``."""


def world(name: str) -> Any:
    """A development world's module (``WORLDS``) by name."""
    return importlib.import_module(WORLDS[name])


@dataclass(frozen=True)
class Counts:
    """Required heads, counted detections and matches (``score_frame``), summable."""

    required: int = 0
    detected: int = 0
    matched: int = 0

    def __add__(self, other: Counts) -> Counts:
        return Counts(self.required + other.required, self.detected + other.detected,
                      self.matched + other.matched)

    @property
    def false(self) -> int:
        return self.detected - self.matched

    def recall(self) -> float:
        return self.matched / self.required if self.required else 1.0

    def precision(self) -> float:
        return self.matched / self.detected if self.detected else 1.0


def frame_counts(image: np.ndarray, heads: Sequence[Any], camera: Any,
                 params: DetectorParams) -> Counts:
    """The detector with ``params`` on one frame, scored by ``score_frame``."""
    found = LettuceDetector(params, camera).detect(image).heads
    sc = score_frame(np.array([[h.u, h.v] for h in found], float).reshape(-1, 2), heads)
    return Counts(sc["required"], sc["detected"], sc["matched"])


def run_one(render: Render, job: tuple[str, int]) -> dict[str, Any]:
    """Render and detect one frame ``(condition, seed)`` of a world; the detector's and the
    naive baseline's scores, the detections (px) and timings (s)."""
    condition, seed = job
    t0 = time.perf_counter()
    image, heads, camera = render(condition, seed)
    t1 = time.perf_counter()
    _, params = load_camera_config()
    res = LettuceDetector(params, camera).detect(image)
    t2 = time.perf_counter()
    uv = np.array([[h.u, h.v] for h in res.heads], float).reshape(-1, 2)
    sc = score_frame(uv, heads)
    base_uv = np.array([[h.u, h.v] for h in detect_naive(image)], float).reshape(-1, 2)
    base = score_frame(base_uv, heads)
    return {"condition": condition, "seed": seed, **sc, "detections": uv.tolist(),
            "baseline": {k: base[k] for k in ("required", "detected", "matched", "errors_px")},
            "error": res.error, "render_s": t1 - t0, "detect_s": t2 - t1}


def _save(out_dir: Path, r: dict[str, Any], render: Render,
          draw_truth: Callable[[np.ndarray, Any], np.ndarray]) -> None:
    """Annotated frame: truth (``draw_truth``), detections (green: matched, red: false),
    misses circled in magenta."""
    image, heads, _ = render(r["condition"], r["seed"])
    img = draw_truth(image, heads)
    for k, (u, v) in enumerate(r["detections"]):
        col = (0, 0, 255) if k in r["false_pos"] else (0, 255, 0)
        cv2.drawMarker(img, (round(u), round(v)), col, cv2.MARKER_TILTED_CROSS, 14, 2)
    for j in r["missed"]:
        h = heads[j]
        cv2.circle(img, (round(h.u), round(h.v)), round(max(MIN_RADIUS_PX, h.ball_radius_px)),
                   (255, 0, 255), 2)
    cv2.putText(img, f"{r['condition']} seed {r['seed']}: {len(r['missed'])} missed, "
                f"{len(r['false_pos'])} false", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                (255, 255, 255), 1, cv2.LINE_AA)
    out_dir.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out_dir / f"{r['condition']}_{r['seed']:04d}.png"), img)


def summarise(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Pooled recall, precision, F1 and centre-error median / p90 (px) of frame rows."""
    req = sum(r["required"] for r in rows)
    det = sum(r["detected"] for r in rows)
    tp = sum(r["matched"] for r in rows)
    errs = [e for r in rows for e in r["errors_px"]]
    return {"frames": len(rows), "required": req, "detected": det, "matched": tp,
            "recall": tp / req if req else 1.0, "precision": tp / det if det else 1.0,
            "f1": 2 * tp / (req + det) if req + det else 1.0,
            "err_px_median": float(np.median(errs)) if errs else None,
            "err_px_p90": float(np.quantile(errs, 0.9)) if errs else None,
            "refused": sum(1 for r in rows if r["error"])}


def with_baseline(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """``summarise`` of the detector's rows, with the naive baseline's on the same frames
    (``benchmarks/naive_baseline.py``) under ``"baseline"``."""
    s = summarise(rows)
    s["baseline"] = summarise([{**r["baseline"], "error": None} for r in rows])
    return s


def main(argv: list[str] | None, description: str, conditions: Sequence[str], render: Render,
         draw_truth: Callable[[np.ndarray, Any], np.ndarray]) -> int:
    """A world's command line entry: renders, detects, prints the table, returns 0.
    ``render(condition, seed) -> (bgr image, truth heads, CameraModel)``."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--frames", type=int, default=20, help="frames per condition")
    ap.add_argument("--seed", type=int, default=0, help="first frame seed")
    ap.add_argument("--conditions", nargs="+", default=list(conditions),
                    choices=conditions)
    ap.add_argument("--json", type=Path, help="write the scores (and per frame rows) here")
    ap.add_argument("--save", type=Path, help="write annotated frames with misses / false "
                    "positives into this directory")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes")
    a = ap.parse_args(argv)
    jobs = [(c, a.seed + k) for c in a.conditions for k in range(a.frames)]
    t0 = time.perf_counter()
    one = partial(run_one, render)
    if a.jobs > 1:
        with ProcessPoolExecutor(a.jobs) as ex:
            rows = list(ex.map(one, jobs, chunksize=2))
    else:
        rows = [one(j) for j in jobs]
    wall = time.perf_counter() - t0
    table: dict[str, Any] = {}
    print(f"{'condition':<14} {'frames':>6} {'heads':>6} {'found':>6} {'match':>6} "
          f"{'recall':>7} {'prec':>6} {'F1':>6} {'err px p50/p90':>15} "
          f"{'base R':>7} {'base P':>6}")

    def line(name: str, s: dict[str, Any]) -> None:
        e50, e90 = s["err_px_median"], s["err_px_p90"]
        err = "-" if e50 is None else f"{e50:.1f}/{e90:.1f}"
        b = s["baseline"]
        print(f"{name:<14} {s['frames']:6d} {s['required']:6d} {s['detected']:6d} "
              f"{s['matched']:6d} {s['recall']:7.3f} {s['precision']:6.3f} {s['f1']:6.3f} "
              f"{err:>15} {b['recall']:7.3f} {b['precision']:6.3f}")

    for c in a.conditions:
        s = with_baseline([r for r in rows if r["condition"] == c])
        table[c] = s
        line(c, s)
    total = with_baseline(rows)
    table["total"] = total
    line("total", total)
    rs = sum(r["render_s"] for r in rows)
    ds = sum(r["detect_s"] for r in rows)
    print(f"{len(rows)} frames in {wall:.1f} s wall ({a.jobs} jobs); render "
          f"{1000 * rs / len(rows):.0f} ms, detect {1000 * ds / len(rows):.0f} ms per frame")
    if a.save:
        for r in rows:
            if r["missed"] or r["false_pos"]:
                _save(a.save, r, render, draw_truth)
        print(f"annotated frames with errors in {a.save}")
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps({"args": {"frames": a.frames, "seed": a.seed,
                                               "conditions": a.conditions},
                                      "min_visible": MIN_VISIBLE,
                                      "min_radius_px": MIN_RADIUS_PX,
                                      "scores": table, "frames": rows}, indent=1))
    return 0
