"""Mesh a lesion one mask component at a time, faithful to the mask's topology.

Each connected component of the lesion (under the configured voxel
connectivity) is meshed on its own crop, so that

- work and memory follow the components, not their joint bounding box (a
  stray voxel far away costs a tiny crop, not a huge fine grid);
- smoothing cannot join two components or move one onto another's sheet;
- every component gets the sheets and the Euler characteristic of its raw
  marching-cubes mesh (the mask's own topology): a smoothed mode whose mesh
  differs — specks removed first, then detached fragments (small outward
  sheets beyond the raw mesh's, e.g. a spicule tip the detail margin cut off
  at a neck) — is retried with less smoothing, then unsmoothed, then raw, and
  the fallback is recorded;
- the component is meshed in a content-chosen orientation
  (:func:`~lesioncurv.surface.canonical.canonical_flips`), so a mask and its
  mirror image give exactly mirrored meshes in every mode.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from lesioncurv.mesh import components, euler_characteristic, face_volumes
from lesioncurv.options import Options
from lesioncurv.surface.canonical import canonical_flips, unflip_mesh
from lesioncurv.surface.modes import SURFACE_MODES, mode_options, run_mode

__all__ = ["MeshTopology", "mesh_by_component", "mesh_topology"]

MeshResult = tuple[np.ndarray, np.ndarray, dict[str, Any]]

#: A sheet enclosing less than this fraction of one voxel's volume is a speck:
#: a positive island of an interpolated or smoothed field, not part of the
#: mask (a single voxel's raw octahedron holds 1/6 of a voxel).
SPECK_VOXEL_FRACTION = 0.125

#: Outward sheets beyond the raw mesh's count are detached fragments of the
#: component (dropped, keeping the smoothing everywhere else) when together
#: they enclose at most this fraction of the rest's volume; a larger piece is
#: part of the lesion, and the component is meshed with less smoothing instead.
FRAGMENT_VOLUME_FRACTION = 0.02


@dataclass(frozen=True)
class MeshTopology:
    """Number of closed sheets and Euler characteristic of a mesh."""

    sheets: int
    euler_characteristic: int


@dataclass(frozen=True)
class _Reference:
    """The raw mesh's topology and its number of outward (positive-volume) sheets."""

    topology: MeshTopology
    outward_sheets: int


def _sheet_of_faces(faces: np.ndarray, n_vertices: int) -> tuple[int, np.ndarray]:
    """Return ``(count, sheet)``: the connected sheets of a mesh and each face's sheet."""
    if len(faces) == 0:
        return 0, np.zeros(0, dtype=np.int64)
    _, vertex_piece = components(faces, n_vertices)
    # Unreferenced vertices are pieces of their own: number the faces' pieces 0, 1, ...
    present, sheet = np.unique(vertex_piece[faces[:, 0]], return_inverse=True)
    return len(present), sheet


def mesh_topology(vertices: np.ndarray, faces: np.ndarray) -> MeshTopology:
    """Return the sheet count and Euler characteristic of a mesh."""
    faces = np.asarray(faces, dtype=np.int64)
    sheets, _ = _sheet_of_faces(faces, len(vertices))
    return MeshTopology(sheets, euler_characteristic(faces))


def _compact(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    used = np.unique(faces)
    index = np.full(len(vertices), -1, dtype=np.int64)
    index[used] = np.arange(len(used))
    return vertices[used], index[faces]


def _sheet_volumes(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(volume, sheet)``: each sheet's signed enclosed volume and each face's sheet."""
    count, sheet = _sheet_of_faces(faces, len(vertices))
    return np.bincount(sheet, weights=face_volumes(vertices, faces), minlength=count), sheet


def _reference(vertices: np.ndarray, faces: np.ndarray) -> _Reference:
    """Return the raw mesh's topology and outward sheets (its sheets found once)."""
    faces = np.asarray(faces, dtype=np.int64)
    volume, _ = _sheet_volumes(vertices, faces)
    topology = MeshTopology(len(volume), euler_characteristic(faces))
    return _Reference(topology, int(np.count_nonzero(volume > 0)))


def drop_fragments(
    vertices: np.ndarray, faces: np.ndarray, *, outward_sheets: int, sheets: int
) -> tuple[np.ndarray, np.ndarray, int]:
    """Return ``(vertices, faces, dropped)``: the mesh without its detached fragments.

    The fragments are the smallest outward sheets beyond ``outward_sheets``,
    dropped only when that leaves ``sheets`` sheets and they enclose at most
    :data:`FRAGMENT_VOLUME_FRACTION` of the rest's volume (else nothing is
    dropped).
    """
    volume, sheet = _sheet_volumes(vertices, faces)
    outward = np.flatnonzero(volume > 0)
    extra = len(outward) - outward_sheets
    if extra <= 0 or len(volume) - extra != sheets:
        return vertices, faces, 0
    fragments = outward[np.argsort(volume[outward], kind="stable")[:extra]]
    fragment_volume = volume[fragments].sum()
    if fragment_volume > FRAGMENT_VOLUME_FRACTION * (volume.sum() - fragment_volume):
        return vertices, faces, 0
    kept = np.ones(len(volume), dtype=bool)
    kept[fragments] = False
    kept_vertices, kept_faces = _compact(vertices, faces[kept[sheet]])
    return kept_vertices, kept_faces, extra


def drop_specks(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Return ``(vertices, faces, dropped)``: the mesh without sheets smaller than a speck.

    Vertices are in voxel index units; a sheet whose enclosed volume is below
    :data:`SPECK_VOXEL_FRACTION` of a voxel is removed.
    """
    volume, sheet = _sheet_volumes(vertices, faces)
    if len(volume) <= 1:
        return vertices, faces, 0
    speck = np.abs(volume) < SPECK_VOXEL_FRACTION
    if not speck.any():
        return vertices, faces, 0
    kept_vertices, kept_faces = _compact(vertices, faces[~speck[sheet]])
    return kept_vertices, kept_faces, int(np.count_nonzero(speck))


def _attempts(mode: str, options: Mapping[str, Any]) -> list[tuple[str, dict[str, Any]]]:
    """Return the (mode, options) to try in turn: as asked, half the σ, unsmoothed, raw."""
    attempts = [(mode, dict(options))]
    sigma = options.get("sigma_mm")
    if isinstance(sigma, int | float) and not isinstance(sigma, bool):
        attempts.append((mode, {**options, "sigma_mm": 0.5 * float(sigma)}))
    level_set_keys = set(SURFACE_MODES["sdf"].defaults)
    if mode not in ("sdf", "raw") and level_set_keys <= set(options):
        attempts.append(("sdf", {k: v for k, v in options.items() if k in level_set_keys}))
    if mode != "raw":
        attempts.append(("raw", {}))
    return attempts


def _mesh_one_component(
    region: np.ndarray,
    region_affine: np.ndarray,
    *,
    mode: str,
    connectivity: int,
    options: Mapping[str, Any],
) -> MeshResult:
    """Return the mesh of one connected component, with the raw mesh's topology."""
    flips = canonical_flips(region)
    flipped = np.ascontiguousarray(
        region[tuple(slice(None, None, -1) if f else slice(None) for f in flips)]
    )
    reference: _Reference | None = None
    for name, attempt_options in _attempts(mode, options):
        vertices, faces, info = run_mode(
            name, flipped, region_affine, connectivity=connectivity, options=attempt_options
        )
        if name == "raw":
            break  # the reference itself
        vertices, faces, specks = drop_specks(vertices, faces)
        info["specks_removed"] = specks
        if reference is None:
            reference = _reference(
                *run_mode("raw", flipped, region_affine, connectivity=connectivity)[:2]
            )
        if mesh_topology(vertices, faces) == reference.topology:
            break
        kept_vertices, kept_faces, fragments = drop_fragments(
            vertices,
            faces,
            outward_sheets=reference.outward_sheets,
            sheets=reference.topology.sheets,
        )
        if fragments and mesh_topology(kept_vertices, kept_faces) == reference.topology:
            vertices, faces = kept_vertices, kept_faces
            info["fragments_removed"] = fragments
            break
    if name != mode:
        info["topology_fallback"] = name
    elif attempt_options != dict(options):
        info["topology_fallback"] = f"{name} (sigma_mm {attempt_options['sigma_mm']:g})"
    vertices, faces = unflip_mesh(vertices, faces, region.shape, flips)
    return vertices, faces, info


def mesh_by_component(
    region: np.ndarray,
    region_affine: np.ndarray,
    *,
    mode: str,
    connectivity: int,
    options: Options | Mapping[str, Any] | None = None,
) -> MeshResult:
    """Return ``(vertices, faces, info)`` of a lesion region, meshed component by component.

    Parameters
    ----------
    region : ndarray of bool, shape (i, j, k)
        The lesion's voxels, cropped.
    region_affine : ndarray, shape (4, 4)
        Index→world map of ``region`` (only its column norms, the spacing, are used here).
    mode : str, keyword-only
        Surface mode (a key of ``SURFACE_MODES``).
    connectivity : {1, 2, 3}, keyword-only
        Voxel connectivity that defines the components.
    options : the mode's options class, mapping or None, keyword-only
        The mode's options (validated by ``mode_options``).

    Returns
    -------
    tuple
        Vertices in ``region``'s index frame, outward faces, and ``info``: the
        mode's own info of the largest component, plus ``components`` (count),
        ``specks_removed``, ``fragments_removed`` and ``topology_fallbacks``
        (one entry per component that needed one, e.g. ``"sdf {...}"``).
    """
    chosen = mode_options(mode, options).to_mapping()
    structure = ndimage.generate_binary_structure(3, connectivity)
    numbered, count = ndimage.label(region, structure=structure)
    boxes = ndimage.find_objects(numbered)
    sizes = np.bincount(numbered.reshape(-1), minlength=count + 1)[1:]
    all_vertices: list[np.ndarray] = []
    all_faces: list[np.ndarray] = []
    offset = 0
    fallbacks: list[str] = []
    specks = fragments = 0
    info: dict[str, Any] = {}
    for value in np.argsort(-sizes, kind="stable") + 1:
        box = boxes[value - 1]
        assert box is not None
        start = np.array([s.start for s in box], dtype=np.float64)
        vertices, faces, component_info = _mesh_one_component(
            np.equal(numbered[box], value),
            region_affine,
            mode=mode,
            connectivity=connectivity,
            options=chosen,
        )
        if not info:
            info = {k: v for k, v in component_info.items() if k != "topology_fallback"}
        specks += int(component_info.get("specks_removed", 0))
        fragments += int(component_info.get("fragments_removed", 0))
        if "topology_fallback" in component_info:
            fallbacks.append(str(component_info["topology_fallback"]))
        all_vertices.append(vertices + start)
        all_faces.append(faces + offset)
        offset += len(vertices)
    info.update(
        {
            "components": int(count),
            "specks_removed": specks,
            "fragments_removed": fragments,
            "topology_fallbacks": fallbacks,
        }
    )
    return np.concatenate(all_vertices), np.concatenate(all_faces), info
