"""Head detector: finds rendered heads on open soil and under a closed canopy, splits
touching balls, ignores weeds and debris, survives bad frames with counted, rate-limited
warnings, and config/camera.yaml matches the dataclass defaults."""

from __future__ import annotations

import dataclasses
import logging
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from lettuce_harvester.control.geometry import CameraWindow, Pose, VehicleGeometry
from lettuce_harvester.params import ParamError, config_dir, to_flat
from lettuce_harvester.perception import border
from lettuce_harvester.perception.camera_model import CameraIntrinsics, CameraModel, CameraMounting
from lettuce_harvester.perception.detector import (
    DetectorParams,
    Head,
    LettuceDetector,
    load_camera_config,
    one_head_per_plant,
    one_stage_per_plant,
)
from lettuce_harvester.perception.segmentation import (
    MAX_SEEDED_COMPONENTS,
    components_at,
    excess_green,
    fill_holes,
    to_uint8,
    vegetation_mask,
)
from lettuce_harvester.sim.camera_render import RenderConditions, RenderedFrame, SceneRenderer
from lettuce_harvester.sim.field import Field

ROW = np.column_stack((np.array([0.01, -0.02, 0.015, 0.0, -0.01, 0.02, 0.0]),
                       np.array([1.0, 1.3, 1.62, 1.93, 2.25, 2.57, 2.88])))
WEEDS = np.array([[0.12, 1.15], [-0.1, 1.45], [0.05, 1.78], [-0.06, 2.1]])


@pytest.fixture(scope="module")
def young() -> SceneRenderer:
    return SceneRenderer(Field(lettuce=ROW, weeds=WEEDS), seed=11, style="young")


@pytest.fixture(scope="module")
def mature() -> SceneRenderer:
    return SceneRenderer(Field(lettuce=ROW, weeds=WEEDS), seed=12, style="mature")


def _match(frame: RenderedFrame, heads: list[Head], tol_m: float = 0.010) -> tuple[int, int, int]:
    """(required heads found, required heads missed, detections in the window matching
    nothing) with ``tol_m`` metres tolerance."""
    gt = frame.truth.heads_vehicle[frame.truth.in_window]
    det = np.array([[h.x, h.y] for h in heads]).reshape(-1, 2)
    in_win = CameraWindow().contains(det, VehicleGeometry())
    found = sum(1 for g in gt if len(det) and np.min(np.hypot(*(det - g).T)) < tol_m)
    allgt = frame.truth.heads_vehicle
    spurious = sum(1 for d, w in zip(det, in_win, strict=True)
                   if w and (len(allgt) == 0 or np.min(np.hypot(*(allgt - d).T)) > 0.03))
    return found, len(gt) - found, spurious


@pytest.mark.parametrize("style", ["young", "mature"])
@pytest.mark.parametrize("cond", [
    RenderConditions(),
    RenderConditions(illumination=0.5, noise_sigma=5.0, blur_px=4),
    RenderConditions(illumination=1.5, shadow=0.5, shadow_seed=3, noise_sigma=3.0),
])
def test_finds_every_head_in_the_window(style: str, cond: RenderConditions,
                                        request: pytest.FixtureRequest) -> None:
    """Along the row, every head whose centre is in the paper's window is found within 10 mm
    and nothing else is reported there, on open soil and under a closed canopy, at 0.5x and
    1.5x exposure, with shadow, noise and motion blur."""
    renderer: SceneRenderer = request.getfixturevalue(style)
    det = LettuceDetector()
    total = 0
    for k, y in enumerate(np.arange(0.15, 1.75, 0.23)):
        frame = renderer.render(Pose(0.0, float(y), 0.02 * np.sin(k)), cond, k)
        found, missed, spurious = _match(frame, det.detect(frame.image).heads)
        assert missed == 0 and spurious == 0, (style, y, found, missed, spurious)
        total += found
    assert total >= 8


def test_closed_canopy_covers_the_bed(mature: SceneRenderer, young: SceneRenderer) -> None:
    """The mature frames really are closed canopy: the bed (|x| < 0.16 m) is > 90 %
    vegetation, one continuous blob, against < 60 % for young heads on open soil, so the
    previous test exercises heads inside continuous leaf cover."""
    pose = Pose(0.0, 0.8, 0.0)
    bed = slice(220, 420)  # u columns of |x| < 0.16 m
    m_mask, _ = vegetation_mask(mature.render(pose).image)
    y_mask, _ = vegetation_mask(young.render(pose).image)
    assert np.mean(m_mask[:, bed] > 0) > 0.9
    assert np.mean(y_mask[:, bed] > 0) < 0.6
    n, _ = cv2.connectedComponents(np.ascontiguousarray(m_mask[:, bed]))
    assert n - 1 <= 2  # background label excluded; the canopy is (almost) one blob


def _disc_image(centres: list[tuple[int, int]], radius: int) -> np.ndarray:
    img = np.full((480, 640, 3), (40, 120, 50), np.uint8)  # leaf-green background (BGR)
    rng = np.random.default_rng(0)
    img = np.clip(img + rng.normal(0, 14, img.shape), 0, 255).astype(np.uint8)  # leaf texture
    for c in centres:
        cv2.circle(img, c, radius, (120, 212, 180), -1, cv2.LINE_AA)
    return img


def test_balls_joined_into_one_blob_are_split() -> None:
    """Two pale balls joined into one blob (a pale bridge between them, as leaves of the same
    colour would) are split into two heads at their centres."""
    img = _disc_image([(270, 240), (370, 240)], 42)
    cv2.rectangle(img, (270, 230), (370, 250), (120, 212, 180), -1)
    heads = LettuceDetector().detect(img).heads
    us = sorted(h.u for h in heads)
    assert len(us) == 2
    assert us[0] == pytest.approx(270, abs=3) and us[1] == pytest.approx(370, abs=3)


def test_a_ball_with_its_centre_outside_the_image_is_reported_flagged() -> None:
    """A standing head at the image border shows less of its ball than of its plant (the
    ball leans out by parallax): a pale ball whose centre is 8 px outside the left border
    (about 0.4 of it in the image) is reported at its true centre (u < 0) within 3 px,
    flagged ``at_border`` with its visible share, at default settings; with
    ``border_min_visible`` 0.5 it is not (a cut ball must then have its centre inside);
    with ``border_min_confidence`` above any confidence it is not either."""
    img = _disc_image([(-8, 240)], 42)
    heads = LettuceDetector().detect(img).heads
    assert len(heads) == 1
    h = heads[0]
    assert h.at_border and h.u < 0
    assert h.u == pytest.approx(-8, abs=3) and h.v == pytest.approx(240, abs=3)
    assert 0.3 <= h.visible_fraction < 0.5
    for change in ({"border_min_visible": 0.5}, {"border_min_confidence": 1.0}):
        params = dataclasses.replace(DetectorParams(), **change)
        assert LettuceDetector(params).detect(img).heads == [], change
    # the gate is for balls less than half inside only: one 0.65 inside and a whole one pass
    strict = LettuceDetector(dataclasses.replace(DetectorParams(), border_min_confidence=1.0))
    for centre, cut in (((10, 240), True), ((320, 240), False)):
        got = strict.detect(_disc_image([centre], 42)).heads
        assert len(got) == 1 and got[0].at_border == cut, centre
        assert got[0].u == pytest.approx(centre[0], abs=3)


def test_a_plant_whose_ball_centre_is_outside_is_not_reported_twice() -> None:
    """A plant on soil at the left border (leaf disc of 100 px radius centred 60 px inside)
    whose ball's centre is 8 px outside: one head, the ball, flagged at_border; the ball-less
    rosette fallback sees that the plant holds a ball although its centre lies outside the
    image, and does not add a second head at the plant's centre."""
    img = np.full((480, 640, 3), (60, 85, 115), np.uint8)  # soil, BGR
    rng = np.random.default_rng(2)
    img = np.clip(img + rng.normal(0, 6, img.shape), 0, 255).astype(np.uint8)
    cv2.circle(img, (60, 240), 100, (40, 120, 50), -1, cv2.LINE_AA)  # the plant's leaves
    cv2.circle(img, (-8, 240), 42, (120, 212, 180), -1, cv2.LINE_AA)  # its ball
    heads = LettuceDetector().detect(img).heads
    assert len(heads) == 1, [(round(h.u), round(h.v)) for h in heads]
    assert heads[0].at_border and heads[0].u == pytest.approx(-8, abs=3)


def test_cut_circle_with_its_centre_outside() -> None:
    """``border.measure_cut`` fits the circle through the visible arc of a disc whose centre
    is outside the image (radius 30 px, centre 6 px beyond the border): centre and radius
    within 1 px, visible share about 0.4; refused when ``min_visible`` asks for half."""
    from lettuce_harvester.perception.border import measure_cut

    mask = np.zeros((240, 320), np.uint8)
    cv2.circle(mask, (-6, 120), 30, 255, -1)
    cnts, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    area = float(cv2.countNonZero(mask))
    cut = measure_cut(cnts[0], area, 320, 240, 2, None, 0.3)
    assert cut is not None
    assert abs(cut.u + 6) < 1.0 and abs(cut.v - 120) < 1.0 and abs(cut.r - 30) < 1.0
    assert 0.3 < cut.visible_fraction < 0.5
    assert measure_cut(cnts[0], area, 320, 240, 2, None, 0.5) is None


def test_one_head_per_plant_keeps_the_larger_ball_of_a_plant() -> None:
    """Two heads' plants (radius >= ball radius / ball_fraction_max) overlap by at most
    plant_overlap_max of their radii sum: a smaller candidate nearer to a larger ball than
    that is on the larger head's leaves and dropped; candidates as far apart as two plants
    are both kept; overlap 1 keeps everything."""
    big, patch = (100.0, 100.0, 30.0), (100.0, 175.0, 10.0)
    # with ball_fraction_max 0.7 and overlap 0.2 the limit is 0.8 / 0.7 (r_i + r_j) = 45.7 px
    assert one_head_per_plant([big, patch], 0.7, 0.2) == [0, 1]  # 75 px: two plants
    near = (100.0, 140.0, 10.0)  # 40 px from the big ball's centre: on its leaves
    assert one_head_per_plant([near, big], 0.7, 0.2) == [1]
    assert one_head_per_plant([near, big], 0.7, 1.0) == [0, 1]
    # the larger one is kept whatever the order; a third, far one is untouched
    far = (400.0, 100.0, 12.0)
    assert one_head_per_plant([big, near, far], 0.7, 0.2) == [0, 2]


def test_one_head_per_plant_by_growth_stage() -> None:
    """Heads of one planting are of one stage: a candidate under stage_ratio_min (0.45) of a
    larger ball's radius and within that ball's largest plant (radius / ball_fraction_min =
    30 / 0.33 = 91 px) is a wrapper leaf of it, though farther than two plants' overlap
    allows; one of a head's size at that distance, or a small one beyond the plant, is a
    head; stage_ratio_min 0 is the rule off."""
    big, patch = (100.0, 100.0, 30.0), (100.0, 170.0, 12.0)  # 70 px, 12 < 0.45 x 30
    assert one_head_per_plant([big, patch], 0.7, 0.2) == [0, 1]  # beyond two plants' overlap
    assert one_stage_per_plant([big, patch], 0.33, 0.45) == [0]
    assert one_stage_per_plant([big, patch], 0.33, 0.0) == [0, 1]
    neighbour = (100.0, 170.0, 20.0)  # 20 >= 0.45 x 30: a head of the same stage
    assert one_stage_per_plant([big, neighbour], 0.33, 0.45) == [0, 1]
    beyond = (100.0, 195.0, 12.0)  # 95 px: outside the big ball's largest plant
    assert one_stage_per_plant([big, beyond], 0.33, 0.45) == [0, 1]
    assert one_stage_per_plant([patch, big], 0.33, 0.45) == [1]  # whatever the order


def test_small_pale_blobs_and_thin_lines_are_not_heads() -> None:
    """Pale things of the wrong size or shape (a 2 cm blob, a midrib-like line, an elongated
    ellipse) are rejected; a proper ball next to them is kept."""
    img = _disc_image([(320, 240)], 45)
    cv2.circle(img, (100, 100), 6, (120, 212, 180), -1)
    cv2.line(img, (400, 60), (600, 90), (120, 212, 180), 3)
    cv2.ellipse(img, (150, 380), (70, 18), 20, 0, 360, (120, 212, 180), -1)
    res = LettuceDetector().detect(img)
    assert [(round(h.u), round(h.v)) for h in res.heads] == [(320, 240)]



def _shaded_ball(ring: bool) -> np.ndarray:
    """A pale ball (r = 45 px at (320, 240)) on leaf texture whose lower half is shaded to
    the leaves' colour (it fails the ball colour gates: only the lit cap, a half disc, is ball
    mask); ``ring``: with the dark groove between ball and wrapper leaves around it."""
    img = _disc_image([], 45)
    rng = np.random.default_rng(1)
    c, r = (320, 240), 45
    if ring:
        cv2.circle(img, c, r + 4, (15, 45, 20), 8, cv2.LINE_AA)
    cv2.circle(img, c, r, (120, 212, 180), -1, cv2.LINE_AA)
    yy, xx = np.mgrid[:480, :640]
    low = (np.hypot(xx - c[0], yy - c[1]) <= r + 2) & (yy >= c[1])
    shade = np.array((40, 120, 50)) + rng.normal(0, 14, (int(np.count_nonzero(low)), 3))
    img[low] = np.clip(shade, 0, 255).astype(np.uint8)
    return img


def test_shaded_ball_is_found_by_its_outline_edge() -> None:
    """A ball whose shaded half fails the colour gates leaves a half-disc cap (too elongated
    for a ball); the circular groove around the ball puts the head at the ball's centre
    (within 2 px). Without the groove (no circular edge), or on plain leaf texture, the rim
    search adds nothing."""
    res = LettuceDetector().detect(_shaded_ball(ring=True))
    assert res.counts.get("rim") == 1
    assert [(h.u, h.v) for h in res.heads] == [
        (pytest.approx(320, abs=2), pytest.approx(240, abs=2))]
    res = LettuceDetector().detect(_shaded_ball(ring=False))
    assert res.heads == [] and "rim" not in res.counts
    assert LettuceDetector().detect(_disc_image([], 45)).heads == []
    # rim_min_contrast = 0 switches the search off
    off = dataclasses.replace(DetectorParams(), rim_min_contrast=0.0)
    assert LettuceDetector(off).detect(_shaded_ball(ring=True)).heads == []


def _lit_caps_found(steps: int, monkeypatch: pytest.MonkeyPatch) -> int:
    """How many of 40 seeded lit caps (the top 15-45 % of a ball of r = 20-30 px inside a
    dark groove, on leaf texture; work-scale px) ``border.rim_circle`` turns into the ball's
    circle (centre within 3 px, radius within 3 px) with ``steps`` coarse grid steps."""
    monkeypatch.setattr(border, "RIM_GRID_STEPS", steps)
    rng = np.random.default_rng(0)
    found = 0
    for _ in range(40):
        noise = cv2.GaussianBlur(rng.normal(0, 25, (160, 160)).astype(np.float32), (0, 0), 1.0)
        gray = np.clip(120 + noise, 0, 255).astype(np.uint8)
        r = float(rng.uniform(20, 30))
        cv2.circle(gray, (80, 80), round(r), 140, -1)
        cv2.circle(gray, (80, 80), round(r) + 2, 40, 3)
        cap = np.zeros_like(gray)
        cv2.circle(cap, (80, 80), round(r) - 1, 255, -1)
        cap[round(80 - r + 2 * r * (1 - rng.uniform(0.15, 0.45)) * 0.999):] = 0
        contours, _ = cv2.findContours(cap, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        outline = max(contours, key=cv2.contourArea)
        m = cv2.moments(outline)
        got = border.rim_circle(gray, outline, m["m10"] / m["m00"], m["m01"] / m["m00"],
                                math.sqrt(m["m00"] / math.pi), 35.0, 1.5)
        found += (got is not None and math.hypot(got.u - 80, got.v - 80) < 3
                  and abs(got.r - r) < 3)
    return found


def test_rim_search_starts_from_a_grid_fine_enough_for_small_caps(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A lit cap showing a small part of its ball lies far from the ball's centre: the rim
    search's coarse grid (``border.RIM_GRID_STEPS`` = 4 steps each way) finds the ball's
    groove from more of them than a grid of two steps did (30 vs 19 of 40)."""
    assert border.RIM_GRID_STEPS == 4
    fine = _lit_caps_found(4, monkeypatch)
    assert fine >= 25
    assert fine - _lit_caps_found(2, monkeypatch) >= 5


def _pale_inner_leaves(seed: int) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Two plants in soft light (r = 94 px, 0.15 m): dark outer leaves, crinkled inner wrapper
    leaves (r = 72 px) nearly as pale as the smooth ball (r = 35 px) set 14 px off the
    plant's centre. Ball mask and inner leaves join into one blob too large for a ball.
    Returns the image and the balls' centres (px)."""
    rng = np.random.default_rng(seed)
    img = np.empty((480, 640, 3), np.float32)
    img[:] = (60, 90, 120)
    crinkle = 2.0 * cv2.GaussianBlur(rng.normal(0, 6, (480, 640)).astype(np.float32),
                                     (0, 0), 1.0)
    yy, xx = np.mgrid[:480, :640]
    balls = []
    for cx in (170, 470):
        d_plant = np.hypot(xx - cx, yy - 240)
        d_ball = np.hypot(xx - cx - 12, yy - 232)
        img[d_plant <= 94] = (40, 120, 50)
        inner = (d_plant <= 72) & (d_ball > 35)
        img[inner] = (115, 190, 145)
        img[inner] += crinkle[inner, None]
        img[d_ball <= 35] = (150, 225, 185)
        balls.append((cx + 12, 232))
    img += rng.normal(0, 2, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8), balls


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_ball_joined_by_pale_inner_leaves_is_found_at_its_own_centre(seed: int) -> None:
    """In soft light the inner wrapper leaves join the ball in the ball mask (a blob too large
    for a ball); the palest part of that blob is the ball: each head is reported within 3 px
    of its ball's centre, not at the plant's centre 14 px away (where the ball-less plant
    fallback put it before)."""
    img, balls = _pale_inner_leaves(seed)
    res = LettuceDetector().detect(img)
    assert res.counts.get("paler_core", 0) >= 2
    got = sorted((h.u, h.v) for h in res.heads)
    assert len(got) == 2
    for (u, v), (bu, bv) in zip(got, balls, strict=True):
        assert np.hypot(u - bu, v - bv) <= 3.0


def test_touching_plants_in_one_leaf_blob_keep_both_heads() -> None:
    """On open soil two small plants whose leaves touch make one convex vegetation blob; the
    one-ball-per-plant-blob rule drops only a candidate within the larger ball's largest
    plant (ball radius / ball_fraction_min), so the other plant's head 65 px away is kept and
    a wrapper-leaf patch 20 px from the ball is not."""
    det = LettuceDetector()
    veg = np.zeros((240, 320), np.uint8)
    cv2.circle(veg, (120, 120), 34, 255, -1)
    cv2.circle(veg, (165, 120), 34, 255, -1)  # 45 px apart: one convex blob of two plants
    ball, other, patch = (110.0, 120.0, 13.0, 0.8), (175.0, 120.0, 12.0, 0.7), \
        (110.0, 140.0, 6.0, 0.5)
    gsd = det._gsd_centre * 2.0  # work scale: half the 640 px frame
    assert det._one_ball_per_plant_blob(veg, [ball, other, patch], gsd) == [0, 1]


def _patch_beside_a_hidden_head(seed: int) -> np.ndarray:
    """Open soil, two plants (r = 80 px): on the left one the head is leaf-coloured (no ball
    shows) and a pale smooth wrapper-leaf patch (r = 24 px) lies 52 px off the plant's
    centre; the right one shows its ball (r = 36 px) at its centre."""
    rng = np.random.default_rng(seed)
    img = np.empty((480, 640, 3), np.float32)
    img[:] = (70, 100, 125)  # soil (BGR)
    img += 2.0 * cv2.GaussianBlur(rng.normal(0, 8, (480, 640)).astype(np.float32),
                                  (0, 0), 1.5)[..., None]
    yy, xx = np.mgrid[:480, :640]
    for cx in (200, 440):
        leaf = np.hypot(xx - cx, yy - 240) <= 80
        img[leaf] = (40, 120, 50)
        img[leaf] += rng.normal(0, 12, (int(np.count_nonzero(leaf)), 3))
    img[np.hypot(xx - 252, yy - 240) <= 24] = (150, 225, 185)  # the patch
    img[np.hypot(xx - 440, yy - 240) <= 36] = (150, 225, 185)  # the right plant's ball
    img += rng.normal(0, 2, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pale_patch_off_its_plants_centre_is_not_the_head(seed: int) -> None:
    """On open soil a ball whose disc stays more than plant_centre_offset_max of its plant's
    radius from the plant's centre is a wrapper leaf: the left plant is reported at its
    centre (the plant's centroid), not at the patch 52 px away; the centred ball of
    the right plant is kept. With the rule off (1.0) the patch is taken for the head. With
    the optional blanched route and weak-ball guard on, the guard drops the patch first (the
    route joins leaf pixels to it, and 12 px from the plant's edge is nearer than the
    smallest plant's radius): the heads are the same."""
    img = _patch_beside_a_hidden_head(seed)
    base = DetectorParams()
    res = LettuceDetector(base).detect(img)
    assert res.counts.get("rejected_off_centre") == 1 and res.counts.get("plant_centre") == 1
    got = sorted((round(h.u), round(h.v)) for h in res.heads)
    assert len(got) == 2
    assert np.hypot(got[0][0] - 200, got[0][1] - 240) <= 4.0
    assert np.hypot(got[1][0] - 440, got[1][1] - 240) <= 2.0
    off = dataclasses.replace(base, plant_centre_offset_max=1.0)
    got = sorted((round(h.u), round(h.v)) for h in LettuceDetector(off).detect(img).heads)
    assert np.hypot(got[0][0] - 252, got[0][1] - 240) <= 2.0
    guarded = dataclasses.replace(base, blanched_ratio_min=0.08, weak_ball_core_share=0.7)
    res = LettuceDetector(guarded).detect(img)
    assert res.counts.get("rejected_outside_plant") == 1
    got = sorted((round(h.u), round(h.v)) for h in res.heads)
    assert len(got) == 2
    assert np.hypot(got[0][0] - 200, got[0][1] - 240) <= 4.0
    assert np.hypot(got[1][0] - 440, got[1][1] - 240) <= 2.0


def test_centred_ball_survives_a_larger_patch_off_its_plants_centre() -> None:
    """A plant whose centred ball (r = 24 px) is smaller than a pale patch off its centre
    (r = 30 px, 56 px away): the off-centre rule runs before the one-ball-per-plant rules, so
    the patch claims nothing and the ball is the head (at the ball, not at the centroid);
    a plant whose only candidate is off-centre gets its centroid head only when that head's
    confidence (0.5 x the plant's solidity) reaches min_confidence."""
    rng = np.random.default_rng(4)
    img = np.empty((480, 640, 3), np.float32)
    img[:] = (70, 100, 125)
    img += 2.0 * cv2.GaussianBlur(rng.normal(0, 8, (480, 640)).astype(np.float32),
                                  (0, 0), 1.5)[..., None]
    yy, xx = np.mgrid[:480, :640]
    leaf = np.hypot(xx - 320, yy - 240) <= 95
    img[leaf] = (40, 120, 50)
    img[leaf] += rng.normal(0, 12, (int(np.count_nonzero(leaf)), 3))
    img[np.hypot(xx - 320, yy - 240) <= 24] = (150, 225, 185)  # the ball
    img[np.hypot(xx - 376, yy - 240) <= 30] = (150, 225, 185)  # the patch
    img = np.clip(img + rng.normal(0, 2, img.shape), 0, 255).astype(np.uint8)
    guarded = LettuceDetector(DetectorParams(blanched_ratio_min=0.08,
                                             weak_ball_core_share=0.7)).detect(img)
    # the same with the optional guard, which drops the patch first
    assert [(round(h.u), round(h.v)) for h in guarded.heads] == [(320, 240)]
    assert guarded.counts.get("rejected_outside_plant") == 1
    base = DetectorParams()
    res = LettuceDetector(base).detect(img)
    assert [(round(h.u), round(h.v)) for h in res.heads] == [(320, 240)]
    assert res.heads[0].confidence > 0.6 and res.counts.get("rejected_off_centre") == 1
    patch_only = _patch_beside_a_hidden_head(0)
    strict = dataclasses.replace(base, min_confidence=0.6)
    assert all(np.hypot(h.u - 200, h.v - 240) > 30
               for h in LettuceDetector(strict).detect(patch_only).heads)


def test_off_centre_rule_judges_only_blobs_that_are_one_plant() -> None:
    """Two plants grown into one elongated leaf blob, or a plant cut by the image border, are
    not judged by the plant's centre (the blob's centroid is not a head's): their balls are
    kept; a patch off the centre of a round single plant is dropped; a plant whose only
    candidate was such a patch gets a head at its centre."""
    det = LettuceDetector()
    veg = np.zeros((240, 320), np.uint8)  # work scale: half the 640 px frame
    cv2.circle(veg, (70, 120), 34, 255, -1)
    cv2.circle(veg, (128, 120), 34, 255, -1)  # 58 px apart: an elongated two-plant blob
    cv2.circle(veg, (250, 120), 36, 255, -1)  # one round plant
    cv2.circle(veg, (300, 30), 36, 255, -1)  # a plant cut by the border
    cv2.circle(veg, (190, 190), 30, 255, -1)  # a round plant whose ball did not show
    heads = [(62.0, 120.0, 12.0, 0.8), (136.0, 120.0, 12.0, 0.8),  # the two plants' heads
             (252.0, 118.0, 13.0, 0.9),  # the round plant's head, at its centre
             (250.0, 150.0, 6.0, 0.5),  # a patch 30 px off that centre
             (318.0, 12.0, 8.0, 0.6),  # off the cut plant's centroid, but it is cut
             (190.0, 214.0, 5.0, 0.5)]  # the only candidate on the last plant: a patch
    keep, centres = det._centred_on_plant(veg, heads, 2.0, 2.0)
    assert keep == [0, 1, 2, 4]
    assert len(centres) == 1
    u, v, r, conf = centres[0]
    assert np.hypot(u - 190, v - 190) <= 0.5 and conf >= 0.45
    assert r == pytest.approx(30 * 0.5 * (0.33 + 0.7), rel=0.05)


def _check_components(mask: np.ndarray, points: list[tuple[float, float]]) -> int:
    """Assert that ``components_at(mask, points)`` agrees with OpenCV's 8-connected labelling
    of the mask's nonzero pixels (bounding box, area, centroid, pixels; one label per
    component, numbered in the points' order); returns how many points were on the mask."""
    h, w = mask.shape
    _, labels, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    got = components_at(mask, points)
    seen: dict[int, int] = {}
    on = 0
    for (u, v), lab in zip(points, got.labels, strict=True):
        want = int(labels[min(h - 1, max(0, round(v))), min(w - 1, max(0, round(u)))])
        assert (want == 0) == (lab == 0)
        if want == 0:
            continue
        if want not in seen:
            assert lab == len(seen) + 1  # numbered as the points first reach them
        assert seen.setdefault(want, lab) == lab  # one label per component
        np.testing.assert_array_equal(got.stats[lab], stats[want])
        np.testing.assert_allclose(got.centroids[lab], centroids[want], rtol=0, atol=1e-9)
        x, y, bw, bh, _ = stats[want]
        np.testing.assert_array_equal(got.crop(lab),
                                      (labels[y:y + bh, x:x + bw] == want).astype(np.uint8))
        on += 1
    assert len(got.stats) == len(seen) + 1
    return on


def test_components_at_points_equal_opencvs_labelling() -> None:
    """The flood-filled components at given points (the plant rules' stand-in for labelling
    the whole mask) have OpenCV's 8-connected labelling's bounding boxes, areas, centroids
    and pixels: on random blob masks with points in any order, also outside the image
    (clamped) and off the mask (label 0); on a mask whose nonzero values differ (1, 7, 255:
    every nonzero pixel counts); and beyond the 255 components one flood mask tells apart
    (then from the whole labelling)."""
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(60):
        noise = cv2.GaussianBlur(rng.random((60, 80)).astype(np.float32), (0, 0),
                                 float(rng.uniform(1.0, 4.0)))
        mask = np.where(noise > rng.uniform(0.45, 0.6), np.uint8(255), np.uint8(0))
        points = [(float(rng.uniform(-5, 85)), float(rng.uniform(-5, 65))) for _ in range(30)]
        checked += _check_components(mask, points)
    assert checked > 500
    values = np.zeros((6, 6), np.uint8)
    values[1, 1], values[1, 2], values[2, 3], values[4, 4] = 1, 255, 7, 200
    assert _check_components(values, [(4.0, 4.0), (1.0, 1.0), (0.0, 0.0), (3.0, 2.0)]) == 3
    for n in (MAX_SEEDED_COMPONENTS, MAX_SEEDED_COMPONENTS + 1):  # isolated pixels
        many = np.zeros((3, 2 * n), np.uint8)
        many[1, ::2] = 255
        xs = [float(x) for x in range(0, 2 * n, 2)]
        order = rng.permutation(len(xs))
        assert _check_components(many, [(xs[k], 1.0) for k in order] + [(1.0, 1.0)]) == n


@pytest.mark.parametrize("camera", [
    CameraModel(intrinsics=CameraIntrinsics(k1=-0.21, k2=0.06, p1=0.0012, p2=-0.0008),
                mounting=CameraMounting(pitch_rad=math.radians(60), yaw_rad=0.2)),
    CameraModel(mounting=CameraMounting(pitch_rad=math.radians(30))),
], ids=["pitched-60deg-distorted", "pitched-30deg"])
def test_local_ground_sampling_is_the_cameras_at_each_centre(camera: CameraModel) -> None:
    """The expected sizes of ball candidates come from the ground sampling at their own
    centres, at the head-top plane: ``_local_gsd`` (work px, scale factors sx != sy) equals
    the camera's exact metres per pixel there (within 1e-3), for centres in the image and up
    to 60 work px outside it; the image centre's value differs by far more."""
    det = LettuceDetector(dataclasses.replace(DetectorParams(), head_height_m=0.15), camera)
    rng = np.random.default_rng(2)
    sx, sy = 2.0, 1.6
    centres = [(float(u), float(v)) for u, v in zip(rng.uniform(-60, 380, 200),
                                                     rng.uniform(-60, 360, 200), strict=True)]
    uv = np.array([((u + 0.5) * sx - 0.5, (v + 0.5) * sy - 0.5) for u, v in centres])
    exact = camera.metres_per_pixel(uv, 0.15) * math.sqrt(sx * sy)
    ok = np.isfinite(exact)
    assert ok.mean() > 0.9
    got = det._local_gsd(centres, sx, sy)
    np.testing.assert_allclose(got[ok], exact[ok], rtol=1e-3)
    assert np.ptp(exact[ok]) > 0.2 * np.median(exact[ok])  # not a constant


def test_fill_holes_fills_exactly_the_background_that_does_not_reach_the_border() -> None:
    """Against a definition by labelling: background regions (4-connected) that touch no image
    edge become 255, everything else is unchanged (the mask's own values too), on random
    masks and on a hole touching an edge, a hole whose corner touches the border region, and
    masks all background or all set."""
    rng = np.random.default_rng(5)

    def by_labelling(mask: np.ndarray) -> np.ndarray:
        _, lab = cv2.connectedComponents((mask == 0).view(np.uint8), connectivity=4)
        edge = set(np.concatenate((lab[0], lab[-1], lab[:, 0], lab[:, -1])).tolist())
        holes = (mask == 0) & ~np.isin(lab, sorted(edge))
        return np.where(holes, np.uint8(255), mask)

    masks = []
    for k in range(60):
        blobs = cv2.GaussianBlur(rng.uniform(0, 1, (30 + k, 40)).astype(np.float32), (0, 0), 1.5)
        masks.append(np.where(blobs > 0.5, rng.choice([255, 1, 77], (30 + k, 40)), 0)
                     .astype(np.uint8))
    ring = np.zeros((9, 9), np.uint8)
    ring[1:8, 1:8], ring[3:6, 3:6] = 255, 0  # an enclosed hole
    ring[4, 0:3] = 0  # and a channel from the hole's side to the left edge: not enclosed
    corner = np.full((9, 9), 255, np.uint8)
    corner[0:3, 0:3], corner[3:5, 3:5] = 0, 0  # touches the border region at a corner only
    masks += [ring, corner, np.zeros((5, 7), np.uint8), np.full((5, 7), 255, np.uint8),
              np.zeros((1, 1), np.uint8), np.full((1, 1), 9, np.uint8), np.zeros((1, 5), np.uint8),
              np.asfortranarray(masks[3]), masks[4][::2, ::3]]
    for mask in masks:
        out = fill_holes(mask)
        assert out.shape == mask.shape and out.dtype == np.uint8
        np.testing.assert_array_equal(out, by_labelling(mask))
    assert fill_holes(corner)[3:5, 3:5].min() == 255
    assert fill_holes(ring)[3:6, 3:6].max() == 0


def test_fill_border_holes_fills_small_regions_cut_by_the_border_only() -> None:
    """A background region that reaches the image border (any of the four edges) and is at
    most ``max_area_px`` is filled (a pale ball whose leaves are cut by the border); a larger
    one (soil along the edge), an enclosed hole (``fill_holes``' job) and an enclosed hole
    touching a filled region only at a corner (regions are 4-connected) are left; the mask's
    own pixels stay. Regions on even pixel coordinates (the work is at half resolution)."""
    mask = np.full((120, 160), 255, np.uint8)
    small = [(slice(0, 20), slice(60, 80)), (slice(100, 120), slice(100, 120)),
             (slice(20, 40), slice(140, 160))]  # 400 px at the top, bottom and right edges
    for sl in small:
        mask[sl] = 0
    mask[40:120, 0:40] = 0  # 3200 px along the left edge: too large
    mask[60:70, 100:110] = 0  # enclosed: left
    mask[20:24, 80:84] = 0  # enclosed, its corner touching the top region's corner
    out = border.fill_border_holes(mask, 2000.0)
    for sl in small:
        assert out[sl].min() == 255
    assert out[40:120, 0:40].max() == 0
    assert out[60:70, 100:110].max() == 0
    assert out[20:24, 80:84].max() == 0
    assert (out[mask > 0] == 255).all()
    np.testing.assert_array_equal(border.fill_border_holes(mask, 100.0), mask)


def test_weeds_only_frame_has_no_heads() -> None:
    """A frame with weeds, stones and straw but no lettuce reports nothing."""
    fld = Field(lettuce=np.array([[0.0, 5.0]]),
                weeds=np.array([[0.05, 1.1], [-0.1, 1.2], [0.0, 1.3], [0.15, 1.0]]))
    r = SceneRenderer(fld, seed=3, style="young", weeds_per_m2=40.0)
    for k in range(3):
        frame = r.render(Pose(0.0, 0.1 * k, 0.0), RenderConditions(noise_sigma=4), k)
        assert LettuceDetector().detect(frame.image).heads == []


def test_ground_position_uses_camera_model(young: SceneRenderer) -> None:
    """(x, y) is the camera model's projection of (u, v), and radius is in metres."""
    frame = young.render(Pose(0.0, 0.3, 0.0))
    res = LettuceDetector().detect(frame.image)
    cam = CameraModel()
    for h in res.heads:
        assert cam.pixel_to_ground(np.array([[h.u, h.v]]))[0] == pytest.approx([h.x, h.y])
        assert 0.02 < h.radius < 0.11 and 0.0 < h.confidence <= 1.0
    assert set(res.times_ms) >= {"vegetation", "ball_mask", "split", "measure", "total"}


def test_uint8_wraparound_is_avoided() -> None:
    """ExG of pure strong green is large and positive, and maps to 255, not a wrapped value."""
    img = np.array([[[0, 250, 0], [0, 0, 0], [255, 255, 255]]], np.uint8)
    raw = excess_green(img, normalized=False)
    assert raw[0, 0] == 500.0 and raw[0, 2] == 0.0
    assert to_uint8(raw, 0.0, 255.0)[0, 0] == 255
    assert excess_green(img)[0, 0] > 1.5


BAD_FRAMES = {
    "black": (np.zeros((480, 640, 3), np.uint8), "bgr8"),
    "saturated": (np.full((480, 640, 3), 255, np.uint8), "bgr8"),
    "nan": (np.full((480, 640, 3), np.nan, np.float32), "bgr8"),
    "dtype": (np.zeros((480, 640, 3), np.uint16), "bgr8"),
    "empty": (np.zeros((0, 0, 3), np.uint8), "bgr8"),
    "size": (np.full((240, 320, 3), 90, np.uint8), "bgr8"),
    "shape": (np.full((480, 640), 90, np.uint8), "bgr8"),
    "encoding": (np.full((480, 640, 3), 90, np.uint8), "yuv422"),
    "type": ("not an image", "bgr8"),
}


@pytest.mark.parametrize("reason", sorted(BAD_FRAMES))
def test_bad_input_gives_no_heads_and_no_exception(reason: str) -> None:
    """Each kind of bad frame returns no heads and names its reason; nothing is raised."""
    det = LettuceDetector()
    image, encoding = BAD_FRAMES[reason]
    res = det.detect(image, encoding)  # type: ignore[arg-type]
    assert res.heads == [] and res.error == reason and not res.ok
    assert det.bad_input_counts == {reason: 1}


def test_bad_input_warnings_are_counted_and_rate_limited(caplog: pytest.LogCaptureFixture
                                                         ) -> None:
    """100 black frames inside one interval log one warning; after the interval the next
    warning reports how many were suppressed."""
    now = [0.0]
    det = LettuceDetector(DetectorParams(warn_interval_s=5.0), clock=lambda: now[0])
    black = np.zeros((480, 640, 3), np.uint8)
    # caplog listens on the root logger; once `launch` is imported (rclpy tests, launch tests
    # in the same session) new loggers are launch's LaunchLogger, which does not propagate.
    # Listen on the detector's own logger instead, so the count is the same either way.
    logger = logging.getLogger("lettuce_harvester.perception.detector")
    propagate = logger.propagate
    logger.addHandler(caplog.handler)
    logger.propagate = False
    try:
        with caplog.at_level(logging.WARNING, logger=logger.name):
            for _ in range(100):
                det.detect(black)
            assert len(caplog.records) == 1
            now[0] = 6.0
            det.detect(black)
    finally:
        logger.removeHandler(caplog.handler)
        logger.propagate = propagate
    assert len(caplog.records) == 2
    assert "99 more" in caplog.records[1].getMessage()
    assert det.bad_input_counts == {"black": 101}


def test_rgb_and_bgra_encodings_agree(young: SceneRenderer) -> None:
    """rgb8 and bgra8 frames of the same scene give the same heads as bgr8."""
    frame = young.render(Pose(0.0, 0.3, 0.0))
    det = LettuceDetector()
    ref = det.detect(frame.image).heads
    rgb = det.detect(np.ascontiguousarray(frame.image[:, :, ::-1]), "rgb8").heads
    bgra = det.detect(cv2.cvtColor(frame.image, cv2.COLOR_BGR2BGRA), "bgra8").heads
    assert ref and ref == rgb == bgra


def test_config_file_equals_dataclass_defaults() -> None:
    """config/camera.yaml holds exactly the dataclass defaults (so they cannot drift)."""
    path = config_dir() / "camera.yaml"
    camera, params = load_camera_config(path)
    assert camera == CameraModel()
    assert params == DetectorParams()
    doc = yaml.safe_load(path.read_text())["camera_node"]["ros__parameters"]
    expected = {"intrinsics": to_flat(CameraModel().intrinsics),
                "mounting": to_flat(CameraModel().mounting),
                "detector": to_flat(DetectorParams())}
    assert doc == expected


def test_invalid_config_names_key_and_range(tmp_path: Path) -> None:
    """An out-of-range or unknown detector key is a ParamError naming the key (and range)."""
    cfg = tmp_path / "camera.yaml"
    cfg.write_text("camera_node:\n  ros__parameters:\n    detector:\n      min_circularity: 2\n")
    with pytest.raises(ParamError, match=r"detector.min_circularity.*\[0.0, 1.0\]"):
        load_camera_config(cfg)
    cfg.write_text("camera_node:\n  ros__parameters:\n    detector:\n      bogus: 1\n")
    with pytest.raises(ParamError, match="bogus"):
        load_camera_config(cfg)
    with pytest.raises(ParamError, match="head_diameter"):
        DetectorParams(head_diameter_min_m=0.4, head_diameter_max_m=0.2).check()


def test_params_are_frozen_dataclasses() -> None:
    """DetectorParams is immutable: a running detector's thresholds cannot change under it."""
    with pytest.raises(dataclasses.FrozenInstanceError):
        DetectorParams().min_confidence = 0.0  # type: ignore[misc]
