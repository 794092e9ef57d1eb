"""Paper Table 1, "singular noise w" and "massive noise w": the Sec. 3.1 lattice experiments.

Run from the repository root::

    python benchmarks/paper_table1.py            # prints the Markdown tables
    python benchmarks/paper_table1.py --figure docs/figures/table1_pike_w.png

Three flat lattices with unit spacing (``phantoms.meshes.lattice``):
``equilateral`` (valence 6), ``square`` (squares cut by parallel diagonals,
valence 6) and ``union_jack`` (alternating diagonals, the analysis vertex has
valence 8, its neighbours 4). The analysis point is the centre vertex.

- case 1, smooth apex: the lattice lifted onto a sphere of radius ρ
  (``meshes.apex``); h = ρ − √(ρ² − 1) is the drop to the first ring.
- case 2, single pike: the centre raised by h (``meshes.pike``).
- case 3, egg-crate: checkerboard ±h, the highest mode (``meshes.egg_crate``;
  only the two 2-colourable lattices).

w = the method's value at the analysis point divided by the undamped
reference's (docs/methods.md, "The paper's claims and what was measured"):
Laplace–Beltrami H for the mean methods, vertex (angle-deficit) Gaussian for
the Gaussian ones, compared as κ_G = sign(G)·√|G|. The references' own w is 1
by definition; their raw values are printed instead. Nothing is fitted.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

import numpy as np

from lesioncurv.curvature import curvatures, kappa_gaussian
from phantoms import meshes

LATTICES = ("equilateral", "square", "union_jack")
HEIGHTS = (0.05, 0.1, 0.3, 1.0)
APEX_RADII = (20.0, 10.0, 5.0)
#: Table 1's rows (paper order) and its printed w values (singular, massive).
PAPER_W = {
    "vertex G": ("1", "1"),
    "triangular G": ("1/3", "0"),
    "triangular H": ("1/3", "0"),
    "LB": ("1", "1"),
    "concentrated": ("1", "1"),
    "barycentric": ("1/3", "0"),
}

Mesh = tuple[np.ndarray, np.ndarray, int]


def dampening(
    vertices: np.ndarray, faces: np.ndarray, point: int, *, normals: str = "tip"
) -> dict[str, float]:
    """Return w of every method at ``point``, plus the references' raw values.

    Keys: the :data:`PAPER_W` method names (w; 1 for the references by
    definition) and ``LB value``, ``vertex kappa_G value`` (1/length).
    ``normals`` is the vertex-normal rule (package default ``"tip"``).
    """
    c = curvatures(vertices, faces, normals=normals, weighting="paper")
    lb = float(c["H_laplace_beltrami"][point])
    kv = float(kappa_gaussian(c["G_vertex"][point]))

    def ratio(value: float, reference: float) -> float:
        # a reference of 0 (vertex G on the square egg-crate, up to round-off) leaves w undefined
        return value / reference if abs(reference) > 1e-6 else float("nan")

    return {
        "vertex G": ratio(kv, kv),
        "triangular G": ratio(float(kappa_gaussian(c["G_triangular"][point])), kv),
        "triangular H": ratio(float(c["H_triangular"][point]), lb),
        "LB": ratio(lb, lb),
        "concentrated": ratio(float(c["H_concentrated"][point]), lb),
        "barycentric": ratio(float(c["H_barycentric"][point]), lb),
        "LB value": lb,
        "vertex kappa_G value": kv,
        "triangular H value": float(c["H_triangular"][point]),
    }


def _apex(kind: str, h: float) -> Mesh:
    radius = (1.0 + h * h) / (2.0 * h)  # the sphere whose first ring drops by h
    # keep the lattice inside the sphere's cap
    size = max(2, min(6, int(0.6 * radius)))
    return meshes.apex(kind, radius=radius, size=size)


CASES: dict[str, tuple[Callable[[str, float], Mesh], tuple[str, ...], tuple[float, ...]]] = {
    "1 smooth apex": (_apex, LATTICES, (0.025, 0.05, 0.1)),
    "2 single pike": (lambda kind, h: meshes.pike(kind, height=h), LATTICES, HEIGHTS),
    "3 egg-crate": (
        lambda kind, h: meshes.egg_crate(kind, height=h, size=6),
        ("square", "union_jack"),
        HEIGHTS,
    ),
}


def measure(*, normals: str = "tip") -> list[dict[str, object]]:
    """Return one record per (case, lattice, h) with w of every method."""
    records: list[dict[str, object]] = []
    for case, (build, kinds, heights) in CASES.items():
        for kind in kinds:
            for h in heights:
                v, f, p = build(kind, h)
                records.append(
                    {"case": case, "lattice": kind, "h": h, **dampening(v, f, p, normals=normals)}
                )
    return records


def _fmt(x: object) -> str:
    value = float(x)  # type: ignore[arg-type]
    if not np.isfinite(value):
        return "n/a"
    if abs(value) < 5e-13:
        return "0"
    return f"{value:.3f}"


def _span(values: list[float]) -> str:
    finite = [v for v in values if np.isfinite(v)]
    if not finite:
        return "n/a (reference is 0)"
    low, high = min(finite), max(finite)
    if abs(high - low) < 5e-4:
        return _fmt(low)
    return f"{_fmt(low)}–{_fmt(high)}"


def summary_table(records: list[dict[str, object]], *, max_h: float = 0.3) -> str:
    """Return Table 1's two w columns (paper vs measured range over lattices and h ≤ max_h)."""
    lines = [
        "| method | singular noise w, paper | singular noise w, measured (pike) "
        "| massive noise w, paper | massive noise w, measured (egg-crate) |",
        "|---|---|---|---|---|",
    ]
    for method, (paper_single, paper_massive) in PAPER_W.items():
        cells = []
        for case in ("2 single pike", "3 egg-crate"):
            chosen = [
                float(r[method])  # type: ignore[arg-type]
                for r in records
                if r["case"] == case and float(r["h"]) <= max_h  # type: ignore[arg-type]
            ]
            cells.append(_span(chosen))
        lines.append(f"| {method} | {paper_single} | {cells[0]} | {paper_massive} | {cells[1]} |")
    return "\n".join(lines)


def detail_table(records: list[dict[str, object]]) -> str:
    """Return every measurement: w per method and the references' raw values."""
    methods = list(PAPER_W)
    header = ["case", "lattice", "h", *methods, "LB value", "vertex kappa_G value"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in records:
        cells = [str(r["case"]), str(r["lattice"]), f"{float(r['h']):g}"]  # type: ignore[arg-type]
        cells += [_fmt(r[m]) for m in [*methods, "LB value", "vertex kappa_G value"]]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def pike_figure(path: Path) -> None:
    """Write w against h for the single pike (every lattice, every damped method) as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    heights = np.geomspace(0.01, 2.0, 25)
    fig = Figure(figsize=(11.0, 3.6), dpi=100, layout="constrained")
    axes = fig.subplots(1, 3, sharey=True)
    for ax, kind in zip(axes, LATTICES, strict=True):
        rows = [dampening(*meshes.pike(kind, height=h)) for h in heights]
        for method, style in (
            ("triangular H", "-"),
            ("triangular G", "--"),
            ("barycentric", "-."),
            ("concentrated", ":"),
        ):
            ax.plot(heights, [r[method] for r in rows], style, lw=1.8, label=method)
        ax.axhline(1 / 3, color="0.4", lw=0.8)
        ax.text(0.011, 1 / 3 + 0.03, "paper: 1/3", fontsize=8, color="0.3")
        ax.axhline(1 / 6, color="0.7", lw=0.8, ls="--")
        ax.text(0.011, 1 / 6 - 0.08, "1/6 (small-h limit, equilateral)", fontsize=8, color="0.5")
        ax.set_xscale("log")
        ax.set_ylim(0, 1.6)
        ax.set_xlabel("pike height h (lattice spacing 1)")
        ax.set_title(f"{kind} lattice", fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("w = value / undamped reference")
    axes[0].legend(fontsize=8, loc="upper left")
    fig.suptitle("Single pike (paper Fig. 6 case 2): dampening w at the pike", fontsize=11)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--figure", type=Path, default=None, help="also write the w(h) PNG")
    parser.add_argument(
        "--normals", default="tip", choices=("tip", "angle", "area", "max"), help="vertex normals"
    )
    args = parser.parse_args()
    records = measure(normals=args.normals)
    print(f"## Table 1, dampening w (h ≤ 0.3, all lattices, normals={args.normals})\n")
    print(summary_table(records))
    print("\n## Every measurement\n")
    print(detail_table(records))
    if args.figure is not None:
        pike_figure(args.figure)
        print(f"\nwrote {args.figure}")


if __name__ == "__main__":
    main()
