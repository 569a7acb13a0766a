"""Smoke check of the devset4 world (a script, not a pytest test).

Renders one frame per condition, checks image shape and dtype, determinism (the same seed
renders the identical image), that truth heads project inside or near the image, and that an
unknown condition raises ValueError; writes a contact sheet to /tmp/devset4_look/sheet.png.

Run ``python -m benchmarks.devset4.check_world [seed]`` from the repository root, or
``python benchmarks/devset4/check_world.py [seed]``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
"""The repository root (so ``python benchmarks/devset4/check_world.py`` works too)."""

OUT = Path("/tmp/devset4_look")
CLUTTERED = ("weeds_chlorotic", "weeds_dense", "straw_mulch", "dead_leaves", "soil_clutter",
             "young_weedy")


def main(seed: int = 0) -> int:
    """Run the checks; returns a process exit code (0 = all passed)."""
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    from benchmarks.devset4.world import CONDITIONS, draw_truth, render, render_with_clutter

    OUT.mkdir(parents=True, exist_ok=True)
    tiles = []
    failures = []
    times = []
    for cond in CONDITIONS:
        t0 = time.perf_counter()
        img, heads, cam, clutter = render_with_clutter(cond, seed)
        times.append(time.perf_counter() - t0)
        w, h = cam.size
        if img.shape != (480, 640, 3) or img.dtype != np.uint8:
            failures.append(f"{cond}: image {img.shape} {img.dtype}")
        for hd in heads:
            r = 0.5 * max(w, h)
            if not (-r <= hd.u <= w + r and -r <= hd.v <= h + r) or not (
                    0.0 < hd.visible_fraction <= 1.0):
                failures.append(f"{cond}: head at ({hd.u:.0f}, {hd.v:.0f}) px, visible "
                                f"{hd.visible_fraction:.2f}")
            if hd.ball_radius_px <= 0 or hd.top_height_m <= 0:
                failures.append(f"{cond}: head with radius {hd.ball_radius_px} px, top "
                                f"{hd.top_height_m} m")
        if not any(hd.visible_fraction >= 0.5 for hd in heads):
            failures.append(f"{cond}: no head at least half in the frame")
        again, heads2, _ = render(cond, seed)
        if not np.array_equal(img, again) or heads != heads2:
            failures.append(f"{cond}: not deterministic")
        kinds = sorted({c.kind for c in clutter})
        if cond in CLUTTERED and len(clutter) < 5:
            failures.append(f"{cond}: only {len(clutter)} clutter objects")
        print(f"{cond:16s} {times[-1]:5.2f} s  heads {len(heads):2d} "
              f"(>=0.5 visible {sum(hd.visible_fraction >= 0.5 for hd in heads):2d})  "
              f"clutter {len(clutter):4d} {','.join(kinds)}")
        tile = cv2.resize(draw_truth(img, heads), (320, 240), interpolation=cv2.INTER_AREA)
        cv2.putText(tile, cond, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3,
                    cv2.LINE_AA)
        cv2.putText(tile, cond, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1,
                    cv2.LINE_AA)
        tiles.append(tile)
    try:
        render("no_such_condition", seed)
        failures.append("unknown condition did not raise ValueError")
    except ValueError:
        pass
    cols = 4
    while len(tiles) % cols:
        tiles.append(np.zeros_like(tiles[0]))
    sheet = np.vstack([np.hstack(tiles[i:i + cols]) for i in range(0, len(tiles), cols)])
    cv2.imwrite(str(OUT / "sheet.png"), sheet)
    print(f"mean render time {np.mean(times):.2f} s (max {np.max(times):.2f} s); "
          f"sheet -> {OUT / 'sheet.png'}")
    for f in failures:
        print("FAIL", f)
    print("OK" if not failures else f"{len(failures)} failure(s)")
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1]) if len(sys.argv) > 1 else 0))
