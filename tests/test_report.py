"""Reports (issue 5): lesion and cohort pictures are real pictures, HTML embeds them, CLI codes."""

from __future__ import annotations

import base64
import csv
import re
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from test_rows import count_pipeline_calls

from lesioncurv.cli import main
from lesioncurv.config import load_config
from lesioncurv.errors import ConfigError
from lesioncurv.report import write_report
from lesioncurv.report.lesion import lesion_figure, lesion_report_data
from lesioncurv.report.render import cluster_decimate
from lesioncurv.rows import TIMING_COLUMNS, extract
from phantoms import meshes

DATA = Path(__file__).parent / "data"
BREAST = DATA / "pyradiomics" / "breast1_label.nrrd"
IBSI_MASK = DATA / "ibsi" / "mask.nii.gz"
PHANTOM = Path(__file__).parent.parent / "phantoms" / "data" / "spiculated_aniso.nii.gz"
SURFACE = load_config()["surfaces"][0]["name"]  # descriptor column prefix of the default


def _assert_real_picture(path: Path, *, min_height: int, min_width: int) -> np.ndarray:
    """Read a PNG back and check it is a picture, not a blank or one-colour canvas."""
    image = matplotlib.image.imread(path)
    assert image.ndim == 3 and image.shape[2] in (3, 4)
    height, width = image.shape[:2]
    assert height >= min_height and width >= min_width, image.shape
    rgb = np.rint(image[..., :3] * 255).astype(np.int64)
    assert rgb.std() > 10  # not uniform
    packed = (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]
    assert np.unique(packed).size > 200  # shaded surfaces and several colour maps
    # a good share of the canvas is not white background
    assert (packed != 0xFFFFFF).mean() > 0.1
    return image


@pytest.fixture(scope="module")
def lesion_png(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_report(BREAST, tmp_path_factory.mktemp("lesion") / "report.png")


def test_lesion_png_is_a_real_picture(lesion_png: Path) -> None:
    image = _assert_real_picture(lesion_png, min_height=1000, min_width=1200)
    rgb = image[..., :3]
    # the diverging map shows both signs: clearly red and clearly blue pixels exist
    red = (rgb[..., 0] > 0.6) & (rgb[..., 2] < 0.4)
    blue = (rgb[..., 2] > 0.6) & (rgb[..., 0] < 0.4)
    assert red.sum() > 500 and blue.sum() > 50


def test_lesion_report_of_a_spiculated_phantom(tmp_path: Path) -> None:
    output = write_report(PHANTOM, tmp_path / "sub" / "phantom.png", label=1)
    assert output == tmp_path / "sub" / "phantom.png"
    _assert_real_picture(output, min_height=1000, min_width=1200)


def test_lesion_html_embeds_the_png_and_the_values(tmp_path: Path) -> None:
    output = write_report(BREAST, tmp_path / "report.html")
    page = output.read_text(encoding="utf-8")
    assert "<img" in page
    match = re.search(r'src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)
    assert match is not None
    png = base64.b64decode(match.group(1))
    assert png.startswith(b"\x89PNG\r\n\x1a\n")
    (tmp_path / "embedded.png").write_bytes(png)
    _assert_real_picture(tmp_path / "embedded.png", min_height=1000, min_width=1200)
    assert "shape_sphericity" in page and f"{SURFACE}_triangular_H_norm_p95" in page
    # what made it, outside the picture: versions, digests, the configuration itself
    provenance = page[page.index("<h2>Provenance</h2>") :]
    assert "<td>lesioncurv</td>" in provenance and "<td>numpy</td>" in provenance
    assert re.search(r"<td>configuration sha256</td><td>[0-9a-f]{64}</td>", provenance)
    assert re.search(r"<td>mask sha256</td><td>[0-9a-f]{64}</td>", provenance)
    assert "<h2>Configuration (lesioncurv config)</h2>\n<pre># lesioncurv" in page
    headers = re.findall(r"<thead><tr>(.*?)</tr></thead>", page)
    assert headers and all("<th></th>" not in header for header in headers)


def test_several_lesions_draw_the_largest_and_list_all(tmp_path: Path) -> None:
    two = PHANTOM.parent / "two_lesions.nii.gz"
    page = write_report(two, tmp_path / "two.html").read_text(encoding="utf-8")
    listing = page[page.index("Lesions in the mask") :]
    rows = re.findall(r"<tr><td>(\d+)</td><td>\d+</td><td>([0-9.e+]+)</td>.*?</tr>", listing)
    assert len(rows) == 2
    volumes = {label: float(volume) for label, volume in rows}
    largest = max(volumes, key=volumes.__getitem__)
    assert re.search(rf"<tr><td>{largest}</td>.*?<td>drawn</td></tr>", listing)
    assert f"label {largest}" in page


def test_lesion_report_shows_the_rows_own_surface_and_fields(monkeypatch) -> None:
    calls = count_pipeline_calls(monkeypatch)
    data = lesion_report_data(PHANTOM.parent / "two_lesions.nii.gz")
    # raw, the default mode and the compact group's spicule surface (sdf) meshed once
    # each; one field set per lesion and surface: nothing redone
    assert calls == {"surface_from_mask": 3, "curvatures": 2 * 2}
    rows = extract(PHANTOM.parent / "two_lesions.nii.gz")
    drop = set(TIMING_COLUMNS)
    assert [{k: v for k, v in r.items() if k not in drop} for r in data.rows] == [
        {k: v for k, v in r.items() if k not in drop} for r in rows
    ]
    assert data.row["label"] in (1, 2) and data.row[f"{SURFACE}_n_faces"] == len(data.surface.faces)
    assert len(data.fields["H_triangular"]) == len(data.surface.vertices)


def test_lesion_figure_of_a_config_without_laplace_beltrami() -> None:
    config = {"methods": ["triangular", "vertex"], "directions": False}
    figure = lesion_figure(lesion_report_data(IBSI_MASK, config=config), config=config)
    titles = [ax.get_title() for ax in figure.axes]
    assert any("Laplace-Beltrami" in t and "not in the configured methods" in t for t in titles)


def test_cli_report_mask_exit_zero(tmp_path: Path) -> None:
    output = tmp_path / "cli.png"
    assert main(["report", str(BREAST), "-o", str(output)]) == 0
    assert output.stat().st_size > 10_000


def test_cli_report_unknown_suffix_is_a_usage_error(tmp_path: Path) -> None:
    assert main(["report", str(BREAST), "-o", str(tmp_path / "report.jpeg2000")]) == 2


def test_cli_report_absent_label_fails(tmp_path: Path) -> None:
    assert main(["report", str(BREAST), "--label", "7", "-o", str(tmp_path / "x.png")]) == 1


@pytest.fixture(scope="module")
def features_csv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small features CSV made by ``lesioncurv extract``, with a ``class`` column added."""
    folder = tmp_path_factory.mktemp("cohort")
    config = folder / "fast.yaml"
    config.write_text("methods: [triangular, laplace_beltrami, vertex]\ndirections: false\n")
    extracted = folder / "extracted.csv"
    code = main(
        ["extract", str(IBSI_MASK), str(BREAST), str(PHANTOM), "-o", str(extracted)]
        + ["--config", str(config), "-q", "--jobs", "1"]
    )
    assert code == 0
    with extracted.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    header = list(rows[0])
    classes = ["benign", "malignant", "malignant"]
    labelled = folder / "features.csv"
    with labelled.open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=[*header, "class"])
        writer.writeheader()
        for row, name in zip(rows, classes, strict=True):
            writer.writerow({**row, "class": name})
    return labelled


def test_cohort_png_is_a_real_picture(features_csv: Path, tmp_path: Path) -> None:
    output = write_report(features_csv, tmp_path / "cohort.png")
    _assert_real_picture(output, min_height=700, min_width=1000)


def test_cli_cohort_columns_and_html(features_csv: Path, tmp_path: Path) -> None:
    output = tmp_path / "cohort.html"
    columns = ["shape_sphericity", f"{SURFACE}_triangular_H_norm_p95"]
    assert main(["report", str(features_csv), "-o", str(output), "--columns", *columns]) == 0
    page = output.read_text(encoding="utf-8")
    assert "<img" in page and "malignant" in page and columns[1] in page


def test_cohort_title_fits_one_panel_and_names_the_rows_provenance(
    features_csv: Path, tmp_path: Path
) -> None:
    from lesioncurv.report.cohort import cohort_figure, read_cohort

    long_name = tmp_path / ("a_long_study_name_" * 4 + "features.csv")
    long_name.write_bytes(features_csv.read_bytes())
    figure = cohort_figure(read_cohort(long_name, columns=["shape_sphericity"]))
    title = figure._suptitle.get_text()
    assert long_name.name in title.splitlines()[1]  # on one line, not cut
    assert max(len(line) for line in title.splitlines()) <= figure.get_figwidth() * 10
    page = write_report(long_name, tmp_path / "c.html", columns=["shape_sphericity"])
    text = page.read_text(encoding="utf-8")
    assert "<td>rows made by lesioncurv</td><td>0." in text
    assert re.search(r"<td>configuration sha256 of the rows</td><td>[0-9a-f]{64}</td>", text)


def test_unwritable_report_is_an_output_error(features_csv: Path, tmp_path: Path) -> None:
    from lesioncurv.errors import OutputError

    (tmp_path / "taken").write_text("a file where a folder should be")
    with pytest.raises(OutputError, match=r"taken/x\.png: cannot write the report"):
        write_report(features_csv, tmp_path / "taken" / "x.png", columns=["shape_sphericity"])
    (tmp_path / "folder.png").mkdir()
    with pytest.raises(OutputError, match=r"folder\.png: cannot write the report"):
        write_report(features_csv, tmp_path / "folder.png", columns=["shape_sphericity"])


def test_3d_axes_have_three_ticks_inside_the_box() -> None:
    from matplotlib.figure import Figure

    from lesioncurv.report.render import draw_mesh

    vertices = np.array([[0, 0, 0], [10, 0, 0], [0, 7, 0], [0, 0, 3.0]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    ax = Figure().add_subplot(projection="3d")
    from matplotlib import colormaps
    from matplotlib.colors import Normalize

    draw_mesh(
        ax,
        vertices,
        faces,
        np.zeros(4),
        cmap=colormaps["RdBu_r"],
        norm=Normalize(-1, 1),
        elevation=25.0,
        azimuth=-60.0,
    )
    for axis, limits in (
        (ax.xaxis, ax.get_xlim()),
        (ax.yaxis, ax.get_ylim()),
        (ax.zaxis, ax.get_zlim()),
    ):
        ticks = axis.get_ticklocs()
        assert len(ticks) == 3
        assert limits[0] < ticks[0] and ticks[-1] < limits[1]  # none at a corner


def test_cohort_unknown_column_is_a_config_error(features_csv: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not_a_column"):
        write_report(features_csv, tmp_path / "x.png", columns=["not_a_column"])
    assert (
        main(["report", str(features_csv), "-o", str(tmp_path / "x.png"), "--columns", "nope"]) == 2
    )


def test_cluster_decimation_meets_the_budget_and_keeps_orientation() -> None:
    v, f = meshes.icosphere(5, radius=10.0)  # 20 480 faces
    values = v[:, 2].copy()
    small_v, small_f, small_values = cluster_decimate(v, f, values, max_faces=3000)
    assert 500 < len(small_f) <= 3000
    tri = small_v[small_f]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    outward = np.einsum("ij,ij->i", normals, tri.mean(axis=1)) > 0
    assert outward.mean() > 0.97
    # merged values stay within the range of the originals
    assert small_values.min() >= values.min() and small_values.max() <= values.max()
    same = cluster_decimate(v, f, values, max_faces=len(f))
    assert same[1] is f
