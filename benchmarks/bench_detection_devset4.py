"""The head detector on the fourth independent world, "devset4" (benchmarks/devset4/world.py).

Renders ``--frames`` frames per condition in memory (every surface but the ground a cloud
of oriented, coloured points splatted into a depth buffer; sun shadow map, machine, people
and post shadows, sky occlusion; weeds, straw, dead leaves, stones, plastic mulch; a
simulated camera with demosaicing, white-balance error and JPEG), runs
``LettuceDetector(params, camera).detect(image)`` with the frame's camera (height, tilt and
yaw jittered; shifted and tilted in ``border``) and matches detections to the truth with
``evaluation.match`` (greedy, nearest first). The scoring rules are
``benchmarks/dev_bench.py``'s, shared with the other development worlds' benches: heads
with at least half of the plant disc in the frame are required; a detection matched to a
head less than half visible counts neither way; match radius per head max(40 px, ball
radius px). Prints per condition: frames, required heads, counted detections, matches,
recall, precision, F1, median / p90 centre error (px), the baseline's recall and precision,
and a total.

    python benchmarks/bench_detection_devset4.py [--frames 20] [--seed 0] [--conditions ...]
        [--json out.json] [--save DIR] [--jobs N]

This is a DEVELOPMENT set: its failures may be looked at (``--save`` writes annotated frames
of misses and false positives); it is not the held-out test (test/heldout).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.dev_bench import main as bench_main
from benchmarks.devset4.world import CONDITIONS, draw_truth, render


def main(argv: list[str] | None = None) -> int:
    """Command line entry (see benchmarks/dev_bench.py): prints the table, returns 0."""
    return bench_main(argv, (__doc__ or "").split("\n\n")[0], CONDITIONS, render,
                      draw_truth)


if __name__ == "__main__":
    raise SystemExit(main())
