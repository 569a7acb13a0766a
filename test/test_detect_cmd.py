"""``detect`` subcommand: JSON per image, overlays, scaled intrinsics for other sizes, a
clear refusal for another aspect ratio, and exit codes."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from lettuce_harvester.control.geometry import Pose
from lettuce_harvester.sim.camera_render import RenderConditions, SceneRenderer
from lettuce_harvester.sim.field import Field
from lettuce_harvester.tools import detect_cmd


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="lettuce-harvester")
    detect_cmd.register(ap.add_subparsers(dest="command"))
    return ap


def _run(argv: list[str]) -> int:
    args = _parser().parse_args(argv)
    return args.func(args)


@pytest.fixture(scope="module")
def frame() -> tuple[np.ndarray, np.ndarray]:
    fld = Field(lettuce=np.column_stack((np.zeros(5), 1.0 + 0.45 * np.arange(5))))
    f = SceneRenderer(fld, seed=4, style="young").render(Pose(0.0, 0.05, 0.0),
                                                         RenderConditions(noise_sigma=2))
    return f.image, f.truth.heads_vehicle[f.truth.in_window]


def test_json_lines_with_head_fields(
        tmp_path: Path, frame: tuple[np.ndarray, np.ndarray],
        capsys: pytest.CaptureFixture[str]) -> None:
    """--json prints one JSON object per image with u, v, x, y, radius, radius_px,
    confidence, at_border, visible_fraction per head, and the positions match the rendered
    truth to 10 mm."""
    image, truth = frame
    path = tmp_path / "a.png"
    cv2.imwrite(str(path), image)
    assert _run(["detect", str(path), "--json"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1
    rec = json.loads(lines[0])
    assert rec["error"] is None and rec["width"] == 640
    assert all(set(h) == {"u", "v", "x", "y", "radius", "radius_px", "confidence",
                          "at_border", "visible_fraction"} for h in rec["heads"])
    xy = np.array([[h["x"], h["y"]] for h in rec["heads"]])
    for g in truth:
        assert np.min(np.hypot(*(xy - g).T)) < 0.010


def test_resized_jpeg_scales_intrinsics_and_writes_overlay(
        tmp_path: Path, frame: tuple[np.ndarray, np.ndarray],
        capsys: pytest.CaptureFixture[str]) -> None:
    """A 2x JPEG of the same frame gives the same ground positions (scaled intrinsics, noted
    in the JSON) and --out writes an overlay image of the input's size."""
    image, truth = frame
    path = tmp_path / "big.jpg"
    cv2.imwrite(str(path), cv2.resize(image, (1280, 960)), [cv2.IMWRITE_JPEG_QUALITY, 90])
    out = tmp_path / "out"
    assert _run(["detect", str(path), "--json", "--out", str(out)]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert "scaled" in rec["note"]
    xy = np.array([[h["x"], h["y"]] for h in rec["heads"]])
    for g in truth:
        assert np.min(np.hypot(*(xy - g).T)) < 0.010
    overlay = cv2.imread(str(out / "big_heads.png"))
    assert overlay is not None and overlay.shape == (960, 1280, 3)
    assert not np.array_equal(overlay, cv2.imread(str(path)))


def test_other_aspect_ratio_gives_pixel_heads_with_one_warning(
        tmp_path: Path, frame: tuple[np.ndarray, np.ndarray],
        capsys: pytest.CaptureFixture[str]) -> None:
    """A 16:9 image cannot be mapped onto the 4:3 calibration: it is still detected, in
    pixels only (x, y null in JSON, "-" in the table), with exactly one warning line saying
    why (aspect ratio vs calibration) and how to get ground positions (--camera); exit 0, and
    other images in the same call keep their ground positions."""
    image, _ = frame
    wide = tmp_path / "wide.png"
    ok = tmp_path / "ok.png"
    cv2.imwrite(str(wide), cv2.resize(image, (1280, 720)))
    cv2.imwrite(str(ok), image)
    assert _run(["detect", str(wide), str(ok)]) == 0
    captured = capsys.readouterr()
    warnings = [line for line in captured.err.splitlines() if "warning" in line]
    assert len(warnings) == 1 and captured.err.count("\n") == 1
    assert "aspect" in warnings[0] and "--camera" in warnings[0]
    assert "ok.png: 2 head(s)" in captured.out and "pixels only" in captured.out
    assert _run(["detect", str(wide), str(wide), "--json"]) == 0
    captured = capsys.readouterr()
    assert captured.err.count("warning") == 1  # once per image size, not per image
    rec = json.loads(captured.out.splitlines()[0])
    assert rec["error"] is None and rec["ground"] is False and len(rec["heads"]) == 2
    for h in rec["heads"]:
        assert h["x"] is None and h["y"] is None and h["radius"] is None
        assert h["radius_px"] > 0 and 0 < h["confidence"] <= 1


def test_unreadable_file_and_bad_camera_file(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A non-image gives exit 1 with a message; an invalid camera file gives exit 2 naming
    the key and range."""
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not a png")
    assert _run(["detect", str(junk)]) == 1
    assert "not a PNG file" in capsys.readouterr().err  # says why, not only that
    cfg = tmp_path / "camera.yaml"
    cfg.write_text("camera_node:\n  ros__parameters:\n    intrinsics:\n      fx: -3.0\n")
    assert _run(["detect", str(junk), "--camera", str(cfg)]) == 2
    assert "intrinsics.fx" in capsys.readouterr().err


def test_camera_option_accepts_a_bare_calibration(
        tmp_path: Path, frame: tuple[np.ndarray, np.ndarray],
        capsys: pytest.CaptureFixture[str]) -> None:
    """--camera with a ROS camera_info YAML (no params-file layout) sets the intrinsics: a
    principal point 63 px further right moves every head 0.1 m to the left (1 m / 630 px)."""
    image, _ = frame
    path = tmp_path / "a.png"
    cv2.imwrite(str(path), image)
    cal = tmp_path / "cal.yaml"
    cal.write_text("width: 640\nheight: 480\nk: [630, 0, 382.5, 0, 630, 239.5, 0, 0, 1]\n"
                   "d: [0, 0, 0, 0, 0]\n")
    assert _run(["detect", str(path), "--json"]) == 0
    ref = json.loads(capsys.readouterr().out)["heads"]
    assert _run(["detect", str(path), "--json", "--camera", str(cal)]) == 0
    heads = json.loads(capsys.readouterr().out)["heads"]
    assert ref and len(heads) == len(ref)
    for h, r in zip(sorted(heads, key=lambda d: d["v"]), sorted(ref, key=lambda d: d["v"]),
                    strict=True):
        assert h["x"] == pytest.approx(r["x"] - 0.1, abs=1e-4)
        assert h["y"] == pytest.approx(r["y"], abs=1e-4)


def test_register_sets_func() -> None:
    """register() adds 'detect' with positional IMAGE... and sets func=run."""
    args = _parser().parse_args(["detect", "x.png", "y.png", "--json"])
    assert args.func is detect_cmd.run and args.images == ["x.png", "y.png"] and args.json


def test_table_marks_heads_cut_by_the_border(capsys: pytest.CaptureFixture[str]) -> None:
    """The text table says which heads are cut by the image border and how much is visible
    (the JSON has ``at_border`` / ``visible_fraction``); whole heads get no mark."""
    head = {"u": 300.7, "v": 1.3, "radius_px": 38.7, "x": -0.03, "y": 1.518, "radius": 0.061,
            "confidence": 0.69}
    record = {"image": "f.png", "error": None, "ground": True,
              "heads": [{**head, "at_border": True, "visible_fraction": 0.53},
                        {**head, "v": 200.0, "at_border": False, "visible_fraction": 1.0}]}
    detect_cmd._print_table(record)
    lines = capsys.readouterr().out.splitlines()
    assert lines[1].rstrip().endswith("border")
    assert lines[2].endswith("cut, 53 % visible") and "cut" not in lines[3]
