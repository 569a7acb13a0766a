"""Long fuzz run of the loaders: field files, params files, ``--set`` items, calibration files.

Usage::

    python benchmarks/fuzz_loaders.py --seconds 60 --seed 1
    python benchmarks/fuzz_loaders.py --examples 20000 --kinds field params

Inputs come from ``test/loader_fuzz_inputs.py`` (the same generators as the hypothesis suite in
``test/test_fuzz_loaders.py``, run much longer). Every input must be accepted or refused with
the loader's documented error (ParamError, FieldError for field files) within
``--slow-seconds``; any other exception is a crash and a slower input is a hang. Prints, per
kind, how many inputs were tried, accepted and refused, and each crash or hang with its input;
exits 1 if one was found.
"""

from __future__ import annotations

import argparse
import random
import sys
import tempfile
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test"))  # loader_fuzz_inputs
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from loader_fuzz_inputs import KINDS, load, random_input


def _show(content: str | bytes | list[str], limit: int = 600) -> str:
    text = repr(content)
    return text if len(text) <= limit else text[:limit] + f"... ({len(text)} chars)"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    budget = ap.add_mutually_exclusive_group()
    budget.add_argument("--seconds", type=float, default=None,
                        help="run for this long, wall-clock seconds (default: 30)")
    budget.add_argument("--examples", type=int, default=None,
                        help="run this many inputs in all, spread over the kinds")
    ap.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    ap.add_argument("--kinds", nargs="+", choices=KINDS, default=list(KINDS))
    ap.add_argument("--slow-seconds", type=float, default=5.0,
                    help="an input taking longer than this counts as a hang (default: 5)")
    ap.add_argument("--max-reports", type=int, default=10,
                    help="stop after this many crashes or hangs (default: 10)")
    args = ap.parse_args(argv)
    seconds = args.seconds if args.seconds is not None or args.examples is not None else 30.0

    rng = random.Random(args.seed)
    stats = {k: {"tried": 0, "accepted": 0, "refused": 0, "crashed": 0, "slow": 0,
                 "slowest_s": 0.0} for k in args.kinds}
    found: list[str] = []
    t_end = time.monotonic() + seconds if seconds is not None else float("inf")
    n = 0
    with tempfile.TemporaryDirectory(prefix="fuzz_loaders_") as tmp:
        work = Path(tmp)
        while time.monotonic() < t_end and (args.examples is None or n < args.examples) \
                and len(found) < args.max_reports:
            kind = args.kinds[n % len(args.kinds)]
            n += 1
            name, content = random_input(rng, kind)
            s = stats[kind]
            s["tried"] += 1
            t0 = time.perf_counter()
            try:
                accepted = load(kind, name, content, work)
            except Exception:  # a crash: report it with its input
                s["crashed"] += 1
                found.append(f"CRASH [{kind}, from {name}] input {_show(content)}\n"
                             + traceback.format_exc(limit=6))
                continue
            dt = time.perf_counter() - t0
            s["slowest_s"] = max(s["slowest_s"], dt)
            s["accepted" if accepted else "refused"] += 1
            if dt > args.slow_seconds:
                s["slow"] += 1
                found.append(f"HANG [{kind}, from {name}] {dt:.1f} s, input {_show(content)}")

    print(f"fuzz_loaders: seed {args.seed}, {n} inputs")
    print(f"{'kind':12s} {'tried':>7s} {'accepted':>9s} {'refused':>8s} {'crashed':>8s} "
          f"{'slow':>5s} {'slowest s':>10s}")
    for kind, s in stats.items():
        print(f"{kind:12s} {s['tried']:7d} {s['accepted']:9d} {s['refused']:8d} "
              f"{s['crashed']:8d} {s['slow']:5d} {s['slowest_s']:10.3f}")
    for report in found:
        print("\n" + report)
    print(f"\n{len(found)} crash(es) or hang(s) found" if found else "\nno crash, no hang")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
