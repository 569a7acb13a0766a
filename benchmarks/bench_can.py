"""CAN bridge benchmark: command -> frame-on-the-bus latency and cyclic-period jitter.

    python benchmarks/bench_can.py [--changes 400] [--jitter-s 4] [--sim-s 120] [--json]

Runs the real-time runner (``lettuce_harvester.can.runner.RealTimeRunner``: its thread does
the cyclic frames, ``set_command`` sends a change in the caller's thread) on a python-can
virtual bus, with a second bus on the same channel listening.

* latency: ``--changes`` command changes at random 5-30 ms intervals; latency is the frame's
  bus time stamp (``time.time()`` taken by the virtual bus inside ``send``) minus
  ``time.time()`` just before ``set_command``. Target p99 <= 1 ms.
* jitter (``--rt-priority N``: runner thread at SCHED_FIFO N): ``--jitter-s`` seconds of an
  unchanged command (refreshed every period by the "controller"): intervals between
  consecutive frames vs ``period_s`` (40 ms). Target p99 |interval - period| <= 1 ms.
* stepped core: ``--sim-s`` seconds of the closed-loop pattern through ``CanActuators``
  (bridge -> virtual bus -> ECU emulator, event-stepped); reported as simulated/wall speed-up.
  Target >= 50x real time (so the CAN path costs the simulator little).

Numbers on a virtual bus measure this code and the Python runtime, not a CAN controller: on
socketcan add the kernel and the wire (~0.25 ms per 8-byte frame at 500 kbit/s).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import random
import statistics
import sys
import time
import uuid
from pathlib import Path

import can

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import itertools

from lettuce_harvester.can.bridge import CanBridge
from lettuce_harvester.can.config import BridgeConfig, BusParams
from lettuce_harvester.can.protocol import CommandFrame, HarvesterProtocol
from lettuce_harvester.can.runner import RealTimeRunner
from lettuce_harvester.control.commands import TrackCommand
from lettuce_harvester.sim.can_actuators import CanActuators

LATENCY_P99_TARGET_MS = 1.0
JITTER_P99_TARGET_MS = 1.0
SPEEDUP_TARGET = 50.0


def _pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(len(s) - 1, max(0, round(q / 100.0 * (len(s) - 1))))]


def _drain(bus: can.BusABC, protocol: HarvesterProtocol) -> list[tuple[float, CommandFrame]]:
    out = []
    while (msg := bus.recv(0.0)) is not None:
        d = protocol.decode(msg)
        if isinstance(d, CommandFrame):
            out.append((msg.timestamp, d))
    return out


def bench_latency(changes: int, seed: int) -> dict[str, float]:
    """Latency of command changes through the real-time runner, ms."""
    protocol = HarvesterProtocol()
    channel = f"bench-{uuid.uuid4().hex}"
    listener = can.Bus(interface="virtual", channel=channel)
    bridge = CanBridge(BridgeConfig(bus=BusParams(interface="virtual", channel=channel)),
                       protocol=protocol)
    rng = random.Random(seed)
    lat_ms: list[float] = []
    missing = 0
    with RealTimeRunner(bridge) as runner:
        cmd = TrackCommand.LEFT
        runner.set_command(cmd)
        time.sleep(0.05)
        _drain(listener, protocol)
        for _ in range(changes):
            time.sleep(rng.uniform(0.005, 0.03))
            cmd = TrackCommand.RIGHT if cmd == TrackCommand.LEFT else TrackCommand.LEFT
            t_call = time.time()
            runner.set_command(cmd)
            frames = _drain(listener, protocol)
            hit = [ts for ts, f in frames if f.command == cmd and ts >= t_call - 1e-6]
            if hit:
                lat_ms.append(1e3 * (hit[0] - t_call))
            else:
                missing += 1
    listener.shutdown()
    return {"n": len(lat_ms), "missing": missing, "p50_ms": _pct(lat_ms, 50),
            "p99_ms": _pct(lat_ms, 99), "max_ms": max(lat_ms)}


def bench_jitter(duration_s: float, rt_priority: int | None = None) -> dict[str, float]:
    """Intervals between cyclic frames of an unchanged command, ms."""
    protocol = HarvesterProtocol()
    channel = f"bench-{uuid.uuid4().hex}"
    listener = can.Bus(interface="virtual", channel=channel)
    cfg = BridgeConfig(bus=BusParams(interface="virtual", channel=channel))
    period = cfg.bridge.period_s
    bridge = CanBridge(cfg, protocol=protocol)
    stamps: list[float] = []
    with RealTimeRunner(bridge, rt_priority=rt_priority) as runner:
        runner.set_command(TrackCommand.STRAIGHT)
        time.sleep(0.1)
        _drain(listener, protocol)
        t_end = time.monotonic() + duration_s
        next_refresh = time.monotonic()
        while time.monotonic() < t_end:
            runner.set_command(TrackCommand.STRAIGHT)  # the controller, unchanged command
            next_refresh += period
            time.sleep(max(0.0, next_refresh - time.monotonic()))
            stamps.extend(ts for ts, _ in _drain(listener, protocol))
    listener.shutdown()
    iv = [1e3 * (b - a) for a, b in itertools.pairwise(stamps)]
    dev = [abs(x - 1e3 * period) for x in iv]
    return {"n": len(iv), "period_ms": 1e3 * period, "mean_ms": statistics.fmean(iv),
            "std_ms": statistics.pstdev(iv), "p99_abs_dev_ms": _pct(dev, 99),
            "max_abs_dev_ms": max(dev),
            "within_1ms": sum(1 for x in dev if x <= 1.0) / len(dev)}


def bench_stepped(sim_s: float, seed: int) -> dict[str, float]:
    """Simulated seconds per wall second of CanActuators in the closed-loop pattern."""
    rng = random.Random(seed)
    act = CanActuators()
    dt = 0.04
    cmd = TrackCommand.STRAIGHT
    steps = round(sim_s / dt)
    t0 = time.perf_counter()
    for k in range(steps):
        if rng.random() < 0.3:
            cmd = rng.choice([TrackCommand.LEFT, TrackCommand.STRAIGHT, TrackCommand.RIGHT])
        t = k * dt
        act.send(t, cmd)
        act.segments(t, t + dt)
    wall = time.perf_counter() - t0
    act.close()
    return {"sim_s": steps * dt, "wall_s": wall, "speedup": steps * dt / wall,
            "us_per_step": 1e6 * wall / steps}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--changes", type=int, default=400, help="command changes timed")
    ap.add_argument("--jitter-s", type=float, default=4.0, help="seconds of cyclic frames")
    ap.add_argument("--sim-s", type=float, default=120.0, help="simulated seconds stepped")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rt-priority", type=int, default=None,
                    help="SCHED_FIFO priority of the runner thread in the jitter run (Linux, "
                    "root/CAP_SYS_NICE); default: normal scheduling")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)  # no ECU here: the stale-status warning is noise
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lat = bench_latency(args.changes, args.seed)
    jit = bench_jitter(args.jitter_s, args.rt_priority)
    stp = bench_stepped(args.sim_s, args.seed)
    ok = {
        "latency": lat["p99_ms"] <= LATENCY_P99_TARGET_MS and lat["missing"] == 0,
        "jitter": jit["p99_abs_dev_ms"] <= JITTER_P99_TARGET_MS,
        "stepped": stp["speedup"] >= SPEEDUP_TARGET,
    }
    if args.json:
        print(json.dumps({"latency": lat, "jitter": jit, "stepped": stp, "ok": ok,
                          "load_1min": load, "cpus": os.cpu_count()}))
        return 0 if all(ok.values()) else 1

    def mark(flag: bool) -> str:
        return "ok" if flag else "MISSED"

    print(f"python {sys.version.split()[0]}, python-can {can.__version__}, virtual bus, "
          f"{os.cpu_count()} CPUs, load {load:.2f} (jitter is mostly OS scheduling: "
          "compare on an idle machine)")
    print(f"command -> frame latency ({lat['n']} changes, {lat['missing']} missing):")
    print(f"  p50 {lat['p50_ms']:.3f} ms   p99 {lat['p99_ms']:.3f} ms "
          f"(target <= {LATENCY_P99_TARGET_MS} ms: {mark(ok['latency'])})   "
          f"max {lat['max_ms']:.3f} ms")
    prio = f"SCHED_FIFO {args.rt_priority}" if args.rt_priority else "normal scheduling"
    print(f"cyclic period ({jit['n']} intervals, nominal {jit['period_ms']:.1f} ms, {prio}):")
    print(f"  mean {jit['mean_ms']:.3f} ms   std {jit['std_ms']:.3f} ms   "
          f"p99 |dev| {jit['p99_abs_dev_ms']:.3f} ms (target <= {JITTER_P99_TARGET_MS} ms: "
          f"{mark(ok['jitter'])})   max |dev| {jit['max_abs_dev_ms']:.3f} ms   "
          f"within 1 ms: {100 * jit['within_1ms']:.1f} %")
    print(f"stepped CanActuators: {stp['sim_s']:.0f} s simulated in {stp['wall_s']:.2f} s = "
          f"{stp['speedup']:.0f}x real time (target >= {SPEEDUP_TARGET:.0f}x: "
          f"{mark(ok['stepped'])}), {stp['us_per_step']:.0f} us per 40 ms step")
    return 0 if all(ok.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
