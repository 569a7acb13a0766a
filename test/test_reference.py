"""Reference trajectory (eqs. 23-28): polyline through heads, z2 sign, first-angle rule."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lettuce_harvester.control.reference import build_reference

N, DZ3, D_H = 13, 0.06, 0.93


def test_z3_grid_eq_23_and_final_point_takes_last_head_x() -> None:
    ref = build_reference((0.30, 0.0), 0.0, np.array([[0.32, 0.2]]), N, DZ3, D_H)
    assert np.allclose(ref.tip[:, 1], DZ3 * np.arange(N + 1))
    assert ref.tip[-1, 0] == pytest.approx(0.32)  # flat after the last head
    k = 5  # z3 = 0.30 > 0.2: on the final, flat interval
    assert ref.tip[k, 0] == pytest.approx(0.32)


def test_z2_is_minus_the_segment_slope() -> None:
    """dz1/dz3 = -z2 (eq. 18), so a segment x = s y + c is followed with z2 = -s."""
    heads = np.array([[0.30 + 0.1 * 0.7, 0.7]])  # slope dx/dy = 0.1 from the tip at (0.3, 0)
    ref = build_reference((0.30, 0.0), -0.1, heads, N, DZ3, D_H)
    inside = (ref.tip[:, 1] > 0.0) & (ref.tip[:, 1] < 0.7)
    assert np.allclose(ref.z2[inside], -0.1)


def test_first_sample_of_an_interval_keeps_the_previous_angle() -> None:
    """Sec. 3.3: to avoid a steep change at a head, the first reference angle of each interval
    is that of the previous interval; the first interval's "previous" is the heading now."""
    heads = np.array([[0.36, 0.3]])  # up-slope 0.2 to the head, then flat
    ref = build_reference((0.30, 0.0), 0.05, heads, N, DZ3, D_H)
    assert ref.z2[0] == pytest.approx(0.05)
    assert np.allclose(ref.z2[1:5], -0.2)  # z3 = 0.06..0.24: first interval
    assert ref.z2[5] == pytest.approx(-0.2)  # z3 = 0.30 ends the first interval (inclusive)
    assert ref.z2[6] == pytest.approx(-0.2)  # first sample of the flat interval: previous angle
    assert np.allclose(ref.z2[7:], 0.0)


def test_no_heads_continues_straight_or_along_the_fallback_slope() -> None:
    ref = build_reference((0.30, 0.0), 0.0, np.zeros((0, 2)), N, DZ3, D_H)
    assert np.allclose(ref.tip[:, 0], 0.30) and np.allclose(ref.z2, 0.0)
    ref = build_reference((0.30, 0.0), 0.0, np.zeros((0, 2)), N, DZ3, D_H, fallback_slope=0.05)
    assert ref.tip[-1, 0] == pytest.approx(0.30 + 0.05 * N * DZ3)


def test_heads_behind_or_beyond_the_horizon_are_ignored() -> None:
    heads = np.array([[0.1, -0.1], [0.5, 5.0]])
    ref = build_reference((0.30, 0.0), 0.0, heads, N, DZ3, D_H)
    assert np.allclose(ref.tip[:, 0], 0.30)


def test_centre_reference_eqs_26_28() -> None:
    heads = np.array([[0.36, 0.3]])
    ref = build_reference((0.30, 0.0), 0.0, heads, N, DZ3, D_H)
    ang = np.arctan(ref.z2)
    assert np.allclose(ref.centre[:, 0], ref.tip[:, 0] + D_H * np.sin(ang))
    assert np.allclose(ref.centre[:, 1], ref.tip[:, 1] - D_H * np.cos(ang))
    assert np.allclose(ref.z12[:, 1], ref.z2)
    assert math.isclose(ref.centre[0, 1], -D_H)


def test_reference_heading_is_bounded() -> None:
    """Read literally, the first-angle rule gives the sample past a head the slope of the
    tip-to-head interval, steep when the tip is millimetres from an off-centre head and
    unbounded for two heads at one y; ``max_z2`` bounds it (the time-state form needs
    |theta| < 90 deg)."""
    heads = np.array([[0.302, 0.0002], [0.35, 0.3], [0.40, 0.3]])
    ref = build_reference((0.30, 0.0), 0.0, heads, N, DZ3, D_H)
    assert np.abs(ref.z2).max() > 5.0  # the literal rule's spike
    ref = build_reference((0.30, 0.0), 0.0, heads, N, DZ3, D_H, max_z2=1.732)
    assert np.abs(ref.z2).max() == pytest.approx(1.732)
    assert np.isfinite(ref.centre).all()
