"""Closed-loop benchmark: the paper's Table 3, the robust rows, the lambda sweep that picked
the default switching penalty, the controller's step time, and the wall time of the paper run.

    python benchmarks/bench_closed_loop.py [--sweep] [--timing]

Targets (issue 2): paper row, default MPC: every |d_lc| <= 5 mm and <= 60 command changes;
law 1 > 1000 changes; law 2 mean |d_lc| > 5 mm; robust rows >= 98 % of heads within 10 mm;
the paper run (about 1,500 control steps) in <= 2 s wall.

Step time (issue 10): the wall time (perf_counter) of every ``RowController.step`` of the
default MPC runs, p50 / p99 / p99.9 / max per row and pooled, with the cyclic garbage
collections during each run (``gc.get_stats()`` deltas) and their longest pause; target: max
<= 5 ms on an idle machine (the control period, 40 ms, is a deadline). The machine's load
average is printed with it: on a shared machine the maxima are the scheduler's as much as ours.
``--timing`` runs only this part.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lettuce_harvester.control.config import PRESETS, load_controller_config  # noqa: E402
from lettuce_harvester.control.controller import RowController  # noqa: E402
from lettuce_harvester.control.detections import Detections  # noqa: E402
from lettuce_harvester.control.geometry import Pose  # noqa: E402
from lettuce_harvester.sim.config import SimConfig  # noqa: E402
from lettuce_harvester.sim.runner import simulate  # noqa: E402
from lettuce_harvester.sim.scenarios import SCENARIOS, scenario  # noqa: E402

ROBUST = [n for n in SCENARIOS if n != "paper"]


def fmt(m: dict) -> str:
    return (f"max |d_lc| {1000 * m['max_abs_d_lc']:5.1f} mm  mean {1000 * m['mean_abs_d_lc']:4.1f}"
            f" mm  <=10 mm {m['within_10mm']:6.1%}  changes {m['command_changes']:5d}  toggles "
            f"{m['track_toggles']:5d}  steps {m['steps']:5d}  loop {m['wall_time_s']:5.2f} s")


class StepTimes:
    """Wall time of every RowController.step while active (class-level wrapper), its CPU time
    (this thread's: what is left when the scheduler's preemptions are taken out), and the GC
    collections (per generation) and their longest pause meanwhile."""

    def __init__(self) -> None:
        self.ms: list[float] = []
        self.cpu_ms: list[float] = []
        self.collections = [0, 0, 0]
        self.max_pause_ms = [0.0, 0.0, 0.0]
        self._gc_t0 = 0.0

    def _on_gc(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._gc_t0 = time.perf_counter()
        else:
            g = info["generation"]
            self.max_pause_ms[g] = max(self.max_pause_ms[g],
                                       1000.0 * (time.perf_counter() - self._gc_t0))

    @contextlib.contextmanager
    def active(self):  # noqa: ANN201
        orig, ms, cpu = RowController.step, self.ms, self.cpu_ms

        def timed(ctl: RowController, *args, **kwargs):  # noqa: ANN002, ANN003, ANN202
            t0, c0 = time.perf_counter(), time.thread_time()
            out = orig(ctl, *args, **kwargs)
            ms.append(1000.0 * (time.perf_counter() - t0))
            cpu.append(1000.0 * (time.thread_time() - c0))
            return out

        before = [g["collections"] for g in gc.get_stats()]
        RowController.step = timed
        gc.callbacks.append(self._on_gc)
        try:
            yield self
        finally:
            RowController.step = orig
            gc.callbacks.remove(self._on_gc)
            after = [g["collections"] for g in gc.get_stats()]
            self.collections = [c + b - a for c, a, b in zip(self.collections, before, after,
                                                             strict=True)]

    def line(self) -> str:
        a, cpu = np.asarray(self.ms), np.asarray(self.cpu_ms)
        p50, p99, p999 = np.percentile(a, (50, 99, 99.9))
        c, mp = self.collections, self.max_pause_ms
        return (f"wall p50 {p50:4.2f} p99 {p99:5.2f} p99.9 {p999:5.2f} max {a.max():6.2f} | cpu "
                f"p99.9 {np.percentile(cpu, 99.9):5.2f} max {cpu.max():5.2f} ms ({len(a):5d} "
                f"steps) | GC gen0/1/2 {c[0]:3d}/{c[1]:2d}/{c[2]}, longest {max(mp):4.2f} ms")


def load() -> str:
    return "load average " + " ".join(f"{v:.2f}" for v in os.getloadavg()) + f" ({os.cpu_count()}"\
        " CPUs)"


def step_times() -> None:
    """The controller's step time on the paper row and every 20-head row, default MPC."""
    print(f"\nController step wall time, default MPC (target max <= 5 ms idle); {load()}")
    gc.collect()
    gc.freeze()  # as the nodes do before they spin (nodes/ros_common.run)
    pooled = StepTimes()
    for name in ["paper", *ROBUST]:
        st = StepTimes()
        with st.active():
            simulate(scenario(name), load_controller_config(), SimConfig())
        pooled.ms += st.ms
        pooled.cpu_ms += st.cpu_ms
        pooled.collections = [a + b for a, b in zip(pooled.collections, st.collections,
                                                    strict=True)]
        pooled.max_pause_ms = [max(a, b) for a, b in zip(pooled.max_pause_ms, st.max_pause_ms,
                                                         strict=True)]
        print(f"  {name:8s} {st.line()}")
    print(f"  {'all':8s} {pooled.line()}")
    # A sensor fault: 10,000 detections inside the window in every frame.
    rng = np.random.default_rng(0)
    ctl = RowController()
    flood = StepTimes()
    with flood.active():
        for k in range(100):
            pts = rng.uniform([-0.1, 0.95], [0.1, 1.3], (10000, 2))
            ctl.step(0.04 * k, Pose(0.3, -1.35, 0.0), Detections(0.04 * k, pts))
    print(f"  flood    {flood.line()}: 10,000 detections per frame, "
          f"{ctl.stats.detections_dropped} dropped")
    print(f"  {load()}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", action="store_true", help="also run the lambda sweep")
    ap.add_argument("--timing", action="store_true", help="only the step-time measurement")
    args = ap.parse_args()
    if args.timing:
        step_times()
        return 0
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

    step_times()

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
