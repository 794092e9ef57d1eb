"""Do lesioncurv's descriptors classify lesion margins? A cross-validated scikit-learn study.

The study (issue 6):

1. writes a synthetic cohort with :func:`phantoms.cohort.write_cohort` (smooth,
   lobulated and spiculated lesions at clinical anisotropic spacings), or takes
   an existing ``cases.csv``;
2. runs the batch extraction once, with a configuration that holds every
   compared surface mode as its own named surface (``raw_*``, ``sdf_*``,
   ``sdf_gauss_*``, ... columns), so one extraction gives all modes and the
   multi-scale combinations are column unions;
3. for every task (smooth vs spiculated — the headline —, lobulated vs
   spiculated, smooth vs lobulated) and every feature set (IBSI shape only;
   curvature descriptors per surface mode and per method; multi-scale pairs of
   surfaces; everything) cross-validates a standardised logistic regression
   and a random forest with repeated stratified k-fold CV and reports the ROC
   AUC as mean ± sd over all folds of all repeats.

No step looks at the held-out fold: feature sets are fixed lists of column
names (chosen from the names, never from the data), and imputation,
standardisation and the logistic regression's C (an inner 3-fold grid,
``LogisticRegressionCV``) are fitted inside each training fold.

Run from the repository root (about 15 min on 2 cores for 3 × 40 cases)::

    python examples/classify.py --cohort out/cohort --n-per-class 40 --seed 0 \\
        --jobs 2 --out out/classify --figure docs/figures/classification_roc.png

The table is printed and written to ``<out>/results.md`` (all numbers also in
``<out>/results.csv``); the extraction is cached in ``<out>/features.csv``
(re-running resumes it). The same seed gives the same cohort, folds, forests
and numbers.
"""

from __future__ import annotations

import argparse
import inspect
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from fnmatch import fnmatch
from pathlib import Path
from typing import Any

import numpy as np

try:
    import pandas as pd
    from sklearn.ensemble import RandomForestClassifier
    from sklearn.impute import SimpleImputer
    from sklearn.linear_model import LogisticRegressionCV
    from sklearn.metrics import roc_auc_score, roc_curve
    from sklearn.model_selection import RepeatedStratifiedKFold, StratifiedKFold
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler
except ImportError as error:  # pragma: no cover - message for users without the extra
    raise SystemExit(
        f"examples/classify.py needs the 'examples' extra (pip install '.[examples]'): {error}"
    ) from error

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lesioncurv.config import CURVATURE_METHODS, load_config

__all__ = [
    "DEFAULT_MODES",
    "DEFAULT_MULTISCALE",
    "TASKS",
    "CVResult",
    "cross_validated_auc",
    "descriptor_columns",
    "feature_sets",
    "load_features",
    "make_model",
    "markdown_table",
    "run_study",
    "study_config",
]

#: Surface modes compared (one named surface each in the study configuration).
DEFAULT_MODES: tuple[str, ...] = (
    "raw",
    "sdf",
    "sdf_gauss",
    "sdf_gauss_detail",
    "sdf_gauss_spicules",
    "taubin",
)
#: Multi-scale combinations: the faithful raw surface with each smoothed/interpolated
#: one, and the smooth body with each spicule-keeping mode.
DEFAULT_MULTISCALE: tuple[tuple[str, ...], ...] = (
    ("raw", "sdf"),
    ("raw", "sdf_gauss"),
    ("raw", "sdf_gauss_detail"),
    ("raw", "sdf_gauss_spicules"),
    ("raw", "taubin"),
    ("sdf_gauss", "sdf_gauss_detail"),
    ("sdf_gauss", "sdf_gauss_spicules"),
)
#: (negative class, positive class); the first is the headline task.
TASKS: tuple[tuple[str, str], ...] = (
    ("smooth", "spiculated"),
    ("lobulated", "spiculated"),
    ("smooth", "lobulated"),
)
MODELS: tuple[str, ...] = ("logistic", "forest")

# Per-surface columns that are counts, bookkeeping or size, not curvature descriptors.
_NOT_DESCRIPTORS = (
    "_n_nonfinite",
    "_n_vertices",
    "_n_faces",
    "_n_nan_descriptors",
    "_n_invalid",
    "_mesh_volume",
    "_surface_area",
    "_vertex_area_total",
    "_normalisation_radius",
    "_gauss_bonnet_2pi_chi",
)
# IBSI shape columns that are bookkeeping.
_NOT_SHAPE = ("shape_n_undefined",)


# --------------------------------------------------------------------------- configuration


def study_config(
    modes: Sequence[str] = DEFAULT_MODES,
    *,
    options: Mapping[str, Mapping[str, Any]] | None = None,
    **overrides: Any,
) -> dict[str, Any]:
    """Return a validated configuration with one named surface per mode (name = mode).

    ``options`` maps a mode to its surface options; ``overrides`` are other
    configuration keys (``normals``, ``weighting``, ``methods``, ...).
    """
    surfaces = [
        {"name": mode, "mode": mode, "options": dict((options or {}).get(mode, {}))}
        for mode in modes
    ]
    return load_config({"surfaces": surfaces, **overrides})


# --------------------------------------------------------------------------- feature sets


def descriptor_columns(
    columns: Iterable[str], surface: str, methods: Sequence[str] | None = None
) -> list[str]:
    """Return the curvature descriptor columns of one surface, optionally of some methods only.

    Descriptors are the ``<surface>_<method>_*`` columns (and, with every
    method, the surface's principal-direction columns); counts (``n_*``,
    ``*_n_nonfinite``) and the mesh's volume, area and R_eq are left out —
    they are size, not curvature.
    """
    prefix = f"{surface}_"
    wanted = list(CURVATURE_METHODS) if methods is None else list(methods)
    method_prefixes = tuple(f"{prefix}{m}_" for m in wanted)
    found = []
    for column in columns:
        if not column.startswith(prefix) or column.endswith(_NOT_DESCRIPTORS):
            continue
        if column.startswith(method_prefixes) or (
            methods is None and column.startswith(f"{prefix}principal_direction_")
        ):
            found.append(column)
    return found


def shape_columns(columns: Iterable[str]) -> list[str]:
    """Return the IBSI shape feature columns (``shape_*``)."""
    return [c for c in columns if c.startswith("shape_") and c not in _NOT_SHAPE]


def feature_sets(
    columns: Sequence[str],
    surfaces: Sequence[str],
    *,
    methods: Sequence[str] = CURVATURE_METHODS,
    multiscale: Sequence[Sequence[str]] = DEFAULT_MULTISCALE,
) -> dict[str, list[str]]:
    """Return the study's feature sets: name -> column list, chosen from the names only.

    - ``shape``: IBSI shape features;
    - ``<surface>:<method>``: one method's descriptors on one surface;
    - ``<surface>:triangular_H_pct``: area-weighted percentiles of triangular
      H (absolute and × R_eq), the descriptor of the independent study in
      docs/methods.md ("The paper's claims and what was measured");
    - ``<surface>:curvature``: every curvature descriptor of one surface;
    - ``<a>+<b>:curvature`` and ``<a>+<b>:triangular``: multi-scale rows;
    - ``<surface>:curvature+shape``;
    - ``all``: shape plus every descriptor of every surface.

    Surfaces missing from ``columns`` are skipped (so are multi-scale pairs
    that need them).
    """
    columns = list(columns)
    present = [s for s in surfaces if descriptor_columns(columns, s)]
    shape = shape_columns(columns)
    sets: dict[str, list[str]] = {"shape": shape}
    for surface in present:
        for method in methods:
            sets[f"{surface}:{method}"] = descriptor_columns(columns, surface, [method])
        percentiles = [
            c
            for c in descriptor_columns(columns, surface, ["triangular"])
            if c.startswith((f"{surface}_triangular_H_p", f"{surface}_triangular_H_norm_p"))
        ]
        sets[f"{surface}:triangular_H_pct"] = percentiles
        sets[f"{surface}:curvature"] = descriptor_columns(columns, surface)
        sets[f"{surface}:curvature+shape"] = sets[f"{surface}:curvature"] + shape
    for combo in multiscale:
        if not all(s in present for s in combo):
            continue
        name = "+".join(combo)
        sets[f"{name}:curvature"] = [c for s in combo for c in descriptor_columns(columns, s)]
        sets[f"{name}:triangular"] = [
            c for s in combo for c in descriptor_columns(columns, s, ["triangular"])
        ]
    sets["all"] = shape + [c for s in present for c in descriptor_columns(columns, s)]
    return {name: cols for name, cols in sets.items() if cols}


def reproducible_sets(
    sets: Mapping[str, Sequence[str]], icc_csv: str | Path, *, threshold: float = 0.9
) -> dict[str, list[str]]:
    """Return ``<set>:icc90`` sets: the columns of each ``*:curvature`` set and ``all`` whose
    ICC(3,1) in ``icc_csv`` (``column,icc``, from benchmarks/reproducibility_icc.py, measured on
    separate analytic phantoms, so no cohort data is used) is at least ``threshold``."""
    import csv

    with open(icc_csv, newline="") as handle:
        icc = {row["column"]: float(row["icc"]) for row in csv.DictReader(handle)}
    found = {}
    for name, cols in sets.items():
        if name == "all" or name.endswith(":curvature"):
            kept = [c for c in cols if icc.get(c, float("nan")) >= threshold]
            if kept:
                found[f"{name}:icc90"] = kept
    return found


# --------------------------------------------------------------------------- models and CV

# scikit-learn >= 1.8 spells a plain L2 penalty as l1_ratios=(0,) (and warns otherwise).
_LOGISTIC_L2: dict[str, Any] = (
    {"l1_ratios": (0.0,), "use_legacy_attributes": False}
    if "use_legacy_attributes" in inspect.signature(LogisticRegressionCV).parameters
    else {}
)


def make_model(name: str, *, seed: int = 0, n_features: int | None = None) -> Pipeline:
    """Return an unfitted pipeline: median imputation, then the classifier.

    ``logistic``: StandardScaler → L2 logistic regression whose C is chosen
    from 10⁻³, 10⁻², 10⁻¹, 1 by an inner stratified 3-fold CV on ROC AUC (inside the
    training fold). ``forest``: 100 trees, √p features per split (no scaling
    needed).
    """
    imputer = SimpleImputer(strategy="median", keep_empty_features=False)
    if name == "logistic":
        classifier = LogisticRegressionCV(
            Cs=[1e-3, 1e-2, 1e-1, 1.0],
            cv=StratifiedKFold(3, shuffle=True, random_state=seed),
            scoring="roc_auc",
            max_iter=5000,
            **_LOGISTIC_L2,
        )
        return Pipeline([("impute", imputer), ("scale", StandardScaler()), ("model", classifier)])
    if name == "forest":
        classifier = RandomForestClassifier(
            n_estimators=100, max_features="sqrt", random_state=seed, n_jobs=1
        )
        return Pipeline([("impute", imputer), ("model", classifier)])
    raise ValueError(f"unknown model {name!r}; choose from {MODELS}")


@dataclass(frozen=True)
class CVResult:
    """AUCs of one (task, feature set, model): per fold, and out-of-fold scores per repeat."""

    fold_auc: np.ndarray  # (repeats * folds,)
    oof_scores: np.ndarray  # (repeats, n) out-of-fold probability of the positive class
    y: np.ndarray

    @property
    def mean(self) -> float:
        return float(np.mean(self.fold_auc))

    @property
    def sd(self) -> float:
        return float(np.std(self.fold_auc, ddof=1)) if self.fold_auc.size > 1 else 0.0

    @property
    def pooled_auc(self) -> np.ndarray:
        """AUC of each repeat's pooled out-of-fold scores."""
        return np.array([roc_auc_score(self.y, s) for s in self.oof_scores])


def _fit_fold(
    model_name: str, seed: int, x: np.ndarray, y: np.ndarray, train: np.ndarray, test: np.ndarray
) -> np.ndarray:
    model = make_model(model_name, seed=seed)
    model.fit(x[train], y[train])
    return model.predict_proba(x[test])[:, 1]


def cross_validated_auc(
    x: np.ndarray,
    y: np.ndarray,
    model_name: str,
    *,
    folds: int = 5,
    repeats: int = 10,
    seed: int = 0,
    n_jobs: int = 1,
) -> CVResult:
    """Return the repeated stratified k-fold ROC AUC of ``model_name`` on ``(x, y)``.

    Every fit (imputer, scaler, inner choice of C, forest) sees the training
    fold only. Folds come from ``RepeatedStratifiedKFold(random_state=seed)``,
    so every feature set and model is scored on the same splits.
    """
    x = np.asarray(x, dtype=np.float64)
    x = np.where(np.isfinite(x), x, np.nan)
    y = np.asarray(y, dtype=np.int64)
    splitter = RepeatedStratifiedKFold(n_splits=folds, n_repeats=repeats, random_state=seed)
    splits = list(splitter.split(x, y))
    if n_jobs == 1:
        scores = [_fit_fold(model_name, seed, x, y, tr, te) for tr, te in splits]
    else:
        from joblib import Parallel, delayed

        scores = Parallel(n_jobs=n_jobs)(
            delayed(_fit_fold)(model_name, seed, x, y, tr, te) for tr, te in splits
        )
    fold_auc = np.array(
        [roc_auc_score(y[te], s) for (_, te), s in zip(splits, scores, strict=True)]
    )
    oof = np.full((repeats, y.size), np.nan)
    for index, ((_, te), s) in enumerate(zip(splits, scores, strict=True)):
        oof[index // folds, te] = s
    return CVResult(fold_auc=fold_auc, oof_scores=oof, y=y)


# --------------------------------------------------------------------------- study


def load_features(features_csv: str | Path, *, class_column: str = "class") -> pd.DataFrame:
    """Return the ok rows of a batch features CSV (with a class column) as a DataFrame."""
    frame = pd.read_csv(features_csv, low_memory=False)
    if class_column not in frame.columns:
        raise ValueError(f"{features_csv}: no '{class_column}' column")
    bad = frame[frame["status"] != "ok"]
    if len(bad):
        print(f"warning: {len(bad)} rows are not ok and are left out", file=sys.stderr)
    return frame[frame["status"] == "ok"].reset_index(drop=True)


def run_study(
    frame: pd.DataFrame,
    sets: Mapping[str, Sequence[str]],
    *,
    tasks: Sequence[tuple[str, str]] = TASKS,
    models: Sequence[str] = MODELS,
    folds: int = 5,
    repeats: int = 10,
    seed: int = 0,
    n_jobs: int = 1,
    class_column: str = "class",
    verbose: bool = False,
) -> tuple[pd.DataFrame, dict[tuple[str, str, str], CVResult]]:
    """Return a results table (task, set, model, n, features, auc mean/sd, pooled) and the CVs.

    Tasks whose classes are not both in ``frame`` are skipped.
    """
    rows: list[dict[str, Any]] = []
    results: dict[tuple[str, str, str], CVResult] = {}
    classes = set(frame[class_column])
    for negative, positive in tasks:
        if negative not in classes or positive not in classes:
            continue
        task = f"{negative} vs {positive}"
        subset = frame[frame[class_column].isin([negative, positive])].reset_index(drop=True)
        y = (subset[class_column] == positive).to_numpy(dtype=np.int64)
        for set_name, cols in sets.items():
            x = subset[list(cols)].apply(pd.to_numeric, errors="coerce").to_numpy(np.float64)
            for model in models:
                started = time.perf_counter()
                cv = cross_validated_auc(
                    x, y, model, folds=folds, repeats=repeats, seed=seed, n_jobs=n_jobs
                )
                results[(task, set_name, model)] = cv
                pooled = cv.pooled_auc
                rows.append(
                    {
                        "task": task,
                        "feature_set": set_name,
                        "model": model,
                        "n_negative": int((y == 0).sum()),
                        "n_positive": int((y == 1).sum()),
                        "n_features": len(cols),
                        "auc_mean": cv.mean,
                        "auc_sd": cv.sd,
                        "pooled_auc_mean": float(pooled.mean()),
                        "pooled_auc_sd": float(pooled.std(ddof=1)) if pooled.size > 1 else 0.0,
                    }
                )
                if verbose:
                    print(
                        f"{task:24s} {set_name:40s} {model:8s} "
                        f"{cv.mean:.3f} ± {cv.sd:.3f}  ({time.perf_counter() - started:.1f} s)",
                        file=sys.stderr,
                        flush=True,
                    )
    return pd.DataFrame(rows), results


def markdown_table(results: pd.DataFrame, task: str) -> str:
    """Return a markdown table of one task: a row per feature set, a column per model."""
    part = results[results["task"] == task]
    models = list(dict.fromkeys(part["model"]))
    header = "| feature set | features | " + " | ".join(f"{m} AUC" for m in models) + " |"
    lines = [header, "|" + "---|" * (2 + len(models))]
    for set_name in dict.fromkeys(part["feature_set"]):
        cells = []
        n_features = 0
        for model in models:
            row = part[(part["feature_set"] == set_name) & (part["model"] == model)].iloc[0]
            n_features = int(row["n_features"])
            cells.append(f"{row['auc_mean']:.3f} ± {row['auc_sd']:.3f}")
        lines.append(f"| `{set_name}` | {n_features} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_roc(
    results: Mapping[tuple[str, str, str], CVResult],
    task: str,
    set_names: Sequence[str],
    path: str | Path,
    *,
    model: str = "logistic",
    title: str | None = None,
) -> None:
    """Write the mean ROC (over repeats, pooled out-of-fold scores) of some feature sets."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = np.linspace(0.0, 1.0, 201)
    fig, ax = plt.subplots(figsize=(5.5, 5.0), dpi=120)
    for set_name in set_names:
        cv = results.get((task, set_name, model))
        if cv is None:
            continue
        curves = []
        for scores in cv.oof_scores:
            fpr, tpr, _ = roc_curve(cv.y, scores)
            curves.append(np.interp(grid, fpr, tpr))
        mean = np.mean(curves, axis=0)
        mean[0] = 0.0
        ax.plot(grid, mean, label=f"{set_name} (AUC {cv.mean:.2f} ± {cv.sd:.2f})")
    ax.plot([0, 1], [0, 1], color="0.7", lw=0.8, ls="--")
    ax.set_xlabel("false positive rate")
    ax.set_ylabel("true positive rate")
    ax.set_title(title or f"{task}, {model} regression" if model == "logistic" else task)
    ax.legend(loc="lower right", fontsize=7)
    ax.set_aspect("equal")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)


# --------------------------------------------------------------------------- command line


def _core_set(name: str) -> bool:
    """Return True for the sets the secondary tasks report (not every single method)."""
    return name in ("shape", "all") or name.endswith(
        (":curvature", ":triangular", ":triangular_H_pct", ":icc90")
    )


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", help="an existing cases.csv with a 'class' column")
    parser.add_argument(
        "--features", help="an existing features CSV (with a 'class' column): skip the extraction"
    )
    parser.add_argument("--cohort", default="out/cohort", help="cohort folder to write/reuse")
    parser.add_argument("--n-per-class", type=int, default=40)
    parser.add_argument("--classes", nargs="+", default=["smooth", "lobulated", "spiculated"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--modes", nargs="+", default=list(DEFAULT_MODES))
    parser.add_argument("--normals", default="tip")
    parser.add_argument("--weighting", default="paper")
    parser.add_argument("--jobs", type=int, default=2, help="extraction workers")
    parser.add_argument("--cv-jobs", type=int, default=2, help="parallel CV folds")
    parser.add_argument("--folds", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--models", nargs="+", default=list(MODELS))
    parser.add_argument("--out", default="out/classify", help="results folder")
    parser.add_argument("--figure", default="docs/figures/classification_roc.png")
    parser.add_argument(
        "--sets", nargs="+", default=None, help="only the feature sets matching these patterns"
    )
    parser.add_argument(
        "--tasks", nargs="+", type=int, default=None, help="task numbers (0: smooth vs spiculated)"
    )
    parser.add_argument("--icc", help="icc.csv: add the sets of descriptors with ICC >= 0.9")
    parser.add_argument("--extract-only", action="store_true", help="stop after the extraction")
    parser.add_argument("--figure-sets", nargs="*", default=None, help="sets in the ROC figure")
    return parser.parse_args(argv)


def _extract(args: argparse.Namespace, out: Path) -> Path | None:
    """Write (or reuse) the cohort, run the batch extraction; return the features CSV."""
    if args.cases:
        cases_csv = Path(args.cases)
    else:
        cases_csv = Path(args.cohort) / "cases.csv"
        if not cases_csv.exists():
            from phantoms.cohort import write_cohort

            print(f"writing the cohort to {args.cohort} ...", file=sys.stderr, flush=True)
            write_cohort(
                args.cohort,
                n_per_class=args.n_per_class,
                seed=args.seed,
                classes=tuple(args.classes),
                images=False,
            )
    config = study_config(args.modes, normals=args.normals, weighting=args.weighting)
    features_csv = out / "features.csv"
    from lesioncurv.batch import run_batch
    from lesioncurv.config import config_to_yaml

    (out / "config.yaml").write_text(config_to_yaml(config))
    started = time.perf_counter()
    summary = run_batch(cases_csv, features_csv, config=config, jobs=args.jobs, progress=False)
    print(f"extraction: {summary} ({time.perf_counter() - started:.0f} s)", file=sys.stderr)
    return features_csv if summary.all_ok else None


def main(argv: Sequence[str] | None = None) -> int:
    args = _parse(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.features:
        features_csv = Path(args.features)
        source = f"features `{features_csv}`"
    else:
        features_csv = _extract(args, out)
        if features_csv is None:
            return 1
        if args.extract_only:
            return 0
        source = f"cohort `{args.cases or Path(args.cohort) / 'cases.csv'}`"
    frame = load_features(features_csv)
    sets = feature_sets(list(frame.columns), args.modes)
    if args.icc:
        sets.update(reproducible_sets(sets, args.icc))
    if args.sets:
        sets = {k: v for k, v in sets.items() if any(fnmatch(k, p) for p in args.sets)}
    tables = []
    results: dict[tuple[str, str, str], CVResult] = {}
    for number, task in enumerate(TASKS):
        if args.tasks is not None and number not in args.tasks:
            continue
        # The headline task gets every set; the others the per-surface summaries.
        task_sets = sets if number == 0 else {k: v for k, v in sets.items() if _core_set(k)}
        task_table, task_results = run_study(
            frame,
            task_sets,
            tasks=[task],
            models=args.models,
            folds=args.folds,
            repeats=args.repeats,
            seed=args.seed,
            n_jobs=args.cv_jobs,
            verbose=True,
        )
        tables.append(task_table)
        results.update(task_results)
    table = pd.concat(tables, ignore_index=True)
    table.to_csv(out / "results.csv", index=False, float_format="%.4f")
    text = [
        f"{source[0].upper()}{source[1:]} (seed {args.seed}); "
        f"surfaces {', '.join(s for s in args.modes if descriptor_columns(frame.columns, s))}; "
        f"normals {frame['normals'].iloc[0]}, weighting {frame['weighting'].iloc[0]}; "
        f"{args.repeats}×{args.folds}-fold stratified CV, ROC AUC mean ± sd over folds.",
    ]
    for task in dict.fromkeys(table["task"]):
        text += ["", f"### {task}", "", markdown_table(table, task)]
    (out / "results.md").write_text("\n".join(text) + "\n")
    print("\n".join(text))
    headline = f"{TASKS[0][0]} vs {TASKS[0][1]}"
    figure_sets = args.figure_sets or [
        "shape",
        "raw:triangular_H_pct",
        "raw:triangular",
        "raw:curvature",
        "sdf_gauss:curvature",
        "sdf_gauss_spicules:curvature",
        "raw+sdf_gauss:curvature",
        "all",
    ]
    if args.figure and any(key[0] == headline for key in results):
        plot_roc(results, headline, figure_sets, args.figure)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
