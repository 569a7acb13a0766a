"""The blanched-heart route of the ball mask (``detector.blanched_ratio_min``): a head's inner
leaves hold less chlorophyll than its wrapper leaves, so they are paler and redder against
them whatever their shade, saturation or crinkle. Checked on frames of the third development
world (``benchmarks/devset3``, written without reading the detector), whose yellow and cream
hearts the ball score's fixed weights (pale, unsaturated, smooth) miss."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.dev_bench import score_frame
from benchmarks.devset3.world import render
from lettuce_harvester.perception.detector import (
    DetectorParams,
    LettuceDetector,
    load_camera_config,
)


def _score(condition: str, seed: int, params: DetectorParams) -> tuple[int, int]:
    image, heads, camera = render(condition, seed)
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
