"""Figure of the anisotropic-phantom accuracy table (docs/surfaces.md) for docs/validation.md.

For each phantom (sphere r = 10 mm, ellipsoid 12×8×6 mm, torus 10/4 mm), spacing
(1×1×1, 0.5×0.5×1, 0.48×0.48×2.75 mm) and surface mode: the relative RMSE of
the triangular mean curvature against the analytic value, on the oblique grid,
with the default extraction settings (tip normals, area weighting). The numbers
are those of ``benchmarks/bench_surface_accuracy.py``, whose error function
this script reuses.

Run from the repository root::

    python benchmarks/plot_surface_accuracy.py --figure docs/figures/surface_accuracy.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_surface_accuracy import OFFSET, ORIENTATIONS, SPACINGS, errors, shapes

from lesioncurv import DEFAULT_SURFACE_MODE, SURFACE_MODES, surface_from_mask
from phantoms import ground_truth, render_mask


def relative_rmse_table() -> dict[str, dict[str, dict[str, float]]]:
    """Return ``{shape: {spacing: {mode: triangular-H relative RMSE}}}`` on the oblique grid."""
    table: dict[str, dict[str, dict[str, float]]] = {}
    for shape_name, shape in shapes(quick=False).items():
        table[shape_name] = {}
        for spacing_name, spacing in SPACINGS.items():
            mask = render_mask(
                shape, spacing=spacing, orientation=ORIENTATIONS["oblique"], offset=OFFSET
            )
            row = {}
            for mode in SURFACE_MODES:
                (surface,) = surface_from_mask(mask, mode=mode)
                truth = ground_truth(shape, surface.vertices)
                row[mode] = errors(surface.vertices, surface.faces, truth)["H_triangular_rrmse"]
            table[shape_name][spacing_name] = row
            print(shape_name, spacing_name, {m: f"{100 * v:.1f}%" for m, v in row.items()})
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--figure", default="docs/figures/surface_accuracy.png")
    args = parser.parse_args()
    table = relative_rmse_table()
    modes = list(SURFACE_MODES)
    figure, axes = plt.subplots(1, len(table), figsize=(5.2 * len(table), 4.6), sharey=True)
    width = 0.8 / len(modes)
    colours = plt.get_cmap("tab10")(np.arange(len(modes)))
    for ax, (shape_name, by_spacing) in zip(np.atleast_1d(axes), table.items(), strict=True):
        positions = np.arange(len(by_spacing))
        for index, mode in enumerate(modes):
            values = [100 * by_spacing[s][mode] for s in by_spacing]
            label = f"{mode} (default)" if mode == DEFAULT_SURFACE_MODE else mode
            ax.bar(
                positions + (index - (len(modes) - 1) / 2) * width,
                values,
                width,
                label=label,
                color=colours[index],
                edgecolor="black" if mode == DEFAULT_SURFACE_MODE else "none",
            )
        ax.set_xticks(positions, list(by_spacing), fontsize=8)
        ax.set_yscale("log")
        ax.axhline(16, color="grey", lw=0.8, ls="--")
        ax.axhline(38, color="grey", lw=0.8, ls=":")
        ax.set_title(f"{shape_name} (oblique grid)")
        ax.set_xlabel("voxel spacing (mm)")
    first = np.atleast_1d(axes)[0]
    first.set_ylabel("triangular H: relative RMSE (%)")
    handles, labels = first.get_legend_handles_labels()
    figure.legend(handles, labels, loc="lower center", ncol=len(modes), fontsize=8)
    figure.suptitle(
        "Accuracy of the triangular mean curvature by surface mode "
        "(dashed/dotted: the issue's bounds 16% / 38% for the sphere)",
        fontsize=10,
    )
    figure.tight_layout(rect=(0, 0.07, 1, 1))
    Path(args.figure).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(args.figure, dpi=90)
    print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
