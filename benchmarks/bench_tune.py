"""Tuning benchmark: a 3 x 3 x 3 grid on 5 rows with 2 worker processes (target < 60 s).

    python benchmarks/bench_tune.py [--workers 2] [--rows paper,jitter,curve,gaps,noisy]

Grid: mpc.switch_penalty {0.1, 0.2, 0.4} x mpc.horizon_steps {9, 11, 13} x mpc.q
{[10, 10], [15, 10], [25, 10]}: 27 points x 5 rows = 135 closed-loop runs. Prints the wall
time next to the target, the cost per run, the CPU count and load (the sweep is CPU-bound:
its floor is runs x seconds-per-run / workers), and the best point.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lettuce_harvester.control.config import load_controller_config
from lettuce_harvester.tools.tune import parse_grid, rows_from_sources, sweep

TARGET_S = 60.0
GRID = ["mpc.switch_penalty=0.1,0.2,0.4", "mpc.horizon_steps=9,11,13",
        "mpc.q=[10, 10],[15, 10],[25, 10]"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rows", default="paper,jitter,curve,gaps,noisy")
    args = ap.parse_args(argv)
    base = load_controller_config()
    grid = parse_grid(GRID, base)
    rows = rows_from_sources(base, scenarios=args.rows.split(","))
    t0 = time.perf_counter()
    res = sweep(rows, base, grid, workers=args.workers, progress=True)
    wall = time.perf_counter() - t0
    runs = len(res.points) * len(rows)
    steps = sum(r["steps"] for p in res.points for r in p.rows)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"{len(res.points)} points x {len(rows)} rows = {runs} runs, {steps} control steps, "
          f"{args.workers} workers, {os.cpu_count()} CPUs, load {load:.1f}")
    print(f"wall {wall:.1f} s (target < {TARGET_S:.0f} s: "
          f"{'ok' if wall < TARGET_S else 'MISSED'}); {wall * args.workers / runs:.2f} "
          f"worker-s per run, {1e3 * wall * args.workers / steps:.2f} worker-ms per step")
    best = res.best()
    if best is not None:
        a = best.agg
        print(f"best #{best.index} {best.overrides}: max |d_lc| "
              f"{1000 * (a['max_abs_d_lc'] or float('nan')):.2f} mm, "
              f"{a['command_changes']} command changes")
    print(f"points whose p99 solve time exceeds mpc.time_budget_s (flagged slow): "
          f"{sum(p.agg['slow'] for p in res.points)}; evaluated with the wall-clock budget "
          "lifted (deterministic)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
