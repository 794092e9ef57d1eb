"""Resume after real signals: Ctrl-C (SIGINT), SIGKILL of the batch, SIGKILL of a worker.

Each test runs the batch in a subprocess, interrupts it mid-run, re-runs the
same command and compares the result with a clean serial run: exactly one row
per lesion, nothing duplicated or lost, no torn line.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_batch_support import FAKE_COLUMNS, fake_extract, make_cases, read_rows

from lesioncurv.batch import read_cases_csv, run_batch

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")

REPOSITORY = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
NAMES = [f"{n:02d}_slow0.15_lesions={n % 3 + 1}.nii" for n in range(12)]
SCRIPT = """
import signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a terminal, even if inherited
sys.path[:0] = {paths!r}
from test_batch_support import FAKE_COLUMNS, fake_extract
from lesioncurv.batch import run_batch
summary = run_batch({cases!r}, {output!r}, jobs=2, case_function=fake_extract,
                    columns=FAKE_COLUMNS, progress=False)
print(summary, flush=True)
sys.exit(0 if summary.all_ok else 1)
"""


def start_batch(cases_csv: Path, output: Path) -> subprocess.Popen[str]:
    script = SCRIPT.format(
        paths=[str(REPOSITORY), str(TESTS)], cases=str(cases_csv), output=str(output)
    )
    return subprocess.Popen(
        [sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def wait_for_data_lines(output: Path, count: int, process: subprocess.Popen[str]) -> None:
    """Wait until the output holds ``count`` rows (the batch is mid-run)."""
    for _ in range(600):
        if output.exists() and output.read_bytes().count(b"\n") > count:
            return
        assert process.poll() is None, process.communicate()
        time.sleep(0.05)
    raise AssertionError("the batch wrote no rows")


def children_of(pid: int) -> set[int]:
    """Return the pids of a process's children (Linux)."""
    found: set[int] = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        found.update(int(child) for child in (task / "children").read_text().split())
    return found


def gone(pid: int) -> bool:
    """Whether a process has exited (vanished, or a zombie waiting for its reaper)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
    except (FileNotFoundError, ProcessLookupError):
        return True


def assert_whole_blocks(output: Path) -> set[str]:
    """Check the output has no torn line and no repeated case; return the finished case ids."""
    data = output.read_bytes()
    assert data.endswith(b"\n")
    with open(output, newline="", encoding="utf-8") as handle:
        records = list(csv.reader(handle))
    assert all(len(record) == len(records[0]) for record in records)
    blocks: list[str] = []
    for record in records[1:]:
        if not blocks or blocks[-1] != record[0]:
            blocks.append(record[0])
    assert len(blocks) == len(set(blocks))
    return set(blocks)


@pytest.fixture(scope="module")
def cases_and_clean(tmp_path_factory):
    folder = tmp_path_factory.mktemp("signals")
    cases_csv = make_cases(folder, NAMES)
    clean = folder / "clean.csv"
    run_batch(
        read_cases_csv(cases_csv),
        clean,
        jobs=1,
        case_function=fake_extract,
        columns=FAKE_COLUMNS,
        progress=False,
    )
    return cases_csv, clean


@pytest.mark.parametrize("signal_number", [signal.SIGINT, signal.SIGKILL, signal.SIGTERM])
def test_interrupted_batch_resumes_to_the_clean_result(cases_and_clean, tmp_path, signal_number):
    cases_csv, clean = cases_and_clean
    output = tmp_path / "features.csv"
    process = start_batch(cases_csv, output)
    wait_for_data_lines(output, 4, process)
    workers = children_of(process.pid)
    assert len(workers) == 2
    process.send_signal(signal_number)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode != 0
    for _ in range(100):  # orphaned workers notice within about half a second
        if all(gone(pid) for pid in workers):
            break
        time.sleep(0.05)
    assert all(gone(pid) for pid in workers), "worker processes outlived the batch"
    if signal_number != signal.SIGKILL:
        assert "KeyboardInterrupt" in stderr  # a clean stop, not a crash
    finished = assert_whole_blocks(output)
    assert 0 < len(finished) < len(NAMES)

    rerun = start_batch(cases_csv, output)
    stdout, stderr = rerun.communicate(timeout=120)
    assert rerun.returncode == 0, stderr
    assert f"{len(finished)} skipped" in stdout
    assert read_rows(output) == read_rows(clean)


def test_killed_worker_is_an_error_row_then_resumes(tmp_path):
    names = list(NAMES)
    names[3] = "03_pidfile_lesions=1.nii"  # tells which worker runs it, holds while told
    cases_csv = make_cases(tmp_path / "cases", names)
    clean = tmp_path / "clean.csv"
    run_batch(
        read_cases_csv(cases_csv),
        clean,
        jobs=1,
        case_function=fake_extract,
        columns=FAKE_COLUMNS,
        progress=False,
    )
    pid_file, hold_file = (
        tmp_path / "cases" / "03_pidfile_lesions=1.pid",
        tmp_path / "cases" / "03_pidfile_lesions=1.hold",
    )
    pid_file.unlink()
    hold_file.write_bytes(b"")
    output = tmp_path / "features.csv"
    process = start_batch(cases_csv, output)
    for _ in range(1200):
        if pid_file.exists() and pid_file.read_text():
            break
        assert process.poll() is None, process.communicate()
        time.sleep(0.05)
    victim = int(pid_file.read_text())
    assert victim in children_of(process.pid)
    os.kill(victim, signal.SIGKILL)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 1 and "1 failed" in stdout, stderr
    rows = read_rows(output)
    crashed = [row for row in rows if row["status"] == "error"]
    assert [row["case_id"] for row in crashed] == ["4_03_pidfile_lesions=1"]
    assert crashed[0]["error"] == (
        "WorkerCrashed: worker process died while running the case (killed by SIGKILL)"
    )

    hold_file.unlink()
    rerun = start_batch(cases_csv, output)
    stdout, stderr = rerun.communicate(timeout=120)
    assert rerun.returncode == 0, stderr
    assert f"1 ok, 0 failed, {len(names) - 1} skipped" in stdout
    assert read_rows(output) == read_rows(clean)


def test_worker_busy_with_a_long_case_exits_when_the_batch_is_killed(tmp_path):
    cases_csv = make_cases(tmp_path / "cases", ["a_pidfile.nii", "b.nii"])
    pid_file, hold_file = (
        tmp_path / "cases" / "a_pidfile.pid",
        tmp_path / "cases" / "a_pidfile.hold",
    )
    hold_file.write_bytes(b"")  # the case would run for ever
    process = start_batch(cases_csv, tmp_path / "features.csv")
    try:
        for _ in range(1200):
            if pid_file.exists() and pid_file.read_text():
                break
            assert process.poll() is None, process.communicate()
            time.sleep(0.05)
        busy = int(pid_file.read_text())
        process.kill()
        process.communicate(timeout=60)
        for _ in range(100):
            if gone(busy):
                break
            time.sleep(0.05)
        assert gone(busy), "a worker outlived its killed batch"
    finally:
        hold_file.unlink()
