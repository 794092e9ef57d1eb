"""Surface accuracy benchmark: every surface mode × curvature method on analytic phantoms.

Prints markdown tables (the ones in ``docs/surfaces.md``):

1. accuracy — sphere r = 10 mm, ellipsoid 12×8×6 mm, torus R = 10, r = 4 mm at
   spacings 1×1×1, 0.5×0.5×1 and 0.48×0.48×2.75 mm, axis-aligned and oblique
   (30° about (1, 2, 3)): for every surface mode and curvature method the
   relative RMSE of H (RMSE / RMS of the true H), the area-weighted median of
   |H − H_true| / |H_true|, and the RMSE of G (1/mm²);
2. spicules — a 8 mm ball with one 1.5 mm wide, 8 mm long spicule: how far the
   surface reaches along the spicule and how curved its tip is;
3. conditioning — triangle-area spread and the "paper" vs "area"
   weighting, with and without relaxation / short-edge collapse.

Ground truth: ``phantoms.ground_truth`` (exact curvature at the nearest surface
point of every vertex). Run from the repository root::

    python benchmarks/bench_surface_accuracy.py            # everything (~10 s)
    python benchmarks/bench_surface_accuracy.py --quick    # sphere only
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lesioncurv import SURFACE_MODES, curvatures, surface_from_mask
from lesioncurv.surface.conditioning import area_spread, collapse_short_edges
from phantoms import (
    Ellipsoid,
    Shape,
    Sphere,
    Torus,
    ground_truth,
    render_mask,
    rotation_about,
    spiculated,
)

SPACINGS = {
    "1×1×1": (1.0, 1.0, 1.0),
    "0.5×0.5×1": (0.5, 0.5, 1.0),
    "0.48×0.48×2.75": (0.48, 0.48, 2.75),
}
ORIENTATIONS = {"axis": np.eye(3), "oblique": rotation_about((1.0, 2.0, 3.0), np.radians(30.0))}
H_METHODS = ("triangular", "laplace_beltrami", "concentrated", "barycentric")
G_METHODS = ("triangular", "vertex")
OFFSET = (0.31, 0.17, 0.43)  # sub-voxel offset of the shape centre, voxels


def shapes(quick: bool) -> dict[str, Shape]:
    found: dict[str, Shape] = {"sphere r10": Sphere(radius=10.0)}
    if not quick:
        found["ellipsoid 12×8×6"] = Ellipsoid(semi_axes=(12.0, 8.0, 6.0))
        found["torus 10/4"] = Torus(major_radius=10.0, minor_radius=4.0)
    return found


def _weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    good = np.isfinite(values)
    values, weights = values[good], weights[good]
    order = np.argsort(values)
    cumulative = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cumulative, 0.5 * cumulative[-1])])


def errors(vertices, faces, truth, *, weighting: str = "area") -> dict[str, float]:
    """Return the accuracy numbers of one mesh against its ground truth."""
    result = curvatures(vertices, faces, weighting=weighting, methods=[*H_METHODS, "vertex"])
    area = result["vertex_area"]
    h_true, g_true = truth["H"], truth["G"]
    out = {}
    for method in H_METHODS:
        h = result[f"H_{method}"]
        good = np.isfinite(h)
        out[f"H_{method}_rrmse"] = float(
            np.sqrt(np.mean((h[good] - h_true[good]) ** 2)) / np.sqrt(np.mean(h_true[good] ** 2))
        )
        out[f"H_{method}_median"] = _weighted_median(np.abs(h - h_true) / np.abs(h_true), area)
    for method in G_METHODS:
        g = result[f"G_{method}"]
        good = np.isfinite(g)
        out[f"G_{method}_rmse"] = float(np.sqrt(np.mean((g[good] - g_true[good]) ** 2)))
    return out


def accuracy_table(quick: bool) -> list[str]:
    header = (
        "| shape | spacing (mm) | grid | mode | "
        + " | ".join(f"H {m[:4]} rRMSE / med" for m in H_METHODS)
        + " | "
        + " | ".join(f"G {m[:4]} RMSE" for m in G_METHODS)
        + " |"
    )
    lines = [header, "|" + "---|" * (4 + len(H_METHODS) + len(G_METHODS))]
    for shape_name, shape in shapes(quick).items():
        for spacing_name, spacing in SPACINGS.items():
            for orientation_name, orientation in ORIENTATIONS.items():
                mask = render_mask(shape, spacing=spacing, orientation=orientation, offset=OFFSET)
                for mode in SURFACE_MODES:
                    (surface,) = surface_from_mask(mask, mode=mode)
                    truth = ground_truth(shape, surface.vertices)
                    e = errors(surface.vertices, surface.faces, truth)
                    cells = [
                        f"{100 * e[f'H_{m}_rrmse']:.1f}% / {100 * e[f'H_{m}_median']:.1f}%"
                        for m in H_METHODS
                    ] + [f"{e[f'G_{m}_rmse']:.2g}" for m in G_METHODS]
                    lines.append(
                        f"| {shape_name} | {spacing_name} | {orientation_name} | {mode} | "
                        + " | ".join(cells)
                        + " |"
                    )
                    print(lines[-1], flush=True)
    return lines


def spicule_table() -> list[str]:
    direction = np.array([[1.0, 0.3, 0.6]])
    shape = spiculated(
        (8.0, 8.0, 8.0),
        spicule_directions=direction,
        spicule_lengths=[8.0],
        spicule_widths=[1.5],
    )
    unit = direction[0] / np.linalg.norm(direction[0])
    true_reach = float(np.max(ground_truth(shape, 30.0 * unit[None, :])["foot_points"] @ unit))
    lines = [
        f"| spacing (mm) | mode | reach along spicule (true {true_reach:.1f} mm; body 8) | "
        "max H within 1.5 mm of the tip (1/mm) | body median H (true 0.125) |",
        "|---|---|---|---|---|",
    ]
    for spacing_name, spacing in SPACINGS.items():
        mask = render_mask(
            shape, spacing=spacing, orientation=ORIENTATIONS["oblique"], offset=OFFSET
        )
        for mode in SURFACE_MODES:
            (surface,) = surface_from_mask(mask, mode=mode)
            vertices = surface.vertices
            reach = vertices @ unit
            h = curvatures(vertices, surface.faces, methods=["triangular"], weighting="area")[
                "H_triangular"
            ]
            tip = np.linalg.norm(vertices - vertices[np.argmax(reach)], axis=1) < 1.5
            body = reach < 0
            lines.append(
                f"| {spacing_name} | {mode} | {reach.max():.1f} | {np.nanmax(h[tip]):.2f} | "
                f"{np.nanmedian(h[body]):.3f} |"
            )
            print(lines[-1], flush=True)
    return lines


def conditioning_table() -> list[str]:
    shape = Sphere(radius=10.0)
    lines = [
        "| spacing | mesh | faces | smallest / median area | share < 1% of median | "
        "H tri rRMSE paper / area | G tri RMSE paper / area |",
        "|---|---|---|---|---|---|---|",
    ]
    for spacing_name in ("1×1×1", "0.48×0.48×2.75"):
        spacing = SPACINGS[spacing_name]
        mask = render_mask(shape, spacing=spacing, offset=OFFSET)
        plain = surface_from_mask(mask, mode="sdf_gauss", options={"relax_iterations": 0})[0]
        relaxed = surface_from_mask(mask, mode="sdf_gauss")[0]
        collapsed = collapse_short_edges(plain.vertices, plain.faces, min_length=0.1 * min(spacing))
        raw = surface_from_mask(mask, mode="raw")[0]
        meshes = {
            "raw": (raw.vertices, raw.faces),
            "sdf_gauss, no relaxation": (plain.vertices, plain.faces),
            "sdf_gauss + collapse < 0.1·h": collapsed,
            "sdf_gauss (relaxed, default)": (relaxed.vertices, relaxed.faces),
        }
        for name, (vertices, faces) in meshes.items():
            spread = area_spread(vertices, faces)
            truth = ground_truth(shape, vertices)
            paper = errors(vertices, faces, truth, weighting="paper")
            area = errors(vertices, faces, truth, weighting="area")
            lines.append(
                f"| {spacing_name} | {name} | {len(faces)} | {spread['min_relative']:.1e} | "
                f"{100 * spread['fraction_below_1e-2']:.2f}% | "
                f"{100 * paper['H_triangular_rrmse']:.1f}% / "
                f"{100 * area['H_triangular_rrmse']:.1f}% | "
                f"{paper['G_triangular_rmse']:.2g} / {area['G_triangular_rmse']:.2g} |"
            )
            print(lines[-1], flush=True)
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="sphere only")
    parser.add_argument(
        "--tables", default="accuracy,spicules,conditioning", help="comma-separated subset"
    )
    args = parser.parse_args(argv)
    wanted = set(args.tables.split(","))
    start = time.time()
    sections = []
    if "accuracy" in wanted:
        sections.append(("Accuracy", accuracy_table(args.quick)))
    if "spicules" in wanted:
        sections.append(("Spicules", spicule_table()))
    if "conditioning" in wanted:
        sections.append(("Conditioning", conditioning_table()))
    print()
    for title, lines in sections:
        print(f"### {title}\n")
        print("\n".join(lines))
        print()
    print(f"({time.time() - start:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
