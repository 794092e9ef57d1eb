"""Stage 8: pictures of one lesion (from a mask) or of a cohort (from a features CSV).

- :func:`write_report` — the entry point behind ``lesioncurv report``.
- :mod:`lesioncurv.report.lesion` — surface coloured by curvature, spectra, key values.
- :mod:`lesioncurv.report.cohort` — descriptor distributions across cases, by class.
- :mod:`lesioncurv.report.render` — culled, decimated, shaded ``Poly3DCollection``.
- :mod:`lesioncurv.report.html` — self-contained HTML (inline PNG and tables).

Everything draws on ``matplotlib.figure.Figure`` objects saved through the
Agg canvas, so no display is needed and pyplot's global state is untouched.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from lesioncurv.errors import ConfigError, output_error

__all__ = ["OUTPUT_SUFFIXES", "write_report"]

#: Output formats by file suffix (``.html``/``.htm`` embed a PNG).
OUTPUT_SUFFIXES = (".png", ".svg", ".pdf", ".html", ".htm")


def _use_agg() -> None:
    # Select Agg only if pyplot is not in use yet: a notebook user's interactive
    # backend is left alone (the figures here never need a backend anyway).
    import matplotlib

    if "matplotlib.pyplot" not in sys.modules:
        matplotlib.use("Agg")


def _is_csv(source: Any) -> bool:
    return isinstance(source, str | Path) and Path(source).suffix.lower() == ".csv"


_Table = tuple[str, list[str], list[list[Any]]]
_Page = tuple[Any, str, list[_Table], list[tuple[str, str]]]


def _lesion_page(
    input: Any, *, label: int | None, config: Mapping[str, Any] | str | Path | None
) -> _Page:
    from lesioncurv.config import config_to_yaml, load_config
    from lesioncurv.report.lesion import key_values, lesion_figure, lesion_report_data, provenance

    data = lesion_report_data(input, label=label, config=config)
    figure = lesion_figure(data, config=config)
    row = data.row
    title = f"lesioncurv lesion report: {Path(str(row['source'])).name}, label {row['label']}"
    keys = [
        [description, column, value]
        for description, column, value in key_values(row, surface_name=data.surface_name)
    ]
    tables: list[_Table] = [("Key descriptors", ["descriptor", "CSV column", "value"], keys)]
    s = data.surface_name
    lesions = [
        [
            r["label"],
            r["component"],
            f"{float(r['shape_mesh_volume']):.4g}",
            f"{float(r['shape_sphericity']):.4g}",
            f"{float(r.get(f'{s}_triangular_H_norm_p50', float('nan'))):.4g}",
            "drawn" if r is row else "",
        ]
        for r in data.rows
    ]
    tables.append(
        (
            "Lesions in the mask",
            ["label", "component", "volume (mm³)", "sphericity", "triangular H·R_eq p50", "drawn"],
            lesions,
        )
    )
    tables.append(
        ("Provenance", ["item", "value"], [[item, value] for item, value in provenance(row)])
    )
    texts = [("Configuration (lesioncurv config)", config_to_yaml(load_config(config)))]
    return figure, title, tables, texts


def _csv_provenance(path: str | Path) -> list[list[Any]]:
    """Return ``[item, value]`` rows: this lesioncurv, and what made the CSV's rows."""
    import csv

    from lesioncurv._version import __version__

    with Path(path).open(newline="", encoding="utf-8") as handle:
        records = list(csv.DictReader(handle))
    found = [["report written by lesioncurv", __version__]]
    for item, column in (
        ("rows made by lesioncurv", "lesioncurv_version"),
        ("configuration sha256 of the rows", "diagnostics_config_sha256"),
    ):
        values = sorted({r.get(column) or "" for r in records} - {""})
        found.append([item, ", ".join(values) if values else f"(no {column} column)"])
    return found


def _cohort_page(input: str | Path, *, columns: Sequence[str] | None) -> _Page:
    from lesioncurv.report.cohort import cohort_figure, cohort_summary, read_cohort

    data = read_cohort(input, columns=columns)
    figure = cohort_figure(data)
    summary = [
        [
            s["column"],
            s["group"],
            s["n"],
            f"{s['median']:.4g}",
            f"{s['q25']:.4g}",
            f"{s['q75']:.4g}",
        ]
        for s in cohort_summary(data)
    ]
    title = f"lesioncurv cohort report: {Path(input).name}"
    tables: list[_Table] = [
        ("Summary", ["column", "class", "n", "median", "q25", "q75"], summary),
        ("Provenance", ["item", "value"], _csv_provenance(input)),
    ]
    return figure, title, tables, []


def write_report(
    input: Any,
    output: str | Path,
    *,
    label: int | None = None,
    config: Mapping[str, Any] | str | Path | None = None,
    columns: Sequence[str] | None = None,
    dpi: int = 100,
) -> Path:
    """Return the path of a report picture (or HTML page) written for a mask or a features CSV.

    Parameters
    ----------
    input : path, Mask or image
        A mask (anything :func:`lesioncurv.read_mask` accepts) gives the
        lesion report: the surface coloured by triangular H·R_eq from three
        viewpoints, Laplace-Beltrami H·R_eq and the shape index, the
        area-weighted spectra of every method on the size-normalised axis,
        and the key descriptors of the lesion's CSV row. A path ending in
        ``.csv`` (a ``lesioncurv extract``/``batch`` output) gives the cohort
        report: box and strip plots of ``columns`` across cases, one box per
        value of a ``class`` column if there is one.
    output : str or Path
        ``.png``, ``.svg`` or ``.pdf`` for the picture; ``.html``/``.htm`` for a
        self-contained page (PNG embedded as base64, plus tables of the
        values and of the provenance: versions, digests, time; a lesion page
        also holds its configuration as ``lesioncurv config`` YAML). Missing
        parent folders are created.
    label : int, optional
        Lesion label (mask input). With several lesions the largest is drawn.
    config : mapping, path or None
        Extraction configuration (mask input); its first surface is drawn.
    columns : sequence of str, optional
        Descriptors to plot (CSV input); default
        :data:`lesioncurv.report.cohort.DEFAULT_COHORT_COLUMNS`.
    dpi : int
        Resolution of the picture: the lesion report is 14 × 12.5 inches, so
        100 gives 1400 × 1250 pixels.

    Raises
    ------
    ConfigError
        Unknown output suffix, unreadable CSV or absent column.
    LesioncurvError
        Unreadable mask, absent label (as in :func:`lesioncurv.rows.extract`).
    OutputError
        The output cannot be written (a file where a folder should be, no
        permission, a full disk).
    """
    output = Path(output)
    suffix = output.suffix.lower()
    if suffix not in OUTPUT_SUFFIXES:
        raise ConfigError(f"{output}: report output must end in one of {OUTPUT_SUFFIXES}")
    _use_agg()
    from lesioncurv.report.html import figure_png_bytes, html_page

    if _is_csv(input):
        figure, title, tables, texts = _cohort_page(input, columns=columns)
    else:
        figure, title, tables, texts = _lesion_page(input, label=label, config=config)
    try:
        output.parent.mkdir(parents=True, exist_ok=True)
        if suffix in (".html", ".htm"):
            png = figure_png_bytes(figure, dpi=dpi)
            page = html_page(title=title, png=png, tables=tables, texts=texts)
            output.write_text(page, encoding="utf-8")
        else:
            from matplotlib.backends.backend_agg import FigureCanvasAgg

            FigureCanvasAgg(figure)
            figure.savefig(output, dpi=dpi)
    except OSError as error:
        raise output_error(output, "report", error) from error
    return output
