"""Stand-in case functions for the batch tests (module-level, so worker processes import them).

The behaviour of :func:`fake_extract` is chosen by words in the mask's file name:
``bad`` raises a LabelError (bad input), ``bug`` a plain RuntimeError, ``exit``
calls ``os._exit(7)``, ``segv`` kills itself with SIGSEGV, ``hang`` sleeps far
past any timeout, ``hog`` allocates 3 GiB and holds it, ``pidfile`` writes its
process id next to the mask and waits while a ``.hold`` file is there,
``slow`` (or ``slow0.5``) sleeps a little first. Otherwise it returns
``lesions=N`` rows (default 1) whose values depend only on the case, so runs
can be compared.
"""

from __future__ import annotations

import csv
import math
import os
import re
import signal
import time
from pathlib import Path

from lesioncurv.errors import LabelError
from lesioncurv.rows import TIMING_COLUMNS

# A worker process that imports this module dies while starting if this names a
# file that exists; "once" in the file's name removes it first (so the next start works).
_DIE_FLAG = os.environ.get("LESIONCURV_TEST_DIE_ON_IMPORT")
if _DIE_FLAG and os.path.exists(_DIE_FLAG):
    if "once" in _DIE_FLAG:
        os.unlink(_DIE_FLAG)
    os._exit(9)

FAKE_FEATURES = ["n_lesions", "volume", "ratio", "tiny", "note", "flag", "missing"]
FAKE_COLUMNS = [
    "case_id",
    "status",
    "error",
    "source",
    "label",
    "component",
    "elapsed_s",
    *FAKE_FEATURES,
]


def fake_extract(mask, *, label=None, config=None, image=None, case_id=None):
    """Return rows like lesioncurv.rows.extract, or misbehave as the file name asks."""
    name = Path(mask).name
    if "bad" in name:
        raise LabelError(f"{mask}: label {label} is absent")
    if "bug" in name:
        raise RuntimeError("an unexpected bug")
    if "exit" in name:
        os._exit(7)
    if "segv" in name:
        os.kill(os.getpid(), signal.SIGSEGV)
    if "hang" in name:
        time.sleep(600)
    if "hog" in name:
        hoard = []
        for _ in range(30):  # up to 3 GiB in touched 100 MiB pieces, then hold it
            hoard.append(bytearray(100 * 2**20))
            time.sleep(0.01)
        time.sleep(600)
    if "pidfile" in name:  # say which worker runs this case; wait while a .hold file exists
        Path(mask).with_suffix(".pid").write_text(str(os.getpid()))
        while Path(mask).with_suffix(".hold").exists():
            time.sleep(0.05)
    if "slow" in name:
        seconds = re.search(r"slow(\d+\.\d+|\d+)", name)
        time.sleep(float(seconds.group(1)) if seconds else 0.3)
    found = re.search(r"lesions=(\d+)", name)
    lesions = int(found.group(1)) if found else 1
    seed = sum(name.encode())
    rows = []
    for component in range(1, lesions + 1):
        rows.append(
            {
                "case_id": case_id,
                "status": "ok",
                "error": "",
                "source": mask,
                "label": 1 if label is None else label,
                "component": component,
                "n_lesions": lesions,
                "volume": seed / 7.0 + component * 0.1,
                "ratio": (0.1 + 0.2) * component,
                "tiny": 5e-324 * component if component > 1 else math.nan,
                "note": 'comma, "quote"\nnewline',
                "flag": component % 2 == 0,
                "missing": None,
            }
        )
    return rows


def make_cases(folder: Path, names: list[str]) -> Path:
    """Write one empty file per name and a cases CSV listing them; return the CSV."""
    folder.mkdir(parents=True, exist_ok=True)
    for name in names:
        (folder / name).write_bytes(b"")
    cases_csv = folder / "cases.csv"
    with open(cases_csv, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["Image", "Mask", "Label", "Reader"])
        for number, name in enumerate(names):
            writer.writerow(["", name, "", f"reader{number % 3}"])
    return cases_csv


def read_rows(path: Path, *, drop_timing: bool = True) -> list[dict[str, str]]:
    """Return the output rows as dicts of text (timing columns removed)."""
    with open(path, newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    if drop_timing:
        for row in rows:
            for name in TIMING_COLUMNS:
                row.pop(name, None)
    return rows


def test_workers_run_the_curvature_engine_on_one_thread(monkeypatch) -> None:
    from lesioncurv.batch.parent import CaseWorker, WorkerSettings
    from lesioncurv.config import load_config

    monkeypatch.delenv("LESIONCURV_THREADS", raising=False)
    settings = WorkerSettings(
        config=load_config(None), case_function=None, case_timeout=None, memory_limit=None,
        stderr_path=None,
    )  # fmt: skip
    environment = CaseWorker(settings)._child_environment()
    assert environment["LESIONCURV_THREADS"] == "1"
    assert environment["NUMBA_NUM_THREADS"] == "1"
    # a user's own setting wins
    monkeypatch.setenv("LESIONCURV_THREADS", "2")
    assert CaseWorker(settings)._child_environment()["LESIONCURV_THREADS"] == "2"
