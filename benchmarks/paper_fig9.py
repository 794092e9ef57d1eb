"""Paper Fig. 9: curvature spectra of the torus, ideal against every method at σ_h/r = 0.1.

Run from the repository root (a few seconds)::

    python benchmarks/paper_fig9.py              # docs/figures/paper_fig9_torus_spectra.png

Tori of 820 and 220 points (r = 1, R = 2.5; grid jittered tangentially by up
to 0.3 cells, uniform height noise σ_h/r = 0.1, :mod:`paper_torus`), values of
``--seeds`` draws pooled. Spectra are area-weighted densities (vertex areas)
of H and of κ_G = sign(G)·√|G|; the ideal spectrum is the analytic torus
distribution (area element ∝ R + r cos θ). Prints, per method, the overlap
∫ min(ideal, measured) — the share of the ideal spectrum a method recovers
(the paper: "our method captures two-thirds of the mean curvature
distribution").
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from paper_torus import GRIDS, MEAN_METHODS, R_MAJOR, R_MINOR, mean_curvatures, noisy_torus

from lesioncurv.curvature import kappa_gaussian

SIGMA = 0.1
JITTER = 0.3
H_EDGES = np.linspace(-1.5, 2.5, 81)
K_EDGES = np.linspace(-2.0, 2.0, 81)
GAUSSIAN_METHODS: tuple[tuple[str, str], ...] = (
    ("G_triangular", "triangular"),
    ("G_vertex", "vertex (angle deficit)"),
)


def ideal_density(edges: np.ndarray, *, gaussian: bool) -> np.ndarray:
    """Return the analytic area-weighted density of H (or κ_G) of the torus on ``edges``."""
    theta = np.linspace(0.0, 2.0 * np.pi, 200_001)[:-1]
    rho = R_MAJOR + R_MINOR * np.cos(theta)
    k2 = np.cos(theta) / rho
    values = kappa_gaussian(k2 / R_MINOR) if gaussian else 0.5 * (1.0 / R_MINOR + k2)
    counts, _ = np.histogram(values, bins=edges, weights=rho)
    return counts / rho.sum() / np.diff(edges)


def pooled_fields(n_points: int, n_seeds: int) -> dict[str, np.ndarray]:
    """Return every method's values and ``vertex_area`` of ``n_seeds`` noisy tori, concatenated."""
    pooled: dict[str, list[np.ndarray]] = {}
    for seed in range(n_seeds):
        torus = noisy_torus(n_points, SIGMA, seed=seed, jitter=JITTER)
        fields = mean_curvatures(torus.vertices, torus.faces)
        for key in [k for k, _ in MEAN_METHODS + GAUSSIAN_METHODS] + ["vertex_area"]:
            pooled.setdefault(key, []).append(fields[key])
    return {key: np.concatenate(parts) for key, parts in pooled.items()}


def density(values: np.ndarray, area: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Return the area-weighted density of finite ``values`` on ``edges`` (off-axis area counts)."""
    finite = np.isfinite(values)
    counts, _ = np.histogram(values[finite], bins=edges, weights=area[finite])
    return counts / area[finite].sum() / np.diff(edges)


def overlap(p: np.ndarray, q: np.ndarray, edges: np.ndarray) -> float:
    """Return ∫ min(p, q) over the bins: 1 for identical spectra, 0 for disjoint ones."""
    return float(np.sum(np.minimum(p, q) * np.diff(edges)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=25)
    parser.add_argument(
        "--output", type=Path, default=Path("docs/figures/paper_fig9_torus_spectra.png")
    )
    args = parser.parse_args()

    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 7.5), dpi=90, layout="constrained")
    axes = fig.subplots(2, 2)
    lines = ["| points | quantity | method | overlap with ideal |", "|---|---|---|---|"]
    for row, n_points in enumerate(GRIDS):
        fields = pooled_fields(n_points, args.seeds)
        area = fields["vertex_area"]
        for column, (gaussian, methods, edges) in enumerate(
            ((False, MEAN_METHODS, H_EDGES), (True, GAUSSIAN_METHODS, K_EDGES))
        ):
            ax = axes[row, column]
            centres = 0.5 * (edges[1:] + edges[:-1])
            ideal = ideal_density(edges, gaussian=gaussian)
            ax.fill_between(centres, ideal, step="mid", color="0.8", label="ideal (analytic)")
            quantity = "κ_G" if gaussian else "H"
            for key, name in methods:
                values = kappa_gaussian(fields[key]) if gaussian else fields[key]
                measured = density(values, area, edges)
                share = overlap(ideal, measured, edges)
                style = "--" if key == "H_triangular_area" else "-"
                colour = "C0" if key == "H_triangular_area" else None
                ax.step(
                    centres,
                    measured,
                    style,
                    where="mid",
                    lw=1.5,
                    color=colour,
                    label=f"{name} ({share:.0%})",
                )
                lines.append(f"| {n_points} | {quantity} | {name} | {share:.2f} |")
            ax.set_xlim(edges[0], edges[-1])
            ax.set_xlabel(f"{quantity} (1/r)")
            ax.set_ylabel("area fraction per unit")
            ax.set_title(f"{n_points} points, σ_h/r = {SIGMA:g}: {quantity} spectrum", fontsize=10)
            ax.legend(fontsize=7, title="method (overlap with ideal)", title_fontsize=7)
    fig.suptitle(
        f"Paper Fig. 9: torus r = 1, R = 2.5, grid jitter {JITTER:g} cell, "
        f"{args.seeds} seeds pooled",
        fontsize=12,
    )
    args.output.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.output)
    print("\n".join(lines))
    print(f"\nwrote {args.output}")


if __name__ == "__main__":
    main()
