"""Benchmark: the default row on two independently parameterised synthetic cohorts (issue 13).

Issue 13's synthetic target: the default row classifies smooth vs spiculated
lesions with ROC AUC ≥ 0.90 (logistic regression) on the repository's cohort
*and* on a second one whose generator has other body, lobule and spicule
distributions and another segmentation-noise model (``lesioncurv phantom cohort
--variant independent``), so the default does not depend on one generator.

For each variant: write the cohort (``--n-per-class``, seed 0), run ``lesioncurv
batch`` with the **default configuration**, and score these column sets with
``examples/classify.py``'s repeated stratified CV (L2 logistic, C chosen by an
inner CV; every fit sees its training fold only):

- ``shape``: IBSI shape features;
- ``compact``: the ``compact_*`` group (and its ``spicules`` block);
- ``curvature``: every lesioncurv descriptor that is not IBSI shape (the
  default surface's curvature columns and the compact group);
- ``default row``: shape + curvature, every descriptor the row holds;
- ``shape+compact``: the ``descriptor_set: compact`` preset's descriptors.

Printed: a markdown table per task with mean ± sd over the folds, and the
target check. Run (a few minutes on 2 cores)::

    python benchmarks/bench_cohort_targets.py --out /tmp/cohorts [--n-per-class 40] [--repeats 10]
"""

from __future__ import annotations

import argparse
import importlib.util
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import numpy as np

from lesioncurv.descriptors.compact import COMPACT_SPICULES, COMPACT_THIN_PARTS

REPOSITORY = Path(__file__).resolve().parents[1]
VARIANTS = ("default", "independent")
TASKS = (("smooth", "spiculated"), ("lobulated", "spiculated"))
TARGET_AUC = 0.90


def _classify() -> ModuleType:
    """Return examples/classify.py as a module (its CV and column helpers)."""
    path = REPOSITORY / "examples" / "classify.py"
    spec = importlib.util.spec_from_file_location("lesioncurv_example_classify", path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def column_sets(columns: list[str], classify: ModuleType) -> dict[str, list[str]]:
    """Return the benchmark's column sets, chosen from the names only."""
    shape = classify.shape_columns(columns)
    compact = [c for c in columns if c.startswith("compact_")]
    spicules = [c for c in compact if c.removeprefix("compact_") in COMPACT_SPICULES]
    thin = [c for c in compact if c.removeprefix("compact_") in COMPACT_THIN_PARTS]
    surface = classify.descriptor_columns(columns, "sdf_gauss_detail")
    return {
        "shape": shape,
        "compact": compact,
        "compact:spicules": spicules,
        "compact:thin": thin,
        "curvature": surface + compact,
        "default row": shape + surface + compact,
        "shape+compact": shape + compact,
    }


def _features(variant: str, out: Path, n_per_class: int, jobs: int) -> Path:
    cohort = out / variant
    features = out / f"{variant}_features.csv"
    if not features.exists():
        lesioncurv = [sys.executable, "-m", "lesioncurv"]
        subprocess.run(
            [*lesioncurv, "phantom", "cohort", "-o", str(cohort), "--variant", variant,
             "--n-per-class", str(n_per_class), "--seed", "0"],
            check=True,
        )  # fmt: skip
        subprocess.run(
            [*lesioncurv, "batch", str(cohort / "cases.csv"), "-o", str(features),
             "--jobs", str(jobs), "-q"],
            check=True,
        )  # fmt: skip
    return features


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, type=Path, help="cohorts and features (reused)")
    parser.add_argument("--n-per-class", type=int, default=40)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--jobs", type=int, default=2, help="batch workers")
    args = parser.parse_args(argv)
    import pandas as pd

    classify = _classify()
    args.out.mkdir(parents=True, exist_ok=True)
    met = []
    for variant in VARIANTS:
        frame = classify.load_features(_features(variant, args.out, args.n_per_class, args.jobs))
        sets = column_sets(list(frame.columns), classify)
        for negative, positive in TASKS:
            part = frame[frame["class"].isin([negative, positive])].reset_index(drop=True)
            y = (part["class"] == positive).to_numpy(np.int64)
            print(f"\n### {variant} cohort: {negative} vs {positive} ({len(part)} lesions)\n")
            print("| set | columns | logistic AUC |\n|---|---|---|")
            for name, cols in sets.items():
                x = part[cols].apply(pd.to_numeric, errors="coerce").to_numpy(np.float64)
                cv = classify.cross_validated_auc(x, y, "logistic", repeats=args.repeats)
                print(f"| `{name}` | {len(cols)} | {cv.mean:.3f} ± {cv.sd:.3f} |", flush=True)
                if name == "default row" and negative == "smooth":
                    met.append((variant, cv.mean))
    print()
    for variant, auc in met:
        verdict = "met" if auc >= TARGET_AUC else "missed"
        print(f"{variant}: default row, smooth vs spiculated {auc:.3f} ({verdict}: ≥ {TARGET_AUC})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
