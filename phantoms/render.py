"""Rendering analytic shapes to label masks on arbitrary voxel grids."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from lesioncurv.errors import MaskGeometryError
from lesioncurv.read.mask import Mask
from phantoms.shapes import Shape

__all__ = ["grid_affine", "render_mask", "render_on_grid"]

# Points evaluated per chunk: bounds memory (a union of 30 parts holds a few
# arrays of this length per part) without Python loops over voxels.
_CHUNK_POINTS = 1 << 19


def _check_spacing(spacing: Sequence[float] | np.ndarray) -> np.ndarray:
    values = np.asarray(spacing, dtype=np.float64).reshape(-1)
    if values.shape != (3,) or not np.all(np.isfinite(values)) or not np.all(values > 0):
        raise MaskGeometryError(f"<phantom>: spacing must be 3 positive finite mm, got {spacing!r}")
    return values


def _check_orientation(orientation: object) -> np.ndarray:
    if orientation is None:
        return np.eye(3)
    matrix = np.asarray(orientation, dtype=np.float64)
    if matrix.shape != (3, 3) or not np.allclose(matrix.T @ matrix, np.eye(3), atol=1e-9):
        raise MaskGeometryError(
            f"<phantom>: orientation must be an orthogonal 3×3 matrix "
            f"(a rotation, or a reflection for a left-handed grid), got {orientation!r}"
        )
    return matrix


def grid_affine(
    shape: Shape | Sequence[Shape],
    *,
    spacing: Sequence[float] | np.ndarray,
    orientation: np.ndarray | None = None,
    offset: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
    margin: int = 2,
) -> tuple[np.ndarray, tuple[int, int, int]]:
    """Return the (4, 4) LPS affine and grid size of the cropped grid that covers ``shape``.

    The grid's columns are ``orientation @ diag(spacing)``; the shape's centre
    sits at fractional voxel index ``n + offset`` for some integer ``n``; at
    least ``margin`` voxels of the grid lie beyond the shape's bounding box on
    every side. Several shapes: the grid covers them all and the first one's
    centre sets the sub-voxel offset. See :func:`render_mask`.
    """
    step = _check_orientation(orientation) @ np.diag(_check_spacing(spacing))
    frac = np.asarray(offset, dtype=np.float64).reshape(3)
    if not np.all(np.isfinite(frac)):
        raise MaskGeometryError(f"<phantom>: offset must be 3 finite numbers, got {offset!r}")
    if int(margin) < 0:
        raise MaskGeometryError(f"<phantom>: margin must be >= 0 voxels, got {margin!r}")
    shapes = _as_shapes(shape)
    boxes = [s.bounds() for s in shapes]
    low = np.min([b[0] for b in boxes], axis=0)
    high = np.max([b[1] for b in boxes], axis=0)
    anchor = shapes[0].centre
    corners = np.array(
        [
            [(low, high)[i][0], (low, high)[j][1], (low, high)[k][2]]
            for i in (0, 1)
            for j in (0, 1)
            for k in (0, 1)
        ]
    )
    # Box corners in index units relative to the shape centre.
    rel = np.linalg.solve(step, (corners - anchor).T).T
    first = np.ceil(margin - rel.min(axis=0) - frac)  # index of the centre's voxel
    size = np.floor(rel.max(axis=0) + margin + first + frac).astype(int) + 1
    affine = np.eye(4)
    affine[:3, :3] = step
    affine[:3, 3] = anchor - step @ (first + frac)
    return affine, (int(size[0]), int(size[1]), int(size[2]))


def _as_shapes(shape: Shape | Sequence[Shape]) -> list[Shape]:
    shapes = [shape] if isinstance(shape, Shape) else list(shape)
    if not shapes or not all(isinstance(s, Shape) for s in shapes):
        raise TypeError(f"expected a Shape or a non-empty sequence of Shapes, got {shape!r}")
    return shapes


def render_mask(
    shape: Shape | Sequence[Shape],
    *,
    spacing: Sequence[float] | np.ndarray,
    orientation: np.ndarray | None = None,
    offset: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
    margin: int = 2,
    label: int | Sequence[int] = 1,
    supersample: int = 1,
    crop: bool = True,
    source: str | None = None,
) -> Mask:
    """Return a :class:`~lesioncurv.read.mask.Mask` of ``shape`` on a cropped voxel grid.

    Parameters
    ----------
    shape : Shape or sequence of Shape
        Any analytic shape (world mm, LPS), or several (e.g. lesions with
        different labels); where they overlap the later one wins.
    spacing : 3 floats
        Voxel size along the index axes i, j, k in mm (e.g. 0.48, 0.48, 2.75).
    orientation : (3, 3) array, optional
        Direction cosines: column a is the world direction of index axis a.
        Any orthogonal matrix — a rotation for an oblique grid, or one with
        determinant −1 for a reflected (left-handed) grid. Default identity.
    offset : 3 floats
        Sub-voxel shift, in voxels: the shape's centre lies at fractional
        index ``n + offset`` (``(0, 0, 0)``: on a voxel centre).
    margin : int
        Background voxels between the mask and each face of the grid (>= 1
        keeps the mask off the border). The grid is first laid out with this
        margin around the shape's analytic bounding box, then (``crop=True``)
        cut down to the occupied voxels plus ``margin``.
    label : int or sequence of int
        Value of inside voxels (background is 0); one per shape when several.
    supersample : int
        ``1``: a voxel is inside when its centre is (``F < 0``). ``s > 1``:
        when more than half of its s³ regularly spaced sub-points are
        (partial-volume majority).
    crop : bool
        Cut the grid to the occupied voxels plus ``margin`` (default). With
        ``False`` the grid is the analytic box plus ``margin``, which for
        unions and jittered shapes can be a few mm larger.
    source : str, optional
        Description stored in the mask (default names the shape type).

    Returns
    -------
    Mask
        ``labels`` uint8 (int32 for labels > 255) indexed (i, j, k) and the
        exact LPS affine ``world = affine @ (i, j, k, 1)``.
    """
    shapes = _as_shapes(shape)
    values = _labels_for(shapes, label)
    if int(supersample) < 1:
        raise ValueError(f"supersample must be >= 1, got {supersample!r}")
    extra = 0
    for _ in range(6):
        affine, size = grid_affine(
            shapes, spacing=spacing, orientation=orientation, offset=offset, margin=margin + extra
        )
        inside = [_render_inside(s, affine, size, int(supersample)) for s in shapes]
        # Unions' boxes are estimates: if the mask reached the outer margin,
        # part of the shape may lie beyond the grid, so grow it and redo.
        if margin < 1 or not any(_touches_margin(m, margin) for m in inside):
            break
        extra = 2 * extra + max(4, margin)
    if crop:
        affine, size, inside = _crop(affine, inside, margin)
    return _assemble(shapes, values, inside, affine, size, source)


def _crop(
    affine: np.ndarray, inside: list[np.ndarray], margin: int
) -> tuple[np.ndarray, tuple[int, int, int], list[np.ndarray]]:
    """Return the grid cut down to the occupied voxels plus ``margin`` on each side.

    Cropping by whole voxels keeps the centre's fractional index (the offset).
    """
    occupied = np.logical_or.reduce(inside)
    if not occupied.any():
        shape = occupied.shape
        return affine, (int(shape[0]), int(shape[1]), int(shape[2])), inside
    low, high = [], []
    for axis in range(3):
        used = np.flatnonzero(occupied.any(axis=tuple(a for a in range(3) if a != axis)))
        low.append(max(0, int(used[0]) - margin))
        high.append(min(occupied.shape[axis], int(used[-1]) + margin + 1))
    window = tuple(slice(lo, hi) for lo, hi in zip(low, high, strict=True))
    cropped = affine.copy()
    cropped[:3, 3] = affine[:3, 3] + affine[:3, :3] @ np.asarray(low, dtype=np.float64)
    size = (high[0] - low[0], high[1] - low[1], high[2] - low[2])
    return cropped, size, [region[window] for region in inside]


def render_on_grid(
    shape: Shape | Sequence[Shape],
    *,
    affine: np.ndarray,
    grid_shape: Sequence[int],
    label: int | Sequence[int] = 1,
    supersample: int = 1,
    source: str | None = None,
) -> Mask:
    """Return a :class:`~lesioncurv.read.mask.Mask` of ``shape`` on a given grid.

    For comparing renderings on one grid (e.g. a noisy cohort mask and its
    clean shape). ``affine`` is the (4, 4) LPS index-to-world map and
    ``grid_shape`` the (I, J, K) size; no margin check, nothing is cropped.
    Other parameters as in :func:`render_mask`.
    """
    shapes = _as_shapes(shape)
    values = _labels_for(shapes, label)
    if int(supersample) < 1:
        raise ValueError(f"supersample must be >= 1, got {supersample!r}")
    matrix = np.asarray(affine, dtype=np.float64)
    if matrix.shape != (4, 4) or abs(np.linalg.det(matrix[:3, :3])) < 1e-12:
        raise MaskGeometryError("<phantom>: affine must be a non-singular 4×4 matrix")
    size = (int(grid_shape[0]), int(grid_shape[1]), int(grid_shape[2]))
    inside = [_render_inside(s, matrix, size, int(supersample)) for s in shapes]
    return _assemble(shapes, values, inside, matrix, size, source)


def _labels_for(shapes: list[Shape], label: int | Sequence[int]) -> list[int]:
    values = [int(v) for v in np.atleast_1d(np.asarray(label)).reshape(-1)]
    if len(values) == 1 and len(shapes) > 1:
        values = values * len(shapes)
    if len(values) != len(shapes) or min(values) <= 0:
        raise ValueError(f"label must be one positive integer per shape, got {label!r}")
    return values


def _assemble(
    shapes: list[Shape],
    values: list[int],
    inside: list[np.ndarray],
    affine: np.ndarray,
    size: tuple[int, int, int],
    source: str | None,
) -> Mask:
    dtype = np.uint8 if max(values) <= 255 else np.int32
    labels = np.zeros(size, dtype=dtype)
    for value, region in zip(values, inside, strict=True):
        labels[region] = value
    name = "+".join(type(s).__name__ for s in shapes)
    return Mask(labels=labels, affine=affine, source=source or f"<phantom {name}>")


def _touches_margin(inside: np.ndarray, margin: int) -> bool:
    core = np.zeros_like(inside)
    core[margin:-margin, margin:-margin, margin:-margin] = True
    return bool(np.any(inside & ~core))


def _render_inside(
    shape: Shape, affine: np.ndarray, size: tuple[int, int, int], n_sub: int
) -> np.ndarray:
    sub = (np.arange(n_sub) + 0.5) / n_sub - 0.5
    sub_offsets = np.stack(np.meshgrid(sub, sub, sub, indexing="ij"), axis=-1).reshape(-1, 3)
    step, origin = affine[:3, :3], affine[:3, 3]
    inside = np.zeros(size, dtype=bool)
    plane = size[1] * size[2]
    slabs = max(1, _CHUNK_POINTS // max(1, plane * len(sub_offsets)))
    j = np.arange(size[1], dtype=np.float64)[None, :, None]
    k = np.arange(size[2], dtype=np.float64)[None, None, :]
    for start in range(0, size[0], slabs):
        i = np.arange(start, min(start + slabs, size[0]), dtype=np.float64)[:, None, None]
        votes = np.zeros((len(i), size[1], size[2]), dtype=np.int32)
        for di, dj, dk in sub_offsets:
            # world = origin + step @ (i, j, k): broadcast per axis (no (n, 3)
            # matrix product, which BLAS makes slow for such thin matrices).
            x, y, z = (
                (
                    origin[a]
                    + step[a, 0] * (i + di)
                    + step[a, 1] * (j + dj)
                    + step[a, 2] * (k + dk)
                ).ravel()
                for a in range(3)
            )
            votes += (np.asarray(shape.field(x, y, z)) < 0).reshape(votes.shape)
        inside[start : start + len(i)] = 2 * votes > len(sub_offsets) if n_sub > 1 else votes > 0
    return inside
