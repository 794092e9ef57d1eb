"""Benchmark: start-up of the command line, cold (empty kernel cache) and warm (issue 14).

What a user waits for after ``pip install .``, measured in a fresh virtual
environment made here (``python -m venv``, then ``pip install REPO``, not
editable), from a scratch working folder, so nothing of the checkout is on
``sys.path``:

- ``import lesioncurv`` (in-process ``perf_counter`` around the import);
- **cold**: ``lesioncurv extract phantoms/data/sphere_r10_aniso.nii.gz -o f.csv``
  with an empty numba cache: every run points ``NUMBA_CACHE_DIR`` at a new
  empty temporary folder, so every kernel is compiled again;
- **warm**: the same command with a cache that one earlier run filled;
- **warm breakdown**: the warm command run in-process by a small driver, its CPU
  time split into the imports it needs (imported up front), numba's cache loads
  (the first also initialises numba's code generator and imports its lowering
  registries, so it is given apart) and the rest, the work;
- **batch**: ``lesioncurv batch`` of 20 cohort cases (``lesioncurv phantom
  cohort``) with ``--jobs 1`` and ``--jobs 2``, each with an empty cache: wall
  time and the CPU time of the whole process tree (the command and every
  worker it starts and reaps: ``RUSAGE_CHILDREN``).

Each figure is the median of ``--runs`` runs (default 5). The machine's core
count and the load average before each block are printed beside the numbers:
the development machine is shared, so take final numbers when the load is low.

Run: ``python benchmarks/bench_startup.py [--repo PATH] [--runs 5]
[--venv DIR] [--skip-batch]``. ``--venv`` reuses (or keeps) an environment
instead of building a temporary one; ``--repo`` measures another checkout
(e.g. an older commit exported with ``git archive``).
"""

from __future__ import annotations

import argparse
import csv
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parents[1]
SPHERE = Path("phantoms") / "data" / "sphere_r10_aniso.nii.gz"
BATCH_CASES = 20


def _load() -> str:
    """Return the 1-minute load average and the core count, as printed beside every figure."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"load {os.getloadavg()[0]:.2f} on {cores} cores"


def _environment(cache: Path | None) -> dict[str, str]:
    """Return a clean environment for the venv's commands, with the kernel cache at ``cache``."""
    environment = {
        name: value
        for name, value in os.environ.items()
        if name not in {"PYTHONPATH", "VIRTUAL_ENV", "NUMBA_CACHE_DIR", "PYTHONHOME"}
    }
    if cache is not None:
        environment["NUMBA_CACHE_DIR"] = str(cache)
    return environment


def _timed(command: list[str], *, cwd: Path, cache: Path | None) -> tuple[float, float]:
    """Return (wall s, CPU s of the process tree) of one command, which must succeed."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    completed = subprocess.run(
        command, cwd=cwd, env=_environment(cache), capture_output=True, text=True
    )
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if completed.returncode != 0:
        raise SystemExit(f"{' '.join(command)} failed:\n{completed.stderr[-3000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def _make_venv(repo: Path, where: Path) -> Path:
    """Return the python of a venv at ``where`` with ``repo`` installed (made if absent)."""
    python = where / "bin" / "python"
    if python.exists():
        return python
    subprocess.run([sys.executable, "-m", "venv", str(where)], check=True)
    subprocess.run(
        [str(python), "-m", "pip", "install", "-q", "--disable-pip-version-check", str(repo)],
        check=True,
    )
    return python


def _median_line(name: str, samples: list[tuple[float, float]], load: str) -> str:
    walls = [wall for wall, _ in samples]
    cpus = [cpu for _, cpu in samples]
    return (
        f"{name:<34} wall {statistics.median(walls):6.2f} s "
        f"(min {min(walls):.2f}, max {max(walls):.2f})  "
        f"CPU {statistics.median(cpus):6.2f} s   [{load}; {len(samples)} runs]"
    )


def _import_time(python: Path, work: Path, runs: int) -> str:
    code = "import time; t = time.perf_counter(); import lesioncurv; print(time.perf_counter() - t)"
    load = _load()
    times = []
    for _ in range(runs):
        completed = subprocess.run(
            [str(python), "-c", code], cwd=work, env=_environment(None), capture_output=True,
            text=True, check=True,
        )  # fmt: skip
        times.append(float(completed.stdout))
    return f"{'import lesioncurv':<34} {statistics.median(times):6.3f} s   [{load}; {runs} runs]"


def _fresh_output(work: Path) -> Path:
    """Return ``work/f.csv`` with it and its batch record removed (else the extract resumes)."""
    output = work / "f.csv"
    for stale in (output, work / "f.csv.batch.json"):
        stale.unlink(missing_ok=True)
    return output


#: The warm extract in one process: CPU s of its imports, the kernel cache loads
#: (numba's ``Cache.load_overload``: count, the first, the others) and the rest;
#: a kernel that is not in the cache stops it (that would be a compile, not a load).
_BREAKDOWN = """
import sys, time
started = time.process_time()
import lesioncurv.batch, lesioncurv.batch.local_backend, lesioncurv.cli, lesioncurv.rows, nibabel
imports = time.process_time() - started
import numba.core.caching as caching
loads = []
load_overload = caching.Cache.load_overload
def timed(self, *args):
    before = time.process_time()
    result = load_overload(self, *args)
    if result is None:
        raise SystemExit(f"not cached: {self._name}")
    loads.append(time.process_time() - before)
    return result
caching.Cache.load_overload = timed
before = time.process_time()
status = lesioncurv.cli.main(sys.argv[1:])
rest = time.process_time() - before - sum(loads)
print(status, imports, len(loads), loads[0] if loads else 0.0, sum(loads[1:]), rest)
"""


def _warm_breakdown(python: Path, repo: Path, work: Path, cache: Path, runs: int) -> str:
    """Return the median split of a warm extract's CPU time (one line)."""
    load = _load()
    samples = []
    for _ in range(runs):
        output = _fresh_output(work)
        command = [str(python), "-c", _BREAKDOWN, "extract", str(repo / SPHERE), "-o", str(output)]
        completed = subprocess.run(
            command, cwd=work, env=_environment(cache), capture_output=True, text=True
        )
        fields = completed.stdout.splitlines()[-1].split() if completed.stdout else []
        if completed.returncode != 0 or not fields or fields[0] != "0":
            raise SystemExit(f"the warm breakdown failed:\n{completed.stderr[-3000:]}")
        samples.append([float(field) for field in fields[1:]])
    columns = zip(*samples, strict=True)
    imports, count, first, others, rest = (statistics.median(column) for column in columns)
    each = others / (count - 1) * 1000 if count > 1 else 0.0
    return (
        f"{'warm extract, CPU in one process':<34} imports {imports:.2f} s, {count:.0f} kernel "
        f"loads {first + others:.2f} s (first {first:.2f} s, then {each:.1f} ms each), "
        f"rest {rest:.2f} s   [{load}; {runs} runs]"
    )


def _extract(lesioncurv: Path, repo: Path, work: Path, cache: Path) -> tuple[float, float]:
    """Time one ``lesioncurv extract`` of the sphere into a new ``f.csv``."""
    output = _fresh_output(work)
    return _timed(
        [str(lesioncurv), "extract", str(repo / SPHERE), "-o", str(output)], cwd=work, cache=cache
    )


def _extract_runs(lesioncurv: Path, repo: Path, work: Path, runs: int) -> list[str]:
    lines = []
    load = _load()
    cold = []
    for _ in range(runs):
        with tempfile.TemporaryDirectory(prefix="numba-cold-") as cache:
            cold.append(_extract(lesioncurv, repo, work, Path(cache)))
    lines.append(_median_line("cold extract (empty cache)", cold, load))
    warm_cache = work / "warm-cache"
    _extract(lesioncurv, repo, work, warm_cache)  # fills the cache
    load = _load()
    warm = [_extract(lesioncurv, repo, work, warm_cache) for _ in range(runs)]
    lines.append(_median_line("warm extract", warm, load))
    lines.append(_warm_breakdown(lesioncurv.parent / "python", repo, work, warm_cache, runs))
    return lines


def _cohort(lesioncurv: Path, work: Path) -> Path:
    """Return a cases CSV of the first 20 cases of a cohort written with the venv's command."""
    folder = work / "cohort"
    n_per_class = -(-BATCH_CASES // 3)
    command = [str(lesioncurv), "phantom", "cohort", "-o", str(folder)]
    subprocess.run(
        [*command, "--n-per-class", str(n_per_class)],
        check=True, capture_output=True, env=_environment(None),
    )  # fmt: skip
    with open(folder / "cases.csv", newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    cases = folder / f"cases{BATCH_CASES}.csv"
    with open(cases, "w", newline="", encoding="utf-8") as handle:
        csv.writer(handle).writerows(rows[: BATCH_CASES + 1])
    return cases


def _batch_runs(lesioncurv: Path, work: Path, runs: int) -> list[str]:
    cases = _cohort(lesioncurv, work)
    lines = []
    cpu_medians = {}
    for jobs in (1, 2):
        command = [str(lesioncurv), "batch", str(cases), "-o", str(work / f"batch{jobs}.csv")]
        command += ["--jobs", str(jobs), "--no-resume", "--quiet"]
        load = _load()
        samples = []
        for _ in range(runs):
            with tempfile.TemporaryDirectory(prefix="numba-cold-") as cache:
                samples.append(_timed(command, cwd=work, cache=Path(cache)))
        cpu_medians[jobs] = statistics.median(cpu for _, cpu in samples)
        lines.append(_median_line(f"cold batch --jobs {jobs} ({BATCH_CASES} cases)", samples, load))
    lines.append(f"{'batch CPU ratio jobs 2 / jobs 1':<34} {cpu_medians[2] / cpu_medians[1]:6.2f}")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--repo", type=Path, default=REPOSITORY, help="checkout to install")
    parser.add_argument("--runs", type=int, default=5, help="runs per figure (median)")
    parser.add_argument("--venv", type=Path, default=None, help="reuse or keep this venv")
    parser.add_argument("--skip-batch", action="store_true", help="only import and extract")
    args = parser.parse_args()
    repo = args.repo.resolve()
    scratch = Path(tempfile.mkdtemp(prefix="bench-startup-"))
    try:
        venv = args.venv.resolve() if args.venv else scratch / "venv"
        python = _make_venv(repo, venv)
        lesioncurv = python.parent / "lesioncurv"
        work = scratch / "work"
        work.mkdir()
        print(f"repository {repo}; venv {venv}; python {sys.version.split()[0]}")
        lines = [_import_time(python, work, args.runs)]
        lines += _extract_runs(lesioncurv, repo, work, args.runs)
        if not args.skip_batch:
            lines += _batch_runs(lesioncurv, work, args.runs)
        print("\n".join(lines))
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
