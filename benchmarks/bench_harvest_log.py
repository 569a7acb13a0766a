"""Harvest log accuracy: mpc_controller's per-head d_lc estimate vs the simulator's true d_lc.

    python benchmarks/bench_harvest_log.py [--camera ideal rendered] [--rows paper ...]

The cores of sim_vehicle, camera_node (rendered camera) and mpc_controller run in one loop
(``nodes/core_loop.py``); the controller logs each head as its harvest unit tip passes it
(``control/harvest_log.py``: its own head estimate, the odometry tip), the simulator computes
the true d_lc from the true tip and head (``sim/metrics.py``). Targets (issue 13): every
head's estimate within 2 mm of the truth with the ideal camera, 5 mm with the rendered one,
on the built-in rows. A head is matched to the record nearest it (within 5 cm): where the
tracker merged a head with a weed beside it (near_weeds rows: a weed 2-3 cm away, the
tracker's association radius) the record is the merged track's and its error is the
tracker's, and counts "over". A record near no true head ("unmatched") is a track the row
gate accepted where there is no head (rendered camera, gaps row: one before the row, one in
a 0.9 m gap): the log reports what the controller believed.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lettuce_harvester.nodes.core_loop import compare_log, run_cores
from lettuce_harvester.sim.scenarios import SCENARIOS, scenario

TARGET_M = {"ideal": 0.002, "rendered": 0.005}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--camera", nargs="+", default=["ideal", "rendered"],
                    choices=sorted(TARGET_M))
    ap.add_argument("--rows", nargs="+", default=list(SCENARIOS))
    args = ap.parse_args()
    ok = True
    for camera in args.camera:
        target = TARGET_M[camera]
        worst_all, n_all, sum_all, over_all = 0.0, 0, 0.0, 0
        print(f"camera {camera} (target: |estimate - true| <= {1e3 * target:.0f} mm)")
        for name in args.rows:
            t0 = time.perf_counter()
            res = run_cores(scenario(name), camera)
            c = compare_log(res)
            wall = time.perf_counter() - t0
            worst = c.max_abs_error_m
            over = int((abs(c.errors_m) > target).sum())
            row_ok = c.matched == c.reached and c.unmatched_records == 0 and worst <= target
            ok &= row_ok
            worst_all = max(worst_all, worst if c.matched else 0.0)
            n_all += c.matched
            sum_all += float(abs(c.errors_m).sum())
            over_all += over
            true_max = float(abs(res.true_d_lc[abs(res.true_d_lc) >= 0]).max())
            print(f"  {name:14s} logged {c.logged:2d}/{c.reached:2d} reached "
                  f"(unmatched {c.unmatched_records}, missed {c.missed_heads})  error max "
                  f"{1e3 * worst:5.2f} mm mean {1e3 * c.mean_abs_error_m:5.2f} mm, {over} over  "
                  f"(true max |d_lc| {1e3 * true_max:4.1f} mm)  {wall:5.1f} s"
                  f"{'' if row_ok else '  <-- FAIL'}")
        print(f"  all rows: {n_all} heads, error max {1e3 * worst_all:.2f} mm, mean "
              f"{1e3 * sum_all / max(1, n_all):.2f} mm; {over_all} heads over "
              f"{1e3 * target:.0f} mm")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
