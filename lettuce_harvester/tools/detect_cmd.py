"""``lettuce-harvester detect IMAGE... [--camera FILE] [--head-diameter-px D] [--out DIR]
[--json] [--eval LABELS [--match-radius-px R]]``.

Runs the head detector on ordinary JPEG/PNG files and always reports pixel detections (u, v,
radius_px, confidence). Ground positions (x, y, radius in metres) come with a calibration
that matches the image: the same size, or the same aspect ratio (the calibrated camera's full
frame resized: intrinsics scaled). Any other image (a crop, a phone photo) is detected in
pixels only: x, y and radius are null and one warning per image size says why and how to get
ground positions; the size checks then use ``--head-diameter-px`` (the expected head diameter
in px) or, without it, assume the photo spans the calibration's ground width
(``perception/image_setup.py``). ``--camera`` takes either a params file in the
``config/camera.yaml`` layout (``detect-fit`` writes one) or a bare calibration file (OpenCV
``%YAML:1.0`` or ROS camera_info YAML; the mounting then keeps its defaults).

``--eval LABELS`` scores the detections against labelled head centres (CSV, JSON or COCO:
``perception/labels.py``) and prints recall, precision, F1 and the centre error per image
and overall (``perception/evaluation.py``). Images the labels do not name are not scored:
they are counted and named on stderr, and the exit status is 1.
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
from ..perception.camera_model import NODE_NAME, CameraModel, load_calibration
from ..perception.detector import (
    DetectionResult,
    DetectorParams,
    LettuceDetector,
    load_camera_config,
)
from ..perception.image_file import read_image
from ..perception.image_setup import DetectorSetup, setup_for


def positive_px(text: str) -> float:
    """argparse type: a positive, finite number of pixels."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of pixels") from None
    if not (value > 0 and value < 1e6):
        raise argparse.ArgumentTypeError(f"{text!r} must be a positive number of pixels")
    return value


def add_scale_args(p: argparse.ArgumentParser) -> None:
    """--camera and --head-diameter-px, shared by detect and detect-fit."""
    p.add_argument("--camera", metavar="FILE",
                   help="camera params file (config/camera.yaml layout, as detect-fit writes) "
                   "or a calibration file (OpenCV %%YAML:1.0 / ROS camera_info); default: the "
                   "package's camera.yaml")
    p.add_argument("--head-diameter-px", type=positive_px, metavar="D",
                   help="scale hint: the expected head (plant) diameter in image pixels; sets "
                   "the size checks (heads of 2/3 D to 4/3 D pass with the default thresholds). "
                   "Without it, an image that does not match the calibration is assumed to "
                   "span the calibration's ground width")


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``detect`` subcommand to an argparse subparsers object (sets ``func=run``)."""
    p = subparsers.add_parser(
        "detect", help="detect lettuce heads in images",
        description="Detect lettuce heads in JPEG/PNG images and report each head's pixel "
        "centre (u, v), head-ball radius (radius_px) and confidence, and, when the "
        "calibration matches the image (same size or aspect ratio), its ground position in "
        "the vehicle frame (x right, y forward, m) and radius in m; otherwise x and y are "
        "null (one warning says why). With --eval LABELS: recall, precision, F1 and centre "
        "error against labelled head centres. Exit 0: every image processed (and, with "
        "--eval, labelled); 1: some image unreadable or (--eval) not in the labels; 2: a bad "
        "camera or label file.")
    p.add_argument("images", nargs="+", metavar="IMAGE", help="image files (JPEG, PNG, ...)")
    add_scale_args(p)
    p.add_argument("--eval", metavar="LABELS",
                   help="score against labelled head centres: CSV image,u,v[,diameter_px], "
                   "JSON {\"images\": {name: [[u, v], ...]}} or COCO boxes / keypoints; images "
                   "matched by file name")
    p.add_argument("--match-radius-px", type=positive_px, metavar="R",
                   help="with --eval: a detection matches a label within R px (default: half "
                   "the labelled diameter, else a quarter of a 0.225 m head at the image "
                   "centre: 35 px at the default 640x480 camera)")
    p.add_argument("--out", metavar="DIR", help="write <name>_heads.png overlays into DIR "
                   "(<name>_heads-2.png, ... when two images share a name)")
    p.add_argument("--force", action="store_true",
                   help="replace overlays that exist already in --out")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object per image (JSON lines) instead of a table; "
                   "with --eval one JSON object of the scores")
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


def overlay(image: np.ndarray, result: DetectionResult) -> np.ndarray:
    """A copy of ``image`` with each head's ball circle, centre and label (ground position
    in m, or pixel position when there is no calibration) drawn on it."""
    out = image.copy()
    hh, ww = image.shape[:2]
    scale = max(1, round(ww / 640))
    font, size = cv2.FONT_HERSHEY_SIMPLEX, 0.45 * scale
    for h in result.heads:
        r_px = max(3, round(h.radius_px)) if np.isfinite(h.radius_px) else 10
        c = (round(h.u), round(h.v))
        cv2.circle(out, c, r_px, (255, 0, 255), 2 * scale, cv2.LINE_AA)
        # a cut ball's centre may lie outside the image: marker and label kept inside it
        inside = (min(ww - 1, max(0, c[0])), min(hh - 1, max(0, c[1])))
        cv2.drawMarker(out, inside, (0, 0, 255), cv2.MARKER_CROSS, 12 * scale, 2 * scale)
        where = (f"{h.x:+.3f},{h.y:.3f} m" if np.isfinite(h.x) else f"{h.u:.0f},{h.v:.0f} px")
        label = f"{where}  {h.confidence:.2f}"
        (tw, th), base = cv2.getTextSize(label, font, size, scale)
        at = (min(max(0, inside[0] + r_px // 2), max(0, ww - tw)),
              min(max(th, inside[1] - r_px // 2), max(th, hh - base)))
        cv2.putText(out, label, at, font, size, (255, 255, 255), scale, cv2.LINE_AA)
    return out


class Detection:
    """Detects files one by one with one setup and detector per image size; the pixel-only
    warning of a size is given once (``warnings`` collects the new ones)."""

    def __init__(self, base: CameraModel, params: DetectorParams,
                 head_diameter_px: float | None = None) -> None:
        self.base = base
        self.params = params
        self.head_diameter_px = head_diameter_px
        self._setups: dict[tuple[int, int], tuple[DetectorSetup, LettuceDetector]] = {}
        self.warnings: list[str] = []

    def setup(self, width: int, height: int) -> tuple[DetectorSetup, LettuceDetector]:
        """The setup and detector of ``width`` x ``height`` images (made on first use)."""
        key = (width, height)
        if key not in self._setups:
            st = setup_for(self.base, width, height, self.head_diameter_px,
                           self.params.head_height_m)
            self._setups[key] = (st, st.detector(self.params))
            if st.warning:
                self.warnings.append(st.warning)
        return self._setups[key]

    def file(self, path: str) -> tuple[dict[str, Any], np.ndarray | None,
                                       DetectionResult | None, DetectorSetup | None]:
        """Detect heads in one file: (JSON record, image, result, setup used)."""
        record: dict[str, Any] = {"image": path, "heads": [], "error": None}
        image, why = read_image(path)
        if image is None:
            record["error"] = why
            return record, None, None, None
        h, w = image.shape[:2]
        record.update(width=w, height=h)
        st, det = self.setup(w, h)
        record["ground"] = not st.pixel_only
        if st.note:
            record["note"] = st.note
        if st.pixel_only:
            record["warning"] = st.warning
        if st.scale is not None:
            record["head_diameter_px"] = round(st.scale.head_diameter_px, 1)
        result = det.detect(image, "bgr8")
        record["heads"] = [hd.to_dict() for hd in result.heads]
        record["counts"] = result.counts
        record["times_ms"] = {k: round(v, 3) for k, v in result.times_ms.items()}
        if result.error is not None:
            record["error"] = f"frame refused: {result.error}"
        return record, image, result, st


def detect_file(path: str, base: CameraModel, params: DetectorParams,
                cache: dict[Any, Any]) -> tuple[dict[str, Any], np.ndarray | None,
                                                DetectionResult | None, CameraModel | None]:
    """Detect heads in one file: (JSON record, image, result, camera used or None); ``cache``
    keeps the runner between calls."""
    runner = cache.get("runner")
    if runner is None or runner.base is not base or runner.params is not params:
        runner = cache["runner"] = Detection(base, params)
    record, image, result, st = runner.file(path)
    return record, image, result, st.camera if st is not None else None


def _cell(value: float | None, fmt: str, width: int) -> str:
    return f"{'-':>{width}}" if value is None else f"{value:{width}{fmt}}"


def _print_table(record: dict[str, Any]) -> None:
    if record["error"]:
        print(f"{record['image']}: ERROR {record['error']}")
        return
    note = f" ({record['note']})" if record.get("note") else ""
    only = " (pixels only: no calibration for this size)" if not record.get("ground") else ""
    print(f"{record['image']}: {len(record['heads'])} head(s){note}{only}")
    if record["heads"]:
        print(f"  {'u px':>8} {'v px':>8} {'r px':>6} {'x m':>8} {'y m':>8} {'radius m':>9} "
              f"{'conf':>5}  border")
    for hd in record["heads"]:
        # a head cut by the image border: its visible share (the centre is from the arc)
        border = (f"  cut, {100 * hd['visible_fraction']:.0f} % visible"
                  if hd.get("at_border") else "")
        print(f"  {hd['u']:8.1f} {hd['v']:8.1f} {_cell(hd['radius_px'], '.1f', 6)} "
              f"{_cell(hd['x'], '.3f', 8)} {_cell(hd['y'], '.3f', 8)} "
              f"{_cell(hd['radius'], '.3f', 9)} {hd['confidence']:5.2f}{border}")


def run(args: argparse.Namespace) -> int:
    """Run the subcommand: 0 when every image was processed (and, with --eval, labelled), 1
    when any failed or had no labels, 2 on a bad camera or label file."""
    try:
        base, params = load_camera(args.camera)
    except ParamError as exc:
        print(f"detect: {exc}", file=sys.stderr)
        return 2
    labels = None
    if getattr(args, "eval", None):
        from ..perception.labels import LabelError, load_labels

        try:
            labels = load_labels(args.eval)
        except LabelError as exc:
            print(f"detect: --eval {exc}", file=sys.stderr)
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
    runner = Detection(base, params, getattr(args, "head_diameter_px", None))
    status = 0
    scored: list[tuple[dict[str, Any], DetectionResult, DetectorSetup]] = []
    for path, name in zip(args.images, targets, strict=True):
        record, image, result, st = runner.file(path)
        for text in runner.warnings:
            print(f"detect: warning: {text}", file=sys.stderr)
        runner.warnings.clear()
        if out_dir is not None and image is not None and result is not None:
            record["overlay"] = str(out_dir / name)
        if record["error"]:
            status = 1
            if not args.json or labels is not None:
                print(f"detect: {path}: {record['error']}", file=sys.stderr)
        elif result is not None and st is not None:
            scored.append((record, result, st))
        if labels is None:
            if args.json:
                print(json.dumps(record))
            else:
                _print_table(record)
        if out_dir is not None and image is not None and result is not None:
            target = out_dir / name
            if not cv2.imwrite(str(target), overlay(image, result)):
                print(f"detect: cannot write {target}", file=sys.stderr)
                status = 1
    if labels is not None:
        status = max(status, _evaluate(args, labels, scored, params.head_height_m))
    return status


def _evaluate(args: argparse.Namespace, labels: Any,
              scored: list[tuple[dict[str, Any], DetectionResult, DetectorSetup]],
              plane_z: float) -> int:
    """Print the --eval scores; 1 when some image had no labels (not scored), else 0."""
    from ..perception.evaluation import Summary, format_table, score_dict, score_image
    from ..perception.labels import labels_for

    scores, missing = [], []
    for record, result, st in scored:
        pts = labels_for(labels, record["image"])
        if pts is None:
            missing.append(record["image"])
            continue
        uv = np.array([[h.u, h.v] for h in result.heads], dtype=float).reshape(-1, 2)
        scores.append(score_image(record["image"], uv, pts, 0.25 * st.nominal_head_px(),
                                  args.match_radius_px, st.camera, plane_z,
                                  (st.width, st.height)))
    summary = Summary(scores)
    if missing:
        print(f"detect: --eval: {len(missing)} image(s) not in {args.eval}, not scored: "
              + ", ".join(missing[:10]) + (", ..." if len(missing) > 10 else ""),
              file=sys.stderr)
    if args.json:
        print(json.dumps({"labels": args.eval, "images": [score_dict(s) for s in scores],
                          "overall": score_dict(summary), "not_labelled": missing}))
    else:
        print(format_table(summary))
    return 1 if missing else 0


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
