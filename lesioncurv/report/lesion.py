"""The one-lesion report: surface coloured by curvature, spectra of every method, key values.

:func:`lesion_report_data` runs the pipeline once
(:func:`lesioncurv.rows.describe_lesions`: the CSV rows and the surfaces and
per-vertex fields they were computed from); :func:`lesion_figure` draws them;
:func:`key_values` is the short list of descriptors shown on the figure and in
the HTML table.
"""

from __future__ import annotations

import textwrap
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lesioncurv.config import load_config
from lesioncurv.curvature import kappa_gaussian, shape_index
from lesioncurv.errors import LabelError
from lesioncurv.report.render import VIEWS, draw_mesh
from lesioncurv.rows import describe_lesions
from lesioncurv.surface import Surface

__all__ = [
    "GAUSSIAN_FIELDS",
    "MEAN_FIELDS",
    "LesionReportData",
    "key_values",
    "lesion_figure",
    "lesion_report_data",
    "provenance",
]

#: Mean-curvature fields and their legend names, the paper's method first.
MEAN_FIELDS: tuple[tuple[str, str], ...] = (
    ("H_triangular", "triangular"),
    ("H_laplace_beltrami", "Laplace-Beltrami"),
    ("H_concentrated", "concentrated"),
    ("H_barycentric", "barycentric"),
)
#: Gaussian-curvature fields and their legend names.
GAUSSIAN_FIELDS: tuple[tuple[str, str], ...] = (
    ("G_triangular", "triangular"),
    ("G_vertex", "vertex (angle deficit)"),
)


@dataclass(frozen=True)
class LesionReportData:
    """Everything one lesion report shows.

    ``row`` is the lesion's CSV row (:func:`lesioncurv.rows.extract`),
    ``rows`` every lesion's row of the mask, ``surface`` the mesh of the
    first configured surface (named ``surface_name``) and ``fields`` its
    per-vertex curvatures, the ones the row's descriptors were computed from
    (:attr:`lesioncurv.lesions.NamedSurface.fields`).
    """

    row: dict[str, Any]
    rows: list[dict[str, Any]]
    surface: Surface
    surface_name: str
    fields: dict[str, np.ndarray]

    @property
    def r_eq(self) -> float:
        """Return the equivalent-sphere radius (mm) used for size normalisation."""
        return float(self.row["shape_r_eq"])


def lesion_report_data(
    mask: Any,
    *,
    label: int | None = None,
    config: Mapping[str, Any] | str | Path | None = None,
) -> LesionReportData:
    """Return the data of a lesion report for the largest lesion of a mask (or of ``label``).

    Parameters
    ----------
    mask : path, Mask or image
        Anything :func:`lesioncurv.read_mask` accepts.
    label : int, optional
        Label to describe (default: the configuration's labels, else every
        nonzero label). When several lesions qualify, the report shows the
        largest by mesh volume; ``rows`` still lists all of them.
    config : mapping, path or None
        Extraction configuration; its first surface is the one drawn.

    Raises
    ------
    LesioncurvError
        Unreadable mask, absent label, or no surface for any lesion.
    """
    # The input as given, so the rows are extract's own (a file's digest, not an array's).
    lesions = describe_lesions(mask, label=label, config=config)
    drawable = [lesion for lesion in lesions if lesion.surfaces[0].surface is not None]
    if not drawable:
        mode = load_config(config)["surfaces"][0]["mode"]
        source = lesions[0].raw.source if lesions else str(mask)
        raise LabelError(f"{source}: surface mode {mode!r} gave no surface for any lesion")
    lesion = max(drawable, key=lambda drawn: float(drawn.row["shape_mesh_volume"]))
    drawn = lesion.surfaces[0]
    assert drawn.surface is not None  # drawable
    return LesionReportData(
        row=lesion.row,
        rows=[other.row for other in lesions],
        surface=drawn.surface,
        surface_name=drawn.name,
        fields=drawn.fields,
    )


def _format(value: Any) -> str:
    if isinstance(value, str):
        return value
    number = float(value)
    if not np.isfinite(number):
        return "NaN"
    if number != 0 and (abs(number) >= 1e4 or abs(number) < 1e-3):
        return f"{number:.3e}"
    return f"{number:.4g}"


def key_values(row: Mapping[str, Any], *, surface_name: str) -> list[tuple[str, str, str]]:
    """Return ``(description, column, formatted value)`` of the key descriptors of a row.

    Shape features come from the ``shape_*`` columns; curvature percentiles
    are the size-normalised ``H·R_eq`` (dimensionless, 1 on a sphere) of the
    surface ``surface_name``, for every percentile the row holds. Columns
    absent from the row (e.g. a method not configured) are left out.
    """
    s = f"{surface_name}_"
    wanted: list[tuple[str, str]] = [
        ("volume (mm³)", "shape_mesh_volume"),
        ("surface area (mm²)", "shape_surface_area"),
        ("sphericity", "shape_sphericity"),
        ("R_eq (mm)", "shape_r_eq"),
        ("max 3-D diameter (mm)", "shape_maximum_3d_diameter"),
        ("elongation", "shape_elongation"),
        ("flatness", "shape_flatness"),
        ("faces / vertices", ""),
        ("triangular H·R_eq mean", f"{s}triangular_H_norm_mean"),
    ]
    percentile_columns = sorted(
        column
        for column in row
        if column.startswith(f"{s}triangular_H_norm_p") and column[-1].isdigit()
    )
    wanted += [
        (f"triangular H·R_eq {column.rsplit('_', 1)[1]}", column) for column in percentile_columns
    ]
    wanted += [
        ("Laplace-Beltrami H·R_eq p50", f"{s}laplace_beltrami_H_norm_p50"),
        ("Laplace-Beltrami H·R_eq p95", f"{s}laplace_beltrami_H_norm_p95"),
        ("triangular κ_G·R_eq p50", f"{s}triangular_kappa_G_norm_p50"),
        ("triangular bending energy", f"{s}triangular_bending_energy"),
        ("cap / saddle fraction (triangular)", ""),
    ]
    out: list[tuple[str, str, str]] = []
    for description, column in wanted:
        if description == "faces / vertices":
            faces, vertices = row.get(f"{s}n_faces"), row.get(f"{s}n_vertices")
            if faces is not None and vertices is not None:
                out.append((description, f"{s}n_faces, {s}n_vertices", f"{faces} / {vertices:.0f}"))
        elif description.startswith("cap / saddle"):
            cap = row.get(f"{s}triangular_class_cap_fraction")
            saddle = row.get(f"{s}triangular_class_saddle_fraction")
            if cap is not None and saddle is not None:
                out.append(
                    (
                        description,
                        f"{s}triangular_class_cap_fraction, ..._saddle_fraction",
                        f"{_format(cap)} / {_format(saddle)}",
                    )
                )
        elif column in row:
            out.append((description, column, _format(row[column])))
    return out


def _area_density(
    values: np.ndarray, area: np.ndarray, edges: np.ndarray
) -> tuple[np.ndarray, float]:
    """Return the area-weighted density on ``edges`` and the area fraction outside them."""
    finite = np.isfinite(values)
    total = float(area[finite].sum())
    if total <= 0:
        return np.zeros(len(edges) - 1), float("nan")
    counts, _ = np.histogram(values[finite], bins=edges, weights=area[finite])
    outside = 1.0 - float(counts.sum()) / total
    return counts / total / np.diff(edges), outside


def _spectrum_axis(config_edges: list[float] | None) -> np.ndarray:
    # The CSV's bins (0.5 wide by default); the picture halves them on the same range.
    low, high = (config_edges[0], config_edges[-1]) if config_edges else (-5.0, 5.0)
    return np.linspace(low, high, 2 * (len(config_edges) - 1 if config_edges else 20) + 1)


def _plot_spectra(
    ax: Any,
    fields: Mapping[str, np.ndarray],
    names: tuple[tuple[str, str], ...],
    *,
    r_eq: float,
    edges: np.ndarray,
    gaussian: bool,
    title: str,
) -> None:
    area = fields["vertex_area"]
    centres = 0.5 * (edges[1:] + edges[:-1])
    for key, legend in names:
        if key not in fields:
            continue
        values = kappa_gaussian(fields[key]) if gaussian else fields[key]
        density, outside = _area_density(values * r_eq, area, edges)
        extra = f" ({100 * outside:.0f}% off axis)" if outside >= 0.005 else ""
        ax.step(centres, density, where="mid", lw=1.6, label=f"{legend}{extra}")
    ax.axvline(1.0, color="0.3", lw=0.8, ls="--")
    ax.axvline(0.0, color="0.6", lw=0.6, ls=":")
    ax.set_xlim(edges[0], edges[-1])
    # Log scale: a flat terrace puts half the area in one bin at 0, which on a
    # linear axis flattens every other feature of the spectrum.
    ax.set_yscale("log")
    ax.set_ylim(bottom=1e-3)
    symbol = "κ_G" if gaussian else "H"
    ax.set_xlabel(f"{symbol}·R_eq  (dimensionless; sphere = 1, dashed)")
    ax.set_ylabel("area fraction per unit")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=7, loc="upper left", frameon=False)


def _colour_limit(values: np.ndarray, area: np.ndarray) -> float:
    """Return a symmetric colour limit: the area-weighted 95th percentile of |values|, ≥ 2."""
    finite = np.isfinite(values)
    if not finite.any():
        return 2.0
    magnitude = np.abs(values[finite])
    order = np.argsort(magnitude)
    cumulative = np.cumsum(area[finite][order])
    p95 = magnitude[order][np.searchsorted(cumulative, 0.95 * cumulative[-1])]
    return float(max(2.0, np.ceil(p95)))


def _vertex_field(fields: Mapping[str, np.ndarray], key: str) -> tuple[np.ndarray, str]:
    """Return a per-vertex field and a title note; NaN (drawn grey) when not computed."""
    if key in fields:
        return fields[key], ""
    # The configuration's methods leave this field out: draw the surface grey, say so.
    return np.full(len(fields["vertex_area"]), np.nan), " — not in the configured methods"


def _surface_panels(fig: Any, grid: Any, data: LesionReportData) -> None:
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    fields, r_eq = data.fields, data.r_eq
    v, f = data.surface.vertices, data.surface.faces
    h_tri, tri_note = _vertex_field(fields, "H_triangular")
    h_lb, lb_note = _vertex_field(fields, "H_laplace_beltrami")
    k1, _ = _vertex_field(fields, "k1_triangular")
    k2, _ = _vertex_field(fields, "k2_triangular")
    h_tri, h_lb = h_tri * r_eq, h_lb * r_eq
    limit = _colour_limit(h_tri, fields["vertex_area"])
    h_norm, h_cmap = Normalize(-limit, limit), colormaps["RdBu_r"]
    s_norm, s_cmap = Normalize(-1.0, 1.0), colormaps["Spectral_r"]

    top = []
    for column, (title, elevation, azimuth) in enumerate(VIEWS):
        ax = fig.add_subplot(grid[0, column], projection="3d")
        draw_mesh(ax, v, f, h_tri, cmap=h_cmap, norm=h_norm, elevation=elevation, azimuth=azimuth)
        ax.set_title(f"triangular H·R_eq — {title} view{tri_note}", fontsize=10)
        if abs(elevation) > 80:  # looking down the z axis: its ticks would pile up
            ax.set_zticks([])
            ax.set_zlabel("")
        top.append(ax)
    fig.colorbar(ScalarMappable(h_norm, h_cmap), ax=top, shrink=0.7, label="H·R_eq (convex > 0)")
    title, elevation, azimuth = VIEWS[0]
    ax_lb = fig.add_subplot(grid[1, 0], projection="3d")
    draw_mesh(ax_lb, v, f, h_lb, cmap=h_cmap, norm=h_norm, elevation=elevation, azimuth=azimuth)
    ax_lb.set_title(f"Laplace-Beltrami H·R_eq (same scale){lb_note}", fontsize=10)
    ax_si = fig.add_subplot(grid[1, 1], projection="3d")
    shape = shape_index(k1, k2)
    draw_mesh(ax_si, v, f, shape, cmap=s_cmap, norm=s_norm, elevation=elevation, azimuth=azimuth)
    ax_si.set_title(f"triangular shape index{tri_note}", fontsize=10)
    fig.colorbar(
        ScalarMappable(s_norm, s_cmap),
        ax=[ax_si],
        shrink=0.7,
        label="shape index (−1 cup, 0 saddle, +1 cap)",
    )


def _spectra_panels(
    fig: Any, grid: Any, data: LesionReportData, spectrum: Mapping[str, Any]
) -> None:
    panels = (
        (MEAN_FIELDS, "H", False, "mean-curvature spectra (area-weighted)"),
        (GAUSSIAN_FIELDS, "kappa_G", True, "Gaussian-curvature spectra, κ_G = sign(G)·√|G|"),
    )
    for column, (names, quantity, gaussian, title) in enumerate(panels):
        _plot_spectra(
            fig.add_subplot(grid[2, column]),
            data.fields,
            names,
            r_eq=data.r_eq,
            edges=_spectrum_axis(spectrum.get(quantity, {}).get("normalised")),
            gaussian=gaussian,
            title=title,
        )


def _key_panel(fig: Any, grid: Any, data: LesionReportData) -> None:
    panel = fig.add_subplot(grid[1:, 2])
    panel.axis("off")
    row = data.row
    identity = [
        f"source: {Path(str(row['source'])).name}",
        f"label {row['label']}, component {row['component']}"
        + (f"  (largest of {len(data.rows)} lesions)" if len(data.rows) > 1 else ""),
        f"surface '{data.surface_name}': mode {data.surface.mode}",
        f"voxel spacing (mm): {row['spacing_i']:.3g} × {row['spacing_j']:.3g} × "
        f"{row['spacing_k']:.3g}",
        f"normals {row['normals']}, weighting {row['weighting']}",
        "",
    ]
    lines = identity + [
        f"{description:<36s}{value:>12s}"
        for description, _, value in key_values(row, surface_name=data.surface_name)
    ]
    if row.get("warnings"):
        # Wrapped: one long line would widen the figure and squeeze every panel.
        lines += ["", *textwrap.wrap(f"warnings: {row['warnings']}", width=60)]
    # What made the numbers, so a printed or pasted picture still says so.
    lines += ["", *_provenance_lines(row)]
    panel.text(0.0, 1.0, "\n".join(lines), va="top", ha="left", family="monospace", fontsize=8.5)
    panel.set_title("key descriptors (the CSV row's values)", fontsize=10, loc="left")


def provenance(row: Mapping[str, Any]) -> list[tuple[str, str]]:
    """Return ``(item, value)`` pairs saying what computed a row: versions, digests, time."""
    pairs: list[tuple[str, str]] = [("lesioncurv", str(row.get("lesioncurv_version", "")))]
    pairs += [
        (column.removeprefix("diagnostics_versions_").replace("_", "-"), str(row[column]))
        for column in row
        if column.startswith("diagnostics_versions_")
    ]
    pairs += [
        (item, str(row.get(column, "")))
        for item, column in (
            ("configuration sha256", "diagnostics_config_sha256"),
            ("mask sha256", "diagnostics_mask_sha256"),
            ("computed (UTC)", "diagnostics_datetime_utc"),
        )
    ]
    return pairs


def _provenance_lines(row: Mapping[str, Any]) -> list[str]:
    """Return the picture's provenance text: versions on wrapped lines, digests cut short."""
    pairs = provenance(row)
    versions = ", ".join(
        f"{item} {value}"
        for item, value in pairs
        if "sha256" not in item and item != "computed (UTC)"
    )
    lines = [
        "provenance:",
        *textwrap.wrap(
            versions, width=56, initial_indent="  ", break_on_hyphens=False, subsequent_indent="  "
        ),
    ]
    for item, value in pairs:
        if "sha256" in item:
            lines.append(f"  {item} {value[:16]}…")
        elif item == "computed (UTC)":
            lines.append(f"  computed {value}")
    return lines


def lesion_figure(
    data: LesionReportData, *, config: Mapping[str, Any] | str | Path | None = None
) -> Any:
    """Return a matplotlib ``Figure`` of one lesion report (not attached to pyplot).

    Top row: triangular H·R_eq on the surface from three viewpoints. Middle:
    Laplace-Beltrami H·R_eq (same colour scale) and the triangular shape
    index. Bottom: area-weighted spectra of H·R_eq for the four mean methods
    and of κ_G·R_eq for the two Gaussian methods. Right: key descriptors.
    Methods the configuration leaves out are drawn grey (surfaces) or left
    out (spectra): the figure shows the fields the row was computed from.
    """
    from matplotlib.figure import Figure

    config = load_config(config)
    fig = Figure(figsize=(14.0, 12.5), dpi=100, layout="constrained")
    grid = fig.add_gridspec(3, 3, height_ratios=(1.0, 1.0, 0.85))
    _surface_panels(fig, grid, data)
    _spectra_panels(fig, grid, data, config["spectrum"])
    _key_panel(fig, grid, data)
    row = data.row
    fig.suptitle(
        f"lesioncurv lesion report — {Path(str(row['source'])).name}, label {row['label']}",
        fontsize=13,
    )
    return fig
