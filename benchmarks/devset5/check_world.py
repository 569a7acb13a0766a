"""Smoke check of the world: one frame per condition (shape, dtype, determinism, truth that
projects through the returned camera, timing) and a contact sheet.

    python -m benchmarks.devset5.check_world [seed]

Writes /tmp/devset5_look/sheet.png (truth drawn) and one PNG per condition.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import cv2
import numpy as np

from .world import CONDITIONS, draw_truth, render

OUT = Path("/tmp/devset5_look")
"""Where the frames and the sheet go."""


def check(seed: int) -> int:
    """Render and check every condition at ``seed``; returns the number of failures."""
    OUT.mkdir(parents=True, exist_ok=True)
    tiles, failures, times = [], 0, []
    for cond in CONDITIONS:
        t0 = time.perf_counter()
        img, heads, cam = render(cond, seed)
        times.append(time.perf_counter() - t0)
        img2, heads2, _ = render(cond, seed)
        problems = []
        if img.shape != (480, 640, 3) or img.dtype != np.uint8:
            problems.append(f"image {img.shape} {img.dtype}")
        if not np.array_equal(img, img2) or heads != heads2:
            problems.append("not deterministic")
        for h in heads:
            uv = cam.ground_to_pixel(np.array([[h.x_m, h.y_m]]), h.top_height_m)[0]
            if np.hypot(uv[0] - h.u, uv[1] - h.v) > 0.01:
                problems.append(f"truth ({h.u:.1f}, {h.v:.1f}) does not project")
            if not 0.0 < h.visible_fraction <= 1.0 or h.ball_radius_px <= 0:
                problems.append("bad visible fraction / radius")
        req = sum(h.visible_fraction >= 0.5 for h in heads)
        print(f"{cond:<24} {times[-1]:5.2f} s  {len(heads):3d} heads ({req} required)  "
              f"{'OK' if not problems else '; '.join(sorted(set(problems)))}")
        failures += bool(problems)
        cv2.imwrite(str(OUT / f"{cond}.png"), img)
        tile = cv2.resize(draw_truth(img, heads), (320, 240), interpolation=cv2.INTER_AREA)
        cv2.putText(tile, cond, (5, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1,
                    cv2.LINE_AA)
        tiles.append(tile)
    while len(tiles) % 4:
        tiles.append(np.zeros_like(tiles[0]))
    sheet = np.vstack([np.hstack(tiles[i:i + 4]) for i in range(0, len(tiles), 4)])
    cv2.imwrite(str(OUT / "sheet.png"), sheet)
    print(f"render {np.mean(times):.2f} s per frame (max {np.max(times):.2f}); "
          f"sheet {OUT / 'sheet.png'}; {failures} failing")
    return failures


def main(argv: list[str] | None = None) -> int:
    """Command line entry: ``[seed]``; exit code 1 when a check fails."""
    args = sys.argv[1:] if argv is None else argv
    return 1 if check(int(args[0]) if args else 0) else 0


if __name__ == "__main__":
    raise SystemExit(main())
