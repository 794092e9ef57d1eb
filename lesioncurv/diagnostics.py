"""Provenance of a row, PyRadiomics' ``diagnostics_*`` style: what made it, from which mask, when.

Every row carries, beside ``lesioncurv_version`` and the identity columns, the
versions of the libraries the numbers depend on, SHA-256 digests of the mask
and of the configuration, the surfaces' effective mode options, the mask's
grid, the lesion's voxel count and bounding box, and the UTC time it was
computed. With them a row can be traced to its input and recomputed (or shown
to differ) years later.

- ``diagnostics_mask_sha256`` digests the **whole** mask file (a DICOM folder:
  every file in it, by sorted relative name, the name and then the content);
  an in-memory mask digests its label array (C order, with its dtype and
  shape) and its affine. Reading a mask of tens of MB costs about as much as
  hashing it, once per mask.
- ``diagnostics_config_sha256`` digests the configuration as canonical JSON
  (sorted keys, every option with its value, defaults included): two rows with
  the same digest were made with the same configuration.
- ``diagnostics_datetime_utc`` differs between runs, like ``elapsed_s``: both
  are :data:`lesioncurv.rows.TIMING_COLUMNS`, left out of equality checks.
"""

from __future__ import annotations

import datetime
import functools
import hashlib
import json
import os
import platform
from collections.abc import Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from lesioncurv.descriptors import Column
from lesioncurv.read import Mask
from lesioncurv.surface import Surface

__all__ = [
    "DATETIME_COLUMN",
    "DIAGNOSTIC_COLUMNS",
    "config_sha256",
    "lesion_diagnostics",
    "mask_diagnostics",
    "mask_sha256",
    "utc_now",
]

#: Distributions whose versions a row records, and the column suffix of each.
_VERSIONED: tuple[tuple[str, str], ...] = (
    ("numpy", "numpy"),
    ("scipy", "scipy"),
    ("scikit-image", "scikit_image"),
    ("numba", "numba"),
    ("SimpleITK", "simpleitk"),
    ("nibabel", "nibabel"),
)
_AXES = ("i", "j", "k")
_WORLD = ("x", "y", "z")
_CHUNK = 1 << 20

#: The column of the UTC date and time a row was computed (differs between runs).
DATETIME_COLUMN = Column(
    "diagnostics_datetime_utc", "", "UTC date and time the row was computed (ISO 8601)"
)

#: The provenance columns of every row, in order (after the timing columns).
DIAGNOSTIC_COLUMNS: tuple[Column, ...] = (
    *(
        Column(f"diagnostics_versions_{suffix}", "", f"version of {name} that computed the row")
        for name, suffix in _VERSIONED
    ),
    Column("diagnostics_versions_python", "", "Python version that computed the row"),
    Column(
        "diagnostics_config_sha256",
        "",
        "SHA-256 of the full configuration as canonical JSON (same digest: same configuration)",
    ),
    Column(
        "diagnostics_surface_options",
        "",
        "JSON list of every surface's name, mode and effective options (defaults filled in)",
    ),
    Column(
        "diagnostics_mask_sha256",
        "",
        "SHA-256 of the whole mask file (DICOM folder: its files; in-memory: labels and affine)",
    ),
    *(
        Column(f"diagnostics_mask_size_{axis}", "voxels", f"mask grid size along index axis {axis}")
        for axis in _AXES
    ),
    Column("diagnostics_lesion_voxels", "voxels", "number of voxels of the lesion"),
    *(
        Column(
            f"diagnostics_bbox_index_{end}_{axis}",
            "voxels",
            f"{'first' if end == 'min' else 'last'} voxel index of the lesion along axis {axis}",
        )
        for end in ("min", "max")
        for axis in _AXES
    ),
    *(
        Column(
            f"diagnostics_bbox_world_{end}_{axis}",
            "mm",
            f"{end}imum LPS {axis} of the voxel centres at the corners of the lesion's index box",
        )
        for end in ("min", "max")
        for axis in _WORLD
    ),
)


@functools.cache
def _versions() -> dict[str, str]:
    """Return the recorded library versions ("" for one that is not installed)."""
    versions = {}
    for name, suffix in _VERSIONED:
        try:
            versions[f"diagnostics_versions_{suffix}"] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[f"diagnostics_versions_{suffix}"] = ""
    versions["diagnostics_versions_python"] = platform.python_version()
    return versions


def _digest_file(digest: Any, path: Path) -> None:
    with path.open("rb") as handle:
        while chunk := handle.read(_CHUNK):
            digest.update(chunk)


def mask_sha256(source: Any, mask: Mask) -> str:
    """Return the SHA-256 hex digest of a mask's file, folder or (in memory) array and affine.

    Parameters
    ----------
    source
        What the mask was read from: a path digests the file (a folder: each
        file's relative name and content, in sorted order); anything else
        digests ``mask`` itself: dtype, shape and C-order bytes of its labels,
        then its affine as float64.
    mask : Mask
        The mask read from ``source``.
    """
    digest = hashlib.sha256()
    if isinstance(source, str | os.PathLike):
        path = Path(source)
        if path.is_dir():
            for member in sorted(p for p in path.rglob("*") if p.is_file()):
                digest.update(member.relative_to(path).as_posix().encode("utf-8") + b"\0")
                _digest_file(digest, member)
        else:
            _digest_file(digest, path)
        return digest.hexdigest()
    labels = np.ascontiguousarray(mask.labels)
    digest.update(f"{labels.dtype.str}{labels.shape}".encode("ascii"))
    digest.update(labels.tobytes())
    digest.update(np.ascontiguousarray(mask.affine, dtype=np.float64).tobytes())
    return digest.hexdigest()


def _canonical(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), default=repr)


def config_sha256(config: Mapping[str, Any]) -> str:
    """Return the SHA-256 hex digest of a configuration's canonical JSON (all keys, sorted)."""
    return hashlib.sha256(_canonical(dict(config)).encode("utf-8")).hexdigest()


def mask_diagnostics(source: Any, mask: Mask, config: Mapping[str, Any]) -> dict[str, Any]:
    """Return the diagnostics cells shared by every lesion of one mask (versions, digests, grid)."""
    cells: dict[str, Any] = dict(_versions())
    cells["diagnostics_config_sha256"] = config_sha256(config)
    cells["diagnostics_surface_options"] = _canonical(list(config["surfaces"]))
    cells["diagnostics_mask_sha256"] = mask_sha256(source, mask)
    for axis, size in zip(_AXES, mask.shape, strict=True):
        cells[f"diagnostics_mask_size_{axis}"] = int(size)
    return cells


def lesion_diagnostics(raw: Surface, mask: Mask) -> dict[str, Any]:
    """Return the diagnostics cells of one lesion: voxel count, index and world bounding box."""
    region = raw.region
    corners = np.array(
        np.meshgrid(*[[0, n - 1] for n in region.shape], indexing="ij"), dtype=np.float64
    ).reshape(3, -1)
    # The region may be a reoriented crop: go through the world to the mask's own indices.
    world = raw.region_affine[:3, :3] @ corners + raw.region_affine[:3, 3:4]
    index = np.linalg.solve(mask.affine[:3, :3], world - mask.affine[:3, 3:4])
    index = np.rint(index).astype(np.int64)
    cells: dict[str, Any] = {"diagnostics_lesion_voxels": int(np.count_nonzero(region))}
    for row, axis in enumerate(_AXES):
        cells[f"diagnostics_bbox_index_min_{axis}"] = int(index[row].min())
        cells[f"diagnostics_bbox_index_max_{axis}"] = int(index[row].max())
    for row, axis in enumerate(_WORLD):
        cells[f"diagnostics_bbox_world_min_{axis}"] = float(world[row].min())
        cells[f"diagnostics_bbox_world_max_{axis}"] = float(world[row].max())
    return cells


def utc_now() -> str:
    """Return the current UTC date and time as ISO 8601 text to the second (``...Z``)."""
    now = datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0)
    return now.isoformat().replace("+00:00", "Z")
