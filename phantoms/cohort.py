"""A synthetic lesion cohort for classification studies: smooth, lobulated and spiculated.

The classes differ in their *margins* only. Every lesion's body comes from one
shared distribution (size, elongation, broad lobes), and the non-spicule part
of every lesion is scaled to the drawn volume, so global shape (volume,
sphericity, elongation) separates the classes poorly, while curvature of the
margin should not:

- ``smooth``: the body alone;
- ``lobulated``: the body plus 5–10 small lobules (radius 0.18–0.3 R) blended
  with sub-millimetre fillets, so the margin has bumps and notches;
- ``spiculated``: the body plus 4–10 needle spicules (visible length 2.5–7 mm,
  base width 1–2.5 mm) on the body normals, which add a few % volume.

Each case is then posed at random (uniform rotation), rendered on a clinical
anisotropic grid (in-plane 0.45–0.8 mm, slices 2–5 mm, random sub-voxel
offset), with segmentation noise: the boundary moved along its normal by a
smooth random field (RMS 0.3–0.6 in-plane voxel, wavelengths 4–10 mm), the
largest connected component kept, and one slice added or removed at either
end of the lesion with probability 1/4 each. A synthetic image (tissue, lesion
contrast, blur, Gaussian noise) on the same grid accompanies every mask.

All draws come from ``numpy.random.default_rng([seed, 1 + class_index,
case_number])``, so a case depends only on the seed, its class and its number
(not on the other cases or on ``n_per_class``). With ``CohortConfig(paired=True)``
the body, pose and grid come from ``default_rng([seed, case_number])`` instead,
so case n of every class has the same body (matched design; cross-validate
grouped by case number then, or twins in other folds bias shape-only
classifiers below 0.5). Every distribution is a field of :class:`CohortConfig`.

:data:`COHORT_VARIANTS` names whole configurations: ``default`` (the above)
and ``independent``, drawn from other distributions throughout, so that a
descriptor chosen on one generator can be checked on another: fewer, longer
and thinner spicules (2–7, 3–10 mm, 0.8–1.8 mm wide), fewer and larger
lobules (3–7, radius 0.25–0.4 R), bodies 5–16 mm with at most two broad lobes,
LIDC-like grids (in-plane 0.55–0.95 mm, slices 1–3 mm), and another
segmentation-noise model, ``threshold``: the lesion's voxels are blurred
(Gaussian, 0.6–1.0 in-plane voxel, the same σ in mm across slices), Gaussian
noise of 5–15 % of the contrast is added and the result is thresholded at
40–60 % of the contrast (largest component, holes filled) — what a
threshold or region-growing segmentation of a blurred, noisy scan gives: thin
spicules thin out or break off, the boundary frays where the noise is.

Measured (seed 0, 40 smooth + 40 spiculated, IBSI-like shape features from the
masks — log volume, sphericity from the marching-cubes area, two PCA
elongations, area/volume — standardised logistic regression, 10×5-fold CV):
ROC AUC 0.71 ± 0.11 (sphericity alone 0.67, elongation 0.62, volume 0.55);
smooth vs lobulated 0.69 ± 0.11, mostly chance differences in volume at n = 40.
"""

from __future__ import annotations

import csv
import json
import os
from collections.abc import Iterator, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np
from scipy import ndimage

from lesioncurv.read.mask import Mask
from phantoms.io import write_nifti, write_volume
from phantoms.render import render_mask
from phantoms.shapes import (
    Ellipsoid,
    Jittered,
    Shape,
    SmoothUnion,
    Sphere,
    random_rotation,
    spicule_needles,
)

__all__ = [
    "CLASSES",
    "COHORT_VARIANTS",
    "NOISE_MODELS",
    "SAMPLINGS",
    "CohortCase",
    "CohortConfig",
    "cohort_cases",
    "draw_lesion",
    "generate_case",
    "write_cohort",
    "write_sampling_study",
]

CLASSES: tuple[str, ...] = ("smooth", "lobulated", "spiculated")
"""Lesion classes, in the order of their ``class_index``."""

NOISE_MODELS: tuple[str, ...] = ("jitter", "threshold")
"""Segmentation-noise models of :attr:`CohortConfig.noise_model`."""


@dataclass(frozen=True)
class CohortConfig:
    """Distributions of the cohort's parameters (ranges are uniform unless noted).

    Lengths are in mm; ``*_rel`` lengths are in units of the body's
    equivalent-sphere radius R (before the volume scaling, which is exact for
    the non-spicule part).
    """

    # Body, shared by every class.
    radius: tuple[float, float] = (6.0, 14.0)  # R = (3V/4π)^(1/3), log-uniform
    axis_ratio: tuple[float, float] = (0.5, 1.0)  # b/a and c/b, each
    broad_lobes: tuple[int, int] = (0, 4)  # count, inclusive
    broad_lobe_radius_rel: tuple[float, float] = (0.45, 0.7)
    broad_lobe_protrusion: tuple[float, float] = (0.2, 0.5)  # fraction of lobe radius
    body_blend_rel: tuple[float, float] = (0.1, 0.2)
    # Lobulated margin.
    lobules: tuple[int, int] = (5, 10)
    lobule_radius_rel: tuple[float, float] = (0.18, 0.3)
    lobule_protrusion: tuple[float, float] = (0.5, 0.8)
    lobule_blend_rel: tuple[float, float] = (0.03, 0.06)
    # Spiculated margin.
    spicules: tuple[int, int] = (4, 10)
    spicule_length: tuple[float, float] = (2.5, 7.0)
    spicule_width: tuple[float, float] = (1.0, 2.5)
    spicule_blend: tuple[float, float] = (0.3, 0.5)
    # Grid.
    in_plane_spacing: tuple[float, float] = (0.45, 0.8)
    slice_spacing: tuple[float, float] = (2.0, 5.0)
    # Segmentation noise.
    jitter_rms_voxels: tuple[float, float] = (0.3, 0.6)  # RMS shift / in-plane spacing
    jitter_wavelength: tuple[float, float] = (4.0, 10.0)
    jitter_waves: int = 12
    end_slice_probability: float = 0.25  # each of: remove / add, at each end
    # "jitter": the smooth boundary displacement above; "threshold": the mask is
    # the blurred, noisy voxel image thresholded (the jitter fields are unused).
    noise_model: str = "jitter"
    threshold_blur_voxels: tuple[float, float] = (0.6, 1.0)  # in-plane sigma
    threshold_noise: tuple[float, float] = (0.05, 0.15)  # noise SD / contrast
    threshold_level: tuple[float, float] = (0.4, 0.6)  # level / contrast
    # Synthetic image (arbitrary units, int16).
    background: tuple[float, float] = (30.0, 60.0)
    contrast: tuple[float, float] = (40.0, 100.0)
    image_noise: tuple[float, float] = (5.0, 15.0)
    image_blur_voxels: float = 0.6  # Gaussian sigma in-plane, in voxels
    # Matched bodies: case n of every class shares body, pose and grid
    # (see the module notes before using it with cross-validation).
    paired: bool = False


#: Named cohort configurations (``lesioncurv phantom cohort --variant NAME``).
COHORT_VARIANTS: dict[str, CohortConfig] = {
    "default": CohortConfig(),
    "independent": CohortConfig(
        radius=(5.0, 16.0),
        axis_ratio=(0.6, 1.0),
        broad_lobes=(0, 2),
        broad_lobe_radius_rel=(0.5, 0.8),
        broad_lobe_protrusion=(0.15, 0.4),
        body_blend_rel=(0.15, 0.3),
        lobules=(3, 7),
        lobule_radius_rel=(0.25, 0.4),
        lobule_protrusion=(0.35, 0.65),
        lobule_blend_rel=(0.05, 0.1),
        spicules=(2, 7),
        spicule_length=(3.0, 10.0),
        spicule_width=(0.8, 1.8),
        spicule_blend=(0.2, 0.4),
        in_plane_spacing=(0.55, 0.95),
        slice_spacing=(1.0, 3.0),
        end_slice_probability=0.1,
        noise_model="threshold",
    ),
}


@dataclass(frozen=True, eq=False)
class CohortCase:
    """One generated case: its mask, synthetic image and the parameters drawn."""

    case_id: str
    case_class: str
    mask: Mask
    image: np.ndarray
    shape: Shape
    params: dict[str, float | int | str]
    arrays: dict[str, list[list[float]]] = field(default_factory=dict)


def _log_uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(np.exp(rng.uniform(np.log(bounds[0]), np.log(bounds[1]))))


def _uniform(rng: np.random.Generator, bounds: tuple[float, float], size: int | None = None):
    return rng.uniform(bounds[0], bounds[1], size=size)


def _integers(rng: np.random.Generator, bounds: tuple[int, int]) -> int:
    return int(rng.integers(bounds[0], bounds[1] + 1))


def _directions(rng: np.random.Generator, n: int) -> np.ndarray:
    vectors = rng.normal(size=(n, 3))
    return vectors / np.linalg.norm(vectors, axis=1, keepdims=True)


def _surface_points(axes: np.ndarray, directions: np.ndarray) -> np.ndarray:
    return directions / np.sqrt(np.sum((directions / axes) ** 2, axis=1))[:, None]


class _Lobes(NamedTuple):
    """Spherical lobes on a body's surface: unit directions, radii (units of R) and how far
    each protrudes (a fraction of its radius)."""

    directions: np.ndarray
    radii: np.ndarray
    protrusion: np.ndarray

    @classmethod
    def draw(
        cls,
        rng: np.random.Generator,
        n: int,
        radius_rel: tuple[float, float],
        protrusion: tuple[float, float],
    ) -> _Lobes:
        """Return ``n`` lobes drawn from ``rng`` (directions, then radii, then protrusions)."""
        directions = _directions(rng, n)
        radii = _uniform(rng, radius_rel, n)
        return cls(directions, radii, _uniform(rng, protrusion, n))

    def shapes(self, axes: np.ndarray, scale: float) -> list[Shape]:
        """Return the lobes as spheres on the ellipsoid of semi-axes ``axes`` (mm), with
        ``scale`` mm per unit of R."""
        radii = self.radii * scale
        surface = _surface_points(axes, self.directions)
        normals = surface / axes**2
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        centres = surface + normals * ((self.protrusion - 1.0) * radii)[:, None]
        return [Sphere(float(r), centre=c) for r, c in zip(radii, centres, strict=True)]


def _volume(shape: Shape, cells_per_radius: float = 14.0, radius: float = 1.0) -> float:
    """Return the volume of ``shape`` by counting grid points inside (mm³)."""
    low, high = shape.bounds()
    step = radius / cells_per_radius
    axes = [np.arange(low[a] + 0.5 * step, high[a], step) for a in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return float(shape.inside(grid).sum()) * step**3


@dataclass(frozen=True, eq=False)
class _Body:
    """A lesion's drawn body (shared by every class) in units of its radius R, and its pose."""

    radius: float  # R in mm
    ratio_ba: float
    ratio_cb: float
    axes: np.ndarray  # semi-axes of the unit-volume-sphere equivalent ellipsoid
    broad_lobes: _Lobes
    blend: float
    rotation: np.ndarray

    @classmethod
    def draw(cls, rng: np.random.Generator, cfg: CohortConfig) -> _Body:
        """Return a body drawn from ``rng`` (the draws' order is the cohort's contract)."""
        radius = _log_uniform(rng, cfg.radius)
        ratio_ba, ratio_cb = (float(v) for v in _uniform(rng, cfg.axis_ratio, 2))
        axes = np.array([1.0, ratio_ba, ratio_ba * ratio_cb])
        axes /= np.cbrt(np.prod(axes))  # unit-volume-sphere equivalent ellipsoid
        n_broad = _integers(rng, cfg.broad_lobes)
        lobes = _Lobes.draw(rng, n_broad, cfg.broad_lobe_radius_rel, cfg.broad_lobe_protrusion)
        blend = float(_uniform(rng, cfg.body_blend_rel))
        return cls(radius, ratio_ba, ratio_cb, axes, lobes, blend, random_rotation(rng))

    def shape(self, scale: float) -> SmoothUnion:
        """Return the body (ellipsoid + broad lobes) at ``scale`` mm per unit of R."""
        axes = self.axes * scale
        parts: list[Shape] = [Ellipsoid((float(axes[0]), float(axes[1]), float(axes[2])))]
        if self.broad_lobes.radii.size:
            parts += self.broad_lobes.shapes(axes, scale)
        return SmoothUnion(parts=tuple(parts), blend=self.blend * scale)


@dataclass(frozen=True, eq=False)
class _Margin:
    """A lesion's drawn margin: lobules (units of R) and spicules (mm); none for ``smooth``."""

    lobules: _Lobes
    lobule_blend: float  # units of R
    spicule_directions: np.ndarray
    spicule_lengths: np.ndarray
    spicule_widths: np.ndarray
    spicule_blend: float  # mm

    @classmethod
    def draw(cls, case_class: str, rng: np.random.Generator, cfg: CohortConfig) -> _Margin:
        """Return the margin of ``case_class`` drawn from ``rng`` (in the cohort's order)."""
        n_lobules = _integers(rng, cfg.lobules) if case_class == "lobulated" else 0
        lobules = _Lobes.draw(rng, n_lobules, cfg.lobule_radius_rel, cfg.lobule_protrusion)
        lobule_blend = float(_uniform(rng, cfg.lobule_blend_rel)) if n_lobules else 0.0
        n_spicules = _integers(rng, cfg.spicules) if case_class == "spiculated" else 0
        directions = _directions(rng, n_spicules)
        lengths = _uniform(rng, cfg.spicule_length, n_spicules)
        widths = _uniform(rng, cfg.spicule_width, n_spicules)
        blend = float(_uniform(rng, cfg.spicule_blend)) if n_spicules else 0.0
        return cls(lobules, lobule_blend, directions, lengths, widths, blend)

    @property
    def n_spicules(self) -> int:
        return int(self.spicule_lengths.size)


def _body_and_lobules(body: _Body, margin: _Margin, scale: float) -> SmoothUnion:
    """Return the non-spicule part: the body, with lobules blended on when present."""
    core = body.shape(scale)
    if not margin.lobules.radii.size:
        return core
    lobules = margin.lobules.shapes(body.axes * scale, scale)
    return SmoothUnion(parts=(core, *lobules), blend=margin.lobule_blend * scale)


def draw_lesion(
    case_class: str,
    rng: np.random.Generator,
    *,
    margin_rng: np.random.Generator | None = None,
    config: CohortConfig | None = None,
) -> tuple[SmoothUnion, dict[str, float | int | str], dict[str, list[list[float]]]]:
    """Return an analytic lesion of ``case_class`` at the origin, its scalar and array parameters.

    The body (ellipsoid + broad lobes, and the lobules of a lobulated lesion)
    is built in units of R, its volume measured and the whole non-spicule part
    scaled so its volume is exactly 4/3·π·R³ (R drawn log-uniform); spicules
    are then added in absolute mm. The lesion is posed with a uniform random
    rotation about the origin. The body and the rotation are drawn from
    ``rng``, the margin (lobules, spicules) from ``margin_rng`` (default:
    ``rng``, after the body), so the body distribution is the same for every
    class.
    """
    cfg = config or CohortConfig()
    _check_classes([case_class])
    body = _Body.draw(rng, cfg)
    margin = _Margin.draw(case_class, rng if margin_rng is None else margin_rng, cfg)
    unit = _body_and_lobules(body, margin, 1.0)
    scale = body.radius * np.cbrt((4.0 / 3.0 * np.pi) / _volume(unit))
    core = _body_and_lobules(body, margin, scale)
    if margin.n_spicules:
        needles = spicule_needles(
            body.axes * scale, margin.spicule_directions, margin.spicule_lengths,
            margin.spicule_widths,
        )  # fmt: skip
        lesion = SmoothUnion(
            parts=(core, *needles), blend=margin.spicule_blend, rotation=body.rotation
        )
    else:
        lesion = SmoothUnion(parts=core.parts, blend=core.blend, rotation=body.rotation)
    return lesion, _scalar_parameters(body, margin, scale), _array_parameters(body, margin, scale)


def _scalar_parameters(body: _Body, margin: _Margin, scale: float) -> dict[str, float | int | str]:
    """Return a lesion's drawn parameters as the scalar columns of ``cases.csv``."""
    quaternion = _quaternion(body.rotation)
    n_spicules = margin.n_spicules
    return {
        "radius_mm": body.radius,
        "semi_axis_a_mm": float(body.axes[0] * scale),
        "semi_axis_b_mm": float(body.axes[1] * scale),
        "semi_axis_c_mm": float(body.axes[2] * scale),
        "axis_ratio_ba": body.ratio_ba,
        "axis_ratio_cb": body.ratio_cb,
        "n_broad_lobes": int(body.broad_lobes.radii.size),
        "n_lobules": int(margin.lobules.radii.size),
        "n_spicules": n_spicules,
        "spicule_length_mean_mm": float(margin.spicule_lengths.mean()) if n_spicules else 0.0,
        "spicule_width_mean_mm": float(margin.spicule_widths.mean()) if n_spicules else 0.0,
        "body_blend_mm": body.blend * scale,
        "lobule_blend_mm": margin.lobule_blend * scale,
        "spicule_blend_mm": margin.spicule_blend,
        "rotation_w": quaternion[0],
        "rotation_x": quaternion[1],
        "rotation_y": quaternion[2],
        "rotation_z": quaternion[3],
    }


def _array_parameters(body: _Body, margin: _Margin, scale: float) -> dict[str, list[list[float]]]:
    """Return the arrays that rebuild a lesion's shape (directions, radii, rotation), in mm."""
    return {
        "rotation": body.rotation.tolist(),
        "semi_axes_mm": [list(map(float, body.axes * scale))],
        "broad_lobe_directions": body.broad_lobes.directions.tolist(),
        "broad_lobe_radii_mm": [list(map(float, body.broad_lobes.radii * scale))],
        "lobule_directions": margin.lobules.directions.tolist(),
        "lobule_radii_mm": [list(map(float, margin.lobules.radii * scale))],
        "spicule_directions": margin.spicule_directions.tolist(),
        "spicule_lengths_mm": [list(map(float, margin.spicule_lengths))],
        "spicule_widths_mm": [list(map(float, margin.spicule_widths))],
    }


def _check_classes(classes: Sequence[str]) -> None:
    """Raise ValueError naming the first of ``classes`` that is not in :data:`CLASSES`."""
    unknown = [c for c in classes if c not in CLASSES]
    if unknown:
        raise ValueError(f"unknown lesion class {unknown[0]!r}; choose from {CLASSES}")


def _quaternion(rotation: np.ndarray) -> list[float]:
    """Return the unit quaternion (w, x, y, z), w >= 0, of a rotation matrix."""
    m = rotation
    w = np.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = np.copysign(np.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2, m[2, 1] - m[1, 2])
    y = np.copysign(np.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2, m[0, 2] - m[2, 0])
    z = np.copysign(np.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2, m[1, 0] - m[0, 1])
    return [float(w), float(x), float(y), float(z)]


def _largest_component(inside: np.ndarray) -> np.ndarray:
    labelled, count = ndimage.label(inside, structure=np.ones((3, 3, 3), dtype=bool))
    if count <= 1:
        return inside
    sizes = np.bincount(labelled.ravel())[1:]
    return labelled == (int(np.argmax(sizes)) + 1)


def _change_end_slices(
    inside: np.ndarray, changes: tuple[int, int]
) -> tuple[np.ndarray, tuple[int, int]]:
    """Return the mask with a slice removed (-1) or added (+1) at the low/high k end."""
    result = inside.copy()
    applied = [0, 0]
    for end, change in enumerate(changes):
        occupied = np.flatnonzero(result.any(axis=(0, 1)))
        # Never remove from lesions of under 5 slices: one slice would be a
        # fifth of them or more.
        if change == 0 or (change < 0 and occupied.size < 5) or occupied.size < 2:
            continue
        k = int(occupied[0] if end == 0 else occupied[-1])
        if change < 0:
            result[:, :, k] = False
        else:
            target = k - 1 if end == 0 else k + 1
            if not 0 <= target < result.shape[2]:
                continue
            # A contour copied onto the next slice, drawn slightly smaller.
            eroded = ndimage.binary_erosion(result[:, :, k])
            result[:, :, target] = eroded if eroded.any() else result[:, :, k]
        applied[end] = change
    return result, (applied[0], applied[1])


def _synthetic_image(
    inside: np.ndarray, spacing: np.ndarray, rng: np.random.Generator, cfg: CohortConfig
) -> tuple[np.ndarray, dict[str, float]]:
    background = float(_uniform(rng, cfg.background))
    contrast = float(_uniform(rng, cfg.contrast))
    noise = float(_uniform(rng, cfg.image_noise))
    sigma_mm = cfg.image_blur_voxels * spacing[0]
    blurred = ndimage.gaussian_filter(inside.astype(np.float64), sigma=sigma_mm / spacing)
    values = background + contrast * blurred + rng.normal(0.0, noise, size=inside.shape)
    image = np.clip(np.rint(values), -32768, 32767).astype(np.int16)
    return image, {
        "image_background": background,
        "image_contrast": contrast,
        "image_noise_sd": noise,
    }


def generate_case(
    case_class: str,
    number: int,
    *,
    seed: int = 0,
    config: CohortConfig | None = None,
) -> CohortCase:
    """Return case ``number`` of ``case_class`` for ``seed``: mask, image, shape, parameters.

    Parameters
    ----------
    case_class : {"smooth", "lobulated", "spiculated"}
        Lesion class.
    number : int
        Case number within its class (0, 1, ...).
    seed : int
        Cohort seed; the case's random stream is ``default_rng([seed,
        class_index, number])``.
    config : CohortConfig, optional
        Parameter distributions (default :class:`CohortConfig()`).

    Returns
    -------
    CohortCase
        ``mask`` (label 1, LPS affine, cropped grid), ``image`` (int16, same
        grid), ``shape`` (the noise-free analytic lesion, world mm: ground
        truth for curvature), ``params`` (scalars, as in ``cases.csv``) and
        ``arrays`` (directions, radii, rotation: everything needed to rebuild
        the shape).
    """
    cfg = config or CohortConfig()
    _check_classes([case_class])
    rng = np.random.default_rng([int(seed), 1 + CLASSES.index(case_class), int(number)])
    shared = np.random.default_rng([int(seed), int(number)]) if cfg.paired else rng
    lesion, params, arrays = draw_lesion(case_class, shared, margin_rng=rng, config=cfg)
    case_id = f"{case_class}_{int(number):03d}"
    mask, image, acquisition = _segmented_case(lesion, case_id, rng, shared, cfg)
    params.update(acquisition)
    return CohortCase(
        case_id=case_id,
        case_class=case_class,
        mask=mask,
        image=image,
        shape=lesion,
        params=params,
        arrays=arrays,
    )


def _segmentation(
    lesion: Shape,
    spacing: np.ndarray,
    offset: np.ndarray,
    rng: np.random.Generator,
    cfg: CohortConfig,
) -> tuple[Mask, np.ndarray, dict[str, float]]:
    """Return the rendered grid, the segmented voxels and the noise's drawn parameters.

    ``jitter``: the lesion's boundary moved by a smooth random field, rendered,
    largest component kept (the draws of the first cohorts, in their order).
    ``threshold``: the noise-free lesion rendered, blurred, noise added,
    thresholded, largest component kept and its holes filled.
    """
    if cfg.noise_model not in NOISE_MODELS:
        raise ValueError(f"unknown noise_model {cfg.noise_model!r}; choose from {NOISE_MODELS}")
    if cfg.noise_model == "jitter":
        jitter_rms = float(_uniform(rng, cfg.jitter_rms_voxels)) * float(spacing[0])
        jittered = Jittered.random(
            lesion,
            amplitude=jitter_rms,
            wavelength=cfg.jitter_wavelength,
            n_waves=cfg.jitter_waves,
            rng=rng,
        )
        rendered = render_mask(jittered, spacing=spacing, offset=offset, margin=3)
        return rendered, _largest_component(rendered.labels > 0), {"jitter_rms_mm": jitter_rms}
    blur = float(_uniform(rng, cfg.threshold_blur_voxels))
    noise = float(_uniform(rng, cfg.threshold_noise))
    level = float(_uniform(rng, cfg.threshold_level))
    rendered = render_mask(lesion, spacing=spacing, offset=offset, margin=4)
    # the same blur in mm along every axis, as a scanner's point spread
    sigma = blur * float(spacing[0]) / spacing
    image = ndimage.gaussian_filter(rendered.labels.astype(np.float64), sigma=sigma)
    image += rng.normal(0.0, noise, size=image.shape)
    inside = ndimage.binary_fill_holes(_largest_component(image > level))
    drawn = {"threshold_blur_mm": blur * float(spacing[0]), "threshold_noise": noise}
    return rendered, inside, {**drawn, "threshold_level": level}


def _segmented_case(
    lesion: Shape,
    case_id: str,
    rng: np.random.Generator,
    shared: np.random.Generator,
    cfg: CohortConfig,
) -> tuple[Mask, np.ndarray, dict[str, float | int | str]]:
    """Return a lesion's mask as a segmentation gives it, its synthetic image and the
    acquisition's drawn parameters.

    The grid (spacing, offset) comes from ``shared``; the segmentation noise (jittered
    margin, largest component kept, end slices changed) and the image from ``rng``.
    """
    in_plane = round(float(_uniform(shared, cfg.in_plane_spacing)), 4)
    slice_thickness = round(float(_uniform(shared, cfg.slice_spacing)), 3)
    spacing = np.array([in_plane, in_plane, slice_thickness])
    offset = _uniform(shared, (0.0, 1.0), 3)
    rendered, inside, noise = _segmentation(lesion, spacing, offset, rng, cfg)
    p = cfg.end_slice_probability
    changes = rng.choice([-1, 0, 1], size=2, p=[p, 1 - 2 * p, p])
    inside, applied = _change_end_slices(inside, (int(changes[0]), int(changes[1])))
    image, image_params = _synthetic_image(inside, spacing, rng, cfg)
    mask = Mask(
        labels=inside.astype(np.uint8), affine=rendered.affine, source=f"<cohort {case_id}>"
    )
    return (
        mask,
        image,
        {
            **_grid_columns(spacing, offset),
            **noise,
            "end_slice_low": applied[0],
            "end_slice_high": applied[1],
            "voxels": int(inside.sum()),
            "mask_volume_mm3": float(inside.sum() * rendered.voxel_volume),
            **image_params,
        },
    )


def cohort_cases(
    *,
    n_per_class: int,
    classes: Sequence[str] = CLASSES,
    seed: int = 0,
    config: CohortConfig | None = None,
) -> Iterator[CohortCase]:
    """Return an iterator over the cohort's cases, class by class (see :func:`generate_case`)."""
    _check_classes(classes)
    return (
        generate_case(case_class, number, seed=seed, config=config)
        for case_class in classes
        for number in range(int(n_per_class))
    )


def write_cohort(
    out_dir: str | os.PathLike[str],
    *,
    n_per_class: int = 20,
    classes: Sequence[str] = CLASSES,
    seed: int = 0,
    config: CohortConfig | None = None,
    images: bool = True,
) -> Path:
    """Return the path of ``cases.csv`` after writing a cohort of masks and images to ``out_dir``.

    Parameters
    ----------
    out_dir : str or PathLike
        Output folder (created). Writes ``masks/<case_id>_mask.nii.gz``,
        ``images/<case_id>_image.nii.gz``, ``params/<case_id>.json`` (every
        drawn parameter, arrays included), ``cohort.json`` (seed, classes,
        configuration) and ``cases.csv``.
    n_per_class : int
        Cases per class.
    classes : sequence of str
        Subset of :data:`CLASSES`, e.g. ``("smooth", "spiculated")``.
    seed : int
        Cohort seed; the same seed writes the same files.
    config : CohortConfig, optional
        Parameter distributions.
    images : bool
        Also write the synthetic images (else the ``Image`` column is empty).

    Returns
    -------
    Path
        ``cases.csv``: PyRadiomics-style columns ``Image``, ``Mask`` (paths
        relative to the CSV's folder), ``Label`` (1), then ``class``,
        ``class_index`` (position in ``classes``), ``case_id`` and the drawn
        parameters (see :func:`generate_case`).
    """
    cfg = config or CohortConfig()
    folder = Path(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, object]] = []
    for case in cohort_cases(n_per_class=n_per_class, classes=classes, seed=seed, config=cfg):
        files = _write_case_files(folder, case.case_id, case.mask, case.image if images else None)
        _write_json(
            folder / "params" / f"{case.case_id}.json",
            {"case_id": case.case_id, "class": case.case_class, **case.params, **case.arrays},
        )
        rows.append(
            {
                **files,
                "class": case.case_class,
                "class_index": list(classes).index(case.case_class),
                "case_id": case.case_id,
                **case.params,
            }
        )
    _write_json(
        folder / "cohort.json",
        {
            "seed": int(seed),
            "n_per_class": int(n_per_class),
            "classes": list(classes),
            "config": asdict(cfg),
        },
    )
    return _write_rows(folder / "cases.csv", rows)


def _grid_columns(spacing: Sequence[float] | np.ndarray, offset: np.ndarray) -> dict[str, float]:
    """Return the ``cases.csv`` columns of a case's voxel spacing (mm) and sub-voxel offset."""
    return {
        "spacing_x_mm": float(spacing[0]),
        "spacing_y_mm": float(spacing[1]),
        "spacing_z_mm": float(spacing[2]),
        "offset_i": float(offset[0]),
        "offset_j": float(offset[1]),
        "offset_k": float(offset[2]),
    }


def _write_case_files(
    folder: Path, case_id: str, mask: Mask, image: np.ndarray | None
) -> dict[str, object]:
    """Write a case's mask (and image, unless None) under ``folder``; return the
    ``Image``, ``Mask`` and ``Label`` cells of its ``cases.csv`` row (paths relative)."""
    mask_rel = Path("masks") / f"{case_id}_mask.nii.gz"
    write_nifti(mask, folder / mask_rel)
    image_rel = ""
    if image is not None:
        image_rel = str(Path("images") / f"{case_id}_image.nii.gz")
        write_volume(image, mask.affine, folder / image_rel)
    return {"Image": image_rel, "Mask": str(mask_rel), "Label": 1}


def _write_json(path: Path, data: dict[str, object]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=1) + "\n")


SAMPLINGS: tuple[tuple[float, float, float], ...] = (
    (1.0, 1.0, 1.0),
    (0.5, 0.5, 3.0),
    (0.8, 0.8, 5.0),
)
"""Default voxel spacings (mm) of :func:`write_sampling_study` (issue 6, item 4)."""


def _write_rows(path: Path, rows: list[dict[str, object]]) -> Path:
    with path.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]) if rows else ["Image", "Mask"])
        writer.writeheader()
        writer.writerows(rows)
    return path


def write_sampling_study(
    out_dir: str | os.PathLike[str],
    *,
    n_per_class: int = 4,
    classes: Sequence[str] = CLASSES,
    seed: int = 0,
    spacings: Sequence[Sequence[float]] = SAMPLINGS,
    n_orientations: int = 3,
    config: CohortConfig | None = None,
    images: bool = True,
) -> Path:
    """Return the path of ``cases.csv`` after writing each lesion at several samplings and poses.

    For reproducibility studies (intraclass correlation of descriptors across
    samplings): lesion n of each class is the noise-free analytic lesion of
    cohort case n (same seed and config give the same body and margin as
    :func:`generate_case`), rendered at every spacing in ``spacings`` and
    ``n_orientations`` poses (orientation 0: as drawn; others: an extra
    uniform random rotation), each with its own random sub-voxel offset. No
    segmentation noise, so differences come from sampling alone.

    Returns
    -------
    Path
        ``cases.csv`` with ``Image``, ``Mask``, ``Label``, ``class``,
        ``class_index``, ``case_id`` (``<lesion_id>_s<i>_o<j>``), ``lesion_id``,
        ``sampling_index``, ``orientation_index``, ``spacing_{x,y,z}_mm``,
        ``offset_{i,j,k}`` and the lesion's drawn parameters.
    """
    cfg = config or CohortConfig()
    _check_classes(classes)
    folder = Path(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, object]] = []
    for case_class in classes:
        for number in range(int(n_per_class)):
            rows += _write_sampled_lesion(
                folder,
                case_class,
                number,
                seed=seed,
                spacings=spacings,
                n_orientations=n_orientations,
                config=cfg,
                images=images,
                class_index=list(classes).index(case_class),
            )
    return _write_rows(folder / "cases.csv", rows)


def _write_sampled_lesion(
    folder: Path,
    case_class: str,
    number: int,
    *,
    seed: int,
    spacings: Sequence[Sequence[float]],
    n_orientations: int,
    config: CohortConfig,
    images: bool,
    class_index: int,
) -> list[dict[str, object]]:
    """Write lesion ``number`` of ``case_class`` at every pose and spacing of
    :func:`write_sampling_study`; return its ``cases.csv`` rows (``class_index``: the
    class's position in the study's classes)."""
    rng = np.random.default_rng([int(seed), 1 + CLASSES.index(case_class), int(number)])
    shared = np.random.default_rng([int(seed), int(number)]) if config.paired else rng
    lesion, params, _ = draw_lesion(case_class, shared, margin_rng=rng, config=config)
    # poses, offsets and images draw from a stream of their own, after the lesion's
    poses = np.random.default_rng([int(seed), 1 + CLASSES.index(case_class), int(number), 1])
    lesion_id = f"{case_class}_{int(number):03d}"
    rows: list[dict[str, object]] = []
    for o in range(int(n_orientations)):
        turn = np.eye(3) if o == 0 else random_rotation(poses)
        posed = replace(lesion, rotation=turn @ lesion.rotation)
        for si, spacing in enumerate(spacings):
            offset = poses.uniform(0.0, 1.0, 3)
            case_id = f"{lesion_id}_s{si}_o{o}"
            source = f"<sampling {case_id}>"
            mask = render_mask(posed, spacing=spacing, offset=offset, source=source)
            image = None
            if images:
                voxels = np.asarray(spacing, float)
                image, _ = _synthetic_image(mask.labels > 0, voxels, poses, config)
            rows.append(
                {
                    **_write_case_files(folder, case_id, mask, image),
                    "class": case_class,
                    "class_index": class_index,
                    "case_id": case_id,
                    "lesion_id": lesion_id,
                    "sampling_index": si,
                    "orientation_index": o,
                    **_grid_columns(spacing, offset),
                    **params,
                }
            )
    return rows
