"""Held-out tests of the head detector on frames from an independent scene generator.

The generator (``scene_generator.py``) and these tests were written from the issue text,
``config/camera.yaml`` and the README only, WITHOUT reading the package's detector, its
renderer or their tests; the detector is used through its public API only
(``load_camera_config``, ``LettuceDetector(params, camera).detect(image)``). The frames must
never be used to tune the detector. A failing target is a finding, recorded below as an
xfail with the measured numbers (not strict: see XFAIL); thresholds are not weakened and no
condition is dropped.

Targets (issue): on every condition recall >= 0.95 and precision >= 0.95; on border, shadow,
exposure, oblique and closed canopy, recall and precision above the naive baseline's
(excess green + Otsu + contours, ``benchmarks/naive_baseline.py``) on the same frames.
Scoring is that of ``benchmarks/bench_detection_heldout.py`` (required heads: visible
fraction >= 0.5; greedy matching within max(40 px, ball radius)); these tests use the first
``N_FRAMES`` frames of each condition (seed 0), the benchmark's first frames.
"""

from __future__ import annotations

import itertools
import math
import sys
from functools import cache
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT / "benchmarks"))

import bench_detection_heldout as bench  # noqa: E402
import scene_generator as sg  # noqa: E402

N_FRAMES = 5  # per condition (fixed seeds); the benchmark runs 30
TARGET = 0.95
VS_BASELINE = ("border", "shadow", "exposure", "oblique", "closed_canopy")


@cache
def _frame(condition: str, index: int) -> sg.Frame:
    """Frames are shared between the tests (rendering is the slow part)."""
    return sg.render_frame(condition, index)


# --------------------------------------------------------------------------------------------
# (a) generator sanity
# --------------------------------------------------------------------------------------------
def test_deterministic_for_a_seed() -> None:
    a = _frame("shadow", 2)
    b = sg.render_frame("shadow", 2)
    c = _frame("shadow", 3)
    d = sg.render_frame("shadow", 2, seed=1)
    assert a.image.shape == (480, 640, 3) and a.image.dtype == np.uint8
    assert np.array_equal(a.image, b.image)
    assert [(h.u, h.v, h.x, h.y) for h in a.heads] == [(h.u, h.v, h.x, h.y) for h in b.heads]
    assert not np.array_equal(a.image, c.image)
    assert not np.array_equal(a.image, d.image)


@pytest.mark.parametrize("condition", ["baseline_easy", "pale_centres", "oblique", "young",
                                       "exposure"])
def test_truth_pixels_land_on_head_pixels(condition: str) -> None:
    """The truth pixel of every required head lies on that plant's ball (its rosette if it
    has none), and the image there is plant-coloured (green or yellow-green, not soil)."""
    n = 0
    for i in range(3):
        f = _frame(condition, i)
        for h in f.heads:
            if h.visible_fraction < 0.5:
                continue
            u, v = round(h.u), round(h.v)
            if not (0 <= u < 640 and 0 <= v < 480):
                continue
            lab = int(f.top_label[v, u])
            if h.has_ball:
                assert lab >= 2, (condition, i, h)
                p = f.plants[lab - 2]
                assert math.hypot(p.ball_x - h.x, p.ball_y - h.y) < 1e-9
            else:
                assert lab == 1, (condition, i, h)
            if condition != "exposure":  # over-exposed frames may clip to white
                bgr = f.image[max(v - 2, 0):v + 3, max(u - 2, 0):u + 3].reshape(-1, 3)
                b, g, r = np.median(bgr, axis=0)
                assert g > b and g >= 0.85 * r, (condition, i, (b, g, r))
            n += 1
    assert n >= 4


@pytest.mark.parametrize("tilt_deg", [0.0, 10.0, 17.5, 25.0])
def test_oblique_homography_round_trips(tilt_deg: float) -> None:
    cam = sg.PinholeCamera(tilt_rad=math.radians(tilt_deg))
    rng = np.random.default_rng(5)
    uv = np.column_stack([rng.uniform(0, 639, 200), rng.uniform(0, 479, 200)])
    for z in (0.0, 0.05, 0.15):
        xy = cam.pixel_to_plane(uv[:, 0], uv[:, 1], z)
        back = cam.project(np.column_stack([xy, np.full(len(xy), z)]))
        assert np.allclose(back, uv, atol=1e-7)
        H = cam.plane_homography(z)
        p = np.column_stack([xy, np.ones(len(xy))]) @ H.T
        assert np.allclose(p[:, :2] / p[:, 2:], uv, atol=1e-7)
    # the principal ray meets the ground tan(tilt) x height ahead of the camera
    c = cam.pixel_to_plane(np.array([sg.CX_PX]), np.array([sg.CY_PX]), 0.0)[0]
    assert c[0] == pytest.approx(0.0, abs=1e-12)
    assert c[1] == pytest.approx(sg.CAM_Y_M + math.tan(math.radians(tilt_deg)), abs=1e-12)
    # nadir camera: 630 px per metre at the ground, image top forward, u grows with x
    if tilt_deg == 0.0:
        uv0 = cam.project(np.array([[0.1, sg.CAM_Y_M + 0.2, 0.0]]))[0]
        assert uv0[0] == pytest.approx(319.5 + 63.0) and uv0[1] == pytest.approx(239.5 - 126.0)


def test_border_visible_fractions() -> None:
    cam = sg.PinholeCamera()
    d = 0.24
    s = sg.FX_PX / (sg.CAM_H_M - sg.DISC_HEIGHT_M)  # px per metre at the disc's height
    x_edge = (-0.5 - sg.CX_PX) / s  # centre exactly on the left image edge
    y_edge = (sg.CY_PX + 0.5) / s + sg.CAM_Y_M  # centre on the top edge
    assert sg.visible_fraction(cam, 0.0, sg.CAM_Y_M, d) == 1.0
    assert sg.visible_fraction(cam, x_edge, sg.CAM_Y_M, d) == pytest.approx(0.5, abs=0.02)
    assert sg.visible_fraction(cam, 0.0, y_edge, d) == pytest.approx(0.5, abs=0.02)
    assert sg.visible_fraction(cam, x_edge - d / 2 - 0.01, sg.CAM_Y_M, d) == 0.0
    # a quarter in the frame at a corner
    assert sg.visible_fraction(cam, x_edge, y_edge, d) == pytest.approx(0.25, abs=0.02)
    # against a pixel count of the projected disc (a circle under a nadir camera)
    for dx in (0.02, 0.05, 0.09):
        x = x_edge + dx
        u = sg.CX_PX + x * s
        r = d / 2 * s
        yy, xx = np.mgrid[-200:200, -200:200] + 0.5
        inside_disc = (xx**2 + yy**2) <= r * r
        inside_img = (xx + u) >= -0.5
        frac = inside_disc[inside_img].sum() / inside_disc.sum()
        assert sg.visible_fraction(cam, x, sg.CAM_Y_M, d) == pytest.approx(frac, abs=0.02)
    # the border condition has heads on both sides of one half
    vfs = [h.visible_fraction for i in range(N_FRAMES) for h in _frame("border", i).heads]
    assert any(0.5 <= v < 0.9 for v in vfs) and any(0.0 < v < 0.5 for v in vfs)


def test_condition_frames_vary() -> None:
    """Head size 15-30 cm, spacing 0.25-0.45 m, varied soil and variety across frames."""
    soils, varieties, diam = set(), set(), []
    for i in range(N_FRAMES):
        f = _frame("baseline_easy", i)
        soils.add(f.spec.soil)
        varieties.add(f.spec.variety)
        diam += [p.diameter for p in f.plants]
        ys = sorted(p.y for p in f.plants)
        assert all(0.25 - 1e-9 <= b - a <= 0.45 + 1e-9 for a, b in itertools.pairwise(ys))
    assert 0.15 <= min(diam) and max(diam) <= 0.30 and max(diam) - min(diam) > 0.08
    assert len(soils) >= 2 and len(varieties) >= 2


# --------------------------------------------------------------------------------------------
# (b) the targets
# --------------------------------------------------------------------------------------------
@cache
def _scores(condition: str) -> tuple[bench.Score, bench.Score]:
    """(detector, baseline) scores on the condition's first N_FRAMES frames."""
    runner = bench.DetectorRunner()
    sd, sb = bench.Score(frames=0), bench.Score(frames=0)
    for i in range(N_FRAMES):
        f = _frame(condition, i)
        dets, refused = runner(f)
        one = bench.match_frame(f.heads, dets)
        one.errors = int(refused)
        sd.add(one)
        sb.add(bench.match_frame(f.heads, bench.baseline(f)))
    return sd, sb


# Measured on these frames (N_FRAMES = 5 per condition, seed 0) by the package's developers
# with the detector of the second issue-11 stop (designed on two development worlds,
# benchmarks/devset and devset2, not on these frames); the cases and thresholds are the
# held-out author's, unchanged. Not strict: with about ten heads per case one detection
# decides, and the OpenCV / numpy builds differ by one now and then (numpy 1.26 on Jazzy vs 2
# here); ``benchmarks/bench_detection_heldout.py`` gives the numbers on 30 frames per
# condition. The first stop's findings that now pass (recall on baseline_easy, border,
# exposure, oblique; precision on weeds_clutter; recall above the baseline on border,
# exposure, oblique) were taken off.
XFAIL: dict[tuple[str, str], str] = {
    ("recall", "shadow"): "recall 0.818 (9/11) under low sun and shadow bands (was 0.545)",
    ("recall", "overcast"): "recall 0.909 (10/11)",
    ("recall", "closed_canopy"): "recall 0.700 (14/20)",
    ("recall", "pale_centres"): "recall 0.818 (9/11)",
    ("recall", "young"): "recall 0.900 (9/10)",
    ("precision", "overcast"): "precision 0.909 (10 tp, 1 fp)",
    ("precision", "closed_canopy"): "precision 0.933 (14 tp, 1 fp; was 0.583)",
    # the plants cut by the border that the rosette fallback now reports (recall 0.750 ->
    # 1.000 here) bring two detections of heads the truth has less than half in the frame
    ("precision", "border"): "precision 0.800 (8 tp, 2 fp)",
    ("beats_precision", "border"): "detector precision 0.800 vs baseline 0.889",
    # the first stop's measurement: 0.875 with OpenCV 4.11 / numpy 1.26, 1.000 with 5.1 / 2.4
    ("precision", "shadow"): "precision 0.875 with OpenCV 4.11 / numpy 1.26 at the first "
    "stop, 1.000 with 5.1 / 2.4",
    ("beats_precision", "shadow"): "detector precision 0.875 vs baseline 1.000 with OpenCV "
    "4.11 / numpy 1.26 at the first stop (1.000 vs 1.000 with 5.1 / 2.4)",
    ("beats_recall", "shadow"): "detector recall 0.818 vs baseline 0.909",
}


def _case(kind: str, cond: str) -> object:
    reason = XFAIL.get((kind, cond))
    if reason is None:
        return pytest.param(cond, id=cond)
    return pytest.param(cond, id=cond, marks=pytest.mark.xfail(
        strict=False, reason=f"held-out finding: {reason}"))


@pytest.mark.parametrize("condition", [_case("recall", c) for c in sg.CONDITIONS])
def test_detector_recall(condition: str) -> None:
    d, _ = _scores(condition)
    assert d.required > 0
    assert d.recall >= TARGET, f"recall {d.recall:.3f} ({d.tp}/{d.required})"


@pytest.mark.parametrize("condition", [_case("precision", c) for c in sg.CONDITIONS])
def test_detector_precision(condition: str) -> None:
    d, _ = _scores(condition)
    assert d.precision >= TARGET, f"precision {d.precision:.3f} ({d.tp} tp, {d.fp} fp)"


@pytest.mark.parametrize("condition", [_case("beats_recall", c) for c in VS_BASELINE])
def test_detector_recall_above_baseline(condition: str) -> None:
    d, b = _scores(condition)
    # "above": strictly higher, or perfect (nothing is above 1.0)
    assert d.recall > b.recall or d.recall == 1.0, (
        f"detector {d.recall:.3f} vs baseline {b.recall:.3f}")


@pytest.mark.parametrize("condition", [_case("beats_precision", c) for c in VS_BASELINE])
def test_detector_precision_above_baseline(condition: str) -> None:
    d, b = _scores(condition)
    assert d.precision > b.precision or d.precision == 1.0, (
        f"detector {d.precision:.3f} vs baseline {b.precision:.3f}")
