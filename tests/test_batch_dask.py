"""Cluster mode: the same work on a real dask.distributed LocalCluster (worker processes)."""

from __future__ import annotations

import sys

import pytest
from test_batch_support import FAKE_COLUMNS, fake_extract, make_cases, read_rows

from lesioncurv.batch import BatchError, read_cases_csv, run_batch
from lesioncurv.batch.dask_backend import case_worker_count

distributed = pytest.importorskip("distributed")

NAMES = ["a_lesions=2.nii", "b_bad.nii", "c_exit.nii", "d_bug.nii", "e_hang.nii"]
NAMES += [f"f{n}_lesions={n % 3 + 1}.nii" for n in range(6)]


@pytest.fixture(scope="module")
def cluster():
    with distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        scheduler_port=0,
        dashboard_address=None,
    ) as local_cluster:
        yield local_cluster


def test_dask_output_equals_serial_with_isolated_failures(cluster, tmp_path):
    assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")  # loopback only
    cases = read_cases_csv(make_cases(tmp_path, NAMES))
    options = {"case_function": fake_extract, "columns": FAKE_COLUMNS, "progress": False}
    options["case_timeout"] = 1.0
    serial = run_batch(cases, tmp_path / "serial.csv", jobs=1, **options)
    on_dask = run_batch(
        cases, tmp_path / "dask.csv", scheduler=cluster.scheduler_address, **options
    )
    assert (on_dask.ok, on_dask.failed) == (serial.ok, serial.failed) == (7, 4)
    assert read_rows(tmp_path / "dask.csv") == read_rows(tmp_path / "serial.csv")
    errors = [row["error"] for row in read_rows(tmp_path / "dask.csv") if row["error"]]
    assert any(e.startswith("WorkerCrashed: worker process died") for e in errors)
    assert any(e.startswith("Timeout: ") for e in errors)
    # the crash cost a child process, not a Dask worker; the batch's children are closed
    assert len(cluster.scheduler_info["workers"]) == 2
    with distributed.Client(cluster.scheduler_address) as client:
        counts = client.run(case_worker_count)
    assert sorted(counts.values()) == [0, 0]


def test_dask_resume_skips_finished_cases(cluster, tmp_path):
    cases = read_cases_csv(make_cases(tmp_path, NAMES[:1] + NAMES[5:]))
    options = {"case_function": fake_extract, "columns": FAKE_COLUMNS, "progress": False}
    run_batch(cases[:3], tmp_path / "out.csv", jobs=1, **options)
    summary = run_batch(cases, tmp_path / "out.csv", scheduler=cluster.scheduler_address, **options)
    assert (summary.ok, summary.failed, summary.skipped) == (len(cases) - 3, 0, 3)
    run_batch(cases, tmp_path / "serial.csv", jobs=1, **options)
    assert read_rows(tmp_path / "out.csv") == read_rows(tmp_path / "serial.csv")


def test_missing_distributed_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    cases = read_cases_csv(make_cases(tmp_path, ["a.nii"]))
    with pytest.raises(BatchError, match=r"lesioncurv\[cluster\]"):
        run_batch(
            cases,
            tmp_path / "o.csv",
            scheduler="tcp://127.0.0.1:1",
            case_function=fake_extract,
            columns=FAKE_COLUMNS,
            progress=False,
        )


def test_real_masks_on_dask_equal_serial(cluster, tmp_path):
    pytest.importorskip("lesioncurv.rows")
    from test_batch_extract import write_cases

    cases = read_cases_csv(write_cases(tmp_path))
    serial = run_batch(cases, tmp_path / "serial.csv", jobs=1, progress=False)
    on_dask = run_batch(
        cases, tmp_path / "dask.csv", scheduler=cluster.scheduler_address, progress=False
    )
    assert (on_dask.ok, on_dask.failed) == (serial.ok, serial.failed) == (2, 3)
    assert read_rows(tmp_path / "dask.csv") == read_rows(tmp_path / "serial.csv")
