"""Thin parts (descriptors/thin_parts.py): needles counted on the voxels, bodies and lobes not."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lesioncurv.descriptors.thin_parts import THIN_PART_COLUMNS, thin_part_descriptors
from lesioncurv.errors import MaskValueError
from lesioncurv.surface.morphology import thin_pieces

SPACING = np.array([0.5, 0.5, 0.5])
RADIUS = 8.0


def _grid(spacing: np.ndarray, half_width_mm: float = 17.0) -> np.ndarray:
    """Return voxel-centre coordinates (mm), shape (3, a, b, c), centred on the origin."""
    axes = [np.arange(-half_width_mm, half_width_mm + 1e-9, step) + 0.13 * step for step in spacing]
    return np.stack(np.meshgrid(*axes, indexing="ij"))


def _ball_with_needles(directions, *, spacing=SPACING, needle_radius=0.75, reach=14.0, lobes=()):
    points = _grid(spacing)
    mask = np.sum(points**2, axis=0) <= RADIUS**2
    for direction in directions:
        unit = np.asarray(direction, float) / np.linalg.norm(direction)
        along = np.tensordot(unit, points, axes=1)
        across = np.sqrt(np.maximum(np.sum(points**2, axis=0) - along**2, 0.0))
        mask |= (along >= 0.0) & (along <= reach) & (across <= needle_radius)
    for centre, radius in lobes:
        offset = points - np.asarray(centre, float)[:, None, None, None]
        mask |= np.sum(offset**2, axis=0) <= radius**2
    return mask


def _r_eq(mask: np.ndarray, spacing: np.ndarray) -> float:
    return float(np.cbrt(3.0 * mask.sum() * np.prod(spacing) / (4.0 * np.pi)))


def _describe(mask, spacing=SPACING, **options):
    return thin_part_descriptors(mask, spacing, r_eq=_r_eq(mask, spacing), **options)


NEEDLES = [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 1)]


def test_a_ball_has_no_thin_part_and_each_needle_is_one():
    ball = _describe(_ball_with_needles([]))
    assert list(ball) == [column.name for column in THIN_PART_COLUMNS]
    assert ball["thin_part_count"] == 0 and ball["thin_part_volume_fraction"] == 0
    assert ball["thin_volume_fraction"] < 0.03  # the staircase's corners
    for count in (1, 3, 5):
        found = _describe(_ball_with_needles(NEEDLES[:count]))
        assert found["thin_part_count"] == count
        assert found["thin_part_volume_fraction"] > 0


def test_a_needle_length_is_how_far_it_stands_out_of_the_body():
    mask = _ball_with_needles([(1, 0, 0)])
    found = _describe(mask)
    # the needle reaches 14 mm from the centre of an 8 mm ball: 6 mm out of it
    length = found["thin_part_length_mean_norm"] * _r_eq(mask, SPACING)
    assert 5.0 <= length <= 6.5
    assert found["thin_part_length_max_norm"] == pytest.approx(found["thin_part_length_mean_norm"])


def test_broad_lobes_are_body_not_thin_parts():
    lobes = [((9.0, 0.0, 0.0), 4.0), ((0.0, -8.5, 3.0), 3.5)]
    found = _describe(_ball_with_needles([], lobes=lobes))
    assert found["thin_part_count"] == 0


def test_the_opening_is_the_union_of_fitting_balls():
    mask = _ball_with_needles([(1, 0, 0)])
    body = thin_pieces(mask, SPACING, radius_mm=2.0).body
    assert not np.any(body & ~mask)
    points = _grid(SPACING)
    assert not body[(points[0] > 9.0)].any()  # the needle, 1.5 mm wide, is gone
    assert body[np.sum(points**2, axis=0) <= 7.0**2].all()  # the ball's inside stays


def test_invariant_under_scaling_and_mirroring():
    mask = _ball_with_needles(NEEDLES[:3], spacing=np.array([0.5, 0.5, 1.0]))
    spacing = np.array([0.5, 0.5, 1.0])
    found = _describe(mask, spacing)
    assert found["thin_part_count"] == 3
    assert _describe(mask, 2.5 * spacing) == pytest.approx(found, rel=1e-12, abs=1e-15)
    for axis in range(3):
        assert _describe(np.flip(mask, axis), spacing) == found


def test_anisotropic_slices_still_find_needles():
    spacing = np.array([0.5, 0.5, 2.0])
    mask = _ball_with_needles([(1, 0, 0), (0, 1, 0), (0, -1, 0)], spacing=spacing)
    assert _describe(mask, spacing)["thin_part_count"] == 3


def test_no_body_and_bad_input_have_documented_outcomes():
    sheet = np.zeros((20, 20, 3), dtype=bool)
    sheet[:, :, 1] = True
    flat = thin_part_descriptors(sheet, SPACING, r_eq=3.0)
    assert flat["thin_volume_fraction"] == 1.0 and flat["thin_part_count"] == 0
    assert all(math.isnan(v) for v in thin_part_descriptors(sheet, SPACING, r_eq=0.0).values())
    empty = thin_part_descriptors(np.zeros((4, 4, 4), bool), SPACING, r_eq=3.0)
    assert all(math.isnan(v) for v in empty.values())
    with pytest.raises(MaskValueError, match="3-D boolean"):
        thin_part_descriptors(np.ones((4, 4)), SPACING, r_eq=3.0)
    with pytest.raises(MaskValueError, match="spacing"):
        thin_part_descriptors(sheet, (0.5, -1.0, 0.5), r_eq=3.0)


def test_a_stub_as_wide_as_it_is_long_is_not_a_needle():
    stub = _ball_with_needles([(1, 0, 0)], needle_radius=1.9, reach=9.8)
    assert _describe(stub)["thin_part_count"] == 0
    assert _describe(stub, slenderness=0.0)["thin_part_count"] == 1
