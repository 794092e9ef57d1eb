"""Thin pieces of a mask: what an opening by an exact anisotropic ball leaves out.

One mechanism, two users: the ``sdf_gauss_spicules`` mode keeps these pieces
in its field (:mod:`lesioncurv.surface.modes`), and the thin-part descriptors
count them (:mod:`lesioncurv.descriptors.thin_parts`). Both steps of the
opening are Euclidean distance transforms in mm
(:func:`~lesioncurv.surface.levelset.distance_to_background`), so the ball is
round whatever the voxel spacing.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy import ndimage

from lesioncurv.surface.levelset import distance_to_background

__all__ = ["ThinPieces", "largest_per_label", "thin_pieces"]

_CUBE = np.ones((3, 3, 3), dtype=bool)  # 26-connectivity


class ThinPieces(NamedTuple):
    """The body (the opening) of a mask and the 26-connected pieces outside it."""

    body: np.ndarray
    labels: np.ndarray  # 0 outside the pieces, 1 … n_pieces inside
    n_pieces: int
    reach: np.ndarray  # (n_pieces,): each piece's largest distance from the body (mm)


def thin_pieces(
    region: np.ndarray,
    spacing: np.ndarray,
    *,
    radius_mm: float,
    inside: np.ndarray | None = None,
) -> ThinPieces:
    """Return the opening of ``region`` by a ball of ``radius_mm`` and the pieces it removes.

    A voxel is in the body when it lies within ``radius_mm`` (centre to
    centre, mm) of a voxel whose distance to every background centre exceeds
    ``radius_mm``: the union of the balls of that radius that fit inside.
    ``inside``, when given, is :func:`distance_to_background` of ``region``
    (reused, not recomputed). A region without room for the ball has an empty
    body and no piece (n_pieces 0).
    """
    if inside is None:
        inside = distance_to_background(region, spacing)
    centres = inside > radius_mm
    if not centres.any():
        return ThinPieces(np.zeros_like(region), np.zeros(region.shape, np.int32), 0, np.zeros(0))
    body = (distance_to_background(~centres, spacing) <= radius_mm) & region
    labels, count = ndimage.label(region & ~body, structure=_CUBE)
    if count == 0:
        return ThinPieces(body, labels, 0, np.zeros(0))
    reach = largest_per_label(labels, distance_to_background(~body, spacing), count)
    return ThinPieces(body, labels, int(count), reach)


def largest_per_label(labels: np.ndarray, values: np.ndarray, count: int) -> np.ndarray:
    """Return ``ndimage.maximum(values, labels, index=1..count)`` (labels 0 ignored) as
    float64 (-inf for a label without nodes).

    ``ndimage.maximum`` sorts every value it is given, so it gets only the
    labelled nodes (the thin pieces, a small part of the grid): no compiled
    kernel for work done once per lesion.
    """
    labelled = labels > 0
    present = labels[labelled]
    if count == 0 or present.size == 0:
        return np.full(count, -np.inf)
    largest = ndimage.maximum(values[labelled], present, index=np.arange(1, count + 1))
    found = np.bincount(present, minlength=count + 1)[1 : count + 1] > 0
    return np.where(found, np.asarray(largest, dtype=np.float64), -np.inf)
