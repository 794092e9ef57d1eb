"""Do lesioncurv's descriptors add to IBSI shape on real nodules? The LIDC-IDRI study.

Reads the rows of ``lesioncurv batch`` run on a ``lesioncurv lidc export --readers all``
folder (the ratings and the nodule identity are copied into every row from
``cases.csv``) and, for every task, feature set and model, reports the ROC AUC
of a patient-grouped repeated cross-validation as mean ± sd over all folds.

- **Labels** are per nodule, from *all* its readers' ratings: spiculation
  median ≥ 3 (positive) vs median 1 (negative), malignancy median ≥ 4 vs
  ≤ 2; nodules in between are left out of that task.
- **One contour per nodule** is classified: the nodule's first annotation
  (lowest pylidc annotation id), the rule of ``lesioncurv lidc export
  --readers first``. The size strata use the median of the readers'
  diameters (``diameter_mm``) < 10 mm and ≥ 10 mm.
- **CV**: ``StratifiedGroupKFold`` (5 folds, shuffled, one seed per repeat)
  grouped by ``patient_id``, so no patient is in a training and a test fold
  (:func:`check_grouping` asserts it for every split). The same splits serve
  every feature set and model.
- **Models**: *logistic*: median imputation → StandardScaler → L2 logistic
  regression, C ∈ {10⁻³, …, 1} chosen by an inner patient-grouped 3-fold CV
  on ROC AUC inside the training fold; *boosting*: scikit-learn's
  HistGradientBoostingClassifier with fixed, untuned settings (NaN handled
  natively).
- **Feature sets** are lists of column names chosen from the names only:
  ``shape`` (IBSI ``shape_*``), ``<surface>:<method>`` (one curvature
  family), ``<surface>:curvature`` (every curvature column of the surface),
  ``compact`` (the row's ``compact_*`` group; ``compact:margin``,
  ``compact:spicules`` and ``compact:thin`` its three blocks), ``curvature`` (every lesioncurv
  column that is not IBSI shape: the surface's and the compact group),
  ``shape+…`` unions, and ``volume`` (log mesh volume, a size-only
  reference).

Only development patients may be used while the descriptors are being chosen:
``--patients`` (default ``1-500``) drops every other patient's row before
anything is computed.

Run from the repository root::

    python examples/lidc_study.py --features /work/lidc_dev/features_default.csv \\
        --out out/lidc_study --figure docs/figures/lidc_roc.png

The tables are printed and written to ``<out>/results.md`` (every number also
to ``<out>/results.csv``).
"""

from __future__ import annotations

import argparse
import importlib.util
import itertools
import re
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from fnmatch import fnmatch
from pathlib import Path
from typing import Any

import numpy as np

from lesioncurv.datasets import lidc

try:
    import pandas as pd
    from sklearn.ensemble import HistGradientBoostingClassifier
    from sklearn.impute import SimpleImputer
    from sklearn.linear_model import LogisticRegression
    from sklearn.metrics import roc_auc_score, roc_curve
    from sklearn.model_selection import GridSearchCV, StratifiedGroupKFold
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler
except ImportError as error:  # pragma: no cover - message for users without the extra
    raise SystemExit(
        f"examples/lidc_study.py needs the 'examples' extra (pip install '.[examples]'): {error}"
    ) from error

_HERE = Path(__file__).resolve().parent


def _load_classify() -> Any:
    """Return examples/classify.py as a module (its feature-set helpers are shared)."""
    name = "lesioncurv_example_classify"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, _HERE / "classify.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


_classify = _load_classify()
CURVATURE_METHODS: tuple[str, ...] = _classify.CURVATURE_METHODS
descriptor_columns = _classify.descriptor_columns
#: AUC per fold and out-of-fold scores per repeat (examples/classify.py's).
CVResult = _classify.CVResult
shape_columns = _classify.shape_columns

__all__ = [
    "MODELS",
    "NODULE_KEY",
    "TASKS",
    "CVResult",
    "Task",
    "check_grouping",
    "cross_validated_auc",
    "feature_sets",
    "grouped_splits",
    "make_model",
    "nodule_table",
    "parse_patients",
    "run_study",
]

#: Columns that identify a nodule (pylidc's scan id and the nodule number within it).
NODULE_KEY: tuple[str, ...] = ("patient_id", "scan_id", "nodule")
MODELS: tuple[str, ...] = ("logistic", "boosting")
#: Logistic regression's grid of C (inverse L2 strength on standardised features).
LOGISTIC_CS: tuple[float, ...] = (1e-3, 1e-2, 1e-1, 1.0)
#: Size strata: median reader diameter below / at least this (mm).
DIAMETER_SPLIT_MM = 10.0


@dataclass(frozen=True)
class Task:
    """A binary task on the nodules' median rating: positive, negative, or left out."""

    name: str
    rating: str
    positive: Callable[[float], bool]
    negative: Callable[[float], bool]
    text: str

    def labels(self, medians: pd.Series) -> pd.Series:
        """Return 1 / 0 per nodule, NaN for nodules that are in neither class."""
        values = medians.to_numpy(dtype=np.float64)
        y = np.full(values.shape, np.nan)
        y[[self.positive(v) for v in values]] = 1.0
        y[[self.negative(v) for v in values]] = 0.0
        return pd.Series(y, index=medians.index)


TASKS: tuple[Task, ...] = (
    Task(
        "spiculation",
        "spiculation",
        lambda v: v >= 3,
        lambda v: v == 1,
        "spiculation median ≥ 3 vs median 1",
    ),
    Task(
        "malignancy",
        "malignancy",
        lambda v: v >= 4,
        lambda v: v <= 2,
        "malignancy median ≥ 4 vs ≤ 2",
    ),
)


# --------------------------------------------------------------------------- the data


def parse_patients(text: str) -> set[int]:
    """Return the patient numbers of ``1-500`` or ``1-3,7`` (``lesioncurv lidc export``'s rule)."""
    return {n for first, last in lidc.parse_patients(text) for n in range(first, last + 1)}


def patient_number(patient_id: str) -> int:
    """Return 12 for ``LIDC-IDRI-0012``."""
    match = re.fullmatch(r"LIDC-IDRI-(\d{4})", str(patient_id))
    if match is None:
        raise ValueError(f"not an LIDC-IDRI patient id: {patient_id!r}")
    return int(match.group(1))


def load_rows(features_csv: str | Path, *, patients: set[int]) -> pd.DataFrame:
    """Return the rows of ``patients`` (others are dropped first); every kept row must be ok."""
    frame = pd.read_csv(features_csv, low_memory=False)
    missing = [c for c in (*NODULE_KEY, "annotation_id", "spiculation") if c not in frame]
    if missing:
        raise SystemExit(f"{features_csv}: no {missing} columns (not an LIDC export's rows)")
    keep = frame["patient_id"].map(patient_number).isin(patients)
    frame = frame[keep].reset_index(drop=True)
    bad = frame[frame["status"] != "ok"]
    if len(bad):
        raise SystemExit(
            f"{features_csv}: {len(bad)} rows are not ok, e.g. {bad['case_id'].iloc[0]}"
        )
    return frame


def readers_in_order(rows: pd.DataFrame) -> pd.DataFrame:
    """Return the rows sorted by nodule, each nodule's annotations by increasing id.

    A nodule's first row is then its first annotation (``--readers first``).
    """
    order = rows.iloc[np.lexsort([pd.to_numeric(rows["annotation_id"]).to_numpy()])]
    return order.sort_values(list(NODULE_KEY), kind="stable")


def nodule_table(rows: pd.DataFrame, *, tasks: Sequence[Task] = TASKS) -> pd.DataFrame:
    """Return one row per nodule: its first annotation's row, the readers' medians and labels.

    The first annotation is the lowest ``annotation_id`` (``--readers first``).
    Added columns: ``n_annotations``, ``median_<rating>`` of every task's
    rating, ``median_diameter_mm``, and ``y_<task>`` (1, 0 or NaN).
    """
    key = list(NODULE_KEY)
    grouped = rows.groupby(key, sort=True)
    medians = grouped[[t.rating for t in tasks] + ["diameter_mm"]].median()
    medians.columns = [f"median_{c}" for c in medians.columns]
    medians["n_annotations"] = grouped.size()
    first = readers_in_order(rows).drop_duplicates(key).set_index(key)
    table = first.join(medians)
    labels = {f"y_{t.name}": t.labels(table[f"median_{t.rating}"]) for t in tasks}
    return pd.concat([table, pd.DataFrame(labels)], axis=1).reset_index()


def feature_sets(columns: Sequence[str], surface: str) -> dict[str, list[str]]:
    """Return the study's feature sets: name -> columns, chosen from the names only.

    ``curvature`` is every lesioncurv column of the row that is not IBSI shape,
    size or a count: the surface's curvature descriptors and the compact group.
    """
    columns = list(columns)
    shape = shape_columns(columns)
    compact = [c for c in columns if c.startswith("compact_")]
    surface_curvature = descriptor_columns(columns, surface)
    curvature = surface_curvature + compact
    sets: dict[str, list[str]] = {"volume": ["log_volume"], "shape": shape}
    for method in CURVATURE_METHODS:
        sets[f"{surface}:{method}"] = descriptor_columns(columns, surface, [method])
    sets[f"{surface}:curvature"] = surface_curvature
    sets["compact"] = compact
    margin, thin = _compact_blocks()
    sets["compact:margin"] = [c for c in compact if c in margin]
    sets["compact:spicules"] = [c for c in compact if c not in margin | thin]
    sets["compact:thin"] = [c for c in compact if c in thin]
    sets["curvature"] = curvature
    sets["shape+compact"] = shape + compact
    sets["shape+curvature"] = shape + curvature
    return {name: cols for name, cols in sets.items() if cols}


def _compact_blocks() -> tuple[set[str], set[str]]:
    """Return the compact group's margin-curvature and thin-part column names."""
    from lesioncurv.descriptors.compact import (
        COMPACT_CURVATURE,
        COMPACT_PREFIX,
        COMPACT_THIN_PARTS,
    )

    margin = {f"{COMPACT_PREFIX}{name}" for name, _ in COMPACT_CURVATURE}
    return margin, {f"{COMPACT_PREFIX}{name}" for name in COMPACT_THIN_PARTS}


# --------------------------------------------------------------------------- models and CV


def grouped_splits(
    y: np.ndarray, groups: np.ndarray, *, folds: int = 5, repeats: int = 5, seed: int = 0
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Return ``repeats × folds`` (train, test) index pairs, grouped and stratified.

    Repeat r shuffles with ``random_state = seed + r``; every split is checked
    by :func:`check_grouping`.
    """
    splits = []
    for repeat in range(repeats):
        splitter = StratifiedGroupKFold(n_splits=folds, shuffle=True, random_state=seed + repeat)
        splits += list(splitter.split(np.zeros(len(y)), y, groups))
    check_grouping(splits, groups)
    return splits


def check_grouping(splits: Iterable[tuple[np.ndarray, np.ndarray]], groups: np.ndarray) -> None:
    """Raise AssertionError if a group (patient) is in both parts of a split."""
    groups = np.asarray(groups)
    for train, test in splits:
        shared = set(groups[train]) & set(groups[test])
        if shared:
            raise AssertionError(f"patients in train and test: {sorted(shared)[:5]}")


def make_model(
    name: str, *, inner_splits: Sequence[tuple[np.ndarray, np.ndarray]] = (), seed: int = 0
) -> Any:
    """Return an unfitted model (see the module docstring); ``inner_splits`` choose C."""
    if name == "logistic":
        pipeline = Pipeline(
            [
                ("impute", SimpleImputer(strategy="median")),
                ("scale", StandardScaler()),
                ("model", LogisticRegression(max_iter=5000)),
            ]
        )
        return GridSearchCV(
            pipeline,
            {"model__C": list(LOGISTIC_CS)},
            cv=list(inner_splits),
            scoring="roc_auc",
            error_score="raise",
        )
    if name == "boosting":
        return HistGradientBoostingClassifier(
            learning_rate=0.05,
            max_iter=200,
            max_leaf_nodes=15,
            min_samples_leaf=20,
            l2_regularization=1.0,
            early_stopping=False,
            random_state=seed,
        )
    raise ValueError(f"unknown model {name!r}; choose from {MODELS}")


def _fit_fold(
    model_name: str,
    x: np.ndarray,
    y: np.ndarray,
    groups: np.ndarray,
    train: np.ndarray,
    test: np.ndarray,
    seed: int,
) -> np.ndarray:
    inner = []
    if model_name == "logistic":
        # C is chosen on the training fold's patients only, grouped as the outer CV.
        splitter = StratifiedGroupKFold(n_splits=3, shuffle=True, random_state=seed)
        inner = list(splitter.split(x[train], y[train], groups[train]))
        check_grouping(inner, groups[train])
    model = make_model(model_name, inner_splits=inner, seed=seed)
    model.fit(x[train], y[train])
    return model.predict_proba(x[test])[:, 1]


def cross_validated_auc(
    x: np.ndarray,
    y: np.ndarray,
    groups: np.ndarray,
    model_name: str,
    *,
    splits: Sequence[tuple[np.ndarray, np.ndarray]],
    folds: int,
    seed: int = 0,
    n_jobs: int = 1,
) -> CVResult:
    """Return the ROC AUC of ``model_name`` on every split (fits see the training part only)."""
    x = np.asarray(x, dtype=np.float64)
    x = np.where(np.isfinite(x), x, np.nan)
    y = np.asarray(y, dtype=np.int64)
    jobs = [
        (model_name, x, y, groups, train, test, seed + i) for i, (train, test) in enumerate(splits)
    ]
    if n_jobs == 1:
        scores = [_fit_fold(*job) for job in jobs]
    else:
        from joblib import Parallel, delayed

        scores = Parallel(n_jobs=n_jobs)(delayed(_fit_fold)(*job) for job in jobs)
    fold_auc = np.array(
        [roc_auc_score(y[te], s) for (_, te), s in zip(splits, scores, strict=True)]
    )
    oof = np.full((len(splits) // folds, y.size), np.nan)
    for index, ((_, test), s) in enumerate(zip(splits, scores, strict=True)):
        oof[index // folds, test] = s
    return CVResult(fold_auc=fold_auc, oof_scores=oof, y=y)


# --------------------------------------------------------------------------- the study


def _strata(nodules: pd.DataFrame) -> dict[str, np.ndarray]:
    diameter = nodules["median_diameter_mm"].to_numpy(dtype=np.float64)
    return {
        "all": np.ones(len(nodules), dtype=bool),
        f"< {DIAMETER_SPLIT_MM:g} mm": diameter < DIAMETER_SPLIT_MM,
        f"≥ {DIAMETER_SPLIT_MM:g} mm": diameter >= DIAMETER_SPLIT_MM,
    }


@dataclass(frozen=True)
class _Part:
    """One task on one stratum: its nodules, labels, patients and CV splits."""

    task: Task
    stratum: str
    nodules: pd.DataFrame
    y: np.ndarray
    groups: np.ndarray
    splits: list[tuple[np.ndarray, np.ndarray]]

    def counts(self) -> dict[str, int]:
        return {
            "n_positive": int(self.y.sum()),
            "n_negative": int((self.y == 0).sum()),
            "n_patients": int(np.unique(self.groups).size),
        }


def _parts(
    nodules: pd.DataFrame,
    tasks: Sequence[Task],
    strata: Sequence[str],
    *,
    folds: int,
    repeats: int,
    seed: int,
) -> list[_Part]:
    masks = _strata(nodules)
    found = []
    for task in tasks:
        for stratum in strata:
            part = nodules[masks[stratum] & nodules[f"y_{task.name}"].notna()]
            part = part.reset_index(drop=True)
            y = part[f"y_{task.name}"].to_numpy(dtype=np.int64)
            groups = part["patient_id"].to_numpy()
            splits = grouped_splits(y, groups, folds=folds, repeats=repeats, seed=seed)
            found.append(_Part(task, stratum, part, y, groups, splits))
    return found


def run_study(
    nodules: pd.DataFrame,
    sets: Mapping[str, Sequence[str]],
    *,
    tasks: Sequence[Task] = TASKS,
    models: Sequence[str] = MODELS,
    strata: Sequence[str] = ("all",),
    folds: int = 5,
    repeats: int = 5,
    seed: int = 0,
    n_jobs: int = 1,
    verbose: bool = False,
) -> tuple[pd.DataFrame, dict[tuple[str, str, str, str], CVResult]]:
    """Return the results table (one row per task, stratum, set, model) and the CV results."""
    rows: list[dict[str, Any]] = []
    results: dict[tuple[str, str, str, str], CVResult] = {}
    volume = np.log(nodules["shape_mesh_volume"].astype(float)).rename("log_volume")
    nodules = pd.concat([nodules, volume], axis=1)
    for part in _parts(nodules, tasks, strata, folds=folds, repeats=repeats, seed=seed):
        for (set_name, cols), model in itertools.product(sets.items(), models):
            x = part.nodules[list(cols)].apply(pd.to_numeric, errors="coerce").to_numpy(float)
            started = time.perf_counter()
            cv = cross_validated_auc(
                x, part.y, part.groups, model, splits=part.splits, folds=folds, seed=seed,
                n_jobs=n_jobs,
            )  # fmt: skip
            key = (part.task.name, part.stratum, set_name, model)
            results[key] = cv
            names = dict(zip(("task", "stratum", "feature_set", "model"), key, strict=True))
            rows.append(
                {**names, **part.counts(), "n_features": len(cols), "auc_mean": cv.mean,
                 "auc_sd": cv.sd}
            )  # fmt: skip
            if verbose:
                seconds = time.perf_counter() - started
                line = " ".join(f"{k:12s}" for k in key)
                print(f"{line} {cv.mean:.3f} ± {cv.sd:.3f} ({seconds:.0f} s)", file=sys.stderr)
    return pd.DataFrame(rows), results


def markdown_table(table: pd.DataFrame, task: str, stratum: str) -> str:
    """Return one task and stratum as a markdown table: a row per set, a column per model."""
    part = table[(table["task"] == task) & (table["stratum"] == stratum)]
    models = list(dict.fromkeys(part["model"]))
    lines = [
        "| feature set | features | " + " | ".join(f"{m} AUC" for m in models) + " |",
        "|" + "---|" * (2 + len(models)),
    ]
    for set_name in dict.fromkeys(part["feature_set"]):
        cells = []
        chosen = part[part["feature_set"] == set_name]
        for model in models:
            row = chosen[chosen["model"] == model].iloc[0]
            cells.append(f"{row['auc_mean']:.3f} ± {row['auc_sd']:.3f}")
        n_features = int(chosen["n_features"].iloc[0])
        lines.append(f"| `{set_name}` | {n_features} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def reader_agreement(
    rows: pd.DataFrame, *, tasks: Sequence[Task] = TASKS, min_readers: int = 3
) -> pd.DataFrame:
    """Return, per task, the ROC AUC of one reader's own rating as a score: the labels' ceiling.

    For every nodule with at least ``min_readers`` annotations, the first
    reader's rating (lowest ``annotation_id``) scores two labels: the median of
    the *other* readers' ratings (how well a radiologist predicts colleagues)
    and the median of *all* its readers' ratings (the study's own label, which
    includes that reader). A model reading one reader's mask cannot be expected
    to beat the first by much; it is the reference for the tables' AUCs.
    """
    key = list(NODULE_KEY)
    order = readers_in_order(rows)
    found = []
    for task in tasks:
        ratings = order.groupby(key, sort=True)[task.rating].agg(list)
        ratings = ratings[ratings.map(len) >= min_readers]
        first = ratings.map(lambda r: float(r[0]))
        row: dict[str, Any] = {"task": task.name, "n_nodules": len(ratings)}
        for label, medians in (
            ("others", ratings.map(lambda r: float(np.median(r[1:])))),
            ("all", ratings.map(lambda r: float(np.median(r)))),
        ):
            y = task.labels(medians)
            known = y.notna().to_numpy()
            row[f"n_positive_{label}"] = int(y[known].sum())
            row[f"n_negative_{label}"] = int((y[known] == 0).sum())
            row[f"auc_{label}"] = float(roc_auc_score(y[known], first[known]))
        found.append(row)
    return pd.DataFrame(found)


def _mean_roc(cv: CVResult, grid: np.ndarray) -> np.ndarray:
    """Return the true-positive rate on ``grid`` averaged over the repeats' pooled ROCs."""
    rates = [np.interp(grid, *roc_curve(cv.y, scores)[:2]) for scores in cv.oof_scores]
    return np.concatenate([[0.0], np.mean(rates, axis=0)[1:]])


def plot_roc(
    results: Mapping[tuple[str, str, str, str], CVResult],
    set_names: Sequence[str],
    path: str | Path,
    *,
    tasks: Sequence[Task] = TASKS,
    model: str = "logistic",
) -> None:
    """Write one panel per task: the mean ROC over repeats (pooled out-of-fold scores)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = np.linspace(0.0, 1.0, 201)
    fig, axes = plt.subplots(1, len(tasks), figsize=(5.2 * len(tasks), 5.0), dpi=110)
    for ax, task in zip(np.atleast_1d(axes), tasks, strict=True):
        for set_name in set_names:
            cv = results.get((task.name, "all", set_name, model))
            if cv is None:
                continue
            ax.plot(grid, _mean_roc(cv, grid), label=f"{set_name} ({cv.mean:.3f} ± {cv.sd:.3f})")
        ax.plot([0, 1], [0, 1], color="0.7", lw=0.8, ls="--")
        ax.set(xlabel="false positive rate", ylabel="true positive rate", aspect="equal")
        ax.set_title(f"LIDC 1–500: {task.text}, {model}", fontsize=9)
        ax.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, metadata={"Software": None})
    plt.close(fig)


# --------------------------------------------------------------------------- command line


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--features", required=True, help="lesioncurv batch output (readers all)")
    parser.add_argument(
        "--extra-features",
        nargs="*",
        default=[],
        help="more batch outputs of the same cases (e.g. surfaces: [raw]); their surface "
        "columns are joined on case_id",
    )
    parser.add_argument("--patients", default="1-500", help="patients to use (default 1-500)")
    parser.add_argument(
        "--surface", default="sdf_gauss_detail", help="surface of the curvature sets"
    )
    parser.add_argument("--out", default="out/lidc_study")
    parser.add_argument("--figure", default="", help="ROC figure path (none by default)")
    parser.add_argument("--figure-sets", nargs="*", default=None)
    parser.add_argument("--sets", nargs="+", default=None, help="only sets matching these patterns")
    parser.add_argument("--tasks", nargs="+", default=[t.name for t in TASKS])
    parser.add_argument("--models", nargs="+", default=list(MODELS))
    parser.add_argument("--strata", action="store_true", help="also the two size strata")
    parser.add_argument("--folds", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2, help="parallel CV folds")
    return parser.parse_args(argv)


def _join_extra(rows: pd.DataFrame, paths: Sequence[str], patients: set[int]) -> pd.DataFrame:
    for path in paths:
        extra = load_rows(path, patients=patients)
        own = [c for c in extra.columns if c not in rows.columns]
        rows = rows.merge(extra[["case_id", *own]], on="case_id", how="left", validate="1:1")
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    args = _parse(argv)
    patients = parse_patients(args.patients)
    rows = _join_extra(load_rows(args.features, patients=patients), args.extra_features, patients)
    nodules = nodule_table(rows)
    sets = feature_sets(list(nodules.columns), args.surface)
    for path in args.extra_features:
        for surface in pd.read_csv(path, nrows=1)["surfaces"].iloc[0].split("+"):
            name = surface.split(":")[0]
            sets[f"{name}:curvature"] = descriptor_columns(nodules.columns, name)
            sets[f"shape+{name}"] = sets["shape"] + sets[f"{name}:curvature"]
    if args.sets:
        sets = {k: v for k, v in sets.items() if any(fnmatch(k, p) for p in args.sets)}
    tasks = [t for t in TASKS if t.name in args.tasks]
    strata = ("all", f"< {DIAMETER_SPLIT_MM:g} mm", f"≥ {DIAMETER_SPLIT_MM:g} mm")
    table, results = run_study(
        nodules,
        sets,
        tasks=tasks,
        models=args.models,
        strata=strata if args.strata else ("all",),
        folds=args.folds,
        repeats=args.repeats,
        seed=args.seed,
        n_jobs=args.jobs,
        verbose=True,
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "results.csv", index=False, float_format="%.4f")
    text = [
        f"`{args.features}`: {len(rows)} annotations of {rows['patient_id'].nunique()} patients, "
        f"{len(nodules)} nodules (first annotation each); {args.repeats}×{args.folds}-fold "
        "StratifiedGroupKFold by patient; ROC AUC mean ± sd over folds."
    ]
    for (task, stratum), part in table.groupby(["task", "stratum"], sort=False):
        counts = f"{part['n_positive'].iloc[0]} positive / {part['n_negative'].iloc[0]} negative"
        text += ["", f"### {task}, {stratum} ({counts})", "", markdown_table(table, task, stratum)]
    agreement = reader_agreement(rows, tasks=tasks)
    agreement.to_csv(out / "readers.csv", index=False, float_format="%.4f")
    text += ["", "### reference: one reader's own rating as the score", ""]
    text += [
        f"- {r.task} ({r.n_nodules} nodules with ≥ 3 readers): AUC {r.auc_others:.3f} against "
        f"the other readers' median ({r.n_positive_others} / {r.n_negative_others}), "
        f"{r.auc_all:.3f} against all readers' median ({r.n_positive_all} / {r.n_negative_all})"
        for r in agreement.itertuples()
    ]
    (out / "results.md").write_text("\n".join(text) + "\n")
    print("\n".join(text))
    if args.figure:
        default = ["volume", "shape", "curvature", "compact", "shape+curvature"]
        plot_roc(results, args.figure_sets or default, args.figure, tasks=tasks)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
