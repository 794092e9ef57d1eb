"""Inter-reader reproducibility on LIDC-IDRI: one-way ICC(1) of every column across readers.

Design. *Subjects* are the nodules of the development patients (0001–0500)
that at least three readers outlined; the *measurements* of a subject are
its readers' masks, each run through ``lesioncurv batch`` (one row per
annotation, ``lesioncurv lidc export --readers all``). LIDC-IDRI's readers are
anonymous and differ from nodule to nodule, so a reader is no fixed rater and
the two-way ICCs do not apply: the one-way random-effects model (Shrout &
Fleiss 1979, ICC(1); McGraw & Wong 1996, ICC(1)) with unequal group sizes,
g nodules of n_i readers each, N = Σ n_i::

    MSB = Σ_i n_i (ȳ_i − ȳ)² / (g − 1)
    MSW = Σ_i Σ_j (y_ij − ȳ_i)² / (N − g)
    n0  = (N − Σ n_i² / N) / (g − 1)
    ICC(1) = (MSB − MSW) / (MSB + (n0 − 1) MSW)

A reading whose value is NaN is left out; a nodule left with fewer than two
readings is dropped; a column with no within- and no between-nodule variance
has ICC NaN.

Run from the repository root (a few seconds on an existing batch output)::

    python benchmarks/lidc_icc.py --features /work/lidc_dev/features_default.csv

writes ``docs/lidc_icc.csv`` (``column,icc,n_nodules``) and prints the
fractions of columns with ICC ≥ 0.75 and ≥ 0.9 per column family.
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lesioncurv.config import CURVATURE_METHODS  # noqa: E402

__all__ = ["family", "icc_1", "icc_table", "main", "summary_markdown"]

NODULE_KEY = ["patient_id", "scan_id", "nodule"]
MIN_READERS = 3
#: Development patients (the held-out 0501–1012 are never read).
DEVELOPMENT = range(1, 501)
THRESHOLDS = (0.75, 0.9)
#: Per-surface columns that are the mesh's size or counts, not descriptors of a family.
_SURFACE_BOOKKEEPING = (
    "_n_vertices",
    "_n_faces",
    "_n_nan_descriptors",
    "_mesh_volume",
    "_surface_area",
    "_vertex_area_total",
    "_normalisation_radius",
    "_gauss_bonnet_2pi_chi",
)


def icc_1(values: np.ndarray, groups: np.ndarray) -> tuple[float, int]:
    """Return the one-way ICC(1) of ``values`` grouped by ``groups`` and the groups used.

    NaN readings are left out, then groups with fewer than two readings.
    """
    values = np.asarray(values, dtype=np.float64)
    finite = np.isfinite(values)
    _, codes = np.unique(np.asarray(groups)[finite], return_inverse=True)
    y = values[finite]
    counts = np.bincount(codes)
    keep = counts[codes] >= 2
    _, codes = np.unique(codes[keep], return_inverse=True)
    y = y[keep]
    counts = np.bincount(codes)
    g, total = counts.size, int(counts.sum())
    if g < 2 or total <= g:
        return float("nan"), g
    means = np.bincount(codes, weights=y) / counts
    grand = y.mean()
    msb = float(np.sum(counts * (means - grand) ** 2)) / (g - 1)
    msw = float(np.sum((y - means[codes]) ** 2)) / (total - g)
    n0 = (total - float(np.sum(counts**2)) / total) / (g - 1)
    denominator = msb + (n0 - 1.0) * msw
    if not denominator > 0.0:
        return float("nan"), g
    return (msb - msw) / denominator, g


def _numeric_columns(frame: pd.DataFrame) -> list[str]:
    """Return the shape, curvature and compact columns (not identity, ratings or counts)."""
    start = frame.columns.get_loc("shape_mesh_volume")
    skip = {"shape_n_undefined"}
    found = []
    for column in frame.columns[start:]:
        if column in skip or column.endswith("_n_nonfinite"):
            continue
        if pd.api.types.is_numeric_dtype(frame[column]):
            found.append(column)
    return found


def icc_table(frame: pd.DataFrame, *, min_readers: int = MIN_READERS) -> pd.DataFrame:
    """Return ``column, icc, n_nodules`` for every numeric descriptor column of ``frame``."""
    readers = frame.groupby(NODULE_KEY)["case_id"].transform("size")
    part = frame[readers >= min_readers]
    groups = part[NODULE_KEY].astype(str).agg("/".join, axis=1).to_numpy()
    rows = []
    for column in _numeric_columns(part):
        icc, used = icc_1(part[column].to_numpy(dtype=np.float64), groups)
        rows.append({"column": column, "icc": icc, "n_nodules": used})
    return pd.DataFrame(rows)


def family(column: str) -> str:
    """Return the family of a column: shape, compact, or ``<method>`` / its kind on a surface."""
    if column.startswith("shape_"):
        return "shape (IBSI)"
    if column.startswith("compact_"):
        return "compact"
    if column.endswith(_SURFACE_BOOKKEEPING):
        return "surface size and counts"
    for method in CURVATURE_METHODS:
        if re.search(rf"_{method}_", column):
            return method
    if "_spicule" in column:
        return "spicules"
    if "_principal_direction_" in column:
        return "principal direction"
    return "surface size and counts"


def summary_markdown(table: pd.DataFrame) -> str:
    """Return the per-family fractions of columns with ICC ≥ 0.75 and ≥ 0.9 as markdown."""
    table = table.assign(family=table["column"].map(family))
    lines = [
        "| family | columns | ICC defined | ICC ≥ 0.75 | ICC ≥ 0.9 | median ICC |",
        "|---|---|---|---|---|---|",
    ]
    for name, part in table.groupby("family", sort=False):
        icc = part["icc"].to_numpy(dtype=np.float64)
        defined = icc[np.isfinite(icc)]
        cells = [f"{np.mean(defined >= t):.0%}" if defined.size else "—" for t in THRESHOLDS]
        median = f"{np.median(defined):.2f}" if defined.size else "—"
        lines.append(
            f"| {name} | {len(part)} | {defined.size} | {cells[0]} | {cells[1]} | {median} |"
        )
    return "\n".join(lines)


def _development_rows(features_csv: Path) -> pd.DataFrame:
    frame = pd.read_csv(features_csv, low_memory=False)
    number = frame["patient_id"].str.extract(r"LIDC-IDRI-(\d{4})", expand=False).astype(int)
    frame = frame[number.isin(DEVELOPMENT)]
    bad = frame[frame["status"] != "ok"]
    if len(bad):
        raise SystemExit(f"{features_csv}: {len(bad)} rows are not ok")
    return frame.reset_index(drop=True)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--features", required=True, type=Path, help="batch output, readers all")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "lidc_icc.csv")
    parser.add_argument("--min-readers", type=int, default=MIN_READERS)
    args = parser.parse_args(argv)
    frame = _development_rows(args.features)
    table = icc_table(frame, min_readers=args.min_readers)
    with args.out.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(["column", "icc", "n_nodules"])
        for row in table.itertuples():
            writer.writerow([row.column, f"{row.icc:.4f}", row.n_nodules])
    print(f"wrote {args.out} ({len(table)} columns, {table['n_nodules'].max()} nodules)")
    print(summary_markdown(table))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
