"""CLI glue of the rosbag tools: ``replay`` and ``tune`` subcommands, and ``record_run`` for
``simulate --bag``. The heavy imports (rosbags, matplotlib, tqdm) happen only when a command
runs, so ``lettuce-harvester --help`` works without the optional extras."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from ..sim.config import SimConfig
from ..sim.runner import SimResult


def record_run(path: Path, result: SimResult, storage: str = "mcap",
               sim: SimConfig | None = None) -> Any:
    """Write a simulated run as a rosbag2 (see ``bag_record.record_run``); prints one line to
    stderr (stdout may carry ``--json``). Returns the RecordSummary."""
    from .bag_record import record_run as _record

    try:
        summary = _record(path, result, storage=storage, sim=sim)
    except KeyboardInterrupt:
        print(f"lettuce-harvester: interrupted while recording; no bag written at {path}",
              file=sys.stderr)
        raise
    total = sum(summary.counts.values())
    print(f"bag: {summary.path} ({storage}, {total} messages on {len(summary.counts)} topics"
          f"{'' if summary.complete else ', run INCOMPLETE'}; {summary.verification.text()})",
          file=sys.stderr)
    return summary


def cmd_replay(args: argparse.Namespace) -> int:
    from .outputs import check_new_file, prepare_dir
    from .replay import format_report, output_names, replay, write_outputs

    if args.save_field:
        check_new_file(args.save_field, "--save-field", args.force)
    if args.out:
        prepare_dir(args.out, "--out", output_names(args.mode), args.force)
    rep = replay(args.bag, args.params, args.set or [], args.mode)
    if args.save_field:
        if rep.closed_loop is None:
            from .replay import load_bag_run, reconstruct_row, recorded_sim

            run = load_bag_run(args.bag, need_commands=False)
            recon = reconstruct_row(run, rep.config, recorded_sim(run)[1])
        else:
            recon = rep.closed_loop.reconstruction
        from ..sim.field import save_field
        from .outputs import atomic_path

        with atomic_path(args.save_field) as tmp:
            save_field(recon.field, tmp)
        rep.notes.append(f"reconstructed row saved to {args.save_field}")
    if args.out:
        write_outputs(rep, Path(args.out))
    if args.json:
        print(json.dumps(rep.to_dict()))
    else:
        print(format_report(rep))
    if not rep.complete:
        print(f"lettuce-harvester: replay did not complete: {rep.reason}", file=sys.stderr)
        return 1
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    from ..control.config import load_controller_config
    from .outputs import prepare_dir
    from .tune import (
        OUTPUT_NAMES,
        check_run_limit,
        check_scheduler,
        format_table,
        grid_size,
        parse_grid,
        rows_from_sources,
        sweep,
        write_outputs,
    )

    n_rows = len(args.bag or []) + len(args.field or []) + len(args.scenario or [])
    check_run_limit(grid_size(args.grid), max(n_rows, 1), args.max_runs)  # before parsing
    base = load_controller_config(args.params, "mpc", args.set or [])
    grid = parse_grid(args.grid, base)
    if args.out:
        prepare_dir(args.out, "--out", OUTPUT_NAMES, args.force)
    if args.scheduler:
        check_scheduler(args.scheduler, args.connect_timeout)
    rows = rows_from_sources(base, args.bag or [], args.field or [], args.scenario or [])
    res = sweep(rows, base, grid, workers=args.workers, scheduler=args.scheduler,
                progress=not args.json, max_dlc_m=args.max_dlc / 1000.0,
                wall_budget=args.wall_budget, max_runs=args.max_runs,
                connect_timeout_s=args.connect_timeout)
    files, notes = write_outputs(res, Path(args.out)) if args.out else ([], [])
    best = res.best()
    if args.json:
        print(json.dumps(res.to_dict()))
    else:
        print(f"rows: {', '.join(r.name for r in res.rows)}; {len(res.points)} points")
        print(format_table(res))
        print("best: " + ("none" if best is None else json.dumps(best.overrides))
              + (f"; wrote {', '.join(str(f) for f in files)}" if files else ""))
    for note in notes:
        print(f"lettuce-harvester: {note}", file=sys.stderr)
    if best is None:
        print(f"lettuce-harvester: tune: {res.infeasible_text()}; best_params.yaml not written",
              file=sys.stderr)
        return 1
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``replay`` and ``tune`` to the main CLI's subparsers."""
    p = sub.add_parser("replay", help="replay a rosbag2 open/closed loop with new parameters")
    p.add_argument("bag", help="rosbag2 folder (from simulate --bag or ros2 bag record)")
    p.add_argument("--params", help="controller params file (default: the params recorded "
                   "in the bag, else config/mpc.yaml)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a controller parameter, e.g. mpc.switch_penalty=0.1")
    p.add_argument("--mode", choices=("open", "closed", "both"), default="both")
    p.add_argument("--save-field", metavar="FILE", help="write the reconstructed row (field "
                   "file) for simulate --field")
    p.add_argument("--out", metavar="DIR", help="folder for replay.json and plots")
    p.add_argument("--force", action="store_true",
                   help="replace an existing --save-field file or outputs in --out")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_replay)

    p = sub.add_parser("tune", help="parameter sweep over rows (bags, fields, scenarios)")
    src = p.add_argument_group("rows (at least one)")
    src.add_argument("--bag", action="append", metavar="BAG", help="row reconstructed from a bag")
    src.add_argument("--field", action="append", metavar="FILE", help="field file")
    src.add_argument("--scenario", action="append", metavar="NAME", help="built-in row")
    p.add_argument("--grid", action="append", required=True, metavar="KEY=V1,V2,...",
                   help="parameter values to sweep (repeat for a multi-dimensional grid)")
    p.add_argument("--params", help="base controller params file (default config/mpc.yaml)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a base parameter")
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on a Dask cluster (tcp://host:port; needs dask.distributed)")
    p.add_argument("--max-dlc", type=float, default=10.0, metavar="MM",
                   help="max |d_lc| the best point must keep, mm (default 10)")
    p.add_argument("--wall-budget", action="store_true",
                   help="evaluate with the configured mpc.time_budget_s (results then depend "
                   "on CPU load); default: budget lifted, deterministic")
    p.add_argument("--max-runs", type=int, default=10_000, metavar="N",
                   help="refuse a sweep of more than N runs (points x rows; default 10000); "
                   "raise it to run a larger grid on purpose")
    p.add_argument("--connect-timeout", type=float, default=5.0, metavar="S",
                   help="seconds to wait for the --scheduler (default 5)")
    p.add_argument("--out", metavar="DIR",
                   help="folder for results.json/.csv, pareto.png, best_params.yaml")
    p.add_argument("--force", action="store_true",
                   help="replace results that exist already in --out")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_tune)
