"""Point labels of head centres in photos, read from CSV, simple JSON or COCO.

Every format gives, per image file name (the basename: ``fields/a/IMG_1.jpg`` and ``IMG_1.jpg``
are the same image), the labelled head centres (u, v) in pixels of that image (0 = the centre
of the top-left pixel, as the detector reports) and, when known, the head (plant) diameter
in pixels.

* **CSV** with a header row naming ``image``, ``u``, ``v`` and optionally ``diameter_px`` or
  ``radius_px``; one head per row (an image with no head cannot be written in CSV).
* **JSON** ``{"images": {"name.jpg": [[u, v], [u, v, diameter_px], ...]}}`` (an empty list is
  an image labelled with no head), or a list ``[{"image": "name.jpg", "u": .., "v": ..,
  "diameter_px": ..}, ...]``.
* **COCO** (``images`` a list, ``annotations``, ``categories``): an annotation's visible
  ``keypoints`` (x, y, v triples with v > 0) are head centres; without keypoints its ``bbox``
  [x, y, w, h] is one head, centre (x + w/2, y + h/2) and diameter (w + h)/2. COCO coordinates
  start at the image's top-left corner, so 0.5 px is subtracted to get pixel centres. Only
  categories whose name contains "lettuce" or "head" count (all, when there is one category).
  An image listed without annotations is labelled with no head.

A file that cannot be read is a :class:`LabelError` naming the file and the line, row or key
(the CLI prints it and exits 2). The file is read within ``params.MAX_YAML_BYTES`` (1 MiB).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path, PurePath
from typing import Any

from ..params import finite_float, read_text, short_repr


class LabelError(ValueError):
    """A label file cannot be used; the message names the file and where in it."""


@dataclass(frozen=True)
class LabelPoint:
    """One labelled head: centre (u, v) in pixels, head diameter in pixels (NaN: unknown)."""

    u: float
    v: float
    diameter_px: float = math.nan


Labels = dict[str, list[LabelPoint]]
"""Labelled heads per image basename."""


def image_key(path: str | Path) -> str:
    """The name images and labels are matched by: the basename (either path separator)."""
    return PurePath(str(path).replace("\\", "/")).name


def labels_for(labels: Labels, image_path: str | Path) -> list[LabelPoint] | None:
    """The labelled heads of an image file, or None when the labels do not name it."""
    return labels.get(image_key(image_path))


def _number(value: Any, where: str, what: str, positive: bool = False) -> float:
    """A finite number (a CSV cell's text, or a JSON number); LabelError names ``where``."""
    try:
        if isinstance(value, str):  # CSV cells are text
            out = float(value.strip())
            if not math.isfinite(out):
                raise ValueError("is not finite")
        else:
            out = finite_float(value)
    except ValueError as exc:
        why = str(exc) if str(exc).startswith("is ") else "is not a number"
        raise LabelError(f"{where}: {what} = {short_repr(value)} {why}") from None
    if positive and out <= 0:
        raise LabelError(f"{where}: {what} = {short_repr(value)} must be positive (px)")
    return out


def _add(out: Labels, owner: dict[str, str], name: Any, where: str) -> list[LabelPoint]:
    """The point list of image ``name`` (created); two different paths with one basename
    are refused, since images are matched by basename."""
    if not isinstance(name, str) or not name.strip():
        raise LabelError(f"{where}: image = {short_repr(name)} is not a file name")
    key = image_key(name.strip())
    first = owner.setdefault(key, name.strip())
    if first != name.strip():
        raise LabelError(f"{where}: image {name!r} and {first!r} share the file name "
                         f"{key!r}; images are matched by file name, so it must be unique")
    return out.setdefault(key, [])


def _diameter(row: Mapping[str, Any], where: str) -> float:
    d = row.get("diameter_px")
    r = row.get("radius_px")
    if d not in (None, ""):
        return _number(d, where, "diameter_px", positive=True)
    if r not in (None, ""):
        return 2.0 * _number(r, where, "radius_px", positive=True)
    return math.nan


def parse_csv(text: str, source: str) -> Labels:
    """Labels from CSV text with a header ``image,u,v[,diameter_px|radius_px]``."""
    reader = csv.DictReader(io.StringIO(text))
    header = [h.strip() for h in (reader.fieldnames or [])]
    missing = [k for k in ("image", "u", "v") if k not in header]
    if missing:
        raise LabelError(f"{source}: line 1: the CSV header {short_repr(','.join(header))} "
                         f"lacks {', '.join(missing)}; expected image,u,v "
                         "(optionally diameter_px or radius_px)")
    reader.fieldnames = header
    out: Labels = {}
    owner: dict[str, str] = {}
    for row in reader:
        where = f"{source}: line {reader.line_num}"
        if None in row:
            raise LabelError(f"{where}: more cells than the header has columns")
        if all(v in (None, "") for v in row.values()):
            continue
        pts = _add(out, owner, row.get("image"), where)
        pts.append(LabelPoint(_number(row.get("u"), where, "u"),
                              _number(row.get("v"), where, "v"), _diameter(row, where)))
    if not out:
        raise LabelError(f"{source}: no label rows after the header")
    return out


def _point_from_list(item: Any, where: str) -> LabelPoint:
    if not isinstance(item, list) or len(item) not in (2, 3):
        raise LabelError(f"{where} = {short_repr(item)} is not [u, v] or [u, v, diameter_px]")
    d = _number(item[2], where, "diameter_px", positive=True) if len(item) == 3 else math.nan
    return LabelPoint(_number(item[0], where, "u"), _number(item[1], where, "v"), d)


def parse_simple_json(doc: Any, source: str) -> Labels:
    """Labels from ``{"images": {name: [[u, v], ...]}}`` or ``[{"image", "u", "v"}, ...]``."""
    out: Labels = {}
    owner: dict[str, str] = {}
    if isinstance(doc, list):
        for i, row in enumerate(doc):
            where = f"{source}: [{i}]"
            if not isinstance(row, Mapping):
                raise LabelError(f"{where} is not an object with image, u, v")
            for k in ("image", "u", "v"):
                if k not in row:
                    raise LabelError(f"{where}: missing {k!r}")
            pts = _add(out, owner, row["image"], where)
            pts.append(LabelPoint(_number(row["u"], f"{where}", "u"),
                                  _number(row["v"], f"{where}", "v"), _diameter(row, where)))
        if not out:
            raise LabelError(f"{source}: an empty list of labels")
        return out
    images = doc.get("images") if isinstance(doc, Mapping) else None
    if not isinstance(images, Mapping):
        raise LabelError(f"{source}: expected {{\"images\": {{name: [[u, v], ...]}}}}, a list "
                         "of {\"image\", \"u\", \"v\"} objects or a COCO file")
    for name, items in images.items():
        where = f"{source}: images[{short_repr(name, 60)}]"
        pts = _add(out, owner, name, where)
        if not isinstance(items, list):
            raise LabelError(f"{where} = {short_repr(items)} is not a list of [u, v]")
        pts.extend(_point_from_list(it, f"{where}[{j}]") for j, it in enumerate(items))
    return out


def _coco_categories(doc: Mapping[str, Any], source: str) -> set[Any] | None:
    """The category ids that are lettuce heads (None: every annotation counts)."""
    cats = doc.get("categories")
    if cats is None:
        return None
    if not isinstance(cats, list) or not all(isinstance(c, Mapping) and "id" in c
                                             for c in cats):
        raise LabelError(f"{source}: categories must be a list of {{\"id\", \"name\"}}")
    if len(cats) <= 1:
        return None
    keep = {c["id"] for c in cats
            if any(w in str(c.get("name", "")).lower() for w in ("lettuce", "head"))}
    if not keep:
        names = ", ".join(short_repr(c.get("name"), 30) for c in cats[:10])
        raise LabelError(f"{source}: none of the categories ({names}) names 'lettuce' or "
                         "'head'; rename the heads' category")
    return keep


def _coco_points(ann: Mapping[str, Any], where: str) -> list[LabelPoint]:
    bbox = ann.get("bbox")
    diameter = math.nan
    box_centre = None
    if bbox is not None:
        if not isinstance(bbox, list) or len(bbox) != 4:
            raise LabelError(f"{where}: bbox = {short_repr(bbox)} is not [x, y, w, h]")
        x, y, w, h = (_number(b, where, f"bbox[{i}]") for i, b in enumerate(bbox))
        if w <= 0 or h <= 0:
            raise LabelError(f"{where}: bbox = {short_repr(bbox)} has no area")
        diameter = 0.5 * (w + h)
        box_centre = (x + 0.5 * w - 0.5, y + 0.5 * h - 0.5)
    kps = ann.get("keypoints")
    if kps:
        if not isinstance(kps, list) or len(kps) % 3:
            raise LabelError(f"{where}: keypoints = {short_repr(kps)} is not a list of "
                             "x, y, v triples")
        pts = []
        for k in range(0, len(kps), 3):
            vis = _number(kps[k + 2], where, f"keypoints[{k + 2}]")
            if vis > 0:
                pts.append((_number(kps[k], where, f"keypoints[{k}]") - 0.5,
                            _number(kps[k + 1], where, f"keypoints[{k + 1}]") - 0.5))
        d = diameter if len(pts) == 1 else math.nan
        return [LabelPoint(u, v, d) for u, v in pts]
    if box_centre is None:
        raise LabelError(f"{where}: neither keypoints nor bbox")
    return [LabelPoint(box_centre[0], box_centre[1], diameter)]


def parse_coco(doc: Mapping[str, Any], source: str) -> Labels:
    """Labels from a COCO detection or keypoint file (see the module docstring)."""
    images, anns = doc.get("images"), doc.get("annotations", [])
    if not isinstance(images, list) or not isinstance(anns, list):
        raise LabelError(f"{source}: COCO 'images' and 'annotations' must be lists")
    out: Labels = {}
    owner: dict[str, str] = {}
    names: dict[Any, str] = {}
    for i, im in enumerate(images):
        where = f"{source}: images[{i}]"
        if not isinstance(im, Mapping) or "id" not in im or "file_name" not in im:
            raise LabelError(f"{where}: needs 'id' and 'file_name'")
        _add(out, owner, im["file_name"], where)
        names[im["id"]] = image_key(im["file_name"])
    keep = _coco_categories(doc, source)
    for i, ann in enumerate(anns):
        where = f"{source}: annotations[{i}]"
        if not isinstance(ann, Mapping) or "image_id" not in ann:
            raise LabelError(f"{where}: needs 'image_id'")
        if ann["image_id"] not in names:
            raise LabelError(f"{where}: image_id {short_repr(ann['image_id'])} is not in "
                             "'images'")
        if keep is not None and ann.get("category_id") not in keep:
            continue
        out[names[ann["image_id"]]].extend(_coco_points(ann, where))
    return out


def load_labels(path: str | Path) -> Labels:
    """Read a label file (CSV by its ``.csv`` suffix or text, else JSON / COCO); LabelError
    names the file and the line or key of what is wrong."""
    path = Path(path)
    text = read_text(path, "label file", LabelError).lstrip("\ufeff")
    if not text.strip():
        raise LabelError(f"{path}: empty label file")
    if path.suffix.lower() == ".csv" or text.lstrip()[:1] not in ("{", "["):
        return parse_csv(text, str(path))
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise LabelError(f"{path}: line {exc.lineno}, column {exc.colno}: not valid JSON: "
                         f"{exc.msg}") from None
    except RecursionError:
        raise LabelError(f"{path}: JSON nested too deeply") from None
    if isinstance(doc, Mapping) and isinstance(doc.get("images"), list):
        return parse_coco(doc, str(path))
    return parse_simple_json(doc, str(path))
