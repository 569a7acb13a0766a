"""Write the devset to disk: PNG frames, a label CSV and the full truth per condition.

    python benchmarks/devset/make_devset.py DIR [--frames N] [--seed S] [--conditions ...]

Layout: ``DIR/<condition>/frame_<seed>.png``, ``DIR/<condition>/labels.csv`` (the package's
CSV label format ``image,u,v,diameter_px``; only heads with at least half the plant in the
frame; ``diameter_px`` is twice the bench's match radius, max(40 px, ball radius px), so
``--eval`` matches as the bench does), ``DIR/<condition>/truth.json`` (every head, its
visibility, ball radius, ground position, and the frame's scene knobs) and, for ``oblique``,
``DIR/oblique/camera/frame_<seed>.yaml`` (config/camera.yaml with the frame's pitch).

Score with the CLI, e.g.::

    lettuce-harvester detect DIR/nominal/*.png --eval DIR/nominal/labels.csv
    for f in DIR/oblique/frame_*.png; do n=$(basename "$f" .png)
      lettuce-harvester detect "$f" --camera DIR/oblique/camera/$n.yaml \\
        --eval DIR/oblique/labels.csv; done

Unlike the bench, the CLI counts a detection of a head less than half in the frame as a
false positive (a label file cannot mark a head "optional").
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from dataclasses import asdict
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from benchmarks.devset.generator import CONDITIONS, render_frame

MIN_VISIBLE = 0.5
"""Heads with at least this fraction of the plant in the frame are labelled."""

MIN_RADIUS_PX = 40.0
"""Smallest match radius, px (as in benchmarks/bench_detection_devset.py)."""

CAMERA_YAML = Path(__file__).resolve().parents[2] / "config" / "camera.yaml"


def camera_yaml(pitch_rad: float) -> str:
    """config/camera.yaml's text with ``mounting.pitch_rad`` replaced (radians)."""
    text = CAMERA_YAML.read_text()
    out, n = re.subn(r"(pitch_rad:\s*)[-0-9.eE+]+[^\n]*",
                     lambda m: f"{m.group(1)}{pitch_rad!r}   # devset: tilted frame", text,
                     count=1)
    if n != 1:
        raise RuntimeError(f"{CAMERA_YAML}: no mounting.pitch_rad to replace")
    return out


def write_condition(out: Path, condition: str, frames: int, seed: int) -> int:
    """Render and write one condition's frames and labels; returns the labelled heads."""
    d = out / condition
    d.mkdir(parents=True, exist_ok=True)
    rows = ["image,u,v,diameter_px"]
    truth = []
    for k in range(frames):
        s = seed + k
        f = render_frame(condition, s)
        name = f"frame_{s:04d}.png"
        cv2.imwrite(str(d / name), f.image)
        for h in f.heads:
            if h.visible_fraction >= MIN_VISIBLE:
                rows.append(f"{name},{h.u:.2f},{h.v:.2f},"
                            f"{2 * max(MIN_RADIUS_PX, h.ball_radius_px):.1f}")
        if condition == "oblique":
            (d / "camera").mkdir(exist_ok=True)
            (d / "camera" / f"frame_{s:04d}.yaml").write_text(
                camera_yaml(f.camera.mounting.pitch_rad))
        scene = {k2: (v if not isinstance(v, float) else round(v, 5))
                 for k2, v in asdict(f.scene).items()}
        truth.append({"image": name, "seed": s,
                      "camera_pitch_deg": round(math.degrees(f.camera.mounting.pitch_rad), 3),
                      "heads": [h.as_dict() for h in f.heads], "scene": scene})
    (d / "labels.csv").write_text("\n".join(rows) + "\n")
    (d / "truth.json").write_text(json.dumps({"condition": condition,
                                              "min_visible": MIN_VISIBLE,
                                              "frames": truth}, indent=1))
    return len(rows) - 1


def main(argv: list[str] | None = None) -> int:
    """Command line entry."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir", type=Path, help="output directory")
    ap.add_argument("--frames", type=int, default=20, help="frames per condition")
    ap.add_argument("--seed", type=int, default=0, help="first frame seed")
    ap.add_argument("--conditions", nargs="+", default=list(CONDITIONS), choices=CONDITIONS)
    a = ap.parse_args(argv)
    for c in a.conditions:
        n = write_condition(a.dir, c, a.frames, a.seed)
        print(f"{c}: {a.frames} frames, {n} labelled heads -> {a.dir / c}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
