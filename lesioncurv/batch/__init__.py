"""Batch extraction: many cases, worker processes or Dask, one resumable CSV.

Public API::

    cases = read_cases_csv("cases.csv")          # PyRadiomics' batch CSV
    summary = run_batch(cases, "features.csv", jobs=4, case_timeout=600)
    print(summary)                                # one line: ok, failed, skipped, elapsed
    sys.exit(0 if summary.all_ok else 1)

See docs/batch.md for resuming, fault isolation and clusters.
"""

from lesioncurv.batch.cases import Case, derive_case_id, read_cases_csv
from lesioncurv.batch.csvio import REQUIRED_COLUMNS, TIMING_COLUMNS, format_cell
from lesioncurv.batch.errors import BatchError, CasesFileError, OutputConflictError
from lesioncurv.batch.runner import BatchSummary, default_jobs, run_batch

__all__ = [
    "REQUIRED_COLUMNS",
    "TIMING_COLUMNS",
    "BatchError",
    "BatchSummary",
    "Case",
    "CasesFileError",
    "OutputConflictError",
    "default_jobs",
    "derive_case_id",
    "format_cell",
    "read_cases_csv",
    "run_batch",
]
