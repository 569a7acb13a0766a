"""detect-fit on the fourth development world: ``bench_detect_fit_dev.py --world devset4``.

    python benchmarks/bench_detect_fit_devset4.py [--fit 5] [--held 11] [--seed 0]
        [--conditions ...] [--jobs 2]

See ``benchmarks/bench_detect_fit_dev.py``.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from benchmarks.bench_detect_fit_dev import main as fit_main


def main(argv: list[str] | None = None) -> int:
    """Command line entry: ``bench_detect_fit_dev.main`` on devset4."""
    return fit_main(["--world", "devset4", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    raise SystemExit(main())
