"""The small phantoms committed in ``phantoms/data/``: their analytic shapes and grids.

Every bundled file is regenerated bit-for-bit (same labels, same affine) by
``python -m phantoms.make_bundled``. All parameters are literal numbers (no
random draws), so the files do not depend on a random generator's stream.
:func:`bundled_shape` returns the analytic shape behind a file, for
ground-truth curvature of meshes extracted from it.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lesioncurv.read.mask import Mask
from phantoms.io import write_nifti
from phantoms.render import render_mask
from phantoms.shapes import (
    Ellipsoid,
    Shape,
    Sphere,
    Torus,
    lobulated,
    rotation_about,
    spiculated,
)

__all__ = [
    "DATA_DIR",
    "BundledPhantom",
    "bundled_names",
    "bundled_path",
    "bundled_phantom",
    "bundled_shape",
    "render_bundled",
    "write_bundled",
]

DATA_DIR = Path(__file__).resolve().parent / "data"
"""Folder of the committed phantom files."""


def fibonacci_directions(n: int) -> np.ndarray:
    """Return n unit vectors spread evenly over the sphere (golden-angle spiral), (n, 3)."""
    index = np.arange(n) + 0.5
    polar = np.arccos(1.0 - 2.0 * index / n)
    azimuth = np.pi * (1.0 + np.sqrt(5.0)) * index
    return np.column_stack(
        [np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)]
    )


@dataclass(frozen=True, eq=False)
class BundledPhantom:
    """A committed phantom: shapes, labels and the grid they are rendered on."""

    name: str
    shapes: tuple[Shape, ...]
    spacing: tuple[float, float, float]
    description: str
    labels: tuple[int, ...] = (1,)
    orientation: np.ndarray | None = None
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    extra: dict[str, object] = field(default_factory=dict)

    @property
    def filename(self) -> str:
        """File name in ``phantoms/data/``."""
        return f"{self.name}.nii.gz"


def _lobulated_lesion() -> Shape:
    return lobulated(
        (11.0, 9.0, 7.5),
        lobe_directions=fibonacci_directions(7),
        lobe_radii=(5.0, 4.5, 4.0, 5.5, 4.0, 4.5, 5.0),
        lobe_protrusion=0.6,
        blend=0.8,
        rotation=rotation_about((0.3, -0.5, 1.0), 0.9),
    )


def _spiculated_lesion() -> Shape:
    directions = fibonacci_directions(10)
    return spiculated(
        (9.0, 8.0, 7.0),
        spicule_directions=directions,
        spicule_lengths=(6.0, 4.0, 7.5, 5.0, 8.0, 3.5, 6.5, 5.5, 7.0, 4.5),
        spicule_widths=(2.0, 1.5, 2.5, 1.2, 3.0, 2.0, 1.8, 2.2, 1.5, 2.8),
        lobe_directions=fibonacci_directions(3) @ rotation_about((1, 0, 0), 0.5).T,
        lobe_radii=(4.5, 4.0, 5.0),
        lobe_protrusion=0.4,
        blend=0.4,
        rotation=rotation_about((1.0, 1.0, 0.2), 0.6),
    )


def _catalogue() -> dict[str, BundledPhantom]:
    oblique = rotation_about((1.0, 1.0, 0.0), 0.4)
    reflected = rotation_about((0.0, 0.3, 1.0), 0.5) @ np.diag([1.0, -1.0, 1.0])
    entries = [
        BundledPhantom(
            "sphere_r10_aniso",
            (Sphere(10.0),),
            (0.48, 0.48, 2.75),
            "Sphere r = 10 mm centred at the world origin, axis-aligned MRI-like grid "
            "(the README's main job).",
            offset=(0.25, 0.4, 0.3),
        ),
        BundledPhantom(
            "sphere_r10_iso1",
            (Sphere(10.0),),
            (1.0, 1.0, 1.0),
            "Sphere r = 10 mm centred at the world origin, 1 mm isotropic.",
            offset=(0.3, 0.2, 0.1),
        ),
        BundledPhantom(
            "sphere_r10_reflected",
            (Sphere(10.0, centre=np.array([3.0, -2.0, 5.0])),),
            (0.8, 0.8, 1.5),
            "Sphere r = 10 mm at (3, -2, 5) mm on an oblique, left-handed (reflected) grid.",
            orientation=reflected,
            offset=(0.5, 0.1, 0.7),
        ),
        BundledPhantom(
            "ellipsoid_aniso",
            (Ellipsoid((12.0, 8.0, 6.0), rotation=rotation_about((1.0, 2.0, 3.0), 0.7)),),
            (0.6, 0.6, 3.0),
            "Ellipsoid, semi-axes 12 × 8 × 6 mm, rotated 0.7 rad about (1, 2, 3), "
            "clinical CT/MRI-like grid.",
            offset=(0.1, 0.6, 0.35),
        ),
        BundledPhantom(
            "torus_oblique",
            (Torus(10.0, 4.0, rotation=rotation_about((0.0, 1.0, 0.0), 0.5)),),
            (0.5, 0.5, 1.0),
            "Torus R = 10 mm, r = 4 mm, axis tilted 0.5 rad about y, on an oblique grid.",
            orientation=oblique,
            offset=(0.2, 0.3, 0.4),
        ),
        BundledPhantom(
            "lobulated_aniso",
            (_lobulated_lesion(),),
            (0.7, 0.7, 3.0),
            "Lobulated lesion: ellipsoid body 11 × 9 × 7.5 mm with 7 spherical lobes "
            "(radii 4–5.5 mm, protrusion 0.6 radius, blend 0.8 mm).",
            offset=(0.4, 0.2, 0.5),
        ),
        BundledPhantom(
            "spiculated_aniso",
            (_spiculated_lesion(),),
            (0.5, 0.5, 2.5),
            "Spiculated lesion: ellipsoid body 9 × 8 × 7 mm, 3 lobes, 10 needle spicules "
            "(visible length 3.5–8 mm, base width 1.2–3 mm, blend 0.4 mm).",
            offset=(0.3, 0.7, 0.2),
        ),
        BundledPhantom(
            "spiculated_iso05",
            (_spiculated_lesion(),),
            (0.5, 0.5, 0.5),
            "The same spiculated lesion at 0.5 mm isotropic (a fine reference sampling).",
            offset=(0.3, 0.7, 0.2),
        ),
        BundledPhantom(
            "two_lesions",
            (Sphere(6.0, centre=np.array([-12.0, 0.0, 0.0])), _spiculated_lesion()),
            (0.7, 0.7, 2.0),
            "Two labels: 1 = sphere r = 6 mm at (-12, 0, 0) mm, 2 = the spiculated lesion "
            "at the origin.",
            labels=(1, 2),
            offset=(0.5, 0.5, 0.5),
        ),
    ]
    return {entry.name: entry for entry in entries}


def bundled_names() -> list[str]:
    """Return the names of the bundled phantoms (file names without ``.nii.gz``)."""
    return list(_catalogue())


def bundled_phantom(name: str) -> BundledPhantom:
    """Return the description (shapes, grid) of the bundled phantom ``name``."""
    catalogue = _catalogue()
    if name not in catalogue:
        raise KeyError(f"no bundled phantom {name!r}; available: {', '.join(catalogue)}")
    return catalogue[name]


def bundled_shape(name: str, *, label: int = 1) -> Shape:
    """Return the analytic shape of label ``label`` in the bundled phantom ``name``."""
    entry = bundled_phantom(name)
    if label not in entry.labels:
        raise KeyError(f"bundled phantom {name!r} has labels {entry.labels}, not {label}")
    return entry.shapes[entry.labels.index(label)]


def bundled_path(name: str) -> Path:
    """Return the path of the committed file of the bundled phantom ``name``."""
    return DATA_DIR / bundled_phantom(name).filename


def render_bundled(name: str) -> Mask:
    """Return the mask of the bundled phantom ``name``, rendered afresh."""
    entry = bundled_phantom(name)
    return render_mask(
        list(entry.shapes),
        spacing=entry.spacing,
        orientation=entry.orientation,
        offset=entry.offset,
        label=list(entry.labels),
        source=f"<bundled phantom {name}>",
    )


def write_bundled(out_dir: str | os.PathLike[str] | None = None) -> list[Path]:
    """Return the paths written: every bundled phantom rendered and saved as NIfTI.

    ``out_dir`` defaults to ``phantoms/data/`` (regenerating the committed files).
    """
    folder = DATA_DIR if out_dir is None else Path(out_dir)
    return [write_nifti(render_bundled(name), folder / f"{name}.nii.gz") for name in _catalogue()]
