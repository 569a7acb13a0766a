"""Closed loop through the rendered camera: render -> detect -> track -> MPC.

    python benchmarks/bench_rendered_loop.py [--rows paper weeds hard]

Target (issue 3): with the rendered camera on the paper row and the weeds row, every head
within 10 mm. Also prints the time per control step (rendering + detection dominate).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lettuce_harvester.control.config import load_controller_config
from lettuce_harvester.sim.config import SimConfig, SimParams
from lettuce_harvester.sim.runner import simulate
from lettuce_harvester.sim.scenarios import scenario


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", nargs="+", default=["paper", "weeds"])
    args = ap.parse_args()
    ok = True
    for name in args.rows:
        t0 = time.process_time()
        res = simulate(scenario(name), load_controller_config(),
                       SimConfig(sim=SimParams(camera="rendered")))
        cpu = time.process_time() - t0
        m = res.metrics
        worst = max(abs(v) if v is not None else float("inf") for v in m["d_lc"])
        ok &= worst <= 0.010
        print(f"{name:8s} heads {m['heads_reached']}/{m['heads']}  max |d_lc| "
              f"{1000 * worst:5.1f} mm (target <= 10)  mean {1000 * m['mean_abs_d_lc']:4.1f} mm"
              f"  changes {m['command_changes']:3d}  {1000 * cpu / m['steps']:5.1f} ms CPU/step")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
