"""Speed and memory of the curvature engine against VTK, libigl and trimesh (issue 2).

Prints, never asserts. Run from the repository root::

    python benchmarks/bench_curvature.py                # 10k, 100k, 1M faces
    python benchmarks/bench_curvature.py --sizes 10000 --runs 7
    python benchmarks/bench_curvature.py --cold-start   # first call in fresh processes

Every timing is the median of ``--runs`` runs (default 5) in this one process;
ratios to VTK's ``vtkCurvatures`` (mean + Gaussian) are what count on a shared
machine. The headline alternates ``curvatures(...)`` as installed (2 threads
when the machine has two CPUs, ``lesioncurv.curvature.geometry.get_num_threads``),
``curvatures(...)`` on one thread (``set_num_threads(1)``, what a batch worker
runs) and VTK, and prints the minimum and median wall and CPU time of each
with its ratio to VTK. Peak extra memory is measured in a fresh child process
per size as the rise of the peak resident set size (``VmHWM``, reset through
``/proc/self/clear_refs``) during the first ``curvatures(...)`` call on the
mesh (scratch arrays included: the engine keeps them for the next call);
numba's allocations are invisible to ``tracemalloc``, so RSS is used.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numba
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from lesioncurv.curvature import METHODS, curvatures, geometry, mesh_geometry  # noqa: E402
from phantoms.meshes import torus  # noqa: E402


def torus_with_faces(n_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """Return a jittered torus grid with about ``n_faces`` faces (2·a·b, a = 2b)."""
    b = max(3, round(np.sqrt(n_faces / 4.0)))
    return torus(2 * b, b, jitter=0.2, seed=0)


def median_time(fn: Callable[[], object], runs: int) -> tuple[float, float]:
    """Return the medians of wall-clock and process CPU time of ``runs`` calls."""
    wall, cpu = [], []
    for _ in range(runs):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu)


def interleaved(fns: dict[str, Callable[[], object]], runs: int) -> dict[str, list[list[float]]]:
    """Alternate the callables ``runs`` times; return per name ``[wall samples, cpu samples]``."""
    samples: dict[str, list[list[float]]] = {name: [[], []] for name in fns}
    for _ in range(runs):
        for name, fn in fns.items():
            t0, c0 = time.perf_counter(), time.process_time()
            fn()
            samples[name][0].append(time.perf_counter() - t0)
            samples[name][1].append(time.process_time() - c0)
    return samples


def on_threads(threads: int, fn: Callable[[], object]) -> Callable[[], object]:
    """Return ``fn`` run with the engine on ``threads`` threads (restored afterwards)."""

    def run() -> object:
        before = geometry.get_num_threads()
        geometry.set_num_threads(threads)
        try:
            return fn()
        finally:
            geometry.set_num_threads(before)

    return run


def vtk_polydata(v: np.ndarray, f: np.ndarray) -> object:
    import vtk
    from vtk.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray

    points = vtk.vtkPoints()
    points.SetData(numpy_to_vtk(v, deep=True))
    cells = vtk.vtkCellArray()
    offsets = np.arange(0, 3 * len(f) + 1, 3, dtype=np.int64)
    cells.SetData(
        numpy_to_vtkIdTypeArray(offsets, deep=True),
        numpy_to_vtkIdTypeArray(f.astype(np.int64).ravel(), deep=True),
    )
    poly = vtk.vtkPolyData()
    poly.SetPoints(points)
    poly.SetPolys(cells)
    return poly


def vtk_mean_gaussian(poly: object) -> None:
    import vtk

    for kind in (vtk.VTK_CURVATURE_MEAN, vtk.VTK_CURVATURE_GAUSS):
        filt = vtk.vtkCurvatures()
        filt.SetInputData(poly)
        filt.SetCurvatureType(kind)
        filt.Update()


def igl_cotan_mean(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    import igl

    L = igl.cotmatrix(v, f)
    M = igl.massmatrix(v, f, igl.MASSMATRIX_TYPE_VORONOI)
    hn = -(L @ v) / M.diagonal()[:, None]
    return 0.5 * np.linalg.norm(hn, axis=1)


def peak_memory_child(n_faces: int) -> None:
    """Child mode: print the peak RSS rise (bytes) of one curvatures() call."""
    v, f = torus_with_faces(n_faces)
    small_v, small_f = torus_with_faces(200)
    curvatures(small_v, small_f)  # JIT / cache load outside the measurement

    def status(key: str) -> int:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key):
                return int(line.split()[1]) * 1024
        return -1

    try:
        Path("/proc/self/clear_refs").write_text("5")
        reset = True
    except OSError:
        reset = False
    base = status("VmRSS:")
    result = curvatures(v, f)
    peak = status("VmHWM:")
    kept = sum(a.nbytes for a in result.values())
    print(f"{peak - base} {kept} {int(reset)} {len(f)}")


def cold_start(n_faces: int, repeats: int, cache_dir: str | None = None) -> None:
    """Time import and the first two ``curvatures()`` calls in fresh processes.

    ``cache_dir``: a ``NUMBA_CACHE_DIR`` for the children; a fresh empty one
    makes the first child compile every kernel it uses (the first run after
    installation), the following children load what it cached."""
    code = (
        "import time; t0 = time.perf_counter();"
        "import numpy as np; import lesioncurv.curvature as c; t1 = time.perf_counter();"
        "from phantoms.meshes import torus; v, f = torus({a}, {b});"
        "t2 = time.perf_counter(); c.curvatures(v, f); t3 = time.perf_counter();"
        "c.curvatures(v, f); t4 = time.perf_counter();"
        "print(f'{{t1 - t0:.3f}} {{t3 - t2:.3f}} {{t4 - t3:.3f}}')"
    )
    b = max(3, round(np.sqrt(n_faces / 4.0)))
    code = code.format(a=2 * b, b=b)
    env = dict(os.environ)
    where = "the package's __pycache__"
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
        where = f"NUMBA_CACHE_DIR={cache_dir}, empty before the first child"
    print(f"\ncold start, {4 * b * b} faces, fresh process each, cache in {where}:")
    print("  import lesioncurv.curvature [s] | first curvatures() [s] | second call [s]")
    for _ in range(repeats):
        out = subprocess.run(
            [sys.executable, "-c", code],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
            env=env,
        ).stdout.split()
        print(f"  {out[0]:>8} | {out[1]:>8} | {out[2]:>8}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="*", default=[10_000, 100_000, 1_000_000])
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--trimesh-max", type=int, default=100_000, help="skip trimesh above this")
    parser.add_argument("--cold-start", action="store_true", help="only the cold-start measurement")
    parser.add_argument("--no-memory", action="store_true")
    parser.add_argument("--memory-child", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.memory_child:
        peak_memory_child(args.memory_child)
        return
    if args.cold_start:
        import tempfile

        cold_start(10_000, 3)
        cold_start(100, 3)
        cold_start(300_000, 3)
        with tempfile.TemporaryDirectory() as empty:
            cold_start(10_000, 2, empty)
        with tempfile.TemporaryDirectory() as empty:
            cold_start(300_000, 2, empty)
        return

    try:
        from threadpoolctl import threadpool_info

        blas = [(i.get("internal_api"), i.get("architecture")) for i in threadpool_info()]
    except ImportError:  # pragma: no cover
        blas = []
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}, cores {os.cpu_count()}")
    coretype = os.environ.get("OPENBLAS_CORETYPE")
    l2 = os.environ.get("OPENBLAS_L2_SIZE")
    print(f"OPENBLAS_CORETYPE={coretype} OPENBLAS_L2_SIZE={l2} blas={blas}")
    v0, f0 = torus_with_faces(200)
    curvatures(v0, f0)  # compile / load the numba cache before timing
    print(
        f"numba {numba.__version__}; engine threads as installed {geometry.get_num_threads()}"
        f" (LESIONCURV_THREADS={os.environ.get('LESIONCURV_THREADS')}), meshes of at least"
        f" {geometry.SPLIT_MIN_FACES} faces split in two halves;"
        f" load average {' '.join(f'{x:.1f}' for x in os.getloadavg())}"
    )

    for n_faces in args.sizes:
        bench_size(n_faces, args)


def bench_size(n_faces: int, args: argparse.Namespace) -> None:
    """Time every method and the references on one torus; print a table."""
    v, f = torus_with_faces(n_faces)
    m = len(f)
    print(f"\n=== torus, {m} faces, {len(v)} vertices (median of {args.runs}) ===")
    rows: dict[str, tuple[float, float]] = {}
    rows["mesh_geometry (shared)"] = median_time(lambda: mesh_geometry(v, f), args.runs)
    for method in METHODS:

        def one_method(method: str = method) -> object:
            return curvatures(v, f, methods=[method])

        rows[f"curvatures(methods=[{method!r}])"] = median_time(one_method, args.runs)
    rows["curvatures(...) all methods + directions"] = median_time(
        lambda: curvatures(v, f), args.runs
    )
    ours = rows["curvatures(...) all methods + directions"]
    reference, headline = time_vtk(v, f, args.runs, rows)
    time_other_libraries(v, f, args, rows)
    width = max(len(k) for k in rows)
    print(f"  {'':{width}}   wall [s]    cpu [s]  wall/VTK  wall/ours")
    for name, (wall, cpu) in rows.items():
        vs_vtk = f"{wall / reference[0]:8.2f}" if reference else "       -"
        print(f"  {name:{width}}   {wall:8.4f}  {cpu:8.4f}  {vs_vtk}  {wall / ours[0]:8.2f}")
    if headline:
        print_interleaved(headline, args.runs)
    if not args.no_memory:
        print_peak_memory(n_faces)


def time_vtk(
    v: np.ndarray, f: np.ndarray, runs: int, rows: dict[str, tuple[float, float]]
) -> tuple[tuple[float, float] | None, dict | None]:
    """Add VTK's row to ``rows``; return its (wall, cpu) and the interleaved runs of the engine
    as installed, on one thread and VTK (both None without vtk)."""
    installed = f"installed, {geometry.get_num_threads()} thr"
    if len(f) < geometry.SPLIT_MIN_FACES:
        installed += " (1 used)"
    try:
        poly = vtk_polydata(v, f)
    except ImportError:
        print("  (vtk not installed)")
        return None, None
    reference = median_time(lambda: vtk_mean_gaussian(poly), runs)
    rows["VTK vtkCurvatures mean + Gaussian"] = reference
    headline = interleaved(
        {
            installed: lambda: curvatures(v, f),
            "1 thread": on_threads(1, lambda: curvatures(v, f)),
            "VTK mean + Gaussian": lambda: vtk_mean_gaussian(poly),
        },
        runs,
    )
    return reference, headline


def time_other_libraries(
    v: np.ndarray, f: np.ndarray, args: argparse.Namespace, rows: dict[str, tuple[float, float]]
) -> None:
    """Add the rows of libigl and (up to ``--trimesh-max`` faces) trimesh, where installed."""
    try:
        import igl

        rows["libigl cotan L-B mean (cotmatrix+massmatrix)"] = median_time(
            lambda: igl_cotan_mean(v, f), args.runs
        )
        rows["libigl principal_curvature"] = median_time(
            lambda: igl.principal_curvature(v, f), args.runs
        )
    except ImportError:
        print("  (libigl not installed)")
    if len(f) > args.trimesh_max:
        return
    try:  # the ball measure imports rtree on its first call
        import trimesh
        from trimesh.curvature import discrete_mean_curvature_measure

        mesh = trimesh.Trimesh(v, f, process=False)
        radius = float(np.sqrt(mesh.area / len(f)) * 2.0)
        rows["trimesh discrete_mean_curvature_measure"] = median_time(
            lambda: discrete_mean_curvature_measure(mesh, mesh.vertices, radius),
            args.runs,
        )
    except ImportError:
        print("  (trimesh not installed)")


def print_interleaved(headline: dict, runs: int) -> None:
    """Print the interleaved runs' min / median times and their ratios to VTK's runs."""
    med = statistics.median
    print(f"  --> interleaved, {runs} runs each (min / median), ratio to VTK of its set:")
    vtk_walls, vtk_cpus = list(headline.values())[-1]
    for label, (walls, cpus) in headline.items():
        print(
            f"      {label:22s} wall {min(walls):.4f} / {med(walls):.4f} s"
            f"  cpu {min(cpus):.4f} / {med(cpus):.4f} s  ratio:"
            f" wall {min(walls) / min(vtk_walls):.2f} / {med(walls) / med(vtk_walls):.2f},"
            f" cpu {min(cpus) / min(vtk_cpus):.2f} / {med(cpus) / med(vtk_cpus):.2f}"
        )


def print_peak_memory(n_faces: int) -> None:
    """Print the peak extra memory of one curvatures() call, measured in a fresh process."""
    out = subprocess.run(
        [sys.executable, __file__, "--memory-child", str(n_faces)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    rise, kept, reset, mm = (int(x) for x in out)
    note = "" if reset else " (VmHWM not resettable: upper bound)"
    print(
        f"  peak extra memory of curvatures(): {rise / mm:.0f} B/face"
        f" (result arrays {kept / mm:.0f} B/face){note}"
    )


if __name__ == "__main__":
    main()
