"""Configuration: defaults, files, round trips, and rejection of bad keys and values by name."""

from __future__ import annotations

import copy
import json
import pickle
from pathlib import Path

import pytest

from lesioncurv.config import (
    DEFAULT_CONFIG,
    MAX_NESTING,
    ExtractionConfig,
    config_to_yaml,
    load_config,
)
from lesioncurv.curvature.options import CurvatureOptions
from lesioncurv.descriptors import curvature_descriptor_names
from lesioncurv.descriptors.options import DescriptorOptions
from lesioncurv.errors import ConfigError
from lesioncurv.surface import SURFACE_MODES
from lesioncurv.surface.modes import SdfGaussDetailOptions

PHANTOM = Path(__file__).parents[1] / "phantoms" / "data" / "sphere_r10_aniso.nii.gz"


def _write(tmp_path: Path, text: str, name: str = "my.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_defaults_are_complete_and_valid():
    config = load_config()
    assert isinstance(config, ExtractionConfig)
    assert set(config) == set(DEFAULT_CONFIG) and dict(config) == DEFAULT_CONFIG
    mode = "sdf_gauss_detail"  # chosen by the accuracy benchmark and the classification study
    defaults = SURFACE_MODES[mode].defaults
    assert config["surfaces"] == [{"name": mode, "mode": mode, "options": defaults}]
    assert config["normals"] == "tip" and config["weighting"] == "area"
    assert config["percentiles"] == [5, 25, 50, 75, 95] and config["labels"] is None


def test_typed_attributes_and_the_flat_mapping_agree():
    config = load_config({"normals": "area", "labels": [3, 1], "methods": ["vertex"]})
    assert config.curvature == CurvatureOptions(normals="area")
    assert config.descriptors.methods == ("vertex",)
    assert config.labels == (3, 1) and config["labels"] == [3, 1]
    assert isinstance(config.surfaces[0].options, SdfGaussDetailOptions)
    assert config["normal_iterations"] == 1 and config.get("nope") is None
    with pytest.raises(KeyError):
        config["nope"]
    # the mapping hands out copies: changing one does not change the configuration
    config["methods"].append("triangular")
    assert config["methods"] == ["vertex"]


def test_a_config_passes_through_load_config_and_pickles():
    config = load_config({"percentiles": [10, 90]})
    assert load_config(config) is config
    assert pickle.loads(pickle.dumps(config)) == config == copy.deepcopy(config)
    assert config == dict(config) and config != load_config()
    json.dumps(dict(config))  # plain values


def test_yaml_round_trip_of_the_defaults_and_of_a_custom_config(tmp_path):
    custom = load_config(
        {
            "labels": 2,
            "components": "split",
            "surfaces": [
                {"name": "fine", "mode": "sdf_gauss", "options": {"sigma_mm": 1.5}},
                {"name": "spiky", "mode": "sdf_gauss_spicules", "options": {"min_length_mm": 2}},
                "raw",
                {"mode": "taubin", "options": {"smoothing_mm": "auto"}},
            ],
            "methods": ["triangular"],
            "percentiles": [2.5, 50, 97.5],
            "spectrum": {"H": {"absolute": {"range": [-1, 1], "bins": 4}}, "G": {}},
            "flat_tolerance": 0,
            "directions": False,
            "alignment_angle_degrees": 12.5,
        }
    )
    for config in (load_config(), custom):
        text = config_to_yaml(config)
        assert load_config(_write(tmp_path, text)) == config
    assert load_config(_write(tmp_path, config_to_yaml(custom))).labels == (2,)


def test_yaml_has_a_comment_for_every_key_and_shows_every_modes_options():
    text = config_to_yaml()
    lines = text.splitlines()
    for key in DEFAULT_CONFIG:
        (index,) = [i for i, line in enumerate(lines) if line.startswith(f"{key}:")]
        assert lines[index - 1].startswith("#"), key
    assert "options: {}" not in text
    for name, mode in SURFACE_MODES.items():
        assert f"#   {name}: " in text
        for key in mode.defaults:
            assert f"{key}: " in text, (name, key)
    for key in SURFACE_MODES["sdf_gauss_detail"].defaults:  # the configured surface, in full
        assert f"\n    {key}: " in text


def test_json_file(tmp_path):
    path = _write(tmp_path, json.dumps({"normals": "area", "labels": 2}), "c.json")
    config = load_config(path)
    assert config["normals"] == "area" and config["labels"] == [2]


def test_spectrum_range_form_gives_linspace_edges():
    config = load_config({"spectrum": {"H": {"absolute": {"range": [-1, 1], "bins": 4}}}})
    assert config["spectrum"] == {"H": {"absolute": [-1.0, -0.5, 0.0, 0.5, 1.0]}}


def test_yaml_scientific_numbers_are_numbers(tmp_path):
    path = _write(
        tmp_path,
        "flat_tolerance: 1e-1\nalignment_angle_degrees: 2.5E1\nnormal_iterations: 1e1\n"
        "surfaces: [{mode: sdf, options: {fine_spacing_mm: 5e-1}}]\n"
        "spectrum: {H: {absolute: [-1e0, .5, +1.5e+0]}}\nlabels: [1, 0x2]\n",
    )
    config = load_config(path)
    assert config["flat_tolerance"] == 0.1 and config["alignment_angle_degrees"] == 25.0
    assert config["normal_iterations"] == 10 and isinstance(config["normal_iterations"], int)
    assert config["surfaces"][0]["options"]["fine_spacing_mm"] == 0.5
    assert config["spectrum"]["H"]["absolute"] == [-1.0, 0.5, 1.5]
    assert config["labels"] == [1, 2]


@pytest.mark.parametrize(
    ("config", "key"),
    [
        ({"colour": 1}, "colour"),
        ({"normals": "best"}, "normals"),
        ({"weighting": 3}, "weighting"),
        ({"methods": ["triangular", "magic"]}, "methods"),
        ({"methods": ["vertex", "vertex"]}, "methods"),
        ({"percentiles": [50, 5]}, "percentiles"),
        ({"percentiles": [150]}, "percentiles[0]"),
        ({"percentiles": list(range(101)) + [50.5]}, "percentiles"),
        ({"percentiles": [0.5] * 200_001}, "percentiles"),
        ({"labels": [0]}, "labels[0]"),
        ({"labels": [2**31 + 1]}, "labels[0]"),
        ({"labels": [2**31]}, "labels[0]"),  # a mask cannot hold it (read.MAX_LABEL)
        ({"labels": [1, 1]}, "labels"),
        ({"labels": "one"}, "labels[0]"),
        ({"components": "some"}, "components"),
        ({"normal_iterations": -1}, "normal_iterations"),
        ({"normal_iterations": True}, "normal_iterations"),
        ({"normal_iterations": 1e9}, "normal_iterations"),
        ({"normal_iterations": 1.5}, "normal_iterations"),
        ({"surfaces": ["no-such-mode"]}, "surfaces[0].mode"),
        ({"surfaces": [{"mode": "raw", "colour": 1}]}, "surfaces[0].colour"),
        ({"surfaces": [{"mode": "raw", "name": "a b"}]}, "surfaces[0].name"),
        ({"surfaces": ["raw", "raw"]}, "surfaces"),
        ({"surfaces": []}, "surfaces"),
        ({"surfaces": ["raw"] * 17}, "surfaces"),
        (
            {"surfaces": [{"mode": "sdf_gauss", "options": {"sigma": 2}}]},
            "surfaces.sdf_gauss.options.sigma",
        ),
        (
            {"surfaces": [{"mode": "sdf_gauss", "options": {"sigma_mm": "wide"}}]},
            "surfaces.sdf_gauss.options.sigma_mm",
        ),
        (
            {"surfaces": [{"name": "fine", "mode": "sdf_gauss", "options": {"sigma_mm": -1}}]},
            "surfaces.fine.options.sigma_mm",
        ),
        (
            {"surfaces": [{"name": "f", "mode": "sdf", "options": {"interpolation_order": 7}}]},
            "surfaces.f.options.interpolation_order",
        ),
        (
            {"surfaces": [{"name": "f", "mode": "sdf", "options": {"relax_iterations": 2.5}}]},
            "surfaces.f.options.relax_iterations",
        ),
        (
            {"surfaces": [{"name": "f", "mode": "sdf", "options": {"fine_spacing_mm": 0.001}}]},
            "surfaces.f.options.fine_spacing_mm",
        ),
        ({"surfaces": [{"mode": "raw", "options": [1]}]}, "surfaces.raw.options"),
        ({"spectrum": {"H": {"absolute": [1.0, 0.0]}}}, "spectrum.H"),
        (
            {"spectrum": {"H": {"absolute": {"range": [0, 1], "bins": 10**8}}}},
            "spectrum.H.absolute.bins",
        ),
        ({"spectrum": {"torsion": {"absolute": [0.0, 1.0]}}}, "spectrum"),
        ({"spectrum": {"H": {"sideways": [0.0, 1.0]}}}, "spectrum.H"),
        ({"flat_tolerance": -0.5}, "flat_tolerance"),
        ({"alignment_angle_degrees": 120}, "alignment_angle_degrees"),
        ({"alignment_angle_degrees": 0}, "alignment_angle_degrees"),
        ({"directions": "yes"}, "directions"),
    ],
)
def test_bad_values_are_rejected_naming_the_source_and_key(tmp_path, config, key):
    with pytest.raises(ConfigError, match=rf"^<config dict>: .*'{_escaped(key)}'"):
        load_config(config)
    path = _write(tmp_path, json.dumps(config), "bad.json")
    with pytest.raises(ConfigError, match=rf"bad\.json: .*'{_escaped(key)}'"):
        load_config(path)


def _escaped(key: str) -> str:
    return key.replace(".", r"\.").replace("[", r"\[").replace("]", r"\]")


def test_config_and_descriptor_stage_agree():
    # Once accepted at load time and rejected per case: now refused up front, naming the file.
    with pytest.raises(ConfigError, match=r"<config dict>: 'alignment_angle_degrees' must be ≤ 90"):
        load_config({"alignment_angle_degrees": 120})
    with pytest.raises(ConfigError, match="alignment_angle_degrees"):
        curvature_descriptor_names(alignment_angle_degrees=120)
    # One flat-tolerance rule (≥ 0) for both paths.
    assert load_config({"flat_tolerance": 0})["flat_tolerance"] == 0.0
    assert curvature_descriptor_names(flat_tolerance=0) == curvature_descriptor_names()
    for bad in (-1e-9, float("nan")):
        with pytest.raises(ConfigError, match="flat_tolerance"):
            load_config({"flat_tolerance": bad})
        with pytest.raises(ConfigError, match="flat_tolerance"):
            curvature_descriptor_names(flat_tolerance=bad)
    # Empty method and percentile lists: fewer columns, valid on both paths.
    empty = load_config({"methods": [], "percentiles": []})
    assert empty["methods"] == [] and empty["percentiles"] == []
    assert curvature_descriptor_names(methods=[], percentiles=[])
    # The configuration holds the descriptor stage's own options object.
    assert load_config().descriptors == DescriptorOptions()


def test_file_errors_name_the_file(tmp_path):
    missing = tmp_path / "missing.yaml"
    with pytest.raises(ConfigError, match="missing.yaml: cannot read"):
        load_config(missing)
    with pytest.raises(ConfigError, match="broken.yaml: not valid YAML"):
        load_config(_write(tmp_path, "normals: [tip\n", "broken.yaml"))
    with pytest.raises(ConfigError, match="list.yaml: .*mapping"):
        load_config(_write(tmp_path, "- tip\n", "list.yaml"))
    with pytest.raises(ConfigError, match=r"unknown.yaml: no option 'normal' \(did you mean"):
        load_config(_write(tmp_path, "normal: tip\n", "unknown.yaml"))
    with pytest.raises(ConfigError, match="broken.json: not valid JSON"):
        load_config(_write(tmp_path, '{"normals": ', "broken.json"))
    assert load_config(_write(tmp_path, "", "empty.yaml")) == load_config()
    assert load_config(_write(tmp_path, "\ufeffnormals: area\n", "bom.yaml"))["normals"] == "area"


def test_non_utf8_file_is_refused_by_name(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes("normals: tip  # réglé\n".encode("latin-1"))
    with pytest.raises(
        ConfigError, match=r"latin1\.yaml: not UTF-8 text \(byte 0xe9 at offset 17\)"
    ):
        load_config(path)


def test_duplicate_keys_are_refused_with_their_line(tmp_path):
    path = _write(tmp_path, "normals: tip\nmethods: [vertex]\nnormals: area\n")
    with pytest.raises(
        ConfigError, match=r"my\.yaml: duplicate key 'normals' on line 3 \(first on line 1\)"
    ):
        load_config(path)
    nested = _write(tmp_path, "spectrum:\n  H:\n    absolute: [0, 1]\n    absolute: [0, 2]\n")
    with pytest.raises(ConfigError, match="duplicate key 'absolute' on line 4"):
        load_config(nested)
    as_json = _write(tmp_path, '{"normals": "tip", "normals": "area"}', "dup.json")
    with pytest.raises(ConfigError, match="dup.json: duplicate key 'normals'"):
        load_config(as_json)
    merged = _write(tmp_path, "surfaces:\n- &s {mode: sdf_gauss}\n- {<<: *s, name: other}\n")
    assert [s["name"] for s in load_config(merged)["surfaces"]] == ["sdf_gauss", "other"]


def test_deep_or_huge_files_are_refused_without_a_traceback(tmp_path):
    deep = "[" * 5000 + "]" * 5000
    with pytest.raises(ConfigError, match=rf"my\.yaml: nesting deeper than {MAX_NESTING} levels"):
        load_config(_write(tmp_path, f"labels: {deep}\n"))
    block = "".join("  " * i + f"k{i}:\n" for i in range(500))
    with pytest.raises(ConfigError, match="nesting deeper than"):
        load_config(_write(tmp_path, block))
    with pytest.raises(ConfigError, match=r"deep\.json: nesting deeper than"):
        load_config(_write(tmp_path, f'{{"labels": {deep}}}', "deep.json"))
    with pytest.raises(ConfigError, match=r"deep\.json: nesting deeper than"):
        load_config(_write(tmp_path, '{"labels": ' + "[" * 30 + "]" * 30 + "}", "deep.json"))
    # Nine levels of nine aliases expand to 9⁹ items: the message must not print them.
    aliases = "".join(f"  - &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]\n" for i in range(1, 9))
    bomb = "percentiles:\n- - &a0 [1, 2]\n" + aliases
    with pytest.raises(ConfigError, match=r"'percentiles\[0\]' must be a finite number"):
        load_config(_write(tmp_path, bomb))
    big = tmp_path / "big.yaml"
    big.write_bytes(b"# " + b"x" * (5 * 1024 * 1024) + b"\n")
    with pytest.raises(ConfigError, match=r"big\.yaml: larger than 4 MiB"):
        load_config(big)


def test_cli_exits_two_naming_the_file_and_key(tmp_path, capsys):
    from lesioncurv.cli import main

    bad = _write(tmp_path, "surfaces:\n- {name: fine, mode: sdf_gauss, options: {sigma_mm: -1}}\n")
    output = tmp_path / "f.csv"
    code = main(["extract", str(PHANTOM), "-o", str(output), "--config", str(bad), "-q"])
    assert code == 2
    error = capsys.readouterr().err
    assert str(bad) in error and "'surfaces.fine.options.sigma_mm' must be > 0" in error
    assert not output.exists()
    assert main(["config", str(bad)]) == 2
    assert "'surfaces.fine.options.sigma_mm'" in capsys.readouterr().err


def test_cli_config_prints_the_commented_yaml(tmp_path, capsys):
    from lesioncurv.cli import main

    assert main(["config"]) == 0
    text = capsys.readouterr().out
    assert text == config_to_yaml()
    given = _write(tmp_path, "normals: area\n")
    out = tmp_path / "full.yaml"
    assert main(["config", str(given), "-o", str(out)]) == 0
    assert load_config(out) == load_config({"normals": "area"})
