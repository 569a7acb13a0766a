"""``lettuce-harvester detect IMAGE... [--camera FILE] [--out DIR] [--json]``.

Runs the head detector on ordinary JPEG/PNG files. An image of another size than the
calibration is handled by scaling the intrinsics (valid when the photo is the calibrated
camera's full frame resized, i.e. the same aspect ratio); a different aspect ratio is refused
with a message, because the ground positions would be wrong. ``--camera`` takes either a
params file in the ``config/camera.yaml`` layout or a bare calibration file (OpenCV
``%YAML:1.0`` or ROS camera_info YAML; the mounting then keeps its defaults).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from ..params import ParamError, config_dir
from ..perception.camera_model import NODE_NAME, CameraModel, camera_for, load_calibration
from ..perception.detector import (
    DetectionResult,
    DetectorParams,
    LettuceDetector,
    load_camera_config,
)
from ..perception.image_file import read_image

"""Largest relative aspect-ratio difference accepted when scaling the intrinsics."""


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``detect`` subcommand to an argparse subparsers object (sets ``func=run``)."""
    p = subparsers.add_parser(
        "detect", help="detect lettuce heads in images",
        description="Detect lettuce heads in JPEG/PNG images and report each head's pixel "
        "centre (u, v), ground position in the vehicle frame (x right, y forward, m), "
        "head-ball radius (m) and confidence.")
    p.add_argument("images", nargs="+", metavar="IMAGE", help="image files (JPEG, PNG, ...)")
    p.add_argument("--camera", metavar="FILE",
                   help="camera params file (config/camera.yaml layout) or a calibration file "
                   "(OpenCV %%YAML:1.0 / ROS camera_info); default: the package's camera.yaml")
    p.add_argument("--out", metavar="DIR", help="write <name>_heads.png overlays into DIR "
                   "(<name>_heads-2.png, ... when two images share a name)")
    p.add_argument("--force", action="store_true",
                   help="replace overlays that exist already in --out")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object per image (JSON lines) instead of a table")
    p.set_defaults(func=run)
    return p


def load_camera(path: str | None) -> tuple[CameraModel, DetectorParams]:
    """Camera model and detector parameters from ``--camera`` (see the module docstring)."""
    if path is None:
        default = config_dir() / "camera.yaml"
        if default.is_file():
            return load_camera_config(default)
        return CameraModel(), DetectorParams()
    file = Path(path)
    try:
        text = file.read_text(errors="replace")
    except OSError as exc:
        raise ParamError(f"{file}: cannot read: {exc.strerror}") from None
    if not text.lstrip().startswith("%YAML"):
        try:
            doc = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ParamError(f"{file}: not valid YAML: {exc}") from None
        if isinstance(doc, dict) and any(k in doc for k in (NODE_NAME, "/" + NODE_NAME, "/**")):
            return load_camera_config(file)
    return CameraModel(intrinsics=load_calibration(file)), DetectorParams()


def overlay(image: np.ndarray, result: DetectionResult, camera: CameraModel) -> np.ndarray:
    """A copy of ``image`` with each head's ball circle, centre and label drawn on it."""
    out = image.copy()
    scale = max(1, round(image.shape[1] / 640))
    for h in result.heads:
        gsd = float(camera.metres_per_pixel(np.array([[h.u, h.v]]))[0])
        r_px = max(3, round(h.radius / gsd)) if gsd > 0 else 10
        c = (round(h.u), round(h.v))
        cv2.circle(out, c, r_px, (255, 0, 255), 2 * scale, cv2.LINE_AA)
        cv2.drawMarker(out, c, (0, 0, 255), cv2.MARKER_CROSS, 12 * scale, 2 * scale)
        label = f"{h.x:+.3f},{h.y:.3f} m  {h.confidence:.2f}"
        cv2.putText(out, label, (c[0] + r_px // 2, c[1] - r_px // 2), cv2.FONT_HERSHEY_SIMPLEX,
                    0.45 * scale, (255, 255, 255), scale, cv2.LINE_AA)
    return out


def detect_file(path: str, base: CameraModel, params: DetectorParams,
                cache: dict[tuple[int, int], LettuceDetector]) -> tuple[dict[str, Any],
                                                                        np.ndarray | None,
                                                                        DetectionResult | None,
                                                                        CameraModel | None]:
    """Detect heads in one file: (JSON record, image, result, camera used)."""
    record: dict[str, Any] = {"image": path, "heads": [], "error": None}
    image, why = read_image(path)
    if image is None:
        record["error"] = why
        return record, None, None, None
    h, w = image.shape[:2]
    record.update(width=w, height=h)
    camera, note = camera_for(base, w, h)
    if camera is None:
        record["error"] = f"{note} (--camera FILE)"
        return record, image, None, None
    if note:
        record["note"] = note
    det = cache.get((w, h))
    if det is None:
        det = cache[(w, h)] = LettuceDetector(params, camera)
    result = det.detect(image, "bgr8")
    record["heads"] = [hd.to_dict() for hd in result.heads]
    record["counts"] = result.counts
    record["times_ms"] = {k: round(v, 3) for k, v in result.times_ms.items()}
    if result.error is not None:
        record["error"] = f"frame refused: {result.error}"
    return record, image, result, camera


def _print_table(record: dict[str, Any]) -> None:
    if record["error"]:
        print(f"{record['image']}: ERROR {record['error']}")
        return
    note = f" ({record['note']})" if record.get("note") else ""
    print(f"{record['image']}: {len(record['heads'])} head(s){note}")
    if record["heads"]:
        print(f"  {'u px':>8} {'v px':>8} {'x m':>8} {'y m':>8} {'radius m':>9} {'conf':>5}")
    for hd in record["heads"]:
        print(f"  {hd['u']:8.1f} {hd['v']:8.1f} {hd['x']:8.3f} {hd['y']:8.3f} "
              f"{hd['radius']:9.3f} {hd['confidence']:5.2f}")


def run(args: argparse.Namespace) -> int:
    """Run the subcommand: 0 when every image was processed, 1 when any failed, 2 on a bad
    camera file."""
    try:
        base, params = load_camera(args.camera)
    except ParamError as exc:
        print(f"detect: {exc}", file=sys.stderr)
        return 2
    out_dir = Path(args.out) if args.out else None
    targets = overlay_names(args.images)
    if out_dir is not None:
        from .outputs import OutputError, prepare_dir

        try:
            prepare_dir(out_dir, "--out", targets, getattr(args, "force", False))
        except OutputError as exc:
            print(f"detect: {exc}", file=sys.stderr)
            return 2
    cache: dict[tuple[int, int], LettuceDetector] = {}
    status = 0
    for path, name in zip(args.images, targets, strict=True):
        record, image, result, camera = detect_file(path, base, params, cache)
        if out_dir is not None and image is not None and result is not None and camera:
            record["overlay"] = str(out_dir / name)
        if record["error"]:
            status = 1
            if not args.json:
                print(f"detect: {path}: {record['error']}", file=sys.stderr)
        if args.json:
            print(json.dumps(record))
        else:
            _print_table(record)
        if out_dir is not None and image is not None and result is not None and camera:
            target = out_dir / name
            if not cv2.imwrite(str(target), overlay(image, result, camera)):
                print(f"detect: cannot write {target}", file=sys.stderr)
                status = 1
    return status


def overlay_names(images: list[str]) -> list[str]:
    """The overlay file name of each image: ``<stem>_heads.png``; images sharing a stem
    (``a/x.jpg``, ``b/x.png``) get ``<stem>_heads-2.png``, ``-3``, ... in argument order, so
    no overlay overwrites another."""
    used: set[str] = set()
    out = []
    for path in images:
        stem = Path(path).stem
        name, k = f"{stem}_heads.png", 1
        while name.lower() in used:  # case-insensitive: also distinct on macOS / Windows
            k += 1
            name = f"{stem}_heads-{k}.png"
        used.add(name.lower())
        out.append(name)
    return out
