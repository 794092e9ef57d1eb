"""The ``lesioncurv phantom`` sub-commands: analytic phantoms written as NIfTI.

Thin glue between the command line and the top-level :mod:`phantoms` package,
which holds the shapes, the renderer and the cohort generator.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from lesioncurv.errors import ConfigError, output_error

__all__ = ["run_phantom_command"]


def _oblique_orientation() -> np.ndarray:
    from phantoms.shapes import rotation_about

    # A fixed tilt about a generic axis, so no index axis stays parallel to a world axis.
    return rotation_about((1.0, 2.0, 3.0), np.deg2rad(25.0))


def run_phantom_command(args: argparse.Namespace) -> list[Path]:
    """Return the paths written by one ``lesioncurv phantom KIND`` command."""
    from phantoms.bundled import write_bundled
    from phantoms.io import write_nifti
    from phantoms.render import render_mask
    from phantoms.shapes import Ellipsoid, Shape, Sphere, Torus

    if args.kind == "bundled":
        return write_bundled(args.output)
    if args.kind == "cohort":
        from phantoms.cohort import CLASSES, COHORT_VARIANTS, write_cohort

        classes = CLASSES if args.classes is None else tuple(args.classes)
        unknown = sorted(set(classes) - set(CLASSES))
        if unknown:
            raise ConfigError(f"unknown cohort classes {unknown}; choose from {list(CLASSES)}")
        variant = getattr(args, "variant", "default")
        if variant not in COHORT_VARIANTS:
            raise ConfigError(
                f"unknown cohort variant {variant!r}; choose from {list(COHORT_VARIANTS)}"
            )
        config = COHORT_VARIANTS[variant]
        written = write_cohort(
            args.output,
            n_per_class=args.n_per_class,
            seed=args.seed,
            classes=classes,
            config=config,
        )
        return [written]
    shape: Shape
    if args.kind == "sphere":
        shape = Sphere(radius=args.radius)
    elif args.kind == "ellipsoid":
        shape = Ellipsoid(semi_axes=tuple(args.semi_axes))
    else:
        shape = Torus(major_radius=args.major_radius, minor_radius=args.minor_radius)
    output = Path(args.output)
    if not output.name.lower().endswith((".nii", ".nii.gz")):
        raise ConfigError(
            f"{output}: phantoms are written as NIfTI; name the output .nii.gz or .nii "
            "(convert it afterwards if you need another format)"
        )
    orientation = _oblique_orientation() if args.oblique else None
    mask = render_mask(
        shape,
        spacing=args.spacing,
        orientation=orientation,
        source=f"<phantom {args.kind}>",
    )
    try:
        return [write_nifti(mask, output)]
    except OSError as error:
        raise output_error(output, "phantom", error) from error
