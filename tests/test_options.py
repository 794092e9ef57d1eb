"""The typed options model: field rules, mapping in and out, and each stage's options classes."""

from __future__ import annotations

from dataclasses import FrozenInstanceError, dataclass

import numpy as np
import pytest

from lesioncurv.curvature import METHODS as ENGINE_METHODS
from lesioncurv.curvature.geometry import NORMAL_RULES
from lesioncurv.curvature.methods import WEIGHTINGS
from lesioncurv.curvature.options import CurvatureOptions
from lesioncurv.descriptors import DEFAULT_SPECTRUM_BINS, METHODS, SpectrumBins
from lesioncurv.descriptors.options import DescriptorOptions, engine_methods
from lesioncurv.errors import ConfigError
from lesioncurv.options import (
    AUTO,
    Location,
    Options,
    choice,
    flag,
    integer,
    number,
    parse_sequence,
    section,
    shown,
)
from lesioncurv.surface import SURFACE_MODES, mode_options
from lesioncurv.surface.levelset import INTERPOLATION_ORDERS
from lesioncurv.surface.modes import SdfGaussOptions, TaubinOptions


@dataclass(frozen=True)
class _Inner(Options):
    depth: int = integer(2, "how deep", minimum=0, maximum=5)


@dataclass(frozen=True)
class _Outer(Options):
    size: float | str = number(AUTO, "a size", above=0.0, maximum=10.0, auto=True)
    kind: str = choice("a", ("a", "b"), "a kind")
    order: int = choice(3, (1, 3), "an order")
    on: bool = flag(True, "on or off")
    inner: _Inner = section(_Inner, "nested keys at this level")  # noqa: RUF009


def test_defaults_round_trip_and_sections_are_flat():
    outer = _Outer()
    assert outer.to_mapping() == {"size": "auto", "kind": "a", "order": 3, "on": True, "depth": 2}
    assert _Outer.option_keys() == {
        "size": "a size",
        "kind": "a kind",
        "order": "an order",
        "on": "on or off",
        "depth": "how deep",
    }
    changed = _Outer.from_mapping({"size": 2, "depth": 4.0, "order": 1.0})
    assert changed.inner.depth == 4 and isinstance(changed.inner.depth, int)
    assert changed.size == 2.0 and changed.order == 1
    assert _Outer.from_mapping(changed.to_mapping()) == changed
    assert _Outer.from_mapping(changed) is changed
    assert changed.option_value("depth") == 4
    with pytest.raises(KeyError):
        changed.option_value("nope")
    with pytest.raises(FrozenInstanceError):
        changed.size = 3.0  # type: ignore[misc]


def test_direct_construction_is_validated_too():
    with pytest.raises(ConfigError, match=r"<_Outer>: 'size' must be > 0; got -1"):
        _Outer(size=-1)
    with pytest.raises(ConfigError, match=r"<_Inner>: 'depth' must be ≤ 5"):
        _Inner(depth=6)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"size": 0}, r"f\.yaml: 'top\.size' must be > 0; got 0"),
        ({"size": 11}, r"'top\.size' must be ≤ 10; got 11"),
        ({"size": "big"}, r"'top\.size' must be a number or 'auto'; got 'big'"),
        ({"size": float("nan")}, r"'top\.size' must be a number or 'auto'"),
        ({"size": True}, r"'top\.size' must be a number"),
        ({"kind": "c"}, r"'top\.kind' must be one of a, b; got 'c'"),
        ({"order": 2}, r"'top\.order' must be one of 1, 3; got 2"),
        ({"order": True}, r"'top\.order' must be one of 1, 3; got True"),
        ({"on": 1}, r"'top\.on' must be true or false; got 1"),
        ({"depth": 1.5}, r"'top\.depth' must be an integer; got 1\.5"),
        ({"depth": -1}, r"'top\.depth' must be ≥ 0; got -1"),
        ({"sise": 1}, r"f\.yaml: no option 'top\.sise' \(did you mean 'size'\?\); allowed here"),
        ([1, 2], r"f\.yaml: 'top' must be a mapping"),
    ],
)
def test_errors_name_the_source_and_the_dotted_key(data, message):
    with pytest.raises(ConfigError, match=message):
        _Outer.from_mapping(data, where="f.yaml", path="top")


def test_sequences_are_bounded_before_their_items_are_read():
    at = Location("f.yaml", "xs")
    assert parse_sequence(np.arange(3), at, lambda v, _: int(v), max_items=3) == (0, 1, 2)
    assert parse_sequence("one", at, lambda v, _: v, max_items=3, single=True) == ("one",)

    def never(value: object, where: Location) -> object:
        raise AssertionError("items of an over-long list must not be parsed")

    with pytest.raises(ConfigError, match=r"'xs' must list at most 3 values; got 1000000"):
        parse_sequence(range(10**6), at, never, max_items=3)
    with pytest.raises(ConfigError, match=r"'xs' must list at least 1 values; got 0"):
        parse_sequence([], at, never, max_items=3)

    def positive(value: object, where: Location) -> object:
        raise where.error("is bad")

    with pytest.raises(ConfigError, match=r"'xs\[0\]' is bad"):
        parse_sequence([5], at, positive, max_items=3)


def test_messages_show_short_values():
    assert len(shown(list(range(10**6)))) < 80
    nested: list[object] = []
    nested.append(nested)
    assert len(shown(nested)) < 80


# ----------------------------------------------------------------------------- stage options


def test_curvature_choices_are_the_engines_tables():
    fields = CurvatureOptions.option_keys()
    assert list(fields) == ["normals", "weighting", "normal_iterations"]
    for normals in NORMAL_RULES:
        assert CurvatureOptions(normals=normals).normals == normals
    for weighting in WEIGHTINGS:
        assert CurvatureOptions(weighting=weighting).weighting == weighting
    with pytest.raises(ConfigError, match="'normal_iterations' must be ≤ 100"):
        CurvatureOptions(normal_iterations=10**9)


def test_descriptor_options_defaults_are_the_stage_defaults():
    options = DescriptorOptions()
    assert options.methods == tuple(METHODS)
    assert options.spectrum == DEFAULT_SPECTRUM_BINS
    assert options.to_mapping()["percentiles"] == [5, 25, 50, 75, 95]
    assert DescriptorOptions.from_mapping(options.to_mapping()) == options
    single = DescriptorOptions(methods="vertex")  # type: ignore[arg-type]
    assert single.methods == ("vertex",)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"flat_tolerance": -0.1}, r"'flat_tolerance' must be ≥ 0"),
        ({"flat_tolerance": 11}, r"'flat_tolerance' must be ≤ 10"),
        ({"alignment_angle_degrees": 0}, r"'alignment_angle_degrees' must be > 0"),
        ({"alignment_angle_degrees": 120}, r"'alignment_angle_degrees' must be ≤ 90"),
        ({"percentiles": list(range(102))}, r"'percentiles' must list at most 101 values"),
        ({"percentiles": [10, 5]}, r"'percentiles' must increase"),
        ({"percentiles": [2.5, 2.5000001]}, r"'percentiles' are repeated"),
        ({"percentiles": [-1]}, r"'percentiles\[0\]' must be ≥ 0"),
        ({"methods": [1]}, r"'methods' lists unknown curvature methods \[1\]"),
        ({"methods": ["vertex", "vertex"]}, r"'methods' lists a method twice"),
        ({"spectrum": {"H": {"absolute": [0.0] * 1002}}}, r"'spectrum\.H\.absolute' must list"),
        (
            {"spectrum": {"H": {"absolute": {"range": [0, 1], "bins": 1001}}}},
            r"'spectrum\.H\.absolute\.bins' must be ≤ 1000",
        ),
        (
            {"spectrum": {"H": {"absolute": {"range": [1, 0], "bins": 4}}}},
            r"'spectrum\.H\.absolute\.range' needs low < high",
        ),
        ({"spectrum": {"H": {"absolute": {"bins": 4}}}}, r"'spectrum\.H\.absolute' must be an"),
        ({"spectrum": {"H": {"absolute": [0, "x"]}}}, r"'spectrum\.H\.absolute\[1\]' must be"),
        ({"spectrum": {"H": [0, 1]}}, r"'spectrum\.H' must map 'absolute'"),
    ],
)
def test_descriptor_option_rules(data, message):
    with pytest.raises(ConfigError, match=message):
        DescriptorOptions.from_mapping(data, where="d.yaml")


def test_spectrum_accepts_bins_objects_and_the_range_form():
    options = DescriptorOptions(
        spectrum={
            "H": SpectrumBins(absolute=(0.0, 1.0)),
            "G": {"normalised": {"range": [-1, 1], "bins": 2}},
        }
    )
    assert options.spectrum["H"] == SpectrumBins(absolute=(0.0, 1.0))
    assert options.spectrum["G"] == SpectrumBins(normalised=(-1.0, 0.0, 1.0))
    assert options.to_mapping()["spectrum"] == {
        "G": {"normalised": [-1.0, 0.0, 1.0]},
        "H": {"absolute": [0.0, 1.0]},
    }


def test_engine_methods_is_the_one_place_that_pairs_mean_methods_with_g_vertex():
    def chosen(*methods: str, directions: bool = False) -> list[str]:
        return engine_methods(DescriptorOptions(methods=methods, directions=directions))

    assert chosen("triangular") == ["triangular"]
    assert chosen("vertex") == ["vertex"]
    assert chosen("laplace_beltrami") == ["laplace_beltrami", "vertex"]
    assert chosen("triangular", "barycentric", directions=True) == [
        "barycentric",
        "direction",
        "triangular",
        "vertex",
    ]
    assert set(engine_methods(DescriptorOptions())) <= set(ENGINE_METHODS)


def test_every_surface_mode_declares_typed_options():
    for name, mode in SURFACE_MODES.items():
        assert mode.name == name and mode.summary
        options = mode.options()
        assert mode.defaults == options.to_mapping()
        assert mode_options(name, mode.defaults) == options
        assert not hasattr(mode, "build")  # the builders are private
    level_set = SURFACE_MODES["sdf"].options()
    assert isinstance(level_set.relax_iterations, int)  # type: ignore[attr-defined]
    assert isinstance(level_set.interpolation_order, int)  # type: ignore[attr-defined]


@pytest.mark.parametrize(
    ("mode", "options", "message"),
    [
        ("sdf", {"interpolation_order": 7}, r"'interpolation_order' must be one of 1, 3; got 7"),
        ("sdf", {"relax_iterations": 2.5}, r"'relax_iterations' must be an integer; got 2\.5"),
        ("sdf", {"relax_iterations": 101}, r"'relax_iterations' must be ≤ 100"),
        ("sdf", {"fine_spacing_mm": 0.01}, r"'fine_spacing_mm' must be ≥ 0\.05"),
        ("sdf", {"fine_spacing_mm": 0}, r"'fine_spacing_mm' must be ≥ 0\.05"),
        ("sdf_gauss", {"sigma_mm": 0}, r"'sigma_mm' must be > 0; got 0"),
        ("sdf_gauss", {"sigma_mm": -1}, r"'sigma_mm' must be > 0; got -1"),
        ("sdf_gauss", {"shrinkage_correction": -1}, r"'shrinkage_correction' must be ≥ 0"),
        ("sdf_gauss", {"detail_margin": 1}, r"no option 'detail_margin'"),
        ("sdf_gauss_detail", {"detail_margin": 0}, r"'detail_margin' must be > 0"),
        ("sdf_gauss_spicules", {"min_length_mm": 0}, r"'min_length_mm' must be > 0"),
        ("taubin", {"smoothing_mm": 0}, r"'smoothing_mm' must be > 0"),
        ("raw", {"sigma_mm": 1}, r"no option 'sigma_mm'; allowed here: none"),
    ],
)
def test_surface_mode_option_rules(mode, options, message):
    with pytest.raises(ConfigError, match=message):
        mode_options(mode, options)


def test_surface_mode_options_objects():
    assert set(INTERPOLATION_ORDERS) == {1, 3}
    fine = SdfGaussOptions(sigma_mm=1.5)
    assert mode_options("sdf_gauss", fine) is fine
    assert mode_options("sdf_gauss", {"sigma_mm": "auto"}).sigma_mm == AUTO  # type: ignore[attr-defined]
    with pytest.raises(ConfigError, match="mode 'taubin' takes TaubinOptions, not SdfGaussOptions"):
        mode_options("taubin", fine)
    with pytest.raises(ValueError, match="unknown surface mode"):
        mode_options("smooth")
    assert TaubinOptions().smoothing_mm == AUTO


def test_a_number_choice_given_as_text_gets_a_useful_hint():
    hint = r"got '3' \(did you mean the number 3, without quotes\?\)"
    with pytest.raises(ConfigError, match=hint):
        mode_options("sdf", {"interpolation_order": "3"})
    from lesioncurv.options import parse_choice

    with pytest.raises(ConfigError, match=r"did you mean 'sdf_gauss'\?"):
        parse_choice("sdf_gaus", Location("f.yaml", "mode"), ["sdf", "sdf_gauss"])
