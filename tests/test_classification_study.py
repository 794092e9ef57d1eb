"""The classification study (examples/classify.py) and the ICC benchmark's formula.

Runs the study's core functions on a tiny cohort; skipped without scikit-learn
(the ``examples`` extra).
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("sklearn")
pd = pytest.importorskip("pandas")

ROOT = Path(__file__).resolve().parents[1]


def _load(name: str, path: Path):
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # joblib and dataclasses look the module up by name
    spec.loader.exec_module(module)
    return module


classify = _load("lesioncurv_example_classify", ROOT / "examples" / "classify.py")
icc_bench = _load("lesioncurv_bench_icc", ROOT / "benchmarks" / "reproducibility_icc.py")


def _columns() -> list[str]:
    import lesioncurv

    config = classify.study_config(["raw", "sdf"])
    # A cohort's cases.csv columns are copied into the rows: they must never be features.
    return [*lesioncurv.row_columns(config), "class", "n_spicules", "radius_mm"]


def test_feature_sets_pick_columns_by_name():
    columns = _columns()
    sets = classify.feature_sets(columns, ["raw", "sdf", "taubin"])
    assert "taubin:curvature" not in sets  # absent surfaces are skipped
    assert sets["shape"] and all(c.startswith("shape_") for c in sets["shape"])
    assert "shape_n_undefined" not in sets["shape"]
    assert all(c.startswith("raw_triangular_") for c in sets["raw:triangular"])
    assert all(c.startswith("sdf_laplace_beltrami_") for c in sets["sdf:laplace_beltrami"])
    assert set(sets["raw:triangular_H_pct"]) == {
        f"raw_triangular_H_{kind}p{p:02d}" for kind in ("", "norm_") for p in (5, 25, 50, 75, 95)
    }
    assert set(sets["raw+sdf:curvature"]) == set(sets["raw:curvature"]) | set(sets["sdf:curvature"])
    assert not set(sets["raw:curvature"]) & set(sets["sdf:curvature"])
    everything = set(sets["all"])
    assert everything == set(sets["shape"]) | set(sets["raw+sdf:curvature"])
    for name, cols in sets.items():
        assert len(cols) == len(set(cols)), name
        assert not {"class", "n_spicules", "radius_mm"} & set(cols), name
        assert not [c for c in cols if c.endswith(("_n_nonfinite", "_n_vertices"))], name
        size = [c for c in cols if c.endswith(("_mesh_volume", "_surface_area"))]
        assert all(c.startswith("shape_") for c in size), name
        assert set(cols) <= set(columns)


def test_noise_features_give_chance_auc():
    # Pure noise, more features than cases. Selecting features on all cases
    # before CV (leakage) makes noise look predictive; the study's pipeline,
    # which fits everything inside the training folds, stays near chance
    # (small no-signal CVs scatter, and lean below 0.5, so the margin is wide).
    rng = np.random.default_rng(3)
    y = np.repeat([0, 1], 30)
    x = rng.normal(size=(y.size, 100))
    honest = {}
    for model in ("logistic", "forest"):
        cv = classify.cross_validated_auc(x, y, model, folds=5, repeats=1, seed=0)
        assert cv.fold_auc.shape == (5,)
        assert 0.2 < cv.mean < 0.7, (model, cv.mean)
        honest[model] = cv.mean
    # The leaky version, for contrast: the 10 columns most different between
    # the classes over *all* cases, then the same CV.
    difference = np.abs(x[y == 1].mean(axis=0) - x[y == 0].mean(axis=0))
    leaky = x[:, np.argsort(difference)[-10:]]
    leaky_auc = classify.cross_validated_auc(leaky, y, "logistic", folds=5, repeats=1).mean
    assert leaky_auc > 0.7 and leaky_auc > honest["logistic"] + 0.1


@pytest.mark.filterwarnings("ignore:Skipping features without any observed values")
def test_informative_feature_is_found_and_nan_is_imputed():
    rng = np.random.default_rng(4)
    y = np.repeat([0, 1], 15)
    x = rng.normal(size=(y.size, 12))
    x[:, 7] += 4.0 * y
    x[::5, 3] = np.nan
    x[:, 11] = np.nan  # an all-NaN column is dropped by the imputer
    x[2, 5] = np.inf
    cv = classify.cross_validated_auc(x, y, "logistic", folds=2, repeats=2, seed=1)
    assert cv.mean > 0.9
    assert np.isfinite(cv.oof_scores).all()
    again = classify.cross_validated_auc(x, y, "logistic", folds=2, repeats=2, seed=1)
    np.testing.assert_array_equal(cv.fold_auc, again.fold_auc)  # deterministic


def test_study_runs_on_a_tiny_cohort(tmp_path):
    import lesioncurv
    from phantoms.cohort import cohort_cases

    config = classify.study_config(["raw"])
    rows = []
    for case in cohort_cases(n_per_class=6, classes=("smooth", "spiculated"), seed=5):
        row = lesioncurv.extract(case.mask, config=config, case_id=case.case_id)[0]
        rows.append({**row, "class": case.case_class})
    frame = pd.DataFrame(rows)
    assert (frame["status"] == "ok").all()
    sets = classify.feature_sets(list(frame.columns), ["raw"], multiscale=())
    sets = {name: sets[name] for name in ("shape", "raw:triangular", "all")}
    table, results = classify.run_study(
        frame, sets, tasks=classify.TASKS, folds=2, repeats=1, seed=0
    )
    # Only the task whose classes are present runs.
    assert set(table["task"]) == {"smooth vs spiculated"}
    assert len(table) == len(sets) * len(classify.MODELS)
    assert table["auc_mean"].between(0, 1).all()
    assert (table["n_negative"] == 6).all() and (table["n_positive"] == 6).all()
    text = classify.markdown_table(table, "smooth vs spiculated")
    assert "`raw:triangular`" in text and "logistic AUC" in text
    classify.plot_roc(results, "smooth vs spiculated", list(sets), tmp_path / "roc.png")
    assert (tmp_path / "roc.png").stat().st_size > 1000


def test_icc_matches_shrout_fleiss():
    # Shrout & Fleiss (1979), Table 2: 6 targets × 4 judges; ICC(3,1) = 0.71, ICC(2,1) = 0.29.
    table = np.array(
        [[9, 2, 5, 8], [6, 1, 3, 2], [8, 4, 6, 8], [7, 1, 2, 6], [10, 5, 6, 9], [6, 2, 4, 7]],
        dtype=float,
    )
    assert icc_bench.icc_3_1(table) == pytest.approx(0.715, abs=0.001)
    assert icc_bench.icc_a_1(table) == pytest.approx(0.290, abs=0.001)
    # Consistency ignores a constant rater offset; absolute agreement does not.
    shifted = table + np.array([0.0, 10.0, 0.0, 0.0])
    assert icc_bench.icc_3_1(shifted) == pytest.approx(icc_bench.icc_3_1(table))
    assert icc_bench.icc_a_1(shifted) < icc_bench.icc_a_1(table)
    assert np.isnan(icc_bench.icc_3_1(np.ones((5, 3))))
    with_nan = np.vstack([table, [np.nan, 1, 2, 3]])  # incomplete subjects are left out
    assert icc_bench.icc_3_1(with_nan) == pytest.approx(icc_bench.icc_3_1(table))
