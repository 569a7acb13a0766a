"""detect-fit benchmark: fit time and F1 before/after, on the fit photos and on held-back ones.

    python benchmarks/bench_detect_fit.py [--fit 5] [--held 10] [--seeds 1 2 3] [--diameters]

Per field seed: the baby-cos rows (``sim/field_photos.py``: 9-13 cm heads with a darker
heart, a variety the defaults were not made for) and, as a control, the same rows with the
default appearance (young heads 15-22 cm, where the defaults were tuned). ``--fit`` photos
are labelled with head centres (``--diameters``: and head diameters) and fitted; ``--held``
other photos, at other places and exposures, are scored with the defaults and the fitted
parameters (greedy matching as ``detect --eval``).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lettuce_harvester.perception.camera_model import CameraModel
from lettuce_harvester.perception.detector import DetectorParams
from lettuce_harvester.perception.fit import Sample, evaluate, fit
from lettuce_harvester.perception.image_setup import setup_for
from lettuce_harvester.perception.labels import LabelPoint
from lettuce_harvester.sim.camera_render import Variety
from lettuce_harvester.sim.field_photos import BABY_COS, baby_cos_renderer, photo_set


def _samples(photos: list, diameters: bool) -> list[Sample]:
    setup = setup_for(CameraModel(), 640, 480)
    return [Sample(p.name, p.image, setup,
                   [LabelPoint(float(u), float(v), float(d) if diameters else float("nan"))
                    for u, v, d in p.heads]) for p in photos]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fit", type=int, default=5, help="labelled photos to fit on")
    ap.add_argument("--held", type=int, default=10, help="held-back photos to score")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3], help="field seeds")
    ap.add_argument("--diameters", action="store_true", help="labels carry head diameters")
    args = ap.parse_args()
    print(f"{'scene':<10} {'seed':>4} {'heads':>5} {'fit s':>6} {'evals':>5} "
          f"{'fit F1 before/after':>20} {'held F1 default/fitted':>23} "
          f"{'held recall':>12} {'held prec':>10}")
    for name, variety in (("baby-cos", BABY_COS), ("default", Variety())):
        for seed in args.seeds:
            r = baby_cos_renderer(seed, variety)
            fit_set = _samples(photo_set(r, range(args.fit), seed=seed + 100), args.diameters)
            held = _samples(photo_set(r, range(20, 20 + args.held), seed=seed + 200),
                            args.diameters)
            t0 = time.perf_counter()
            res = fit(fit_set)
            sec = time.perf_counter() - t0
            d = evaluate(held, DetectorParams())
            f = evaluate(held, res.params)
            print(f"{name:<10} {seed:>4} {d.labelled:>5} {sec:>6.1f} {res.evaluations:>5} "
                  f"{res.before.f1:>9.3f}/{res.after.f1:<10.3f} {d.f1:>11.3f}/{f.f1:<11.3f} "
                  f"{d.recall:>5.2f}/{f.recall:<6.2f} {d.precision:>4.2f}/{f.precision:<5.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
