"""Area-weighted statistics, spectra and shape classes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats as scipy_stats

from lesioncurv.descriptors import (
    SHAPE_INDEX_CLASSES,
    SpectrumBins,
    area_histogram,
    area_weighted_statistics,
    bin_labels,
    gaussian_sign_fractions,
    shape_index_fractions,
    weighted_moments,
    weighted_percentiles,
)
from lesioncurv.descriptors.statistics import percentile_label, statistic_labels
from lesioncurv.errors import MeshError

LEVELS = [0, 5, 12.5, 25, 50, 75, 95, 100]


@pytest.mark.parametrize("n", [1, 2, 3, 4, 10, 20, 101])
def test_equal_weights_match_numpy_averaged_inverted_cdf(n):
    x = np.random.default_rng(n).normal(size=n)
    expected = np.percentile(x, LEVELS, method="averaged_inverted_cdf")
    np.testing.assert_allclose(
        weighted_percentiles(x, np.ones(n), LEVELS), expected, rtol=1e-15, atol=0
    )
    # Any common scale of the weights (not exactly representable) gives the same.
    np.testing.assert_allclose(weighted_percentiles(x, np.full(n, 0.1), LEVELS), expected)


@pytest.mark.parametrize("seed", range(6))
def test_integer_weights_match_repeated_samples(seed):
    rng = np.random.default_rng(seed)
    x = np.round(rng.normal(size=15), 1)  # ties included
    counts = rng.integers(0, 4, size=15)
    counts[0] = max(counts[0], 1)
    repeated = np.repeat(x, counts)
    got = weighted_percentiles(x, counts.astype(float), LEVELS)
    np.testing.assert_allclose(
        got, np.percentile(repeated, LEVELS, method="averaged_inverted_cdf"), atol=1e-15
    )
    mean, sd, skewness, kurtosis = weighted_moments(x, counts.astype(float))
    assert mean == pytest.approx(repeated.mean(), rel=1e-12)
    assert sd == pytest.approx(repeated.std(), rel=1e-12)
    assert skewness == pytest.approx(scipy_stats.skew(repeated, bias=True), rel=1e-9, abs=1e-12)
    assert kurtosis == pytest.approx(
        scipy_stats.kurtosis(repeated, fisher=True, bias=True), rel=1e-9, abs=1e-12
    )


def test_kurtosis_is_excess():
    x = np.random.default_rng(3).normal(size=200_000)
    _, sd, skewness, kurtosis = weighted_moments(x, np.ones_like(x))
    assert sd == pytest.approx(1.0, abs=0.01)
    assert abs(skewness) < 0.02
    assert abs(kurtosis) < 0.05  # excess: ≈ 0 for a normal, not 3


def test_weighting_changes_the_answer():
    x = np.array([0.0, 1.0])
    out = area_weighted_statistics(x, np.array([3.0, 1.0]))
    assert out["mean"] == pytest.approx(0.25)
    assert out["p50"] == 0.0
    assert out["p75"] == 0.5  # cumulative weight exactly 3/4: midpoint
    assert out["p95"] == 1.0


def test_point_mass_has_zero_shape_moments():
    out = area_weighted_statistics(np.full(50, 0.1), np.random.default_rng(0).random(50))
    assert out["mean"] == pytest.approx(0.1) and out["sd"] < 1e-15
    assert out["skewness"] == 0.0 and out["kurtosis"] == 0.0


def test_nonfinite_values_are_excluded_and_counted():
    x = np.array([1.0, 2.0, np.nan, 3.0, np.inf, 4.0])
    w = np.array([1.0, 1.0, 1.0, 1.0, 1.0, np.nan])
    out = area_weighted_statistics(x, w)
    assert out["n_nonfinite"] == 3 and out["n_valid"] == 3
    assert out["mean"] == pytest.approx(2.0)
    assert list(out) == [*statistic_labels(), "n_nonfinite", "n_valid"]
    assert all(math.isfinite(v) for v in out.values())


def test_no_finite_area_gives_nan_with_counts():
    out = area_weighted_statistics(np.array([np.nan, 1.0]), np.array([1.0, 0.0]))
    assert out["n_valid"] == 0 and out["n_nonfinite"] == 1
    assert all(math.isnan(out[k]) for k in statistic_labels())
    empty = area_weighted_statistics(np.zeros(0), np.zeros(0))
    assert empty["n_valid"] == 0 and math.isnan(empty["mean"])


def test_bad_weights_raise():
    with pytest.raises(MeshError):
        area_weighted_statistics(np.ones(3), np.array([1.0, -1.0, 1.0]))
    with pytest.raises(MeshError):
        area_weighted_statistics(np.ones(3), np.ones(4))


def test_percentile_labels():
    assert [percentile_label(q) for q in (5, 50, 2.5, 99.9)] == ["p05", "p50", "p02_5", "p99_9"]
    with pytest.raises(ValueError):
        percentile_label(101)


# --- spectra -----------------------------------------------------------------


def test_spectrum_mass_sums_to_one_with_under_and_overflow():
    rng = np.random.default_rng(7)
    x = rng.normal(scale=2.0, size=5000)
    w = rng.random(5000)
    edges = np.linspace(-1.0, 1.0, 11)
    mass = area_histogram(x, w, edges=edges)
    assert mass.shape == (12,)
    assert math.fsum(mass) == pytest.approx(1.0, abs=1e-14)
    assert mass[0] == pytest.approx(w[x < -1].sum() / w.sum())
    assert mass[-1] == pytest.approx(w[x > 1].sum() / w.sum())
    # Dyadic weights: every partial sum is exact, so the mass sums to 1 exactly.
    exact = area_histogram(x[:8], np.full(8, 0.125), edges=edges)
    assert float(np.sum(exact)) == 1.0


def test_spectrum_bin_boundaries():
    edges = [0.0, 1.0, 2.0]
    x = np.array([-0.5, 0.0, 0.5, 1.0, 2.0, 2.5])
    mass = area_histogram(x, np.ones(6), edges=edges)
    # under: −0.5; [0, 1): 0, 0.5; [1, 2]: 1, 2 (last bin closed); over: 2.5
    np.testing.assert_allclose(mass * 6, [1, 2, 2, 1])
    assert bin_labels(edges) == ["under", "000", "001", "over"]


def test_spectrum_ignores_nonfinite_and_handles_empty():
    mass = area_histogram(np.array([np.nan, 0.5]), np.ones(2), edges=[0.0, 1.0])
    np.testing.assert_allclose(mass, [0.0, 1.0, 0.0])
    assert np.all(np.isnan(area_histogram(np.zeros(0), np.zeros(0), edges=[0.0, 1.0])))


def test_spectrum_edges_are_validated():
    with pytest.raises(ValueError):
        SpectrumBins(absolute=(0.0, 0.0, 1.0))
    with pytest.raises(ValueError):
        SpectrumBins(absolute=(1.0,))
    with pytest.raises(ValueError):
        area_histogram(np.ones(2), np.ones(2), edges=[0.0, np.nan])


# --- classes -----------------------------------------------------------------


def test_shape_index_class_boundaries_are_exact():
    s = np.array([-1.0, -5 / 8, -3 / 8, -1 / 8, 0.0, 1 / 8, 3 / 8, 5 / 8, 1.0])
    expected = ["cup", "trough", "rut", "saddle", "saddle", "saddle", "ridge", "dome", "cap"]
    for value, name in zip(s, expected, strict=True):
        fractions = shape_index_fractions(np.array([value]), np.ones(1))
        assert fractions[name] == 1.0, (value, fractions)
    # Just inside each side of a boundary.
    eps = 1e-12
    assert shape_index_fractions(np.array([-5 / 8 - eps]), np.ones(1))["cup"] == 1.0
    assert shape_index_fractions(np.array([5 / 8 + eps]), np.ones(1))["cap"] == 1.0


def test_shape_index_fractions_sum_to_one():
    rng = np.random.default_rng(2)
    s = rng.uniform(-1, 1, size=10_000)
    w = rng.random(10_000)
    fractions = shape_index_fractions(s, w)
    assert list(fractions) == list(SHAPE_INDEX_CLASSES)
    assert math.fsum(fractions.values()) == pytest.approx(1.0, abs=1e-14)
    # Uniform S: the end classes are 3/16 of the area, the inner ones 1/8.
    assert fractions["cap"] == pytest.approx(3 / 16, abs=0.01)
    assert fractions["ridge"] == pytest.approx(1 / 8, abs=0.01)


def test_gaussian_sign_classes_with_dimensionless_tolerance():
    r_eq = 10.0
    kappa = np.array([0.1, 0.02, 0.0, -0.005, -0.05])  # ×R_eq: 1, 0.2, 0, −0.05, −0.5
    fractions = gaussian_sign_fractions(kappa, np.ones(5), r_eq=r_eq, tolerance=0.1)
    assert fractions == pytest.approx({"elliptic": 0.4, "hyperbolic": 0.2, "flat": 0.4})
    assert math.fsum(fractions.values()) == pytest.approx(1.0)
    # The same curvatures on a lesion twice as large: the tolerance scales with size.
    larger = gaussian_sign_fractions(kappa, np.ones(5), r_eq=2 * r_eq, tolerance=0.1)
    assert larger["flat"] == pytest.approx(0.2)
    undefined = gaussian_sign_fractions(kappa, np.ones(5), r_eq=float("nan"))
    assert all(math.isnan(v) for v in undefined.values())
