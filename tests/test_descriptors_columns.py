"""The per-lesion entry point: stable columns, documented, NaN only with a count."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import trimesh

from lesioncurv.descriptors import (
    DEFAULT_SPECTRUM_BINS,
    METHODS,
    SHAPE_FEATURES,
    Column,
    ShapeFeature,
    SpectrumBins,
    curvature_descriptor_names,
    curvature_descriptors,
    describe_curvature_columns,
    shape_feature_names,
    shape_features,
)
from lesioncurv.descriptors.options import DescriptorKeywords, DescriptorOptions
from lesioncurv.errors import ConfigError, MeshError

ROOT = Path(__file__).resolve().parents[1]
R = 8.0
Z = np.array([0.0, 0.0, 1.0])


def _sphere_fields(subdivisions: int = 3, radius: float = R):
    """Exact per-vertex fields of a sphere on an icosphere, as the engine names them."""
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    n = len(mesh.vertices)
    area = np.zeros(n)
    np.add.at(area, mesh.faces.ravel(), np.repeat(mesh.area_faces / 3.0, 3))
    unit = mesh.vertices / np.linalg.norm(mesh.vertices, axis=1)[:, None]
    H, G = np.full(n, 1 / radius), np.full(n, 1 / radius**2)
    fields = {"H_triangular": H, "G_triangular": G, "G_vertex": G.copy()}
    fields["k1_triangular"] = fields["k2_triangular"] = H
    for name in ("laplace_beltrami", "concentrated", "barycentric"):
        fields[f"H_{name}"] = H.copy()
        fields[f"k1_{name}"] = fields[f"k2_{name}"] = H.copy()
    fields["principal_direction"] = np.cross(Z, unit)
    fields["vertex_area"] = area
    return mesh, fields, area


def _row(fields, area, **options):
    options.setdefault("r_eq", R)
    options.setdefault("euler_characteristic", 2)
    options.setdefault("slice_axis", Z)
    return curvature_descriptors(fields, area, **options)


def test_keys_equal_names_in_order_for_several_configurations():
    _, fields, area = _sphere_fields()
    configurations = [
        {},
        {"methods": ["vertex", "triangular"], "percentiles": [10, 90], "prefix": "c_"},
        {"methods": ["barycentric"], "spectrum_bins": {}, "directions": False},
        {"spectrum_bins": {"curvedness": {"absolute": [0, 0.5, 1]}, "G": {"normalised": [0, 1]}}},
    ]
    for options in configurations:
        row = _row(fields, area, **options)
        names_options = {k: v for k, v in options.items()}
        assert list(row) == curvature_descriptor_names(**names_options), options
        assert len(set(row)) == len(row)
        assert all(isinstance(v, float) for v in row.values())


def test_every_column_has_unit_and_meaning():
    for column in describe_curvature_columns():
        assert column.unit and column.meaning, column


def test_example_names_from_the_issue():
    names = set(curvature_descriptor_names())
    for name in (
        "triangular_H_mean",
        "triangular_H_p05",
        "triangular_H_norm_p95",
        "laplace_beltrami_shape_index_mean",
        "triangular_H_spectrum_norm_003",
        "triangular_class_cap_fraction",
        "vertex_kappa_G_norm_p50",
        "triangular_G_integral",
        "gauss_bonnet_2pi_chi",
        "concentrated_folding_index",
        "triangular_intrinsic_curvature_index",
        "barycentric_bending_energy",
        "principal_direction_slice_aligned_fraction",
    ):
        assert name in names, name
    # Scale-free moments and the dimensionless shape index get no norm twin;
    # methods without their own G get no G columns (G_vertex is reported under vertex).
    for name in (
        "triangular_H_norm_skewness",
        "triangular_shape_index_norm_mean",
        "laplace_beltrami_G_mean",
        "vertex_H_mean",
    ):
        assert name not in names, name


def test_sphere_values():
    _, fields, area = _sphere_fields(subdivisions=4)
    mesh_area = area.sum()
    row = _row(fields, area)
    assert row["n_nan_descriptors"] == 0
    assert row["triangular_H_mean"] == pytest.approx(1 / R)
    assert row["triangular_H_norm_p50"] == pytest.approx(1.0)
    assert row["triangular_G_norm_mean"] == pytest.approx(1.0)
    assert row["vertex_kappa_G_norm_p95"] == pytest.approx(1.0)
    assert row["triangular_shape_index_p05"] == pytest.approx(1.0)
    assert row["triangular_class_cap_fraction"] == pytest.approx(1.0)
    assert row["triangular_class_elliptic_fraction"] == pytest.approx(1.0)
    assert row["triangular_H_integral"] == pytest.approx(mesh_area / R)
    assert row["triangular_H_integral_norm"] == pytest.approx(mesh_area / R**2)
    assert row["vertex_G_integral"] == pytest.approx(row["gauss_bonnet_2pi_chi"], rel=3e-3)
    assert row["laplace_beltrami_bending_energy"] == pytest.approx(8 * np.pi, rel=3e-3)
    assert row["triangular_folding_index"] == 0.0
    assert row["vertex_intrinsic_curvature_index"] == pytest.approx(1.0, rel=3e-3)
    # H·R_eq = 1 falls in the normalised bin [1, 1.5) = bin 12 of −5…5 by 0.5.
    assert row["triangular_H_spectrum_norm_012"] == pytest.approx(1.0)
    assert row["triangular_H_spectrum_abs_011"] == pytest.approx(1.0)  # 0.125 in [0.1, 0.2)
    assert row["principal_direction_slice_mean_abs_cos"] == pytest.approx(0.0, abs=1e-12)
    assert row["principal_direction_n_invalid"] == 2  # e_phi vanishes at the poles


def test_every_spectrum_sums_to_one():
    rng = np.random.default_rng(4)
    _, fields, area = _sphere_fields()
    noisy = {
        k: (v + rng.normal(scale=0.3, size=v.shape) if v.ndim == 1 else v)
        for k, v in fields.items()
    }
    row = _row(noisy, area)
    groups: dict[str, float] = {}
    for name, value in row.items():
        if "_spectrum_" in name:
            groups.setdefault(name.rsplit("_", 1)[0], 0.0)
            groups[name.rsplit("_", 1)[0]] += value
    # H (abs, norm) × 4 methods with H, kappa_G (abs, norm) × 2 with G, shape_index × 4.
    assert len(groups) == 4 * 2 + 2 * 2 + 4
    for key, total in groups.items():
        assert total == pytest.approx(1.0, abs=1e-12), key
    for method in ("triangular", "laplace_beltrami", "concentrated", "barycentric"):
        classes = [
            row[f"{method}_class_{c}_fraction"]
            for c in ("cup", "trough", "rut", "saddle", "ridge", "dome", "cap")
        ]
        assert math.fsum(classes) == pytest.approx(1.0, abs=1e-12)
    for method in ("triangular", "vertex"):
        signs = [row[f"{method}_class_{c}_fraction"] for c in ("elliptic", "hyperbolic", "flat")]
        assert math.fsum(signs) == pytest.approx(1.0, abs=1e-12)


def test_nan_in_a_field_is_excluded_and_counted():
    _, fields, area = _sphere_fields()
    fields = dict(fields)
    H = fields["H_laplace_beltrami"].copy()
    H[:7] = np.nan
    fields["H_laplace_beltrami"] = H
    row = _row(fields, area)
    assert row["laplace_beltrami_H_n_nonfinite"] == 7
    assert row["laplace_beltrami_H_mean"] == pytest.approx(1 / R)
    assert row["triangular_H_n_nonfinite"] == 0
    assert row["n_nan_descriptors"] == 0
    assert not any(math.isnan(v) for v in row.values())


def test_empty_mesh_and_bad_radius_give_counted_nans():
    empty = {
        k: (np.zeros((0, 3)) if v.ndim == 2 else np.zeros(0))
        for k, v in _sphere_fields()[1].items()
    }
    row = _row(empty, np.zeros(0), r_eq=float("nan"), euler_characteristic=0)
    assert list(row) == curvature_descriptor_names()
    assert row["n_vertices"] == 0 and row["vertex_area_total"] == 0
    assert math.isnan(row["triangular_H_mean"])
    n_nan = sum(math.isnan(v) for k, v in row.items() if k != "n_nan_descriptors")
    assert row["n_nan_descriptors"] == n_nan > 0
    # Zero area everywhere: statistics NaN, integrals 0.
    _, fields, area = _sphere_fields()
    flat = _row(fields, np.zeros_like(area))
    assert math.isnan(flat["triangular_H_mean"]) and flat["triangular_H_integral"] == 0.0
    assert flat["vertex_area_total"] == 0.0
    # r_eq ≤ 0: only the normalised columns (and sign classes) are NaN.
    bad = _row(fields, area, r_eq=-1.0)
    assert math.isnan(bad["triangular_H_norm_mean"]) and not math.isnan(bad["triangular_H_mean"])


def test_k1_k2_derived_when_absent():
    _, fields, area = _sphere_fields()
    reduced = {k: v for k, v in fields.items() if not k.startswith(("k1_", "k2_"))}
    full = _row(fields, area)
    derived = _row(reduced, area)
    assert derived["barycentric_k1_mean"] == pytest.approx(full["barycentric_k1_mean"])
    assert derived["triangular_shape_index_mean"] == pytest.approx(1.0)


def test_configuration_errors_name_the_problem():
    _, fields, area = _sphere_fields()
    with pytest.raises(ConfigError, match="unknown curvature methods"):
        curvature_descriptor_names(methods=["triangle"])
    with pytest.raises(ConfigError, match="repeated"):
        curvature_descriptor_names(percentiles=[5, 5.0])
    with pytest.raises(ConfigError, match="unknown quantities"):
        curvature_descriptor_names(spectrum_bins={"Q": SpectrumBins(absolute=(0, 1))})
    with pytest.raises(ConfigError, match="dimensionless"):
        curvature_descriptor_names(spectrum_bins={"shape_index": {"normalised": [0, 1]}})
    with pytest.raises(ConfigError, match="H_concentrated"):
        _row({k: v for k, v in fields.items() if k != "H_concentrated"}, area)
    with pytest.raises(ConfigError, match="slice_axis"):
        _row(fields, area, slice_axis=None)
    with pytest.raises(MeshError):
        _row({**fields, "G_vertex": np.ones(3)}, area)


def test_with_the_curvature_engine():
    curvature = pytest.importorskip("lesioncurv.curvature")
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=R)
    fields = curvature.curvatures(mesh.vertices, mesh.faces)
    features = shape_features(
        mesh.vertices, mesh.faces, voxel_centres=mesh.vertices, voxel_volume=1.0
    )
    row = curvature_descriptors(
        fields,
        fields["vertex_area"],
        r_eq=features["r_eq"],
        euler_characteristic=int(features["euler_characteristic"]),
        slice_axis=Z,
    )
    assert list(row) == curvature_descriptor_names()
    assert row["n_nan_descriptors"] == 0
    for method in METHODS:
        key = f"{method}_H_norm_p50" if method != "vertex" else "vertex_kappa_G_norm_p50"
        assert row[key] == pytest.approx(1.0, abs=0.02), method
    assert row["vertex_G_integral"] == pytest.approx(4 * np.pi, rel=1e-9)  # exact angle deficit
    assert list(shape_feature_names()) == list(features)
    assert set(DEFAULT_SPECTRUM_BINS) == {"H", "kappa_G", "shape_index"}


def test_rounding_noise_around_zero_counts_as_zero():
    """±1e-18 noise on flat terraces must not scatter percentiles or the shape index."""
    _, fields, area = _sphere_fields()
    flat = {key: np.zeros_like(value) for key, value in fields.items() if value.ndim == 1}
    flat["vertex_area"] = area
    flat["principal_direction"] = fields["principal_direction"]
    rng = np.random.default_rng(1)
    noisy = dict(flat)
    for key, value in flat.items():
        if key not in ("vertex_area",) and value.ndim == 1:
            noisy[key] = value + rng.choice([-1e-18, 1e-18], size=value.shape)
    exact = _row(flat, area, directions=False)
    jittered = _row(noisy, area, directions=False)
    assert exact.keys() == jittered.keys()
    for key in exact:
        assert exact[key] == jittered[key] or (
            math.isnan(exact[key]) and math.isnan(jittered[key])
        ), key


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"methods": ["triangular"], "percentiles": [], "prefix": "p_"},
        {"methods": ["vertex", "concentrated"], "percentiles": [0, 2.5, 100]},
        {"methods": [], "directions": False},
        {"methods": ["laplace_beltrami"], "directions": False, "alignment_angle_degrees": 10},
        {
            "spectrum_bins": {
                "k1": {"absolute": [-1, 0, 1], "normalised": [-2, 0, 2]},
                "G": {"normalised": [0, 1]},
                "curvedness": SpectrumBins(absolute=(0.0, 0.5, 1.0)),
            },
            "flat_tolerance": 0.0,
        },
    ],
)
def test_described_columns_are_the_computed_keys(options):
    """Columns and values come from one walk: the descriptions match every lesion's keys."""
    columns = describe_curvature_columns(**options)
    names = [column.name for column in columns]
    assert len(set(names)) == len(names)
    assert all(column.unit and column.meaning for column in columns)
    _, fields, area = _sphere_fields(subdivisions=2)
    empty = {k: v[:0] for k, v in fields.items()}
    for lesion_fields, lesion_area, r_eq in ((fields, area, R), (empty, area[:0], float("nan"))):
        row = _row(lesion_fields, lesion_area, r_eq=r_eq, **options)
        assert list(row) == names
        assert all(isinstance(value, float) for value in row.values())
        n_nan = sum(math.isnan(value) for value in list(row.values())[:-1])
        assert row[names[-1]] == n_nan


def test_shape_columns_are_the_computed_keys():
    mesh, _, _ = _sphere_fields(subdivisions=2)
    features = shape_features(
        mesh.vertices, mesh.faces, voxel_centres=mesh.vertices, voxel_volume=1.0, prefix="s_"
    )
    assert list(features) == ["s_" + column.name for column in SHAPE_FEATURES]
    assert list(features) == shape_feature_names(prefix="s_")
    assert ShapeFeature is Column


def test_options_object_and_keywords_are_one_definition():
    """The keywords are DescriptorOptions' fields (spectrum as spectrum_bins), same rules."""
    keywords = set(DescriptorKeywords.__annotations__)
    fields = set(DescriptorOptions.option_keys())
    assert keywords == (fields - {"spectrum"}) | {"spectrum_bins"}
    chosen = {"methods": ["vertex", "triangular"], "percentiles": [10, 90], "directions": False}
    options = DescriptorOptions(**chosen)
    assert curvature_descriptor_names(options=options, prefix="s_") == curvature_descriptor_names(
        prefix="s_", **chosen
    )
    assert describe_curvature_columns(options=DescriptorOptions()) == describe_curvature_columns()
    _, fields_, area = _sphere_fields(subdivisions=2)
    assert _row(fields_, area, options=options) == _row(fields_, area, **chosen)
    with pytest.raises(TypeError, match="not both"):
        curvature_descriptor_names(options=options, methods=["vertex"])
    with pytest.raises(TypeError, match="unexpected keyword argument 'percentile'"):
        curvature_descriptor_names(percentile=[5])  # type: ignore[call-arg]
    with pytest.raises(TypeError, match="must be a DescriptorOptions"):
        curvature_descriptor_names(options={"methods": ["vertex"]})  # type: ignore[arg-type]
