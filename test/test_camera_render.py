"""Rendered camera: deterministic frames whose ground truth matches the pixels, lighting
that behaves, styles, and a RenderedCamera that agrees with the ideal camera."""

from __future__ import annotations

import numpy as np
import pytest

from lettuce_harvester.control.geometry import CameraWindow, Pose, VehicleGeometry
from lettuce_harvester.perception.camera_model import CameraModel, CameraMounting
from lettuce_harvester.sim.camera_render import (
    RenderConditions,
    RenderedCamera,
    SceneRenderer,
)
from lettuce_harvester.sim.field import Field
from lettuce_harvester.sim.ideal_camera import IdealCamera

ROW = np.column_stack((np.array([0.0, 0.02, -0.015, 0.01, -0.02, 0.0, 0.015, -0.01]),
                       1.0 + 0.31 * np.arange(8)))
FIELD = Field(lettuce=ROW, weeds=np.array([[0.1, 1.2], [-0.12, 1.9]]))


@pytest.fixture(scope="module")
def renderer() -> SceneRenderer:
    return SceneRenderer(FIELD, seed=5)


def _assert_pale_balls_at(image: np.ndarray, heads_px: np.ndarray) -> None:
    """Every head pixel centre (away from the border) shows a pale ball: r/g > 0.7 over 5x5."""
    img = image.astype(float)
    for u, v in heads_px:
        iu, iv = round(u), round(v)
        if 3 <= iu < 637 and 3 <= iv < 477:
            patch = img[iv - 2:iv + 3, iu - 2:iu + 3].reshape(-1, 3).mean(axis=0)
            assert patch[2] / patch[1] > 0.7, (u, v, patch)


def test_same_seed_same_frame_other_seed_other_frame(renderer: SceneRenderer) -> None:
    """Rendering is deterministic for a seed, pose, conditions and frame number."""
    cond = RenderConditions(illumination=0.8, shadow=0.5, shadow_seed=2, noise_sigma=4,
                            blur_px=3)
    pose = Pose(0.01, 0.5, 0.03)
    a = renderer.render(pose, cond, 7).image
    b = SceneRenderer(FIELD, seed=5).render(pose, cond, 7).image
    c = SceneRenderer(FIELD, seed=6).render(pose, cond, 7).image
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.shape == (480, 640, 3) and a.dtype == np.uint8


@pytest.mark.parametrize("y", [0.0, 0.45, 0.9, 1.45])
def test_truth_pixels_show_a_pale_head_ball(renderer: SceneRenderer, y: float) -> None:
    """At each ground-truth pixel centre the image shows the pale ball (r/g well above the
    wrapper leaves'), and the truth agrees with the camera model; checked on both sides of
    texture-chunk boundaries."""
    frame = renderer.render(Pose(0.02, y, -0.04), RenderConditions(noise_sigma=0))
    truth = frame.truth
    assert len(truth.heads_px) >= 2
    cam = CameraModel()
    assert np.allclose(cam.ground_to_pixel(truth.heads_vehicle), truth.heads_px)
    _assert_pale_balls_at(frame.image, truth.heads_px)


def test_in_window_flag_matches_camera_window(renderer: SceneRenderer) -> None:
    """truth.in_window is CameraWindow.contains of the head's vehicle-frame centre."""
    truth = renderer.render(Pose(0.0, 0.3, 0.0)).truth
    expect = CameraWindow().contains(truth.heads_vehicle, VehicleGeometry())
    assert np.array_equal(truth.in_window, expect) and truth.in_window.any()


def test_exposure_scales_intensity(renderer: SceneRenderer) -> None:
    """0.5x exposure halves the mean intensity; 1.5x raises it (up to saturation); a shadow
    darkens part of the frame."""
    pose = Pose(0.0, 0.3, 0.0)
    ref = renderer.render(pose, RenderConditions(noise_sigma=0)).image.mean()
    dark = renderer.render(pose, RenderConditions(illumination=0.5, noise_sigma=0)).image
    bright = renderer.render(pose, RenderConditions(illumination=1.5, noise_sigma=0)).image
    shadow = renderer.render(pose, RenderConditions(shadow=0.5, shadow_seed=1,
                                                    noise_sigma=0)).image
    assert dark.mean() == pytest.approx(0.5 * ref, rel=0.03)
    assert 1.3 * ref < bright.mean() <= 1.5 * ref + 1
    assert shadow.mean() < 0.97 * ref


def test_style_auto_follows_spacing() -> None:
    """auto: a dense row (0.31 m) renders mature closed canopy, a sparse one (0.5 m) young."""
    assert SceneRenderer(FIELD, style="auto").style == "mature"
    sparse = Field(lettuce=np.column_stack((np.zeros(5), 1.0 + 0.5 * np.arange(5))))
    young = SceneRenderer(sparse, style="auto")
    assert young.style == "young" and young.render(Pose(0, 0, 0)).truth.closed_canopy is False
    assert np.all((young.head_radius >= 0.075) & (young.head_radius <= 0.11))
    with pytest.raises(ValueError, match="style"):
        SceneRenderer(FIELD, style="winter")


def test_rendered_camera_agrees_with_ideal_camera() -> None:
    """RenderedCamera.observe reports the same heads as the noise-free IdealCamera (weeds
    excluded) to within 10 mm, with the requested stamp."""
    rendered = RenderedCamera(FIELD, seed=1)
    heads_only = Field(lettuce=FIELD.lettuce)
    ideal = IdealCamera(heads_only, VehicleGeometry(), CameraWindow())
    seen = 0
    for k, y in enumerate(np.arange(0.0, 1.2, 0.1)):
        pose = Pose(0.01, float(y), 0.02)
        obs = rendered.observe(0.04 * k, pose)
        ref = ideal.observe(0.04 * k, pose)
        assert obs.stamp_s == pytest.approx(0.04 * k)
        tol_edge = 0.012  # a head right on the window edge may fall either side
        near_edge = np.array([
            abs(abs(p[0]) - 0.15) < tol_edge or abs(p[1] - 0.93) < tol_edge
            or abs(p[1] - 1.35) < tol_edge for p in ref.points], bool).reshape(-1)
        assert len(obs.points) >= int((~near_edge).sum())
        for p in ref.points[~near_edge]:
            assert np.min(np.hypot(*(obs.points - p).T)) < 0.010
        seen += len(ref.points)
    assert seen >= 10
    assert rendered.last_result is not None and rendered.last_frame is not None


def test_tilted_camera_renders_and_detects() -> None:
    """A camera pitched 69 deg down, mounted at the front, still renders heads where the
    model projects them and the detector (same model) finds them within 10 mm."""
    cam = CameraModel(mounting=CameraMounting(y_m=0.9, height_m=1.1, pitch_rad=1.2))
    rcam = RenderedCamera(FIELD, camera_model=cam, seed=2, window=None)
    obs = rcam.observe(0.0, Pose(0.0, 0.4, 0.0))
    truth = rcam.last_frame.truth
    w, h = cam.size
    inside = [g for g, px in zip(truth.heads_vehicle, truth.heads_px, strict=True)
              if 60 < px[0] < w - 60 and 60 < px[1] < h - 60]
    assert inside
    for g in inside:
        assert np.min(np.hypot(*(obs.points - g).T)) < 0.010


def test_hard_cast_shadows_fall_away_from_the_sun() -> None:
    """A low sun darkens the soil on the side of a plant away from the sun (and nothing
    towards it), and a machine shadow darkens one side of a straight edge; deterministic."""
    fld = Field(lettuce=np.array([[0.0, 1.14], [0.0, 2.6]]))
    r = SceneRenderer(fld, seed=3, style="young", weeds_per_m2=0.0)
    pose = Pose(0.0, 0.0, 0.0)
    plain = r.render(pose, RenderConditions(noise_sigma=0)).image.astype(float)
    cond = RenderConditions(noise_sigma=0, cast_shadow=0.3, sun_azimuth_rad=0.0,
                            sun_elevation_deg=25.0)  # shadows towards +u, 0.17 m long
    lit = r.render(pose, cond).image.astype(float)
    assert np.array_equal(lit, r.render(pose, cond).image.astype(float))
    ratio = lit.sum(axis=2) / np.maximum(plain.sum(axis=2), 1.0)
    u, v = (round(c) for c in r.render(pose).truth.heads_px[0])
    edge = round(1.1 * r.head_radius[0] / 0.00159)  # px beyond the leaf tips
    away = ratio[v - 5:v + 5, u + edge + 5:u + edge + 40]
    towards = ratio[v - 5:v + 5, u - edge - 40:u - edge - 5]
    assert np.median(away) < 0.45 and np.median(towards) > 0.95
    band = r.render(pose, RenderConditions(noise_sigma=0, machine_shadow=0.4,
                                           shadow_seed=3)).image.astype(float)
    dark = band.sum(axis=2) / np.maximum(plain.sum(axis=2), 1.0) < 0.6
    assert 0.1 < dark.mean() < 0.9


def test_raised_heads_are_seen_with_parallax() -> None:
    """With head_height_m = 0.15 the heads are drawn in the plane z = 0.15 m: their truth
    pixels are ground_to_pixel at that height (displaced outwards from the nadir by h / (H -
    h) of their offset) and show the pale ball; the ground point stays the plant's."""
    r = SceneRenderer(FIELD, seed=5, head_height_m=0.15)
    frame = r.render(Pose(0.05, 0.3, 0.0), RenderConditions(noise_sigma=0))
    t = frame.truth
    cam = CameraModel()
    assert np.allclose(cam.ground_to_pixel(t.heads_vehicle, 0.15), t.heads_px)
    flat = cam.ground_to_pixel(t.heads_vehicle)
    nadir = cam.ground_to_pixel(cam.position[None, :2])[0]
    expect = nadir + (flat - nadir) * 1.0 / (1.0 - 0.15)
    assert np.allclose(t.heads_px, expect, atol=1e-6)
    _assert_pale_balls_at(frame.image, t.heads_px)


def test_visible_fraction_of_heads_cut_by_the_border(renderer: SceneRenderer) -> None:
    """truth.visible_fraction is 1 for balls inside the image and about 0.5 for a ball whose
    centre lies on the border."""
    t = renderer.render(Pose(0.0, 0.3, 0.0)).truth
    assert np.all((t.visible_fraction >= 0) & (t.visible_fraction <= 1))
    inside = (t.heads_px[:, 0] > 120) & (t.heads_px[:, 0] < 520) & (t.heads_px[:, 1] > 120) \
        & (t.heads_px[:, 1] < 360)
    assert np.all(t.visible_fraction[inside] == 1.0)
    x_edge = float(CameraModel().pixel_to_ground(np.array([[-0.5, 240.0]]))[0, 0])
    fld = Field(lettuce=np.array([[x_edge, 1.14], [0.0, 2.5]]))
    cut = SceneRenderer(fld, seed=1, style="young").render(Pose(0.0, 0.0, 0.0)).truth
    assert cut.visible_fraction[0] == pytest.approx(0.5, abs=0.06)


@pytest.mark.parametrize("variety", ["pale", "red"])
def test_varieties_render(variety: str) -> None:
    """The pale variety's balls are near-neutral (r ~ g ~ b); the red variety's outer leaves
    have green as the smallest channel."""
    fld = Field(lettuce=np.array([[0.0, 1.14], [0.0, 2.5]]))
    r = SceneRenderer(fld, seed=3, style="young", variety=variety)
    frame = r.render(Pose(0.0, 0.0, 0.0), RenderConditions(noise_sigma=0))
    u, v = (round(c) for c in frame.truth.heads_px[0])
    img = frame.image.astype(float)
    centre = img[v - 3:v + 4, u - 3:u + 4].reshape(-1, 3).mean(axis=0)
    if variety == "pale":  # the green variety's ball: chroma ~0.5
        assert (centre.max() - centre.min()) / centre.max() < 0.3
    else:
        rr = r.head_radius[0] / 0.00159  # px
        yy, xx = np.mgrid[0:480, 0:640]
        dist = np.hypot(xx - u, yy - v)
        ring = img[(dist > 0.6 * rr) & (dist < 1.0 * rr)]  # outer leaves (+ inner, soil)
        red = (ring[:, 1] < ring[:, 0]) & (ring[:, 1] < ring[:, 2])
        assert red.mean() > 0.15
