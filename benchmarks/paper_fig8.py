"""Paper Fig. 8: RMSE of H against height noise σ_h/r on noisy irregular tori (r = 1, R = 2.5).

Run from the repository root (about a minute on one core)::

    python benchmarks/paper_fig8.py                      # docs/figures/paper_fig8_torus_rmse.png
    python benchmarks/paper_fig8.py --seeds 25 --output somewhere.png

Tori of 820 and 220 points (:mod:`paper_torus`), three irregular
triangulations (parametric grid jittered tangentially by up to 0.1 and 0.3
cells; periodic Delaunay of area-uniform random points), uniform height noise
σ_h/r = 0, 0.025, ..., 0.3, ``--seeds`` draws per level. Per draw the RMSE of
H over all vertices with a finite value, against the analytic torus H; the
figure shows the mean over draws and a ±1 SD band. Prints the Markdown table
of σ_h/r = 0, 0.1 and 0.3.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from paper_torus import (
    GRIDS,
    JITTERS,
    MEAN_METHODS,
    mean_curvatures,
    noisy_torus,
    rmse_by_method,
)

SIGMAS = np.round(np.arange(0.0, 0.3 + 1e-9, 0.025), 4)
TABLE_SIGMAS = (0.0, 0.1, 0.3)
#: (label, triangulation, jitter) of every row of the figure.
TRIANGULATIONS: tuple[tuple[str, str, float], ...] = (
    *((f"grid, jitter {j:g} cell", "jitter", j) for j in JITTERS),
    ("periodic Delaunay of random points", "delaunay", 0.0),
)
STYLES = {
    "H_triangular": ("C0", "-"),
    "H_laplace_beltrami": ("C1", "-"),
    "H_concentrated": ("C2", "-"),
    "H_barycentric": ("C3", "-"),
    "H_triangular_area": ("C0", "--"),
}

Results = dict[tuple[str, int], dict[str, np.ndarray]]


def measure(n_seeds: int) -> Results:
    """Return RMSE arrays (levels × seeds) per (triangulation label, points) and method."""
    results: Results = {}
    for label, triangulation, jitter in TRIANGULATIONS:
        for n_points in GRIDS:
            table = {key: np.empty((SIGMAS.size, n_seeds)) for key, _ in MEAN_METHODS}
            for i, sigma in enumerate(SIGMAS):
                for seed in range(n_seeds):
                    torus = noisy_torus(
                        n_points,
                        float(sigma),
                        seed=seed,
                        triangulation=triangulation,
                        jitter=jitter,
                    )
                    for key, value in rmse_by_method(torus).items():
                        table[key][i, seed] = value
            results[(label, n_points)] = table
    return results


def markdown(results: Results) -> str:
    """Return the RMSE table (mean ± SD over seeds) at :data:`TABLE_SIGMAS`."""
    columns = [f"σ_h/r = {s:g}" for s in TABLE_SIGMAS]
    lines = [
        "| triangulation | points | method | " + " | ".join(columns) + " |",
        "|---|---|---|" + "---|" * len(columns),
    ]
    for (label, n_points), table in results.items():
        for key, name in MEAN_METHODS:
            cells = []
            for sigma in TABLE_SIGMAS:
                row = table[key][int(np.argmin(np.abs(SIGMAS - sigma)))]
                cells.append(f"{np.mean(row):.3f} ± {np.std(row):.3f}")
            lines.append(f"| {label} | {n_points} | {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def advantage(results: Results, *, min_sigma: float = 0.025) -> str:
    """Return, per panel, the range of RMSE(L-B)/RMSE(triangular) over σ_h/r ≥ ``min_sigma``."""
    lines = ["| triangulation | points | L-B / triangular RMSE, σ_h/r ≥ 0.025 |", "|---|---|---|"]
    noisy = SIGMAS >= min_sigma
    for (label, n_points), table in results.items():
        ratio = (
            table["H_laplace_beltrami"].mean(axis=1)[noisy]
            / table["H_triangular"].mean(axis=1)[noisy]
        )
        lines.append(f"| {label} | {n_points} | {ratio.min():.2f}–{ratio.max():.2f} |")
    return "\n".join(lines)


def zero_noise_errors(n_seeds: int) -> str:
    """Return median, 99th percentile and max of |H error| at σ_h = 0, pooled over seeds.

    Shows whether an RMSE is a uniform error or a few extreme vertices.
    """
    lines = [
        "| triangulation | points | method | median abs error | p99 | max |",
        "|---|---|---|---|---|---|",
    ]
    for label, triangulation, jitter in TRIANGULATIONS:
        for n_points in GRIDS:
            errors: dict[str, list[np.ndarray]] = {key: [] for key, _ in MEAN_METHODS}
            for seed in range(n_seeds):
                torus = noisy_torus(
                    n_points, 0.0, seed=seed, triangulation=triangulation, jitter=jitter
                )
                fields = mean_curvatures(torus.vertices, torus.faces)
                for key in errors:
                    error = np.abs(fields[key] - torus.truth["H"])
                    errors[key].append(error[np.isfinite(error)])
            for key, name in MEAN_METHODS:
                e = np.concatenate(errors[key])
                lines.append(
                    f"| {label} | {n_points} | {name} | {np.median(e):.3f} | "
                    f"{np.percentile(e, 99):.3f} | {e.max():.3g} |"
                )
    return "\n".join(lines)


def figure(results: Results, path: Path, *, n_seeds: int) -> None:
    """Write the RMSE-against-noise panels (rows: triangulations, columns: tori) as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    n_points_all = list(GRIDS)
    fig = Figure(figsize=(10.0, 10.5), dpi=90, layout="constrained")
    axes = fig.subplots(len(TRIANGULATIONS), len(n_points_all), sharex=True)
    for row, (label, _, _) in enumerate(TRIANGULATIONS):
        for column, n_points in enumerate(n_points_all):
            ax = axes[row, column]
            table = results[(label, n_points)]
            for key, name in MEAN_METHODS:
                colour, style = STYLES[key]
                mean = table[key].mean(axis=1)
                # Spread as the 10–90 % range over seeds: a ±SD band of the
                # heavy-tailed barycentric errors would go below zero.
                low, high = np.percentile(table[key], [10, 90], axis=1)
                ax.plot(SIGMAS, mean, style, color=colour, lw=1.8, label=name)
                ax.fill_between(SIGMAS, low, high, color=colour, alpha=0.12)
            ax.set_yscale("log")
            ax.set_ylim(5e-3, 50)
            ax.set_title(f"{n_points} points — {label}", fontsize=10)
            ax.grid(alpha=0.3, which="both")
            if column == 0:
                ax.set_ylabel("RMSE of H (1/r)")
            if row == len(TRIANGULATIONS) - 1:
                ax.set_xlabel("height noise σ_h / r (uniform)")
    axes[0, 0].legend(fontsize=8, loc="lower right")
    fig.suptitle(
        f"Paper Fig. 8: torus r = 1, R = 2.5; mean (line) and 10–90 % range (band) over "
        f"{n_seeds} seeds",
        fontsize=12,
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=25)
    parser.add_argument(
        "--output", type=Path, default=Path("docs/figures/paper_fig8_torus_rmse.png")
    )
    args = parser.parse_args()
    results = measure(args.seeds)
    print(markdown(results))
    print("\n" + advantage(results))
    print("\nZero noise: distribution of |H error| over all vertices of all seeds\n")
    print(zero_noise_errors(args.seeds))
    figure(results, args.output, n_seeds=args.seeds)
    print(f"\nwrote {args.output}")


if __name__ == "__main__":
    main()
