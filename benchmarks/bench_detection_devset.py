"""The head detector on the independent "devset" world (benchmarks/devset/generator.py).

Renders ``--frames`` frames per condition in memory, runs
``LettuceDetector(params, camera).detect(image)`` with the frame's camera (the tilted one in
``oblique``) and matches detections to the truth with ``evaluation.match`` (greedy, nearest
first). Heads with at least half of the plant disc in the frame are required; a detection
matched to a head less than half visible counts neither way. Match radius per head:
max(40 px, ball radius px). Prints per condition: recall, precision, F1, median / p90 centre
error (px), and a total.

    python benchmarks/bench_detection_devset.py [--frames 20] [--seed 0] [--conditions ...]
        [--json out.json] [--save DIR] [--jobs N]

This is a DEVELOPMENT set: its failures may be looked at (``--save`` writes annotated frames
of misses and false positives); it is not the held-out test.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.dev_bench import main as bench_main
from benchmarks.devset.generator import CONDITIONS, draw_truth, render


def main(argv: list[str] | None = None) -> int:
    """Command line entry (see benchmarks/dev_bench.py): prints the table, returns 0."""
    return bench_main(argv, (__doc__ or "").split("\n\n")[0], CONDITIONS, render,
                      draw_truth)


if __name__ == "__main__":
    raise SystemExit(main())
