"""Generate ``docs/features.md`` and the column snapshot from the code.

Usage (from the repository root)::

    python -m lesioncurv.document                 # writes docs/features.md
    python -m lesioncurv.document --check         # exit 1 if it is stale
    python -m lesioncurv.document --write-expected-columns
        # also regenerates tests/data/expected_row_columns.txt

The snapshot of the default configuration's CSV header
(``tests/data/expected_row_columns.txt``) is what the stability test compares
with; regenerating it is a deliberate act (a separate flag) and a change of
the public table.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from lesioncurv.descriptors.classes import DEFAULT_FLAT_TOLERANCE, SHAPE_INDEX_CLASSES
from lesioncurv.descriptors.columns import Column
from lesioncurv.descriptors.compact import COMPACT_PREFIX
from lesioncurv.descriptors.directions import DEFAULT_ALIGNMENT_ANGLE_DEGREES
from lesioncurv.descriptors.per_lesion import (
    DEFAULT_METHODS,
    DEFAULT_SPECTRUM_BINS,
    METHODS,
    NUMERICAL_ZERO,
    QUANTITIES,
)
from lesioncurv.descriptors.statistics import DEFAULT_PERCENTILES
from lesioncurv.rows import (
    DIAGNOSTICS_COLUMNS,
    IDENTITY_COLUMNS,
    SHAPE_PREFIX,
    TIMING_COLUMNS,
    describe_row_columns,
)
from lesioncurv.surface import DEFAULT_SURFACE_MODE

__all__ = ["default_column_names", "features_markdown", "main"]

_REPOSITORY = Path(__file__).resolve().parents[1]
FEATURES_PATH = _REPOSITORY / "docs" / "features.md"
EXPECTED_COLUMNS_PATH = _REPOSITORY / "tests" / "data" / "expected_row_columns.txt"


def default_column_names() -> list[str]:
    """Return the default configuration's CSV header, in order."""
    return [column.name for column in describe_row_columns()]


def _escape(text: str) -> str:
    return text.replace("|", "\\|")


ICC_PATH = _REPOSITORY / "docs" / "icc.csv"
#: Radiomics studies commonly keep descriptors whose ICC reaches this.
ICC_THRESHOLD = 0.9


def read_icc(path: Path = ICC_PATH) -> dict[str, float]:
    """Return ``{column: ICC(3,1)}`` from the reproducibility study's CSV (empty if absent)."""
    if not path.exists():
        return {}
    with path.open(encoding="utf-8", newline="") as handle:
        return {row["column"]: float(row["icc"]) for row in csv.DictReader(handle)}


LIDC_ICC_PATH = _REPOSITORY / "docs" / "lidc_icc.csv"
#: Inter-reader ICC(1) from which a column counts as reproducible across readers
#: ("good" reliability, Koo & Li 2016; the compact set's target).
LIDC_ICC_THRESHOLD = 0.75


def _icc_cell(name: str, icc: Mapping[str, float], threshold: float = ICC_THRESHOLD) -> str:
    value = icc.get(name)
    if value is None or math.isnan(value):
        return "—"
    return f"**{value:.2f}** ✓" if value >= threshold else f"{value:.2f}"


@dataclass(frozen=True)
class _Reproducibility:
    """The two ICC studies: samplings of analytic lesions, and LIDC-IDRI readers."""

    sampling: Mapping[str, float]
    readers: Mapping[str, float]

    @classmethod
    def read(cls) -> _Reproducibility:
        return cls(sampling=read_icc(ICC_PATH), readers=read_icc(LIDC_ICC_PATH))

    def cells(self, name: str) -> str:
        sampling = _icc_cell(name, self.sampling)
        return f"{sampling} | {_icc_cell(name, self.readers, LIDC_ICC_THRESHOLD)}"


def _table(rows: Sequence[tuple[str, str, str]], icc: _Reproducibility | None = None) -> list[str]:
    if icc is None:
        lines = ["| column | unit | meaning |", "|---|---|---|"]
        lines += [
            f"| `{name}` | {_escape(unit)} | {_escape(meaning)} |" for name, unit, meaning in rows
        ]
        return lines
    lines = [
        "| column | unit | meaning | ICC(3,1) sampling | ICC(1) LIDC readers |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| `{name}` | {_escape(unit)} | {_escape(meaning)} | {icc.cells(name)} |"
        for name, unit, meaning in rows
    ]
    return lines


@dataclass(frozen=True)
class _ColumnGroups:
    """The default row's columns, grouped as ``docs/features.md`` lists them."""

    all: list[Column]
    identity: list[Column]
    shape: list[Column]
    compact: list[Column]
    curvature: list[Column]

    @classmethod
    def of(cls, columns: list[Column]) -> _ColumnGroups:
        identity = set(IDENTITY_COLUMNS) | set(TIMING_COLUMNS) | set(DIAGNOSTICS_COLUMNS)
        grouped = (SHAPE_PREFIX, COMPACT_PREFIX)
        return cls(
            all=columns,
            identity=[c for c in columns if c.name in identity],
            shape=[c for c in columns if c.name.startswith(SHAPE_PREFIX)],
            compact=[c for c in columns if c.name.startswith(COMPACT_PREFIX)],
            curvature=[
                c for c in columns if c.name not in identity and not c.name.startswith(grouped)
            ],
        )


def features_markdown() -> str:
    """Return the text of ``docs/features.md`` for the default configuration."""
    groups = _ColumnGroups.of(describe_row_columns())
    icc = _Reproducibility.read()
    out = _introduction(groups)
    out += _reproducibility(groups, icc.sampling) + _reader_reproducibility(groups, icc.readers)
    out += _CONVENTIONS + _MISSING_VALUES + _default_configuration()
    out += _methods_and_quantities()
    out += ["", "## Identity, provenance and timing", ""]
    out += _table([(c.name, c.unit, c.meaning) for c in groups.identity])
    out += ["", "## Shape features (IBSI)", ""]
    out += _table([(c.name, c.unit, c.meaning) for c in groups.shape], icc)
    out += _COMPACT
    out += _table([(c.name, c.unit, c.meaning) for c in groups.compact], icc)
    out += ["", f"## Curvature descriptors of the default `{DEFAULT_SURFACE_MODE}` surface", ""]
    out += _table([(c.name, c.unit, c.meaning) for c in groups.curvature], icc)
    out.append("")
    return "\n".join(out)


def _introduction(groups: _ColumnGroups) -> list[str]:
    return [
        "# Feature columns",
        "",
        "<!-- Generated by `python -m lesioncurv.document` from the code.",
        "     Do not edit by hand; a test checks it is up to date. -->",
        "",
        "Every lesion is one row with the same columns. This page lists every column of",
        f"the **default configuration** ({len(groups.all)} in all): {len(groups.identity)}",
        "identity, timing and provenance (`diagnostics_*`) columns,",
        f"{len(groups.shape)} IBSI shape features (`shape_*`,",
        "always from the `raw` surface, IBSI's mesh recipe),",
        f"the {len(groups.compact)} columns of the compact descriptor set (`compact_*`) and",
        f"{len(groups.curvature)} columns per configured surface, prefixed by the",
        f"surface's name (`{DEFAULT_SURFACE_MODE}_` by default; a multi-scale configuration",
        "repeats them under each surface's name).",
        "Column names depend only on the configuration (surfaces, methods, percentiles,",
        "spectrum bins, `descriptors.directions`, `descriptor_set`), never on the data;",
        "`lesioncurv.row_columns(config)` lists them for any configuration, and",
        "`tests/data/expected_row_columns.txt` pins the default list.",
    ]


def _reproducibility(groups: _ColumnGroups, icc: Mapping[str, float]) -> list[str]:
    marked = [c.name for c in groups.all if icc.get(c.name, 0.0) >= ICC_THRESHOLD]
    return [
        "",
        "## Reproducibility (ICC)",
        "",
        "The ICC(3,1) sampling column gives each descriptor's intraclass correlation across",
        "samplings of the same analytic lesions (1 mm isotropic, 0.5×0.5×3 mm and",
        "0.8×0.8×5 mm, three poses each; 9 lesions), from `docs/icc.csv`, written by",
        "`python benchmarks/reproducibility_icc.py` (see `docs/reproducibility.md`).",
        f"Descriptors with ICC ≥ {ICC_THRESHOLD:g} — the usual radiomics selection",
        f"threshold — are marked ✓: {len(marked)} of the default row's",
        f"{len(groups.shape) + len(groups.compact) + len(groups.curvature)} shape and curvature "
        "columns.",
        "— means not measured or undefined (a constant column). The study ran with",
        "the default `weighting: area`.",
    ]


def _reader_reproducibility(groups: _ColumnGroups, readers: Mapping[str, float]) -> list[str]:
    def good(columns: list[Column]) -> str:
        count = sum(readers.get(c.name, 0.0) >= LIDC_ICC_THRESHOLD for c in columns)
        return f"{count} of {len(columns)}"

    text = (
        "The ICC(1) LIDC column is the inter-reader reproducibility on real nodules: the "
        "one-way random-effects ICC(1) of each column across the LIDC-IDRI readers' masks of "
        "the same nodule (development patients 0001–0500, nodules with at least three "
        "readers; readers are anonymous there, so no two-way model fits), from "
        "`docs/lidc_icc.csv`, written by `python benchmarks/lidc_icc.py` (see `docs/lidc.md`). "
        f"Columns with ICC(1) ≥ {LIDC_ICC_THRESHOLD:g} are marked ✓: "
        f"{good([*groups.shape, *groups.compact, *groups.curvature])} shape and curvature "
        f"columns, {good(groups.shape)} IBSI shape features and {good(groups.compact)} "
        "compact columns."
    )
    return ["", *textwrap.wrap(text, 88, break_on_hyphens=False)]


_COMPACT = [
    "",
    "## Compact descriptor set (`compact_*`)",
    "",
    "A few dozen interpretable, size-normalised columns for studies too small for the",
    "full groups (`lesioncurv.descriptors.compact`), chosen on the LIDC-IDRI development",
    "patients for their inter-reader reproducibility and on the synthetic cohorts for what",
    "they separate. They are in every row; `descriptor_set: compact` in the configuration",
    "gives rows of the identity, provenance, `shape_*` and `compact_*` columns only.",
    "",
    "- *Margin curvature*: triangular-method statistics and classes on the first",
    "  configured surface, each equal to that surface's column of the same name",
    "  (`compact_H_norm_sd` is `<surface>_triangular_H_norm_sd`).",
    "- *Spicules*: measured on the `spicule_surface` (default `sdf`: the mask",
    "  interpolated between slices, not smoothed, so thin protrusions stay) against a",
    "  heat-smoothed copy of that surface (one implicit cotangent heat step of",
    "  scale 0.2·R_eq, each piece's centroid and volume restored): heights along the",
    "  surface normal, protrusions and notches beyond t = max(0.05·R_eq, half the",
    "  smallest voxel spacing), spicules = connected protrusions whose peak reaches 2t",
    "  (`lesioncurv.descriptors.spicules`).",
    "",
]

_CONVENTIONS = [
    "",
    "## Conventions",
    "",
    '- Signs and units are those of docs/methods.md ("Conventions"): a sphere of',
    "  radius R has H = +1/R, G = +1/R²; H, k1, k2, kappa_G and curvedness in 1/mm,",
    "  G in 1/mm².",
    "- Every statistic is **area-weighted** with the per-vertex area A_p/3.",
    f"- A curvature with |kappa|·R_eq < {NUMERICAL_ZERO:g} (|G|·R_eq² for G) counts as 0:",
    "  flat terraces of raw meshes give ±1e-18 rounding noise whose sign would",
    "  otherwise scatter percentiles and the shape index.",
    "- `sd` is the population standard deviation; `kurtosis` is the **excess** kurtosis",
    "  (0 for a normal distribution); a point mass (sd ≈ 0) has skewness and kurtosis 0.",
    "- Percentiles are the weighted averaged inverse CDF (Hyndman & Fan definition 2,",
    '  numpy `method="averaged_inverted_cdf"` for equal weights).',
    "- `_norm_` columns are size-normalised: × R_eq (× R_eq² for G), with",
    "  R_eq = (3V/4π)^(1/3) from the mesh volume, so H·R_eq = 1 on any sphere.",
    "  Skewness and kurtosis are scale-free, so they have no `_norm_` twin.",
    f"- Shape classes by shape index S (Koenderink): {', '.join(SHAPE_INDEX_CLASSES)} on",
    "  [−1, −5/8), [−5/8, −3/8), [−3/8, −1/8), [−1/8, 1/8], (1/8, 3/8], (3/8, 5/8],",
    "  (5/8, 1]; a planar point (k1 = k2 = 0) has S = 0 and counts as saddle.",
    f"- Sign classes: elliptic kappa_G·R_eq ≥ {DEFAULT_FLAT_TOLERANCE:g}, hyperbolic",
    f"  ≤ −{DEFAULT_FLAT_TOLERANCE:g}, flat in between (default tolerance).",
    "- Spectra: area fraction per bin on fixed edges, with an `under` (x < first edge)",
    "  and an `over` (x > last edge) bin; inner bins are [e_i, e_i+1), the last one closed;",
    "  each spectrum sums to 1. The shape index lies in [−1, 1], so its spectrum has no",
    "  `under`/`over` bins when its edges span that range (they could only be 0).",
    "- A surface's area is `<surface>_vertex_area_total` (the per-vertex areas sum to",
    "  the mesh's area); R_eq is `shape_r_eq` (the size normalisation of every surface).",
    f"- Principal-direction alignment: |v·e_slice|, aligned within "
    f"{DEFAULT_ALIGNMENT_ANGLE_DEGREES:g}°.",
    "- Folding index and intrinsic curvature index are FreeSurfer's",
    "  (Van Essen & Drury 1997; Batchelor et al. 2002):",
    "  FI = Σ A·|k_major|(|k_major| − |k_minor|)/4π with |k_major| ≥ |k_minor|,",
    "  ICI = Σ_(G>0) A·G/4π.",
]

_MISSING_VALUES = [
    "",
    "## Missing and bad values",
    "",
    "A value is NaN only with a count beside it that says why:",
    "",
    "- non-finite per-vertex values are excluded from a quantity's statistics, integrals,",
    "  classes and spectra, and counted in `<method>_<quantity>_n_nonfinite`;",
    "- an empty mesh or zero total area gives NaN statistics (`n_vertices`,",
    "  `vertex_area_total` show it);",
    "- `_norm_` columns are NaN when `shape_r_eq` is not positive and finite;",
    "- `shape_n_undefined` counts the NaN shape features (degenerate lesions: a single",
    "  voxel, a flat mesh) and `n_nan_descriptors` the NaN curvature descriptors;",
    "- a lesion with fewer voxels than the configuration's `min_voxels` (default 1: none)",
    "  has `status` skipped, `error` `LesionTooSmall: ...` and NaN in every feature cell;",
    "  its identity and `diagnostics_*` cells are filled.",
    "",
    "## Provenance (`diagnostics_*`)",
    "",
    "As in PyRadiomics, every row says what made it: the versions of numpy, scipy,",
    "scikit-image, numba, SimpleITK, nibabel and Python (lesioncurv's is",
    "`lesioncurv_version`); `diagnostics_config_sha256`, the SHA-256 of the full",
    "configuration as canonical JSON (same digest, same configuration);",
    "`diagnostics_surface_options`, every surface's mode and effective options as JSON;",
    "`diagnostics_mask_sha256`, the SHA-256 of the **whole** mask file (a DICOM folder:",
    "its files by sorted name; an in-memory mask: its labels and affine); the mask's",
    "grid size, the lesion's voxel count and its bounding box in voxel indices and in",
    "LPS mm (the voxel spacing is `spacing_i/j/k`); and `diagnostics_datetime_utc`, when",
    "the row was computed. `diagnostics_datetime_utc` and `elapsed_s` differ between",
    "runs of the same work (`lesioncurv.rows.TIMING_COLUMNS`): leave them out when",
    "comparing rows. Error rows of a batch fill only the identity columns.",
]


def _default_configuration() -> list[str]:
    out = [
        "",
        "## Default configuration",
        "",
        f"- methods: {', '.join(f'`{m}`' for m in DEFAULT_METHODS)}",
        f"- percentiles: {', '.join(f'{q:g}' for q in DEFAULT_PERCENTILES)}",
    ]
    for q, bins in DEFAULT_SPECTRUM_BINS.items():
        absolute, normalised = bins.absolute, bins.normalised
        unit = QUANTITIES[q].unit
        text = f"- spectrum of `{q}`: absolute edges {absolute[0]:g} … {absolute[-1]:g}"
        text += (
            f" {unit} ({len(absolute) - 1} bins)" if unit != "1" else f" ({len(absolute) - 1} bins)"
        )
        if normalised:
            text += (
                f"; normalised edges {normalised[0]:g} … {normalised[-1]:g}"
                f" ({len(normalised) - 1} bins)"
            )
        out.append(text)
    return out


def _methods_and_quantities() -> list[str]:
    out = ["", "## Methods", ""]
    for name in DEFAULT_METHODS:
        method = METHODS[name]
        out.append(
            f"- `{name}`: {method.description}; quantities "
            f"{', '.join(f'`{q}`' for q in method.quantities)}."
        )
    out += ["", "## Quantities", ""]
    for quantity in QUANTITIES.values():
        out.append(f"- `{quantity.name}` ({quantity.unit}): {quantity.meaning}")
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Write (or check) ``docs/features.md``; optionally regenerate the column snapshot."""
    parser = argparse.ArgumentParser(
        prog="python -m lesioncurv.document", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--check", action="store_true", help="exit 1 if docs/features.md is stale")
    parser.add_argument(
        "--write-expected-columns",
        action="store_true",
        help="also regenerate tests/data/expected_row_columns.txt (changes the pinned header)",
    )
    args = parser.parse_args(argv)
    text = features_markdown()
    if args.check:
        current = FEATURES_PATH.read_text(encoding="utf-8") if FEATURES_PATH.exists() else ""
        if current != text:
            print(f"{FEATURES_PATH} is out of date; run python -m lesioncurv.document")
            return 1
        print(f"{FEATURES_PATH} is up to date")
        return 0
    FEATURES_PATH.write_text(text, encoding="utf-8")
    print(f"wrote {FEATURES_PATH}")
    if args.write_expected_columns:
        names = default_column_names()
        EXPECTED_COLUMNS_PATH.write_text("\n".join(names) + "\n", encoding="utf-8")
        print(f"wrote {EXPECTED_COLUMNS_PATH} ({len(names)} columns)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
