"""Benchmark: batch throughput with 1 and 2 local workers and a Dask LocalCluster (issue 4),
and the peak memory of one 512 × 512 × 300 volume holding an organ-size label.

Part (a) writes 200 phantom cases with ``phantoms.write_cohort`` (smooth,
lobulated and spiculated lesions of 6–14 mm equivalent radius at clinical
anisotropic spacings, masks and images as NIfTI, a PyRadiomics-style cases CSV
with a ``case_id`` and 30-odd parameter columns), then runs
:func:`lesioncurv.batch.run_batch` with the default configuration (every
curvature method) and reports cases/s for ``jobs=1``, ``jobs=2`` and a
``distributed.LocalCluster`` of 2 single-threaded worker processes (its start-up
is timed apart). "wall" throughput counts everything a user waits for, worker
start-up (interpreter, imports, loading compiled kernels: about 1–2 s)
included; "steady" is the rate between the first and the last finished case
(from the log file's timestamps), which is what a long batch sees. The
runner's own cost per case is measured with a case function that does nothing
(``--overhead``), and compared with calling ``extract`` in a plain loop in
this process.

Part (b) writes one 512 × 512 × 300 mask (0.7 × 0.7 × 1.5 mm) holding a
1-litre ellipsoid (about 1.4 million voxels, an organ) and runs it through
``run_batch`` in a fresh interpreter; the worker reports its own peak resident
memory (``VmHWM`` of ``/proc/self/status``) in an extra column.

Other engineers may share the 2 cores: the load average is printed beside each
figure; take the final numbers on a quiet machine.

Run: ``python benchmarks/bench_batch.py [--cases 200] [--repeats 3] [--overhead]
[--skip-dask] [--skip-big]``; with ``--repeats`` the best run of each
configuration is shown.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import nibabel as nib
import numpy as np

REPOSITORY = Path(__file__).resolve().parents[1]
if str(REPOSITORY) not in sys.path:
    sys.path.insert(0, str(REPOSITORY))  # run from a checkout without installing

BIG_SHAPE = (512, 512, 300)
BIG_SPACING = (0.7, 0.7, 1.5)
BIG_SEMI_AXES_MM = (80.0, 60.0, 50.0)  # 4/3·π·abc ≈ 1.0 litre


def noop_case(mask, *, label=None, config=None, image=None, case_id=None):
    """Return one empty-feature row without reading anything (measures the runner alone)."""
    return [{"case_id": case_id, "status": "ok", "error": "", "source": mask, "label": 1}]


def ellipsoid_mask(
    shape: tuple[int, int, int],
    spacing: tuple[float, float, float],
    semi_axes: np.ndarray,
    rotation: np.ndarray,
    centre: np.ndarray,
) -> np.ndarray:
    """Return a uint8 mask of a rotated ellipsoid (mm units) on a grid."""
    axes = [np.arange(n, dtype=np.float32) * s for n, s in zip(shape, spacing, strict=True)]
    inside = np.zeros(shape, dtype=np.uint8)
    # one k-slab at a time keeps the float temporaries small even on the big grid
    x, y = np.meshgrid(axes[0] - centre[0], axes[1] - centre[1], indexing="ij")
    for k, z in enumerate(axes[2] - centre[2]):
        local = np.stack([x, y, np.full_like(x, z)], axis=-1) @ rotation.astype(np.float32)
        inside[:, :, k] = ((local / semi_axes.astype(np.float32)) ** 2).sum(axis=-1) <= 1
    return inside


def random_rotation(generator: np.random.Generator) -> np.ndarray:
    """Return a uniformly random 3-D rotation matrix."""
    q, r = np.linalg.qr(generator.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def write_nifti(path: Path, labels: np.ndarray, spacing: tuple[float, float, float]) -> None:
    """Write a label volume as NIfTI with a diagonal affine."""
    affine = np.diag([*spacing, 1.0])
    nib.save(nib.Nifti1Image(labels, affine), str(path))


def write_small_cases(folder: Path, count: int, *, seed: int = 0) -> Path:
    """Write a phantoms cohort of at least ``count`` cases (masks, images, cases CSV);
    return its cases CSV."""
    from phantoms import CLASSES, write_cohort

    return write_cohort(folder / "cohort", n_per_class=-(-count // len(CLASSES)), seed=seed)


def load() -> str:
    """Return the 1-minute load average as text."""
    return f"load {os.getloadavg()[0]:.2f}"


def finish_times(log_file: Path) -> list[float]:
    """Return the times (s since the epoch) at which cases finished, from a batch log."""
    from datetime import datetime

    times = []
    for line in log_file.read_text().splitlines():
        if " ok: " in line:
            stamp = datetime.strptime(line[:23], "%Y-%m-%d %H:%M:%S,%f")
            times.append(stamp.timestamp())
    return times


#: Runs of each configuration; the best is reported (other users' load only slows runs down).
REPEATS = 1


def cpu_seconds(who: int) -> float:
    """Return user + system CPU seconds of this process or of its reaped children."""
    usage = resource.getrusage(who)
    return usage.ru_utime + usage.ru_stime


def timed_batch(cases, output: Path, **options) -> tuple[float, float, float, float]:
    """Return the best (wall cases/s, steady cases/s) of REPEATS fresh batch runs, and the
    CPU ms per case spent by the driver and by the local worker processes (last run)."""
    from lesioncurv.batch import run_batch

    log_file = Path(f"{output}.log")
    walls, steadies = [], []
    driver_ms = workers_ms = 0.0
    for _ in range(REPEATS):
        for leftover in (output, Path(f"{output}.batch.json"), log_file):
            leftover.unlink(missing_ok=True)
        driver, workers = cpu_seconds(resource.RUSAGE_SELF), cpu_seconds(resource.RUSAGE_CHILDREN)
        summary = run_batch(
            cases, output, progress=False, resume=False, log_file=log_file, **options
        )
        driver_ms = (cpu_seconds(resource.RUSAGE_SELF) - driver) * 1000 / len(cases)
        workers_ms = (cpu_seconds(resource.RUSAGE_CHILDREN) - workers) * 1000 / len(cases)
        assert summary.failed == 0, f"{summary.failed} cases failed"
        finished = finish_times(log_file)
        walls.append(len(cases) / summary.elapsed)
        steadies.append((len(finished) - 1) / (finished[-1] - finished[0]))
    return max(walls), max(steadies), driver_ms, workers_ms


def throughput(folder: Path, count: int, *, with_dask: bool, overhead: bool) -> None:
    """Print part (a): cases/s with 1 and 2 workers and on a Dask LocalCluster."""
    from lesioncurv.batch import read_cases_csv
    from lesioncurv.rows import extract

    started = time.perf_counter()
    cases = read_cases_csv(write_small_cases(folder, count))[:count]
    print(
        f"(a) {len(cases)} phantom cases (phantoms.write_cohort: smooth, lobulated, spiculated "
        f"lesions with images) written in {time.perf_counter() - started:.1f} s"
    )

    extract(cases[0].mask)  # warm-up: imports, compiled kernels
    sample = cases[:: max(1, len(cases) // 50)]  # every class
    started = time.perf_counter()
    for case in sample:
        extract(case.mask, label=case.label, image=case.image, case_id=case.case_id)
    in_process = len(sample) / (time.perf_counter() - started)
    print(
        f"    extract() in a plain loop in this process, {len(sample)} of the cases: "
        f"{in_process:6.2f} cases/s ({load()})"
    )

    one, one_steady, driver_ms, workers_ms = timed_batch(cases, folder / "jobs1.csv", jobs=1)
    print(
        f"    run_batch jobs=1:  wall {one:6.2f} cases/s, steady {one_steady:6.2f} ({load()}); "
        f"CPU per case: workers {workers_ms:.1f} ms (start-up included), driver {driver_ms:.1f} ms"
    )
    two, two_steady, driver_ms, workers_ms = timed_batch(cases, folder / "jobs2.csv", jobs=2)
    print(
        f"    run_batch jobs=2:  wall {two:6.2f} cases/s, steady {two_steady:6.2f} ({load()}); "
        f"CPU per case: workers {workers_ms:.1f} ms (start-up included), driver {driver_ms:.1f} ms"
    )
    print(
        f"    speed-up 1 -> 2 workers: wall {two / one:.2f}x, "
        f"steady {two_steady / one_steady:.2f}x (target >= 1.8x)"
    )

    if overhead:
        import bench_batch  # this file as a module, so worker processes can import noop_case

        columns = ["case_id", "status", "error", "source", "label", "component", "elapsed_s"]
        noop, noop_steady, _, _ = timed_batch(
            cases, folder / "noop.csv", jobs=1, case_function=bench_batch.noop_case, columns=columns
        )
        print(
            f"    runner alone (no-op case, jobs=1): wall {noop:6.1f} cases/s, steady "
            f"{noop_steady:6.1f} = {1000 / noop_steady:.1f} ms per case ({load()})"
        )

    if with_dask:
        from distributed import LocalCluster

        started = time.perf_counter()
        with LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster:
            print(
                f"    Dask LocalCluster(2 workers) started in {time.perf_counter() - started:.1f} s"
            )
            rate, steady, _, _ = timed_batch(
                cases, folder / "dask.csv", scheduler=cluster.scheduler_address
            )
            print(
                f"    run_batch on the LocalCluster: wall {rate:6.2f} cases/s, "
                f"steady {steady:6.2f} ({load()})"
            )
            print(f"    Dask / jobs=1: wall {rate / one:.2f}x, steady {steady / one_steady:.2f}x")


PEAK_COLUMN = "worker_peak_rss_kib"


def peak_rss_kib() -> int:
    """Return this process's peak resident memory in KiB.

    ``VmHWM`` belongs to the process's own address space; ``ru_maxrss`` is
    kept across ``exec`` and so may include the memory of the parent that
    forked it, hence only the fallback where ``/proc`` is missing.
    """
    try:
        with open("/proc/self/status") as handle:
            for line in handle:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def extract_with_peak_rss(mask, *, label=None, config=None, image=None, case_id=None):
    """Return ``extract``'s rows with the worker's peak resident memory added to each."""
    from lesioncurv.rows import extract

    rows = extract(mask, label=label, config=config, image=image, case_id=case_id)
    peak = peak_rss_kib()
    return [{**row, PEAK_COLUMN: peak} for row in rows]


BIG_CHILD = """
import csv, json, sys, time
sys.path[:0] = {paths!r}
import bench_batch
from lesioncurv.batch import Case, run_batch
from lesioncurv.rows import row_columns
from lesioncurv.surface import DEFAULT_SURFACE_MODE
started = time.perf_counter()
summary = run_batch([Case("organ", {mask!r})], {output!r}, jobs=1, progress=False, resume=False,
                    case_function=bench_batch.extract_with_peak_rss,
                    columns=[*row_columns(None), bench_batch.PEAK_COLUMN])
seconds = time.perf_counter() - started
with open({output!r}, newline="") as handle:
    row = next(csv.DictReader(handle))
print(json.dumps({{"ok": summary.ok, "seconds": seconds, "case_seconds": float(row["elapsed_s"]),
                  "worker_kib": int(row[bench_batch.PEAK_COLUMN]),
                  "driver_kib": bench_batch.peak_rss_kib(),
                  "faces": row.get(DEFAULT_SURFACE_MODE + "_n_faces")}}))
"""


def big_volume(folder: Path) -> None:
    """Print part (b): peak RSS of the worker that extracts one organ-size label."""
    generator = np.random.default_rng(1)
    extent = np.array(BIG_SHAPE) * np.array(BIG_SPACING)
    started = time.perf_counter()
    labels = ellipsoid_mask(
        BIG_SHAPE, BIG_SPACING, np.array(BIG_SEMI_AXES_MM), random_rotation(generator), extent / 2
    )
    voxels = int(labels.sum())
    mask = folder / "organ_512x512x300.nii.gz"
    write_nifti(mask, labels, BIG_SPACING)
    del labels
    print(
        f"(b) {BIG_SHAPE} mask, label of {voxels} voxels "
        f"({voxels * np.prod(BIG_SPACING) / 1e6:.2f} litre), written in "
        f"{time.perf_counter() - started:.1f} s"
    )
    script = BIG_CHILD.format(
        paths=[str(REPOSITORY), str(Path(__file__).resolve().parent)],
        mask=str(mask),
        output=str(folder / "organ.csv"),
    )
    finished = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True
    )
    result = json.loads(finished.stdout.strip().splitlines()[-1])
    assert result["ok"] == 1, finished.stderr
    volume_mib = np.prod(BIG_SHAPE) / 2**20
    worker_mib, driver_mib = result["worker_kib"] / 1024, result["driver_kib"] / 1024
    print(
        f"    run_batch on it: {result['seconds']:.1f} s ({result['case_seconds']:.1f} s in the "
        f"case, {result['faces']} faces); peak RSS of the worker process {worker_mib:.0f} MiB, "
        f"of the driver {driver_mib:.0f} MiB ({load()})"
    )
    print(
        f"    (the volume alone is {volume_mib:.0f} MiB as uint8, "
        f"{8 * volume_mib:.0f} MiB as float64)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--cases", type=int, default=200)
    parser.add_argument("--skip-dask", action="store_true")
    parser.add_argument("--skip-big", action="store_true")
    parser.add_argument("--skip-small", action="store_true")
    parser.add_argument("--overhead", action="store_true", help="also time a no-op case function")
    parser.add_argument("--repeats", type=int, default=1, help="runs per configuration (best)")
    args = parser.parse_args()
    global REPEATS
    REPEATS = args.repeats
    print(f"{os.cpu_count()} cores, {load()}, Python {sys.version.split()[0]}")
    with tempfile.TemporaryDirectory(prefix="bench_batch_") as folder:
        if not args.skip_small:
            throughput(
                Path(folder), args.cases, with_dask=not args.skip_dask, overhead=args.overhead
            )
        if not args.skip_big:
            big_volume(Path(folder))
    print(f"peak RSS of this benchmark process: {peak_rss_kib() / 1024:.0f} MiB")


if __name__ == "__main__":
    main()
