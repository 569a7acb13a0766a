"""The head detector on the fifth independent world, "devset5" (benchmarks/devset5/world.py).

Renders ``--frames`` frames per condition of a lettuce bed built as a layered 2.5-D height
field (soil, then the two highest leaf surfaces per cell: blades, solid balls and their
wrapper leaves, so touching plants overlap by height) and ray-marched from the frame's
camera, with sun shadows marched through the same field, sky occlusion from horizon
searches, machine-hood and dappling casters, and a simulated camera (exposure error, white
balance, vignetting, blur, noise, JPEG). Runs the detector with the frame's camera and
scores it with ``benchmarks/dev_bench.py``'s rules shared by every development world.

    python benchmarks/bench_detection_devset5.py [--frames 20] [--seed 0] [--conditions ...]
        [--json out.json] [--save DIR] [--jobs N]

This is a DEVELOPMENT set: its failures may be looked at (``--save`` writes annotated frames
of misses and false positives); it is not the held-out test (test/heldout).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.dev_bench import main as bench_main
from benchmarks.devset5.world import CONDITIONS, draw_truth, render


def main(argv: list[str] | None = None) -> int:
    """Command line entry (see benchmarks/dev_bench.py): prints the table, returns 0."""
    return bench_main(argv, (__doc__ or "").split("\n\n")[0], CONDITIONS, render,
                      draw_truth)


if __name__ == "__main__":
    raise SystemExit(main())
