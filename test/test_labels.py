"""Label files (CSV, simple JSON, COCO boxes and keypoints) give the same head centres; bad
label files are refused naming the file and the line or key; the evaluation's greedy
matching and its recall, precision and centre error are right on hand-built cases."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from lettuce_harvester.perception.camera_model import CameraModel
from lettuce_harvester.perception.evaluation import Summary, match, score_dict, score_image
from lettuce_harvester.perception.labels import (
    LabelError,
    LabelPoint,
    labels_for,
    load_labels,
)

HEADS = {"a.jpg": [(100.0, 50.0, 40.0), (300.5, 200.0, 60.0)], "b.png": [(10.0, 20.0, 30.0)]}


def _points(labels: dict[str, list[LabelPoint]], with_diameter: bool = True
            ) -> dict[str, list[tuple[float, ...]]]:
    return {k: sorted((round(p.u, 6), round(p.v, 6)) + ((round(p.diameter_px, 6),)
                                                         if with_diameter else ())
                      for p in v) for k, v in labels.items()}


def test_every_format_gives_the_same_points(tmp_path: Path) -> None:
    """CSV (diameter_px or radius_px), JSON by image, JSON list, COCO boxes and COCO
    keypoints (with a box for the diameter) parse to the same centres and diameters; image
    paths in the file match by basename."""
    csv = tmp_path / "l.csv"
    csv.write_text("image,u,v,diameter_px\n" + "".join(
        f"fields/{k},{u},{v},{d}\n" for k, pts in HEADS.items() for u, v, d in pts))
    csv_r = tmp_path / "r.csv"
    csv_r.write_text("v,u,image,radius_px\n" + "".join(
        f"{v},{u},{k},{d / 2}\n" for k, pts in HEADS.items() for u, v, d in pts))
    by_image = tmp_path / "a.json"
    by_image.write_text(json.dumps({"images": {k: [[u, v, d] for u, v, d in pts]
                                               for k, pts in HEADS.items()}}))
    rows = tmp_path / "rows.json"
    rows.write_text(json.dumps([{"image": k, "u": u, "v": v, "diameter_px": d}
                                for k, pts in HEADS.items() for u, v, d in pts]))
    images = [{"id": i + 1, "file_name": k} for i, k in enumerate(HEADS)]
    cats = [{"id": 1, "name": "lettuce_head"}, {"id": 2, "name": "weed"}]
    boxes, kps = [], []
    for i, (_k, pts) in enumerate(HEADS.items()):
        for u, v, d in pts:  # COCO: corner-based coordinates, +0.5 px
            box = [u + 0.5 - d / 2, v + 0.5 - d / 2, d, d]
            boxes.append({"image_id": i + 1, "category_id": 1, "bbox": box})
            kps.append({"image_id": i + 1, "category_id": 1, "bbox": box,
                        "keypoints": [u + 0.5, v + 0.5, 2, 0, 0, 0]})
        boxes.append({"image_id": i + 1, "category_id": 2, "bbox": [0, 0, 5, 5]})  # a weed
    coco_box = tmp_path / "box.json"
    coco_box.write_text(json.dumps({"images": images, "annotations": boxes,
                                    "categories": cats}))
    coco_kp = tmp_path / "kp.json"
    coco_kp.write_text(json.dumps({"images": images, "annotations": kps, "categories": cats}))
    expected = {k: sorted(pts) for k, pts in HEADS.items()}
    for f in (csv, csv_r, by_image, rows, coco_box, coco_kp):
        assert _points(load_labels(f)) == expected, f.name
    labels = load_labels(csv)
    assert labels_for(labels, "/elsewhere/a.jpg") == labels["a.jpg"]
    assert labels_for(labels, "c.jpg") is None


def test_points_without_diameter_and_images_without_heads(tmp_path: Path) -> None:
    """Plain [u, v] points have no diameter (NaN); an empty list or a COCO image without
    annotations is an image labelled with no head (scored for precision)."""
    f = tmp_path / "l.json"
    f.write_text(json.dumps({"images": {"a.jpg": [[1, 2]], "empty.jpg": []}}))
    labels = load_labels(f)
    assert labels["empty.jpg"] == [] and math.isnan(labels["a.jpg"][0].diameter_px)
    c = tmp_path / "c.json"
    c.write_text(json.dumps({"images": [{"id": 7, "file_name": "x.png"}], "annotations": [],
                             "categories": [{"id": 1, "name": "plant"}]}))
    assert load_labels(c) == {"x.png": []}


@pytest.mark.parametrize(("name", "text", "words"), [
    ("h.csv", "img,u,v\na.jpg,1,2\n", ["line 1", "image"]),
    ("n.csv", "image,u,v\na.jpg,1,2\nb.jpg,x,2\n", ["line 3", "u = 'x'", "not a number"]),
    ("d.csv", "image,u,v,diameter_px\na.jpg,1,2,-4\n", ["line 2", "diameter_px", "positive"]),
    ("e.csv", "image,u,v\n", ["no label rows"]),
    ("s.json", '{"images": {"a.jpg": [[1, 2],\n [3]]}}', ["images['a.jpg'][1]", "[u, v]"]),
    ("j.json", '{"images": {"a.jpg": [[1, 2]\n\n}', ["line 3", "not valid JSON"]),
    ("k.json", '[{"image": "a.jpg", "u": 1}]', ["[0]", "missing 'v'"]),
    ("c.json", json.dumps({"images": [{"id": 1, "file_name": "a.jpg"}],
                           "annotations": [{"image_id": 2, "bbox": [0, 0, 4, 4]}]}),
     ["annotations[0]", "image_id 2"]),
    ("t.json", json.dumps({"images": [{"id": 1, "file_name": "a.jpg"}], "annotations": [],
                           "categories": [{"id": 1, "name": "weed"}, {"id": 2, "name": "rock"}]}),
     ["categories", "lettuce"]),
    ("b.json", json.dumps({"images": [{"id": 1, "file_name": "a.jpg"}],
                           "annotations": [{"image_id": 1, "bbox": [0, 0, 0, 4]}]}),
     ["annotations[0]", "no area"]),
    ("u.csv", "image,u,v\nx/a.jpg,1,2\ny/a.jpg,3,4\n", ["line 3", "share the file name"]),
    ("z.json", "", ["empty label file"]),
])
def test_bad_label_files_are_refused_naming_where(tmp_path: Path, name: str, text: str,
                                                  words: list[str]) -> None:
    """Each malformed file raises LabelError naming the file and the line, row or key."""
    f = tmp_path / name
    f.write_text(text)
    with pytest.raises(LabelError) as err:
        load_labels(f)
    msg = str(err.value)
    assert str(f) in msg
    for w in words:
        assert w in msg, (w, msg)


def test_greedy_matching_nearest_first() -> None:
    """Two detections near one label: the nearer one matches, the other may take the next
    label in reach; a label out of every detection's radius stays unmatched."""
    det = np.array([[0.0, 0.0], [3.0, 0.0], [100.0, 100.0]])
    lab = np.array([[2.0, 0.0], [-4.0, 0.0], [50.0, 50.0]])
    pairs = match(det, lab, np.full(3, 5.0))
    assert sorted((i, j) for i, j, _ in pairs) == [(0, 1), (1, 0)]
    assert sorted(round(d, 6) for _, _, d in pairs) == [1.0, 4.0]


def test_scores_on_a_hand_built_case() -> None:
    """3 labels, 3 detections, 2 within reach: recall 2/3, precision 2/3, F1 2/3; the centre
    errors are the pixel distances (3 and 4 px) and, through the default camera (1 m above
    the ground, f = 630 px), 1000/630 mm per px."""
    labels = [LabelPoint(100.0, 100.0, 40.0), LabelPoint(200.0, 100.0), LabelPoint(400, 400)]
    det = np.array([[103.0, 100.0], [200.0, 104.0], [300.0, 300.0]])
    s = score_image("x.png", det, labels, default_radius_px=10.0, camera=CameraModel())
    assert (s.labelled, s.detected, s.matched) == (3, 3, 2)
    assert sorted(s.errors_px) == pytest.approx([3.0, 4.0])
    assert sorted(s.errors_mm or ()) == pytest.approx([3000 / 630, 4000 / 630], rel=1e-3)
    d = score_dict(Summary([s]))
    assert d["recall"] == d["precision"] == d["f1"] == pytest.approx(0.6667, abs=1e-4)
    assert d["centre_error_px"]["median"] == pytest.approx(3.5)
    # the second label's own radius is the default 10 px: 11 px away is a miss ...
    far = score_image("x.png", np.array([[200.0, 111.0]]), labels[1:2], 10.0)
    assert far.matched == 0 and far.errors_mm is None
    # ... unless --match-radius-px widens it
    assert score_image("x.png", np.array([[200.0, 111.0]]), labels[1:2], 10.0,
                       match_radius_px=12.0).matched == 1


def test_a_detection_centred_outside_the_photo_counts_neither_way() -> None:
    """A point label lies in the photo, so a detected head whose centre is outside it (a
    ball cut by the border, reported down to border_min_visible) cannot be labelled: given
    the image size it is neither a match nor a false detection; one outside that matches a
    label (within its radius) still counts, and one inside that matches none is false."""
    labels = [LabelPoint(5.0, 100.0, 40.0)]
    det = np.array([[-6.0, 100.0], [-8.0, 300.0], [320.0, 240.0]])  # match, outside, inside
    s = score_image("x.png", det, labels, 10.0, size=(640, 480))
    assert (s.labelled, s.detected, s.matched) == (1, 2, 1)
    assert score_image("x.png", det, labels, 10.0).detected == 3  # without the size: all
