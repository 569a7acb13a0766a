"""Issue 11, items 1-2: pixel detections on any image, a scale hint for the size checks,
``detect --eval`` and ``detect-fit``, and the target: fitted on 5 labelled photos of a
variety the defaults were not made for, the detector beats the defaults on 10 others."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from lettuce_harvester.params import config_dir
from lettuce_harvester.perception.camera_model import CameraModel
from lettuce_harvester.perception.detector import (
    DetectorParams,
    LettuceDetector,
    load_camera_config,
)
from lettuce_harvester.perception.fit import Sample, evaluate, fit
from lettuce_harvester.perception.image_setup import setup_for
from lettuce_harvester.perception.labels import LabelPoint
from lettuce_harvester.perception.pixel_scale import PixelScale
from lettuce_harvester.sim.field_photos import baby_cos_renderer, photo_set
from lettuce_harvester.tools import detect_cmd, detect_fit_cmd


def _run(argv: list[str]) -> int:
    ap = argparse.ArgumentParser(prog="lettuce-harvester")
    sub = ap.add_subparsers(dest="command")
    detect_cmd.register(sub)
    detect_fit_cmd.register(sub)
    args = ap.parse_args(argv)
    return args.func(args)


def _discs(size: tuple[int, int], centres: list[tuple[int, int]], radius: int) -> np.ndarray:
    """Pale balls on a textured leaf-green background (BGR), ``size`` = (w, h)."""
    w, h = size
    rng = np.random.default_rng(0)
    img = np.full((h, w, 3), (40, 120, 50), np.uint8)
    img = np.clip(img + rng.normal(0, 14, img.shape), 0, 255).astype(np.uint8)
    for c in centres:
        cv2.circle(img, c, radius, (120, 212, 180), -1, cv2.LINE_AA)
    return img


def _samples(photos: list, setup: object) -> list[Sample]:
    return [Sample(p.name, p.image, setup, [LabelPoint(float(u), float(v)) for u, v, _ in
                                            p.heads]) for p in photos]


def test_crop_gives_pixel_heads_null_ground_and_one_warning(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A 640x360 crop (no calibration for it): the head is found at its pixel centre with
    radius_px, x / y / radius null, exactly one warning naming the size mismatch; exit 0."""
    path = tmp_path / "crop.png"
    cv2.imwrite(str(path), _discs((640, 360), [(320, 180)], 45))
    assert _run(["detect", str(path), "--json"]) == 0
    out = capsys.readouterr()
    assert len(out.err.strip().splitlines()) == 1
    assert "640x360" in out.err and "640x480 calibration" in out.err and "--camera" in out.err
    heads = json.loads(out.out)["heads"]
    assert len(heads) == 1
    h = heads[0]
    assert h["u"] == pytest.approx(320, abs=2) and h["v"] == pytest.approx(180, abs=2)
    assert h["radius_px"] == pytest.approx(45, abs=5)  # the ball mask, as with a calibration
    assert h["x"] is None and h["y"] is None and h["radius"] is None


@pytest.mark.parametrize("style", ["young", "mature"])
def test_1280x720_photo_of_another_camera_gives_its_heads_in_pixels(
        tmp_path: Path, style: str, capsys: pytest.CaptureFixture[str]) -> None:
    """The issue's case: a 1280x720 field photo (a 16:9 camera, 1 m up, the default's
    horizontal field of view) with only the package's 4:3 calibration: every head whose ball
    is fully in the photo is reported at its pixel centre (within 5 px, 4 mm), on open soil and
    under a closed canopy, with null ground positions; exit 0."""
    from lettuce_harvester.control.geometry import Pose
    from lettuce_harvester.perception.camera_model import CameraIntrinsics
    from lettuce_harvester.sim.camera_render import RenderConditions, SceneRenderer
    from lettuce_harvester.sim.field import Field

    cam = CameraModel(intrinsics=CameraIntrinsics(width_px=1280, height_px=720, fx=1260.0,
                                                  fy=1260.0, cx=639.5, cy=359.5))
    fld = Field(lettuce=np.array([[x + 0.01 * k, y] for k, x in enumerate((-0.3, 0.0, 0.3))
                                  for y in (0.98, 1.31)]))
    frame = SceneRenderer(fld, cam, seed=4, style=style).render(
        Pose(0.0, 0.0, 0.0), RenderConditions(noise_sigma=2))
    t = frame.truth
    margin = t.ball_radius_m / 0.00079  # m -> px at this camera (1 m / 1260 px)
    full = ((t.heads_px[:, 0] > margin) & (t.heads_px[:, 0] < 1279 - margin)
            & (t.heads_px[:, 1] > margin) & (t.heads_px[:, 1] < 719 - margin))
    assert full.sum() >= 4
    path = tmp_path / "photo.jpg"
    cv2.imwrite(str(path), frame.image, [cv2.IMWRITE_JPEG_QUALITY, 92])
    assert _run(["detect", str(path), "--json"]) == 0
    out = capsys.readouterr()
    assert "1280x720" in out.err and len(out.err.strip().splitlines()) == 1
    heads = json.loads(out.out)["heads"]
    uv = np.array([[h["u"], h["v"]] for h in heads]).reshape(-1, 2)
    for g in t.heads_px[full]:
        assert len(uv) and np.min(np.hypot(*(uv - g).T)) < 5.0, (g, uv)
    assert all(h["x"] is None and h["y"] is None for h in heads)


def test_scale_hint_sets_what_passes_the_size_checks(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A 45 px ball passes when the hint says heads are ~200 px across (ball radius range
    22-93 px with the defaults) and fails at 600 px (66-280 px); the fallback (the photo
    spans the calibration's ground width: 142 px heads at 640 px wide) passes it too."""
    img = _discs((640, 360), [(320, 180)], 45)
    for d, n in ((200.0, 1), (600.0, 0)):
        det = LettuceDetector(DetectorParams(), scale=PixelScale(d))
        res = det.detect(img)
        assert len(res.heads) == n, (d, res.counts)
        if n == 0:
            assert res.counts.get("rejected_size", 0) + res.counts.get("rejected_small", 0)
    path = tmp_path / "crop.png"
    cv2.imwrite(str(path), img)
    assert _run(["detect", str(path), "--json", "--head-diameter-px", "600"]) == 0
    assert json.loads(capsys.readouterr().out)["heads"] == []
    assert _run(["detect", str(path), "--json"]) == 0
    out = capsys.readouterr()
    assert len(json.loads(out.out)["heads"]) == 1 and "142 px" in out.err


def test_eval_numbers_on_a_hand_built_image(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    """Two balls, three labels (two 3 px off the balls' centres, one on bare leaf): recall
    2/3, precision 1, centre error 3 px (4.8 mm at 1.59 mm/px); an image missing from the
    labels is reported and makes the exit status 1."""
    img = tmp_path / "two.png"
    cv2.imwrite(str(img), _discs((640, 480), [(200, 240), (440, 240)], 45))
    other = tmp_path / "other.png"
    cv2.imwrite(str(other), _discs((640, 480), [(320, 240)], 45))
    labels = tmp_path / "l.csv"
    labels.write_text("image,u,v\ntwo.png,203,240\ntwo.png,440,243\ntwo.png,320,420\n")
    assert _run(["detect", str(img), "--eval", str(labels), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    o = rep["overall"]
    assert (o["labelled"], o["detected"], o["matched"]) == (3, 2, 2)
    assert o["recall"] == pytest.approx(2 / 3, abs=1e-3) and o["precision"] == 1.0
    assert o["centre_error_px"]["median"] == pytest.approx(3.0, abs=1.0)
    assert o["centre_error_mm"]["median"] == pytest.approx(3.0 * 1000 / 630, abs=1.6)
    assert rep["images"][0]["match_radius_px"] == pytest.approx(35.4, abs=0.1)
    assert _run(["detect", str(img), str(other), "--eval", str(labels)]) == 1
    out = capsys.readouterr()
    assert "overall" in out.out and "1 image(s) not in" in out.err and "other.png" in out.err
    bad = tmp_path / "bad.csv"
    bad.write_text("image,u\n")
    assert _run(["detect", str(img), "--eval", str(bad)]) == 2
    assert "line 1" in capsys.readouterr().err


@pytest.fixture(scope="module")
def baby_cos() -> tuple[list, list]:
    """5 fit photos and 10 held-back photos of the baby-cos rows (other places, exposures)."""
    renderer = baby_cos_renderer(seed=1)
    return photo_set(renderer, range(5), seed=5), photo_set(renderer, range(20, 30), seed=6)


def test_fitted_beats_defaults_on_held_back_photos(baby_cos: tuple[list, list]) -> None:
    """The target: fitted on 5 photos with point labels (no diameters), the detector's F1
    on 10 other photos of the same variety beats the defaults' and removes at least half of
    their shortfall from 1 (measured: 0.92 -> 0.98 since the defaults report young, ball-less
    heads; 0.61 -> 0.98 before; 0.60 -> 0.92 before issue 11); the fit itself never scores
    below its start."""
    fit_photos, held = baby_cos
    setup = setup_for(CameraModel(), 640, 480)
    t0 = time.perf_counter()
    res = fit(_samples(fit_photos, setup))
    seconds = time.perf_counter() - t0
    assert res.after.f1 >= res.before.f1
    default = evaluate(_samples(held, setup), DetectorParams())
    fitted = evaluate(_samples(held, setup), res.params)
    assert default.labelled == fitted.labelled >= 80
    assert fitted.f1 > default.f1, (default.f1, fitted.f1, res.steps)
    assert 1.0 - fitted.f1 <= 0.5 * (1.0 - default.f1), (default.f1, fitted.f1, res.steps)
    assert fitted.recall >= default.recall and fitted.precision > 0.9
    print(f"fit {seconds:.1f} s, {res.evaluations} evaluations; held-back F1 "
          f"{default.f1:.3f} -> {fitted.f1:.3f}")


def test_detect_fit_writes_a_loadable_params_file(
        tmp_path: Path, baby_cos: tuple[list, list],
        capsys: pytest.CaptureFixture[str]) -> None:
    """detect-fit writes a complete config/camera.yaml-layout file (the same keys as the
    package's) that load_camera_config and detect --camera read; it refuses to overwrite
    without --force, refuses a photo that does not decode and labels with no head."""
    fit_photos, _ = baby_cos
    rows = ["image,u,v,diameter_px"]
    paths = []
    for p in fit_photos[:3]:
        paths.append(str(tmp_path / p.name))
        cv2.imwrite(paths[-1], p.image)
        rows += [f"{p.name},{u:.1f},{v:.1f},{d:.1f}" for u, v, d in p.heads]
    labels = tmp_path / "labels.csv"
    labels.write_text("\n".join(rows) + "\n")
    out = tmp_path / "camera_fitted.yaml"
    argv = ["detect-fit", *paths, "--labels", str(labels), "--out", str(out),
            "--max-evals", "6", "--json"]
    assert _run(argv) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["f1_after"] >= rep["f1_before"] and rep["evaluations"] <= 6
    camera, params = load_camera_config(out)
    assert camera == CameraModel() and params != DetectorParams()
    assert len(params.ball_score_weights) == 3
    import yaml

    ours = yaml.safe_load(out.read_text())["camera_node"]["ros__parameters"]
    package = yaml.safe_load((config_dir() / "camera.yaml").read_text())
    assert {g: set(v) for g, v in ours.items()} == {
        g: set(v) for g, v in package["camera_node"]["ros__parameters"].items()}
    assert "head_height_m" in ours["detector"] and "plane_height_m" not in ours["detector"]
    assert _run(["detect", paths[0], "--camera", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["heads"]
    assert _run(argv) == 2
    assert "--force" in capsys.readouterr().err
    broken = tmp_path / fit_photos[0].name
    broken.write_bytes(broken.read_bytes()[:2000])
    assert _run([*argv, "--force"]) == 1
    assert "truncated PNG" in capsys.readouterr().err
    empty = tmp_path / "empty.json"
    empty.write_text(json.dumps({"images": {Path(p).name: [] for p in paths[1:]}}))
    assert _run(["detect-fit", *paths[1:], "--labels", str(empty), "--out", str(out),
                 "--force"]) == 2
    assert "no labelled head" in capsys.readouterr().err
