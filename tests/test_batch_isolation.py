"""Fault isolation, worker counts, progress, log and summary of run_batch (local workers)."""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import pytest
from test_batch_support import FAKE_COLUMNS, fake_extract, make_cases, read_rows

from lesioncurv.batch import (
    BatchError,
    BatchSummary,
    Case,
    default_jobs,
    read_cases_csv,
    run_batch,
)
from lesioncurv.batch import parent as parent_module
from lesioncurv.batch.errors import CaseRaised
from lesioncurv.batch.protocol import CaseDone, CaseFailed


def children_of_this_process() -> set[int]:
    """Return the pids of this process's live children (Linux)."""
    pids: set[int] = set()
    for task in Path(f"/proc/{os.getpid()}/task").iterdir():
        pids.update(int(p) for p in (task / "children").read_text().split())
    return pids


def batch(cases, output, **options):
    options.setdefault("progress", False)
    return run_batch(cases, output, case_function=fake_extract, columns=FAKE_COLUMNS, **options)


def test_each_failure_becomes_an_error_row_and_the_rest_finish(tmp_path):
    names = [
        "01_lesions=2.nii",
        "02_bad.nii",
        "03_bug.nii",
        "04_exit.nii",
        "05_segv.nii",
        "06_hang.nii",
        "07_hog.nii",
        "08_lesions=3.nii",
        "09.nii",
    ]
    cases = read_cases_csv(make_cases(tmp_path, names))
    output, log = tmp_path / "features.csv", tmp_path / "batch.log"
    before = children_of_this_process()
    # 3 s, not 1: the memory watch must catch the hog before the clock does, also on a busy machine.
    summary = batch(cases, output, jobs=2, case_timeout=3.0, memory_limit=400 * 2**20, log_file=log)
    assert (summary.ok, summary.failed, summary.skipped) == (3, 6, 0)
    assert not summary.all_ok
    rows = read_rows(output)
    assert [row["case_id"] for row in rows] == [
        "1_01_lesions=2",
        "1_01_lesions=2",
        *[f"{n}_{name[:-4]}" for n, name in enumerate(names[1:7], start=2)],
        *["8_08_lesions=3"] * 3,
        "9_09",
    ]
    errors = {
        row["case_id"].split("_")[1]: row["error"] for row in rows if row["status"] == "error"
    }
    assert errors["02"].startswith("LabelError: ") and "is absent" in errors["02"]
    assert errors["03"] == "RuntimeError: an unexpected bug"
    assert errors["04"] == "WorkerCrashed: worker process died while running the case (exit code 7)"
    assert errors["05"] == (
        "WorkerCrashed: worker process died while running the case (killed by SIGSEGV)"
    )
    assert errors["06"].startswith("Timeout: case exceeded the time limit of 3 s")
    assert errors["07"].startswith("MemoryLimit: case exceeded the memory limit of 400 MiB")
    assert all(
        row["status"] == "ok" for row in rows if row["case_id"].startswith(("1_", "8_", "9_"))
    )
    text = log.read_text()
    assert "Traceback" in text and "an unexpected bug" in text  # bugs keep their traceback
    assert "summary: 3 ok, 6 failed" in text
    assert children_of_this_process() <= before  # no worker process is left behind


def test_memory_limit_without_proc_uses_rlimit(tmp_path, monkeypatch):
    monkeypatch.setattr(parent_module, "_can_watch_memory", lambda: False)
    cases = read_cases_csv(make_cases(tmp_path, ["a_hog.nii", "b.nii"]))
    summary = batch(cases, tmp_path / "out.csv", jobs=1, memory_limit=2 * 2**30)
    rows = read_rows(tmp_path / "out.csv")
    assert (summary.ok, summary.failed) == (1, 1)
    assert rows[0]["error"].startswith("MemoryLimit: the case ran out of memory (MemoryError")
    assert rows[1]["status"] == "ok"  # the next case runs in a fresh worker


def test_output_with_two_workers_equals_one_worker(tmp_path):
    names = ["a_slow3_lesions=2.nii", "b_lesions=3.nii", "c_bad.nii", "d.nii", "e_exit.nii"]
    names += [f"f{n}_lesions={n % 4 + 1}.nii" for n in range(5)]
    cases = read_cases_csv(make_cases(tmp_path, names))
    log = tmp_path / "two.log"
    serial = batch(cases, tmp_path / "one.csv", jobs=1)
    parallel = batch(cases, tmp_path / "two.csv", jobs=2, log_file=log)
    assert (serial.ok, serial.failed) == (parallel.ok, parallel.failed) == (8, 2)
    assert read_rows(tmp_path / "two.csv") == read_rows(tmp_path / "one.csv")
    finished = [line.split()[3] for line in log.read_text().splitlines() if " ok: " in line]
    assert finished.index("1_a_slow3_lesions=2") > 0  # the rows were reordered at the end


def test_progress_bar_on_request_and_off_when_not_a_terminal(tmp_path, capsys):
    cases = read_cases_csv(make_cases(tmp_path, ["a.nii", "b_bad.nii"]))
    batch(cases, tmp_path / "shown.csv", jobs=1, progress=True)
    shown = capsys.readouterr().err
    assert "2/2" in shown and "failed=1" in shown and "ok=1" in shown and "case/s" in shown
    run_batch(cases, tmp_path / "auto.csv", case_function=fake_extract, columns=FAKE_COLUMNS)
    assert capsys.readouterr().err == ""  # pytest's stderr is not a terminal


def test_default_jobs_is_the_cores_this_process_may_use():
    assert default_jobs() == len(os.sched_getaffinity(0))


def test_summary_is_one_line():
    summary = BatchSummary(ok=3, failed=1, skipped=2, elapsed=12.34, output="f.csv")
    assert str(summary) == "3 ok, 1 failed, 2 skipped (already done) in 12.3 s -> f.csv"
    assert not summary.all_ok and BatchSummary(1, 0, 0, 0.0).all_ok


def test_bad_options_are_rejected(tmp_path):
    cases = [Case("x", "a.nii"), Case("x", "b.nii")]
    with pytest.raises(BatchError, match="case ids repeat: x"):
        batch(cases, tmp_path / "o.csv")
    with pytest.raises(BatchError, match="jobs must be a positive integer"):
        batch(cases[:1], tmp_path / "o.csv", jobs=0)
    with pytest.raises(BatchError, match="case_timeout"):
        batch(cases[:1], tmp_path / "o.csv", case_timeout=0)


def test_case_function_that_cannot_reach_a_worker_is_a_clear_error(tmp_path):
    (tmp_path / "a.nii").write_bytes(b"")
    with pytest.raises(BatchError, match="module-level function"):
        run_batch(
            [Case("a", str(tmp_path / "a.nii"))],
            tmp_path / "o.csv",
            case_function=lambda mask, **_: [],
            columns=FAKE_COLUMNS,
            progress=False,
        )


def test_worker_that_dies_while_starting_is_started_again(tmp_path, monkeypatch):
    flag = tmp_path / "die-once"
    flag.write_bytes(b"")
    monkeypatch.setenv("LESIONCURV_TEST_DIE_ON_IMPORT", str(flag))
    cases = read_cases_csv(make_cases(tmp_path, ["a.nii"]))
    summary = batch(cases, tmp_path / "o.csv", jobs=1)
    assert not flag.exists() and (summary.ok, summary.failed) == (1, 0)

    flag = tmp_path / "die-always"
    flag.write_bytes(b"")
    monkeypatch.setenv("LESIONCURV_TEST_DIE_ON_IMPORT", str(flag))
    with pytest.raises(BatchError, match=r"could not start \(exit code 9; 3 attempts\)"):
        batch(cases, tmp_path / "o2.csv", jobs=1)


def test_case_outcomes_pickle():
    done = CaseDone("a", [{"x": 1.5}], 0.1)
    assert pickle.loads(pickle.dumps(done)) == done
    failed = CaseFailed("b", CaseRaised("LabelError", "label 2 is absent", detail="tb"), 0.2)
    copy = pickle.loads(pickle.dumps(failed))
    assert (copy.case_id, copy.elapsed, type(copy.failure)) == ("b", 0.2, CaseRaised)
    assert (copy.failure.kind, copy.failure.message, copy.failure.detail) == (
        "LabelError",
        "label 2 is absent",
        "tb",
    )
