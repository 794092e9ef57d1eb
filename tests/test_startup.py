"""Start-up: extract in this process, the warm-up's configuration, the compile notice, and the
kernel cache of a read-only install (issue 14)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import pandas as pd
import pytest

from lesioncurv import kernel_cache
from lesioncurv.batch import BatchError, Case, run_batch
from lesioncurv.batch import parent as parent_module
from lesioncurv.batch import warmup as warmup_module
from lesioncurv.cli import IN_PROCESS_MAX_MASKS, main
from lesioncurv.config import load_config

DATA = Path(__file__).parent / "data"
IBSI_MASK = DATA / "ibsi" / "mask.nii.gz"
BREAST = DATA / "pyradiomics" / "breast1_label.nrrd"
PACKAGE = Path(kernel_cache.__file__).resolve().parent


def _fast_config(tmp_path: Path) -> Path:
    path = tmp_path / "fast.yaml"
    path.write_text("methods: [triangular, vertex]\n")
    return path


def _no_workers(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(self: object) -> None:
        raise AssertionError("a worker process was started")

    monkeypatch.setattr(parent_module.CaseWorker, "start", refuse)


def _table(path: Path) -> pd.DataFrame:
    from lesioncurv.rows import TIMING_COLUMNS  # differ between runs

    table = pd.read_csv(path)
    return table.drop(columns=[name for name in TIMING_COLUMNS if name in table])


def test_extract_of_a_few_masks_runs_in_this_process_with_the_workers_rows(tmp_path, monkeypatch):
    config = str(_fast_config(tmp_path))
    masks = [str(IBSI_MASK), str(BREAST), str(tmp_path / "missing.nii.gz")]
    isolated = tmp_path / "isolated.csv"
    assert (
        main(["extract", *masks, "-o", str(isolated), "--config", config, "-q", "--jobs", "1"]) == 1
    )
    _no_workers(monkeypatch)
    here = tmp_path / "here.csv"
    assert main(["extract", *masks, "-o", str(here), "--config", config, "-q"]) == 1
    pd.testing.assert_frame_equal(_table(here), _table(isolated))
    assert list(_table(here)["case_id"]) == ["1_mask", "2_breast1_label", "3_missing"]
    assert Path(f"{here}.batch.json").exists()  # the same output machinery: resumable


@pytest.mark.parametrize(
    "option", [["--jobs", "1"], ["--case-timeout", "60"], ["--memory-limit", "4G"]]
)
def test_isolation_options_start_workers(tmp_path, monkeypatch, option):
    _no_workers(monkeypatch)
    output = tmp_path / "f.csv"
    with pytest.raises(AssertionError, match="worker process was started"):
        main(["extract", str(IBSI_MASK), "-o", str(output), "-q", *option])


def test_many_masks_run_in_workers(tmp_path, monkeypatch):
    _no_workers(monkeypatch)
    masks = [str(IBSI_MASK)] * (IN_PROCESS_MAX_MASKS + 1)
    with pytest.raises(AssertionError, match="worker process was started"):
        main(["extract", *masks, "-o", str(tmp_path / "f.csv"), "-q"])


def interrupting_case(mask, *, label=None, config=None, image=None, case_id=None):
    """A case function that is Ctrl-C'd on its second case."""
    if case_id == "second":
        raise KeyboardInterrupt
    return [{"case_id": case_id, "status": "ok", "error": "", "source": mask, "label": 1}]


def test_in_process_ctrl_c_propagates_and_keeps_finished_cases(tmp_path):
    cases = [Case("first", "a.nii"), Case("second", "b.nii")]
    output = tmp_path / "f.csv"
    columns = ["case_id", "status", "error", "source", "image", "label", "component", "elapsed_s"]
    with pytest.raises(KeyboardInterrupt):
        run_batch(cases, output, case_function=interrupting_case, columns=columns, in_process=True)
    assert list(pd.read_csv(output)["case_id"]) == ["first"]


@pytest.mark.parametrize("limit", [{"case_timeout": 5.0}, {"memory_limit": 2**30}])
def test_in_process_refuses_limits(tmp_path, limit):
    with pytest.raises(BatchError, match="in_process"):
        run_batch([Case("a", "a.nii")], tmp_path / "f.csv", in_process=True, **limit)


SLOW = {
    "normal_iterations": 100,
    "surfaces": [
        {
            "name": "fine",
            "mode": "sdf_gauss_detail",
            "options": {"fine_spacing_mm": 0.05, "relax_iterations": 100},
        }
    ],
}


def test_warm_up_uses_the_kernels_of_the_configuration_never_its_costly_options():
    warm = load_config(warmup_module.warm_up_config({**SLOW, "normals": "angle"}))
    default = load_config({"surfaces": [{"name": "fine", "mode": "sdf_gauss_detail"}]})
    assert warm["surfaces"] == default["surfaces"]
    assert (warm["normals"], warm["normal_iterations"]) == ("angle", 1)
    assert (
        load_config(warmup_module.warm_up_config({"normal_iterations": 0}))["normal_iterations"]
        == 0
    )


def test_warm_up_runs_the_cube_with_the_warm_up_configuration(monkeypatch):
    seen = []

    def fake_extract(mask, *, config):
        seen.append((mask.labels.sum(), config))
        return []

    monkeypatch.setattr("lesioncurv.rows.extract", fake_extract)
    assert warmup_module.warm_up(None, SLOW)
    assert seen == [(27, warmup_module.warm_up_config(SLOW))]
    assert warmup_module.warm_up(lambda: None, SLOW) and len(seen) == 1  # other case functions


def test_case_timeout_holds_for_a_slow_configuration_from_the_first_case(tmp_path):
    # The worker's warm-up does not run these options: the first case is the
    # first work with them, and the time limit stops it.
    summary = run_batch(
        [Case("slow", str(BREAST))],
        tmp_path / "f.csv",
        config=SLOW,
        jobs=1,
        case_timeout=3.0,
        progress=False,
    )
    assert (summary.ok, summary.failed) == (0, 1)
    assert pd.read_csv(tmp_path / "f.csv")["error"].iloc[0].startswith("Timeout")


def test_compile_notice_is_said_once_and_only_for_lesioncurv_kernels():
    said = []
    notice = kernel_cache.CompileNotice(lambda: said.append(1))

    class Dispatcher:
        def __init__(self, module):
            self.py_func = type("F", (), {"__module__": module})

    notice._on_compile(Dispatcher("numba.np.arrayobj"))
    assert said == []
    notice._on_compile(Dispatcher("lesioncurv.mesh"))
    notice._on_compile(Dispatcher("lesioncurv.curvature._kernels"))
    assert said == [1] and notice.said


def test_compile_notice_hears_a_real_compile_but_not_a_cache_load(tmp_path):
    code = (
        "import numpy as np\n"
        "from lesioncurv.kernel_cache import CompileNotice\n"
        "from lesioncurv.mesh import face_cross\n"
        "with CompileNotice(lambda: print('compiling')):\n"
        "    face_cross(np.eye(3), np.array([[0, 1, 2]]))\n"
    )
    environment = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    runs = [
        subprocess.run(
            [sys.executable, "-c", code], env=environment, capture_output=True, text=True
        )
        for _ in range(2)
    ]
    assert [run.returncode for run in runs] == [0, 0], runs[0].stderr
    assert [run.stdout for run in runs] == ["compiling\n", ""]


# -- the cache folder -----------------------------------------------------------


def test_cache_directory_rules(tmp_path):
    package = tmp_path / "site-packages" / "lesioncurv"
    home = {"XDG_CACHE_HOME": str(tmp_path / "cache")}
    assert kernel_cache.cache_directory(package, home, writable=lambda path: True) is None
    chosen = {"NUMBA_CACHE_DIR": "/mine", **home}
    assert kernel_cache.cache_directory(package, chosen, writable=lambda path: False) is None
    user = kernel_cache.user_cache_directory(home)
    read_only = kernel_cache.cache_directory(package, home, writable=lambda path: path == user)
    assert read_only == user
    if sys.platform.startswith("linux"):
        assert user == tmp_path / "cache" / "lesioncurv" / "numba"
    nowhere = kernel_cache.cache_directory(package, home, writable=lambda path: False)
    assert nowhere is not None and nowhere.parent == Path(tempfile.gettempdir())


def _drop_privileges() -> None:
    """In the child before exec: drop the capabilities that let root write anywhere."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    for capability in (1, 2, 3):  # CAP_DAC_OVERRIDE, CAP_DAC_READ_SEARCH, CAP_FOWNER
        if libc.prctl(24, capability, 0, 0, 0) != 0:  # PR_CAPBSET_DROP
            raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP) failed")


def _read_only_runner(tmp_path: Path) -> tuple[dict[str, str], Callable[[], None] | None]:
    """Return (environment, preexec_fn) that run Python on a read-only copy of lesioncurv,
    with a fresh home folder (root runs it without the privilege to write anywhere)."""
    copy = tmp_path / "read-only"
    shutil.copytree(PACKAGE, copy / "lesioncurv", ignore=shutil.ignore_patterns("__pycache__"))
    for folder, _, files in os.walk(copy):
        for name in files:
            os.chmod(os.path.join(folder, name), 0o444)
        os.chmod(folder, 0o555)
    home = tmp_path / "home"
    home.mkdir()
    environment = {
        name: value
        for name, value in os.environ.items()
        if name not in {"NUMBA_CACHE_DIR", "XDG_CACHE_HOME"}
    }
    environment.update(HOME=str(home), PYTHONPATH=str(copy))
    preexec = _drop_privileges if os.geteuid() == 0 else None
    probe = subprocess.run(
        [sys.executable, "-c", f"open({str(copy / 'probe')!r}, 'w')"],
        cwd=tmp_path,  # not the checkout: ``python -c`` puts the working folder first on sys.path
        env=environment,
        preexec_fn=preexec,
        capture_output=True,
    )
    if probe.returncode == 0:
        pytest.skip("cannot make a folder read-only here (privileges could not be dropped)")
    return environment, preexec


def test_read_only_install_caches_in_a_user_folder_and_compiles_once(tmp_path):
    environment, preexec = _read_only_runner(tmp_path)
    code = (
        "import numpy as np, lesioncurv, os\n"
        "from lesioncurv import mesh\n"
        "mesh.face_cross(np.eye(3), np.array([[0, 1, 2]]))\n"
        "hits = mesh._face_cross_kernel.stats.cache_hits.values()\n"
        "print(os.environ['NUMBA_CACHE_DIR'], sum(hits))\n"
    )
    runs = [
        subprocess.run(
            [sys.executable, "-c", code],
            cwd=tmp_path,
            env=environment,
            preexec_fn=preexec,
            capture_output=True,
            text=True,
        )
        for _ in range(2)
    ]
    assert [run.returncode for run in runs] == [0, 0], runs[0].stderr
    folder = Path(environment["HOME"]) / ".cache" / "lesioncurv" / "numba"
    if sys.platform.startswith("linux"):
        assert runs[0].stdout.split() == [str(folder), "0"]  # compiled, into the user folder
        assert runs[1].stdout.split() == [str(folder), "1"]  # loaded: compiled once
    assert "is read-only; compiled kernels are cached in" in runs[0].stderr  # one line, once
    assert len(runs[0].stderr.strip().splitlines()) == 1
    assert "read-only" not in runs[1].stderr
    assert any(folder.rglob("*.nbi"))
    for folder_name, _, _ in os.walk(tmp_path / "read-only"):
        os.chmod(folder_name, 0o755)  # so that pytest can remove it


@pytest.mark.slow
def test_warmup_command_compiles_into_the_cache_and_says_where(tmp_path):
    environment = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    environment.pop("PYTHONPATH", None)
    command = [sys.executable, "-m", "lesioncurv", "warmup"]
    first = subprocess.run(command, env=environment, capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    assert kernel_cache.COMPILE_NOTICE in first.stderr
    assert f"cache: {tmp_path / 'cache'}" in first.stderr
    # every cached kernel costs compile time on an empty cache and a load on every start:
    # the default configuration compiles 20 (and 3 helpers they call), issue 14
    compiled = sorted(path.name for path in (tmp_path / "cache").rglob("*.nbi"))
    assert 0 < len(compiled) <= 23, compiled
    second = subprocess.run(command, env=environment, capture_output=True, text=True)
    assert second.returncode == 0 and kernel_cache.COMPILE_NOTICE not in second.stderr


def test_version_literal_matches_pyproject_and_the_installed_metadata():
    import importlib.metadata
    import re

    from lesioncurv import __version__

    pyproject = (Path(__file__).resolve().parents[1] / "pyproject.toml").read_text()
    found = re.search(r'^version = "([^"]+)"$', pyproject, re.MULTILINE)
    assert found is not None and found[1] == __version__
    assert __version__ == importlib.metadata.version("lesioncurv")


#: What the extract of a NIfTI mask never uses, each imported inside the function that
#: needs it (issue 14): the other readers, the report, the mesh export, the cluster back
#: end, the batch machinery and the command line. Every heavy module the default row
#: does import (numba, scipy's sparse, csgraph, ndimage, interpolate and spatial,
#: scikit-image's marching cubes, nibabel) is used by it; pydicom, when installed, is
#: imported by nibabel.nifti1 itself (docs/architecture.md, start-up).
NOT_ON_THE_NIFTI_EXTRACT_PATH = (
    "SimpleITK",
    "matplotlib",
    "trimesh",
    "meshio",
    "dask",
    "distributed",
    "pandas",
    "scipy.stats",
    "lesioncurv.batch",
    "lesioncurv.cli",
    "lesioncurv.datasets",
    "lesioncurv.export",
    "lesioncurv.report",
)


def test_extract_of_a_nifti_mask_imports_none_of_the_modules_it_does_not_use():
    sphere = Path(__file__).resolve().parents[1] / "phantoms" / "data" / "sphere_r10_aniso.nii.gz"
    code = (
        "import sys, lesioncurv\n"
        f"rows = lesioncurv.extract({str(sphere)!r})\n"
        "print(len(rows), rows[0]['status'], 'nibabel' in sys.modules)\n"
        f"print(sorted(m for m in {NOT_ON_THE_NIFTI_EXTRACT_PATH!r} if m in sys.modules))\n"
    )
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout.splitlines() == ["1 ok True", "[]"]


def test_import_lesioncurv_imports_no_stage_and_no_numba():
    heavy = "{'numba', 'numpy', 'importlib.metadata'}"
    code = f"import sys, lesioncurv; print(sorted(m for m in sys.modules if m in {heavy}))"
    completed = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert completed.returncode == 0, completed.stderr
    assert completed.stdout.strip() == "[]"
