"""Benchmark: LIDC-IDRI export + batch of at least 6,859 annotations' worth of work (issue 13).

The issue's target: ``lesioncurv lidc export`` and ``lesioncurv batch --jobs 2``
of all 6,859 LIDC-IDRI annotations in at most 10 minutes on 2 cores, every row
ok. Patients 0501–1012 are a held-out set that development must not read, so
this benchmark never touches them: it exports the development patients
(default ``1-500``, 3,694 annotations) and runs the batch over a ``cases.csv``
that lists every mask ``--copies`` times (default 2, i.e. 7,388 cases, more
than 6,859), each copy under its own ``case_id``. The development masks are a
sample of the same database, readers and scanners, so the measured time of the
larger workload bounds the full run's from above (the held-out masks' sizes are
not known here; by annotation count the bound holds).

Printed: every step's wall time, the load average before and after, the
number of ok rows, and the total against the target scaled to 6,859.

Run (needs the ``lidc`` extra; a quiet machine for the final figure)::

    python benchmarks/bench_lidc_timing.py --out /tmp/lidc_timing [--patients 1-500] [--copies 2]
"""

from __future__ import annotations

import argparse
import csv
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from lesioncurv.datasets.lidc import parse_patients

ALL_ANNOTATIONS = 6859
TARGET_SECONDS = 600.0


def _load() -> str:
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"load {os.getloadavg()[0]:.2f} on {cores} cores"


def _timed(command: list[str]) -> float:
    print("$", " ".join(command), f"({_load()})", flush=True)
    started = time.perf_counter()
    subprocess.run(command, check=True)
    return time.perf_counter() - started


def _copied_cases(cases: Path, copies: int) -> tuple[Path, int]:
    """Write ``cases_x<copies>.csv`` beside ``cases`` (every row ``copies`` times) and its size."""
    with cases.open(newline="", encoding="utf-8") as handle:
        reader = csv.DictReader(handle)
        fields = list(reader.fieldnames or [])
        rows = list(reader)
    target = cases.with_name(f"cases_x{copies}.csv")
    with target.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=fields)
        writer.writeheader()
        for copy in range(copies):
            for row in rows:
                suffix = f"_copy{copy}" if copy else ""
                writer.writerow({**row, "case_id": f"{row['case_id']}{suffix}"})
    return target, len(rows) * copies


def _count_ok(features: Path) -> tuple[int, int]:
    with features.open(newline="", encoding="utf-8") as handle:
        statuses = [row["status"] for row in csv.DictReader(handle)]
    return sum(status == "ok" for status in statuses), len(statuses)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, type=Path, help="scratch folder (replaced)")
    parser.add_argument("--patients", default="1-500", help="development patients only")
    parser.add_argument("--copies", type=int, default=2, help="times every mask is listed")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args(argv)
    if max(last for _, last in parse_patients(args.patients)) > 500:
        parser.error("patients 0501-1012 are held out: choose within 1-500")
    shutil.rmtree(args.out, ignore_errors=True)
    lesioncurv = [sys.executable, "-m", "lesioncurv"]
    export = _timed(
        [*lesioncurv, "lidc", "export", "-o", str(args.out), "--patients", args.patients, "-q"]
    )
    cases, n_cases = _copied_cases(args.out / "cases.csv", args.copies)
    features = args.out / "features.csv"
    batch = _timed(
        [*lesioncurv, "batch", str(cases), "-o", str(features), "--jobs", str(args.jobs), "-q"]
    )
    ok, rows = _count_ok(features)
    n_masks = n_cases // args.copies
    # The export runs once per annotation: scale its time to the larger workload too.
    export_scaled = export * n_cases / n_masks
    total = export_scaled + batch
    per_case = total / n_cases
    print(f"({_load()} after)")
    print(f"export: {n_masks} masks in {export:.1f} s ({n_masks / export:.0f} masks/s)")
    print(f"batch --jobs {args.jobs}: {n_cases} cases in {batch:.1f} s; {ok} of {rows} rows ok")
    print(
        f"export (× {args.copies}) + batch = {total:.1f} s for {n_cases} annotations "
        f"(≥ {ALL_ANNOTATIONS}: {n_cases >= ALL_ANNOTATIONS}); "
        f"{per_case * ALL_ANNOTATIONS:.1f} s per {ALL_ANNOTATIONS} at the same rate; "
        f"target ≤ {TARGET_SECONDS:.0f} s: ratio {per_case * ALL_ANNOTATIONS / TARGET_SECONDS:.2f}"
    )
    return 0 if ok == rows == n_cases else 1


if __name__ == "__main__":
    raise SystemExit(main())
