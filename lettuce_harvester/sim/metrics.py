"""Run metrics: d_lc per head (Figs. 6-8), switching counts (Table 3), solve times."""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np

from ..control.commands import TrackCommand, track_toggles


def d_lc(tips: np.ndarray, heads: np.ndarray) -> np.ndarray:
    """Signed lateral distance harvest-unit centre minus head (m) when the tip passes each
    head's y, linearly interpolated between control steps; NaN for heads never reached."""
    tips = np.asarray(tips, dtype=float).reshape(-1, 2)
    out = np.full(len(heads), np.nan)
    if len(tips) < 2:
        return out
    y = tips[:, 1]
    for j, (hx, hy) in enumerate(np.asarray(heads, dtype=float).reshape(-1, 2)):
        idx = np.flatnonzero((y[:-1] < hy) & (y[1:] >= hy))
        if not len(idx):
            continue
        k = int(idx[0])
        f = (hy - y[k]) / (y[k + 1] - y[k])
        out[j] = tips[k, 0] + f * (tips[k + 1, 0] - tips[k, 0]) - hx
    return out


def command_changes(commands: list[int]) -> int:
    """How often the discrete command changed (the paper's switching count mu_swi)."""
    c = np.asarray(commands)
    return int(np.count_nonzero(c[1:] != c[:-1])) if len(c) > 1 else 0


def count_track_toggles(commands: list[int]) -> int:
    """Relay switchings: a LEFT <-> RIGHT change toggles both tracks."""
    return sum(track_toggles(TrackCommand(a), TrackCommand(b))
               for a, b in itertools.pairwise(commands))


def summarise_times(ms: list[float]) -> dict[str, float]:
    """mean / p50 / p99 / max of solve times in milliseconds (zeros when none)."""
    if not ms:
        return {"mean": 0.0, "p50": 0.0, "p99": 0.0, "max": 0.0}
    a = np.asarray(ms, dtype=float)
    return {"mean": float(a.mean()), "p50": float(np.percentile(a, 50)),
            "p99": float(np.percentile(a, 99)), "max": float(a.max())}


def run_metrics(tips: np.ndarray, heads: np.ndarray, commands: list[int], solve_ms: list[float],
                steps: int, sim_time_s: float, wall_time_s: float) -> dict[str, Any]:
    """The metrics JSON of one run (keys documented in the README)."""
    d = d_lc(tips, heads)
    reached = np.isfinite(d)
    a = np.abs(d[reached])
    n = len(d)
    return {
        "d_lc": [None if not np.isfinite(v) else float(v) for v in d],
        "heads": n,
        "heads_reached": int(reached.sum()),
        "mean_abs_d_lc": float(a.mean()) if len(a) else None,
        "max_abs_d_lc": float(a.max()) if len(a) else None,
        "within_10mm": float((a <= 0.010).sum() / n) if n else 0.0,
        "within_25mm": float((a <= 0.025).sum() / n) if n else 0.0,
        "command_changes": command_changes(commands),
        "track_toggles": count_track_toggles(commands),
        "solve_time_ms": summarise_times(solve_ms),
        "steps": steps,
        "sim_time_s": sim_time_s,
        "wall_time_s": wall_time_s,
    }
