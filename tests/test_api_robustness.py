"""Bad arguments to the public functions: lesioncurv's own errors, with messages that say what.

A label is an integer (Python's or numpy's, alone or in a list, each once);
a bad option value is a ConfigError naming the option, the value and the
choices; the ``mesh`` command says which components exist.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import SimpleITK as sitk

import lesioncurv
from lesioncurv import ConfigError, LabelError, describe_lesions, extract, surface_from_mask
from lesioncurv.cli import main

RAW = {"surfaces": ["raw"], "descriptor_set": "compact", "spicule_surface": "raw"}


def _two_labels() -> lesioncurv.Mask:
    """Label 1: one cube; label 2: two cubes apart (two components)."""
    labels = np.zeros((16, 16, 16), np.uint8)
    labels[2:6, 2:6, 2:6] = 1
    labels[9:13, 2:6, 2:6] = 2
    labels[9:13, 9:13, 9:13] = 2
    return lesioncurv.read_mask(labels, spacing=(1.0, 1.0, 1.0))


@pytest.fixture(scope="module")
def mask() -> lesioncurv.Mask:
    return _two_labels()


@pytest.mark.parametrize(
    "label", [np.int64(2), np.uint8(2), np.int32(2), np.array(2), [np.int16(2)], np.array([2])]
)
def test_numpy_integer_labels_are_labels(mask, label):
    rows = extract(mask, label=label, config=RAW)
    assert [row["label"] for row in rows] == [2]
    assert [result.label for result in describe_lesions(mask, label=label, config=RAW)] == [2]
    assert [
        surface.label for surface in surface_from_mask(mask, label=np.int64(2), mode="raw")
    ] == [2]


def test_labels_from_np_unique_loop(mask):
    # the usual loop over a mask's labels
    labels = np.unique(mask.labels)[1:]
    rows = [row for value in labels for row in extract(mask, label=value, config=RAW)]
    assert [row["label"] for row in rows] == [1, 2]
    assert [row["label"] for row in extract(mask, label=labels, config=RAW)] == [1, 2]


@pytest.mark.parametrize(
    ("label", "shown"),
    [
        (1.0, "1.0"),
        (np.float64(1.0), "np.float64(1.0)"),
        (True, "True"),
        (np.True_, "np.True_"),
        ("1", "'1'"),
        ([1.0], "1.0"),
        ([1, True], "True"),
        (np.array([1.0, 2.0]), "np.float64(1.0)"),
        ({1}, "{1}"),
    ],
)
def test_non_integer_labels_are_refused_everywhere(mask, label, shown):
    expected = f"<numpy array>: label must be an integer, got {shown}"
    with pytest.raises(LabelError, match=f"^{re.escape(expected)}$"):
        extract(mask, label=label, config=RAW)
    with pytest.raises(LabelError, match="label must be an integer"):
        describe_lesions(mask, label=label, config=RAW)
    if not isinstance(label, list | np.ndarray | set):
        with pytest.raises(LabelError, match=re.escape(expected)):
            surface_from_mask(mask, label=label, mode="raw")


def test_surface_from_mask_takes_one_label(mask):
    with pytest.raises(LabelError, match=r"label must be an integer, got \[1, 2\]"):
        surface_from_mask(mask, label=[1, 2], mode="raw")


def test_a_label_listed_twice_is_refused(mask):
    with pytest.raises(LabelError, match="label lists 1 more than once"):
        extract(mask, label=[1, 1], config=RAW)
    with pytest.raises(LabelError, match="label lists 1, 2 more than once"):
        describe_lesions(mask, label=np.array([2, 1, 2, 1]), config=RAW)
    with pytest.raises(LabelError, match="empty list"):
        extract(mask, label=[], config=RAW)


@pytest.mark.parametrize(
    ("keyword", "value", "message"),
    [
        ("connectivity", 5, "'connectivity' must be one of 1, 2, 3; got 5"),
        ("connectivity", True, "'connectivity' must be one of 1, 2, 3; got True"),
        ("components", "bogus", "'components' must be one of merge, split; got 'bogus'"),
        ("mode", "bogus", "'mode' must be one of raw, sdf, .*; got 'bogus', an unknown surface"),
        (
            "mode",
            "sdf_gaus",
            "'mode' .* got 'sdf_gaus', an unknown surface mode \\(did you mean 'sdf_gauss'",
        ),
        ("mode", ["raw"], "'mode' must be one of raw, .*; got \\['raw'\\]"),
        ("min_edge_fraction", -0.1, "'min_edge_fraction' must be ≥ 0; got -0.1"),
        ("min_edge_fraction", "x", "'min_edge_fraction' must be a finite number; got 'x'"),
        ("validate", "yes", "'validate' must be true or false; got 'yes'"),
    ],
)
def test_surface_from_mask_bad_options_are_config_errors(mask, keyword, value, message):
    with pytest.raises(ConfigError, match=f"^surface_from_mask\\(\\): {message}"):
        surface_from_mask(mask, **{"mode": "raw", keyword: value})


def test_surface_from_mask_integral_connectivity_still_works(mask):
    surfaces = surface_from_mask(mask, label=1, mode="raw", connectivity=np.int64(1))
    assert surfaces[0].info["connectivity"] == 6


@pytest.mark.parametrize("config", [5, [("surfaces", "raw")], b"config.yaml", 1.5])
def test_config_of_another_type_is_a_config_error(mask, config):
    pattern = "'config' must be a mapping, the path of a YAML or JSON file"
    with pytest.raises(ConfigError, match=pattern):
        extract(mask, config=config)
    with pytest.raises(ConfigError, match=pattern):
        lesioncurv.row_columns(config)
    with pytest.raises(ConfigError, match=pattern):
        lesioncurv.load_config(config)


def test_curvatures_bad_methods_are_config_errors():
    vertices = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    with pytest.raises(
        ConfigError, match="'methods' must name methods among triangular, .*'bogus'"
    ):
        lesioncurv.curvatures(vertices, faces, methods=["triangular", "bogus"])
    with pytest.raises(ConfigError, match="got 'bogus', 5"):
        lesioncurv.curvatures(vertices, faces, methods=[5, "bogus"])
    with pytest.raises(ConfigError, match="'methods' must be a list of method names"):
        lesioncurv.curvatures(vertices, faces, methods=5)  # type: ignore[arg-type]


def test_mesh_names_the_components_a_label_has(tmp_path, capsys):
    path = tmp_path / "two_labels.nii.gz"
    image = sitk.GetImageFromArray(np.ascontiguousarray(_two_labels().labels.transpose(2, 1, 0)))
    sitk.WriteImage(image, str(path))
    output = str(tmp_path / "m.vtk")
    assert main(["mesh", str(path), "--mode", "raw", "--component", "3", "-o", output]) == 1
    error = capsys.readouterr().err
    assert (
        "label 1 has 1 component and label 2 has 2 components; --component 3 does not exist"
        in error
    )
    assert "found none" not in error
    arguments = ["mesh", str(path), "--mode", "raw", "--label", "1", "--component", "2"]
    assert main([*arguments, "-o", output]) == 1
    assert "label 1 has 1 component; --component 2 does not exist" in capsys.readouterr().err
    arguments = ["mesh", str(path), "--mode", "raw", "--label", "2", "--component", "2"]
    assert main([*arguments, "-o", output]) == 0
