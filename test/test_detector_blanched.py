"""The blanched-heart route of the ball mask (``detector.blanched_ratio_min``) and the guard
that keeps it from taking leaves for hearts (``weak_ball_core_share``), both off by default
(on the held-out generator they cost pale-centre, exposure and oblique heads; see the
README) and tried by ``detect-fit``.

A head's inner leaves hold less chlorophyll than its wrapper leaves, so they are paler and
redder against them whatever their shade, saturation or crinkle. Checked on frames of the
third development world (``benchmarks/devset3``, written without reading the detector), whose
yellow and cream hearts the ball score's fixed weights (pale, unsaturated, smooth) miss.
Sunlit leaf patches and yellowing weed leaves are paler and redder than the leaves around
them too; a candidate the ball score hardly found must lie inside its plant. Checked on the
chlorotic-weed frames of the fourth development world (``benchmarks/devset4``)."""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.dev_bench import score_frame
from benchmarks.devset3.world import render
from benchmarks.devset4.world import render as render4
from lettuce_harvester.perception.detector import (
    BallPixels,
    DetectorParams,
    LettuceDetector,
    _Blob,
    _Lazy,
    load_camera_config,
    plant_depth_px,
)
from lettuce_harvester.perception.segmentation import disc_share


def _score(condition: str, seed: int, params: DetectorParams,
           world: Callable[[str, int], tuple[Any, Any, Any]] = render) -> tuple[int, int]:
    image, heads, camera = world(condition, seed)
    found = LettuceDetector(params, camera).detect(image).heads
    sc = score_frame(np.array([[h.u, h.v] for h in found], float).reshape(-1, 2), heads)
    return sc["matched"], len(sc["false_pos"])


@pytest.mark.parametrize("condition, seed", [("pale_centre", 4), ("closed_canopy", 6)])
def test_blanched_hearts_are_found_when_the_route_is_on(condition: str, seed: int) -> None:
    """With ``blanched_ratio_min`` 0.08 at least 3 more heads of the frame are found than with
    the route off (the default), with no more false positives."""
    _, params = load_camera_config()
    off = _score(condition, seed, dataclasses.replace(params, blanched_ratio_min=0.0))
    on = _score(condition, seed, dataclasses.replace(params, blanched_ratio_min=0.08))
    assert on[0] >= off[0] + 3, (off, on)
    assert on[1] <= off[1], (off, on)


def test_disc_share_counts_the_disc_pixels_inside_the_image() -> None:
    """``disc_share``: the share of a disc's in-image pixels set in a mask; a disc half off
    the image is judged on its visible half."""
    mask = np.zeros((40, 60), bool)
    mask[:, :30] = True  # left half set
    assert disc_share(mask, 15.0, 20.0, 8.0) == 1.0
    assert disc_share(mask, 45.0, 20.0, 8.0) == 0.0
    assert abs(disc_share(mask, 30.0, 20.0, 8.0) - 0.5) < 0.08
    assert disc_share(mask, 0.0, 20.0, 8.0) == 1.0  # only its in-image (left-set) half
    assert disc_share(mask, -50.0, 20.0, 8.0) == 0.0  # no pixel inside


def _pixels(scored: np.ndarray, plants: np.ndarray) -> BallPixels:
    """Ball-mask intermediates whose core (blanched pixels included) is the whole frame and
    whose score-found part is ``scored``: the rule must read the latter."""
    return BallPixels(np.zeros(scored.shape, np.float32), np.ones(scored.shape, bool), scored,
                      plants)


def test_a_weakly_scored_candidate_must_lie_inside_its_plant() -> None:
    """A candidate the ball score found less than ``weak_ball_core_share`` of is kept only
    where its plant reaches r / ``ball_fraction_max`` from its centre all round (the smallest
    plant around a ball of its size); a well-scored one is kept anywhere; 0 turns the rule
    off. The share counts score-found pixels only, of the seen part of a ball under a
    leaf."""
    h, w = 120, 160
    yy, xx = np.mgrid[:h, :w]
    plant = ((xx - 80) ** 2 + (yy - 60) ** 2 <= 40 ** 2).astype(np.uint8) * 255
    none = np.zeros((h, w), bool)
    r = 10.0  # ball radius, px: the smallest plant around it has radius r / 0.7 = 14.3 px
    centre = _Blob(80.0, 60.0, math.pi * r * r, 1.0, 1.0, 1.0, 1.0, False)
    rim = _Blob(80.0 + 30.0, 60.0, math.pi * r * r, 1.0, 1.0, 1.0, 1.0, False)  # 10 px in
    det = LettuceDetector(DetectorParams(weak_ball_core_share=0.7))
    assert det.params.ball_fraction_max == 0.7
    depth = _Lazy(lambda: plant_depth_px(plant))
    assert det._inside_its_plant(centre, _pixels(none, plant), depth)
    assert not det._inside_its_plant(rim, _pixels(none, plant), depth)
    scored = (xx - 110) ** 2 + (yy - 60) ** 2 <= r ** 2  # the ball score found all of it
    assert det._inside_its_plant(rim, _pixels(scored, plant), depth)
    off = LettuceDetector(dataclasses.replace(det.params, weak_ball_core_share=0.0))
    assert off._inside_its_plant(rim, _pixels(none, plant), depth)
    # a ball under a leaf is judged on its seen part
    part = (xx - 110) ** 2 + (yy - 60) ** 2 <= 0.55 * r ** 2  # 55 % of the disc
    assert not det._inside_its_plant(rim, _pixels(part, plant), depth)
    hidden = dataclasses.replace(rim, occluded=True, visible=0.7)
    assert det._inside_its_plant(hidden, _pixels(part, plant), depth)  # 0.55 >= 0.7 x 0.7

    # the image border is not soil: a plant cut by it still reaches beyond it
    cut = np.zeros((h, w), np.uint8)
    cut[:, :30] = 255
    at_edge = _Blob(12.0, 60.0, math.pi * r * r, 1.0, 1.0, 1.0, 1.0, False)
    assert det._inside_its_plant(at_edge, _pixels(none, cut), _Lazy(lambda: plant_depth_px(cut)))


@pytest.mark.parametrize("seed", [1, 12])
def test_weed_leaves_taken_for_hearts_are_refused(seed: int) -> None:
    """On devset4's chlorotic-weed frames the route takes yellowing weed leaves for hearts;
    with ``weak_ball_core_share`` 0.7 at least 2 fewer false positives remain than with it
    off, and no head is lost."""
    _, params = load_camera_config()
    route = dataclasses.replace(params, blanched_ratio_min=0.08)
    off = _score("weeds_chlorotic", seed, route, render4)
    on = _score("weeds_chlorotic", seed, dataclasses.replace(route, weak_ball_core_share=0.7),
                render4)
    assert on[1] <= off[1] - 2, (off, on)
    assert on[0] >= off[0], (off, on)
