"""The LIDC-IDRI study harness (examples/lidc_study.py) on synthetic data: labels, one
contour per nodule, and patient-grouped CV without leakage. Skipped without scikit-learn."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("sklearn")
pd = pytest.importorskip("pandas")

from test_classification_study import _load  # noqa: E402  (after the skips)

ROOT = Path(__file__).resolve().parents[1]
study = _load("lesioncurv_example_lidc_study", ROOT / "examples" / "lidc_study.py")


def _rows(n_patients: int = 40, seed: int = 0) -> pd.DataFrame:
    """Annotation rows as lesioncurv batch writes them for an LIDC export (readers all)."""
    rng = np.random.default_rng(seed)
    rows = []
    annotation = 1000
    for patient in range(1, n_patients + 1):
        for nodule in (1, 2):
            spiculated = rng.random() < 0.4
            for _ in range(int(rng.integers(1, 5))):
                annotation -= 1  # ids decrease, so "first" is not "first listed"
                rows.append(
                    {
                        "case_id": f"LIDC-IDRI-{patient:04d}_s{patient}_n{nodule}_a{annotation}",
                        "status": "ok",
                        "patient_id": f"LIDC-IDRI-{patient:04d}",
                        "scan_id": patient,
                        "nodule": nodule,
                        "annotation_id": annotation,
                        "spiculation": int(rng.integers(3, 6)) if spiculated else 1,
                        "malignancy": int(rng.integers(1, 6)),
                        "diameter_mm": float(rng.uniform(4, 25)),
                        "shape_mesh_volume": float(rng.uniform(50, 5000)),
                        "shape_sphericity": float(rng.uniform(0.5, 1)),
                        "sdf_gauss_detail_triangular_H_mean": float(rng.normal()),
                        "compact_spicule_count": float(spiculated) + rng.normal(0, 0.3),
                    }
                )
    return pd.DataFrame(rows)


def test_nodule_table_takes_the_lowest_annotation_and_the_readers_median():
    rows = _rows()
    nodules = study.nodule_table(rows)
    assert len(nodules) == rows.groupby(list(study.NODULE_KEY)).ngroups
    for _, nodule in nodules.iterrows():
        same = (rows["scan_id"] == nodule["scan_id"]) & (rows["nodule"] == nodule["nodule"])
        readers = rows[same]
        assert nodule["annotation_id"] == readers["annotation_id"].min()
        assert nodule["n_annotations"] == len(readers)
        median = readers["spiculation"].median()
        assert nodule["median_spiculation"] == median
        expected = 1.0 if median >= 3 else 0.0 if median == 1 else np.nan
        assert nodule["y_spiculation"] == expected or (
            np.isnan(expected) and np.isnan(nodule["y_spiculation"])
        )
        malignancy = readers["malignancy"].median()
        if malignancy == 3 or 2 < malignancy < 4:
            assert np.isnan(nodule["y_malignancy"])


def test_only_the_chosen_patients_are_read(tmp_path):
    path = tmp_path / "features.csv"
    _rows().to_csv(path, index=False)
    kept = study.load_rows(path, patients=study.parse_patients("1-10,12"))
    numbers = {study.patient_number(p) for p in kept["patient_id"]}
    assert numbers == set(range(1, 11)) | {12}
    assert study.parse_patients("1-500") == set(range(1, 501))


def test_no_patient_is_in_a_training_and_a_test_fold():
    nodules = study.nodule_table(_rows(n_patients=60))
    part = nodules[nodules["y_spiculation"].notna()]
    y = part["y_spiculation"].to_numpy(int)
    groups = part["patient_id"].to_numpy()
    splits = study.grouped_splits(y, groups, folds=5, repeats=3, seed=0)
    assert len(splits) == 15
    for train, test in splits:
        assert not set(groups[train]) & set(groups[test])
        assert len(train) + len(test) == len(y)
    leaky = [(np.arange(0, len(y), 2), np.arange(1, len(y), 2))]
    with pytest.raises(AssertionError, match="patients in train and test"):
        study.check_grouping(leaky, groups)


def test_grouping_stops_a_model_from_memorising_patients():
    # Every nodule of a patient has that patient's label and (nearly) its feature
    # vector: a model that saw the patient in training recognises it, one that did not
    # cannot. Patient-grouped folds must therefore score chance; ungrouped ones do not.
    from sklearn.model_selection import StratifiedKFold

    rng = np.random.default_rng(0)
    n_patients, per_patient = 80, 4
    groups = np.repeat(np.arange(n_patients), per_patient)
    y = rng.integers(0, 2, n_patients)[groups]
    x = rng.normal(size=(n_patients, 5))[groups] + 0.05 * rng.normal(size=(groups.size, 5))
    grouped = study.grouped_splits(y, groups, folds=5, repeats=1)
    honest = study.cross_validated_auc(x, y, groups, "boosting", splits=grouped, folds=5)
    ungrouped = list(StratifiedKFold(5, shuffle=True, random_state=0).split(x, y))
    leaky = study.cross_validated_auc(x, y, groups, "boosting", splits=ungrouped, folds=5)
    assert 0.3 < honest.mean < 0.7
    assert leaky.mean > 0.9


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_study_runs_and_finds_the_informative_column():
    nodules = study.nodule_table(_rows(n_patients=80, seed=1))
    sets = study.feature_sets(list(nodules.columns), "sdf_gauss_detail")
    assert sets["shape"] == ["shape_mesh_volume", "shape_sphericity"]
    assert sets["compact"] == ["compact_spicule_count"]
    assert set(sets["curvature"]) == {"sdf_gauss_detail_triangular_H_mean", "compact_spicule_count"}
    assert sets["shape+curvature"] == sets["shape"] + sets["curvature"]
    for cols in sets.values():
        assert not {"spiculation", "malignancy", "diameter_mm", "annotation_id"} & set(cols)
    chosen = {name: sets[name] for name in ("shape", "compact")}
    table, results = study.run_study(
        nodules,
        chosen,
        tasks=study.TASKS[:1],
        strata=("all", "< 10 mm"),
        folds=3,
        repeats=2,
    )
    assert len(table) == 2 * 2 * len(study.MODELS)
    compact = table[(table["feature_set"] == "compact") & (table["stratum"] == "all")]
    assert (compact["auc_mean"] > 0.8).all()
    assert all(cv.fold_auc.shape == (6,) for cv in results.values())
    text = study.markdown_table(table, "spiculation", "all")
    assert "`compact`" in text and "boosting AUC" in text


def test_reader_agreement_scores_one_reader_against_the_others():
    rows = _rows(n_patients=60, seed=2)
    agreement = study.reader_agreement(rows).set_index("task")
    nodules = rows.groupby(list(study.NODULE_KEY)).size()
    assert agreement.loc["spiculation", "n_nodules"] == int((nodules >= 3).sum())
    # The synthetic readers agree on spiculated or not (1 vs 3..5): a perfect score.
    assert agreement.loc["spiculation", "auc_others"] == 1.0
    assert agreement.loc["spiculation", "auc_all"] == 1.0
    # Their malignancy ratings are independent draws: about chance against the others.
    assert 0.3 < agreement.loc["malignancy", "auc_others"] < 0.7
    # Against a median that includes the reader, the reader's own rating looks better.
    assert agreement.loc["malignancy", "auc_all"] > agreement.loc["malignancy", "auc_others"]
