"""The crossing cost against the reference cost, side by side in one run (issue 10, stretch).

    python benchmarks/bench_crossing_cost.py [--rows NAME,...] [--seeds N] [--no-timing]

For the paper row and every built-in row (``lettuce-harvester scenarios``), with the default
parameters and only ``mpc.cost`` changed: max |d_lc|, mean |d_lc|, heads within 10 mm,
command changes, heads reached, solve time p50 / p99 (wall, ms) - reference (eq. 30, the
default before) vs crossing (the predicted tip error at the nearest head's crossing + eq. 30).
Then all rows pooled (target: >= 99 % of heads within 10 mm, every head reached), the paper
row under per-frame detection noise and track slip over ``--seeds`` simulator seeds (the
paper row itself has no randomness: its ideal camera, no slip), and the controller's step
time over the paper row and the nine 20-head rows (CPU p99.9, as bench_closed_loop --timing).

Targets (issue 10): paper row <= 5 mm with <= 40 changes (both costs); stretch <= 3 mm with
<= 25 changes. Wall times on a shared machine are noisy; compare the two columns of one run.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_closed_loop import StepTimes  # noqa: E402

from lettuce_harvester.control.config import load_controller_config  # noqa: E402
from lettuce_harvester.sim.config import SimConfig, SimParams  # noqa: E402
from lettuce_harvester.sim.field import Conditions  # noqa: E402
from lettuce_harvester.sim.runner import simulate  # noqa: E402
from lettuce_harvester.sim.scenarios import SCENARIOS, scenario  # noqa: E402

COSTS = ("reference", "crossing")
TIMING_ROWS = ("paper", "jitter", "curve", "s_curve", "gaps", "noisy", "slip", "latency",
               "weeds", "hard")
SEEDED = {"noise 5 mm + 30 % blobs": Conditions(detection_noise=0.005, false_positive_rate=0.3),
          "slip 0.85-1.0": Conditions(slip=(0.85, 1.0), slip_period=1.0)}


def run(fld, cost: str, seed: int = 0) -> dict:  # noqa: ANN001
    cfg = load_controller_config(overrides=[f"mpc.cost={cost}"])
    return simulate(fld, cfg, SimConfig(sim=SimParams(seed=seed))).metrics


def abs_d(m: dict) -> np.ndarray:
    return np.array([np.inf if v is None else abs(v) for v in m["d_lc"]])


def cell(m: dict) -> str:
    d = abs_d(m)
    reached = np.isfinite(d)
    t = m["solve_time_ms"]
    return (f"{1000 * d.max():5.1f} {1000 * d[reached].mean():4.1f} {m['within_10mm']:5.0%} "
            f"{m['command_changes']:4d} {int(reached.sum()):2d}/{len(d):<2d} "
            f"{t['p50']:4.2f} {t['p99']:4.2f}")


HEAD = "max  mean  <=10 chg heads  p50  p99"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", default=",".join(SCENARIOS), help="comma-separated built-in rows")
    ap.add_argument("--seeds", type=int, default=5, help="simulator seeds for the noisy paper "
                    "row (0 to skip)")
    ap.add_argument("--no-timing", action="store_true", help="skip the step-time part")
    args = ap.parse_args()
    rows = [r for r in args.rows.split(",") if r]
    print("max / mean |d_lc| mm, heads within 10 mm, command changes, heads reached, solve "
          "p50 / p99 ms")
    print(f"{'row':17s} | {'reference (eq. 30)':^37s} | {'crossing':^37s}")
    print(f"{'':17s} | {HEAD:37s} | {HEAD:37s}")
    pooled = {c: [] for c in COSTS}
    changes = {c: 0 for c in COSTS}
    done = {c: 0 for c in COSTS}
    for name in rows:
        ms = {c: run(scenario(name), c) for c in COSTS}
        for c in COSTS:
            pooled[c].append(abs_d(ms[c]))
            changes[c] += ms[c]["command_changes"]
            done[c] += bool(ms[c]["complete"] and ms[c]["end_reason"] == "row_done")
        print(f"{name:17s} | {cell(ms['reference']):37s} | {cell(ms['crossing']):37s}",
              flush=True)
    print(f"\nAll {len(rows)} rows pooled (target >= 99 % within 10 mm, every head reached):")
    for c in COSTS:
        d = np.concatenate(pooled[c])
        print(f"  {c:9s}: {np.mean(d <= 0.010):6.2%} within 10 mm ({int(np.sum(d > 0.010))} of "
              f"{len(d)} over), {np.mean(d <= 0.005):6.2%} within 5 mm, "
              f"{int(np.isfinite(d).sum())}/{len(d)} heads reached, {done[c]}/{len(rows)} rows "
              f"done, {changes[c] / len(rows):5.1f} changes per row")

    if args.seeds:
        print(f"\nPaper row with noise or slip, seeds 0-{args.seeds - 1} (max |d_lc| mm / "
              "changes per seed)")
        for label, cond in SEEDED.items():
            fld = dataclasses.replace(scenario("paper"), conditions=cond)
            for c in COSTS:
                res = [run(fld, c, s) for s in range(args.seeds)]
                mx = [1000 * float(abs_d(m).max()) for m in res]
                ch = [m["command_changes"] for m in res]
                cells = " ".join(f"{a:4.1f}/{b:<3d}" for a, b in zip(mx, ch, strict=True))
                print(f"  {label:24s} {c:9s}: {cells}  | worst {max(mx):4.1f} mm, mean "
                      f"{np.mean(ch):5.1f} changes", flush=True)

    if not args.no_timing:
        load = " ".join(f"{v:.2f}" for v in os.getloadavg())
        print(f"\nController step time, paper + nine 20-head rows (load average {load}, "
              f"{os.cpu_count()} CPUs)")
        for c in COSTS:
            st = StepTimes()
            cfg = load_controller_config(overrides=[f"mpc.cost={c}"])
            with st.active():
                for name in TIMING_ROWS:
                    simulate(scenario(name), cfg, SimConfig())
            print(f"  {c:9s}: {st.line()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
