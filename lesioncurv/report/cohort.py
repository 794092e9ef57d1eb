"""The cohort report: distributions of chosen descriptors across the rows of a features CSV.

Rows whose ``status`` is not ``ok`` (failed cases) are left out. When the CSV
has a ``class`` column, each descriptor is drawn as one box per class with
the cases on top (jittered strip), so classes can be compared at a glance.
"""

from __future__ import annotations

import csv
import textwrap
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lesioncurv.errors import ConfigError

__all__ = [
    "DEFAULT_COHORT_COLUMNS",
    "CohortData",
    "cohort_figure",
    "cohort_summary",
    "read_cohort",
]

#: Default descriptors, in order; ``{s}`` is the first surface's name. Those
#: absent from the CSV (e.g. a method not configured) are skipped.
DEFAULT_COHORT_COLUMNS: tuple[str, ...] = (
    "shape_sphericity",
    "shape_mesh_volume",
    "shape_elongation",
    "{s}_triangular_H_norm_p05",
    "{s}_triangular_H_norm_p50",
    "{s}_triangular_H_norm_p95",
    "{s}_laplace_beltrami_H_norm_p95",
    "{s}_triangular_kappa_G_norm_sd",
    "{s}_triangular_bending_energy",
)
GROUP_COLUMN = "class"


@dataclass(frozen=True)
class CohortData:
    """Numeric columns of the usable rows of a features CSV, and each row's group."""

    source: str
    columns: list[str]
    values: dict[str, np.ndarray]
    groups: np.ndarray
    n_failed: int


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return float("nan")


def _first_surface(header: Sequence[str]) -> str | None:
    for column in header:
        if column.endswith("_triangular_H_mean"):
            return column.removesuffix("_triangular_H_mean")
    return None


def read_cohort(path: str | Path, *, columns: Sequence[str] | None = None) -> CohortData:
    """Return the chosen numeric columns of a features CSV (rows with status ``ok``).

    Parameters
    ----------
    path : str or Path
        A CSV written by ``lesioncurv extract`` / ``batch`` (or any CSV with
        a header; ``status`` and ``class`` columns are optional).
    columns : sequence of str, optional
        Descriptors to read; default :data:`DEFAULT_COHORT_COLUMNS` (those present).

    Raises
    ------
    ConfigError
        The file cannot be read, has no usable row, or lacks a requested column.
    """
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8") as handle:
            reader = csv.DictReader(handle)
            header = list(reader.fieldnames or [])
            records = list(reader)
    except OSError as error:
        raise ConfigError(f"{path}: cannot read the features CSV ({error.strerror})") from error
    if not header:
        raise ConfigError(f"{path}: the features CSV has no header")
    failed = [r for r in records if r.get("status", "ok") not in ("ok", "")]
    records = [r for r in records if r.get("status", "ok") in ("ok", "")]
    if not records:
        raise ConfigError(f"{path}: no row with status 'ok' to report on")
    if columns is None:
        surface = _first_surface(header)
        chosen = [c.format(s=surface) for c in DEFAULT_COHORT_COLUMNS if surface or "{s}" not in c]
        chosen = [c for c in chosen if c in header]
        if not chosen:
            raise ConfigError(
                f"{path}: none of the default descriptors is in the CSV; pass columns=[...]"
            )
    else:
        chosen = list(columns)
        missing = [c for c in chosen if c not in header]
        if missing:
            hint = ", ".join(c for c in header[:8])
            raise ConfigError(
                f"{path}: columns {missing} are not in the CSV (it has e.g. {hint}, ...)"
            )
    values = {c: np.array([_number(r[c]) for r in records]) for c in chosen}
    if GROUP_COLUMN in header:
        groups = np.array([r[GROUP_COLUMN] or "(none)" for r in records], dtype=object)
    else:
        groups = np.full(len(records), "all", dtype=object)
    return CohortData(
        source=str(path), columns=chosen, values=values, groups=groups, n_failed=len(failed)
    )


def _group_order(groups: np.ndarray) -> list[str]:
    # The order of first appearance: the CSV's own (usually meaningful) class order.
    return list(dict.fromkeys(str(g) for g in groups))


def cohort_summary(data: CohortData) -> list[dict[str, Any]]:
    """Return one dict per (column, group): n, median, 25th and 75th percentile (NaN dropped)."""
    out = []
    for column in data.columns:
        for group in _group_order(data.groups):
            values = data.values[column][data.groups == group]
            values = values[np.isfinite(values)]
            if values.size:
                q25, q50, q75 = np.percentile(values, [25, 50, 75])
            else:
                q25 = q50 = q75 = float("nan")
            out.append(
                {
                    "column": column,
                    "group": group,
                    "n": int(values.size),
                    "median": float(q50),
                    "q25": float(q25),
                    "q75": float(q75),
                }
            )
    return out


def cohort_figure(data: CohortData, *, seed: int = 0) -> Any:
    """Return a matplotlib ``Figure`` with one box-and-strip panel per descriptor.

    ``seed`` fixes the horizontal jitter of the strip points (reproducible
    pictures).
    """
    from matplotlib import colormaps
    from matplotlib.figure import Figure

    order = _group_order(data.groups)
    n = len(data.columns)
    n_cols = min(3, n)
    n_rows = int(np.ceil(n / n_cols))
    # Wide enough for the file name on one title line (about 10 characters per inch).
    width = max(4.6 * n_cols, 0.1 * len(Path(data.source).name) + 1.0)
    fig = Figure(figsize=(width, 3.6 * n_rows + 0.6), dpi=100, layout="constrained")
    axes = fig.subplots(n_rows, n_cols, squeeze=False)
    palette = colormaps["tab10"]
    rng = np.random.default_rng(seed)
    for index, column in enumerate(data.columns):
        ax = axes.flat[index]
        series = [data.values[column][data.groups == g] for g in order]
        finite = [s[np.isfinite(s)] for s in series]
        positions = np.arange(1, len(order) + 1)
        plotted = [i for i, s in enumerate(finite) if s.size]
        if plotted:
            boxes = ax.boxplot(
                [finite[i] for i in plotted],
                positions=positions[plotted],
                widths=0.55,
                showfliers=False,
                patch_artist=True,
            )
            for box, i in zip(boxes["boxes"], plotted, strict=True):
                box.set_facecolor((*palette(i % 10)[:3], 0.25))
                box.set_edgecolor(palette(i % 10))
        for i, values in enumerate(finite):
            jitter = rng.uniform(-0.16, 0.16, values.size)
            ax.scatter(positions[i] + jitter, values, s=12, color=palette(i % 10), alpha=0.8, lw=0)
        ax.set_xticks(positions, [f"{g}\n(n={s.size})" for g, s in zip(order, finite, strict=True)])
        ax.set_title(column, fontsize=9)
        ax.tick_params(labelsize=8)
        ax.grid(axis="y", alpha=0.3)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    failed = f", {data.n_failed} failed rows left out" if data.n_failed else ""
    title = (
        f"lesioncurv cohort report — {Path(data.source).name}: {data.groups.size} lesions{failed}"
    )
    # Wrapped to the figure's width (about 10 characters of 12 pt per inch): one
    # narrow panel would otherwise clip a long title on both sides.
    width = int(fig.get_figwidth() * 10)
    lines = textwrap.wrap(title, width=max(width, 24), break_long_words=False)
    fig.suptitle("\n".join(lines), fontsize=12)
    return fig
