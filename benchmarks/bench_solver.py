"""Solver benchmark: exact sphere decoder vs exhaustive enumeration vs the paper's method.

Instances are the problems real closed-loop runs pose (paper row and the `hard` row, with and
without the switching penalty, warm starts as the controller gives them) plus cold random
ones. Prints per-solve times, the enumeration/sphere speed ratio measured in the same run,
and the paper method's cost gap. Targets (issue 2): ratio >= 20x, sphere p99 <= 2 ms.
Issue 10: the objects each solver leaves in reference cycles per solve (target 0: cyclic
garbage is what triggers the collector's pauses in the control loop), and every solver's time
budget (enumeration at N = 13 and 16 under the default 20 ms and a 1 ms budget).

    python benchmarks/bench_solver.py [--every 5] [--enum 60] [--cost reference|crossing]
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))  # solver_instances
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from solver_instances import closed_loop_problems, random_problems

from lettuce_harvester.control.solvers import EnumerationSolver, NeighbourhoodSolver, SphereDecoder


def timed(solver, items) -> tuple[np.ndarray, list]:  # noqa: ANN001
    """Per-solve CPU time of this thread (ms): unlike wall time it does not count the time the
    shared machine's scheduler gives to other processes. ``WALL`` collects wall times."""
    ts, res = [], []
    for p, warm in items:
        w0, t0 = time.perf_counter(), time.thread_time()
        r = solver.solve(p, warm)
        ts.append(1000.0 * (time.thread_time() - t0))
        WALL.append(1000.0 * (time.perf_counter() - w0))
        res.append(r)
    return np.array(ts), res


WALL: list[float] = []


def pct(a: np.ndarray) -> str:
    return (f"p50 {np.percentile(a, 50):7.3f}  p99 {np.percentile(a, 99):7.3f}  "
            f"p99.9 {np.percentile(a, 99.9):7.3f}  max {a.max():7.3f} ms")


def cyclic_garbage(solver, items) -> float:  # noqa: ANN001
    """Objects left in reference cycles per solve (found by a collection, kept by SAVEALL)."""
    gc.collect()
    gc.set_debug(gc.DEBUG_SAVEALL)
    try:
        gc.garbage.clear()
        for p, warm in items:
            solver.solve(p, warm, 0.02)
        gc.collect()
        return len(gc.garbage) / len(items)
    finally:
        gc.set_debug(0)
        gc.garbage.clear()


def budgets() -> None:
    print("\ntime budgets (wall time per solve; cold random instances, lambda = 0.2)")
    for n in (13, 16):
        probs = random_problems(5, 0.2, seed=1, horizon=n)
        en = EnumerationSolver(probs[0].hessian)
        for budget in (None, 0.02, 0.001):
            ts, flagged = [], 0
            for p in probs[: 2 if budget is None and n == 16 else 5]:
                t0 = time.perf_counter()
                r = en.solve(p, None, budget)
                ts.append(1000.0 * (time.perf_counter() - t0))
                flagged += r.budget_exceeded
            label = "none" if budget is None else f"{1000 * budget:g} ms"
            print(f"  enumeration N = {n}, budget {label:6s}: mean {np.mean(ts):7.1f}  max "
                  f"{max(ts):7.1f} ms, budget_exceeded {flagged}/{len(ts)}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--every", type=int, default=5, help="keep every k-th closed-loop problem")
    ap.add_argument("--enum", type=int, default=60, help="instances also solved by enumeration")
    ap.add_argument("--cost", choices=("reference", "crossing"), default="reference",
                    help="mpc.cost of the closed-loop runs (crossing: a new Hessian per "
                    "problem, so every solver refactors it: enumeration ~10 ms of it)")
    args = ap.parse_args()
    ok = True
    for lam in (0.0, 0.2):
        items = closed_loop_problems(lam, ("paper", "hard"), args.every, args.cost)
        h = items[0][0].hessian
        sd, nb, en = SphereDecoder(h), NeighbourhoodSolver(h), EnumerationSolver(h)
        WALL.clear()
        t_sd, r_sd = timed(sd, items)
        wall_sd = np.array(WALL)
        t_nb, r_nb = timed(nb, items)
        sub = items[:: max(1, len(items) // args.enum)][: args.enum]
        t_en, r_en = timed(en, sub)
        t_sd_sub, r_sd_sub = timed(sd, sub)
        exact = all(abs(a.objective - b.objective) < 1e-9 for a, b in zip(r_sd_sub, r_en,
                                                                        strict=True))
        gap = np.array([b.objective - a.objective for a, b in zip(r_sd, r_nb, strict=True)])
        ratio = float(np.median(t_en) / np.median(t_sd_sub))
        nodes = np.array([r.nodes for r in r_sd])
        print(f"\nlambda = {lam}: {len(items)} closed-loop instances (paper + hard rows, "
              f"mpc.cost {args.cost}), CPU time per solve")
        print(f"  sphere decoder   {pct(t_sd)}   nodes p50 {np.median(nodes):.0f} "
              f"max {nodes.max()}")
        print(f"  paper method     {pct(t_nb)}")
        print(f"  enumeration      {pct(t_en)}   ({len(sub)} instances)")
        print(f"  exact = enumeration on all {len(sub)}: {exact}")
        print(f"  enumeration / sphere median time: {ratio:6.1f}x   (target >= 20x)")
        print(f"  sphere p99: {np.percentile(t_sd, 99):.3f} ms CPU, "
              f"{np.percentile(wall_sd, 99):.3f} ms wall   (target <= 2 ms)")
        print(f"  paper method cost gap: suboptimal on {np.mean(gap > 1e-9):.1%} of instances, "
              f"mean gap {gap.mean():.4f}, max {gap.max():.4f} (objective units)")
        print(f"  cyclic garbage per solve (target 0): sphere {cyclic_garbage(sd, items):.1f}, "
              f"paper method {cyclic_garbage(nb, items):.1f}, enumeration "
              f"{cyclic_garbage(en, sub[:10]):.1f} objects")
        ok &= exact and ratio >= 20.0
    # Cold random instances: the harder case with no warm start.
    for lam in (0.0, 0.2):
        probs = [(p, None) for p in random_problems(200, lam, seed=42)]
        t, res = timed(SphereDecoder(probs[0][0].hessian), probs)
        nodes = np.array([r.nodes for r in res])
        print(f"\ncold random instances, lambda = {lam}: sphere {pct(t)}  nodes p50 "
              f"{np.median(nodes):.0f} p99 {np.percentile(nodes, 99):.0f} max {nodes.max()}")
    budgets()
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
