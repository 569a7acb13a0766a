"""``lettuce-harvester detect-fit IMAGE... --labels FILE --out camera_fitted.yaml
[--camera base.yaml] [--head-diameter-px D] [--match-radius-px R] [--max-evals N] [--force]``.

Fits the head detector's thresholds and ball-score weights to a field from a few photos with
labelled head centres (``perception/fit.py``) and writes a complete camera params file in the
``config/camera.yaml`` layout: the base calibration (``--camera``, default the package's),
with its intrinsics written out, and the fitted ``detector`` group. The file is used by
``detect --camera FILE`` and by ``ros2 run lettuce_harvester camera_node --ros-args
--params-file FILE``. Prints the F1 on the fit photos before and after.

Exit 0 when the file was written; 1 when a photo cannot be decoded or has no labels; 2 on a
bad camera, label or output file, or when no head is labelled at all.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

import yaml

from ..params import ParamError
from ..perception.labels import LabelError, labels_for, load_labels
from .detect_cmd import Detection, add_scale_args, load_camera, positive_px


def register(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``detect-fit`` subcommand (sets ``func=run``)."""
    p = subparsers.add_parser(
        "detect-fit", help="fit the head detector to a field from labelled photos",
        description="Fit the head detector's thresholds and ball-score weights from a few "
        "photos with labelled head centres (--labels: CSV image,u,v[,diameter_px], JSON or "
        "COCO) and write a camera params file (config/camera.yaml layout) for detect "
        "--camera and camera_node --params-file. Workflow: label five photos, fit, then "
        "check on other photos with detect --camera FILE --eval LABELS.")
    p.add_argument("images", nargs="+", metavar="IMAGE", help="labelled photos (JPEG, PNG)")
    p.add_argument("--labels", required=True, metavar="FILE",
                   help="head centres: CSV, JSON or COCO (boxes or keypoints); images "
                   "matched by file name")
    p.add_argument("--out", required=True, metavar="FILE",
                   help="camera params file to write (e.g. camera_fitted.yaml)")
    p.add_argument("--force", action="store_true", help="replace --out if it exists")
    add_scale_args(p)
    p.add_argument("--match-radius-px", type=positive_px, metavar="R",
                   help="a detection matches a label within R px (default as detect --eval)")
    p.add_argument("--max-evals", type=int, default=160, metavar="N",
                   help="most detector runs over the photos in the search (default 160)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.set_defaults(func=run)
    return p


def _load_samples(args: argparse.Namespace, runner: Detection, labels: Any
                  ) -> tuple[list[Any], list[str]]:
    """The decoded, labelled photos, and the refusals (one line per photo)."""
    from ..perception.fit import Sample
    from ..perception.image_file import read_image

    samples, problems = [], []
    for path in args.images:
        pts = labels_for(labels, path)
        if pts is None:
            problems.append(f"{path}: not in {args.labels} (images are matched by file name)")
            continue
        image, why = read_image(path)
        if image is None:
            problems.append(f"{path}: {why}")
            continue
        st, _ = runner.setup(image.shape[1], image.shape[0])
        samples.append(Sample(path, image, st, pts))
    return samples, problems


def run(args: argparse.Namespace) -> int:
    """Run the subcommand (exit codes in the module docstring)."""
    from ..perception.fit import fit, params_document
    from .outputs import OutputError, check_new_file, write_text

    try:
        base, params = load_camera(args.camera)
        labels = load_labels(args.labels)
        out = check_new_file(args.out, "--out", args.force)
    except (ParamError, LabelError, OutputError) as exc:
        print(f"detect-fit: {exc}", file=sys.stderr)
        return 2
    if args.max_evals < 2:
        print("detect-fit: --max-evals must be at least 2", file=sys.stderr)
        return 2
    runner = Detection(base, params, args.head_diameter_px)
    samples, problems = _load_samples(args, runner, labels)
    for text in runner.warnings:
        print(f"detect-fit: warning: {text}", file=sys.stderr)
    if problems:
        for text in problems:
            print(f"detect-fit: {text}", file=sys.stderr)
        print("detect-fit: nothing written; fix or leave out these photos", file=sys.stderr)
        return 1
    heads = sum(len(s.labels) for s in samples)
    if heads < 1:
        print(f"detect-fit: no labelled head in {len(samples)} photo(s) of {args.labels}; "
              "label at least one head centre", file=sys.stderr)
        return 2
    res = fit(samples, params, args.match_radius_px, max_evals=args.max_evals)
    b, a = res.before, res.after
    header = (f"# Camera params fitted by `lettuce-harvester detect-fit` on {len(samples)} "
              f"photo(s), {heads} labelled head(s)\n# ({args.labels}); F1 on them: "
              f"{b.f1:.3f} -> {a.f1:.3f}. Check on other photos: lettuce-harvester detect "
              f"--camera {out.name} --eval LABELS\n")
    if any(s.setup.pixel_only for s in samples):
        header += ("# Fitted without a calibration for these photos (pixel sizes from the "
                   "scale hint); camera_node needs the camera's own calibration.\n")
    try:
        write_text(out, header + yaml.safe_dump(params_document(base, res.params),
                                                sort_keys=False))
    except OutputError as exc:
        print(f"detect-fit: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({"out": str(out), "images": len(samples), "heads": heads,
                          "f1_before": round(b.f1, 4), "f1_after": round(a.f1, 4),
                          "recall_after": round(a.recall, 4),
                          "precision_after": round(a.precision, 4),
                          "evaluations": res.evaluations, "seconds": round(res.seconds, 2),
                          "steps": res.steps}))
        return 0
    print(f"fitted on {len(samples)} photo(s), {heads} labelled head(s): {res.evaluations} "
          f"evaluations, {res.seconds:.1f} s")
    print(f"  before: recall {b.recall:.3f}  precision {b.precision:.3f}  F1 {b.f1:.3f}")
    print(f"  after:  recall {a.recall:.3f}  precision {a.precision:.3f}  F1 {a.f1:.3f}")
    for step in res.steps:
        print(f"    {step}")
    print(f"wrote {out}; check on other photos: lettuce-harvester detect IMAGES --camera {out} "
          "--eval LABELS")
    return 0
