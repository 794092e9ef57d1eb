"""Benchmark: how many of a synthetic lesion's spicules the two spicule counts find (issue 13).

On the repository's phantom cohort and the independently parameterised one
(``lesioncurv phantom cohort --variant default|independent``, 40 lesions per
class, seed 0 — the cohorts and the default-configuration features of
``bench_cohort_targets.py``, reused from ``--out``), prints:

1. for ``compact_thin_part_count`` (voxels a ball of radius 0.3 R_eq cannot
   reach, ``lesioncurv.descriptors.thin_parts``) and ``compact_spicule_count``
   (protrusions above a heat-smoothed surface, ``descriptors.spicules``): the
   mean count per class, the generator's own mean number of spicules, the
   correlation of count and truth over the spiculated lesions, and the ROC AUC
   of the count alone, smooth vs spiculated;
2. the choice of the thin-part thresholds: for a grid of opening radius ρ,
   smallest length and slenderness (each a fraction of R_eq, or a ratio), the
   count's AUC and its mean false count per smooth lesion, from
   :func:`~lesioncurv.descriptors.thin_parts.thin_part_descriptors` on every
   mask of the two classes.

Run from the repository root (``pip install ".[examples]"`` for scikit-learn)::

    python benchmarks/bench_spicule_counts.py --out /tmp/cohorts [--no-grid]
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_cohort_targets import VARIANTS, _features

from lesioncurv import read_mask
from lesioncurv.descriptors.thin_parts import thin_part_descriptors

COUNTS = ("compact_thin_part_count", "compact_spicule_count")
#: (opening radius / R_eq, smallest length / R_eq, slenderness; 0: no slenderness test)
GRID = tuple(itertools.product((0.2, 0.3), (0.05, 0.1, 0.2), (0.0, 2.0, 3.0)))


def _auc(positive: np.ndarray, negative: np.ndarray) -> float:
    from sklearn.metrics import roc_auc_score

    labels = np.r_[np.ones(len(positive)), np.zeros(len(negative))]
    return float(roc_auc_score(labels, np.r_[positive, negative]))


def count_table(frame) -> list[str]:  # type: ignore[no-untyped-def]
    """Return the markdown rows of part 1 for one cohort's features."""
    spiculated = frame[frame["class"] == "spiculated"]
    truth = spiculated["n_spicules"].to_numpy(np.float64)
    rows = []
    for column in COUNTS:
        means = frame.groupby("class")[column].mean()
        found = spiculated[column].to_numpy(np.float64)
        smooth = frame.loc[frame["class"] == "smooth", column].to_numpy(np.float64)
        rows.append(
            f"| `{column}` | {means['smooth']:.2f} | {means['lobulated']:.2f} | "
            f"{means['spiculated']:.2f} of {truth.mean():.2f} | "
            f"{np.corrcoef(found, truth)[0, 1]:.2f} | {_auc(found, smooth):.3f} |"
        )
    return rows


def grid_rows(frame) -> list[str]:  # type: ignore[no-untyped-def]
    """Return the markdown rows of part 2: every grid point's AUC and false count."""
    chosen = frame[frame["class"].isin(["smooth", "spiculated"])]
    counts = {point: [] for point in GRID}
    for source in chosen["source"]:
        mask = read_mask(source)
        voxels = mask.labels > 0
        r_eq = float(np.cbrt(3.0 * voxels.sum() * mask.voxel_volume / (4.0 * np.pi)))
        for scale, height, slenderness in GRID:
            found = thin_part_descriptors(
                voxels, mask.spacing, r_eq=r_eq, scale=scale, height=height,
                slenderness=slenderness,
            )  # fmt: skip
            counts[(scale, height, slenderness)].append(found["thin_part_count"])
    spiculated = (chosen["class"] == "spiculated").to_numpy()
    rows = []
    for point, values in counts.items():
        found = np.asarray(values)
        rows.append(
            f"| {point[0]} | {point[1]} | {point[2] or '—'} | "
            f"{_auc(found[spiculated], found[~spiculated]):.3f} | {found[~spiculated].mean():.2f} |"
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, type=Path, help="cohorts and features (reused)")
    parser.add_argument("--n-per-class", type=int, default=40)
    parser.add_argument("--jobs", type=int, default=2, help="batch workers")
    parser.add_argument("--no-grid", action="store_true", help="skip the threshold grid")
    args = parser.parse_args(argv)
    import pandas as pd

    args.out.mkdir(parents=True, exist_ok=True)
    for variant in VARIANTS:
        features = _features(variant, args.out, args.n_per_class, args.jobs)
        # the batch copies the cohort's columns (class, n_spicules, …) into its rows
        frame = pd.read_csv(features, low_memory=False)
        print(f"\n### {variant} cohort: counts (default configuration)\n")
        print("| count | smooth | lobulated | spiculated (of true) | r with truth | AUC |")
        print("|---|---|---|---|---|---|")
        print("\n".join(count_table(frame)), flush=True)
        if args.no_grid:
            continue
        print(f"\n### {variant} cohort: thin-part thresholds, smooth vs spiculated\n")
        print("| ρ / R_eq | length / R_eq | slenderness | AUC | false count per smooth lesion |")
        print("|---|---|---|---|---|")
        print("\n".join(grid_rows(frame)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
