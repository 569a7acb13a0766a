"""Offline tuning: a parameter sweep over a grid, each point simulated on every row.

Rows come from bags (the row reconstructed from detections + odometry, with the recorded
conditions and simulator settings when present), field files or built-in scenarios. Every
(grid point, row) pair is one closed-loop ``simulate`` run; the pairs run in parallel worker
processes (``concurrent.futures.ProcessPoolExecutor``, spawn start method) or, with a scheduler
address, on a Dask cluster (optional extra ``dask[distributed]``). Results are assembled by
(point index, row index), so the table, the Pareto front and the chosen parameters do not
depend on the number of workers or on completion order.

Per point, over all rows: ``max_abs_d_lc`` (m, the worst head of any row; None when a head was
never reached), ``mean_abs_d_lc`` (m, over all reached heads), ``command_changes`` (sum),
``heads`` / ``heads_reached``, ``deadline_misses`` and ``budget_exceeded`` (sums), ``complete``
(every row ran to its end), ``solve_p99_ms`` (the worst row's p99 solve time).

Determinism: the solver's wall-clock budget ``mpc.time_budget_s`` cuts a search short at a
point that depends on CPU load, so by default the sweep evaluates every point with that budget
lifted to its maximum (1 s; the node budget ``mpc.max_nodes`` still applies and is
deterministic): the results are those of a machine fast enough never to hit the clock, and do
not depend on workers, load or order. Points whose p99 solve time exceeds the configured budget
are flagged ``slow`` (they would hit it on this machine). ``wall_budget=True``
(``--wall-budget``) evaluates with the configured budget instead; a point that then hit it is
flagged ``timing_dependent``. ``best_params.yaml`` always keeps the configured budget.

Best point (documented rule): a point is *feasible* when it is complete on every row (each
run harvested its row: drove to the row's end and passed every head) and its max |d_lc| <=
``max_dlc_m``; the best is the feasible point with the fewest command changes (ties: smaller
max |d_lc|, then grid order). There is no fallback: with no feasible point there is no best,
the CLI exits 1 and says so, and ``best_params.yaml`` is not written (an old one in the output
folder is moved to ``best_params.yaml.stale``, so no stale file passes for this sweep's
result). The best is written as a ROS 2 params file (``best_params.yaml``) for
``ros2 run ... --params-file`` and ``simulate --params``. Every output is written to a
temporary file and renamed into place. The CLI exits 0 when a feasible point was found (points
that did not complete are flagged INCOMPLETE in the table and ``complete: false`` in the JSON),
1 when none was.

Limits: a sweep of more than ``max_runs`` (point, row) runs (``--max-runs``, default
``DEFAULT_MAX_RUNS``) is refused before anything is allocated (the grid size is counted from
the value lists); a ``--scheduler`` that does not answer within ``connect_timeout_s`` is an
error naming it.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import sys
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..control.config import ControllerConfig, config_from_flat
from ..params import ParamError, parse_yaml
from ..sim.config import SimConfig
from ..sim.field import Field, load_field

DEFAULT_MAX_DLC_M = 0.010
DEFAULT_MAX_RUNS = 10_000
DEFAULT_CONNECT_TIMEOUT_S = 5.0


class TuneLimitError(ParamError):
    """The sweep is larger than the run limit (``--max-runs``)."""


class SchedulerError(ValueError):
    """The Dask scheduler cannot be reached; the message names it."""


@dataclass(frozen=True)
class TuneRow:
    """One row of the sweep: the field, the simulator settings, where it came from."""

    name: str
    field: Field
    sim: SimConfig
    source: str


def rows_from_sources(cfg: ControllerConfig, bags: Sequence[str | Path] = (),
                      fields: Sequence[str | Path] = (),
                      scenarios: Sequence[str] = ()) -> list[TuneRow]:
    """Rows in the order given: bags (reconstructed with ``cfg``'s tracking and row gate),
    then field files, then built-in scenarios."""
    from ..sim.scenarios import scenario
    from .replay import load_bag_run, reconstruct_row, recorded_sim

    rows: list[TuneRow] = []
    for b in bags:
        run = load_bag_run(b, need_commands=False)
        sim, cond = recorded_sim(run)
        rec = reconstruct_row(run, cfg, cond)
        rows.append(TuneRow(rec.field.name, rec.field, sim, f"bag {b}"))
    for f in fields:
        fld = load_field(f)
        rows.append(TuneRow(fld.name, fld, SimConfig(), f"field {f}"))
    for s in scenarios:
        fld = scenario(s)
        rows.append(TuneRow(fld.name, fld, SimConfig(), f"scenario {s}"))
    if not rows:
        raise ValueError("tune needs at least one row (--bag, --field or --scenario)")
    return rows


def _split_values(text: str) -> list[str]:
    """Split on commas outside brackets: ``[1, 2],[3, 4]`` -> ``['[1, 2]', '[3, 4]']``."""
    out, depth, cur = [], 0, ""
    for ch in text:
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        if ch == "," and depth == 0:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    out.append(cur)
    return [v.strip() for v in out if v.strip()]


def grid_size(items: Iterable[str]) -> int:
    """Number of grid points ``--grid`` items describe (the product of their value counts),
    counted without parsing or validating a value."""
    return math.prod(len(_split_values(item.partition("=")[2])) for item in items)


def check_run_limit(points: int, rows: int, max_runs: int) -> None:
    """TuneLimitError when ``points`` x ``rows`` runs exceed ``max_runs``."""
    if max_runs < 1:
        raise ParamError(f"--max-runs {max_runs} must be >= 1")
    if points * rows > max_runs:
        raise TuneLimitError(
            f"--grid: {points * rows} runs ({points} points x {rows} rows) exceed --max-runs "
            f"{max_runs}; shrink the grid, or raise --max-runs to run it on purpose")


def parse_grid(items: Iterable[str], base: ControllerConfig) -> dict[str, list[Any]]:
    """``["mpc.switch_penalty=0.1,0.2", "mpc.q=[15, 10],[20, 10]"]`` -> {key: values}; every
    value is validated against the schema now (ParamError names key and range)."""
    grid: dict[str, list[Any]] = {}
    for item in items:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise ParamError(f"--grid: {item!r} is not key=v1,v2,...")
        if key in grid:
            raise ParamError(f"--grid: {key!r} given twice")
        try:
            values = [parse_yaml(v, f"--grid: value of {key!r}") for v in _split_values(text)]
        except yaml.YAMLError as exc:
            raise ParamError(f"--grid: values of {key!r} are not valid YAML: {exc}") from None
        if not values:
            raise ParamError(f"--grid: {key!r} has no values")
        for v in values:
            base.replace({key: v}, f"--grid {key}")
        grid[key] = values
    if not grid:
        raise ParamError("tune needs at least one --grid key=v1,v2,...")
    return grid


def grid_points(grid: dict[str, list[Any]]) -> list[dict[str, Any]]:
    """The Cartesian product in a fixed order (keys as given, last key fastest)."""
    keys = list(grid)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*grid.values())]


# --------------------------------------------------------------------------- evaluation


def evaluate_task(task: tuple[int, int, dict[str, Any], TuneRow]) -> tuple[int, int,
                                                                           dict[str, Any]]:
    """Worker: simulate one (point, row) pair; returns (point index, row index, metrics).
    Top-level so it pickles for process pools and Dask."""
    from ..sim.runner import simulate

    i, j, flat, row = task
    cfg = config_from_flat(flat, "tune")
    res = simulate(row.field, cfg, row.sim)
    m = res.metrics
    keep = ("d_lc", "heads", "heads_reached", "max_abs_d_lc", "mean_abs_d_lc",
            "command_changes", "track_toggles", "steps", "end_reason", "complete", "reason",
            "deadline_misses", "solve_time_ms")
    out = {k: m[k] for k in keep}
    out["budget_exceeded"] = res.controller.stats.budget_exceeded
    out["timed_out"] = res.controller.stats.timed_out
    return i, j, out


@dataclass
class PointResult:
    """One grid point: its overrides, the per-row metrics and the aggregate."""

    index: int
    overrides: dict[str, Any]
    rows: list[dict[str, Any]]
    agg: dict[str, Any] = field(default_factory=dict)


def aggregate(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Sweep metrics of one point over its rows (see the module doc)."""
    d = [abs(v) for r in rows for v in r["d_lc"] if v is not None]
    heads = sum(r["heads"] for r in rows)
    reached = sum(r["heads_reached"] for r in rows)
    return {"max_abs_d_lc": max(d) if d and reached == heads else None,
            "worst_reached_abs_d_lc": max(d) if d else None,
            "mean_abs_d_lc": sum(d) / len(d) if d else None,
            "command_changes": sum(r["command_changes"] for r in rows),
            "track_toggles": sum(r["track_toggles"] for r in rows),
            "heads": heads, "heads_reached": reached,
            "deadline_misses": sum(r["deadline_misses"] for r in rows),
            "budget_exceeded": sum(r["budget_exceeded"] for r in rows),
            "timing_dependent": any(r.get("timed_out", 0) > 0 for r in rows),
            "complete": all(r["complete"] for r in rows),
            "solve_p99_ms": max(r["solve_time_ms"]["p99"] for r in rows)}


@dataclass
class SweepResult:
    """All points in grid order, the Pareto front and the chosen point."""

    grid: dict[str, list[Any]]
    rows: list[TuneRow]
    base: ControllerConfig
    points: list[PointResult]
    max_dlc_m: float = DEFAULT_MAX_DLC_M

    def pareto(self) -> list[int]:
        """Indices of complete points not dominated in (command changes, max |d_lc|)."""
        ok = [p for p in self.points if p.agg["complete"] and p.agg["max_abs_d_lc"] is not None]
        front = []
        for p in ok:
            a = (p.agg["command_changes"], p.agg["max_abs_d_lc"])
            dominated = any((q.agg["command_changes"], q.agg["max_abs_d_lc"]) != a
                            and q.agg["command_changes"] <= a[0]
                            and q.agg["max_abs_d_lc"] <= a[1] for q in ok)
            if not dominated:
                front.append(p.index)
        return front

    def feasible(self) -> list[PointResult]:
        """Points complete on every row with max |d_lc| <= ``max_dlc_m`` (module doc)."""
        return [p for p in self.points if p.agg["complete"] and p.agg["max_abs_d_lc"] is not None
                and p.agg["max_abs_d_lc"] <= self.max_dlc_m]

    def best(self) -> PointResult | None:
        """The chosen point (rule in the module doc); None when no point is feasible."""
        good = self.feasible()
        if not good:
            return None
        return min(good, key=lambda p: (p.agg["command_changes"], p.agg["max_abs_d_lc"],
                                        p.index))

    def infeasible_text(self) -> str:
        """Why no point is feasible (for the CLI's message)."""
        n = len(self.points)
        incomplete = sum(not p.agg["complete"] for p in self.points)
        over = sum(p.agg["complete"] and p.agg["max_abs_d_lc"] is not None
                   and p.agg["max_abs_d_lc"] > self.max_dlc_m for p in self.points)
        return (f"no feasible point: of {n} points, {incomplete} did not complete every row "
                f"and {over} exceed max |d_lc| {1000 * self.max_dlc_m:g} mm")

    def best_config(self) -> ControllerConfig | None:
        b = self.best()
        return None if b is None else self.base.replace(b.overrides, "tune best")

    def deterministic_view(self) -> list[tuple[Any, ...]]:
        """Everything that must not depend on workers or timing (no wall or solve times)."""
        return [(p.index, tuple(p.overrides.items()),
                 tuple((tuple(r["d_lc"]), r["command_changes"], r["steps"], r["end_reason"])
                       for r in p.rows)) for p in self.points]

    def to_dict(self) -> dict[str, Any]:
        best = self.best()
        return {"grid": self.grid, "rows": [{"name": r.name, "source": r.source}
                                            for r in self.rows],
                "max_dlc_m": self.max_dlc_m,
                "points": [{"index": p.index, "overrides": p.overrides, **p.agg,
                            "per_row": [{k: v for k, v in r.items() if k != "solve_time_ms"}
                                        for r in p.rows]} for p in self.points],
                "pareto": self.pareto(), "best": None if best is None else best.index,
                "feasible": [p.index for p in self.feasible()],
                "complete": best is not None,
                "reason": "" if best is not None else "no_feasible_point"}


def _import_dask() -> tuple[Any, Any]:
    try:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed
    except ImportError:
        raise ValueError("--scheduler needs the optional extra dask.distributed "
                         "(pip install 'dask[distributed]')") from None
    return Client, dask_completed


def check_scheduler(address: str, timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S) -> None:
    """Fail fast when a ``tcp://host:port`` scheduler does not accept a connection within
    ``timeout_s`` (SchedulerError naming it); other schemes are left to the Dask client."""
    import socket
    from urllib.parse import urlsplit

    _import_dask()
    if not (math.isfinite(timeout_s) and 0.0 < timeout_s <= 600.0):
        raise ParamError(f"--connect-timeout {timeout_s}: expected seconds in (0, 600]")
    if not address.startswith("tcp://"):
        return
    try:
        u = urlsplit(address)
        host, port = u.hostname, u.port
    except ValueError:
        host = port = None
    if not host or port is None:
        raise SchedulerError(f"--scheduler {address}: expected tcp://HOST:PORT")
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        raise SchedulerError(f"--scheduler {address}: cannot connect to the Dask scheduler "
                             f"({exc.strerror or exc or type(exc).__name__}); is it running?"
                             ) from None


def _client(scheduler: str, timeout_s: float) -> Any:
    client_cls, _ = _import_dask()
    try:
        return client_cls(scheduler, timeout=timeout_s)
    except (OSError, TimeoutError) as exc:
        raise SchedulerError(f"--scheduler {scheduler}: no Dask scheduler answered within "
                             f"{timeout_s:g} s ({exc})") from None


def _run_tasks(tasks: list[tuple[int, int, dict[str, Any], TuneRow]], workers: int,
               scheduler: str | None, show: Callable[[], None] | None,
               connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S
               ) -> dict[tuple[int, int], dict[str, Any]]:
    results: dict[tuple[int, int], dict[str, Any]] = {}
    if scheduler:
        _, dask_completed = _import_dask()
        check_scheduler(scheduler, connect_timeout_s)
        with _client(scheduler, connect_timeout_s) as client:
            futures = client.map(evaluate_task, tasks, pure=False)
            for fut in dask_completed(futures):
                i, j, m = fut.result()
                results[(i, j)] = m
                if show:
                    show()
        return results
    if workers <= 1:
        for task in tasks:
            i, j, m = evaluate_task(task)
            results[(i, j)] = m
            if show:
                show()
        return results
    import multiprocessing

    with ProcessPoolExecutor(max_workers=workers,
                             mp_context=multiprocessing.get_context("spawn")) as pool:
        futs = [pool.submit(evaluate_task, t) for t in tasks]
        for fut in as_completed(futs):
            i, j, m = fut.result()
            results[(i, j)] = m
            if show:
                show()
    return results


def sweep(rows: Sequence[TuneRow], base: ControllerConfig, grid: dict[str, list[Any]],
          workers: int = 1, scheduler: str | None = None, progress: bool = False,
          max_dlc_m: float = DEFAULT_MAX_DLC_M, wall_budget: bool = False,
          max_runs: int = DEFAULT_MAX_RUNS,
          connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S) -> SweepResult:
    """Simulate every grid point on every row; deterministic for the same inputs unless
    ``wall_budget`` (see the module doc). TuneLimitError beyond ``max_runs`` runs."""
    if workers < 1:
        raise ValueError(f"--workers {workers} must be >= 1")
    check_run_limit(math.prod(len(v) for v in grid.values()), len(rows), max_runs)
    points = grid_points(grid)
    base_flat = base.flat()
    tasks = []
    for i, over in enumerate(points):
        flat = dict(base_flat)
        flat.update(over)
        if not wall_budget:
            flat["mpc.time_budget_s"] = 1.0
        for j, row in enumerate(rows):
            tasks.append((i, j, flat, row))
    bar = None
    show = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks), file=sys.stderr, unit="run", desc="tune")

        def show() -> None:
            bar.update(1)

    try:
        results = _run_tasks(tasks, workers, scheduler, show, connect_timeout_s)
    finally:
        if bar is not None:
            bar.close()
    out = []
    for i, over in enumerate(points):
        per_row = [results[(i, j)] for j in range(len(rows))]
        out.append(PointResult(i, over, per_row, aggregate(per_row)))
    for p in out:
        budget = float(p.overrides.get("mpc.time_budget_s", base.mpc.time_budget_s))
        p.agg["slow"] = p.agg["solve_p99_ms"] > 1000.0 * budget
    return SweepResult(dict(grid), list(rows), base, out, max_dlc_m)


# ------------------------------------------------------------------------------- outputs


def _mm(v: float | None) -> str:
    return "-" if v is None else f"{1000 * v:.2f}"


def format_table(res: SweepResult) -> str:
    """One line per point: overrides, max/mean |d_lc| (mm), command changes, flags."""
    keys = list(res.grid)
    front = set(res.pareto())
    best = res.best()
    head = ["#", *keys, "max|d_lc|mm", "mean|d_lc|mm", "cmd changes", "heads", "misses",
            "flags"]
    cells = []
    for p in res.points:
        a = p.agg
        flags = ("best " if best is not None and p.index == best.index else "") + \
            ("pareto " if p.index in front else "") + \
            ("timing " if a["timing_dependent"] else "") + \
            ("slow " if a.get("slow") else "") + \
            ("" if a["complete"] else "INCOMPLETE")
        cells.append([str(p.index), *(json.dumps(p.overrides[k]) for k in keys),
                      _mm(a["max_abs_d_lc"]), _mm(a["mean_abs_d_lc"]),
                      str(a["command_changes"]), f"{a['heads_reached']}/{a['heads']}",
                      str(a["deadline_misses"]), flags.strip()])
    widths = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(head)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(head, widths, strict=True))]
    lines += ["  ".join(c.rjust(w) for c, w in zip(row, widths, strict=True)) for row in cells]
    return "\n".join(lines)


def plot_pareto(res: SweepResult, path: Path) -> None:
    """Command changes against max |d_lc| (mm), Pareto front joined, best point marked."""
    from .plots import _plt

    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    pts = [p for p in res.points if p.agg["max_abs_d_lc"] is not None]
    ax.scatter([p.agg["command_changes"] for p in pts],
               [1000 * p.agg["max_abs_d_lc"] for p in pts], s=18, c="grey", label="grid points")
    front = sorted((res.points[i] for i in res.pareto()),
                   key=lambda p: p.agg["command_changes"])
    if front:
        ax.plot([p.agg["command_changes"] for p in front],
                [1000 * p.agg["max_abs_d_lc"] for p in front], "o-", c="tab:blue",
                label="Pareto front")
    best = res.best()
    if best is not None and best.agg["max_abs_d_lc"] is not None:
        ax.scatter([best.agg["command_changes"]], [1000 * best.agg["max_abs_d_lc"]], s=120,
                   marker="*", c="tab:red", zorder=5, label="best")
    ax.axhline(1000 * res.max_dlc_m, ls=":", c="k", lw=0.8)
    ax.set_xlabel("command changes (sum over rows)")
    ax.set_ylabel("max |d_lc| (mm)")
    ax.set_title(f"{len(res.points)} points x {len(res.rows)} rows")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


OUTPUT_NAMES = ("results.json", "results.csv", "pareto.png", "best_params.yaml")
STALE_SUFFIX = ".stale"


def write_outputs(res: SweepResult, out: Path) -> tuple[list[Path], list[str]]:
    """results.json, results.csv, pareto.png and best_params.yaml (only when a point is
    feasible) into ``out``, each written atomically. Without a feasible point an existing
    best_params.yaml is moved to ``best_params.yaml.stale``. Returns (files written, notes)."""
    from .outputs import atomic_path, write_text

    out.mkdir(parents=True, exist_ok=True)
    notes: list[str] = []
    files = [write_text(out / "results.json", json.dumps(res.to_dict(), indent=2))]
    with atomic_path(out / "results.csv") as tmp, tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        keys = list(res.grid)
        w.writerow(["index", *keys, "max_abs_d_lc_m", "mean_abs_d_lc_m", "command_changes",
                    "heads", "heads_reached", "deadline_misses", "timing_dependent",
                    "complete"])
        for p in res.points:
            a = p.agg
            w.writerow([p.index, *(json.dumps(p.overrides[k]) for k in keys),
                        a["max_abs_d_lc"], a["mean_abs_d_lc"], a["command_changes"], a["heads"],
                        a["heads_reached"], a["deadline_misses"], a["timing_dependent"],
                        a["complete"]])
    files.append(out / "results.csv")
    with atomic_path(out / "pareto.png") as tmp:
        plot_pareto(res, tmp)
    files.append(out / "pareto.png")
    cfg = res.best_config()
    best = out / "best_params.yaml"
    if cfg is not None:
        files.append(write_text(best, cfg.to_params_yaml()))
    elif best.exists():
        stale = best.with_name(best.name + STALE_SUFFIX)
        best.replace(stale)
        notes.append(f"no feasible point: moved the old {best} to {stale}")
    return files, notes
