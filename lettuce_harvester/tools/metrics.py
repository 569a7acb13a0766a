"""Run metrics moved to ``sim/metrics.py`` (metrics of a run belong beside the run); this
module re-exports them for existing imports."""

from ..sim.metrics import (  # noqa: F401
    command_changes,
    count_track_toggles,
    d_lc,
    run_metrics,
    summarise_times,
)
