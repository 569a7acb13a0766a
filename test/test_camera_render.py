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
    img = frame.image.astype(float)
    for u, v in truth.heads_px:
        iu, iv = round(u), round(v)
        if 3 <= iu < 637 and 3 <= iv < 477:
            patch = img[iv - 2:iv + 3, iu - 2:iu + 3].reshape(-1, 3).mean(axis=0)
            assert patch[2] / patch[1] > 0.7, (u, v, patch)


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
