"""Head detector under the imaging conditions of issue 11, item 3 and 5, on the package's own
renderer: exposure 0.4x-1.8x, overcast, hard cast shadows (plants and machine), heads cut by
the image border (reported, flagged), whitish head balls, closed canopy under shadows, an
oblique camera, red leaves, and heads raised above the ground (parallax, item 5).

Scoring is over the whole image: every head whose ball is wholly inside must be found within
15 mm (heads cut by the border: see the border test), and every detection must lie within
50 mm of a rendered head (the benchmark's gate; a ball cut by the border to about half is
placed less exactly). Seeds are fixed; each condition renders 6-16 frames.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Iterator

import numpy as np
import pytest

from lettuce_harvester.control.geometry import CameraWindow, Pose, VehicleGeometry
from lettuce_harvester.params import ParamError
from lettuce_harvester.perception.camera_model import CameraModel, CameraMounting
from lettuce_harvester.perception.detector import (
    DetectorParams,
    Head,
    LettuceDetector,
    detector_params_from_flat,
)
from lettuce_harvester.perception.segmentation import green_minimum_mask
from lettuce_harvester.sim.camera_render import RenderConditions, RenderedFrame, SceneRenderer
from lettuce_harvester.sim.field import Field

ROW = np.column_stack((0.02 * np.sin(np.arange(12)), 1.0 + 0.31 * np.arange(12)))
WEEDS = np.column_stack((np.tile([0.14, -0.12, 0.2], 6), 1.0 + 0.2 * np.arange(18)))
FIELD = Field(lettuce=ROW, weeds=WEEDS)
SUN = {"cast_shadow": 0.35, "machine_shadow": 0.4, "sun_elevation_deg": 25.0}
OBLIQUE = CameraModel(mounting=CameraMounting(y_m=0.75, height_m=1.1, pitch_rad=1.1))


@pytest.fixture(scope="module")
def renderers() -> dict[str, SceneRenderer]:
    return {"young": SceneRenderer(FIELD, seed=21, style="young"),
            "mature": SceneRenderer(FIELD, seed=22, style="mature")}


def _frames(renderer: SceneRenderer, cond: RenderConditions, n: int = 8, dx: float = 0.0,
            seed: int = 0) -> Iterator[RenderedFrame]:
    rng = np.random.default_rng(seed)
    for k in range(n):
        y = 0.1 + 2.0 * k / max(1, n - 1)
        pose = Pose(dx + float(rng.normal(0.0, 0.03)), y, float(rng.normal(0.0, 0.04)))
        c = dataclasses.replace(cond, shadow_seed=int(rng.integers(0, 2**31)),
                                sun_azimuth_rad=float(rng.uniform(0.0, 2 * np.pi)))
        yield renderer.render(pose, c, k)


def _score(frames: Iterable[RenderedFrame], detector: LettuceDetector, tol_m: float = 0.015
           ) -> tuple[int, int, int, int]:
    """(whole balls, found, detections, correct) over frames, whole-image scoring."""
    req = found = claimed = correct = 0
    for frame in frames:
        t = frame.truth
        heads = detector.detect(frame.image).heads
        det = np.array([[h.x, h.y] for h in heads]).reshape(-1, 2)
        for g, vis in zip(t.heads_vehicle, t.visible_fraction, strict=True):
            if vis >= 1.0:
                req += 1
                found += bool(len(det)) and float(np.min(np.hypot(*(det - g).T))) < tol_m
        claimed += len(det)
        correct += sum(1 for d in det if len(t.heads_vehicle)
                       and float(np.min(np.hypot(*(t.heads_vehicle - d).T))) < 0.05)
    return req, found, claimed, correct


def _check(req: int, found: int, claimed: int, correct: int, minimum: float = 0.95) -> None:
    assert req >= 10
    assert found / req >= minimum, f"recall {found}/{req}"
    assert correct / max(1, claimed) >= minimum, f"precision {correct}/{claimed}"


@pytest.mark.parametrize("name, cond", [
    ("exposure 0.4x", RenderConditions(illumination=0.4, noise_sigma=3.0)),
    ("exposure 1.8x", RenderConditions(illumination=1.8, noise_sigma=3.0)),
    ("overcast", RenderConditions(illumination=0.55, tint=(1.08, 1.0, 0.92), noise_sigma=5.0)),
    ("cast shadows", RenderConditions(noise_sigma=3.0, **SUN)),
])
@pytest.mark.parametrize("style", ["young", "mature"])
def test_illumination_does_not_move_thresholds(name: str, cond: RenderConditions, style: str,
                                               renderers: dict[str, SceneRenderer]) -> None:
    """Exposure from 0.4x to 1.8x (balls clipped to white), overcast light, and hard shadows
    of a low sun (each plant's, and a machine's shadow edge across the frame): >= 95 %
    recall and precision on open soil and under a closed canopy. (Main before issue 11 lost
    heads clipped at 1.8x and took dark leaves for balls at 0.4x.)"""
    _check(*_score(_frames(renderers[style], cond, 14), LettuceDetector()))


def test_heads_cut_by_the_border_are_reported_and_flagged(
        renderers: dict[str, SceneRenderer]) -> None:
    """The row near the image's left and right edges: every head with >= 60 % of its ball in
    the image is found within 15 mm (centre from the circle of the visible arc), flagged
    ``at_border`` with its visible share within 0.2 of the truth; heads clear of the
    border are not flagged; a head is reported with its centre outside the frame only when
    flagged, with less than half but at least ``border_min_visible`` of its ball seen and at
    least ``border_min_confidence``."""
    det = LettuceDetector()
    p = det.params
    cut = found = flagged_whole = 0
    w, h = det.camera.size
    for style in ("young", "mature"):
        for side in (-1.0, 1.0):
            for frame in _frames(renderers[style], RenderConditions(), 6, side * 0.44, 3):
                t = frame.truth
                heads = det.detect(frame.image).heads
                for hd in heads:
                    assert hd.visible_fraction >= p.border_min_visible
                    if not (-0.5 <= hd.u <= w - 0.5 and -0.5 <= hd.v <= h - 0.5):
                        assert hd.at_border and hd.visible_fraction < 0.5
                        assert hd.confidence >= p.border_min_confidence
                gsd = float(det.camera.metres_per_pixel(np.array([[319.5, 239.5]]))[0])
                for g, vis, px, rb in zip(t.heads_vehicle, t.visible_fraction, t.heads_px,
                                          t.ball_radius_m, strict=True):
                    near = [hd for hd in heads if np.hypot(hd.x - g[0], hd.y - g[1]) < 0.015]
                    clear = 1.15 * rb / gsd + 8.0  # oval ball + the 4 px margin, px
                    if min(px[0], px[1], w - 1 - px[0], h - 1 - px[1]) > clear:
                        flagged_whole += sum(hd.at_border for hd in near)
                    if 0.6 <= vis < 1.0:
                        cut += 1
                        if near and near[0].at_border:
                            found += 1
                            assert abs(near[0].visible_fraction - vis) < 0.2
    assert cut >= 10
    assert found / cut >= 0.95, f"{found}/{cut}"
    assert flagged_whole == 0


def test_pale_whitish_balls() -> None:
    """A variety whose balls are whitish (r ~ g ~ b, barely green): >= 95 % recall and
    precision, open soil and closed canopy, nominal and 1.6x exposure (then clipped)."""
    det = LettuceDetector()
    totals = np.zeros(4, int)
    for style, seed in (("young", 31), ("mature", 32)):
        r = SceneRenderer(FIELD, seed=seed, style=style, variety="pale")
        for cond in (RenderConditions(), RenderConditions(illumination=1.6)):
            totals += _score(_frames(r, cond, 6), det)
    _check(*totals)


def test_closed_canopy_under_cast_shadows(renderers: dict[str, SceneRenderer]) -> None:
    """Closed canopy (no soil between plants) under hard shadows, with a shadow edge crossing
    balls: >= 95 % recall and precision (a ball cut in two by a machine's shadow edge is the
    typical miss)."""
    cond = RenderConditions(noise_sigma=3.0, **SUN)
    _check(*_score(_frames(renderers["mature"], cond, 16, seed=5), LettuceDetector()))


def test_oblique_camera() -> None:
    """A camera pitched 63 deg below the horizontal: far heads are smaller and foreshortened
    (up to ~1.4 : 1); with sizes checked at each blob's own scale and roundness judged on the
    ground, >= 95 % of the wholly visible heads are found, >= 95 % precision (main before
    issue 11: ~93 % recall)."""
    det = LettuceDetector(camera_model=OBLIQUE)
    totals = np.zeros(4, int)
    for style, seed in (("young", 41), ("mature", 42)):
        r = SceneRenderer(FIELD, OBLIQUE, seed=seed, style=style)
        totals += _score(_frames(r, RenderConditions(), 8, seed=seed), det, 0.02)
    _check(*totals)


def test_red_leaves_are_vegetation() -> None:
    """Anthocyanin-red leaves (green the smallest channel) are plants; soil, straw, stones and
    green leaves are not flagged by the red-leaf index, at any exposure."""
    colours = {"red leaf": (70, 45, 115), "purple leaf": (95, 70, 150), "soil": (42, 58, 78),
               "pale soil": (112, 145, 170), "straw": (130, 195, 215), "leaf": (40, 120, 60),
               "blue-shadowed soil": (30, 34, 38)}
    img = np.array([[c for c in colours.values()]], np.uint8)
    for gain in (0.4, 1.0, 1.5):
        scaled = np.clip(img.astype(float) * gain, 0, 255).astype(np.uint8)
        got = dict(zip(colours, green_minimum_mask(scaled, 0.04)[0], strict=True))
        assert got["red leaf"] and got["purple leaf"]
        assert not any(got[k] for k in ("soil", "pale soil", "straw", "leaf",
                                        "blue-shadowed soil"))


def test_parallax_head_height_removes_the_edge_error() -> None:
    """Heads raised 0.15 m above the ground: projected onto the ground (head_height_m = 0)
    a head at the window's edge is off by > 20 mm (parallax h / H x its distance from the
    nadir); projected onto z = 0.15 m every head in the window is within 6 mm."""
    r = SceneRenderer(FIELD, seed=51, style="young", head_height_m=0.15)
    window, geometry = CameraWindow(), VehicleGeometry()
    errors = {}
    for z in (0.0, 0.15):
        det = LettuceDetector(DetectorParams(head_height_m=z))
        worst = []
        for k, frame in enumerate(_frames(r, RenderConditions(), 10, seed=6)):
            t = frame.truth
            heads = det.detect(frame.image).heads
            d = np.array([[h.x, h.y] for h in heads]).reshape(-1, 2)
            for g in t.heads_vehicle[window.contains(t.heads_vehicle, geometry)]:
                assert len(d), k
                worst.append(float(np.min(np.hypot(*(d - g).T))))
        errors[z] = max(worst)
    assert errors[0.0] > 0.020
    assert errors[0.15] < 0.006


def test_head_fields_and_renamed_parameter() -> None:
    """Head keeps its first six fields in order (positional construction still works) and
    adds radius_px, at_border, visible_fraction (defaulted) at the end, all in to_dict; the
    old key detector.plane_height_m is refused with the new name."""
    hd = Head(1.0, 2.0, 0.1, 1.2, 0.05, 0.9)
    assert (hd.at_border, hd.visible_fraction) == (False, 1.0)
    assert [f.name for f in dataclasses.fields(Head)] == [
        "u", "v", "x", "y", "radius", "confidence", "radius_px", "at_border",
        "visible_fraction"]
    assert list(hd.to_dict()) == ["u", "v", "x", "y", "radius", "radius_px", "confidence",
                                  "at_border", "visible_fraction"]
    cut = Head(1.0, 2.0, math.nan, math.nan, math.nan, 0.9, 12.0, True, 0.7).to_dict()
    assert (cut["x"], cut["radius_px"], cut["at_border"], cut["visible_fraction"]) == (
        None, 12.0, True, 0.7)
    with pytest.raises(ParamError, match=r"renamed to detector\.head_height_m"):
        detector_params_from_flat({"detector.plane_height_m": 0.1}, "camera.yaml")
    assert detector_params_from_flat({"detector.head_height_m": 0.1}).head_height_m == 0.1
    with pytest.raises(ParamError, match="head_height_m"):
        detector_params_from_flat({"detector.head_height_m": 0.8})


def test_a_cut_ball_is_as_round_as_the_most_elongated_whole_ball_allowed() -> None:
    """A cut ball's roundness (1 - 2 rms / r of the circle fitted to its arc) is judged against
    roundness_of_ellipse(max_elongation): the roundness of the whole outline of the most
    elongated ball allowed. The formula matches measured outlines, and a circle cut by the
    border scores as round as a whole one (the border is not counted as outline)."""
    import cv2

    from lettuce_harvester.perception.border import fit_circle, measure_cut, roundness_of_ellipse

    assert roundness_of_ellipse(1.0) == 1.0
    assert roundness_of_ellipse(1.45) == pytest.approx(0.740, abs=1e-3)

    def outline(centre: tuple[int, int], axis_ratio: float) -> tuple[np.ndarray, np.ndarray]:
        mask = np.zeros((240, 320), np.uint8)
        cv2.ellipse(mask, centre, (round(30 * axis_ratio), 30), 0.0, 0, 360, 255, -1)
        cnts, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        return cnts[0], mask

    for q in (1.2, 1.45, 1.9):
        pts = outline((160, 120), q)[0].reshape(-1, 2)
        got = fit_circle(pts[:, 0], pts[:, 1])
        assert got is not None
        assert 1.0 - 2.0 * got[3] / got[2] == pytest.approx(roundness_of_ellipse(q), abs=0.03)
    cnt, mask = outline((10, 120), 1.0)  # 20 px of its 30 px radius beyond the border
    cut = measure_cut(cnt, float(cv2.countNonZero(mask)), 320, 240, 2)
    assert cut is not None and cut.roundness > 0.95 and cut.visible_fraction < 0.95


def test_a_ball_partly_under_a_leaf_is_measured_by_its_outer_arc() -> None:
    """A disc with a leaf over 25 % of it (a chord cut) is measured by the circle through the
    rest of its outline: centre and radius within 1.5 px, seen share ~0.8; a 2:1 ellipse
    (a leaf patch) is not taken for a half-hidden disc at min_visible 0.7."""
    import cv2

    from lettuce_harvester.perception.border import measure_occluded

    mask = np.zeros((240, 320), np.uint8)
    cv2.circle(mask, (160, 120), 30, 255, -1)
    cv2.rectangle(mask, (160 - 40, 120 + 12), (160 + 40, 120 + 40), 0, -1)  # the leaf
    cnts, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    c = measure_occluded(cnts[0], float(cv2.countNonZero(mask)), 0.7)
    assert c is not None
    assert math.hypot(c.u - 160, c.v - 120) < 1.5 and abs(c.r - 30) < 1.5
    assert 0.75 < c.visible_fraction < 0.9 and c.roundness > 0.9
    ellipse = np.zeros((240, 320), np.uint8)
    cv2.ellipse(ellipse, (160, 120), (40, 20), 30.0, 0, 360, 255, -1)
    cnts, _ = cv2.findContours(ellipse, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    assert measure_occluded(cnts[0], float(cv2.countNonZero(ellipse)), 0.7) is None


def test_a_young_plant_cut_by_the_border_is_reported_from_its_arc() -> None:
    """A ball-less young plant (a round green rosette on soil) with 70 % of it in the image is
    reported by the rosette fallback at the centre of the circle through its visible arc,
    flagged at_border with about its visible share; one with 30 % in the image is not."""
    import cv2

    def frame(centre_u: int) -> np.ndarray:
        img = np.full((480, 640, 3), (60, 85, 115), np.uint8)  # soil, BGR
        rng = np.random.default_rng(1)
        img = np.clip(img + rng.normal(0, 6, img.shape), 0, 255).astype(np.uint8)
        cv2.circle(img, (centre_u, 240), 60, (40, 150, 70), -1, cv2.LINE_AA)  # 0.19 m plant
        return img

    det = LettuceDetector()
    heads = det.detect(frame(20)).heads  # 60 px radius, centre 20 px inside: ~70 % visible
    assert len(heads) == 1
    h = heads[0]
    assert h.at_border and abs(h.u - 20) < 4 and abs(h.v - 240) < 4
    assert 0.6 < h.visible_fraction < 0.8
    assert det.detect(frame(-25)).heads == []  # centre outside: 30 % visible


def test_a_patch_darker_than_the_leaves_around_it_is_not_a_ball() -> None:
    """The brightness rule: a ball is paler than its wrapper leaves, so brighter under the same
    light; a candidate whose inner disc is darker than the leaf pixels of its ring (soil seen
    through a gap, in the leaves' shadow) is refused, a brighter one is kept, and soil pixels
    of the ring do not count as leaves."""
    from lettuce_harvester.perception.detector import _Blob

    det = LettuceDetector()
    yy, xx = np.mgrid[0:240, 0:320]
    disc = (xx - 160) ** 2 + (yy - 120) ** 2 <= 20 ** 2
    veg = np.full((240, 320), 255, np.uint8)
    blob = _Blob(160.0, 120.0, math.pi * 20 ** 2, 0.9, 0.95, 1.1, 1.0, False)
    bright = np.where(disc, 150.0, 100.0).astype(np.float32)
    assert not det._darker_than_its_leaves(bright, veg, blob)
    dark = np.where(disc, 60.0, 100.0).astype(np.float32)
    assert det._darker_than_its_leaves(dark, veg, blob)
    soil_ring = np.where(disc, 60.0, 40.0).astype(np.float32)  # the ring is dark soil...
    veg[~disc & ((xx - 160) ** 2 + (yy - 120) ** 2 > 22 ** 2)] = 0  # ...not leaves
    assert not det._darker_than_its_leaves(soil_ring, veg, blob)  # too few leaf samples
