"""Detection per imaging condition on the package's rendered frames, and parallax.

    python benchmarks/bench_conditions.py [--frames 24] [--seed 0] [--only NAME ...]

Each condition renders ``frames`` frames along two rows (one young on open soil, one mature
closed canopy, unless the condition fixes the style) with the renderer's conditions
(``sim/camera_render.py``): exposure 0.4x and 1.8x, overcast (dim, bluish, noisy), hard cast
shadows of a low sun from the plants and the machine, heads cut by the image border, pale
(whitish) head balls, a red variety, closed canopy under cast shadows, an oblique camera
(pitched 63 deg below the horizontal), and heads raised 0.15 m above the ground.

Scoring over the whole image (not the paper's window, so that border and oblique views
count): recall over the heads whose ball is wholly in the image ("whole"), and separately
over those cut by the image border with at least 60 % of the ball visible ("cut"; the
detector reports heads with at least half visible); every detection is *claimed*, and is
correct when it lies within 50 mm of any rendered head (also one less than 60 % visible).
Recall = matched required / required, precision = correct / claimed.

Parallax: heads raised to the renderer's ``head_height_m``, detected with
``detector.head_height_m`` 0 (the flat-ground projection) and then the true height; the
ground error (mm) of heads in the paper's window, at its edges (|x| > 0.12 m or y outside
0.98-1.30 m) and inside, median and maximum.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench_detection import make_field  # the same randomised rows

from lettuce_harvester.control.geometry import CameraWindow, Pose, VehicleGeometry
from lettuce_harvester.perception.camera_model import CameraModel, CameraMounting
from lettuce_harvester.perception.detector import DetectorParams, LettuceDetector
from lettuce_harvester.perception.evaluation import match
from lettuce_harvester.sim.camera_render import RenderConditions, SceneRenderer

GATE_M = 0.05
REQUIRED_VISIBLE = 0.6
OBLIQUE = CameraModel(mounting=CameraMounting(y_m=0.75, height_m=1.1, pitch_rad=1.1))


@dataclass(frozen=True)
class Condition:
    """A named rendering condition: scene options, per-frame conditions (drawn from the rng),
    camera and pose spread."""

    name: str
    styles: tuple[str, ...] = ("young", "mature")
    variety: str = "green"
    head_height_m: float = 0.0
    camera: CameraModel | None = None
    lateral_m: float = 0.03  # sigma of the vehicle's lateral offset
    border: bool = False  # poses that put heads across the image border

    def conditions(self, rng: np.random.Generator) -> RenderConditions:
        noise = float(rng.uniform(1.0, 4.0))
        tint = tuple(float(v) for v in 1.0 + rng.uniform(-0.04, 0.04, 3))
        base = RenderConditions(illumination=float(rng.uniform(0.8, 1.2)), noise_sigma=noise,
                                blur_px=int(rng.integers(1, 3)), tint=tint,  # type: ignore
                                shadow_seed=int(rng.integers(0, 2**31)))
        if self.name == "exposure 0.4x":
            return dataclasses.replace(base, illumination=float(rng.uniform(0.38, 0.45)))
        if self.name == "exposure 1.8x":
            return dataclasses.replace(base, illumination=float(rng.uniform(1.7, 1.85)))
        if self.name == "overcast":
            return dataclasses.replace(base, illumination=float(rng.uniform(0.5, 0.65)),
                                       tint=(1.08, 1.0, 0.92), noise_sigma=noise + 2.0)
        if self.name in ("cast shadows", "canopy + shadows", "raised + shadows"):
            return dataclasses.replace(
                base, cast_shadow=float(rng.uniform(0.3, 0.5)),
                machine_shadow=float(rng.uniform(0.3, 0.5)) if rng.random() < 0.6 else 1.0,
                sun_azimuth_rad=float(rng.uniform(0, 2 * np.pi)),
                sun_elevation_deg=float(rng.uniform(20.0, 40.0)))
        return base


CONDITIONS = [
    Condition("nominal"),
    Condition("exposure 0.4x"),
    Condition("exposure 1.8x"),
    Condition("overcast"),
    Condition("cast shadows"),
    Condition("border", border=True),
    Condition("pale balls", variety="pale"),
    Condition("red variety", variety="red"),
    Condition("canopy + shadows", styles=("mature",)),
    Condition("oblique 63 deg", camera=OBLIQUE),
    Condition("raised 0.15 m", head_height_m=0.15),
]


def detector_for(camera: CameraModel, head_height_m: float) -> LettuceDetector:
    """A default detector projecting at ``head_height_m`` (older code: ``plane_height_m``)."""
    names = {f.name for f in dataclasses.fields(DetectorParams)}
    key = "head_height_m" if "head_height_m" in names else "plane_height_m"
    return LettuceDetector(DetectorParams(**{key: head_height_m}), camera)


def frames(cond: Condition, n: int, seed: int):  # noqa: ANN201 - a generator of tuples
    """(style, rendered frame) pairs for one condition, deterministic per seed."""
    per_style = max(1, n // len(cond.styles))
    for s, style in enumerate(cond.styles):
        rng = np.random.default_rng([seed, s, len(cond.name)])
        fld = make_field(rng, style == "mature", 14)
        r = SceneRenderer(fld, cond.camera, seed=seed * 100 + s, style=style,
                          variety=cond.variety, head_height_m=cond.head_height_m)
        y_end = float(fld.lettuce[-1, 1]) - 1.4
        for k in range(per_style):
            y = y_end * k / max(1, per_style - 1) + rng.uniform(-0.02, 0.02)
            x = float(np.interp(y + 1.14, fld.lettuce[:, 1], fld.lettuce[:, 0]))
            if cond.border:  # the row near the left or right edge: heads cut by the border
                x += float(rng.choice([-1.0, 1.0]) * rng.uniform(0.40, 0.50))
            pose = Pose(x + rng.normal(0.0, cond.lateral_m), y, float(rng.normal(0.0, 0.04)))
            yield style, r.render(pose, cond.conditions(rng), k)


def score(frame, heads, cut: bool) -> tuple[int, int, int, int]:  # noqa: ANN001
    """(required, found, claimed, correct) of one frame, whole-image scoring; the required
    heads are the whole balls, or with ``cut`` those cut by the border (>= 60 % visible)."""
    t = frame.truth
    det = np.array([[h.x, h.y] for h in heads]).reshape(-1, 2)
    vis = t.visible_fraction
    req = (vis >= REQUIRED_VISIBLE) & (vis < 1.0) if cut else vis >= 1.0
    # the package's greedy matcher, truth first; nextafter: strictly nearer than GATE_M
    pairs = match(t.heads_vehicle, det, np.full(len(det), np.nextafter(GATE_M, 0.0)))
    return int(req.sum()), sum(1 for i, _, _ in pairs if req[i]), len(det), len(pairs)


def run_condition(cond: Condition, n: int, seed: int) -> dict[str, float]:
    """Recall (whole balls; balls cut by the border), precision and median detect time of
    one condition."""
    dets: dict[int, LettuceDetector] = {}
    req = found = claimed = correct = req_cut = found_cut = 0
    times = []
    for _style, frame in frames(cond, n, seed):
        cam = cond.camera or CameraModel()
        det = dets.setdefault(0, detector_for(cam, cond.head_height_m))
        res = det.detect(frame.image)
        times.append(res.times_ms["total"])
        a, b, c, d = score(frame, res.heads, False)
        req, found, claimed, correct = req + a, found + b, claimed + c, correct + d
        a, b, _, _ = score(frame, res.heads, True)
        req_cut, found_cut = req_cut + a, found_cut + b
    return {"required": req, "recall": found / max(1, req), "claimed": claimed,
            "precision": correct / max(1, claimed), "ms": float(np.median(times)),
            "required_cut": req_cut, "recall_cut": found_cut / max(1, req_cut)}


EDGE_X_M, EDGE_Y_M = 0.12, (0.98, 1.30)


def parallax(n: int, seed: int, height_m: float = 0.15) -> dict[str, dict[str, float]]:
    """Ground error (mm) at the window's edges and inside, flat vs head-height projection."""
    window, geometry = CameraWindow(), VehicleGeometry()
    cond = Condition("raised", head_height_m=height_m, lateral_m=0.08)
    out: dict[str, dict[str, float]] = {}
    for label, z in (("flat (z = 0)", 0.0), (f"z = {height_m:.2f} m", height_m)):
        det = detector_for(CameraModel(), z)
        edge, inner = [], []
        for _style, frame in frames(cond, n, seed):
            t = frame.truth
            heads = det.detect(frame.image).heads
            d = np.array([[h.x, h.y] for h in heads]).reshape(-1, 2)
            for g in t.heads_vehicle[window.contains(t.heads_vehicle, geometry)]:
                if not len(d):
                    continue
                e = float(np.min(np.hypot(*(d - g).T)))
                if e > GATE_M:
                    continue
                at_edge = abs(g[0]) > EDGE_X_M or not EDGE_Y_M[0] <= g[1] <= EDGE_Y_M[1]
                (edge if at_edge else inner).append(1e3 * e)
        def stat(f, v: list[float]) -> float:  # noqa: ANN001 - a numpy reduction
            return float(f(v)) if v else float("nan")  # few frames: maybe no edge head

        out[label] = {"edge_n": len(edge), "edge_median": stat(np.median, edge),
                      "edge_max": stat(np.max, edge), "inner_n": len(inner),
                      "inner_median": stat(np.median, inner), "inner_max": stat(np.max, inner)}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=24, help="frames per condition")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--only", nargs="*", default=None, help="condition names to run")
    ap.add_argument("--no-parallax", action="store_true")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    print(f"{'condition':20} {'whole':>6} {'recall':>7} {'cut':>5} {'recall':>7} "
          f"{'claimed':>8} {'precision':>9} {'ms':>6}")
    for cond in CONDITIONS:
        if args.only and cond.name not in args.only:
            continue
        r = run_condition(cond, args.frames, args.seed)
        print(f"{cond.name:20} {r['required']:6d} {r['recall']:7.3f} {r['required_cut']:5d} "
              f"{r['recall_cut']:7.3f} {r['claimed']:8d} {r['precision']:9.3f} {r['ms']:6.2f}")
    if not args.no_parallax:
        print("parallax, heads 0.15 m above the ground, ground error in the window, mm:")
        for label, v in parallax(args.frames, args.seed).items():
            print(f"  {label:14} edges: median {v['edge_median']:5.1f} max {v['edge_max']:5.1f}"
                  f" ({v['edge_n']} heads); inside: median {v['inner_median']:5.1f} max "
                  f"{v['inner_max']:5.1f} ({v['inner_n']})")
    print(f"{time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
