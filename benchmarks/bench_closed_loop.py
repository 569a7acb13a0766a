"""Closed-loop benchmark: the paper's Table 3, the robust rows, the lambda sweep that picked
the default switching penalty, and the wall time of the paper run.

    python benchmarks/bench_closed_loop.py [--sweep]

Targets (issue 2): paper row, default MPC: every |d_lc| <= 5 mm and <= 60 command changes;
law 1 > 1000 changes; law 2 mean |d_lc| > 5 mm; robust rows >= 98 % of heads within 10 mm;
the paper run (about 1,500 control steps) in <= 2 s wall.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lettuce_harvester.control.config import PRESETS, load_controller_config  # noqa: E402
from lettuce_harvester.sim.config import SimConfig  # noqa: E402
from lettuce_harvester.sim.runner import simulate  # noqa: E402
from lettuce_harvester.sim.scenarios import SCENARIOS, scenario  # noqa: E402

ROBUST = [n for n in SCENARIOS if n != "paper"]


def fmt(m: dict) -> str:
    return (f"max |d_lc| {1000 * m['max_abs_d_lc']:5.1f} mm  mean {1000 * m['mean_abs_d_lc']:4.1f}"
            f" mm  <=10 mm {m['within_10mm']:6.1%}  changes {m['command_changes']:5d}  toggles "
            f"{m['track_toggles']:5d}  steps {m['steps']:5d}  loop {m['wall_time_s']:5.2f} s")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", action="store_true", help="also run the lambda sweep")
    args = ap.parse_args()
    print("Paper row (Table 3: proposed 117, law 1 3185, law 2 10 switchings)")
    for name in PRESETS:
        m = simulate(scenario("paper"), load_controller_config(preset=name), SimConfig()).metrics
        print(f"  {name:15s} {fmt(m)}")
    print("\nRobust rows, default MPC (target >= 98 % of all heads within 10 mm)")
    alld = []
    for name in ROBUST:
        m = simulate(scenario(name), load_controller_config(), SimConfig()).metrics
        alld += [np.inf if v is None else abs(v) for v in m["d_lc"]]
        print(f"  {name:15s} {fmt(m)}")
    alld = np.array(alld)
    print(f"  all {len(alld)} heads: {np.mean(alld <= 0.010):.1%} within 10 mm, "
          f"{np.mean(alld <= 0.005):.1%} within 5 mm")

    if args.sweep:
        print("\nSwitching penalty sweep (picks mpc.switch_penalty): paper row | robust rows")
        for lam in (0.0, 0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.5):
            cfg = load_controller_config(overrides=[f"mpc.switch_penalty={lam}"])
            p = simulate(scenario("paper"), cfg, SimConfig()).metrics
            d, ch = [], 0
            for name in ROBUST:
                m = simulate(scenario(name), cfg, SimConfig()).metrics
                d += [np.inf if v is None else abs(v) for v in m["d_lc"]]
                ch += m["command_changes"]
            d = np.array(d)
            print(f"  lambda {lam:4.2f}: paper max {1000 * p['max_abs_d_lc']:5.1f} mm, "
                  f"{p['command_changes']:4d} changes | robust <=10 mm {np.mean(d <= 0.01):6.1%}"
                  f", max {1000 * d.max():6.1f} mm, {ch / len(ROBUST):5.1f} changes/row")

    print("\nWall time of the paper run as a whole command (3 runs, median)")
    cmd = [sys.executable, "-m", "lettuce_harvester.tools.cli", "simulate", "--scenario",
           "paper", "--json"]
    walls = []
    for _ in range(3):
        t0 = time.perf_counter()
        subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
        walls.append(time.perf_counter() - t0)
    loop = simulate(scenario("paper"), load_controller_config(), SimConfig()).metrics
    print(f"  process {np.median(walls):.2f} s (incl. interpreter start and imports), "
          f"control loop {loop['wall_time_s']:.2f} s for {loop['steps']} steps "
          f"({1000 * loop['wall_time_s'] / loop['steps']:.2f} ms/step)   (target <= 2 s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
