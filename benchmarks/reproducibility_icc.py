"""Reproducibility of every descriptor across voxel samplings: ICC(3,1) (issue 6, item 4).

Design. *Subjects* are noise-free analytic lesions drawn with
:func:`phantoms.cohort.draw_lesion` (3 smooth, 3 lobulated, 3 spiculated by
default; body, margin and pose from ``default_rng([seed, 1 + class, n])``).
*Raters* are samplings: every subject is rendered with
:func:`phantoms.render.render_mask` at each voxel spacing (1×1×1,
0.5×0.5×3 and 0.8×0.8×5 mm) in each of three poses (pose 0: the lesion as
drawn; poses 1 and 2: an extra uniform random rotation, the same for every
subject), each rendering with its own random sub-voxel offset. So a rater is
a (spacing, pose) pair, k = 9 raters by default, and every subject is seen by
every rater. There is no segmentation noise: what varies is sampling alone.

Every rendering goes through :func:`lesioncurv.extract` with one named surface
per surface mode (``raw_*``, ``sdf_*``, ...), so every descriptor of every mode
gets an ICC.

ICC(3,1) — two-way mixed effects, consistency, single measurement (Shrout &
Fleiss 1979; McGraw & Wong 1996 "ICC(C,1)"). For an n × k table Y (subjects ×
raters) with grand mean ȳ, subject means ȳ_i. and rater means ȳ_.j::

    SSR = k Σ_i (ȳ_i. − ȳ)²          MSR = SSR / (n − 1)
    SSC = n Σ_j (ȳ_.j − ȳ)²
    SSE = Σ_ij (y_ij − ȳ)² − SSR − SSC   MSE = SSE / ((n − 1)(k − 1))

    ICC(3,1) = (MSR − MSE) / (MSR + (k − 1) MSE)

Consistency ignores a constant offset between raters (e.g. every 5 mm
rendering reading 10 % low); the absolute-agreement ICC(A,1) =
(MSR − MSE) / (MSR + (k − 1) MSE + k (MSC − MSE) / n), MSC = SSC / (k − 1),
does not, and is reported beside it in the summary. A descriptor that is NaN
for some rendering is scored on the subjects complete for every rater (at
least 3, else NaN); a descriptor with no variance at all has ICC NaN.

Run from the repository root (about 20 s on 2 cores)::

    python benchmarks/reproducibility_icc.py --jobs 2

writes ``docs/icc.csv`` (``column,icc``: every numeric descriptor column of
the study configuration, ICC(3,1) to 4 decimals, ``nan`` when undefined) and
``docs/reproducibility.md``; the per-rendering rows are cached in
``out/icc/rows.csv``.
"""

from __future__ import annotations

import argparse
import csv
import re
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import lesioncurv
from lesioncurv.config import CURVATURE_METHODS
from phantoms.cohort import CLASSES, draw_lesion
from phantoms.render import render_mask
from phantoms.shapes import random_rotation

SPACINGS: tuple[tuple[float, float, float], ...] = (
    (1.0, 1.0, 1.0),
    (0.5, 0.5, 3.0),
    (0.8, 0.8, 5.0),
)
MODES: tuple[str, ...] = (
    "raw",
    "sdf",
    "sdf_gauss",
    "sdf_gauss_detail",
    "sdf_gauss_spicules",
    "taubin",
)
SPACING_NAMES = {f"s{i}": "×".join(f"{v:g}" for v in sp) + " mm" for i, sp in enumerate(SPACINGS)}
N_POSES = 3
THRESHOLD = 0.9

# Per-surface columns that are counts or bookkeeping (left out of the ICC list).
_BOOKKEEPING = ("_n_nonfinite", "_n_nan_descriptors", "_n_invalid", "shape_n_undefined")


def icc_3_1(table: np.ndarray) -> float:
    """Return ICC(3,1) of an (n subjects, k raters) table (see the module notes)."""
    return _icc(table)[0]


def icc_a_1(table: np.ndarray) -> float:
    """Return the absolute-agreement ICC(A,1) of an (n subjects, k raters) table."""
    return _icc(table)[1]


def _icc(table: np.ndarray) -> tuple[float, float]:
    y = np.asarray(table, dtype=np.float64)
    y = y[np.all(np.isfinite(y), axis=1)]
    n, k = y.shape
    if n < 3 or k < 2:
        return float("nan"), float("nan")
    grand = y.mean()
    ssr = k * np.sum((y.mean(axis=1) - grand) ** 2)
    ssc = n * np.sum((y.mean(axis=0) - grand) ** 2)
    sse = np.sum((y - grand) ** 2) - ssr - ssc
    msr = ssr / (n - 1)
    msc = ssc / (k - 1)
    mse = max(sse, 0.0) / ((n - 1) * (k - 1))
    scale = max(abs(grand), float(np.abs(y).max()), 1e-300)
    if msr + (k - 1) * mse <= 1e-24 * scale**2:
        return float("nan"), float("nan")
    consistency = (msr - mse) / (msr + (k - 1) * mse)
    agreement = (msr - mse) / (msr + (k - 1) * mse + k * (msc - mse) / n)
    return float(consistency), float(agreement)


def subjects(n_per_class: int, seed: int) -> list[tuple[str, Any]]:
    """Return ``(subject_id, shape)``: ``n_per_class`` analytic lesions of every cohort class."""
    found = []
    for class_index, case_class in enumerate(CLASSES):
        for number in range(n_per_class):
            rng = np.random.default_rng([seed, 1 + class_index, number])
            shape, _, _ = draw_lesion(case_class, rng)
            found.append((f"{case_class}_{number}", shape))
    return found


def raters(seed: int, spacings: Sequence[Sequence[float]] = SPACINGS) -> list[dict[str, Any]]:
    """Return the samplings: one per (spacing, pose), each with its own sub-voxel offset."""
    rng = np.random.default_rng([seed, 99])
    turns = [np.eye(3)] + [random_rotation(rng) for _ in range(N_POSES - 1)]
    found = []
    for p, turn in enumerate(turns):
        for s, spacing in enumerate(spacings):
            found.append(
                {
                    "rater": f"s{s}_p{p}",
                    "spacing": tuple(float(v) for v in spacing),
                    "turn": turn,
                    "offset": tuple(float(v) for v in rng.uniform(0.0, 1.0, 3)),
                }
            )
    return found


def study_config(modes: Sequence[str] = MODES) -> dict[str, Any]:
    """Return the extraction configuration: one named surface per mode (name = mode)."""
    return lesioncurv.load_config({"surfaces": [{"name": m, "mode": m} for m in modes]})


def _one(job: tuple[str, Any, dict[str, Any], dict[str, Any]]) -> dict[str, Any]:
    subject_id, shape, rater, config = job
    posed = replace(shape, rotation=rater["turn"] @ shape.rotation)
    mask = render_mask(posed, spacing=rater["spacing"], offset=rater["offset"], margin=3)
    rows = lesioncurv.extract(mask, config=config, case_id=f"{subject_id}_{rater['rater']}")
    row = rows[0]
    row.update({"subject": subject_id, "rater": rater["rater"]})
    return row


def measure(
    *, n_per_class: int, seed: int, modes: Sequence[str], jobs: int, cache: Path
) -> list[dict[str, Any]]:
    """Return one extracted row per (subject, rater); cached as CSV in ``cache``."""
    if cache.exists():
        with cache.open(newline="") as handle:
            return list(csv.DictReader(handle))
    config = study_config(modes)
    work = [
        (subject_id, shape, rater, config)
        for subject_id, shape in subjects(n_per_class, seed)
        for rater in raters(seed)
    ]
    started = time.perf_counter()
    rows: list[dict[str, Any]] = []
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        for index, row in enumerate(pool.map(_one, work, chunksize=1)):
            rows.append(row)
            print(
                f"{index + 1}/{len(work)} {row['case_id']} {row['status']} "
                f"({time.perf_counter() - started:.0f} s)",
                file=sys.stderr,
                flush=True,
            )
    cache.parent.mkdir(parents=True, exist_ok=True)
    columns = ["subject", "rater"] + [c for c in rows[0] if c not in ("subject", "rater")]
    with cache.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)
    return rows


def descriptor_columns(config: dict[str, Any], modes: Sequence[str]) -> list[str]:
    """Return the numeric descriptor columns scored: shape features and every surface's columns."""
    prefixes = ("shape_", *(f"{m}_" for m in modes))
    return [
        c
        for c in lesioncurv.row_columns(config)
        if c.startswith(prefixes) and not c.endswith(_BOOKKEEPING)
    ]


def icc_table(
    rows: Sequence[dict[str, Any]], columns: Sequence[str]
) -> dict[str, tuple[float, float]]:
    """Return column -> (ICC(3,1), ICC(A,1)) over the subjects × raters of ``rows``."""
    subject_ids = list(dict.fromkeys(r["subject"] for r in rows))
    rater_ids = list(dict.fromkeys(r["rater"] for r in rows))
    index = {(r["subject"], r["rater"]): r for r in rows}
    result = {}
    for column in columns:
        table = np.full((len(subject_ids), len(rater_ids)), np.nan)
        for i, s in enumerate(subject_ids):
            for j, k in enumerate(rater_ids):
                row = index.get((s, k))
                if row is not None and row.get("status") == "ok":
                    try:
                        table[i, j] = float(row[column])
                    except (TypeError, ValueError):
                        pass
        result[column] = _icc(table)
    return result


def _group(column: str, modes: Sequence[str]) -> tuple[str, str]:
    """Return (surface, family) of a column: family is a method, 'mesh' or 'shape'."""
    if column.startswith("shape_"):
        return "shape", "shape"
    for mode in sorted(modes, key=len, reverse=True):
        if column.startswith(f"{mode}_"):
            rest = column[len(mode) + 1 :]
            for method in CURVATURE_METHODS:
                if rest.startswith(f"{method}_"):
                    return mode, method
            return mode, "mesh"
    return "?", "?"


def _statistic(column: str) -> str:
    """Return the kind of statistic a descriptor column is (for the summary by kind)."""
    if "_spectrum_" in column:
        return "spectrum bins"
    if "_class_" in column:
        return "shape-class fractions"
    if "_principal_direction_" in column:
        return "principal-direction alignment"
    if column.endswith(("_skewness", "_kurtosis")):
        return "skewness, kurtosis"
    if re.search(r"(_integral|_integral_norm|_energy|_index)$", column):
        return "integrals and indices"
    if re.search(r"_norm_(mean|sd|p\d+)$", column):
        return "size-normalised mean, sd, percentiles"
    if re.search(r"_(mean|sd|p\d+)$", column):
        return "absolute mean, sd, percentiles"
    return "mesh size and counts"


def summary_markdown(
    iccs: dict[str, tuple[float, float]], modes: Sequence[str], *, n: int, k: int, seconds: float
) -> str:
    def frac(values: list[float]) -> str:
        finite = [v for v in values if np.isfinite(v)]
        if not finite:
            return "—"
        return f"{np.mean([v >= THRESHOLD for v in finite]):.2f} ({len(finite)})"

    families = [*CURVATURE_METHODS, "mesh"]
    lines = [
        "| surface | " + " | ".join(families) + " | all descriptors | median ICC |",
        "|---|" + "---|" * (len(families) + 2),
    ]
    for mode in modes:
        cells = []
        everything = []
        for family in families:
            values = [v[0] for c, v in iccs.items() if _group(c, modes) == (mode, family)]
            everything += values
            cells.append(frac(values))
        finite = [v for v in everything if np.isfinite(v)]
        median = f"{np.median(finite):.3f}" if finite else "—"
        lines.append(f"| `{mode}` | " + " | ".join(cells) + f" | {frac(everything)} | {median} |")
    shape_values = [v[0] for c, v in iccs.items() if c.startswith("shape_")]
    lines.append(
        "| IBSI `shape_*` | "
        + " | ".join("" for _ in families)
        + f" | {frac(shape_values)} | {np.nanmedian(shape_values):.3f} |"
    )
    table_kind = [
        "| statistic | " + " | ".join(f"`{m}`" for m in modes) + " |",
        "|---|" + "---|" * len(modes),
    ]
    kinds = sorted({_statistic(c) for c in iccs if not c.startswith("shape_")})
    for kind in kinds:
        cells = []
        for mode in modes:
            values = [
                v[0]
                for c, v in iccs.items()
                if _group(c, modes)[0] == mode and _statistic(c) == kind
            ]
            cells.append(frac(values))
        table_kind.append(f"| {kind} | " + " | ".join(cells) + " |")
    agreement = [
        "| surface | ICC(3,1) ≥ 0.9 | ICC(A,1) ≥ 0.9 |",
        "|---|---|---|",
    ]
    for mode in modes:
        c3 = [v[0] for c, v in iccs.items() if _group(c, modes)[0] == mode]
        ca = [v[1] for c, v in iccs.items() if _group(c, modes)[0] == mode]
        agreement.append(f"| `{mode}` | {frac(c3)} | {frac(ca)} |")
    shape_a = [v[1] for c, v in iccs.items() if c.startswith("shape_")]
    agreement.append(f"| IBSI `shape_*` | {frac(shape_values)} | {frac(shape_a)} |")
    return "\n".join(
        [
            f"n = {n} subjects × k = {k} raters; "
            + (f"extraction took {seconds:.0f} s." if seconds >= 1 else "rows from the cache."),
            "",
            "Fraction of descriptors with ICC(3,1) ≥ 0.9 (number of descriptors with a defined ICC "
            "in brackets), by surface mode and curvature method (`mesh`: the surface's "
            "principal-direction columns, vertex count and mesh volume/area):",
            "",
            *lines,
            "",
            "By kind of statistic (all methods pooled):",
            "",
            *table_kind,
            "",
            "Consistency vs absolute agreement (all descriptors of a surface):",
            "",
            *agreement,
        ]
    )


def pose_only_markdown(
    rows: Sequence[dict[str, Any]], columns: Sequence[str], modes: Sequence[str]
) -> str:
    """Return the fraction with ICC(3,1) >= 0.9 when the raters are the poses of one spacing."""
    spacings = sorted({r["rater"].split("_")[0] for r in rows})
    lines = [
        "Pose and offset only: raters = the 3 poses at one spacing (fraction of "
        "descriptors with ICC(3,1) ≥ 0.9):",
        "",
        "| surface | " + " | ".join(f"{SPACING_NAMES.get(s, s)}" for s in spacings) + " |",
        "|---|" + "---|" * len(spacings),
    ]
    per_spacing = {
        s: icc_table([r for r in rows if r["rater"].startswith(f"{s}_")], columns) for s in spacings
    }
    for mode in [*modes, "shape"]:
        cells = []
        for s in spacings:
            values = [
                v[0]
                for c, v in per_spacing[s].items()
                if _group(c, modes)[0] == mode and np.isfinite(v[0])
            ]
            cells.append(f"{np.mean([v >= THRESHOLD for v in values]):.2f}" if values else "—")
        name = "IBSI `shape_*`" if mode == "shape" else f"`{mode}`"
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n-per-class", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--modes", nargs="+", default=list(MODES))
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--cache", default="out/icc/rows.csv")
    parser.add_argument("--csv", default="docs/icc.csv")
    parser.add_argument("--summary", default="out/icc/summary.md")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    rows = measure(
        n_per_class=args.n_per_class,
        seed=args.seed,
        modes=args.modes,
        jobs=args.jobs,
        cache=Path(args.cache),
    )
    seconds = time.perf_counter() - started
    bad = [r["case_id"] for r in rows if r["status"] != "ok"]
    if bad:
        print(f"warning: {len(bad)} renderings failed: {bad}", file=sys.stderr)
    columns = descriptor_columns(study_config(args.modes), args.modes)
    iccs = icc_table(rows, columns)
    Path(args.csv).parent.mkdir(parents=True, exist_ok=True)
    with open(args.csv, "w", newline="") as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(["column", "icc"])
        for column in columns:
            value = iccs[column][0]
            text = f"{value:.4f}" if np.isfinite(value) else "nan"
            writer.writerow([column, "0.0000" if text == "-0.0000" else text])
    n = len({r["subject"] for r in rows})
    k = len({r["rater"] for r in rows})
    text = summary_markdown(iccs, args.modes, n=n, k=k, seconds=seconds)
    text += "\n\n" + pose_only_markdown(rows, columns, args.modes)
    Path(args.summary).parent.mkdir(parents=True, exist_ok=True)
    Path(args.summary).write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
