"""Canonical axis order: equivalent inputs (flipped, permuted axes) give the identical mesh."""

from __future__ import annotations

import numpy as np

__all__ = ["canonical_axes", "canonical_flips", "canonicalise", "crop_affine", "unflip_mesh"]


def canonical_axes(affine: np.ndarray) -> tuple[tuple[int, int, int], tuple[bool, bool, bool]]:
    """Return ``(order, flips)`` that bring an index→world map closest to a positive diagonal.

    ``order[j]`` is the input axis that becomes axis ``j``, ``flips[j]`` whether
    it is reversed. Like nibabel's ``io_orientation`` (greedy on the largest
    direction cosine), so that the canonical array's axis ``j`` points along
    +world axis ``j`` as nearly as possible.
    """
    directions = affine[:3, :3] / np.linalg.norm(affine[:3, :3], axis=0)
    cosines = np.abs(directions)
    order = [-1, -1, -1]
    flips = [False, False, False]
    available = cosines.copy()
    for _ in range(3):
        world_axis, index_axis = np.unravel_index(np.argmax(available), available.shape)
        order[int(world_axis)] = int(index_axis)
        flips[int(world_axis)] = bool(directions[world_axis, index_axis] < 0)
        available[world_axis, :] = -1.0
        available[:, index_axis] = -1.0
    return (order[0], order[1], order[2]), (flips[0], flips[1], flips[2])


def canonicalise(labels: np.ndarray, affine: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(view, affine)``: the label array re-indexed in canonical axis order.

    The view shares memory with ``labels`` (transpose and reversed strides
    only), so a large volume costs nothing here. ``affine`` maps the view's
    indices to the same world points as before.
    """
    order, flips = canonical_axes(affine)
    view = labels.transpose(order)
    matrix = affine[:3, :3][:, list(order)].copy()
    origin = affine[:3, 3].copy()
    slices = []
    for axis, flip in enumerate(flips):
        if flip:
            # New index 0 is old index n-1: shift the origin there, reverse the column.
            origin = origin + (view.shape[axis] - 1) * matrix[:, axis]
            matrix[:, axis] = -matrix[:, axis]
            slices.append(slice(None, None, -1))
        else:
            slices.append(slice(None))
    canonical = np.eye(4)
    canonical[:3, :3] = matrix
    canonical[:3, 3] = origin
    return view[tuple(slices)], canonical


def crop_affine(affine: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Return the affine of a sub-grid whose index 0 is ``start`` of the full grid."""
    shifted = affine.copy()
    shifted[:3, 3] = affine[:3, 3] + affine[:3, :3] @ np.asarray(start, dtype=np.float64)
    return shifted


def canonical_flips(region: np.ndarray) -> tuple[bool, bool, bool]:
    """Return the axis flips that bring a region to its canonical (content-chosen) orientation.

    Of the eight arrays ``region[::±1, ::±1, ::±1]``, the one whose packed bits
    are lexicographically smallest is canonical. A region and its mirror image
    along any index axis have the same canonical array, so every surface mode,
    whatever asymmetric choices it makes inside (marching-cubes diagonals,
    fine-grid placement, relaxation order), gives mirror images exactly mirrored
    meshes. A region symmetric along an axis gives the same array either way.
    """
    best: bytes | None = None
    chosen = (False, False, False)
    for code in range(8):
        flips = (bool(code & 1), bool(code & 2), bool(code & 4))
        view = region[tuple(slice(None, None, -1) if f else slice(None) for f in flips)]
        key = np.packbits(view, axis=None).tobytes()
        if best is None or key < best:
            best, chosen = key, flips
    return chosen


def unflip_mesh(
    vertices: np.ndarray, faces: np.ndarray, shape: tuple[int, ...], flips: tuple[bool, bool, bool]
) -> tuple[np.ndarray, np.ndarray]:
    """Return a mesh made in a flipped region's index frame, in the unflipped region's frame.

    Index ``i`` of a flipped axis of length ``n`` is ``n - 1 - i`` unflipped; an
    odd number of flips is a reflection, so the faces are reversed to stay outward.
    """
    if not any(flips):
        return vertices, faces
    result = np.array(vertices, dtype=np.float64, copy=True)
    for axis, flip in enumerate(flips):
        if flip:
            result[:, axis] = (shape[axis] - 1) - result[:, axis]
    if sum(flips) % 2:
        faces = np.ascontiguousarray(faces[:, ::-1])
    return result, faces
