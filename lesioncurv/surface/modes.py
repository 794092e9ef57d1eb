"""Surface modes: how a binary lesion becomes a triangle mesh.

Every mode returns a closed, outward-oriented 2-manifold in the index frame of
the lesion's cropped region; :func:`lesioncurv.surface.surface_from_mask` maps
it to world coordinates. Parameters are physical (mm), never tuned to a case.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from lesioncurv.surface.marching import binary_surface

__all__ = ["DEFAULT_SURFACE_MODE", "SURFACE_MODES", "SurfaceMode", "run_mode"]

MeshResult = tuple[np.ndarray, np.ndarray, dict[str, object]]


@dataclass(frozen=True)
class SurfaceMode:
    """A named way of meshing a lesion, with its default parameters (physical units)."""

    name: str
    summary: str
    build: Callable[..., MeshResult]
    defaults: Mapping[str, float] = field(default_factory=dict)


def _raw(region: np.ndarray, spacing: np.ndarray, *, connectivity: int, **_: float) -> MeshResult:
    """Return the level-0.5 marching-cubes mesh of the padded binary region."""
    padded = np.pad(region, 1)
    vertices, faces = binary_surface(padded, join_edge_neighbours=connectivity >= 2)
    return vertices - 1.0, faces, {}


SURFACE_MODES: dict[str, SurfaceMode] = {
    "raw": SurfaceMode(
        name="raw",
        summary="marching cubes at 0.5 of the binary mask (the paper's setting)",
        build=_raw,
    ),
}

DEFAULT_SURFACE_MODE = "raw"


def run_mode(
    mode: str,
    region: np.ndarray,
    region_affine: np.ndarray,
    *,
    connectivity: int,
    options: Mapping[str, float] | None = None,
) -> MeshResult:
    """Return ``(vertices, faces, info)`` of a lesion meshed with ``mode`` (indices of ``region``).

    Raises
    ------
    ValueError
        Unknown mode or option names.
    """
    spec = SURFACE_MODES[mode]
    parameters = dict(spec.defaults)
    unknown = set(options or {}) - set(parameters)
    if unknown:
        raise ValueError(
            f"surface mode {mode!r} has no option(s) {sorted(unknown)}; "
            f"it takes {sorted(parameters) or 'none'}"
        )
    parameters.update(options or {})
    spacing = np.linalg.norm(region_affine[:3, :3], axis=0)
    vertices, faces, info = spec.build(region, spacing, connectivity=connectivity, **parameters)
    return vertices, faces, {"mode_options": parameters, **info}
