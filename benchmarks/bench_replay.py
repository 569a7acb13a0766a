"""Replay benchmark: how much faster than real time a detections + odometry bag replays.

    python benchmarks/bench_replay.py [--scenario jitter] [--storage mcap] [--repeat 3]

Simulates one built-in row, records it as a rosbag2 in a temporary folder (not timed), then
times each replay stage (best of ``--repeat``) and prints its real-time factor (recorded
duration / wall time) next to the target (>= 100x for replaying the bag):

* read: open the bag, check counts/stamps, decode detections + odometry + commands,
* reconstruct: HeadTracker + RowGate over every frame (the closed loop's row),
* open loop: a fresh RowController stepped through the recording (one MPC solve per step),
* closed loop: re-simulation on the reconstructed row (the simulator's own speed).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lettuce_harvester.control.config import load_controller_config
from lettuce_harvester.sim.runner import simulate
from lettuce_harvester.sim.scenarios import SCENARIOS, scenario
from lettuce_harvester.tools.bag_record import record_run
from lettuce_harvester.tools.replay import (
    load_bag_run,
    reconstruct_row,
    recorded_sim,
    replay_closed_loop,
    replay_open_loop,
)

TARGET_RTF = 100.0


def best_of(n: int, fn: Callable[[], Any]) -> tuple[float, Any]:
    """(min wall time s, last result) over ``n`` calls."""
    best, out = float("inf"), None
    for _ in range(n):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", choices=list(SCENARIOS), default="jitter")
    ap.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    cfg = load_controller_config()
    res = simulate(scenario(args.scenario), cfg, keep_outputs=True)
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        rec = record_run(bag, res, storage=args.storage)
        size = sum(f.stat().st_size for f in bag.iterdir()) / 1e6
        t_read, run = best_of(args.repeat, lambda: load_bag_run(bag))
        rcfg = res.config
        cond = recorded_sim(run)[1]
        t_rec, recon = best_of(args.repeat, lambda: reconstruct_row(run, rcfg, cond))
        t_open, ol = best_of(args.repeat, lambda: replay_open_loop(run, rcfg))
        t_closed, cl = best_of(1, lambda: replay_closed_loop(run, rcfg, recon))
    dur = run.duration_s
    print(f"row {args.scenario}: {res.log.steps} steps, {dur:.1f} s recorded, bag "
          f"{size:.1f} MB ({args.storage}, {sum(rec.counts.values())} messages), "
          f"{len(run.det_t)} detection frames")
    print(f"{'stage':28s} {'wall s':>8s} {'x real time':>12s}  target")
    rows = [("read + decode", t_read), ("reconstruct row", t_rec),
            ("read + reconstruct", t_read + t_rec), ("open loop (controller)", t_open),
            ("read + open loop", t_read + t_open), ("closed loop (re-sim)", t_closed)]
    for name, t in rows:
        rtf = dur / t
        mark = "ok" if rtf >= TARGET_RTF else "below"
        print(f"{name:28s} {t:8.3f} {rtf:12.1f}  >= {TARGET_RTF:.0f}x {mark}")
    s = ol.summary(run.recorded_solve_ms())
    print(f"open loop: {s['differ']} of {s['compared']} commands differ; solve ms p50 "
          f"{s['solve_time_ms_new']['p50']:.2f} (controller step cost bounds the open loop at "
          f"{dur / t_open:.0f}x)")
    print(f"closed loop: d_lc change max "
          f"{1000 * (cl.summary()['d_lc_change_max_m'] or 0.0):.3f} mm, heads "
          f"{len(recon.field.lettuce)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
