"""Benchmark: ``extract`` from the file, all methods, on clinical-size volumes (issue 3).

Cases:

- ``lung1``: PyRadiomics' lung1 mask, 512 × 512 × 48 voxels of 0.57 × 0.57 × 5 mm,
  one lesion of 837 voxels (tests/data/pyradiomics/lung1_label.nrrd).
- ``synthetic``: a 512 × 512 × 61 mask at 0.7 × 0.7 × 2.5 mm holding one
  lobulated lesion of about 25,000 voxels (the size of a case kept aside),
  written as gzip NRRD like lung1.

PyRadiomics' shape-only extraction from files takes 1.5 s (lung1) and 2.4 s (the
25,000-voxel case) on this machine (measured by the issue's author; PyRadiomics
cannot be installed on Python 3.11 here). The target is ≤ 0.1× of those.

Run: ``python benchmarks/bench_extract.py [--repeats 7]``. Prints the median
wall time of ``extract(path)`` with the default configuration (every method,
the default surface) and of its stages, and the ratio to PyRadiomics' time.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import SimpleITK as sitk

from lesioncurv import extract, read_mask, surface_from_mask
from lesioncurv.curvature import curvatures

ROOT = Path(__file__).resolve().parents[1]
PYRADIOMICS_SECONDS = {"lung1": 1.5, "synthetic": 2.4}


def synthetic_mask(path: Path, *, target_voxels: int = 25_000) -> int:
    """Write the synthetic 512 × 512 × 61 case; return its voxel count."""
    spacing = np.array([0.7, 0.7, 2.5])
    shape = (512, 512, 61)  # (i, j, k)
    # A lobulated body: an ellipsoid plus three lobes, scaled to ~target_voxels.
    scale = (target_voxels * np.prod(spacing) / (4 / 3 * np.pi * 1.3 * 1.0 * 0.8)) ** (1 / 3)
    centre = np.array(shape) * spacing / 2 + 0.3
    i, j, k = np.ogrid[: shape[0], : shape[1], : shape[2]]
    x, y, z = (i * spacing[0] - centre[0], j * spacing[1] - centre[1], k * spacing[2] - centre[2])
    inside = (x / (1.3 * scale)) ** 2 + (y / scale) ** 2 + (z / (0.8 * scale)) ** 2 <= 1
    for dx, dy, dz in ((0.9, 0.3, 0.2), (-0.4, 0.8, -0.3), (0.1, -0.7, 0.5)):
        lobe = (x - dx * scale) ** 2 + (y - dy * scale) ** 2 + (z - dz * scale) ** 2
        inside |= lobe <= (0.45 * scale) ** 2
    labels = inside.astype(np.uint8)
    image = sitk.GetImageFromArray(np.ascontiguousarray(labels.transpose(2, 1, 0)))
    image.SetSpacing(tuple(float(s) for s in spacing))
    sitk.WriteImage(image, str(path), useCompression=True)
    return int(labels.sum())


def median_seconds(function, repeats: int) -> float:
    function()  # warm-up: imports, JIT caches, file cache
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        synthetic = Path(folder) / "synthetic_512x512x61.nrrd"
        voxels = synthetic_mask(synthetic)
        cases = {
            "lung1": ROOT / "tests" / "data" / "pyradiomics" / "lung1_label.nrrd",
            "synthetic": synthetic,
        }
        print(f"synthetic lesion: {voxels} voxels")
        print(
            f"{'case':10s} {'read':>8s} {'surface':>8s} {'curvature':>9s} {'extract':>8s} "
            f"{'PyRadiomics':>11s} {'ratio':>6s}"
        )
        for name, path in cases.items():
            mask = read_mask(path)
            surface = surface_from_mask(mask)[0]
            read_s = median_seconds(lambda p=path: read_mask(p), args.repeats)
            surface_s = median_seconds(lambda m=mask: surface_from_mask(m), args.repeats)
            curvature_s = median_seconds(
                lambda s=surface: curvatures(s.vertices, s.faces), args.repeats
            )
            extract_s = median_seconds(lambda p=path: extract(p), args.repeats)
            ratio = extract_s / PYRADIOMICS_SECONDS[name]
            print(
                f"{name:10s} {read_s:8.3f} {surface_s:8.3f} {curvature_s:9.3f} {extract_s:8.3f} "
                f"{PYRADIOMICS_SECONDS[name]:11.1f} {ratio:6.3f}   ({len(surface.faces)} faces)"
            )


if __name__ == "__main__":
    main()
