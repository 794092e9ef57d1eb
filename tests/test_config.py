"""Configuration: defaults, files, and rejection of unknown keys and bad values."""

from __future__ import annotations

import json

import pytest

from lesioncurv.config import DEFAULT_CONFIG, config_to_yaml, load_config
from lesioncurv.errors import ConfigError


def test_defaults_are_complete_and_valid():
    config = load_config()
    assert set(config) == set(DEFAULT_CONFIG)
    mode = "sdf_gauss_detail"  # chosen by the accuracy benchmark and the classification study
    assert config["surfaces"] == [{"name": mode, "mode": mode, "options": {}}]
    assert config["normals"] == "tip" and config["weighting"] == "area"


def test_yaml_round_trip(tmp_path):
    config = load_config({"methods": ["triangular"], "percentiles": [10, 50, 90]})
    path = tmp_path / "c.yaml"
    path.write_text(config_to_yaml(config))
    assert load_config(path) == config


def test_json_file(tmp_path):
    path = tmp_path / "c.json"
    path.write_text(json.dumps({"normals": "area", "labels": 2}))
    config = load_config(path)
    assert config["normals"] == "area" and config["labels"] == [2]


def test_spectrum_range_form_gives_linspace_edges():
    config = load_config({"spectrum": {"H": {"absolute": {"range": [-1, 1], "bins": 4}}}})
    assert config["spectrum"] == {"H": {"absolute": [-1.0, -0.5, 0.0, 0.5, 1.0]}}


@pytest.mark.parametrize(
    ("config", "names"),
    [
        ({"colour": 1}, "colour"),
        ({"normals": "best"}, "normals"),
        ({"weighting": 3}, "weighting"),
        ({"methods": ["triangular", "magic"]}, "methods"),
        ({"methods": ["vertex", "vertex"]}, "methods"),
        ({"percentiles": [50, 5]}, "percentiles"),
        ({"percentiles": [150]}, "percentiles"),
        ({"labels": [0]}, "labels"),
        ({"labels": "one"}, "labels"),
        ({"components": "some"}, "components"),
        ({"normal_iterations": -1}, "normal_iterations"),
        ({"normal_iterations": True}, "normal_iterations"),
        ({"surfaces": ["no-such-mode"]}, "surfaces.mode"),
        ({"surfaces": [{"mode": "raw", "colour": 1}]}, "surfaces"),
        ({"surfaces": ["raw", "raw"]}, "surfaces"),
        ({"surfaces": [{"mode": "sdf_gauss", "options": {"sigma": 2}}]}, "sigma"),
        ({"surfaces": [{"mode": "sdf_gauss", "options": {"sigma_mm": "wide"}}]}, "sigma_mm"),
        ({"spectrum": {"H": {"absolute": [1.0, 0.0]}}}, "spectrum.H"),
        ({"spectrum": {"torsion": {"absolute": [0.0, 1.0]}}}, "spectrum.torsion"),
        ({"spectrum": {"H": {"sideways": [0.0, 1.0]}}}, "spectrum.H"),
        ({"flat_tolerance": 0}, "flat_tolerance"),
        ({"directions": "yes"}, "directions"),
    ],
)
def test_bad_values_are_rejected_by_name(config, names):
    with pytest.raises(ConfigError, match=names.replace(".", r"\.")):
        load_config(config)


def test_file_errors_name_the_file(tmp_path):
    missing = tmp_path / "missing.yaml"
    with pytest.raises(ConfigError, match="missing.yaml"):
        load_config(missing)
    broken = tmp_path / "broken.yaml"
    broken.write_text("normals: [tip\n")
    with pytest.raises(ConfigError, match="broken.yaml"):
        load_config(broken)
    listing = tmp_path / "list.yaml"
    listing.write_text("- tip\n")
    with pytest.raises(ConfigError, match="list.yaml.*mapping"):
        load_config(listing)
    unknown = tmp_path / "unknown.yaml"
    unknown.write_text("normal: tip\n")
    with pytest.raises(ConfigError, match=r"unknown.yaml.*\['normal'\]"):
        load_config(unknown)
