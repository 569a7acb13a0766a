"""``lettuce-harvester``: simulate, compare, list scenarios and parameters, and the
subcommands of the perception, CAN and rosbag tools."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..allocator import keep_freed_memory
from ..control.config import GROUPS, PRESETS, ControllerConfig, load_controller_config
from ..params import ParamError, specs
from ..sim.config import SimConfig, load_sim_config, resolve_field
from ..sim.field import Field, FieldError
from ..sim.scenarios import SCENARIOS


def _progress(enabled: bool):  # noqa: ANN202 - callback or None
    if not enabled:
        return None

    def show(frac: float) -> None:
        bar = "#" * int(30 * frac)
        sys.stderr.write(f"\r  [{bar:<30}] {100 * frac:5.1f}%")
        sys.stderr.flush()

    return show


def _load(args: argparse.Namespace, preset: str) -> tuple[Field, ControllerConfig, SimConfig]:
    sim_over = list(args.sim_set or [])
    if args.field:  # quoted: a path is a string even if it holds '#' or looks like a number
        sim_over.append(f"sim.field_file={json.dumps(args.field)}")
    if args.scenario:
        sim_over.append(f"sim.scenario={args.scenario}")
    if args.camera:
        sim_over.append(f"sim.camera={args.camera}")
    if args.can:
        sim_over.append(f"sim.actuators={'virtual' if args.can == 'virtual' else 'direct'}")
    if args.seed is not None:
        sim_over.append(f"sim.seed={args.seed}")
    sim = load_sim_config(args.sim_params, sim_over)
    cfg = load_controller_config(args.params, preset, args.set or [])
    return resolve_field(sim.sim), cfg, sim


def _table(rows: list[dict[str, Any]]) -> str:
    cols = [("controller", "controller", "{}"), ("heads", "heads", "{}"),
            ("max |d_lc| mm", "max_abs_d_lc", "{:.1f}"),
            ("mean |d_lc| mm", "mean_abs_d_lc", "{:.1f}"),
            ("<=10 mm", "within_10mm", "{:.0%}"), ("<=25 mm", "within_25mm", "{:.0%}"),
            ("cmd changes", "command_changes", "{}"), ("track toggles", "track_toggles", "{}"),
            ("solve p50 ms", "solve_p50", "{:.2f}"), ("solve p99 ms", "solve_p99", "{:.2f}"),
            ("steps", "steps", "{}"), ("wall s", "wall_time_s", "{:.2f}")]
    cells = []
    for r in rows:
        r = dict(r)
        r["solve_p50"] = r["solve_time_ms"]["p50"]
        r["solve_p99"] = r["solve_time_ms"]["p99"]
        for k in ("max_abs_d_lc", "mean_abs_d_lc"):
            r[k] = None if r[k] is None else 1000.0 * r[k]
        cells.append(["-" if r[k] is None else f.format(r[k]) for _, k, f in cols])
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, (h, _, _) in enumerate(cols)]
    lines = ["  ".join(h.rjust(w) for (h, _, _), w in zip(cols, widths, strict=True))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)) for row in cells]
    return "\n".join(lines)


def _output_names(controllers: Sequence[str]) -> list[str]:
    """The files ``--out`` receives for these controllers."""
    return ["trajectory.png", *(f"d_lc_hist_{n}.png" for n in controllers), "metrics.json"]


def _check_outputs(args: argparse.Namespace, controllers: Sequence[str]) -> None:
    """Refuse unusable or occupied output paths before the run (exit 2, naming the path)."""
    from .outputs import check_new_dir, prepare_dir

    if args.out:
        prepare_dir(args.out, "--out", _output_names(controllers), args.force)
    if getattr(args, "bag", None):
        import importlib.util

        if importlib.util.find_spec("rosbags") is None:
            raise ValueError("--bag needs the optional extra 'bag' (pip install "
                             "'rosbags==0.11.9')")
        check_new_dir(args.bag, "--bag")


def _write_outputs(out: Path, fld: Field, results: dict[str, Any]) -> None:
    from ..sim.closed_loop import tips_array
    from .outputs import atomic_path, write_text
    from .plots import plot_histogram, plot_trajectory

    with atomic_path(out / "trajectory.png") as tmp:
        plot_trajectory(tmp, fld, {name: tips_array(r.log) for name, r in results.items()})
    for name, r in results.items():
        with atomic_path(out / f"d_lc_hist_{name}.png") as tmp:
            plot_histogram(tmp, r.metrics["d_lc"], f"d_lc histogram: {name} ({fld.name})")
    metrics = {name: r.metrics for name, r in results.items()}
    write_text(out / "metrics.json", json.dumps(
        metrics if len(metrics) > 1 else next(iter(metrics.values())), indent=2))


def cmd_simulate(args: argparse.Namespace) -> int:
    from ..sim.runner import simulate

    fld, cfg, sim = _load(args, args.controller)
    _check_outputs(args, [args.controller])
    show = _progress(not args.json and sys.stderr.isatty())
    result = simulate(fld, cfg, sim, keep_outputs=bool(args.bag), progress=show)
    if show:
        sys.stderr.write("\n")
    m = result.metrics
    if result.log.reason == "interrupted":  # Ctrl-C: stop now, record nothing of a partial run
        if args.json:
            print(json.dumps(m))
        skipped = [w for w, a in (("bag", args.bag), ("outputs", args.out)) if a]
        print("lettuce-harvester: interrupted: run did not complete"
              + (f"; {' and '.join(skipped)} not written" if skipped else ""), file=sys.stderr)
        return 130
    if args.out:
        _write_outputs(Path(args.out), fld, {args.controller: result})
    if args.bag:
        from .bag_cmd import record_run  # rosbag tools (optional extra: rosbags)

        record_run(Path(args.bag), result, storage=args.bag_storage, sim=sim)
    if args.json:
        print(json.dumps(m))
    else:
        m = dict(m, controller=args.controller)
        print(f"field: {fld.name} ({len(fld.lettuce)} heads, {len(fld.weeds)} weeds), "
              f"end: {result.log.end_reason}")
        print(_table([m]))
        print("d_lc (mm): " + " ".join("-" if v is None else f"{1000 * v:+.1f}"
                                       for v in m["d_lc"]))
    if not result.log.complete:
        print("lettuce-harvester: " + _incomplete_text(result), file=sys.stderr)
        return 130 if result.log.reason == "interrupted" else 1
    return 0


def _incomplete_text(result: Any) -> str:
    m = result.metrics
    return (f"run did not complete: {result.log.reason} (end: {result.log.end_reason}, "
            f"{m['heads_reached']} of {m['heads']} heads reached)")


def _preset_keys_set(overrides: Sequence[str]) -> list[str]:
    """The ``--set`` keys that a controller preset defines (compare sets those itself)."""
    own = {k for p in PRESETS.values() for k in p}
    return sorted({item.partition("=")[0].strip() for item in overrides} & own)


def cmd_compare(args: argparse.Namespace) -> int:
    from ..sim.runner import simulate

    clash = _preset_keys_set(args.set or [])
    if clash:
        raise ParamError(
            f"--set {', '.join(clash)}: compare sets this itself for each controller ("
            + "; ".join(f"{n}: {', '.join(f'{k}={v}' for k, v in p.items()) or 'defaults'}"
                        for n, p in PRESETS.items())
            + "); to run another controller use simulate --controller NAME --set ...")
    for name in PRESETS:  # bad parameters of any controller: exit 2 before the first run
        _load(args, name)
    _check_outputs(args, list(PRESETS))
    results = {}
    for name in PRESETS:
        fld, cfg, sim = _load(args, name)
        results[name] = simulate(fld, cfg, sim)
        if results[name].log.end_reason == "interrupted":
            print("lettuce-harvester: interrupted", file=sys.stderr)
            return 130
    rows = [dict(r.metrics, controller=n) for n, r in results.items()]
    if args.out:
        _write_outputs(Path(args.out), fld, results)
    if args.json:
        print(json.dumps({n: r.metrics for n, r in results.items()}))
    else:
        print(f"field: {fld.name} ({len(fld.lettuce)} heads)  -- paper Table 3: proposed 117, "
              "law 1 3185, law 2 10 switchings")
        print(_table(rows))
    for n, r in results.items():
        if not r.log.complete:
            print(f"lettuce-harvester: {n}: {_incomplete_text(r)}", file=sys.stderr)
    return 0 if all(r.log.complete for r in results.values()) else 1


def cmd_scenarios(args: argparse.Namespace) -> int:
    from ..sim.scenarios import scenario

    for name in SCENARIOS:
        f = scenario(name)
        c = f.conditions
        print(f"{name:10s} {len(f.lettuce):3d} heads {len(f.weeds):3d} weeds  noise "
              f"{1000 * c.detection_noise:.0f} mm  fp {c.false_positive_rate:.1f}/frame  slip "
              f"{c.slip[0]:.2f}-{c.slip[1]:.2f}  latency {1000 * c.actuator_latency:.0f} ms")
    return 0


def cmd_params(args: argparse.Namespace) -> int:
    for prefix, cls in GROUPS.items():
        for s in specs(cls, prefix):
            print(f"{s.name:32s} {s.default!s:>12s}  {s.range_text():24s} {s.description}")
    return 0


def _add_run_args(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group()
    src.add_argument("--scenario", choices=list(SCENARIOS), help="built-in row (default paper)")
    src.add_argument("--field", help="field YAML file")
    p.add_argument("--params", help="controller params file (default: config/mpc.yaml)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a controller parameter, e.g. mpc.switch_penalty=0.1")
    p.add_argument("--sim-params", help="simulator params file (default: config/sim_vehicle.yaml)")
    p.add_argument("--sim-set", action="append", metavar="KEY=VALUE",
                   help="override a simulator parameter, e.g. sim.seed=3")
    p.add_argument("--camera", choices=("ideal", "rendered"), help="camera model (default ideal)")
    p.add_argument("--can", choices=("direct", "virtual"),
                   help="actuator path: direct, or through the CAN bridge and ECU emulator")
    p.add_argument("--seed", type=int, help="seed of all random processes")
    p.add_argument("--out", help="folder for plots and metrics.json")
    p.add_argument("--force", action="store_true",
                   help="replace outputs that exist already in --out")
    p.add_argument("--json", action="store_true", help="print one JSON object")


# Subcommands of the perception, CAN and rosbag tools, by the module that registers them.
# They import OpenCV, python-can / cantools or rosbags, so they are loaded only when one of
# them (or --help) is asked for: `simulate` starts without those imports.
OPTIONAL_COMMANDS = {"detect": "detect_cmd", "detect-fit": "detect_fit_cmd", "can": "can_cmd",
                     "replay": "bag_cmd", "tune": "bag_cmd"}
CORE_COMMANDS = ("simulate", "compare", "scenarios", "params")


def _register_optional(sub: argparse._SubParsersAction, argv: Sequence[str] | None) -> None:
    import importlib

    words = [a for a in (sys.argv[1:] if argv is None else argv) if not a.startswith("-")]
    if words and words[0] in CORE_COMMANDS:
        return
    for module in dict.fromkeys(OPTIONAL_COMMANDS.values()):
        importlib.import_module(f".{module}", __package__).register(sub)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="lettuce-harvester", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("simulate", help="closed-loop simulation of one row")
    _add_run_args(p)
    p.add_argument("--controller", choices=list(PRESETS), default="mpc")
    p.add_argument("--bag", metavar="DIR", help="record the run as a rosbag2 (must not exist)")
    p.add_argument("--bag-storage", choices=("mcap", "sqlite3"), default="mcap")
    p.set_defaults(func=cmd_simulate)
    p = sub.add_parser("compare", help="all controllers on one row (the paper's Table 3)")
    _add_run_args(p)
    p.set_defaults(func=cmd_compare)
    sub.add_parser("scenarios", help="list the built-in rows").set_defaults(func=cmd_scenarios)
    sub.add_parser("params", help="list controller parameters with ranges").set_defaults(
        func=cmd_params)
    _register_optional(sub, argv)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser(argv).parse_args(argv)
    keep_freed_memory()  # per-frame arrays reuse the heap's pages (see allocator.py)
    try:
        return int(args.func(args) or 0)
    except (ParamError, FieldError, KeyError, ValueError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"lettuce-harvester: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("lettuce-harvester: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. piped into `head`: not an error of ours
        sys.stderr.close()
        return 0


if __name__ == "__main__":
    sys.exit(main())
